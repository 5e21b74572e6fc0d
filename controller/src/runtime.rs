//! The control loop of `omm-controller`, independent of processes: the
//! clock and the IPC ports are traits, so the loop (timing, safety, command
//! stamping, status, measurements) runs in unit tests with a fake clock and
//! fake ports, and in the process with `CLOCK_MONOTONIC` and iceoryx2.
//!
//! * [`Controller::run_realtime`]: absolute deadlines every `period`
//!   (`sleep_until`), wake-up latency = actual wake − programmed deadline
//!   (as cyclictest measures it), missed periods skipped and counted as
//!   overruns (never a burst), the newest state each tick.
//! * [`Controller::run_paced`]: the plant/bridge's cycle is the clock. Wake
//!   on the state event and answer state k at once (`state_seq == k`); a
//!   period without a new state runs a cycle without one, so the realtime
//!   staleness rules apply (repeat while fresh, Hold once older than
//!   `state_timeout`).
//! * [`Controller::run_lockstep`]: wait for the state event (bounded by the
//!   lockstep timeout, in short slices so a stop request is seen), answer
//!   state k with a command whose `state_seq == k`.
//! * Trajectory time is the used state's `sim_time_ns` in every mode.
//! * Overruns (realtime only: the other modes do not own the clock) follow
//!   the one definition of [`omm_shared::rt::Pacer`].
//! * The reference: the scenario's trajectory, or (after
//!   [`Controller::follow_trajectories`]) the received `omm::Trajectory.v1`
//!   messages, taken from the ports at the start of each cycle (at most 16)
//!   and followed by [`crate::trajectory::Follower`].
//! * Each cycle: [`Safety::tick`] decides Run or Hold; Run with a new state
//!   runs [`ArmLaw::update`]; Run without a new state (the state is still
//!   fresh) repeats the last Run command with a new seq and stamp; Hold
//!   publishes mode 1 with zero rates and torques and `state_seq` = last seen.
//!
//! Real-time safe after construction: the run methods allocate nothing,
//! take no lock, format and log nothing (checked by the counting allocator
//! over ≥ 20 000 cycles with IPC in `tests/tests/controller_process.rs`).

use crate::config::Reference;
use crate::law::ArmLaw;
use crate::recorder::CycleRecorder;
use crate::safety::{Safety, SafetyConfig, SafetyCounters};
use crate::trajectory::{Follower, TrajCounters, TrajLimits};
use omm_shared::abi::{
    qos, Command, ControllerStatus, PlantState, Trajectory, CONTROLLER_AHC, CONTROLLER_CTC,
    CONTROLLER_TDE, HOLD_NON_FINITE, HOLD_SHUTDOWN, MODE_HOLD, REFERENCE_SCENARIO,
    REFERENCE_TRAJECTORY, TRAJ_REFUSED_NOT_FOLLOWING,
};
use omm_shared::alloc_count::{AllocStats, LoopCounter};
use omm_shared::ipc::{self, Receiver, Sender};
use omm_shared::latency::{IntervalLog, IntervalLogStats, LatencyHistogram, Percentiles};
use omm_shared::record::{self as rec, ControllerCycle};
use omm_shared::rt::Pacer;
use omm_shared::scenario::ControllerKind;
use omm_shared::scenario::Desired;
use omm_shared::stages::{StageSummary, StageTimer};
use omm_shared::trajlog::{Row, Tracking, TrackingAcc};
use serde::Serialize;
use std::time::Duration;

/// The loop's view of IPC.
pub trait Ports {
    /// The newest state received since the last call (older ones dropped).
    /// Real-time safe.
    fn newest_state(&mut self) -> Option<PlantState>;
    /// Waits up to `timeout_ns` for a state event; true if one arrived
    /// (its events are then consumed).
    /// Real-time safe.
    fn wait_state(&mut self, timeout_ns: u64) -> bool;
    /// Consumes pending state events without waiting (realtime mode, which
    /// does not wait on them). Real-time safe.
    fn drain_state_events(&mut self) {}
    /// Publishes a command; false on failure. Real-time safe.
    fn send_command(&mut self, c: &Command) -> bool;
    /// Leaves (or publishes) a status sample; false on failure. Real-time safe.
    fn send_status(&mut self, s: &ControllerStatus) -> bool;
    /// The oldest trajectory message not yet taken, if any. Real-time safe.
    fn next_trajectory(&mut self) -> Option<Trajectory> {
        None
    }
}

/// The loop's clock.
pub trait Clock {
    /// `CLOCK_MONOTONIC` now [ns]. Real-time safe.
    fn now_ns(&mut self) -> u64;
    /// Sleeps until the absolute instant `abs_ns`. Real-time safe.
    fn sleep_until(&mut self, abs_ns: u64);
}

/// `CLOCK_MONOTONIC` and `clock_nanosleep(TIMER_ABSTIME)`.
#[derive(Debug, Clone, Copy, Default)]
pub struct MonotonicClock;

impl Clock for MonotonicClock {
    #[inline]
    fn now_ns(&mut self) -> u64 {
        ipc::monotonic_ns()
    }
    #[inline]
    fn sleep_until(&mut self, abs_ns: u64) {
        omm_shared::rt::sleep_until(abs_ns)
    }
}

/// iceoryx2 ports: state subscriber, command publisher, trajectory
/// subscriber, and the status snapshot slot (published by the telemetry
/// thread, [`crate::telemetry`]).
#[derive(Debug)]
pub struct IpcPorts {
    /// `omm/<robot>/state`.
    pub state: Receiver<PlantState>,
    /// `omm/<robot>/command` (the single publisher).
    pub command: Sender<Command>,
    /// The snapshot slot the telemetry thread publishes `omm/<robot>/status` from.
    pub status: std::sync::Arc<crate::telemetry::StatusSlot>,
    /// `omm/<robot>/trajectory` (None: no trajectory subscriber).
    pub trajectory: Option<Receiver<Trajectory>>,
}

impl Ports for IpcPorts {
    #[inline]
    fn newest_state(&mut self) -> Option<PlantState> {
        self.state.newest()
    }
    #[inline]
    fn wait_state(&mut self, timeout_ns: u64) -> bool {
        self.state.wait(Duration::from_nanos(timeout_ns))
    }
    #[inline]
    fn drain_state_events(&mut self) {
        self.state.drain_events();
    }
    #[inline]
    fn send_command(&mut self, c: &Command) -> bool {
        self.command.send(c).is_ok()
    }
    #[inline]
    fn send_status(&mut self, s: &ControllerStatus) -> bool {
        self.status.write(s);
        true
    }
    #[inline]
    fn next_trajectory(&mut self) -> Option<Trajectory> {
        let rx = self.trajectory.as_ref()?;
        let m = rx.next();
        if m.is_some() {
            // The sender notifies after each send: consume those events.
            rx.drain_events();
        }
        m
    }
}

/// Timing mode of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LoopMode {
    /// Absolute deadlines, newest state each tick.
    Realtime,
    /// Wake on each state; a period without one is a cycle without a state
    /// (realtime staleness rules).
    Paced,
    /// Wake on each state; wait up to the lockstep timeout.
    Lockstep,
}

