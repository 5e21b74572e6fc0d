//! The bridge runtime: everything a plant process does besides the physics —
//! timing, the ABI v1 samples over iceoryx2, command staleness, the safe
//! state, the status bits and the round-trip measurement — over a small
//! [`Backend`] trait. The simulator of [`crate::sim`] is the built-in backend
//! ([`SimBackend`]); a hardware bridge written in Rust needs only a new
//! backend (see [`Backend`]).
//!
//! # A hardware bridge in Rust
//!
//! Implement [`Backend`] for the drives and reuse everything else; the whole
//! process is then:
//!
//! ```no_run
//! # use omm_plant::bridge::{Backend, Bridge, BridgeConfig, TimingMode, write_outputs};
//! # use omm_plant::Actuation;
//! # use omm_shared::abi::PlantState;
//! # struct MyRobot;
//! # impl Backend for MyRobot {
//! #     fn read(&mut self, _out: &mut PlantState) {}
//! #     fn write(&mut self, _act: &Actuation) {}
//! # }
//! # fn open_drives() -> MyRobot { MyRobot }
//! use omm_shared::rt;
//!
//! fn main() -> Result<(), Box<dyn std::error::Error>> {
//!     rt::install_stop_handler()?;
//!     let bridge = Bridge::new(BridgeConfig::new("robot0", TimingMode::Realtime), open_drives())?;
//!     for w in rt::setup_thread(&rt::RtRequest::default()).warnings() {
//!         eprintln!("{w}");
//!     }
//!     let report = bridge.run(&rt::stop_requested); // SIGINT/SIGTERM ends it
//!     rt::set_normal_priority();
//!     write_outputs(std::path::Path::new("out/run"), &report)?;
//!     Ok(()) // return from main: never `process::exit` while the node lives
//! }
//! ```
//!
//! # Per period (`docs/timing.md`, `docs/safety.md`)
//!
//! Realtime and lockstep:
//!
//! 1. Take the newest command.
//! 2. Judge it ([`judge`]): none, `Hold`, past `valid_until_ns` (realtime
//!    only), an unknown mode or a non-finite value ⇒ the safe state
//!    ([`Actuation::SAFE`]: wheel rates 0, arm torque 0) and status bit 0
//!    ([`STATUS_SAFE_STATE`]); otherwise apply it.
//! 3. [`Backend::write`] the actuation, [`Backend::advance`] one period,
//!    [`Backend::read`] the new state.
//! 4. Publish it: `seq` +1 (the first published state, the initial one, has
//!    seq 1), `stamp_ns` = `CLOCK_MONOTONIC` now, `applied_command_seq` = the
//!    seq of the command obeyed during that step (also a `Hold`), 0 when none
//!    was (no command, stale, invalid, lockstep timeout).
//!
//! Paced (the bridge's cycle paces the controller): at each deadline
//! [`Backend::read`] and publish state `k`; wait for the command answering
//! `k` until `deadline_ns` after the period's start; judge the command in
//! force (the answer, or — when it is late — the last command received, while
//! it is valid; else the safe state) and [`Backend::write`] it, then
//! [`Backend::advance`]. The backend sees the same call sequence as in the
//! other modes; only the instants differ: `read` at the period's start,
//! `write` as soon as the answer is in.
//!
//! # Modes
//!
//! * [`TimingMode::Realtime`]: free-runs on absolute deadlines
//!   ([`rt::sleep_until`]); a late wake-up skips the missed periods and counts
//!   them as overruns (it never bursts to catch up). The backend advances one
//!   period per executed tick, so after overruns the simulated clock lags the
//!   wall clock by `overruns × period`. The newest command stays in force
//!   until its `valid_until_ns`.
//! * [`TimingMode::Lockstep`]: publishes state `k`, then waits (`ppoll` on the
//!   command event) for the command with `state_seq == k`, discarding older
//!   ones. Without an answer within `lockstep_timeout_ns` (wall clock) it
//!   applies the safe state for that step and counts a lockstep timeout.
//!   `valid_until_ns` is not checked in this mode: the command is for exactly
//!   the step that follows, in simulated time, and the timeout takes the
//!   place of the wall-clock validity. The timeout runs only while the
//!   controller's last command was a `Run`: before a controller's first
//!   command (it is still setting up: memory locking and recorder files can
//!   outlast the timeout on a loaded machine) and after a `Hold` (it may be
//!   done: `omm-controller` sends a final `Hold`, then writes its outputs
//!   with its ports still open) the plant waits without a limit. While
//!   commands keep coming, `Run` or `Hold`, it steps as usual. Before the
//!   first state, and whenever the command service has no publisher (the
//!   controller left), the plant pauses — simulated time stands still,
//!   nothing is counted — and re-publishes its current state when a
//!   controller (re)appears. A controller that vanishes after a `Run`
//!   (killed, its node cleaned up by another process) does not skip the
//!   timeout: the step at its end is taken in the safe state (zeros
//!   written, a lockstep timeout counted) before the pause, so the drives
//!   never keep a `Run` set-point while nobody controls them.
//! * [`TimingMode::Paced`]: free-runs on absolute deadlines like realtime, and
//!   acts on the state of the same period: sense → controller → actuate
//!   inside one period, as a motor-driver bus cycle does. A period whose
//!   answer misses `deadline_ns` counts in `late_answers` (a controller was
//!   connected) or `unanswered_periods` (none was).
//!
//! Overruns follow the one definition of [`rt::Pacer`] in every
//! free-running mode.
//!
//! # Sense-to-actuate delay
//!
//! One definition in every mode: from the `stamp_ns` of the state a command
//! answers to the moment that command is first handed to
//! [`Backend::write`] (`sense_to_actuate` histogram in the summary).
//! Realtime: up to a period or more (the command waits for the plant's next
//! tick); paced and lockstep: about one IPC round trip plus the compute.
//!
//! # Round trip
//!
//! The publish stamp of each state is kept in a preallocated ring indexed by
//! seq ([`StampRing`]); the first command received for state `k` records
//! `receive time − publish stamp of k`. In realtime mode a command is
//! received at the plant's next tick, so the round trip includes the phase
//! between the two 1 kHz clocks (up to one period). A command whose
//! `state_seq` was never published (ahead of the last published seq) is
//! counted in `unmatched_commands`. `state_seq == 0` is not: it is the Hold
//! of a controller that has read no state yet (a controller started before
//! or with the plant publishes such Holds each period until its first
//! state, and the command service's history hands the newest one to a
//! plant that subscribes later), counted only in `commands_received`. A controller that holds across a
//! bridge restart can send one such command: its Hold still names the
//! previous bridge's last state until it has read the new bridge's first.
//!
//! # Real-time safety
//!
//! [`Bridge::run`] allocates, locks, formats and logs nothing in its loop
//! (the histogram and the ring are preallocated; iceoryx2 0.9.3's send,
//! receive and the `ppoll` wait do not allocate in steady state). Set-up
//! ([`Bridge::new`]) and the outputs ([`write_outputs`]) are not real-time
//! safe.

