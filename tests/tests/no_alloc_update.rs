//! `ArmLaw::update` must not touch the heap: a counting global allocator
//! (this test binary only) over 10 000+ steps of AHC, CTC, TDE and AHC-TDE, with the
//! plant simulator in between (its step is real-time safe too), on the
//! paper scenario and on the realistic one (sensor and actuator models);
//! the same with the trajectory follower (`omm_controller::trajectory`)
//! checking, splicing and sampling received messages in the loop.

use omm_controller::trajectory::{Follower, TrajLimits};
use omm_controller::{ArmLaw, LawConfig};
use omm_plant::{Actuation, SimPlant};
use omm_shared::abi::Trajectory;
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

#[test]
fn trajectory_checks_splices_and_interpolation_allocate_nothing() {
    const MS: u64 = 1_000_000;
    let s = Scenario::paper();
    let cfg = LawConfig::new(
        ControllerKind::Ahc,
        &s.controller,
        &s.trajectory,
        s.period_s,
    )
    .unwrap();
    let mut law = ArmLaw::new(cfg).unwrap();
    let mut plant = SimPlant::new(&s.plant, &s.initial, s.period_s).unwrap();
    let mut f = Follower::new(TrajLimits {
        position_min: [-100.0; 6],
        position_max: [100.0; 6],
        max_rate: [2.0, 2.0, 2.0, 3.0, 3.0, 3.0],
        max_jump: [0.05; 6],
    });
    // Messages built before the loop: every 1000 steps one of 64 points
    // starting 500 ms later (spliced mid-motion), and a refused one (NaN).
    let q0 = s.initial.q;
    let msgs: Vec<(Trajectory, Trajectory)> = (0..12u64)
        .map(|k| {
            let mut m = Trajectory::zeroed();
            m.seq = 2 * k + 1;
            m.start_time_ns = (k * 1000 + 500) * MS;
            m.n_points = 64;
            for p in 0..64 {
                m.time_from_start_ns[p] = (500 + p as u64 * 50) * MS;
                let a = 0.2 * ((p as f64) * 0.1 + k as f64).sin();
                m.q[p] = q0.map(|x| x + a);
            }
            let mut bad = m;
            bad.seq = 2 * k + 2;
            bad.q[10][2] = f64::NAN;
            (m, bad)
        })
        .collect();
    let mut checksum = 0.0;
    let mut armed_once = false;
    ALLOCS.store(0, Ordering::SeqCst);
    arm(true);
    for step in 0..12_000u64 {
        let state = plant.state();
        let now = state.sim_time_ns;
        if !armed_once {
            f.hold_at(&state.q, now);
            armed_once = true;
        }
        if step % 1000 == 0 {
            let (good, bad) = &msgs[(step / 1000) as usize];
            let _ = f.offer(good, now);
            let _ = f.offer(bad, now);
        }
        f.advance(now);
        let des = f.sample(now);
        let cmd = law.update_with(&state, now as f64 * 1e-9, &des);
        checksum += cmd.arm_torque[0];
        plant.step(&Actuation::from_command(&cmd));
    }
    arm(false);
    let n = ALLOCS.load(Ordering::SeqCst);
    assert!(checksum.is_finite());
    assert_eq!(
        n, 0,
        "{n} heap allocations in 12 000 steps with trajectories"
    );
    let c = f.counters();
    assert_eq!(c.accepted, 12, "{c:?}");
    assert_eq!(c.refused_total(), 12, "{c:?}");
}
