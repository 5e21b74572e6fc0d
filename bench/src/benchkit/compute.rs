//! Compute time of one controller step, measured in process: each
//! `ArmLaw::update` is timed alone (two `CLOCK_MONOTONIC` reads around it)
//! into a preallocated histogram, in closed loop with the simulated robot
//! of the paper scenario, so the law sees realistic, evolving states (the
//! plant step between two timed updates is not timed). The thread runs
//! with the controller's real-time set-up (pinned, `SCHED_FIFO`).
//!
//! The timer floor (two back-to-back clock reads) is measured the same
//! way and reported beside it: it is included in every step time.

use super::hist::{new_hist, Hist};
use omm_controller::{ArmLaw, LawConfig};
use omm_plant::{Actuation, SimPlant};
use omm_shared::ipc::monotonic_ns;
use omm_shared::rt;
use omm_shared::scenario::{ControllerKind, Scenario};
use std::hint::black_box;

/// Simulated seconds run before timing (the state of a settled run).
const SETTLE_STEPS: usize = 2_000;

/// A law in closed loop with the simulator.
pub struct StepBench {
    /// `ahc` or `ctc`.
    pub kind: ControllerKind,
    /// RBF node count (AHC).
    pub nodes: usize,
    law: ArmLaw,
    plant: SimPlant,
    steps: u64,
}

impl std::fmt::Debug for StepBench {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StepBench")
            .field("kind", &self.kind.name())
            .field("nodes", &self.nodes)
            .field("steps", &self.steps)
            .finish()
    }
}

impl StepBench {
    /// The paper scenario with `nodes` RBF nodes, settled for 2 s.
    pub fn new(kind: ControllerKind, nodes: usize) -> Result<Self, String> {
        let mut s = Scenario::paper();
        s.controller.rbf.nodes = nodes;
        let cfg = LawConfig::new(kind, &s.controller, &s.trajectory, s.period_s)
            .map_err(|e| format!("{} with {nodes} nodes: {e}", kind.name()))?;
        let law =
            ArmLaw::new(cfg).map_err(|e| format!("{} with {nodes} nodes: {e}", kind.name()))?;
        let plant = SimPlant::new(&s.plant, &s.initial, s.period_s)
            .map_err(|e| format!("simulator: {e}"))?;
        let mut b = Self {
            kind,
            nodes,
            law,
            plant,
            steps: 0,
        };
        for _ in 0..SETTLE_STEPS {
            b.step();
        }
        Ok(b)
    }

    #[inline]
    fn step(&mut self) -> u64 {
        let st = self.plant.state();
        let t = st.sim_time_ns as f64 * 1e-9;
        let t0 = monotonic_ns();
        let cmd = black_box(self.law.update(black_box(&st), t));
        let t1 = monotonic_ns();
        self.plant.step(&Actuation::from_command(&cmd));
        self.steps += 1;
        t1 - t0
    }

    /// Times `n` steps into `h` (preallocated: no allocation while timing).
    pub fn run(&mut self, n: usize, h: &mut Hist) {
        for _ in 0..n {
            let dt = self.step();
            h.saturating_record(dt.max(1));
        }
    }
}

/// Times `n` back-to-back clock reads into `h`.
pub fn timer_floor(n: usize, h: &mut Hist) {
    for _ in 0..n {
        let t0 = monotonic_ns();
        let t1 = black_box(monotonic_ns());
        h.saturating_record((t1 - t0).max(1));
    }
}

/// One compute window: every bench runs `n` steps (and the timer floor
/// `n` reads) on a thread with the controller's real-time set-up.
/// `out[i]` receives bench `i`, `floor` the timer floor.
pub fn window(
    benches: &mut [StepBench],
    out: &mut [Hist],
    floor: &mut Hist,
    n: usize,
    priority: i32,
    cpu: Option<usize>,
) -> Vec<String> {
    std::thread::scope(|s| {
        s.spawn(|| {
            let report = rt::setup_thread(&rt::RtRequest {
                thread_name: Some("omm-bench-step".into()),
                lock_memory: true,
                priority,
                cpu,
                prefault_stack_kib: 256,
            });
            let mut scratch = new_hist();
            for (b, h) in benches.iter_mut().zip(out.iter_mut()) {
                // Warm the caches and the branch predictors, untimed.
                b.run(n.min(1000), &mut scratch);
                b.run(n, h);
            }
            timer_floor(n, floor);
            report.warnings()
        })
        .join()
        .unwrap_or_else(|_| vec!["compute window panicked".into()])
    })
}
