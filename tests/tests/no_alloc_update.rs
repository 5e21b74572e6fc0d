//! `ArmLaw::update` must not touch the heap: a counting global allocator
//! (this test binary only) over 10 000+ steps of AHC, CTC and TDE, with the
//! plant simulator in between (its step is real-time safe too), on the
//! paper scenario and on the realistic one (sensor and actuator models).

use omm_controller::{ArmLaw, LawConfig};
use omm_plant::{Actuation, SimPlant};
use omm_shared::scenario::{ControllerKind, Scenario};
use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;

thread_local! {
    /// Counting is per thread: the test harness's own threads may allocate
    /// at any time and must not be blamed on the loop.
    static ARMED: Cell<bool> = const { Cell::new(false) };
}

fn armed() -> bool {
    ARMED.try_with(Cell::get).unwrap_or(false)
}

fn arm(on: bool) {
    ARMED.with(|a| a.set(on));
}
static ALLOCS: AtomicU64 = AtomicU64::new(0);

// SAFETY: forwards to the system allocator; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if armed() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if armed() {
            ALLOCS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn update_and_plant_step_allocate_nothing() {
    let realistic =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../config/realistic.toml");
    for (s, kind) in [
        Scenario::paper(),
        Scenario::from_toml_file(&realistic).unwrap(),
    ]
    .into_iter()
    .flat_map(|s| ControllerKind::ALL.map(|k| (s.clone(), k)))
    {
        let cfg = LawConfig::new(kind, &s.controller, &s.trajectory, s.period_s).unwrap();
        let mut law = ArmLaw::new(cfg).unwrap();
        let mut plant = SimPlant::new(&s.plant, &s.initial, s.period_s).unwrap();
        let mut checksum = 0.0;
        ALLOCS.store(0, Ordering::SeqCst);
        arm(true);
        for _ in 0..12_000 {
            let state = plant.state();
            let cmd = law.update(&state, state.sim_time_ns as f64 * 1e-9);
            checksum += cmd.arm_torque[0];
            plant.step(&Actuation::from_command(&cmd));
        }
        arm(false);
        let n = ALLOCS.load(Ordering::SeqCst);
        assert!(checksum.is_finite());
        assert_eq!(n, 0, "{kind:?}: {n} heap allocations in 12 000 steps");
    }
    // The counter works: an allocation while armed is seen.
    ALLOCS.store(0, Ordering::SeqCst);
    arm(true);
    let v: Vec<u8> = Vec::with_capacity(std::hint::black_box(64));
    arm(false);
    drop(v);
    assert_eq!(ALLOCS.load(Ordering::SeqCst), 1);
}
