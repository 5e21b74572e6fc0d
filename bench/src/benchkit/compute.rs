//! Compute time of one controller step, measured in process: each
//! `ArmLaw::update` is timed alone (two `CLOCK_MONOTONIC` reads around it)
//! into a preallocated histogram, in closed loop with the simulated robot
//! of the paper scenario, so the law sees realistic, evolving states (the
//! plant step between two timed updates is not timed). The thread runs
//! with the controller's real-time set-up (pinned, `SCHED_FIFO`).
//!
//! The timer floor (two back-to-back clock reads) is measured the same
//! way and reported beside it: it is included in every step time.
//!
//! A bench follows either the scenario's built-in sinusoid (`update`) or,
//! with [`Reference::Trajectory`], the same motion received as
//! `omm::Trajectory.v1` messages (64 knots 0.25 s apart, with rates and
//! accelerations): each timed step is then what the controller's loop does
//! with a trajectory in force — `Follower::advance`, `Follower::sample` and
//! `update_with`. The next message is offered, untimed, before the one in
//! force runs out (in the controller that happens on the receipt of a
//! message, not every cycle).

use super::hist::{new_hist, Hist};
use omm_controller::trajectory::{Follower, TrajLimits};
use omm_controller::{ArmLaw, LawConfig};
use omm_plant::{Actuation, SimPlant};
use omm_shared::abi::{Trajectory, TRAJ_FLAG_QD, TRAJ_FLAG_QDD, TRAJ_MAX_POINTS};
use omm_shared::ipc::monotonic_ns;
use omm_shared::rt;
use omm_shared::scenario::Trajectory as DesiredTrajectory;
use omm_shared::scenario::{ControllerKind, Scenario};
use std::hint::black_box;

/// Simulated seconds run before timing (the state of a settled run).
const SETTLE_STEPS: usize = 2_000;

/// Knot spacing of the trajectory messages [ns].
const KNOT_NS: u64 = 250_000_000;

/// Where a bench's desired state comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Reference {
    /// The scenario's sinusoid, evaluated by `ArmLaw::update`.
    Sinusoid,
    /// The same motion as `omm::Trajectory.v1` messages, through the follower.
    Trajectory,
}

/// The follower of a [`Reference::Trajectory`] bench and its next message.
struct Feed {
    follower: Follower,
    reference: DesiredTrajectory,
    msg: Box<Trajectory>,
    /// Start of the message in force [ns].
    start_ns: u64,
    seq: u64,
}

impl Feed {
    fn new(reference: DesiredTrajectory, t_ns: u64, q: &[f64; 6]) -> Result<Self, String> {
        // Limits wide enough for the paper's motion and its start off the
        // reference (the robot starts up to 2 m and 1 rad away); the
        // checks still run.
        let mut follower = Follower::new(TrajLimits {
            position_min: [-100.0; 6],
            position_max: [100.0; 6],
            max_rate: [100.0; 6],
            max_jump: [0.5; 6],
        });
        follower.hold_at(q, t_ns);
        let mut f = Self {
            follower,
            reference,
            msg: Box::new(Trajectory::zeroed()),
            start_ns: t_ns,
            seq: 0,
        };
        // The first message starts from the measured pose (the robot
        // starts off the reference), at rest.
        f.offer(t_ns, Some(q))?;
        f.follower.advance(t_ns);
        f.check()?;
        Ok(f)
    }

    /// Offers the message of the reference from `start_ns` on; its first
    /// knot at `first` (at rest) when given.
    fn offer(&mut self, start_ns: u64, first: Option<&[f64; 6]>) -> Result<(), String> {
        self.seq += 1;
        let m = &mut *self.msg;
        m.seq = self.seq;
        m.start_time_ns = start_ns;
        m.n_points = TRAJ_MAX_POINTS as u32;
        m.flags = TRAJ_FLAG_QD | TRAJ_FLAG_QDD;
        for k in 0..TRAJ_MAX_POINTS {
            let dt = k as u64 * KNOT_NS;
            let d = self.reference.eval((start_ns + dt) as f64 * 1e-9);
            m.time_from_start_ns[k] = dt;
            m.q[k] = d.q;
            m.qd[k] = d.qd;
            m.qdd[k] = d.qdd;
        }
        if let Some(q) = first {
            m.q[0] = *q;
            m.qd[0] = [0.0; 6];
            m.qdd[0] = [0.0; 6];
        }
        self.follower
            .offer(m, start_ns)
            .map_err(|r| format!("trajectory message {} refused (reason {r})", m.seq))?;
        self.start_ns = start_ns;
        Ok(())
    }

    /// Keeps a message in force at `t_ns`: the next one starts a knot
    /// before the current one ends (untimed).
    fn refill(&mut self, t_ns: u64) -> Result<(), String> {
        let end = self.start_ns + (TRAJ_MAX_POINTS as u64 - 1) * KNOT_NS;
        if t_ns + 2 * KNOT_NS >= end {
            self.offer(t_ns, None)?;
        }
        self.check()
    }

    /// An error when the follower refused a message when splicing it.
    fn check(&self) -> Result<(), String> {
        let c = self.follower.counters();
        let refused: u64 = c.refused.iter().sum();
        if refused > 0 {
            return Err(format!(
                "the follower refused {refused} trajectory message(s), last reason {}",
                c.last_refusal
            ));
        }
        Ok(())
    }
}

