//! An iceoryx2 service type whose per-sample bookkeeping comes from storage reserved once.
//!
//! iceoryx2 0.10.0 keeps, for every loaned sample, a small reference-counted shared state
//! (`Publisher::loan_uninit` → `SampleMutUninit::new` → `ChunkMutSharedState::new` →
//! `Service::ArcThreadSafetyPolicy::new`). For `ipc::Service` that policy is
//! `SingleThreaded`, an `Rc::new`: one heap allocation per published frame. [`Service`]
//! here is `ipc::Service` in every associated type that touches shared memory, names,
//! serialisation or monitoring (a test compares them type by type), so a process using it
//! talks to C, C++, Python and Rust processes on plain `ipc::Service`; only
//! `ArcThreadSafetyPolicy` differs: [`PooledArc`], a single-threaded reference count
//! whose blocks come from [`PROCESS_POOL`], a static array of [`POOL_BLOCKS`] blocks of
//! [`BLOCK_BYTES`] bytes (16 KiB, in `.bss`: reserved when the program is loaded, never
//! on the heap). A value that does not fit a block (iceoryx2's node and port states, at
//! start-up), or one created while every block is in use, goes to the heap instead and
//! is counted in [`PoolStats`]: creation never fails.
//!
//! The per-sample state is 32 bytes (a policy handle and three atomics), 40 with the
//! count, so it always fits; a publisher loans at most `max_loaned` samples at once, so
//! the blocks in use are bounded by the ports of the process, far below 256.
//!
//! # Soundness (the reasoning Miri would check)
//! - **Exclusive blocks.** A block belongs to whoever set its bit in the bitmap with a
//!   successful compare-exchange (Acquire) and is given back by clearing the bit
//!   (Release) after the value in it was dropped; so two live values never share a block
//!   and the previous owner's writes happen-before the next owner's. The bitmap is
//!   atomic, so the pool is shared between threads safely (`unsafe impl Sync`).
//! - **Single-threaded handles.** [`PooledArc`] holds a `NonNull`, so it is neither `Send`
//!   nor `Sync`: every handle to one value lives on the thread that created it, and the
//!   count (a `Cell`) is never touched by two threads. Dropping on that thread hands the
//!   block back through the atomic bitmap, the only part shared between threads.
//! - **Alignment and size.** A value goes into a block only if
//!   `size_of::<Inner<T>>() <= BLOCK_BYTES` and its alignment `<= BLOCK_ALIGN` (the
//!   block's own alignment), checked per type at compile time ([`fits`]); the pointer is
//!   derived from the block's `UnsafeCell`, so its provenance covers the whole block.
//! - **Drop exactly once.** The value is dropped only when the count goes from 1 to 0,
//!   in place for a pooled block (then the bit is cleared) or through `Box` for a heap
//!   one; whether a pointer is pooled is decided by its address, so a value that fell
//!   back to the heap because the pool was exhausted is freed correctly.
//! - **Shared access only.** [`ArcSyncPolicy::lock`] hands out `&T` for as long as the
//!   handle is borrowed (the guard holds the reference, no count traffic), never `&mut T`;
//!   iceoryx2's states use atomics for what they change.
//! - **Abandoning** (iceoryx2's "leak without cleanup", used in its crash tests) mirrors
//!   `SingleThreaded`: the last handle abandons the value in place and leaves its block
//!   taken for ever; any other handle is dropped (count − 1).

use core::cell::{Cell, UnsafeCell};
use core::fmt::Debug;
use core::marker::PhantomData;
use core::mem::{MaybeUninit, align_of, size_of};
use core::ops::Deref;
use core::ptr::NonNull;
use core::sync::atomic::{AtomicU64, Ordering};

use iceoryx2::prelude::ZeroCopySend;
use iceoryx2_bb_elementary_traits::testing::abandonable::Abandonable;
use iceoryx2_cal::arc_sync_policy::{ArcSyncPolicy, ArcSyncPolicyCreationError, LockGuard};
use iceoryx2_cal::shm_allocator::bump_allocator::BumpAllocator;
use iceoryx2_cal::shm_allocator::pool_allocator::PoolAllocator;

