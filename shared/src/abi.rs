//! ABI v1: the fixed-layout samples exchanged over iceoryx2 (`docs/abi.md`).
//!
//! Every field is native-endian on the 64-bit little-endian targets ABI v1 is
//! defined for (x86_64, aarch64), `#[repr(C)]`, with explicit padding, SI
//! units and angles in rad. Times are `CLOCK_MONOTONIC` nanoseconds unless the
//! name starts with `sim_`. Changing a layout means a new type name (`.v2`);
//! the offsets are asserted in this module's tests and, for C and Python, in
//! the cross-language ABI tests.
//!
//! nalgebra stays out of the payloads: fields are plain `[f64; N]` arrays and
//! conversion happens at the boundary.

use iceoryx2::prelude::ZeroCopySend;

/// `PlantState.status` bit 0: safe state engaged (no command, or a stale / invalid one).
pub const STATUS_SAFE_STATE: u32 = 1 << 0;
/// `PlantState.status` bit 1: emergency stop engaged.
pub const STATUS_ESTOP: u32 = 1 << 1;
/// `PlantState.status` bit 2: actuator fault.
pub const STATUS_ACTUATOR_FAULT: u32 = 1 << 2;
/// `PlantState.status` bit 3: the state comes from a simulator, not hardware.
pub const STATUS_SIMULATED: u32 = 1 << 3;

/// State of the robot as published by the plant or a hardware bridge
/// (type name `omm::PlantState.v1`, 232 bytes).
///
/// | offset | field | type |
/// |---|---|---|
/// | 0 | seq | u64 |
/// | 8 | sim_time_ns | u64 |
/// | 16 | stamp_ns | u64 |
/// | 24 | applied_command_seq | u64 |
/// | 32 | q | [f64; 6] |
/// | 80 | qd | [f64; 6] |
/// | 128 | wheel | [f64; 6] |
/// | 176 | wheel_rate | [f64; 6] |
/// | 224 | status | u32 |
/// | 228 | _pad | u32 |
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("omm::PlantState.v1")]
#[repr(C)]
pub struct PlantState {
    /// +1 per published sample, starts at 1.
    pub seq: u64,
    /// Plant time [ns] (simulated or hardware clock); the controller evaluates
    /// the desired trajectory at this time.
    pub sim_time_ns: u64,
    /// `CLOCK_MONOTONIC` [ns] when published.
    pub stamp_ns: u64,
    /// Seq of the command applied during the step that produced this state, 0 if none.
    pub applied_command_seq: u64,
    /// `q = [x, y, θb, θ1, θ2, θ3]` [m, m, rad, rad, rad, rad].
    pub q: [f64; 6],
    /// `q̇` [m/s, rad/s].
    pub qd: [f64; 6],
    /// `ζ = [φ1, η1, φ2, η2, φ3, η3]` [rad] (rolling, steering of each castor).
    pub wheel: [f64; 6],
    /// `ζ̇` [rad/s].
    pub wheel_rate: [f64; 6],
    /// Bit 0 safe state, bit 1 e-stop, bit 2 actuator fault, bit 3 simulated.
    pub status: u32,
    /// Explicit padding, always 0.
    pub _pad: u32,
}

impl PlantState {
    /// The ABI type name, identical in every language binding.
    pub const TYPE_NAME: &'static str = "omm::PlantState.v1";

    /// An all-zero sample (seq 0 means "never published").
    pub const fn zeroed() -> Self {
        Self {
            seq: 0,
            sim_time_ns: 0,
            stamp_ns: 0,
            applied_command_seq: 0,
            q: [0.0; 6],
            qd: [0.0; 6],
            wheel: [0.0; 6],
            wheel_rate: [0.0; 6],
            status: 0,
            _pad: 0,
        }
    }

    /// True when every floating-point field is finite.
    pub fn is_finite(&self) -> bool {
        self.q
            .iter()
            .chain(self.qd.iter())
            .chain(self.wheel.iter())
            .chain(self.wheel_rate.iter())
            .all(|v| v.is_finite())
    }
}