/// A law in closed loop with the simulator.
pub struct StepBench {
    /// `ahc` or `ctc`.
    pub kind: ControllerKind,
    /// RBF node count (AHC).
    pub nodes: usize,
    /// Where the desired state comes from.
    pub reference: Reference,
    law: ArmLaw,
    plant: SimPlant,
    feed: Option<Feed>,
    steps: u64,
}

impl std::fmt::Debug for StepBench {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StepBench")
            .field("kind", &self.kind.name())
            .field("nodes", &self.nodes)
            .field("reference", &self.reference)
            .field("steps", &self.steps)
            .finish()
    }
}

impl StepBench {
    /// The paper scenario with `nodes` RBF nodes, following `reference`,
    /// settled for 2 s.
    pub fn new(kind: ControllerKind, nodes: usize, reference: Reference) -> Result<Self, String> {
        let mut s = Scenario::paper();
        s.controller.rbf.nodes = nodes;
        let cfg = LawConfig::new(kind, &s.controller, &s.trajectory, s.period_s)
            .map_err(|e| format!("{} with {nodes} nodes: {e}", kind.name()))?;
        let law =
            ArmLaw::new(cfg).map_err(|e| format!("{} with {nodes} nodes: {e}", kind.name()))?;
        let plant = SimPlant::new(&s.plant, &s.initial, s.period_s)
            .map_err(|e| format!("simulator: {e}"))?;
        let feed = match reference {
            Reference::Sinusoid => None,
            Reference::Trajectory => {
                let st = plant.state();
                Some(Feed::new(s.trajectory, st.sim_time_ns, &st.q)?)
            }
        };
        let mut b = Self {
            kind,
            nodes,
            reference,
            law,
            plant,
            feed,
            steps: 0,
        };
        for _ in 0..SETTLE_STEPS {
            b.step()?;
        }
        Ok(b)
    }

    #[inline]
    fn step(&mut self) -> Result<u64, String> {
        let st = self.plant.state();
        let t = st.sim_time_ns as f64 * 1e-9;
        let (cmd, dt) = match self.feed.as_mut() {
            None => {
                let t0 = monotonic_ns();
                let cmd = black_box(self.law.update(black_box(&st), t));
                (cmd, monotonic_ns() - t0)
            }
            Some(f) => {
                f.refill(st.sim_time_ns)?;
                let t0 = monotonic_ns();
                f.follower.advance(black_box(st.sim_time_ns));
                let des = f.follower.sample(st.sim_time_ns);
                let cmd = black_box(self.law.update_with(black_box(&st), t, &des));
                (cmd, monotonic_ns() - t0)
            }
        };
        self.plant.step(&Actuation::from_command(&cmd));
        self.steps += 1;
        Ok(dt)
    }

    /// Times `n` steps into `h` (preallocated: no allocation while timing;
    /// a refused trajectory message, which the paper's motion never
    /// causes, ends the window with its reason).
    pub fn run(&mut self, n: usize, h: &mut Hist) -> Result<(), String> {
        for _ in 0..n {
            let dt = self.step()?;
            h.saturating_record(dt.max(1));
        }
        Ok(())
    }

    /// The current desired arm angles and the measured ones (tests).
    #[cfg(test)]
    fn arm_error(&self) -> [f64; 3] {
        let st = self.plant.state();
        let d = self
            .law
            .config()
            .trajectory
            .eval(st.sim_time_ns as f64 * 1e-9);
        [d.q[3] - st.q[3], d.q[4] - st.q[4], d.q[5] - st.q[5]]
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
            let mut warnings = report.warnings();
            for (b, h) in benches.iter_mut().zip(out.iter_mut()) {
                // Warm the caches and the branch predictors, untimed.
                let r = b.run(n.min(1000), &mut scratch).and_then(|_| b.run(n, h));
                if let Err(e) = r {
                    warnings.push(format!("{} {} nodes: {e}", b.kind.name(), b.nodes));
                }
            }
            timer_floor(n, floor);
            warnings
        })
        .join()
        .unwrap_or_else(|_| vec!["compute window panicked".into()])
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The trajectory-fed bench tracks the same motion as the sinusoid one:
    /// the messages carry the scenario's reference and the follower
    /// reproduces it, through several message hand-overs.
    #[test]
    fn trajectory_reference_tracks_the_sinusoid_motion() {
        let mut a = StepBench::new(ControllerKind::Ahc, 7, Reference::Sinusoid).unwrap();
        let mut b = StepBench::new(ControllerKind::Ahc, 7, Reference::Trajectory).unwrap();
        let mut h = new_hist();
        // 40 s: two and a half messages of 16 s.
        a.run(40_000, &mut h).unwrap();
        b.run(40_000, &mut h).unwrap();
        assert!(
            b.feed.as_ref().unwrap().seq >= 3,
            "messages were handed over"
        );
        let (ea, eb) = (a.arm_error(), b.arm_error());
        for i in 0..3 {
            assert!(ea[i].abs() < 0.2 && eb[i].abs() < 0.2, "{ea:?} {eb:?}");
            assert!((ea[i] - eb[i]).abs() < 0.05, "joint {i}: {ea:?} vs {eb:?}");
        }
    }
}