/// Bytes of one block (one cache line): the count (8 bytes) and a value of up to 56.
pub const BLOCK_BYTES: usize = 64;
/// Alignment of every block; a value that needs more goes to the heap.
pub const BLOCK_ALIGN: usize = 64;
/// Blocks of [`PROCESS_POOL`], the pool of [`Service`]: 256 (16 KiB).
pub const POOL_BLOCKS: usize = 64 * PROCESS_POOL_WORDS;
const PROCESS_POOL_WORDS: usize = 4;

#[repr(C, align(64))]
struct Block(UnsafeCell<MaybeUninit<[u8; BLOCK_BYTES]>>);

const _: () = assert!(size_of::<Block>() == BLOCK_BYTES && align_of::<Block>() == BLOCK_ALIGN);

/// What a pool has done since the process started.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct PoolStats {
    /// Blocks of the pool.
    pub capacity: usize,
    /// Blocks in use now.
    pub in_use: usize,
    /// Values placed in a block.
    pub pooled: u64,
    /// Values that went to the heap because their type does not fit a block.
    pub heap_too_large: u64,
    /// Values that went to the heap because every block was in use.
    pub heap_exhausted: u64,
}

/// `64 * WORDS` blocks of [`BLOCK_BYTES`] and a bitmap of the ones in use. `const`
/// constructible, so a pool is a `static` (no heap, reserved at load time).
pub struct BlockPool<const WORDS: usize> {
    used: [AtomicU64; WORDS],
    blocks: [[Block; 64]; WORDS],
    pooled: AtomicU64,
    heap_too_large: AtomicU64,
    heap_exhausted: AtomicU64,
}

// SAFETY: the blocks are only written by the owner of their bit (see the module's
// soundness notes); everything else is atomic.
unsafe impl<const WORDS: usize> Sync for BlockPool<WORDS> {}

impl<const WORDS: usize> Default for BlockPool<WORDS> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const WORDS: usize> BlockPool<WORDS> {
    /// Blocks in the pool.
    pub const CAPACITY: usize = 64 * WORDS;

    /// An empty pool.
    pub const fn new() -> Self {
        Self {
            used: [const { AtomicU64::new(0) }; WORDS],
            blocks: [const { [const { Block(UnsafeCell::new(MaybeUninit::uninit())) }; 64] };
                WORDS],
            pooled: AtomicU64::new(0),
            heap_too_large: AtomicU64::new(0),
            heap_exhausted: AtomicU64::new(0),
        }
    }

    /// Takes a free block; `None` when all are in use.
    fn take(&self) -> Option<NonNull<u8>> {
        for (w, word) in self.used.iter().enumerate() {
            let mut cur = word.load(Ordering::Relaxed);
            while cur != u64::MAX {
                let bit = (!cur).trailing_zeros() as usize;
                match word.compare_exchange_weak(
                    cur,
                    cur | (1u64 << bit),
                    Ordering::Acquire,
                    Ordering::Relaxed,
                ) {
                    Ok(_) => {
                        self.pooled.fetch_add(1, Ordering::Relaxed);
                        return NonNull::new(self.blocks[w][bit].0.get().cast::<u8>());
                    }
                    Err(now) => cur = now,
                }
            }
        }
        self.heap_exhausted.fetch_add(1, Ordering::Relaxed);
        None
    }

    /// The index of the block at `ptr`, if it is one of this pool's.
    fn index_of(&self, ptr: *const u8) -> Option<usize> {
        let base = self.blocks.as_ptr() as usize;
        let offset = (ptr as usize).checked_sub(base)?;
        let index = offset / BLOCK_BYTES;
        (index < Self::CAPACITY && offset % BLOCK_BYTES == 0).then_some(index)
    }