impl Default for PlantState {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// `Command.mode`: track (apply `wheel_rate` and `arm_torque`).
pub const MODE_RUN: u32 = 0;
/// `Command.mode`: hold (wheels to zero rate, arm torque zero).
pub const MODE_HOLD: u32 = 1;

/// Command from the controller (type name `omm::Command.v1`, 112 bytes).
///
/// | offset | field | type |
/// |---|---|---|
/// | 0 | seq | u64 |
/// | 8 | state_seq | u64 |
/// | 16 | stamp_ns | u64 |
/// | 24 | valid_until_ns | u64 |
/// | 32 | wheel_rate | [f64; 6] |
/// | 80 | arm_torque | [f64; 3] |
/// | 104 | mode | u32 |
/// | 108 | _pad | u32 |
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("omm::Command.v1")]
#[repr(C)]
pub struct Command {
    /// +1 per command, starts at 1.
    pub seq: u64,
    /// `PlantState.seq` this command was computed from.
    pub state_seq: u64,
    /// `CLOCK_MONOTONIC` [ns] when published.
    pub stamp_ns: u64,
    /// After this `CLOCK_MONOTONIC` instant [ns] the receiver must treat the command as stale.
    pub valid_until_ns: u64,
    /// `ζ̇` command, eq. (10) `u1` [rad/s], order `φ̇1, η̇1, φ̇2, η̇2, φ̇3, η̇3`.
    pub wheel_rate: [f64; 6],
    /// `τ2`, eq. (16) `u2` [N·m].
    pub arm_torque: [f64; 3],
    /// [`MODE_RUN`] or [`MODE_HOLD`].
    pub mode: u32,
    /// Explicit padding, always 0.
    pub _pad: u32,
}

impl Command {
    /// The ABI type name, identical in every language binding.
    pub const TYPE_NAME: &'static str = "omm::Command.v1";

    /// An all-zero `Run` command (seq 0 means "never published").
    pub const fn zeroed() -> Self {
        Self {
            seq: 0,
            state_seq: 0,
            stamp_ns: 0,
            valid_until_ns: 0,
            wheel_rate: [0.0; 6],
            arm_torque: [0.0; 3],
            mode: MODE_RUN,
            _pad: 0,
        }
    }

    /// True when every floating-point field is finite.
    pub fn is_finite(&self) -> bool {
        self.wheel_rate
            .iter()
            .chain(self.arm_torque.iter())
            .all(|v| v.is_finite())
    }
}

