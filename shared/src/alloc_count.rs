//! An allocation-counting global allocator: the proof that the loop does not
//! allocate.
//!
//! The `omm-controller` and `omm-plant` binaries (and any bridge built on
//! the bridge runtime that wants the proof) install [`CountingAlloc`] as
//! their `#[global_allocator]` (always: the cost is one thread-local flag test per
//! allocation, plus two relaxed atomic adds while armed). The loop thread
//! calls [`arm`] after its warm-up and [`disarm`] when the loop ends; every
//! `alloc`, `alloc_zeroed` and `realloc` made **by an armed thread** is
//! counted (other threads, e.g. the interval-log writer, are not: they are
//! not the loop). [`counting_active`] checks that the allocator really is
//! installed, so a zero cannot come from a missing counter.

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

static COUNT: AtomicU64 = AtomicU64::new(0);
static BYTES: AtomicU64 = AtomicU64::new(0);

thread_local! {
    // Const-initialised, no destructor: reading it never allocates.
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

/// The system allocator, counting while the calling thread is armed.
#[derive(Debug, Default, Clone, Copy)]
pub struct CountingAlloc;

#[inline]
fn note(size: usize) {
    if ARMED.try_with(|a| a.get()).unwrap_or(false) {
        COUNT.fetch_add(1, Ordering::Relaxed);
        BYTES.fetch_add(size as u64, Ordering::Relaxed);
    }
}

// SAFETY: every call is forwarded unchanged to `System`.
unsafe impl GlobalAlloc for CountingAlloc {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: forwarded contract.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        note(layout.size());
        // SAFETY: forwarded contract.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        note(new_size);
        // SAFETY: forwarded contract.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded contract.
        unsafe { System.dealloc(ptr, layout) }
    }
}

/// Allocations counted so far.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize)]
pub struct AllocStats {
    /// Number of allocations (`alloc`, `alloc_zeroed`, `realloc`).
    pub count: u64,
    /// Bytes requested by them.
    pub bytes: u64,
}

/// Starts counting the calling thread's allocations. Real-time safe.
#[inline]
pub fn arm() {
    let _ = ARMED.try_with(|a| a.set(true));
}

/// Stops counting the calling thread's allocations. Real-time safe.
#[inline]
pub fn disarm() {
    let _ = ARMED.try_with(|a| a.set(false));
}

/// The totals (all armed threads, since start or [`reset`]).
pub fn stats() -> AllocStats {
    AllocStats {
        count: COUNT.load(Ordering::Relaxed),
        bytes: BYTES.load(Ordering::Relaxed),
    }
}

/// Zeroes the totals.
pub fn reset() {
    COUNT.store(0, Ordering::Relaxed);
    BYTES.store(0, Ordering::Relaxed);
}

/// True when [`CountingAlloc`] is the global allocator of this process:
/// one armed test allocation must be counted. Resets the totals.
pub fn counting_active() -> bool {
    reset();
    arm();
    let b = std::hint::black_box(Box::new([0u8; 64]));
    disarm();
    drop(b);
    let active = stats().count > 0;
    reset();
    active
}

/// The loop's allocation proof: arms the calling thread after `warmup`
/// cycles, and sums what armed threads allocate until [`LoopCounter::stop`].
/// Can be started again (a second run of the same loop keeps adding up).
#[derive(Debug, Clone, Copy, Default)]
pub struct LoopCounter {
    warmup: u64,
    cycles: u64,
    armed: bool,
    armed_cycles: u64,
    base: AllocStats,
    total: AllocStats,
}

impl LoopCounter {
    /// Arms after `warmup_cycles` cycles (warm-up covers the first sends
    /// after a peer connects, which set up the connection and allocate).
    pub fn new(warmup_cycles: u64) -> Self {
        Self {
            warmup: warmup_cycles,
            ..Self::default()
        }
    }

    /// Call once at the end of each cycle. Real-time safe.
    #[inline]
    pub fn cycle_done(&mut self) {
        self.cycles += 1;
        if self.armed {
            self.armed_cycles += 1;
        } else if self.cycles >= self.warmup {
            self.base = stats();
            arm();
            self.armed = true;
        }
    }

    /// Disarms and adds what was allocated since arming. Call when the loop
    /// ends, before anything that allocates.
    pub fn stop(&mut self) {
        if self.armed {
            disarm();
            self.armed = false;
            let now = stats();
            self.total.count += now.count.saturating_sub(self.base.count);
            self.total.bytes += now.bytes.saturating_sub(self.base.bytes);
        }
    }

    /// True while armed.
    pub fn armed(&self) -> bool {
        self.armed
    }

    /// Cycles completed while armed.
    pub fn armed_cycles(&self) -> u64 {
        self.armed_cycles
    }

    /// Allocations while armed (complete after [`LoopCounter::stop`]).
    pub fn total(&self) -> AllocStats {
        self.total
    }
}