    /// Gives the block at `index` back.
    ///
    /// # Safety
    /// The caller owns the block (took it) and has dropped the value in it.
    unsafe fn give_back(&self, index: usize) {
        let bit = 1u64 << (index % 64);
        let before = self.used[index / 64].fetch_and(!bit, Ordering::Release);
        debug_assert!(before & bit != 0, "block {index} given back twice");
    }

    /// Counters and blocks in use.
    pub fn stats(&self) -> PoolStats {
        PoolStats {
            capacity: Self::CAPACITY,
            in_use: self
                .used
                .iter()
                .map(|w| w.load(Ordering::Relaxed).count_ones() as usize)
                .sum(),
            pooled: self.pooled.load(Ordering::Relaxed),
            heap_too_large: self.heap_too_large.load(Ordering::Relaxed),
            heap_exhausted: self.heap_exhausted.load(Ordering::Relaxed),
        }
    }
}

/// The pool of [`Service`]'s reference counts, one per process.
pub static PROCESS_POOL: BlockPool<PROCESS_POOL_WORDS> = BlockPool::new();

/// Where a [`PooledArc`] takes its blocks from (a `static` [`BlockPool`]).
pub trait PoolSource: 'static {
    /// The pool's type.
    type Pool: PoolAccess;
    /// The pool.
    fn pool() -> &'static Self::Pool;
}

/// The operations of a [`BlockPool`] that [`PooledArc`] uses (sealed: implemented only
/// by [`BlockPool`]).
pub trait PoolAccess: Sync + 'static + sealed::Sealed {
    #[doc(hidden)]
    fn take_block(&self) -> Option<NonNull<u8>>;
    #[doc(hidden)]
    fn block_index(&self, ptr: *const u8) -> Option<usize>;
    #[doc(hidden)]
    /// # Safety
    /// As [`BlockPool::give_back`].
    unsafe fn give_back_block(&self, index: usize);
    #[doc(hidden)]
    fn count_too_large(&self);
    /// Counters and blocks in use.
    fn pool_stats(&self) -> PoolStats;
}

mod sealed {
    pub trait Sealed {}
    impl<const W: usize> Sealed for super::BlockPool<W> {}
}

impl<const WORDS: usize> PoolAccess for BlockPool<WORDS> {
    fn take_block(&self) -> Option<NonNull<u8>> {
        self.take()
    }
    fn block_index(&self, ptr: *const u8) -> Option<usize> {
        self.index_of(ptr)
    }
    unsafe fn give_back_block(&self, index: usize) {
        // SAFETY: forwarded contract.
        unsafe { self.give_back(index) }
    }
    fn count_too_large(&self) {
        self.heap_too_large.fetch_add(1, Ordering::Relaxed);
    }
    fn pool_stats(&self) -> PoolStats {
        self.stats()
    }
}

/// [`PROCESS_POOL`] as a [`PoolSource`].
#[derive(Debug)]
pub struct ProcessPool;

impl PoolSource for ProcessPool {
    type Pool = BlockPool<PROCESS_POOL_WORDS>;
    fn pool() -> &'static Self::Pool {
        &PROCESS_POOL
    }
}

/// Counters of [`PROCESS_POOL`].
pub fn process_pool_stats() -> PoolStats {
    PROCESS_POOL.stats()
}

#[repr(C)]
struct Inner<T> {
    strong: Cell<usize>,
    value: T,
}

/// Whether `Inner<T>` fits one block (evaluated per type at compile time).
const fn fits<T>() -> bool {
    size_of::<Inner<T>>() <= BLOCK_BYTES && align_of::<Inner<T>>() <= BLOCK_ALIGN
}

/// A single-threaded reference-counted `T` in a pool block (heap if it does not fit or
/// the pool is exhausted): iceoryx2's `ArcSyncPolicy` for [`Service`]. Neither `Send`
/// nor `Sync`, like `Rc`.
pub struct PooledArc<T, P: PoolSource = ProcessPool> {
    ptr: NonNull<Inner<T>>,
    _owns: PhantomData<Inner<T>>,
    _pool: PhantomData<P>,
}