use crate::sim::{Actuation, SimPlant};
use iceoryx2::prelude::*;
use omm_shared::abi::{
    command_service, qos, state_service, Command, PlantState, MODE_HOLD, MODE_RUN,
    STATUS_SAFE_STATE, STATUS_SIMULATED,
};
use omm_shared::alloc_count::{self, AllocStats, LoopCounter};
use omm_shared::ipc::{self, monotonic_ns, Channel, Ipc, IpcError, Receiver, Sender};
use omm_shared::latency::LatencyHistogram;
use omm_shared::record::ring::RingWriter;
use omm_shared::record::{PlantCycle, PLANT_COMMAND_APPLIED, PLANT_SAFE_STATE};
use omm_shared::rt;
use omm_shared::scenario::{InitialState, PlantSpec, ScenarioError};
use omm_shared::stages::StageTimer;
use omm_shared::trust::PeerGate;
use std::fmt;
use std::path::Path;
use std::time::Duration;

/// The device side of a bridge: a simulator or the robot's drivers.
///
/// The runtime calls, every period and in this order: [`write`](Self::write)
/// (the actuation for the coming period, already judged: a stale or invalid
/// command arrives here as [`Actuation::SAFE`]), [`advance`](Self::advance)
/// and [`read`](Self::read); it then publishes the state. Before the first
/// period it calls `read` once for the initial state; on shutdown it calls
/// `write(&Actuation::SAFE)`.
///
/// All four methods run inside the loop and must be **real-time safe: no
/// allocation, no lock, no blocking call longer than a fraction of the
/// period.** A hardware backend typically writes to its drivers in `write`
/// (e.g. EtherCAT PDOs or CAN frames), does nothing in `advance` (time passes
/// by itself) and reads encoders in `read`.
///
/// ```no_run
/// use omm_plant::bridge::Backend;
/// use omm_plant::Actuation;
/// use omm_shared::abi::PlantState;
///
/// struct MyRobot { /* driver handles */ }
///
/// impl Backend for MyRobot {
///     fn read(&mut self, out: &mut PlantState) {
///         // out.sim_time_ns = hardware clock; out.q, qd, wheel, wheel_rate = encoders.
///     }
///     fn write(&mut self, act: &Actuation) {
///         // send act.wheel_rate to the six wheel servos, act.arm_torque to the arm.
///     }
///     fn status_bits(&self) -> u32 {
///         0 // or STATUS_ESTOP / STATUS_ACTUATOR_FAULT from the drives
///     }
/// }
/// ```
pub trait Backend {
    /// Fills the measured fields of `out`: `sim_time_ns` (the backend's
    /// clock: simulated, or the hardware's), `q`, `qd`, `wheel`, `wheel_rate`.
    /// `seq`, `stamp_ns`, `applied_command_seq` and `status` are the
    /// runtime's (status is [`status_bits`](Self::status_bits) plus the safe
    /// bit).
    fn read(&mut self, out: &mut PlantState);

    /// Applies `act` for the coming period.
    fn write(&mut self, act: &Actuation);

    /// Lets one period of `period_ns` pass: simulators step their model;
    /// hardware does nothing (the default).
    fn advance(&mut self, period_ns: u64) {
        let _ = period_ns;
    }

    /// Status bits the device contributes ([`omm_shared::abi::STATUS_ESTOP`],
    /// [`omm_shared::abi::STATUS_ACTUATOR_FAULT`], [`STATUS_SIMULATED`]).
    /// Default 0.
    fn status_bits(&self) -> u32 {
        0
    }
}

/// The built-in backend: the simulated actual robot of [`crate::sim`].
#[derive(Debug, Clone)]
pub struct SimBackend {
    plant: SimPlant,
    act: Actuation,
}

impl SimBackend {
    /// The simulator of a scenario's `[plant]` and `[initial]` sections at
    /// `period_s` (the period `advance` is called with).
    pub fn new(
        spec: &PlantSpec,
        initial: &InitialState,
        period_s: f64,
    ) -> Result<Self, ScenarioError> {
        Ok(Self {
            plant: SimPlant::new(spec, initial, period_s)?,
            act: Actuation::SAFE,
        })
    }

    /// The simulator.
    pub fn plant(&self) -> &SimPlant {
        &self.plant
    }
}

impl Backend for SimBackend {
    fn read(&mut self, out: &mut PlantState) {
        self.plant.measure(out);
    }

    fn write(&mut self, act: &Actuation) {
        self.act = *act;
    }

    /// Steps the simulator one period (the period it was built with; a
    /// different `period_ns` is not supported and ignored).
    fn advance(&mut self, _period_ns: u64) {
        self.plant.step(&self.act);
    }

    fn status_bits(&self) -> u32 {
        STATUS_SIMULATED
    }
}

pub use omm_shared::timing::TimingMode;

/// Run-time parameters of a bridge.
#[derive(Debug, Clone, PartialEq)]
pub struct BridgeConfig {
    /// Robot name in the service names `omm/<robot>/…` (default `robot0`).
    pub robot: String,
    /// Timing mode (default realtime).
    pub mode: TimingMode,
    /// Period [ns] (default 1_000_000); 100_000..=100_000_000
    /// (`omm_shared::timing`).
    pub period_ns: u64,
    /// Run length [ns]: wall time in realtime, simulated time in lockstep;
    /// `None` (default): until the stop flag is raised.
    pub duration_ns: Option<u64>,
    /// Lockstep: wall-clock wait for the command of each state [ns]
    /// (default 1_000_000_000); ≥ 1_000.
    pub lockstep_timeout_ns: u64,
    /// Paced: the latest instant, after the start of a period, at which the
    /// answer to that period's state is still applied in the same period
    /// [ns] (default [`DEFAULT_DEADLINE_NS`]); 1_000..`period_ns`.
    pub deadline_ns: u64,
    /// Cycles before the loop's allocation counter is armed (default 1000;
    /// the first sends after a peer connects allocate). Counting needs
    /// [`alloc_count::CountingAlloc`] as the process's global allocator.
    pub alloc_warmup_cycles: u64,
}

