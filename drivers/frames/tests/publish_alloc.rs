//! Heap allocations of one publish and one receive through `transport`, with a counting
//! global allocator (per thread), after warm-up.
//!
//! iceoryx2 0.10.0 allocates exactly once per loan: `Publisher::loan_uninit` →
//! `SampleMutUninit::new` → `ChunkMutSharedState::new` → `ArcThreadSafetyPolicy::new`,
//! which for `ipc::Service` is `SingleThreaded` = `Rc::new` of the sample's shared state
//! (for `ipc_threadsafe::Service` it is `MutexProtected`, an `Arc` and a mutex: also a
//! heap allocation). `send_copy`, `loan` and `loan_slice_uninit` go through the same
//! constructor, and a sent sample cannot be reused, so no typed publish API of 0.10.0
//! avoids it. `send` (connection update, delivery) and the event `notify` allocate
//! nothing once the connections exist, nor does `receive`. This test pins those numbers:
//! the loan's one allocation (and where it happens), zero for the rest.

use core::time::Duration;
use oneshot_frames::transport::{
    FramePublisher, FrameSubscriber, ServiceOptions, create_node, zeroed_frame,
};
use oneshot_frames::{LidarScanV1, PoseV1, service};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::{Cell, RefCell};

struct Counting;

thread_local! {
    static ALLOCS: Cell<u64> = const { Cell::new(0) };
    static TRACE: Cell<bool> = const { Cell::new(false) };
    static IN_TRACE: Cell<bool> = const { Cell::new(false) };
    static TRACES: RefCell<Vec<String>> = const { RefCell::new(Vec::new()) };
}

fn count() {
    if IN_TRACE.try_with(|t| t.get()).unwrap_or(true) {
        return;
    }
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
    if TRACE.try_with(|t| t.get()).unwrap_or(false) {
        IN_TRACE.with(|t| t.set(true));
        let bt = std::backtrace::Backtrace::force_capture().to_string();
        TRACES.with(|t| t.borrow_mut().push(bt));
        IN_TRACE.with(|t| t.set(false));
    }
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn allocs() -> u64 {
    ALLOCS.with(|c| c.get())
}

/// (loan, send + notify, receive) allocations per frame over `frames` frames after a
/// warm-up, the loan's measured inside `fill` (which runs between loan and send).
fn per_frame<T: oneshot_frames::transport::Frame>(
    publ: &FramePublisher<T>,
    sub: &FrameSubscriber<T>,
    frames: u64,
    mut fill: impl FnMut(&mut T, u64),
) -> Vec<(u64, u64, u64)> {
    let mut out = Vec::new();
    for i in 0..20 + frames {
        let start = allocs();
        let mut mid = 0;
        let reached = publ
            .publish(|slot| {
                mid = allocs();
                fill(slot, i);
            })
            .expect("publish");
        let sent = allocs();
        assert_eq!(reached, 1);
        let received = sub.receive().expect("receive").expect("the frame");
        let got = allocs();
        drop(received);
        sub.drain_events().expect("drain");
        if i >= 20 {
            out.push((mid - start, sent - mid, got - sent));
        }
    }
    out
}

#[test]
fn a_publish_allocates_once_in_the_loan_and_nothing_else() {
    let prefix = format!("alloc-frames-{}", std::process::id());
    let (node, _) = create_node("alloc-frames").expect("node");
    let out = ServiceOptions::outputs();
    let sub = FrameSubscriber::<PoseV1>::new(&node, &prefix, service::LOCALIZATION_POSE, &out)
        .expect("subscriber");
    let publ = FramePublisher::<PoseV1>::new(&node, &prefix, service::LOCALIZATION_POSE, &out)
        .expect("publisher");
    let pose: PoseV1 = zeroed_frame();
    let poses = per_frame(&publ, &sub, 200, |slot, i| {
        *slot = pose;
        slot.source_sequence = i;
    });
    assert!(poses.iter().all(|&n| n == (1, 0, 0)), "{poses:?}");

    let opts = ServiceOptions::default();
    let sub = FrameSubscriber::<LidarScanV1>::new(&node, &prefix, service::LIDAR_POINTS, &opts)
        .expect("subscriber");
    let publ = FramePublisher::<LidarScanV1>::new(&node, &prefix, service::LIDAR_POINTS, &opts)
        .expect("publisher");
    let scans = per_frame(&publ, &sub, 50, |s, i| {
        s.sequence = i;
        s.point_count = 0;
    });
    assert!(scans.iter().all(|&n| n == (1, 0, 0)), "{scans:?}");

    // Where the one allocation happens.
    TRACE.with(|t| t.set(true));
    publ.publish(|s| s.sequence = 1).expect("publish");
    TRACE.with(|t| t.set(false));
    assert!(sub.wait(Duration::from_millis(100)).expect("wait"));
    let traces = TRACES.with(|t| t.borrow().clone());
    assert_eq!(traces.len(), 1);
    let bt = &traces[0];
    if bt.contains("ChunkMutSharedState") {
        assert!(bt.contains("loan_uninit"), "{bt}");
        assert!(bt.contains("arc_sync_policy"), "{bt}");
    } else {
        eprintln!("no symbols in the backtrace; the site was not checked:\n{bt}");
    }
}