/// Parameters of the loop (built from the configuration before the loop).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoopConfig {
    /// Timing mode.
    pub mode: LoopMode,
    /// Period [ns].
    pub period_ns: u64,
    /// `valid_until_ns − stamp_ns` [ns].
    pub command_validity_ns: u64,
    /// Lockstep: longest wait for a state before a Hold cycle [ns].
    pub lockstep_timeout_ns: u64,
    /// Status snapshot every N cycles (≥ 1; the process uses 1, its telemetry
    /// thread publishes at `status_rate_hz`).
    pub status_every: u32,
    /// Realtime: cycles to run; lockstep: states to answer; paced: states to
    /// answer, and at most this many periods of wall time after the first
    /// state. `None` = until stopped.
    pub max_periods: Option<u64>,
    /// Cycles before the allocation counter is armed.
    pub alloc_warmup_cycles: u64,
    /// Log every N-th new state (≥ 1).
    pub log_every: u32,
    /// Rows the trajectory log keeps (the last ones).
    pub log_rows: usize,
    /// Start of the tracking-statistics window [s] of trajectory time.
    pub settle_s: f64,
}

/// Longest single wait in lockstep mode, so that a stop request is noticed
/// even when the signal went to another thread [ns].
pub const LOCKSTEP_WAIT_SLICE_NS: u64 = 20_000_000;

/// Index of each metric in the interval log.
pub mod metric {
    /// Wake-up latency (realtime).
    pub const WAKE: usize = 0;
    /// Wake-to-wake period.
    pub const PERIOD: usize = 1;
    /// State read → command published.
    pub const COMPUTE: usize = 2;
    /// `now − state.stamp_ns` at use.
    pub const STATE_AGE: usize = 3;
    /// Tags, in index order.
    pub const TAGS: [&str; 4] = ["wake", "period", "compute", "state_age"];
}

/// The stages of a cycle ([`StageTimer`], `"stages"` in `summary.json`).
pub mod stage {
    /// Taking the newest state from the subscriber.
    pub const RECEIVE: usize = 0;
    /// [`crate::safety::Safety::tick`]: staleness, limits, re-arming.
    pub const CHECKS: usize = 1;
    /// Trajectory messages taken and the desired state sampled.
    pub const TRAJECTORY: usize = 2;
    /// The law's step (`ArmLaw::update_with`).
    pub const LAW: usize = 3;
    /// The command stamped and sent (send + notify).
    pub const PUBLISH: usize = 4;
    /// Histograms, tracking statistics and the flight recorder's copy.
    pub const RECORD: usize = 5;
    /// Realtime: the state events consumed after the command went out.
    pub const EVENTS: usize = 6;
    /// Status snapshot, interval-log tick, allocation counter.
    pub const STATUS: usize = 7;
    /// Names, in index order.
    pub const NAMES: [&str; 8] = [
        "receive",
        "checks",
        "trajectory",
        "law",
        "publish",
        "record",
        "events",
        "status",
    ];
}

/// The four latency histograms.
#[derive(Debug, Clone, Default)]
pub struct Histograms {
    /// Wake-up latency: actual wake − programmed deadline (realtime only).
    pub wake: LatencyHistogram,
    /// Actual wake-to-wake period.
    pub period: LatencyHistogram,
    /// State read → command published.
    pub compute: LatencyHistogram,
    /// Age of the state at use: `now − stamp_ns`.
    pub state_age: LatencyHistogram,
}

impl Histograms {
    /// Allocates all four. Not real-time safe.
    pub fn new() -> Self {
        Self::default()
    }

    /// Named, in the order of [`metric::TAGS`].
    pub fn named(&self) -> [(&'static str, &LatencyHistogram); 4] {
        [
            ("wake", &self.wake),
            ("period", &self.period),
            ("compute", &self.compute),
            ("state_age", &self.state_age),
        ]
    }
}

/// Percentiles of the four histograms, for `summary.json`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub struct LatencySummary {
    /// Wake-up latency.
    pub wake: Percentiles,
    /// Period.
    pub period: Percentiles,
    /// Compute time.
    pub compute: Percentiles,
    /// State age at use.
    pub state_age: Percentiles,
}

/// A ring of the last `cap` trajectory rows, preallocated.
#[derive(Debug, Clone)]
pub struct TrajRing {
    rows: Vec<Row>,
    cap: usize,
    head: usize,
    overwritten: u64,
}

impl TrajRing {
    /// Preallocates `cap` (≥ 1) rows. Not real-time safe.
    pub fn new(cap: usize) -> Self {
        let cap = cap.max(1);
        Self {
            rows: Vec::with_capacity(cap),
            cap,
            head: 0,
            overwritten: 0,
        }
    }

    /// Appends a row, overwriting the oldest when full. Real-time safe
    /// (never grows past the preallocated capacity).
    #[inline]
    pub fn push(&mut self, r: Row) {
        if self.rows.len() < self.cap {
            self.rows.push(r);
        } else {
            self.rows[self.head] = r;
            self.head = (self.head + 1) % self.cap;
            self.overwritten += 1;
        }
    }

    /// Rows in time order. Not real-time safe.
    pub fn to_vec(&self) -> Vec<Row> {
        let mut v = Vec::with_capacity(self.rows.len());
        v.extend_from_slice(&self.rows[self.head..]);
        v.extend_from_slice(&self.rows[..self.head]);
        v
    }

    /// Rows dropped because the ring was full.
    pub fn overwritten(&self) -> u64 {
        self.overwritten
    }

    /// Rows held.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// True when empty.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }
}

/// Why a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The configured duration elapsed.
    Duration,
    /// SIGINT/SIGTERM (or a stop request).
    Signal,
}

/// Loop counters.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
pub struct LoopStats {
    /// Loop cycles (realtime: ticks; lockstep: states answered + timeouts).
    pub cycles: u64,
    /// Missed periods, skipped (realtime).
    pub overruns: u64,
    /// Cycles that published Hold.
    pub hold_cycles: u64,
    /// Cycles that published Run.
    pub run_cycles: u64,
    /// Run cycles computed from a new state.
    pub law_updates: u64,
    /// Run cycles that repeated the last command (no new state yet, not stale).
    pub repeated_commands: u64,
    /// Lockstep: waits that ended without a state.
    pub lockstep_timeouts: u64,
    /// Paced: periods that passed without a new state (each ran a cycle
    /// without one: repeat while fresh, then Hold).
    pub paced_missed_states: u64,
    /// Law outputs that were not finite (turned into Hold).
    pub law_faults: u64,
    /// Commands published (including the final Hold).
    pub commands_sent: u64,
    /// Failed command sends.
    pub command_send_errors: u64,
    /// Status samples published.
    pub status_sent: u64,
    /// Failed status sends.
    pub status_send_errors: u64,
    /// Cycles run with the allocation counter armed.
    pub armed_cycles: u64,
}

/// [`Tracking`] for `summary.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TrackingSummary {
    /// RMS of each error component `q_d − q` over `t ≥ settle_s`.
    pub rms_after_settle: [f64; 6],
    /// Max `|q_d − q|` of each component over `t ≥ settle_s`.
    pub max_after_settle: [f64; 6],
    /// Window start [s] of trajectory time.
    pub settle_s: f64,
    /// Samples in the window.
    pub samples: u64,
}

impl From<Tracking> for TrackingSummary {
    fn from(t: Tracking) -> Self {
        Self {
            rms_after_settle: t.rms_after_settle,
            max_after_settle: t.max_after_settle,
            settle_s: t.settle_s,
            samples: t.samples,
        }
    }
}