/// Default paced deadline [ns]: half the default period. Measured here
/// (`omm bench`, docs/timing.md): the paced round trip is well under it
/// at p99.9 on an idle VM, and the other half of the period is left for the
/// drive write and bus latency of a hardware bridge.
pub const DEFAULT_DEADLINE_NS: u64 = 500_000;

impl BridgeConfig {
    /// The defaults for `robot`.
    pub fn new(robot: &str, mode: TimingMode) -> Self {
        Self {
            robot: robot.to_string(),
            mode,
            period_ns: 1_000_000,
            duration_ns: None,
            lockstep_timeout_ns: 1_000_000_000,
            deadline_ns: DEFAULT_DEADLINE_NS,
            alloc_warmup_cycles: 1_000,
        }
    }

    /// Checks every field; the error names it and its range.
    pub fn validate(&self) -> Result<(), BridgeError> {
        omm_shared::abi::validate_robot_name(&self.robot)
            .map_err(|m| BridgeError::Config(format!("robot: {m}")))?;
        let timing = |e: omm_shared::timing::TimingError| BridgeError::Config(e.to_string());
        omm_shared::timing::check_period_ns(self.period_ns).map_err(timing)?;
        if self.mode == TimingMode::Paced {
            omm_shared::timing::check_deadline_ns(self.deadline_ns, self.period_ns)
                .map_err(timing)?;
        }
        if self.lockstep_timeout_ns < 1_000 {
            return Err(BridgeError::Config(format!(
                "lockstep_timeout_ns = {} must be ≥ 1000",
                self.lockstep_timeout_ns
            )));
        }
        Ok(())
    }
}

/// Why a bridge could not start.
#[derive(Debug, Clone, PartialEq)]
pub enum BridgeError {
    /// A configuration field out of range.
    Config(String),
    /// iceoryx2 set-up failed (names the service).
    Ipc(IpcError),
    /// Another plant or bridge already publishes this robot's state.
    PlantRunning(String),
}

impl fmt::Display for BridgeError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Config(m) => f.write_str(m),
            Self::Ipc(e) => write!(f, "{e}"),
            Self::PlantRunning(robot) => write!(
                f,
                "another plant or bridge owns robot {robot} (omm/{robot}/state already has a publisher)"
            ),
        }
    }
}

impl std::error::Error for BridgeError {}

impl From<IpcError> for BridgeError {
    fn from(e: IpcError) -> Self {
        Self::Ipc(e)
    }
}

/// `PlantCycle.reason` of a lockstep period stepped in the safe state
/// because no answer came (the [`Verdict`] codes are 0..=4).
pub const REASON_LOCKSTEP_TIMEOUT: u32 = 5;

/// What the runtime makes of the command in force (`as u32`: the
/// `PlantCycle.reason` code of the record).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum Verdict {
    /// Apply it.
    Apply,
    /// No command yet ⇒ safe state.
    NoCommand,
    /// `mode == Hold` (or an unknown mode) ⇒ safe state.
    Hold,
    /// `now > valid_until_ns` ⇒ safe state.
    Stale,
    /// A non-finite wheel rate or torque ⇒ safe state.
    NonFinite,
}

/// Judges the command in force at `now_ns` (`docs/safety.md`);
/// `check_expiry = false` skips the `valid_until_ns` test (lockstep).
///
/// Real-time safe: no allocation.
pub fn judge(cmd: Option<&Command>, now_ns: u64, check_expiry: bool) -> Verdict {
    let Some(c) = cmd else {
        return Verdict::NoCommand;
    };
    if c.mode == MODE_HOLD || c.mode != MODE_RUN {
        Verdict::Hold
    } else if check_expiry && now_ns > c.valid_until_ns {
        Verdict::Stale
    } else if !c.is_finite() {
        Verdict::NonFinite
    } else {
        Verdict::Apply
    }
}

/// Publish stamps of the last `N` states, indexed by seq (preallocated).
#[derive(Debug)]
pub struct StampRing {
    seq: Box<[u64]>,
    stamp: Box<[u64]>,
    answered: Box<[bool]>,
    mask: u64,
    last: u64,
}

/// What a command's `state_seq` refers to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Link {
    /// The first command for that state: the round trip [ns].
    First(u64),
    /// Another command for a state already answered.
    Repeat,
    /// A published state too old to be in the ring.
    Old,
    /// A seq ahead of the last one published.
    Unmatched,
    /// `state_seq == 0`: a controller that has read no state yet (its
    /// start-up Holds; one may be the history sample a new subscriber
    /// receives). Not an anomaly, not counted as unmatched.
    NoState,
}

impl StampRing {
    /// A ring of `capacity` (rounded up to a power of two) entries.
    pub fn new(capacity: usize) -> Self {
        let n = capacity.max(2).next_power_of_two();
        Self {
            seq: vec![0; n].into_boxed_slice(),
            stamp: vec![0; n].into_boxed_slice(),
            answered: vec![false; n].into_boxed_slice(),
            mask: n as u64 - 1,
            last: 0,
        }
    }

    /// Records the publish stamp of state `seq`. Real-time safe.
    pub fn published(&mut self, seq: u64, stamp_ns: u64) {
        let i = (seq & self.mask) as usize;
        self.seq[i] = seq;
        self.stamp[i] = stamp_ns;
        self.answered[i] = false;
        self.last = self.last.max(seq);
    }

    /// The last published seq (0 before the first).
    pub fn last(&self) -> u64 {
        self.last
    }

    /// The publish stamp of state `seq`, if it is still in the ring.
    /// Real-time safe.
    pub fn stamp(&self, seq: u64) -> Option<u64> {
        let i = (seq & self.mask) as usize;
        (seq != 0 && self.seq[i] == seq).then_some(self.stamp[i])
    }