impl Default for Command {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// `ControllerStatus.hold_reason` bit: no state received yet.
pub const HOLD_NO_STATE: u32 = 1 << 0;
/// `ControllerStatus.hold_reason` bit: state older than `state_timeout`.
pub const HOLD_STALE: u32 = 1 << 1;
/// `ControllerStatus.hold_reason` bit: state seq did not advance within `state_timeout`.
pub const HOLD_SEQ_STUCK: u32 = 1 << 2;
/// `ControllerStatus.hold_reason` bit: non-finite value in the state.
pub const HOLD_NON_FINITE: u32 = 1 << 3;
/// `ControllerStatus.hold_reason` bit: a value outside its configured range.
pub const HOLD_OUT_OF_RANGE: u32 = 1 << 4;
/// `ControllerStatus.hold_reason` bit: re-arming, waiting for N consecutive good states.
pub const HOLD_REARMING: u32 = 1 << 5;
/// `ControllerStatus.hold_reason` bit: the plant reports e-stop or actuator fault.
pub const HOLD_PLANT_FAULT: u32 = 1 << 6;
/// `ControllerStatus.hold_reason` bit: shutting down (final Hold).
pub const HOLD_SHUTDOWN: u32 = 1 << 7;
/// `ControllerStatus.hold_reason` bit: samples from a publisher other than
/// the armed one kept arriving on `omm/<robot>/state` for longer than
/// `state_timeout` (`docs/safety.md`, "One trusted peer").
pub const HOLD_FOREIGN: u32 = 1 << 8;

/// `ControllerStatus.controller`: adaptive hybrid controller (CTC + RBFNN).
pub const CONTROLLER_AHC: u32 = 0;
/// `ControllerStatus.controller`: computed-torque baseline.
pub const CONTROLLER_CTC: u32 = 1;
/// `ControllerStatus.controller`: time-delay estimation baseline.
pub const CONTROLLER_TDE: u32 = 2;
/// `ControllerStatus.controller`: TDE with an RBF network learning its error (AHC-TDE).
pub const CONTROLLER_AHC_TDE: u32 = 3;

/// `ControllerStatus.reference`: the scenario's built-in trajectory.
pub const REFERENCE_SCENARIO: u32 = 0;
/// `ControllerStatus.reference`: trajectories received on `omm/<robot>/trajectory`.
pub const REFERENCE_TRAJECTORY: u32 = 1;

/// Low-rate status of the controller for monitors
/// (type name `omm::ControllerStatus.v3`, 336 bytes). Offsets 0..192 are
/// those of `ControllerStatus.v1`; v2 added the trajectory fields
/// (192..320); v3 adds `foreign_samples` and `seq_resets` (320..336).
///
/// | offset | field | type | meaning |
/// |---|---|---|---|
/// | 0 | seq | u64 | +1 per status sample, starts at 1 |
/// | 8 | stamp_ns | u64 | `CLOCK_MONOTONIC` of the loop cycle that left the snapshot |
/// | 16 | state_seq | u64 | seq of the last state used |
/// | 24 | sim_time_ns | u64 | `sim_time_ns` of that state (the trajectory time) |
/// | 32 | cycles | u64 | loop cycles since start |
/// | 40 | overruns | u64 | missed periods (skipped, never caught up) |
/// | 48 | hold_cycles | u64 | cycles that published `Hold` |
/// | 56 | seq_gaps | u64 | states skipped because newest wins |
/// | 64 | faults | u64 | transitions from Run to Hold |
/// | 72 | error | [f64; 6] | `q_d − q` at the last Run cycle |
/// | 120 | rho_hat | [f64; 3] | RBFNN output `ρ̂ = Ŵφ` [rad/s²] (0 for CTC) |
/// | 144 | w_norm | f64 | Frobenius norm of `Ŵ` |
/// | 152 | compute_ns_last | u64 | compute time of the last cycle |
/// | 160 | compute_ns_max | u64 | largest compute time so far |
/// | 168 | wake_latency_ns_max | u64 | largest wake-up latency so far |
/// | 176 | mode | u32 | mode of the last command (0 Run, 1 Hold) |
/// | 180 | controller | u32 | 0 AHC, 1 CTC, 2 TDE |
/// | 184 | hold_reason | u32 | `HOLD_*` bits of the last cycle, 0 in Run |
/// | 188 | _pad | u32 | 0 |
/// | 192 | traj_active_seq | u64 | seq of the trajectory message in force, 0 = none (holding the armed pose, or following the scenario) |
/// | 200 | traj_time_left_ns | u64 | trajectory time until its last point, 0 once it holds the end |
/// | 208 | traj_accepted | u64 | trajectory messages accepted |
/// | 216 | traj_last_accepted_seq | u64 | seq of the last accepted message, 0 = none |
/// | 224 | traj_last_refused_seq | u64 | seq of the last refused message, 0 = none |
/// | 232 | traj_refused | [u64; 9] | messages refused, by reason: index `TRAJ_REFUSED_* − 1` |
/// | 304 | traj_last_refusal | u32 | `TRAJ_REFUSED_*` code of the last refusal, 0 = none |
/// | 308 | reference | u32 | `REFERENCE_SCENARIO` or `REFERENCE_TRAJECTORY` |
/// | 312 | traj_pending | u32 | accepted messages waiting for their start time |
/// | 316 | _pad2 | u32 | 0 |
/// | 320 | foreign_samples | u64 | `state` samples from a publisher other than the armed one, dropped unused |
/// | 328 | seq_resets | u64 | times the armed publisher's seq went down or a new plant was armed (a restart, never counted as gaps) |
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend, serde::Serialize)]
#[type_name("omm::ControllerStatus.v3")]
#[repr(C)]
pub struct ControllerStatus {
    /// +1 per status sample, starts at 1.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` [ns] of the loop cycle that left the snapshot (the telemetry thread publishes it later).
    pub stamp_ns: u64,
    /// Seq of the last state used.
    pub state_seq: u64,
    /// `sim_time_ns` of that state (the trajectory time base).
    pub sim_time_ns: u64,
    /// Loop cycles since start.
    pub cycles: u64,
    /// Missed periods.
    pub overruns: u64,
    /// Cycles that published `Hold`.
    pub hold_cycles: u64,
    /// States skipped because newest wins.
    pub seq_gaps: u64,
    /// Transitions from Run to Hold.
    pub faults: u64,
    /// `q_d − q` at the last Run cycle [m, m, rad, rad, rad, rad].
    pub error: [f64; 6],
    /// RBFNN output `ρ̂` [rad/s²] (0 for CTC).
    pub rho_hat: [f64; 3],
    /// Frobenius norm of `Ŵ` [rad/s², as `ρ̂`] (0 for CTC).
    pub w_norm: f64,
    /// Compute time of the last cycle [ns].
    pub compute_ns_last: u64,
    /// Largest compute time so far [ns].
    pub compute_ns_max: u64,
    /// Largest wake-up latency so far [ns].
    pub wake_latency_ns_max: u64,
    /// Mode of the last command.
    pub mode: u32,
    /// [`CONTROLLER_AHC`], [`CONTROLLER_CTC`], [`CONTROLLER_TDE`] or [`CONTROLLER_AHC_TDE`].
    pub controller: u32,
    /// `HOLD_*` bits of the last cycle, 0 in Run.
    pub hold_reason: u32,
    /// Explicit padding, always 0.
    pub _pad: u32,
    /// Seq of the trajectory message in force, 0 = none.
    pub traj_active_seq: u64,
    /// Trajectory time left until the last point of the message in force [ns].
    pub traj_time_left_ns: u64,
    /// Trajectory messages accepted.
    pub traj_accepted: u64,
    /// Seq of the last accepted trajectory message, 0 = none.
    pub traj_last_accepted_seq: u64,
    /// Seq of the last refused trajectory message, 0 = none.
    pub traj_last_refused_seq: u64,
    /// Trajectory messages refused, by reason (index `TRAJ_REFUSED_* − 1`).
    pub traj_refused: [u64; TRAJ_REFUSAL_REASONS],
    /// `TRAJ_REFUSED_*` code of the last refusal, 0 = none.
    pub traj_last_refusal: u32,
    /// [`REFERENCE_SCENARIO`] or [`REFERENCE_TRAJECTORY`].
    pub reference: u32,
    /// Accepted messages waiting for their start time.
    pub traj_pending: u32,
    /// Explicit padding, always 0.
    pub _pad2: u32,
    /// `state` samples from a publisher other than the armed one (dropped, never used).
    pub foreign_samples: u64,
    /// Times the state's seq went down, or a new plant publisher was armed (restarts).
    pub seq_resets: u64,
}