/// Everything a run measured (for `summary.json`).
#[derive(Debug, Clone, Serialize)]
pub struct RunReport {
    /// Why the run ended.
    pub stop: StopReason,
    /// Loop counters.
    #[serde(flatten)]
    pub stats: LoopStats,
    /// Safety counters.
    pub faults: u64,
    /// States skipped because newest wins.
    pub seq_gaps: u64,
    /// New states received.
    pub states_received: u64,
    /// Times the peer's seq went down (peer restarted).
    pub seq_resets: u64,
    /// Allocations of the loop thread while armed.
    pub loop_allocations: AllocStats,
    /// Tracking statistics over Run cycles with a new state, `t ≥ settle_s`.
    pub tracking: TrackingSummary,
    /// Latency percentiles [ns].
    pub latency_ns: LatencySummary,
    /// Values above 60 s that saturated, per histogram (wake, period, compute, state_age).
    pub latency_saturated: [u64; 4],
    /// Trajectory time of the first and last state used [s].
    pub sim_time_s: [f64; 2],
    /// Wall time of the loop [s].
    pub wall_s: f64,
    /// Trajectory-log rows dropped because the ring was full.
    pub log_rows_overwritten: u64,
    /// The reference followed and the trajectory messages handled.
    pub reference: ReferenceSummary,
    /// Per-stage timing of the cycles [ns]: the stages' means add up to
    /// the mean cycle work.
    pub stages: StageSummary,
}

/// The reference of a run, for `summary.json`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ReferenceSummary {
    /// `"scenario"` or `"trajectory"`.
    pub kind: &'static str,
    /// Seq of the trajectory message in force at the end, 0 = none.
    pub active_seq: u64,
    /// Messages waiting for their start at the end.
    pub pending: usize,
    /// Trajectory time [s] of the first splice (the motion's start), null before any.
    pub first_splice_s: Option<f64>,
    /// Accepted / refused counts.
    #[serde(flatten)]
    pub counters: TrajCounters,
}

/// The control loop: law, safety, measurements, and the ports it talks through.
pub struct Controller<P: Ports, C: Clock> {
    ports: P,
    clock: C,
    cfg: LoopConfig,
    law: ArmLaw,
    safety: Safety,
    hist: Histograms,
    hlog: Option<IntervalLog>,
    log: TrajRing,
    tracking: TrackingAcc,
    stats: LoopStats,
    status: ControllerStatus,
    controller_code: u32,
    cmd_seq: u64,
    last_run: Command,
    last_mode: u32,
    last_reason: u32,
    last_error: [f64; 6],
    prev_wake_ns: Option<u64>,
    fresh_count: u64,
    compute_last: u64,
    compute_max: u64,
    wake_max: u64,
    alloc: LoopCounter,
    first_sim_s: Option<f64>,
    last_sim_s: f64,
    loop_start_ns: u64,
    loop_end_ns: u64,
    stop_reason: StopReason,
    reference: Reference,
    follower: Follower,
    /// The flight recorder (None: off).
    rec: Option<CycleRecorder>,
    wake_latency_last: u64,
    wake_last_ns: u64,
    /// Per-stage timing of the cycle.
    stages: StageTimer<8>,
    /// Where the open cycle's work began (its receive).
    cycle_begin_ns: u64,
}

impl<P: Ports, C: Clock> std::fmt::Debug for Controller<P, C> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Controller")
            .field("cfg", &self.cfg)
            .field("stats", &self.stats)
            .finish()
    }
}

impl<P: Ports, C: Clock> Controller<P, C> {
    /// Builds the loop: every buffer is allocated here. `hlog` is the
    /// interval log (created by the caller before real-time set-up).
    /// Not real-time safe.
    pub fn new(
        ports: P,
        clock: C,
        cfg: LoopConfig,
        law: ArmLaw,
        safety: SafetyConfig,
        hlog: Option<IntervalLog>,
    ) -> Self {
        let controller_code = match law.kind() {
            ControllerKind::Ahc => CONTROLLER_AHC,
            ControllerKind::Ctc => CONTROLLER_CTC,
            ControllerKind::Tde => CONTROLLER_TDE,
        };
        let cfg = LoopConfig {
            status_every: cfg.status_every.max(1),
            log_every: cfg.log_every.max(1),
            period_ns: cfg.period_ns.max(1),
            ..cfg
        };
        Self {
            ports,
            clock,
            law,
            safety: Safety::new(safety),
            hist: Histograms::new(),
            hlog,
            log: TrajRing::new(cfg.log_rows),
            tracking: TrackingAcc::new(cfg.settle_s),
            stats: LoopStats::default(),
            status: ControllerStatus {
                controller: controller_code,
                mode: MODE_HOLD,
                ..ControllerStatus::zeroed()
            },
            controller_code,
            cmd_seq: 0,
            last_run: Command::zeroed(),
            last_mode: MODE_HOLD,
            last_reason: 0,
            last_error: [0.0; 6],
            prev_wake_ns: None,
            fresh_count: 0,
            compute_last: 0,
            compute_max: 0,
            wake_max: 0,
            alloc: LoopCounter::new(cfg.alloc_warmup_cycles),
            first_sim_s: None,
            last_sim_s: 0.0,
            loop_start_ns: 0,
            loop_end_ns: 0,
            stop_reason: StopReason::Signal,
            reference: Reference::Scenario,
            follower: Follower::new(TrajLimits {
                position_min: [f64::NEG_INFINITY; 6],
                position_max: [f64::INFINITY; 6],
                max_rate: [f64::INFINITY; 6],
                max_jump: [0.0; 6],
            }),
            rec: None,
            wake_latency_last: 0,
            wake_last_ns: 0,
            stages: StageTimer::new(stage::NAMES),
            cycle_begin_ns: 0,
            cfg,
        }
    }

    /// Records every cycle and trajectory message into `r` from now on.
    /// Call before the loop.
    pub fn set_recorder(&mut self, r: CycleRecorder) {
        self.rec = Some(r);
    }

    /// The flight recorder, if on.
    pub fn recorder(&self) -> Option<&CycleRecorder> {
        self.rec.as_ref()
    }

    /// Follows `omm/<robot>/trajectory` messages checked against `limits`
    /// instead of the scenario's trajectory (`--reference trajectory`).
    /// Not real-time safe (allocates the follower); call before the loop.
    pub fn follow_trajectories(&mut self, limits: TrajLimits) {
        self.reference = Reference::Trajectory;
        self.follower = Follower::new(limits);
    }

    /// The trajectory follower.
    pub fn follower(&self) -> &Follower {
        &self.follower
    }