impl<T, P: PoolSource> PooledArc<T, P> {
    /// Moves `value` into a block (or onto the heap); count 1.
    pub fn new(value: T) -> Self {
        let inner = Inner {
            strong: Cell::new(1),
            value,
        };
        let pool = P::pool();
        let block = if fits::<T>() {
            pool.take_block()
        } else {
            pool.count_too_large();
            None
        };
        let ptr = match block {
            Some(block) => {
                let ptr = block.cast::<Inner<T>>();
                // SAFETY: the block is ours (taken), BLOCK_BYTES long and BLOCK_ALIGN
                // aligned, and `Inner<T>` fits (checked by `fits`).
                unsafe { ptr.as_ptr().write(inner) };
                ptr
            }
            None => NonNull::from(Box::leak(Box::new(inner))),
        };
        Self {
            ptr,
            _owns: PhantomData,
            _pool: PhantomData,
        }
    }

    fn inner(&self) -> &Inner<T> {
        // SAFETY: the value lives until the last handle is dropped, and `self` is one.
        unsafe { self.ptr.as_ref() }
    }

    /// Handles to the value.
    pub fn strong_count(this: &Self) -> usize {
        this.inner().strong.get()
    }

    /// Whether the value sits in a pool block (not on the heap).
    pub fn is_pooled(this: &Self) -> bool {
        P::pool()
            .block_index(this.ptr.as_ptr().cast::<u8>())
            .is_some()
    }
}

impl<T, P: PoolSource> Deref for PooledArc<T, P> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.inner().value
    }
}

impl<T, P: PoolSource> Clone for PooledArc<T, P> {
    fn clone(&self) -> Self {
        let strong = &self.inner().strong;
        // Like `Rc`: an overflow (only possible by leaking handles) aborts.
        let n = strong
            .get()
            .checked_add(1)
            .unwrap_or_else(|| std::process::abort());
        strong.set(n);
        Self {
            ptr: self.ptr,
            _owns: PhantomData,
            _pool: PhantomData,
        }
    }
}

impl<T, P: PoolSource> Drop for PooledArc<T, P> {
    fn drop(&mut self) {
        let n = self.inner().strong.get() - 1;
        self.inner().strong.set(n);
        if n > 0 {
            return;
        }
        let raw = self.ptr.as_ptr();
        let pool = P::pool();
        match pool.block_index(raw.cast::<u8>()) {
            Some(index) => {
                // SAFETY: the last handle: nothing else refers to the value, which is
                // dropped once here; the block is then ours to give back.
                unsafe {
                    core::ptr::drop_in_place(raw);
                    pool.give_back_block(index);
                }
            }
            // SAFETY: not a pool block, so it came from `Box::leak` in `new`.
            None => drop(unsafe { Box::from_raw(raw) }),
        }
    }
}

impl<T: Debug, P: PoolSource> Debug for PooledArc<T, P> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("PooledArc")
            .field("value", &self.inner().value)
            .finish()
    }
}

impl<T: Abandonable, P: PoolSource> Abandonable for PooledArc<T, P> {
    unsafe fn abandon_in_place(this: NonNull<Self>) {
        // SAFETY: the caller passes a valid handle that it will not use or drop again.
        let handle = unsafe { this.as_ref() };
        if handle.inner().strong.get() == 1 {
            // The last handle: abandon the value itself; its block stays taken (like the
            // `Rc` allocation of `SingleThreaded`).
            let raw = handle.ptr.as_ptr();
            // SAFETY: no other handle exists, so no reference to the value either.
            unsafe { T::abandon_in_place(NonNull::new_unchecked(&raw mut (*raw).value)) };
        } else {
            // SAFETY: dropping this handle only (count − 1), as `SingleThreaded` does.
            unsafe { core::ptr::drop_in_place(this.as_ptr()) };
        }
    }
}

/// Access to the value of a [`PooledArc`] while it is borrowed.
pub struct PooledGuard<'parent, T> {
    value: &'parent T,
}

impl<T> Deref for PooledGuard<'_, T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.value
    }
}