impl ControllerStatus {
    /// The ABI type name, identical in every language binding.
    pub const TYPE_NAME: &'static str = "omm::ControllerStatus.v3";

    /// An all-zero sample.
    pub const fn zeroed() -> Self {
        Self {
            seq: 0,
            stamp_ns: 0,
            state_seq: 0,
            sim_time_ns: 0,
            cycles: 0,
            overruns: 0,
            hold_cycles: 0,
            seq_gaps: 0,
            faults: 0,
            error: [0.0; 6],
            rho_hat: [0.0; 3],
            w_norm: 0.0,
            compute_ns_last: 0,
            compute_ns_max: 0,
            wake_latency_ns_max: 0,
            mode: MODE_RUN,
            controller: CONTROLLER_AHC,
            hold_reason: 0,
            _pad: 0,
            traj_active_seq: 0,
            traj_time_left_ns: 0,
            traj_accepted: 0,
            traj_last_accepted_seq: 0,
            traj_last_refused_seq: 0,
            traj_refused: [0; TRAJ_REFUSAL_REASONS],
            traj_last_refusal: 0,
            reference: REFERENCE_SCENARIO,
            traj_pending: 0,
            _pad2: 0,
            foreign_samples: 0,
            seq_resets: 0,
        }
    }
}

impl Default for ControllerStatus {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// Points in one `Trajectory` message.
pub const TRAJ_MAX_POINTS: usize = 64;
/// `Trajectory.flags` bit 0: `qd` given (else the controller derives the rates).
pub const TRAJ_FLAG_QD: u32 = 1 << 0;
/// `Trajectory.flags` bit 1: `qdd` given (else the controller derives the accelerations).
pub const TRAJ_FLAG_QDD: u32 = 1 << 1;

/// Refusal reason: `n_points` outside `1..=64`, or unknown `flags` bits.
pub const TRAJ_REFUSED_N_POINTS: u32 = 1;
/// Refusal reason: a non-finite value among the points in use.
pub const TRAJ_REFUSED_NON_FINITE: u32 = 2;
/// Refusal reason: `time_from_start_ns` not strictly increasing.
pub const TRAJ_REFUSED_TIMES: u32 = 3;
/// Refusal reason: a position outside the configured envelope.
pub const TRAJ_REFUSED_ENVELOPE: u32 = 4;
/// Refusal reason: an implied or given rate above the configured limit.
pub const TRAJ_REFUSED_RATE: u32 = 5;
/// Refusal reason: every point lies in the past.
pub const TRAJ_REFUSED_PAST: u32 = 6;
/// Refusal reason: a first point at `time_from_start = 0` farther than `max_jump` from the desired state.
pub const TRAJ_REFUSED_JUMP: u32 = 7;
/// Refusal reason: 16 accepted messages already wait for their start.
pub const TRAJ_REFUSED_QUEUE_FULL: u32 = 8;
/// Refusal reason: the controller follows its scenario (`reference = "scenario"`).
pub const TRAJ_REFUSED_NOT_FOLLOWING: u32 = 9;
/// Number of refusal reasons (`ControllerStatus.traj_refused` length).
pub const TRAJ_REFUSAL_REASONS: usize = 9;

/// A short description of a `TRAJ_REFUSED_*` code.
pub fn refusal_reason_name(code: u32) -> &'static str {
    match code {
        TRAJ_REFUSED_N_POINTS => "n_points out of 1..=64 (or unknown flag bits)",
        TRAJ_REFUSED_NON_FINITE => "a non-finite value",
        TRAJ_REFUSED_TIMES => "time_from_start_ns not strictly increasing",
        TRAJ_REFUSED_ENVELOPE => "a position outside the configured envelope",
        TRAJ_REFUSED_RATE => "a rate above the configured limit",
        TRAJ_REFUSED_PAST => "every point is in the past",
        TRAJ_REFUSED_JUMP => {
            "the first point at time_from_start = 0 is farther than max_jump from the desired state"
        }
        TRAJ_REFUSED_QUEUE_FULL => "16 accepted messages already wait for their start",
        TRAJ_REFUSED_NOT_FOLLOWING => "the controller follows its scenario (reference = scenario)",
        _ => "unknown reason",
    }
}