    /// Takes the received trajectory messages (at most the subscriber
    /// buffer per cycle) and splices those that are due, at the trajectory
    /// time of the last state. Following the scenario, each message is
    /// refused (`TRAJ_REFUSED_NOT_FOLLOWING`). Before the first arming
    /// the messages stay queued in the subscriber.
    ///
    /// Real-time safe: no allocation.
    fn poll_trajectories(&mut self, last: Option<&PlantState>) {
        let Some(s) = last else { return };
        let now = s.sim_time_ns;
        match self.reference {
            Reference::Scenario => {
                for _ in 0..qos::TRAJECTORY_SUBSCRIBER_BUFFER {
                    let Some(m) = self.ports.next_trajectory() else {
                        break;
                    };
                    self.follower.refuse(m.seq, TRAJ_REFUSED_NOT_FOLLOWING);
                    if let Some(r) = self.rec.as_mut() {
                        r.trajectory(&m, TRAJ_REFUSED_NOT_FOLLOWING);
                    }
                }
            }
            Reference::Trajectory => {
                if !self.follower.is_armed() {
                    return;
                }
                for _ in 0..qos::TRAJECTORY_SUBSCRIBER_BUFFER {
                    let Some(m) = self.ports.next_trajectory() else {
                        break;
                    };
                    let outcome = self.follower.offer(&m, now).err().unwrap_or(0);
                    if let Some(r) = self.rec.as_mut() {
                        r.trajectory(&m, outcome);
                    }
                }
                self.follower.advance(now);
            }
        }
    }

    /// The desired state of the reference in force at the state's time.
    /// Real-time safe.
    #[inline]
    fn desired(&self, s: &PlantState) -> Desired {
        match self.reference {
            Reference::Scenario => self
                .law
                .config()
                .trajectory
                .eval(s.sim_time_ns as f64 * 1e-9),
            // Not armed yet: no desired motion, report the measured pose.
            Reference::Trajectory if !self.follower.is_armed() => Desired {
                q: s.q,
                ..Desired::default()
            },
            Reference::Trajectory => self.follower.sample(s.sim_time_ns),
        }
    }

    /// One law step from `s` with the desired state of the reference in
    /// force; following trajectories, the first step holds the measured pose.
    /// Real-time safe.
    #[inline]
    fn law_step(&mut self, s: &PlantState) -> Command {
        if self.reference == Reference::Trajectory && !self.follower.is_armed() {
            self.follower.hold_at(&s.q, s.sim_time_ns);
            self.poll_trajectories(Some(s));
        }
        let des = self.desired(s);
        self.lap(stage::TRAJECTORY);
        self.law.update_with(s, s.sim_time_ns as f64 * 1e-9, &des)
    }

    /// Ends stage `i` now; returns the instant. Real-time safe.
    #[inline]
    fn lap(&mut self, i: usize) -> u64 {
        let t = self.clock.now_ns();
        self.stages.lap(i, t);
        t
    }

    /// Starts a cycle's work at `t_ns` (before its receive). Real-time safe.
    #[inline]
    fn begin_cycle(&mut self, t_ns: u64) {
        self.stages.begin(t_ns);
        self.cycle_begin_ns = t_ns;
    }

    /// The per-stage timing.
    pub fn stages(&self) -> &StageTimer<8> {
        &self.stages
    }

    /// The ports (tests inspect fakes through it).
    pub fn ports(&self) -> &P {
        &self.ports
    }

    /// Mutable ports.
    pub fn ports_mut(&mut self) -> &mut P {
        &mut self.ports
    }

    /// The clock.
    pub fn clock_mut(&mut self) -> &mut C {
        &mut self.clock
    }

    /// The law.
    pub fn law(&self) -> &ArmLaw {
        &self.law
    }

    /// Loop counters so far.
    pub fn stats(&self) -> &LoopStats {
        &self.stats
    }

    /// Safety counters so far.
    pub fn safety_counters(&self) -> &SafetyCounters {
        self.safety.counters()
    }

    /// The histograms.
    pub fn histograms(&self) -> &Histograms {
        &self.hist
    }

    /// The trajectory log.
    pub fn trajectory(&self) -> &TrajRing {
        &self.log
    }

    #[inline]
    fn record(&mut self, metric: usize, ns: u64) {
        match metric {
            metric::WAKE => self.hist.wake.record(ns),
            metric::PERIOD => self.hist.period.record(ns),
            metric::COMPUTE => self.hist.compute.record(ns),
            _ => self.hist.state_age.record(ns),
        }
        if let Some(h) = self.hlog.as_mut() {
            h.record(metric, ns);
        }
    }

    #[inline]
    fn hold_command(&self) -> Command {
        Command {
            state_seq: self.safety.last_seq(),
            mode: MODE_HOLD,
            ..Command::zeroed()
        }
    }

    #[inline]
    fn publish(&mut self, mut c: Command, now_ns: u64) -> Command {
        self.cmd_seq += 1;
        c.seq = self.cmd_seq;
        c.stamp_ns = now_ns;
        c.valid_until_ns = now_ns.saturating_add(self.cfg.command_validity_ns);
        c._pad = 0;
        if self.ports.send_command(&c) {
            self.stats.commands_sent += 1;
        } else {
            self.stats.command_send_errors += 1;
        }
        self.last_mode = c.mode;
        c
    }

    #[inline]
    fn log_row(&mut self, s: &PlantState, t: f64, cmd: &Command, ran: bool) {
        if self.fresh_count % u64::from(self.cfg.log_every) != 1 % u64::from(self.cfg.log_every) {
            return;
        }
        let (q_des, error, w_norm) = if ran {
            let d = self.law.diagnostics();
            (d.desired.q, d.error, d.w_norm)
        } else {
            let d = self.desired(s);
            let e: [f64; 6] = core::array::from_fn(|i| d.q[i] - s.q[i]);
            (d.q, e, self.law.diagnostics().w_norm)
        };
        self.log.push(Row {
            t,
            q: s.q,
            q_des,
            error,
            wheel_rate: cmd.wheel_rate,
            arm_torque: cmd.arm_torque,
            w_norm,
        });
    }

    /// One control cycle: `t_read_ns` is when the state was read,
    /// `received` what was read. Decides, computes, publishes, measures.
    /// Returns the published command.
    ///
    /// Real-time safe: no allocation, no lock.
    pub fn cycle(&mut self, t_read_ns: u64, received: Option<PlantState>) -> Command {
        let v = self.safety.tick(t_read_ns, received.as_ref());
        let last = self.safety.last_state().copied();
        self.lap(stage::CHECKS);
        self.poll_trajectories(last.as_ref());
        let mut law_ran = false;
        let mut reason = v.hold_reason;
        let mut cmd = self.hold_command();
        let mut ran = false;
        let mut flags = 0;
        if v.run {
            if v.fresh {
                let s = last.unwrap_or_default();
                if v.rearmed {
                    self.law.reset_history();
                }
                let t = s.sim_time_ns as f64 * 1e-9;
                let c = self.law_step(&s);
                law_ran = true;
                if c.is_finite() {
                    cmd = c;
                    ran = true;
                    self.last_run = c;
                    self.stats.law_updates += 1;
                    let e = self.law.diagnostics().error;
                    self.last_error = e;
                    self.tracking.add(t, &e);
                } else {
                    // The weights that produced it are not trusted again.
                    self.law.reset_learning();
                    self.safety.force_hold();
                    self.stats.law_faults += 1;
                    reason = HOLD_NON_FINITE;
                    flags |= rec::CYCLE_LAW_FAULT;
                }
            } else {
                cmd = self.last_run;
                self.stats.repeated_commands += 1;
                flags |= rec::CYCLE_REPEATED;
            }
        }
        let run = reason == 0;
        if run {
            self.stats.run_cycles += 1;
        } else {
            self.stats.hold_cycles += 1;
        }
        self.last_reason = reason;
        let now = self.clock.now_ns();
        let begin = if self.stages.is_open() {
            self.stages.lap(
                if law_ran {
                    stage::LAW
                } else {
                    stage::TRAJECTORY
                },
                now,
            );
            self.cycle_begin_ns
        } else {
            t_read_ns
        };
        let cmd = self.publish(cmd, now);
        self.lap(stage::PUBLISH);
        let compute = now.saturating_sub(begin);
        self.compute_last = compute;
        self.compute_max = self.compute_max.max(compute);
        self.record(metric::COMPUTE, compute);
        if let Some(s) = last {
            self.record(metric::STATE_AGE, t_read_ns.saturating_sub(s.stamp_ns));
            if v.fresh {
                self.fresh_count += 1;
                let t = s.sim_time_ns as f64 * 1e-9;
                if self.first_sim_s.is_none() {
                    self.first_sim_s = Some(t);
                }
                self.last_sim_s = t;
                self.log_row(&s, t, &cmd, ran);
            }
        }
        if self.rec.is_some() {
            flags |= if received.is_some() {
                rec::CYCLE_RECEIVED
            } else {
                0
            } | if v.fresh { rec::CYCLE_FRESH } else { 0 }
                | if ran { rec::CYCLE_LAW_RAN } else { 0 }
                | if v.rearmed { rec::CYCLE_REARMED } else { 0 };
            self.record_cycle(
                t_read_ns,
                received.as_ref(),
                last.as_ref(),
                &cmd,
                reason,
                flags,
                ran,
            );
        }
        self.lap(stage::RECORD);
        cmd
    }

