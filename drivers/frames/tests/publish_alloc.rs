//! Heap allocations of one publish and one receive through `transport`, with a counting
//! global allocator (per thread), after warm-up: none at all.
//!
//! With iceoryx2's own `ipc::Service` a loan allocates once (`Publisher::loan_uninit` →
//! `SampleMutUninit::new` → `ChunkMutSharedState::new` → `ArcThreadSafetyPolicy::new`,
//! an `Rc::new` of the sample's shared state). `transport::Ipc` is
//! `oneshot_frames::pooled::Service`, whose policy takes that state from a static pool:
//! the test checks that each loan took a pool block (none fell back to the heap) and that
//! loan, send + notify and receive allocate nothing. For contrast it measures the same
//! publish on a plain `ipc::Service` node (one allocation per loan), so that this test
//! would notice if the allocator stopped counting.

use core::time::Duration;
use oneshot_frames::pooled::process_pool_stats;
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
fn a_publish_allocates_nothing_and_takes_a_pool_block_per_loan() {
    let prefix = format!("alloc-frames-{}", std::process::id());
    let (node, _) = create_node("alloc-frames").expect("node");
    let out = ServiceOptions::outputs();
    let sub = FrameSubscriber::<PoseV1>::new(&node, &prefix, service::LOCALIZATION_POSE, &out)
        .expect("subscriber");
    let publ = FramePublisher::<PoseV1>::new(&node, &prefix, service::LOCALIZATION_POSE, &out)
        .expect("publisher");
    let pose: PoseV1 = zeroed_frame();
    let before = process_pool_stats();
    let poses = per_frame(&publ, &sub, 200, |slot, i| {
        *slot = pose;
        slot.source_sequence = i;
    });
    let after = process_pool_stats();
    assert!(poses.iter().all(|&n| n == (0, 0, 0)), "{poses:?}");
    // One block per loan (220 with the warm-up), all given back, none on the heap.
    assert!(after.pooled >= before.pooled + 220, "{before:?} {after:?}");
    assert_eq!(after.heap_exhausted, before.heap_exhausted);
    assert_eq!(after.in_use, before.in_use);

    let opts = ServiceOptions::default();
    let sub = FrameSubscriber::<LidarScanV1>::new(&node, &prefix, service::LIDAR_POINTS, &opts)
        .expect("subscriber");
    let publ = FramePublisher::<LidarScanV1>::new(&node, &prefix, service::LIDAR_POINTS, &opts)
        .expect("publisher");
    let scans = per_frame(&publ, &sub, 50, |s, i| {
        s.sequence = i;
        s.point_count = 0;
    });
    assert!(scans.iter().all(|&n| n == (0, 0, 0)), "{scans:?}");

    // Nothing to trace in a publish.
    TRACE.with(|t| t.set(true));
    publ.publish(|s| s.sequence = 1).expect("publish");
    TRACE.with(|t| t.set(false));
    assert!(sub.wait(Duration::from_millis(100)).expect("wait"));
    let traces = TRACES.with(|t| t.borrow().clone());
    assert!(traces.is_empty(), "{traces:?}");
}

#[test]
fn a_loan_on_plain_ipc_service_allocates_once() {
    use iceoryx2::prelude::*;
    let node = NodeBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("ipc node");
    let name = format!("alloc-frames-plain-{}/pose", std::process::id());
    let service = node
        .service_builder(&ServiceName::new(&name).expect("name"))
        .publish_subscribe::<u64>()
        .open_or_create()
        .expect("service");
    let publ = service.publisher_builder().create().expect("publisher");
    let sub = service.subscriber_builder().create().expect("subscriber");
    let mut loans = Vec::new();
    for i in 0..40u64 {
        let start = allocs();
        let sample = publ.loan_uninit().expect("loan");
        let loaned = allocs();
        sample.write_payload(i).send().expect("send");
        drop(sub.receive().expect("receive").expect("sample"));
        if i >= 20 {
            loans.push(loaned - start);
        }
    }
    assert!(loans.iter().all(|&n| n == 1), "{loans:?}");
}