/// The desired motion, joint-trajectory-controller style
/// (type name `omm::Trajectory.v1`, 9 760 bytes).
///
/// | offset | field | type |
/// |---|---|---|
/// | 0 | seq | u64 |
/// | 8 | stamp_ns | u64 |
/// | 16 | start_time_ns | u64 |
/// | 24 | n_points | u32 |
/// | 28 | flags | u32 |
/// | 32 | time_from_start_ns | [u64; 64] |
/// | 544 | q | [[f64; 6]; 64] |
/// | 3616 | qd | [[f64; 6]; 64] |
/// | 6688 | qdd | [[f64; 6]; 64] |
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("omm::Trajectory.v1")]
#[repr(C)]
pub struct Trajectory {
    /// +1 per message, starts at 1.
    pub seq: u64,
    /// `CLOCK_MONOTONIC` [ns] when published.
    pub stamp_ns: u64,
    /// Trajectory time [ns] (the `PlantState.sim_time_ns` base) at which
    /// `time_from_start = 0`; 0 = the `sim_time_ns` of the first state the
    /// controller handles after receiving the message.
    pub start_time_ns: u64,
    /// Points in use, `1..=64`.
    pub n_points: u32,
    /// [`TRAJ_FLAG_QD`], [`TRAJ_FLAG_QDD`].
    pub flags: u32,
    /// Time of each point after `start_time_ns` [ns], strictly increasing.
    pub time_from_start_ns: [u64; TRAJ_MAX_POINTS],
    /// Waypoints `x, y` [m], `θb, θ1, θ2, θ3` [rad].
    pub q: [[f64; 6]; TRAJ_MAX_POINTS],
    /// Their rates [m/s, rad/s] (if [`TRAJ_FLAG_QD`]).
    pub qd: [[f64; 6]; TRAJ_MAX_POINTS],
    /// Their accelerations [m/s², rad/s²] (if [`TRAJ_FLAG_QDD`]).
    pub qdd: [[f64; 6]; TRAJ_MAX_POINTS],
}