    /// Copies this cycle into the flight recorder's ring.
    ///
    /// Real-time safe: no allocation, no syscall.
    #[inline]
    fn record_cycle(
        &mut self,
        t_read_ns: u64,
        received: Option<&PlantState>,
        last: Option<&PlantState>,
        cmd: &Command,
        reason: u32,
        mut flags: u32,
        ran: bool,
    ) {
        let d = *self.law.diagnostics();
        let (des, error, q) = match last {
            Some(s) if ran => (d.desired, d.error, s.q),
            Some(s) => {
                let des = self.desired(s);
                (des, core::array::from_fn(|i| des.q[i] - s.q[i]), s.q)
            }
            None => (Desired::default(), [0.0; 6], [0.0; 6]),
        };
        if last.is_some() {
            flags |= rec::CYCLE_HAS_STATE;
        }
        let c = ControllerCycle {
            seq: 0,
            t_read_ns,
            wake_ns: if self.cfg.mode == LoopMode::Realtime {
                self.wake_last_ns
            } else {
                t_read_ns
            },
            wake_latency_ns: self.wake_latency_last,
            compute_ns: self.compute_last,
            state_age_ns: last.map_or(0, |s| t_read_ns.saturating_sub(s.stamp_ns)),
            overruns: self.stats.overruns,
            flags,
            hold_reason: reason,
            state: received.copied().unwrap_or_else(PlantState::zeroed),
            command: *cmd,
            sim_time_ns: last.map_or(0, |s| s.sim_time_ns),
            q_des: des.q,
            qd_des: des.qd,
            qdd_des: des.qdd,
            error,
            q,
            rho_hat: d.rho_hat,
            w_norm: d.w_norm,
            traj_active_seq: self.follower.active_seq(),
        };
        if let Some(r) = self.rec.as_mut() {
            r.cycle(&c);
        }
    }

    /// Counters, interval-log tick and status snapshot; ends the cycle's
    /// stage timing. Returns the instant the cycle's work ended.
    #[inline]
    fn after_cycle(&mut self, now_ns: u64) -> u64 {
        self.stats.cycles += 1;
        self.alloc.cycle_done();
        self.stats.armed_cycles = self.alloc.armed_cycles();
        if let Some(h) = self.hlog.as_mut() {
            h.tick(now_ns);
        }
        if self.stats.cycles % u64::from(self.cfg.status_every) == 0 {
            self.publish_status(now_ns, self.last_reason);
        }
        let t = self.lap(stage::STATUS);
        self.stages.end();
        t
    }

    fn fill_status(&mut self, now_ns: u64, reason: u32) {
        let c = *self.safety.counters();
        let d = *self.law.diagnostics();
        let s = &mut self.status;
        s.seq += 1;
        s.stamp_ns = now_ns;
        s.state_seq = self.safety.last_seq();
        s.sim_time_ns = self.safety.last_state().map_or(0, |x| x.sim_time_ns);
        s.cycles = self.stats.cycles;
        s.overruns = self.stats.overruns;
        s.hold_cycles = self.stats.hold_cycles;
        s.seq_gaps = c.seq_gaps;
        s.faults = c.faults;
        s.error = self.last_error;
        s.rho_hat = d.rho_hat;
        s.w_norm = d.w_norm;
        s.compute_ns_last = self.compute_last;
        s.compute_ns_max = self.compute_max;
        s.wake_latency_ns_max = self.wake_max;
        s.mode = self.last_mode;
        s.controller = self.controller_code;
        s.hold_reason = reason;
        s._pad = 0;
        let f = &self.follower;
        let tc = f.counters();
        let now = s.sim_time_ns;
        s.traj_active_seq = f.active_seq();
        s.traj_time_left_ns = if f.active_seq() > 0 {
            f.time_left_ns(now)
        } else {
            0
        };
        s.traj_accepted = tc.accepted;
        s.traj_last_accepted_seq = tc.last_accepted_seq;
        s.traj_last_refused_seq = tc.last_refused_seq;
        s.traj_refused = tc.refused;
        s.traj_last_refusal = tc.last_refusal;
        s.reference = match self.reference {
            Reference::Scenario => REFERENCE_SCENARIO,
            Reference::Trajectory => REFERENCE_TRAJECTORY,
        };
        s.traj_pending = f.pending() as u32;
        s._pad2 = 0;
    }

    fn publish_status(&mut self, now_ns: u64, reason: u32) {
        self.fill_status(now_ns, reason);
        let s = self.status;
        if self.ports.send_status(&s) {
            self.stats.status_sent += 1;
        } else {
            self.stats.status_send_errors += 1;
        }
    }

    fn begin(&mut self) {
        self.loop_start_ns = self.clock.now_ns();
    }

    fn end(&mut self, reason: StopReason) -> StopReason {
        self.alloc.stop();
        self.loop_end_ns = self.clock.now_ns();
        self.stop_reason = reason;
        reason
    }

    /// Realtime loop until `stop()` or the configured number of periods.
    ///
    /// Real-time safe: no allocation, no lock, no formatting.
    pub fn run_realtime(&mut self, stop: &dyn Fn() -> bool) -> StopReason {
        self.begin();
        let period = self.cfg.period_ns;
        let start = self.clock.now_ns();
        let end = self
            .cfg
            .max_periods
            .map(|n| start.saturating_add(n.saturating_mul(period)));
        let mut pacer = Pacer::new(start + period, period);
        loop {
            if stop() {
                return self.end(StopReason::Signal);
            }
            let next = pacer.deadline();
            if end.is_some_and(|e| next > e) {
                return self.end(StopReason::Duration);
            }
            self.clock.sleep_until(next);
            let wake = self.clock.now_ns();
            let lat = wake.saturating_sub(next);
            self.wake_max = self.wake_max.max(lat);
            self.wake_latency_last = lat;
            self.wake_last_ns = wake;
            // The state first, the command out, then the bookkeeping.
            self.begin_cycle(wake);
            let s = self.ports.newest_state();
            let t_read = self.lap(stage::RECEIVE);
            self.cycle(t_read, s);
            // Nothing waits on the state events here: consume them (after
            // the command went out), or the plant's notify queue fills.
            self.ports.drain_state_events();
            self.lap(stage::EVENTS);
            self.record(metric::WAKE, lat);
            if let Some(p) = self.prev_wake_ns {
                self.record(metric::PERIOD, wake.saturating_sub(p));
            }
            self.prev_wake_ns = Some(wake);
            let done = self.after_cycle(wake);
            pacer.advance(done);
            self.stats.overruns = pacer.overruns();
        }
    }