    /// Links a command for `state_seq` received at `now_ns`. Real-time safe.
    pub fn link(&mut self, state_seq: u64, now_ns: u64) -> Link {
        if state_seq == 0 {
            return Link::NoState;
        }
        if state_seq > self.last {
            return Link::Unmatched;
        }
        let i = (state_seq & self.mask) as usize;
        if self.seq[i] != state_seq {
            return Link::Old;
        }
        if self.answered[i] {
            return Link::Repeat;
        }
        self.answered[i] = true;
        Link::First(now_ns.saturating_sub(self.stamp[i]))
    }
}

/// Counters of a run (all reported in `plant/summary.json`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BridgeStats {
    /// Periods executed (realtime: ticks; lockstep: states answered by a
    /// command or a timeout).
    pub cycles: u64,
    /// Realtime and paced: missed deadlines, skipped (never caught up; the
    /// definition of [`rt::Pacer`]).
    pub overruns: u64,
    /// Paced: periods whose answer missed the deadline while a controller
    /// was connected (the last command stayed in force while valid).
    pub late_answers: u64,
    /// Paced: periods without an answer because no controller was connected.
    pub unanswered_periods: u64,
    /// Periods run in the safe state (any reason).
    pub safe_state_cycles: u64,
    /// Periods in which the command in force was past its `valid_until_ns`.
    pub stale_commands: u64,
    /// Periods in safe state because the command was `Hold` (or an unknown mode).
    pub hold_commands: u64,
    /// Periods in safe state because the command had a non-finite value.
    pub non_finite_commands: u64,
    /// Commands taken from the command service.
    pub commands_received: u64,
    /// Published states that got a command (the first command naming each;
    /// lockstep without timeouts: equals `cycles`).
    pub states_answered: u64,
    /// Commands whose `state_seq` was never published (must stay 0).
    pub unmatched_commands: u64,
    /// Lockstep: commands for older states, discarded (e.g. the controller's
    /// final `Hold`, which names the last state it saw, already answered).
    pub discarded_commands: u64,
    /// Lockstep: states not answered within the timeout (stepped in safe state).
    pub lockstep_timeouts: u64,
    /// Lockstep: pauses because no controller was connected.
    pub peer_waits: u64,
    /// States published.
    pub states_published: u64,
    /// Failed sends (iceoryx2 errors; counted, never fatal).
    pub send_errors: u64,
    /// Commands of a publisher other than the armed controller, dropped
    /// unused (`omm_shared::trust`; with `max_publishers = 1` on the command
    /// service only a predecessor's leftovers can be foreign).
    pub foreign_commands: u64,
    /// Times the command gate re-armed to a new controller (the previous one had left).
    pub command_publisher_changes: u64,
}

/// Everything a finished run reports.
#[derive(Debug)]
pub struct BridgeReport {
    /// Mode of the run.
    pub mode: TimingMode,
    /// Robot name.
    pub robot: String,
    /// Period [ns].
    pub period_ns: u64,
    /// Paced deadline [ns] (configured; used in paced mode only).
    pub deadline_ns: u64,
    /// The counters.
    pub stats: BridgeStats,
    /// Round trip: state publish → its first command received [ns].
    pub round_trip: LatencyHistogram,
    /// Sense to actuate: a state's `stamp_ns` → the first write of the
    /// command that answers it [ns].
    pub sense_to_actuate: LatencyHistogram,
    /// Allocations of the loop thread after the warm-up.
    pub loop_allocations: AllocStats,
    /// Cycles run with the allocation counter armed.
    pub armed_cycles: u64,
    /// True when the counting allocator is installed (else the count is
    /// not a proof).
    pub counting_active: bool,
    /// Backend time at the end [s] (`sim_time_ns` of the last state).
    pub sim_time_s: f64,
    /// Wall time of the loop [s].
    pub wall_s: f64,
    /// Per-stage timing of the periods' work (waits excluded), [`stage`].
    pub stages: StageTimer<5>,
}

/// The stages of a bridge period ([`StageTimer`], `"stages"` in the
/// plant's `summary.json`); the waits for a command are not work.
pub mod stage {
    /// Commands taken from the subscriber (and their events consumed).
    pub const RECEIVE: usize = 0;
    /// The command judged and written to the backend.
    pub const APPLY: usize = 1;
    /// The backend's period (the simulator's step).
    pub const STEP: usize = 2;
    /// The backend read and the state stamped and sent.
    pub const PUBLISH: usize = 3;
    /// The flight recorder's copy.
    pub const RECORD: usize = 4;
    /// Names, in index order.
    pub const NAMES: [&str; 5] = ["receive", "apply", "step", "publish", "record"];
}

/// Ring size: 4096 states (4 s at 1 kHz) of round-trip bookkeeping.
const RING: usize = 4096;
/// Lockstep: longest single `ppoll` while waiting, so the stop flag and the
/// peer's presence are checked regularly [ns].
const WAIT_SLICE_NS: u64 = 20_000_000;

type PubSubFactory<T> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<Ipc, T, ()>;
type EventFactory = iceoryx2::service::port_factory::event::PortFactory<Ipc>;

/// Second handles on the services, only to see who is connected (lockstep
/// pauses while no controller is).
struct Presence {
    cmd: PubSubFactory<Command>,
    state: PubSubFactory<PlantState>,
    state_event: EventFactory,
}

impl Presence {
    fn open(node: &Node<Ipc>, robot: &str) -> Result<Self, IpcError> {
        let name = |s: &str| {
            ServiceName::new(s).map_err(|e| IpcError::Other {
                context: format!("service name '{s}'"),
                detail: format!("{e:?}"),
            })
        };
        let fail = |s: &str, e: &dyn fmt::Debug| IpcError::Other {
            context: format!("{s}: opening the service"),
            detail: format!("{e:?}"),
        };
        let (c, s) = (command_service(robot), state_service(robot));
        let cmd = node
            .service_builder(&name(&c)?)
            .publish_subscribe::<Command>()
            .open()
            .map_err(|e| fail(&c, &e))?;
        let state = node
            .service_builder(&name(&s)?)
            .publish_subscribe::<PlantState>()
            .open()
            .map_err(|e| fail(&s, &e))?;
        let state_event = node
            .service_builder(&name(&s)?)
            .event()
            .open()
            .map_err(|e| fail(&s, &e))?;
        Ok(Self {
            cmd,
            state,
            state_event,
        })
    }
}