impl Trajectory {
    /// The ABI type name, identical in every language binding.
    pub const TYPE_NAME: &'static str = "omm::Trajectory.v1";

    /// An all-zero message (0 points: invalid until filled).
    pub const fn zeroed() -> Self {
        Self {
            seq: 0,
            stamp_ns: 0,
            start_time_ns: 0,
            n_points: 0,
            flags: 0,
            time_from_start_ns: [0; TRAJ_MAX_POINTS],
            q: [[0.0; 6]; TRAJ_MAX_POINTS],
            qd: [[0.0; 6]; TRAJ_MAX_POINTS],
            qdd: [[0.0; 6]; TRAJ_MAX_POINTS],
        }
    }
}

impl Default for Trajectory {
    fn default() -> Self {
        Self::zeroed()
    }
}

/// Default robot name in the service names.
pub const DEFAULT_ROBOT: &str = "robot0";

/// Longest accepted robot name (service names must stay short and portable).
pub const MAX_ROBOT_NAME_LEN: usize = 64;

/// Checks a robot name: 1..=64 ASCII characters of `[A-Za-z0-9_-]`.
pub fn validate_robot_name(name: &str) -> Result<(), String> {
    if name.is_empty() || name.len() > MAX_ROBOT_NAME_LEN {
        return Err(format!(
            "robot name '{name}' must have 1..={MAX_ROBOT_NAME_LEN} characters"
        ));
    }
    if !name
        .bytes()
        .all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-')
    {
        return Err(format!(
            "robot name '{name}' may contain only letters, digits, '_' and '-'"
        ));
    }
    Ok(())
}

/// `omm/<robot>/state`: `PlantState` publish-subscribe and its event service.
pub fn state_service(robot: &str) -> String {
    format!("omm/{robot}/state")
}

/// `omm/<robot>/command`: `Command` publish-subscribe (max_publishers = 1) and its event service.
pub fn command_service(robot: &str) -> String {
    format!("omm/{robot}/command")
}

/// `omm/<robot>/status`: `ControllerStatus` publish-subscribe and its event service.
pub fn status_service(robot: &str) -> String {
    format!("omm/{robot}/status")
}

/// `omm/<robot>/trajectory`: `Trajectory` publish-subscribe (max_publishers = 1,
/// history 0, subscriber buffer 16) and its event service.
pub fn trajectory_service(robot: &str) -> String {
    format!("omm/{robot}/trajectory")
}