    /// Lockstep loop until `stop()` or the configured number of states:
    /// waits up to the lockstep timeout for each state.
    ///
    /// Real-time safe: no allocation, no lock, no formatting.
    pub fn run_lockstep(&mut self, stop: &dyn Fn() -> bool) -> StopReason {
        self.run_on_states(stop, LoopMode::Lockstep)
    }

    /// Paced loop until `stop()`, the configured number of states, or that
    /// many periods of wall time after the first state: waits one period for
    /// each state; a period without one runs a cycle without a state.
    ///
    /// Real-time safe: no allocation, no lock, no formatting.
    pub fn run_paced(&mut self, stop: &dyn Fn() -> bool) -> StopReason {
        self.run_on_states(stop, LoopMode::Paced)
    }

    /// The state-driven loop of lockstep and paced mode (they differ in how
    /// long they wait for a state and in the wall-time bound).
    fn run_on_states(&mut self, stop: &dyn Fn() -> bool, mode: LoopMode) -> StopReason {
        self.begin();
        let paced = mode == LoopMode::Paced;
        let wait = if paced {
            self.cfg.period_ns
        } else {
            self.cfg.lockstep_timeout_ns
        };
        let mut last_cycle = self.clock.now_ns();
        let mut wall_end: Option<u64> = None;
        loop {
            if stop() {
                return self.end(StopReason::Signal);
            }
            let answered_all = self
                .cfg
                .max_periods
                .is_some_and(|n| self.safety.counters().states >= n);
            if answered_all || wall_end.is_some_and(|e| last_cycle >= e) {
                return self.end(StopReason::Duration);
            }
            let deadline = last_cycle.saturating_add(wait);
            // The sample first, then its events. A sample that lands after
            // the read leaves its event pending, so the wait wakes at once;
            // one that lands between the read and the drain is taken first
            // thing next cycle (the read comes before any wait). After a
            // wait that consumed the events, no second drain.
            let mut drained = false;
            let received = loop {
                let t0 = self.clock.now_ns();
                if let Some(s) = self.ports.newest_state() {
                    self.begin_cycle(t0);
                    if !drained {
                        self.ports.drain_state_events();
                    }
                    break Some(s);
                }
                if t0 >= deadline || stop() {
                    self.begin_cycle(t0);
                    break None;
                }
                drained = self
                    .ports
                    .wait_state((deadline - t0).min(LOCKSTEP_WAIT_SLICE_NS));
            };
            if received.is_none() && stop() {
                return self.end(StopReason::Signal);
            }
            let t_read = self.lap(stage::RECEIVE);
            if received.is_some() {
                if let Some(p) = self.prev_wake_ns {
                    self.record(metric::PERIOD, t_read.saturating_sub(p));
                }
                self.prev_wake_ns = Some(t_read);
                if paced && wall_end.is_none() {
                    wall_end = self
                        .cfg
                        .max_periods
                        .map(|n| t_read.saturating_add(n.saturating_mul(self.cfg.period_ns)));
                }
            } else if paced {
                self.stats.paced_missed_states += 1;
            } else {
                self.stats.lockstep_timeouts += 1;
            }
            self.cycle(t_read, received);
            self.after_cycle(t_read);
            last_cycle = t_read;
        }
    }

    /// Runs the configured mode.
    pub fn run(&mut self, stop: &dyn Fn() -> bool) -> StopReason {
        match self.cfg.mode {
            LoopMode::Realtime => self.run_realtime(stop),
            LoopMode::Paced => self.run_paced(stop),
            LoopMode::Lockstep => self.run_lockstep(stop),
        }
    }

    /// Publishes the final Hold (`HOLD_SHUTDOWN`, `state_seq` = last seen)
    /// and a last status sample. Call after the loop.
    pub fn shutdown(&mut self) -> Command {
        let now = self.clock.now_ns();
        let c = self.hold_command();
        let c = self.publish(c, now);
        if self.rec.is_some() {
            let last = self.safety.last_state().copied();
            self.record_cycle(
                now,
                None,
                last.as_ref(),
                &c,
                HOLD_SHUTDOWN,
                rec::CYCLE_SHUTDOWN,
                false,
            );
        }
        self.publish_status(now, HOLD_SHUTDOWN);
        c
    }

    /// Closes the interval log (waits for its writer). Not real-time safe.
    pub fn finish_interval_log(&mut self) -> Option<std::io::Result<IntervalLogStats>> {
        let now = self.clock.now_ns();
        self.hlog.take().map(|h| h.finish(now))
    }