/// A bridge: a [`Backend`] behind the ABI v1 services of one robot.
pub struct Bridge<B: Backend> {
    cfg: BridgeConfig,
    backend: B,
    state_tx: Sender<PlantState>,
    cmd_rx: Receiver<Command>,
    /// Accepts commands only from the controller it armed with.
    cmd_gate: PeerGate,
    presence: Presence,
    state: PlantState,
    last_cmd: Option<Command>,
    /// Lockstep: the connected controller's last command was a `Run` (the
    /// timeout runs only then); false before its first command.
    peer_running: bool,
    ring: StampRing,
    stats: BridgeStats,
    round_trip: LatencyHistogram,
    sense_to_actuate: LatencyHistogram,
    alloc: LoopCounter,
    counting_active: bool,
    /// Seq of the last command handed to the backend (0: none yet).
    last_written_seq: u64,
    /// The flight recorder's ring (None: off).
    rec: Option<RingWriter<PlantCycle>>,
    /// What the last actuation applied (for the record).
    rec_cmd: Command,
    rec_flags: u32,
    rec_reason: u32,
    stages: StageTimer<5>,
    /// Lockstep: when the read that returned the command began.
    recv_t0: u64,
    // Declared last: dropped after the ports.
    _state_ch: Channel<PlantState>,
    _cmd_ch: Channel<Command>,
    _node: Node<Ipc>,
}

impl<B: Backend> fmt::Debug for Bridge<B> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Bridge")
            .field("cfg", &self.cfg)
            .field("stats", &self.stats)
            .finish()
    }
}

impl<B: Backend> Bridge<B> {
    /// Cleans dead nodes, creates the node `omm-plant-<robot>`, opens
    /// `omm/<robot>/state` (publisher) and `omm/<robot>/command`
    /// (subscriber; the service is opened with `max_publishers = 1`, so a
    /// second controller cannot join) and preallocates everything.
    /// [`BridgeError::PlantRunning`] when another process already publishes
    /// the robot's state (a crashed one does not count: dead nodes are
    /// cleaned first).
    ///
    /// Not real-time safe.
    pub fn new(cfg: BridgeConfig, backend: B) -> Result<Self, BridgeError> {
        cfg.validate()?;
        ipc::init_logging();
        let icfg = ipc::config()?;
        ipc::cleanup_dead_nodes(&icfg);
        let node = ipc::create_node(&format!("omm-plant-{}", cfg.robot), &icfg)?;
        let state_ch =
            Channel::<PlantState>::open(&node, &state_service(&cfg.robot), qos::MAX_PUBLISHERS)?;
        let cmd_name = command_service(&cfg.robot);
        let cmd_ch = Channel::<Command>::open(&node, &cmd_name, qos::COMMAND_MAX_PUBLISHERS)?;
        let presence = Presence::open(&node, &cfg.robot)?;
        // One plant per robot, like one controller per robot: two plants on
        // one state service would interleave two robots' states. (Checked
        // again after our publisher exists, for two plants starting at once.)
        let others = || presence.state.dynamic_config().number_of_publishers();
        if others() > 0 {
            return Err(BridgeError::PlantRunning(cfg.robot.clone()));
        }
        let state_tx = state_ch.sender()?;
        if others() > 1 {
            return Err(BridgeError::PlantRunning(cfg.robot.clone()));
        }
        // Realtime reads the newest command each tick and never waits on
        // its events: no listener, so the controller's notify signals no one.
        let cmd_rx = if cfg.mode == TimingMode::Realtime {
            cmd_ch.polling_receiver()?
        } else {
            cmd_ch.receiver()?
        };
        let alloc = LoopCounter::new(cfg.alloc_warmup_cycles);
        let cmd_gate = PeerGate::new(3 * cfg.period_ns);
        Ok(Self {
            cfg,
            backend,
            state_tx,
            cmd_rx,
            cmd_gate,
            presence,
            state: PlantState::zeroed(),
            last_cmd: None,
            peer_running: false,
            ring: StampRing::new(RING),
            stats: BridgeStats::default(),
            round_trip: LatencyHistogram::new(),
            sense_to_actuate: LatencyHistogram::new(),
            alloc,
            counting_active: alloc_count::counting_active(),
            last_written_seq: 0,
            rec: None,
            rec_cmd: Command::zeroed(),
            rec_flags: 0,
            rec_reason: 0,
            stages: StageTimer::new(stage::NAMES),
            recv_t0: 0,
            _state_ch: state_ch,
            _cmd_ch: cmd_ch,
            _node: node,
        })
    }

    /// Records every period (state published, command applied, safe state)
    /// into `ring` (`DIR/plant/record.ring`, see `crate::recorder`). Call
    /// before [`Bridge::run`].
    pub fn set_recorder(&mut self, ring: RingWriter<PlantCycle>) {
        self.rec = Some(ring);
    }

    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// The counters so far.
    pub fn stats(&self) -> &BridgeStats {
        &self.stats
    }

    /// Runs until `stop()` returns true (e.g. [`rt::stop_requested`]) or the configured duration has passed;
    /// on the way out the backend gets the safe state.
    ///
    /// Real-time safe inside the loop: no allocation, lock, format or log.
    pub fn run(mut self, stop: &impl Fn() -> bool) -> BridgeReport {
        let t0 = monotonic_ns();
        match self.cfg.mode {
            TimingMode::Realtime => self.run_realtime(stop),
            TimingMode::Paced => self.run_paced(stop),
            TimingMode::Lockstep => self.run_lockstep(stop),
        }
        self.alloc.stop();
        let wall_ns = monotonic_ns().saturating_sub(t0);
        self.backend.write(&Actuation::SAFE);
        BridgeReport {
            mode: self.cfg.mode,
            robot: self.cfg.robot.clone(),
            period_ns: self.cfg.period_ns,
            deadline_ns: self.cfg.deadline_ns,
            stats: self.stats,
            round_trip: self.round_trip,
            sense_to_actuate: self.sense_to_actuate,
            loop_allocations: self.alloc.total(),
            armed_cycles: self.alloc.armed_cycles(),
            counting_active: self.counting_active,
            sim_time_s: self.state.sim_time_ns as f64 * 1e-9,
            wall_s: wall_ns as f64 * 1e-9,
            stages: self.stages,
        }
    }