impl<'parent, T: Send + Abandonable> LockGuard<'parent, T> for PooledGuard<'parent, T> {}

impl<T: Send + Debug + Abandonable, P: PoolSource> ArcSyncPolicy<T> for PooledArc<T, P> {
    type LockGuard<'parent>
        = PooledGuard<'parent, T>
    where
        Self: 'parent,
        T: 'parent;

    fn new(value: T) -> Result<Self, ArcSyncPolicyCreationError> {
        Ok(PooledArc::new(value))
    }

    fn lock(&self) -> Self::LockGuard<'_> {
        PooledGuard {
            value: &self.inner().value,
        }
    }
}

/// `iceoryx2::service::ipc::Service` with [`PooledArc`] as its thread-safety policy:
/// inter-process, shared memory, interoperable with `ipc::Service` processes, ports and
/// samples confined to their thread, no heap allocation per loaned sample.
#[derive(Debug, Clone)]
pub struct Service {}

use iceoryx2_cal::{
    bag, dynamic_storage, event, hash, monitoring, reactor, resizable_shared_memory, serialize,
    shared_memory, static_storage, zero_copy_connection,
};

impl iceoryx2::service::Service for Service {
    type StaticStorage = static_storage::recommended::Ipc;
    type ConfigSerializer = serialize::recommended::Recommended;
    type PersistentDynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::PersistentIpc<T>;
    type Bag = bag::recommended::Recommended;
    type DynamicStorage<T: Debug + Send + Sync + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<T>;
    type ServiceNameHasher = hash::recommended::Recommended;
    type SharedMemory = shared_memory::recommended::Ipc<PoolAllocator>;
    type ResizableSharedMemory = resizable_shared_memory::recommended::Ipc<PoolAllocator>;
    type Connection = zero_copy_connection::recommended::Ipc;
    type Event = event::recommended::Ipc;
    type Monitoring = monitoring::recommended::Ipc;
    type Reactor = reactor::recommended::Ipc;
    type ArcThreadSafetyPolicy<T: Send + Debug + Abandonable> = PooledArc<T, ProcessPool>;
    type BlackboardMgmt<KeyType: Send + Sync + Debug + ZeroCopySend + 'static> =
        dynamic_storage::recommended::Ipc<KeyType>;
    type BlackboardPayload = shared_memory::recommended::Ipc<BumpAllocator>;
    type UniqueId = iceoryx2::unique_id_generator::unique_system_id::UniqueSystemId;
}

impl iceoryx2::service::internal::ServiceInternal<Service> for Service {}

#[cfg(test)]
mod tests {
    use super::*;
    use core::any::TypeId;
    use std::rc::Rc;