    /// Everything measured. Not real-time safe.
    pub fn report(&self) -> RunReport {
        let c = self.safety.counters();
        let h = &self.hist;
        RunReport {
            stop: self.stop_reason,
            stats: self.stats,
            faults: c.faults,
            seq_gaps: c.seq_gaps,
            states_received: c.states,
            seq_resets: c.seq_resets,
            loop_allocations: self.alloc.total(),
            tracking: self.tracking.finish().into(),
            latency_ns: LatencySummary {
                wake: h.wake.percentiles(),
                period: h.period.percentiles(),
                compute: h.compute.percentiles(),
                state_age: h.state_age.percentiles(),
            },
            latency_saturated: [
                h.wake.saturated(),
                h.period.saturated(),
                h.compute.saturated(),
                h.state_age.saturated(),
            ],
            sim_time_s: [self.first_sim_s.unwrap_or(0.0), self.last_sim_s],
            wall_s: self.loop_end_ns.saturating_sub(self.loop_start_ns) as f64 * 1e-9,
            log_rows_overwritten: self.log.overwritten(),
            reference: ReferenceSummary {
                kind: self.reference.name(),
                active_seq: self.follower.active_seq(),
                pending: self.follower.pending(),
                first_splice_s: self.follower.first_splice_ns().map(|t| t as f64 * 1e-9),
                counters: *self.follower.counters(),
            },
            stages: self.stages.summary(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Limits;
    use crate::law::LawConfig;
    use omm_shared::abi::{HOLD_REARMING, HOLD_STALE, MODE_RUN};
    use omm_shared::scenario::Scenario;
    use std::cell::RefCell;
    use std::collections::VecDeque;
    use std::rc::Rc;

    const MS: u64 = 1_000_000;

    /// A fake clock: time advances only when told (and by `sleep_until`).
    #[derive(Clone, Default)]
    struct FakeClock(Rc<RefCell<u64>>);

    impl Clock for FakeClock {
        fn now_ns(&mut self) -> u64 {
            *self.0.borrow()
        }
        fn sleep_until(&mut self, abs: u64) {
            let mut t = self.0.borrow_mut();
            *t = (*t).max(abs);
        }
    }

    /// A fake plant: a script of (time, state) deliveries; records commands.
    #[derive(Default)]
    struct FakePorts {
        clock: FakeClock,
        pending: VecDeque<(u64, PlantState)>,
        commands: Vec<Command>,
        status: Vec<ControllerStatus>,
    }

    impl Ports for FakePorts {
        fn newest_state(&mut self) -> Option<PlantState> {
            let now = *self.clock.0.borrow();
            let mut last = None;
            while self.pending.front().is_some_and(|(t, _)| *t <= now) {
                last = self.pending.pop_front().map(|(_, s)| s);
            }
            last
        }
        fn wait_state(&mut self, timeout_ns: u64) -> bool {
            let now = *self.clock.0.borrow();
            match self.pending.front() {
                Some((t, _)) if *t <= now + timeout_ns => {
                    *self.clock.0.borrow_mut() = (*t).max(now);
                    true
                }
                _ => {
                    *self.clock.0.borrow_mut() = now + timeout_ns;
                    false
                }
            }
        }
        fn send_command(&mut self, c: &Command) -> bool {
            self.commands.push(*c);
            true
        }
        fn send_status(&mut self, s: &ControllerStatus) -> bool {
            self.status.push(*s);
            true
        }
    }

    fn plant_state(seq: u64, stamp: u64) -> PlantState {
        let s = Scenario::paper();
        let mut p = PlantState::zeroed();
        p.seq = seq;
        p.stamp_ns = stamp;
        p.sim_time_ns = (seq - 1) * MS;
        p.q = s.initial.q;
        p
    }

    fn controller(mode: LoopMode, max: Option<u64>) -> Controller<FakePorts, FakeClock> {
        let s = Scenario::paper();
        let law = ArmLaw::new(
            LawConfig::new(ControllerKind::Ahc, &s.controller, &s.trajectory, 1e-3).unwrap(),
        )
        .unwrap();
        let clock = FakeClock::default();
        *clock.0.borrow_mut() = 1_000 * MS;
        let ports = FakePorts {
            clock: clock.clone(),
            ..FakePorts::default()
        };
        Controller::new(
            ports,
            clock,
            LoopConfig {
                mode,
                period_ns: MS,
                command_validity_ns: 3 * MS,
                lockstep_timeout_ns: 50 * MS,
                status_every: 100,
                max_periods: max,
                alloc_warmup_cycles: 10,
                log_every: 10,
                log_rows: 1000,
                settle_s: 0.0,
            },
            law,
            SafetyConfig {
                state_timeout_ns: 3 * MS,
                rearm_good_states: 10,
                limits: Limits::default(),
            },
            None,
        )
    }

    #[test]
    fn realtime_runs_holds_when_the_plant_stops_and_rearms() {
        let mut c = controller(LoopMode::Realtime, Some(400));
        let t0 = 1_000 * MS;
        // States every ms for 200 ms, a 100 ms silence, then states again.
        let mut seq = 0;
        for k in 0..400u64 {
            if (200..300).contains(&k) {
                continue;
            }
            seq += 1;
            let t = t0 + k * MS + MS / 2;
            c.ports_mut().pending.push_back((t, plant_state(seq, t)));
        }
        assert_eq!(c.run(&|| false), StopReason::Duration);
        let cmds = &c.ports().commands;
        assert_eq!(cmds.len(), 400);
        assert_eq!(c.stats().cycles, 400);
        // Seq +1 per command, valid for 3 periods.
        for (i, k) in cmds.iter().enumerate() {
            assert_eq!(k.seq, i as u64 + 1);
            assert_eq!(k.valid_until_ns - k.stamp_ns, 3 * MS);
        }
        // Start-up: Hold (no state, then re-arming), then Run.
        assert_eq!(cmds[0].mode, MODE_HOLD);
        assert!(cmds[5].mode == MODE_HOLD && cmds[5].arm_torque == [0.0; 3]);
        assert_eq!(cmds[50].mode, MODE_RUN);
        assert_eq!(cmds[50].state_seq, 51);
        // Silence: Hold within a few cycles, with the last seen seq.
        let first_hold = (200..300).find(|&i| cmds[i].mode == MODE_HOLD).unwrap();
        assert!(first_hold <= 205, "{first_hold}");
        assert_eq!(cmds[first_hold].state_seq, 200);
        assert_eq!(cmds[first_hold].wheel_rate, [0.0; 6]);
        // Resume: Run again after 10 good states.
        let back = (300..400).find(|&i| cmds[i].mode == MODE_RUN).unwrap();
        assert!((309..=311).contains(&back), "{back}");
        assert_eq!(c.safety_counters().faults, 1);
        assert!(c.stats().hold_cycles >= 100);
        assert_eq!(c.stats().overruns, 0);
        // Status every 100 cycles, every field filled.
        let st = &c.ports().status;
        assert_eq!(st.len(), 4);
        assert_eq!(st[1].cycles, 200);
        assert_eq!(st[1].mode, MODE_RUN);
        assert!(st[1].w_norm > 0.0 && st[1].error != [0.0; 6]);
        assert_eq!(st[2].mode, MODE_HOLD);
        assert_eq!(st[2].hold_reason & HOLD_STALE, HOLD_STALE);
        assert_eq!(st[2].faults, 1);
        // Wake latency 0 with the fake clock, period exactly 1 ms.
        let p = c.histograms().period.percentiles();
        assert!(p.p50 >= 999_000 && p.p50 <= 1_001_000, "{p:?}");
        let r = c.report();
        assert_eq!(r.stop, StopReason::Duration);
        assert!(r.tracking.samples > 0);
        assert_eq!(r.states_received, 300);
        assert!(!c.trajectory().is_empty());
    }

    #[test]
    fn realtime_skips_missed_periods_without_bursting() {
        let mut c = controller(LoopMode::Realtime, Some(100));
        let clock = c.clock_mut().clone();
        let stall = clock.clone();
        // The cycle that woke at 1010 ms ends at 1013.5 ms: it is late for
        // the 1011 ms deadline (wakes late) and 1012, 1013 are skipped.
        c.run(&move || {
            let t = *stall.0.borrow();
            if t == 1_010 * MS {
                *stall.0.borrow_mut() = t + 3 * MS + MS / 2;
            }
            false
        });
        assert_eq!(c.stats().overruns, 2, "{:?}", c.stats());
        assert_eq!(c.stats().cycles, 98);
        let stamps: Vec<u64> = c.ports().commands.iter().map(|k| k.stamp_ns).collect();
        for w in stamps.windows(2) {
            assert!(w[1] - w[0] >= MS / 2, "no burst: {w:?}");
        }
        // Back on the period grid after the late cycle.
        assert!(stamps.contains(&(1_013 * MS + MS / 2)));
        assert!(stamps
            .iter()
            .filter(|&&t| t > 1_013 * MS + MS / 2)
            .all(|t| t % MS == 0));
        let wake = c.histograms().wake.percentiles();
        assert!(wake.max >= 2_499_000 && wake.max <= 2_502_000, "{wake:?}");
        drop(clock);
    }

    #[test]
    fn lockstep_answers_every_state_and_holds_on_timeout() {
        let mut c = controller(LoopMode::Lockstep, Some(60));
        let t0 = 1_000 * MS;
        for k in 1..=30u64 {
            let t = t0 + k * 100_000;
            c.ports_mut().pending.push_back((t, plant_state(k, t)));
        }
        // A 200 ms pause (> 50 ms lockstep timeout), then 30 more.
        for k in 31..=60u64 {
            let t = t0 + 200 * MS + k * 100_000;
            c.ports_mut().pending.push_back((t, plant_state(k, t)));
        }
        assert_eq!(c.run(&|| false), StopReason::Duration);
        let cmds = &c.ports().commands;
        let answers: Vec<&Command> = cmds.iter().filter(|k| k.state_seq > 0).collect();
        // Each state answered with its own seq, in order (timeouts repeat the last).
        let mut expect = 1;
        for k in &answers {
            if k.state_seq == expect {
                expect += 1;
            }
        }
        assert_eq!(expect, 61);
        assert!(c.stats().lockstep_timeouts >= 3, "{:?}", c.stats());
        assert_eq!(cmds[9].mode, MODE_RUN, "armed at the 10th state");
        assert_eq!(cmds[8].mode, MODE_HOLD);
        assert_eq!(c.safety_counters().faults, 1);
        let timeout_cmd = cmds
            .iter()
            .find(|k| k.state_seq == 30 && k.mode == MODE_HOLD);
        assert!(
            timeout_cmd.is_some(),
            "Hold on timeout with the last seen seq"
        );
        let st = c.report();
        assert_eq!(st.states_received, 60);
    }

    #[test]
    fn nan_state_holds_then_rearms_and_shutdown_holds() {
        let mut c = controller(LoopMode::Lockstep, Some(40));
        let t0 = 1_000 * MS;
        for k in 1..=40u64 {
            let t = t0 + k * 100_000;
            let mut s = plant_state(k, t);
            if k == 20 {
                s.q[4] = f64::NAN;
            }
            c.ports_mut().pending.push_back((t, s));
        }
        c.run(&|| false);
        let cmds = c.ports().commands.clone();
        let by_seq = |k: u64| cmds.iter().rfind(|x| x.state_seq == k).unwrap();
        assert_eq!(by_seq(19).mode, MODE_RUN);
        assert_eq!(by_seq(20).mode, MODE_HOLD);
        assert_eq!(by_seq(29).mode, MODE_HOLD);
        assert_eq!(by_seq(30).mode, MODE_RUN);
        let fin = c.shutdown();
        assert_eq!(fin.mode, MODE_HOLD);
        assert_eq!(fin.state_seq, 40);
        let last_status = *c.ports().status.last().unwrap();
        assert_eq!(last_status.hold_reason, HOLD_SHUTDOWN);
        assert_eq!(c.report().faults, 1);
        assert!(c
            .ports()
            .status
            .iter()
            .all(|s| s.hold_reason != HOLD_REARMING || s.mode == MODE_HOLD));
    }

    #[test]
    fn paced_answers_each_state_at_once_and_holds_when_states_stop() {
        let mut c = controller(LoopMode::Paced, Some(1_000));
        let t0 = 1_000 * MS;
        // States every period for 100 periods, 20 periods of silence, then 100 more.
        let mut stamps = Vec::new();
        let mut seq = 0;
        for k in 0..220u64 {
            if (100..120).contains(&k) {
                continue;
            }
            seq += 1;
            let t = t0 + k * MS + 50_000;
            stamps.push((seq, t));
            c.ports_mut().pending.push_back((t, plant_state(seq, t)));
        }
        // 200 states < 1000: neither bound ends it; stop once the script is done.
        let stop_at = t0 + 221 * MS;
        let clock = c.clock_mut().clone();
        let stop = move || *clock.0.borrow() >= stop_at;
        assert_eq!(c.run(&stop), StopReason::Signal);
        let cmds = &c.ports().commands;
        // Every state got its answer at the instant it arrived (the fake
        // clock does not advance during compute).
        for (k, t) in &stamps {
            let first = cmds.iter().find(|x| x.state_seq == *k).unwrap();
            assert_eq!(first.stamp_ns, *t, "state {k} answered at once");
        }
        // The silence: a few repeats while fresh (< 3 periods), then Hold
        // once per period, then re-armed after 10 good states.
        let st = *c.stats();
        assert!(st.paced_missed_states >= 19, "{st:?}");
        let silence: Vec<&Command> = cmds
            .iter()
            .filter(|x| x.state_seq == 100 && x.stamp_ns > stamps[99].1)
            .collect();
        assert!(silence.len() >= 19, "one command per silent period");
        assert_eq!(
            silence[0].mode, MODE_RUN,
            "repeated while the state is fresh"
        );
        assert!(silence.last().unwrap().mode == MODE_HOLD);
        let after = |k: u64| cmds.iter().find(|x| x.state_seq == k).unwrap().mode;
        assert_eq!(after(109), MODE_HOLD, "re-arming");
        assert_eq!(after(110), MODE_RUN, "re-armed at the 10th good state");
        assert_eq!(c.safety_counters().faults, 1);
        assert_eq!(st.overruns, 0, "paced mode does not own the clock");
    }

    #[test]
    fn paced_stops_after_the_duration_of_wall_time_from_the_first_state() {
        let mut c = controller(LoopMode::Paced, Some(50));
        let t0 = 1_000 * MS;
        // A plant that publishes only every other period: 25 states in 50 ms.
        for k in 0..40u64 {
            let t = t0 + 5 * MS + 2 * k * MS;
            c.ports_mut().pending.push_back((t, plant_state(k + 1, t)));
        }
        assert_eq!(c.run(&|| false), StopReason::Duration);
        let r = c.report();
        assert!(
            (25..=27).contains(&r.states_received),
            "{}",
            r.states_received
        );
    }

    #[test]
    fn a_non_finite_law_output_resets_the_learned_weights() {
        let mut c = controller(LoopMode::Lockstep, Some(200));
        let t0 = 1_000 * MS;
        for k in 1..=200u64 {
            let t = t0 + k * 100_000;
            c.ports_mut().pending.push_back((t, plant_state(k, t)));
        }
        // Arm and learn for 100 states.
        c.cfg.max_periods = Some(100);
        c.run(&|| false);
        assert!(c.law().diagnostics().w_norm > 0.0, "learned something");
        c.law.poison_weights_for_test();
        c.cfg.max_periods = Some(200);
        c.run(&|| false);
        let cmds = &c.ports().commands;
        let by_seq = |k: u64| cmds.iter().rfind(|x| x.state_seq == k).unwrap().mode;
        assert_eq!(by_seq(101), MODE_HOLD, "the non-finite output is not sent");
        assert_eq!(c.stats().law_faults, 1, "re-arming does not fault again");
        assert_eq!(by_seq(200), MODE_RUN, "re-armed on fresh weights");
        assert!(c.law().rbf().unwrap().weight_norm().is_finite());
    }

    #[test]
    fn traj_ring_keeps_the_last_rows_in_order() {
        let mut r = TrajRing::new(3);
        for k in 0..5 {
            r.push(Row {
                t: k as f64,
                ..Row::default()
            });
        }
        let v: Vec<f64> = r.to_vec().iter().map(|x| x.t).collect();
        assert_eq!(v, [2.0, 3.0, 4.0]);
        assert_eq!(r.overwritten(), 2);
    }
}