/// QoS shared by all omm services (`docs/abi.md`).
pub mod qos {
    /// History size of every publisher.
    pub const HISTORY_SIZE: usize = 1;
    /// Buffer size of every subscriber (newest wins through safe overflow).
    pub const SUBSCRIBER_BUFFER: usize = 1;
    /// Maximum subscribers per service (monitors and tools may attach).
    pub const MAX_SUBSCRIBERS: usize = 8;
    /// Maximum nodes per service.
    pub const MAX_NODES: usize = 16;
    /// Maximum publishers on the command service: one controller per robot.
    pub const COMMAND_MAX_PUBLISHERS: usize = 1;
    /// Maximum publishers on the state and status services.
    pub const MAX_PUBLISHERS: usize = 2;
    /// Maximum publishers on the trajectory service: one sender at a time.
    pub const TRAJECTORY_MAX_PUBLISHERS: usize = 1;
    /// History of the trajectory service: 0, so a restarted controller never
    /// replays an old trajectory.
    pub const TRAJECTORY_HISTORY_SIZE: usize = 0;
    /// Subscriber buffer of the trajectory service: a burst of 16 messages is
    /// seen whole, none overwritten.
    pub const TRAJECTORY_SUBSCRIBER_BUFFER: usize = 16;
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::mem::{align_of, offset_of, size_of};

    #[test]
    fn plant_state_layout_matches_design_table() {
        assert_eq!(size_of::<PlantState>(), 232);
        assert_eq!(align_of::<PlantState>(), 8);
        assert_eq!(offset_of!(PlantState, seq), 0);
        assert_eq!(offset_of!(PlantState, sim_time_ns), 8);
        assert_eq!(offset_of!(PlantState, stamp_ns), 16);
        assert_eq!(offset_of!(PlantState, applied_command_seq), 24);
        assert_eq!(offset_of!(PlantState, q), 32);
        assert_eq!(offset_of!(PlantState, qd), 80);
        assert_eq!(offset_of!(PlantState, wheel), 128);
        assert_eq!(offset_of!(PlantState, wheel_rate), 176);
        assert_eq!(offset_of!(PlantState, status), 224);
        assert_eq!(offset_of!(PlantState, _pad), 228);
    }

    #[test]
    fn command_layout_matches_design_table() {
        assert_eq!(size_of::<Command>(), 112);
        assert_eq!(align_of::<Command>(), 8);
        assert_eq!(offset_of!(Command, seq), 0);
        assert_eq!(offset_of!(Command, state_seq), 8);
        assert_eq!(offset_of!(Command, stamp_ns), 16);
        assert_eq!(offset_of!(Command, valid_until_ns), 24);
        assert_eq!(offset_of!(Command, wheel_rate), 32);
        assert_eq!(offset_of!(Command, arm_torque), 80);
        assert_eq!(offset_of!(Command, mode), 104);
        assert_eq!(offset_of!(Command, _pad), 108);
    }