    /// A test pool of 64 blocks, private to these tests.
    static TEST_POOL: BlockPool<1> = BlockPool::new();
    #[derive(Debug)]
    struct TestPool;
    impl PoolSource for TestPool {
        type Pool = BlockPool<1>;
        fn pool() -> &'static Self::Pool {
            &TEST_POOL
        }
    }
    /// Serialises the tests that use `TEST_POOL` (they check its counters).
    static TEST_LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());

    /// Counts its drops in a shared cell.
    #[derive(Debug)]
    struct Tracked {
        id: u32,
        drops: Rc<Cell<u32>>,
    }
    impl Drop for Tracked {
        fn drop(&mut self) {
            self.drops.set(self.drops.get() + 1);
        }
    }

    type Arc<T> = PooledArc<T, TestPool>;

    #[test]
    fn clone_drop_and_reuse_a_block() {
        let _l = TEST_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        let before = TEST_POOL.stats();
        let drops = Rc::new(Cell::new(0));
        let a = Arc::new(Tracked {
            id: 7,
            drops: drops.clone(),
        });
        assert!(Arc::is_pooled(&a));
        assert_eq!(TEST_POOL.stats().in_use, before.in_use + 1);
        let b = a.clone();
        let c = b.clone();
        assert_eq!(Arc::strong_count(&a), 3);
        assert_eq!(c.id, 7);
        assert!(core::ptr::eq(&*a, &*c));
        drop(a);
        drop(c);
        assert_eq!(drops.get(), 0);
        assert_eq!(Arc::strong_count(&b), 1);
        let addr = &*b as *const Tracked as usize;
        drop(b);
        assert_eq!(drops.get(), 1, "dropped exactly once, with the last handle");
        assert_eq!(TEST_POOL.stats().in_use, before.in_use);
        // The freed block is the first free one again: it is reused.
        let d = Arc::new(Tracked {
            id: 8,
            drops: drops.clone(),
        });
        assert_eq!(&*d as *const Tracked as usize, addr);
        assert_eq!(d.id, 8);
        drop(d);
        assert_eq!(drops.get(), 2);
        let after = TEST_POOL.stats();
        assert_eq!(after.pooled, before.pooled + 2);
        assert_eq!(after.heap_exhausted, before.heap_exhausted);
    }

    #[test]
    fn exhaustion_falls_back_to_the_heap_and_counts_it() {
        let _l = TEST_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        let drops = Rc::new(Cell::new(0));
        let before = TEST_POOL.stats();
        let free = before.capacity - before.in_use;
        let mut all: Vec<Arc<Tracked>> = (0..free as u32 + 3)
            .map(|id| {
                Arc::new(Tracked {
                    id,
                    drops: drops.clone(),
                })
            })
            .collect();
        let stats = TEST_POOL.stats();
        assert_eq!(stats.in_use, stats.capacity);
        assert_eq!(stats.heap_exhausted, before.heap_exhausted + 3);
        assert_eq!(all.iter().filter(|a| !Arc::is_pooled(a)).count(), 3);
        for (i, a) in all.iter().enumerate() {
            assert_eq!(a.id, i as u32);
        }
        // Free one block: the next value is pooled again.
        let freed = all.remove(5);
        drop(freed);
        let again = Arc::new(Tracked {
            id: 99,
            drops: drops.clone(),
        });
        assert!(Arc::is_pooled(&again));
        all.push(again);
        let n = all.len() as u32;
        drop(all);
        assert_eq!(drops.get(), n + 1, "each value dropped exactly once");
        assert_eq!(TEST_POOL.stats().in_use, before.in_use);
    }

    #[test]
    fn a_value_too_large_goes_to_the_heap_and_is_counted() {
        let _l = TEST_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        let before = TEST_POOL.stats();
        let big = Arc::new([7u64; 16]);
        assert!(!Arc::is_pooled(&big));
        let big2 = big.clone();
        assert_eq!(big2[15], 7);
        drop(big);
        drop(big2);
        #[repr(align(128))]
        #[derive(Debug)]
        struct OverAligned(u8);
        let a = Arc::new(OverAligned(3));
        assert!(!Arc::is_pooled(&a));
        assert_eq!(a.0, 3);
        assert_eq!(&*a as *const OverAligned as usize % 128, 0);
        drop(a);
        let after = TEST_POOL.stats();
        assert_eq!(after.heap_too_large, before.heap_too_large + 2);
        assert_eq!(after.in_use, before.in_use);
        // The largest value that fits: 56 bytes next to the count.
        let edge = Arc::new([1u8; BLOCK_BYTES - 8]);
        assert!(Arc::is_pooled(&edge));
    }

    impl Abandonable for Tracked {
        unsafe fn abandon_in_place(this: NonNull<Self>) {
            // SAFETY: a valid value (the caller's contract).
            let t = unsafe { this.as_ref() };
            t.drops.set(t.drops.get() + 100);
        }
    }

    #[test]
    fn abandoning_mirrors_single_threaded() {
        let _l = TEST_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        let before = TEST_POOL.stats();
        let drops = Rc::new(Cell::new(0));
        let a = Arc::new(Tracked {
            id: 1,
            drops: drops.clone(),
        });
        let b = a.clone();
        // Not the last handle: dropped (count − 1), the value untouched.
        b.abandon();
        assert_eq!(Arc::strong_count(&a), 1);
        assert_eq!(drops.get(), 0);
        // The last: the value is abandoned, not dropped, and its block stays taken.
        a.abandon();
        assert_eq!(drops.get(), 100);
        assert_eq!(TEST_POOL.stats().in_use, before.in_use + 1);
    }

    #[test]
    fn blocks_are_given_back_from_another_thread_s_values() {
        // Handles are not Send, but different threads use the one pool at once.
        let _l = TEST_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        let before = TEST_POOL.stats();
        std::thread::scope(|s| {
            for t in 0..4u64 {
                s.spawn(move || {
                    for i in 0..2000u64 {
                        let a = Arc::new((t, i));
                        let b = a.clone();
                        assert_eq!(*b, (t, i));
                    }
                });
            }
        });
        let after = TEST_POOL.stats();
        assert_eq!(after.in_use, before.in_use);
        assert_eq!(
            after.pooled + after.heap_exhausted,
            before.pooled + before.heap_exhausted + 8000
        );
    }

    #[test]
    fn the_per_sample_state_of_iceoryx2_fits_a_block() {
        // ChunkMutInnerSharedState: a policy handle and three 8-byte atomics.
        assert_eq!(size_of::<PooledArc<u8>>(), 8);
        assert!(fits::<(PooledArc<u8>, AtomicU64, AtomicU64, AtomicU64)>());
    }

    #[derive(Debug)]
    struct Plain;
    impl Abandonable for Plain {
        unsafe fn abandon_in_place(_: NonNull<Self>) {}
    }

    fn same<A: 'static, B: 'static>() -> bool {
        TypeId::of::<A>() == TypeId::of::<B>()
    }

    #[test]
    fn the_service_is_ipc_service_but_for_the_policy() {
        use iceoryx2::service::Service as S;
        type Ipc = iceoryx2::service::ipc::Service;
        type Our = super::Service;
        assert!(same::<<Ipc as S>::StaticStorage, <Our as S>::StaticStorage>());
        assert!(same::<
            <Ipc as S>::ConfigSerializer,
            <Our as S>::ConfigSerializer,
        >());
        assert!(same::<
            <Ipc as S>::PersistentDynamicStorage<u64>,
            <Our as S>::PersistentDynamicStorage<u64>,
        >());
        assert!(same::<<Ipc as S>::Bag, <Our as S>::Bag>());
        assert!(same::<
            <Ipc as S>::DynamicStorage<u64>,
            <Our as S>::DynamicStorage<u64>,
        >());
        assert!(same::<
            <Ipc as S>::ServiceNameHasher,
            <Our as S>::ServiceNameHasher,
        >());
        assert!(same::<<Ipc as S>::SharedMemory, <Our as S>::SharedMemory>());
        assert!(same::<
            <Ipc as S>::ResizableSharedMemory,
            <Our as S>::ResizableSharedMemory,
        >());
        assert!(same::<<Ipc as S>::Connection, <Our as S>::Connection>());
        assert!(same::<<Ipc as S>::Event, <Our as S>::Event>());
        assert!(same::<<Ipc as S>::Monitoring, <Our as S>::Monitoring>());
        assert!(same::<<Ipc as S>::Reactor, <Our as S>::Reactor>());
        assert!(same::<
            <Ipc as S>::BlackboardMgmt<u64>,
            <Our as S>::BlackboardMgmt<u64>,
        >());
        assert!(same::<
            <Ipc as S>::BlackboardPayload,
            <Our as S>::BlackboardPayload,
        >());
        assert!(same::<<Ipc as S>::UniqueId, <Our as S>::UniqueId>());
        assert!(!same::<
            <Ipc as S>::ArcThreadSafetyPolicy<Plain>,
            <Our as S>::ArcThreadSafetyPolicy<Plain>,
        >());
        assert!(same::<
            <Our as S>::ArcThreadSafetyPolicy<Plain>,
            PooledArc<Plain>,
        >());
    }
}