    /// Ends stage `i` now. Real-time safe.
    #[inline]
    fn lap(&mut self, i: usize) -> u64 {
        let t = monotonic_ns();
        self.stages.lap(i, t);
        t
    }

    /// Reads the backend and publishes the state with the next seq.
    fn publish(&mut self, applied_command_seq: u64, safe: bool) {
        self.backend.read(&mut self.state);
        self.state.seq += 1;
        self.state.applied_command_seq = applied_command_seq;
        self.state.status = self.backend.status_bits() | if safe { STATUS_SAFE_STATE } else { 0 };
        self.state._pad = 0;
        self.state.stamp_ns = monotonic_ns();
        self.ring.published(self.state.seq, self.state.stamp_ns);
        if self.state_tx.send(&self.state).is_err() {
            self.stats.send_errors += 1;
        }
        self.stats.states_published += 1;
        self.lap(stage::PUBLISH);
        if let Some(r) = self.rec.as_mut() {
            r.push(&PlantCycle {
                seq: 0,
                stamp_ns: self.state.stamp_ns,
                safe_state_cycles: self.stats.safe_state_cycles,
                flags: self.rec_flags,
                reason: self.rec_reason,
                state: self.state,
                command: self.rec_cmd,
            });
            self.lap(stage::RECORD);
        }
    }

    /// Re-sends the current state unchanged (a controller just connected).
    fn republish(&mut self) {
        if self.state_tx.send(&self.state).is_err() {
            self.stats.send_errors += 1;
        }
    }

    /// Books a received command; returns its link to the published states.
    fn on_command(&mut self, cmd: &Command, now_ns: u64) -> Link {
        self.stats.commands_received += 1;
        let link = self.ring.link(cmd.state_seq, now_ns);
        match link {
            Link::First(rtt) => {
                self.stats.states_answered += 1;
                self.round_trip.record(rtt);
            }
            Link::Unmatched => self.stats.unmatched_commands += 1,
            Link::Repeat | Link::Old | Link::NoState => {}
        }
        link
    }

    /// The actuation for a verdict, with the counters and the applied seq.
    fn decide(&mut self, cmd: Option<&Command>, verdict: Verdict) -> (Actuation, u64, bool) {
        self.rec_reason = verdict as u32;
        match verdict {
            Verdict::Apply => {
                let c = cmd.expect("Apply implies a command");
                (Actuation::from_command(c), c.seq, false)
            }
            v => {
                self.stats.safe_state_cycles += 1;
                let applied = match v {
                    Verdict::Hold => {
                        self.stats.hold_commands += 1;
                        cmd.map_or(0, |c| c.seq)
                    }
                    Verdict::Stale => {
                        self.stats.stale_commands += 1;
                        0
                    }
                    Verdict::NonFinite => {
                        self.stats.non_finite_commands += 1;
                        0
                    }
                    _ => 0,
                };
                (Actuation::SAFE, applied, true)
            }
        }
    }

    /// Writes the actuation and advances the backend one period; the first
    /// write of each command records its sense-to-actuate delay.
    fn actuate(&mut self, act: &Actuation, cmd: Option<&Command>, safe: bool) {
        if let Some(c) = cmd.filter(|c| !safe && c.seq != self.last_written_seq) {
            self.last_written_seq = c.seq;
            if let Some(stamp) = self.ring.stamp(c.state_seq) {
                self.sense_to_actuate
                    .record(monotonic_ns().saturating_sub(stamp));
            }
        }
        self.backend.write(act);
        self.lap(stage::APPLY);
        self.backend.advance(self.cfg.period_ns);
        self.lap(stage::STEP);
        match cmd.filter(|_| !safe) {
            Some(c) => {
                self.rec_cmd = *c;
                self.rec_flags = PLANT_COMMAND_APPLIED;
            }
            None => {
                self.rec_cmd = Command::zeroed();
                self.rec_flags = PLANT_SAFE_STATE;
            }
        }
    }

    /// Realtime and lockstep: actuate, then sense and publish.
    fn step(&mut self, act: &Actuation, cmd: Option<&Command>, applied: u64, safe: bool) {
        self.actuate(act, cmd, safe);
        self.publish(applied, safe);
        self.stats.cycles += 1;
        self.alloc.cycle_done();
        self.stages.end();
    }

    /// The newest command of the armed controller (others are dropped and
    /// counted). Real-time safe.
    fn newest_command(&mut self) -> Option<Command> {
        let c = self
            .cmd_rx
            .newest_gated(&mut self.cmd_gate, monotonic_ns(), Command::is_finite);
        self.stats.foreign_commands = self.cmd_gate.foreign();
        self.stats.command_publisher_changes = self.cmd_gate.rearms();
        c
    }

    /// Takes every command received so far (newest wins) into `last_cmd`;
    /// true when one of them answers state `k`. Real-time safe.
    fn take_commands(&mut self, k: u64, now_ns: u64) -> bool {
        let Some(cmd) = self.newest_command() else {
            return false;
        };
        self.on_command(&cmd, now_ns);
        // Newest wins (a restarted controller starts again at seq 1).
        self.last_cmd = Some(cmd);
        cmd.state_seq == k
    }

    fn run_realtime(&mut self, stop: &impl Fn() -> bool) {
        // The initial state (seq 1), no command applied yet.
        self.publish(0, true);
        let start = monotonic_ns();
        let end = self
            .cfg
            .duration_ns
            .map_or(u64::MAX, |d| start.saturating_add(d));
        let mut pacer = rt::Pacer::new(start + self.cfg.period_ns, self.cfg.period_ns);
        while !stop() {
            pacer.sleep();
            let now = monotonic_ns();
            if now >= end {
                break;
            }
            self.stages.begin(now);
            // This mode reads the newest command each tick instead of
            // waiting on its event: consume the events, or the socket's
            // queue fills and every notify of the controller fails.
            self.cmd_rx.drain_events();
            self.take_commands(0, now);
            self.lap(stage::RECEIVE);
            let cmd = self.last_cmd;
            let verdict = judge(cmd.as_ref(), now, true);
            let (act, applied, safe) = self.decide(cmd.as_ref(), verdict);
            self.step(&act, cmd.as_ref(), applied, safe);
            pacer.advance(monotonic_ns());
            self.stats.overruns = pacer.overruns();
        }
    }