    #[test]
    fn controller_status_layout_matches_its_table() {
        assert_eq!(align_of::<ControllerStatus>(), 8);
        assert_eq!(offset_of!(ControllerStatus, seq), 0);
        assert_eq!(offset_of!(ControllerStatus, stamp_ns), 8);
        assert_eq!(offset_of!(ControllerStatus, state_seq), 16);
        assert_eq!(offset_of!(ControllerStatus, sim_time_ns), 24);
        assert_eq!(offset_of!(ControllerStatus, cycles), 32);
        assert_eq!(offset_of!(ControllerStatus, overruns), 40);
        assert_eq!(offset_of!(ControllerStatus, hold_cycles), 48);
        assert_eq!(offset_of!(ControllerStatus, seq_gaps), 56);
        assert_eq!(offset_of!(ControllerStatus, faults), 64);
        assert_eq!(offset_of!(ControllerStatus, error), 72);
        assert_eq!(offset_of!(ControllerStatus, rho_hat), 120);
        assert_eq!(offset_of!(ControllerStatus, w_norm), 144);
        assert_eq!(offset_of!(ControllerStatus, compute_ns_last), 152);
        assert_eq!(offset_of!(ControllerStatus, compute_ns_max), 160);
        assert_eq!(offset_of!(ControllerStatus, wake_latency_ns_max), 168);
        assert_eq!(offset_of!(ControllerStatus, mode), 176);
        assert_eq!(offset_of!(ControllerStatus, controller), 180);
        assert_eq!(offset_of!(ControllerStatus, hold_reason), 184);
        assert_eq!(offset_of!(ControllerStatus, _pad), 188);
        assert_eq!(size_of::<ControllerStatus>(), 336);
        assert_eq!(offset_of!(ControllerStatus, traj_active_seq), 192);
        assert_eq!(offset_of!(ControllerStatus, traj_time_left_ns), 200);
        assert_eq!(offset_of!(ControllerStatus, traj_accepted), 208);
        assert_eq!(offset_of!(ControllerStatus, traj_last_accepted_seq), 216);
        assert_eq!(offset_of!(ControllerStatus, traj_last_refused_seq), 224);
        assert_eq!(offset_of!(ControllerStatus, traj_refused), 232);
        assert_eq!(offset_of!(ControllerStatus, traj_last_refusal), 304);
        assert_eq!(offset_of!(ControllerStatus, reference), 308);
        assert_eq!(offset_of!(ControllerStatus, traj_pending), 312);
        assert_eq!(offset_of!(ControllerStatus, _pad2), 316);
        assert_eq!(offset_of!(ControllerStatus, foreign_samples), 320);
        assert_eq!(offset_of!(ControllerStatus, seq_resets), 328);
    }

    #[test]
    fn trajectory_layout_matches_design_table() {
        assert_eq!(size_of::<Trajectory>(), 9760);
        assert_eq!(align_of::<Trajectory>(), 8);
        assert_eq!(offset_of!(Trajectory, seq), 0);
        assert_eq!(offset_of!(Trajectory, stamp_ns), 8);
        assert_eq!(offset_of!(Trajectory, start_time_ns), 16);
        assert_eq!(offset_of!(Trajectory, n_points), 24);
        assert_eq!(offset_of!(Trajectory, flags), 28);
        assert_eq!(offset_of!(Trajectory, time_from_start_ns), 32);
        assert_eq!(offset_of!(Trajectory, q), 544);
        assert_eq!(offset_of!(Trajectory, qd), 3616);
        assert_eq!(offset_of!(Trajectory, qdd), 6688);
        assert_eq!(Trajectory::TYPE_NAME, "omm::Trajectory.v1");
        assert_eq!(trajectory_service("robot0"), "omm/robot0/trajectory");
    }

    #[test]
    fn type_names_are_the_abi_strings() {
        // SAFETY: `type_name` is an associated function without preconditions
        // beyond the type being ZeroCopySend, which the derive guarantees.
        unsafe {
            assert_eq!(
                <PlantState as iceoryx2::prelude::ZeroCopySend>::type_name(),
                "omm::PlantState.v1"
            );
            assert_eq!(
                <Command as iceoryx2::prelude::ZeroCopySend>::type_name(),
                "omm::Command.v1"
            );
            assert_eq!(
                <ControllerStatus as iceoryx2::prelude::ZeroCopySend>::type_name(),
                "omm::ControllerStatus.v3"
            );
        }
        assert_eq!(PlantState::TYPE_NAME, "omm::PlantState.v1");
        assert_eq!(Command::TYPE_NAME, "omm::Command.v1");
        assert_eq!(ControllerStatus::TYPE_NAME, "omm::ControllerStatus.v3");
    }

    #[test]
    fn service_names_follow_the_contract() {
        assert_eq!(state_service("robot0"), "omm/robot0/state");
        assert_eq!(command_service("r1"), "omm/r1/command");
        assert_eq!(status_service(DEFAULT_ROBOT), "omm/robot0/status");
        assert!(validate_robot_name("robot0").is_ok());
        assert!(validate_robot_name("").is_err());
        assert!(validate_robot_name("a/b").is_err());
    }
}
