//! Zero heap allocations per frame after the first: a counting global allocator over
//! many frames of changing scenes, with and without a driver layout, at 16 of 64 beams.

use oneshot::cloud::Point;
use oneshot::segment::synth::{Aabb, scan};
use oneshot::segment::{RingColumn, SegmentationConfig, Segmenter};
use oneshot::sensor::SensorModel;
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

struct Counting;

thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> usize {
    ALLOCS.with(|c| c.get())
}

fn frames(sensor: &SensorModel, n: usize) -> Vec<(Vec<Point>, Vec<RingColumn>)> {
    (0..n)
        .map(|k| {
            let dx = k as f32 * 0.4;
            let boxes = [
                Aabb {
                    min: [6.0 + dx, -1.0, -1.73],
                    max: [9.0 + dx, 1.0, 0.3],
                },
                Aabb {
                    min: [-2.0, 5.0 - dx * 0.2, -1.73],
                    max: [1.0, 6.5 - dx * 0.2, 1.0],
                },
                Aabb {
                    min: [-30.0, -12.0, -1.73],
                    max: [30.0, -11.5, 4.0],
                },
            ];
            let (mut pts, mut lay) = scan(sensor, Some(-1.73), &boxes[..1 + k % 3]);
            // Some bad points every frame.
            if k % 2 == 0 {
                pts.push(Point {
                    x: f32::NAN,
                    ..Default::default()
                });
                pts.push(Point::default());
                lay.push(RingColumn::default());
                lay.push(RingColumn::default());
            }
            (pts, lay)
        })
        .collect()
}

#[test]
fn no_heap_allocation_per_frame_after_the_first() {
    let vlp = SensorModel::by_name("vlp16").expect("vlp16");
    let h64 = SensorModel::by_name("hdl64").expect("hdl64");
    let h16 = SensorModel::by_name("hdl64-16").expect("hdl64-16");
    let vlp_frames = frames(&vlp, 30);
    let h64_frames = frames(&h64, 12);

    let mut a = Segmenter::new(&vlp, SegmentationConfig::default()).expect("vlp");
    // 16 of 64 beams with the KITTI ring-recovery model (origin offset, own table).
    let mut b = Segmenter::new(
        &h16,
        Segmenter::with_kitti_hdl64_rings(SegmentationConfig::default()),
    )
    .expect("h16");
    b.set_source_sensor(Some(&h64)).expect("source");
    // The above-ground preset: fragment merging, its height gate and the foot trim.
    let mut c = Segmenter::new(&vlp, SegmentationConfig::above_ground()).expect("above-ground");
    // First frames may allocate (nothing does today, but the contract allows it).
    let _ = a.segment(&vlp_frames[0].0, None).expect("first");
    let _ = b.segment(&h64_frames[0].0, None).expect("first");
    let _ = c.segment(&vlp_frames[0].0, None).expect("first");

    let before = allocs();
    let mut segments = 0usize;
    let mut features = 0.0f32;
    for round in 0..3 {
        for (pts, lay) in &vlp_frames {
            let layout = (round % 2 == 1).then_some(&lay[..]);
            let v = a.segment(pts, layout).expect("segment");
            segments += v.len();
            features += v.iter().map(|s| s.info.features.planarity).sum::<f32>();
            let v = c.segment(pts, layout).expect("segment");
            segments += v.len();
        }
        for (pts, lay) in &h64_frames {
            let layout = (round % 2 == 1).then_some(&lay[..]);
            let v = b.segment(pts, layout).expect("segment");
            segments += v.len();
        }
        let _ = a.segment(&[], None).expect("empty");
    }
    let after = allocs();
    assert_eq!(
        after - before,
        0,
        "heap allocations during {segments} segments"
    );
    // The frames did real work: every frame has at least one box.
    assert!(
        segments >= 3 * (2 * vlp_frames.len() + h64_frames.len()),
        "{segments}"
    );
    assert!(features > 0.0);
    // The counter works.
    let v: Vec<u8> = Vec::with_capacity(16);
    assert!(allocs() > after);
    drop(v);
}