    /// Paced: sense and publish at each deadline, actuate as soon as the
    /// answer is in (or at `deadline_ns` with the command in force).
    fn run_paced(&mut self, stop: &impl Fn() -> bool) {
        let period = self.cfg.period_ns;
        let start = monotonic_ns();
        let end = self
            .cfg
            .duration_ns
            .map_or(u64::MAX, |d| start.saturating_add(d));
        let mut pacer = rt::Pacer::new(start, period);
        let (mut applied, mut safe) = (0, true);
        while !stop() {
            pacer.sleep();
            let tick = pacer.deadline();
            let t0 = monotonic_ns();
            if t0 >= end {
                break;
            }
            self.stages.begin(t0);
            self.cmd_rx.drain_events();
            self.lap(stage::RECEIVE);
            self.publish(applied, safe);
            let k = self.state.seq;
            let answered = self.wait_answer(k, tick.saturating_add(self.cfg.deadline_ns));
            if !answered {
                if self.controller_present() {
                    self.stats.late_answers += 1;
                } else {
                    self.stats.unanswered_periods += 1;
                }
            }
            let now = monotonic_ns();
            let cmd = self.last_cmd;
            let verdict = judge(cmd.as_ref(), now, true);
            let (act, a, sf) = self.decide(cmd.as_ref(), verdict);
            self.actuate(&act, cmd.as_ref(), sf);
            (applied, safe) = (a, sf);
            self.stats.cycles += 1;
            self.alloc.cycle_done();
            self.stages.end();
            pacer.advance(monotonic_ns());
            self.stats.overruns = pacer.overruns();
        }
    }

    /// Paced: waits until `until_ns` for the command answering state `k`;
    /// every command received meanwhile becomes the one in force.
    fn wait_answer(&mut self, k: u64, until_ns: u64) -> bool {
        loop {
            let now = monotonic_ns();
            // The wait before this read is not work.
            self.stages.skip(now);
            let answered = self.take_commands(k, now);
            self.lap(stage::RECEIVE);
            if answered {
                return true;
            }
            if now >= until_ns {
                return false;
            }
            self.cmd_rx.wait(Duration::from_nanos(until_ns - now));
        }
    }

    /// A controller is connected: someone publishes commands, and the state
    /// service has a subscriber and a listener (so state `k` reaches it).
    fn controller_present(&self) -> bool {
        self.presence.cmd.dynamic_config().number_of_publishers() > 0
            && self.presence.state.dynamic_config().number_of_subscribers() > 0
            && self
                .presence
                .state_event
                .dynamic_config()
                .number_of_listeners()
                > 0
    }

    /// Lockstep: waits until a controller is connected (or stop).
    fn wait_for_peer(&mut self, stop: &impl Fn() -> bool) -> bool {
        let mut waited = false;
        while !self.controller_present() {
            // A controller that (re)appears is judged by its own commands.
            self.peer_running = false;
            if stop() {
                return false;
            }
            if !waited {
                self.stats.peer_waits += 1;
                waited = true;
            }
            // Nothing to wait on for a publisher appearing: poll at 1 ms
            // (this is a pause, not the loop's timing).
            self.cmd_rx.wait(Duration::from_millis(1));
        }
        if waited && self.state.seq > 0 {
            // Give the new controller's subscriber the current state.
            self.republish();
        }
        !stop()
    }

    /// Lockstep: the command for state `k`, `None` on timeout, `Err` on stop.
    /// The timeout counts only while the controller's last command was a
    /// `Run` (`peer_running`); otherwise the plant waits without a limit.
    fn wait_command(&mut self, k: u64, stop: &impl Fn() -> bool) -> Result<Option<Command>, ()> {
        let timeout = self.cfg.lockstep_timeout_ns;
        let mut deadline = monotonic_ns().saturating_add(timeout);
        loop {
            if stop() {
                return Err(());
            }
            let t0 = monotonic_ns();
            if let Some(cmd) = self.newest_command() {
                let now = monotonic_ns();
                self.recv_t0 = t0;
                self.on_command(&cmd, now);
                self.peer_running = cmd.mode == MODE_RUN;
                if cmd.state_seq == k {
                    return Ok(Some(cmd));
                }
                self.stats.discarded_commands += 1;
            }
            if !self.controller_present() {
                if self.peer_running {
                    // The controller vanished after a Run (kill -9, its
                    // node already cleaned up): its last set-point must not
                    // stay in force while the plant pauses. The timeout runs
                    // on; at its end the step is taken in the safe state
                    // (zeros written), then the plant pauses for a peer.
                    let now = monotonic_ns();
                    if now >= deadline {
                        return Ok(None);
                    }
                    let slice = (deadline - now).min(WAIT_SLICE_NS);
                    self.cmd_rx.wait(Duration::from_nanos(slice));
                    continue;
                }
                if !self.wait_for_peer(stop) {
                    return Err(());
                }
                deadline = monotonic_ns().saturating_add(timeout);
                continue;
            }
            let now = monotonic_ns();
            if !self.peer_running {
                // Setting up, or done after its Hold: pause, don't time out.
                deadline = now.saturating_add(timeout);
            } else if now >= deadline {
                return Ok(None);
            }
            let slice = (deadline - now).min(WAIT_SLICE_NS);
            self.cmd_rx.wait(Duration::from_nanos(slice));
        }
    }

    fn run_lockstep(&mut self, stop: &impl Fn() -> bool) {
        let end_sim = self.cfg.duration_ns.unwrap_or(u64::MAX);
        if !self.wait_for_peer(stop) {
            return;
        }
        self.publish(0, true);
        loop {
            let k = self.state.seq;
            let got = self.wait_command(k, stop);
            // The period's work starts with the read that returned the
            // command (or at the timeout).
            let t0 = match got {
                Ok(Some(_)) => self.recv_t0,
                _ => monotonic_ns(),
            };
            self.stages.begin(t0);
            self.lap(stage::RECEIVE);
            let (act, cmd, applied, safe) = match got {
                Err(()) => return,
                Ok(Some(cmd)) => {
                    let verdict = judge(Some(&cmd), 0, false);
                    let (act, applied, safe) = self.decide(Some(&cmd), verdict);
                    (act, Some(cmd), applied, safe)
                }
                Ok(None) => {
                    self.rec_reason = REASON_LOCKSTEP_TIMEOUT;
                    self.stats.lockstep_timeouts += 1;
                    self.stats.safe_state_cycles += 1;
                    (Actuation::SAFE, None, 0, true)
                }
            };
            if self.state.sim_time_ns >= end_sim {
                // The last state is answered; nothing to step into.
                self.stats.cycles += 1;
                self.stages.end();
                return;
            }
            self.step(&act, cmd.as_ref(), applied, safe);
        }
    }
}

/// Writes `DIR/plant/summary.json` and `DIR/plant/round_trip.hgrm`; returns
/// the paths written. Not real-time safe.
pub fn write_outputs(dir: &Path, r: &BridgeReport) -> Result<Vec<String>, String> {
    let dir = dir.join("plant");
    std::fs::create_dir_all(&dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let s = &r.stats;
    let summary = serde_json::json!({
        "mode": r.mode.name(),
        "robot": r.robot,
        "period_ns": r.period_ns,
        "cycles": s.cycles,
        "overruns": s.overruns,
        "late_answers": s.late_answers,
        "unanswered_periods": s.unanswered_periods,
        "deadline_ns": r.deadline_ns,
        "safe_state_cycles": s.safe_state_cycles,
        "stale_commands": s.stale_commands,
        "hold_commands": s.hold_commands,
        "non_finite_commands": s.non_finite_commands,
        "commands_received": s.commands_received,
        "states_answered": s.states_answered,
        "unmatched_commands": s.unmatched_commands,
        "discarded_commands": s.discarded_commands,
        "foreign_commands": s.foreign_commands,
        "command_publisher_changes": s.command_publisher_changes,
        "lockstep_timeouts": s.lockstep_timeouts,
        "peer_waits": s.peer_waits,
        "states_published": s.states_published,
        "loop_allocations": {
            "count": r.loop_allocations.count,
            "bytes": r.loop_allocations.bytes,
            "armed_cycles": r.armed_cycles,
            "counting_active": r.counting_active,
        },
        "send_errors": s.send_errors,
        "latency_ns": {
            "round_trip": r.round_trip.percentiles(),
            "sense_to_actuate": r.sense_to_actuate.percentiles(),
        },
        "sim_time_s": r.sim_time_s,
        "wall_s": r.wall_s,
        "stages": r.stages.summary(),
    });
    let path = dir.join("summary.json");
    std::fs::write(
        &path,
        serde_json::to_string_pretty(&summary).unwrap() + "\n",
    )
    .map_err(|e| format!("{}: {e}", path.display()))?;
    let mut files = vec![path.display().to_string()];
    for (name, h) in [
        ("round_trip", &r.round_trip),
        ("sense_to_actuate", &r.sense_to_actuate),
    ] {
        let hgrm = dir.join(format!("{name}.hgrm"));
        h.write_hgrm(&hgrm)
            .map_err(|e| format!("{}: {e}", hgrm.display()))?;
        files.push(hgrm.display().to_string());
    }
    files.extend(
        r.stages
            .write_hgrm(&dir, "stage_")
            .map_err(|e| format!("{}: {e}", dir.display()))?,
    );
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cmd(mode: u32, valid_until_ns: u64) -> Command {
        Command {
            seq: 7,
            state_seq: 3,
            valid_until_ns,
            mode,
            ..Command::zeroed()
        }
    }

    #[test]
    fn judge_follows_the_safety_semantics() {
        assert_eq!(judge(None, 0, true), Verdict::NoCommand);
        assert_eq!(judge(Some(&cmd(MODE_RUN, 100)), 100, true), Verdict::Apply);
        assert_eq!(judge(Some(&cmd(MODE_RUN, 100)), 101, true), Verdict::Stale);
        assert_eq!(judge(Some(&cmd(MODE_RUN, 100)), 101, false), Verdict::Apply);
        assert_eq!(judge(Some(&cmd(MODE_HOLD, 100)), 0, true), Verdict::Hold);
        assert_eq!(judge(Some(&cmd(42, 100)), 0, true), Verdict::Hold);
        let mut c = cmd(MODE_RUN, 100);
        c.arm_torque[1] = f64::NAN;
        assert_eq!(judge(Some(&c), 0, true), Verdict::NonFinite);
        c.arm_torque[1] = 0.0;
        c.wheel_rate[4] = f64::INFINITY;
        assert_eq!(judge(Some(&c), 0, false), Verdict::NonFinite);
    }

    #[test]
    fn ring_links_commands_to_published_states() {
        let mut r = StampRing::new(4);
        assert_eq!(r.link(1, 10), Link::Unmatched);
        for seq in 1..=6 {
            r.published(seq, seq * 100);
        }
        assert_eq!(r.last(), 6);
        assert_eq!(r.link(6, 650), Link::First(50));
        assert_eq!(r.link(6, 700), Link::Repeat);
        assert_eq!(r.link(5, 520), Link::First(20));
        assert_eq!(r.link(1, 700), Link::Old, "overwritten by seq 5");
        assert_eq!(r.link(7, 700), Link::Unmatched);
        assert_eq!(r.link(0, 700), Link::NoState, "a start-up Hold");
    }

    #[test]
    fn sim_backend_steps_only_in_advance() {
        let s = omm_shared::scenario::Scenario::paper();
        let mut b = SimBackend::new(&s.plant, &s.initial, s.period_s).unwrap();
        let mut st = PlantState::zeroed();
        b.read(&mut st);
        assert_eq!(st.sim_time_ns, 0);
        assert_eq!(st.q, s.initial.q);
        b.write(&Actuation::SAFE);
        b.read(&mut st);
        assert_eq!(st.sim_time_ns, 0);
        b.advance(1_000_000);
        b.read(&mut st);
        assert_eq!(st.sim_time_ns, 1_000_000);
        assert_eq!(b.status_bits(), STATUS_SIMULATED);
    }
}
