//! The flight recorder (`docs/recording.md`): the record types, the ring
//! file the loop copies them into ([`ring`]), and the MCAP file a writer
//! thread appends them to ([`file`]).
//!
//! Every record type is a `#[repr(C)]` struct of little-endian integers and
//! floats, each field at an offset that is a multiple of its size, whose
//! first field is its `seq` (u64) and whose size is a multiple of 8. That
//! layout is exactly the CDR encoding (ROS 2 `ros2msg`) of the flat message
//! definition in the type's `SCHEMA`, behind CDR's 4-byte encapsulation
//! header: writing a record to MCAP is a copy, and Foxglove and the Python
//! `mcap-ros2-support` package decode it by its schema.

pub mod file;
pub mod ring;
pub mod toolkit;

pub use toolkit::decode;

use crate::abi::{Command, PlantState, Trajectory};

/// A fixed-size plain record: every bit pattern is valid, no padding bytes
/// (explicit `pad` fields instead), the first 8 bytes are the seq.
///
/// # Safety
///
/// Implement only for `#[repr(C)]` types made of integers, floats and
/// arrays or `#[repr(C)]` structs of them, with no implicit padding, whose
/// first field is a `u64` seq.
pub unsafe trait PlainRecord: Copy + Send + 'static {
    /// Type name (ring header, MCAP metadata), e.g. `omm::ControllerCycle.v1`.
    const TYPE_NAME: &'static str;
    /// ros2msg schema name, e.g. `omm_msgs/msg/ControllerCycle`.
    const SCHEMA_NAME: &'static str;
    /// ros2msg definition (flat) matching the layout field for field.
    const SCHEMA: &'static str;
    /// MCAP topic.
    const TOPIC: &'static str;

    /// All zeros.
    fn zeroed() -> Self {
        // SAFETY: every bit pattern (zeros included) is valid (trait contract).
        unsafe { std::mem::zeroed() }
    }

    /// The record's bytes.
    #[inline]
    fn as_bytes(&self) -> &[u8] {
        // SAFETY: plain data without padding (trait contract).
        unsafe {
            std::slice::from_raw_parts(
                (self as *const Self).cast::<u8>(),
                std::mem::size_of::<Self>(),
            )
        }
    }

    /// A record from exactly `size_of::<Self>()` bytes.
    fn from_bytes(b: &[u8]) -> Option<Self> {
        if b.len() != std::mem::size_of::<Self>() {
            return None;
        }
        // SAFETY: length checked, every bit pattern valid.
        Some(unsafe { std::ptr::read_unaligned(b.as_ptr().cast::<Self>()) })
    }

    /// The record's seq (its first 8 bytes).
    fn seq(&self) -> u64 {
        u64::from_le_bytes(self.as_bytes()[..8].try_into().unwrap())
    }
}

/// `ControllerCycle.flags`: a state was received this cycle (`state` holds it).
pub const CYCLE_RECEIVED: u32 = 1 << 0;
/// `ControllerCycle.flags`: the state is new (its seq advanced).
pub const CYCLE_FRESH: u32 = 1 << 1;
/// `ControllerCycle.flags`: the law ran on it (a Run command computed).
pub const CYCLE_LAW_RAN: u32 = 1 << 2;
/// `ControllerCycle.flags`: the cycle re-armed (left Hold).
pub const CYCLE_REARMED: u32 = 1 << 3;
/// `ControllerCycle.flags`: the law's output was not finite (Hold, weights reset).
pub const CYCLE_LAW_FAULT: u32 = 1 << 4;
/// `ControllerCycle.flags`: the final Hold sent after the loop.
pub const CYCLE_SHUTDOWN: u32 = 1 << 5;
/// `ControllerCycle.flags`: a last state exists (`used_*` and the error refer to it).
pub const CYCLE_HAS_STATE: u32 = 1 << 6;
/// `ControllerCycle.flags`: Run repeated the last command (no new state yet).
pub const CYCLE_REPEATED: u32 = 1 << 7;

/// One cycle of `omm-controller` (type `omm::ControllerCycle.v1`, 696 bytes).
///
/// Times are `CLOCK_MONOTONIC` [ns] unless named `sim_`.
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct ControllerCycle {
    /// Cycle number, 1, 2, … (the final Hold is the last one).
    pub seq: u64,
    /// When the state was read (the instant the safety rules judge).
    pub t_read_ns: u64,
    /// When the cycle woke (realtime: after the sleep; else = `t_read_ns`).
    pub wake_ns: u64,
    /// Wake-up latency (realtime), 0 in the other modes.
    pub wake_latency_ns: u64,
    /// State read → command published.
    pub compute_ns: u64,
    /// `t_read_ns − stamp_ns` of the last state, 0 without one.
    pub state_age_ns: u64,
    /// Missed periods so far (realtime).
    pub overruns: u64,
    /// `CYCLE_*` bits.
    pub flags: u32,
    /// `HOLD_*` bits (0 in Run).
    pub hold_reason: u32,
    /// The state received this cycle (zeros when none: `CYCLE_RECEIVED` clear).
    pub state: PlantState,
    /// The command sent.
    pub command: Command,
    /// `sim_time_ns` of the last state (the trajectory time of this cycle).
    pub sim_time_ns: u64,
    /// Desired `q_d` at that time.
    pub q_des: [f64; 6],
    /// Desired `q̇_d`.
    pub qd_des: [f64; 6],
    /// Desired `q̈_d`.
    pub qdd_des: [f64; 6],
    /// `q_d − q` of the last state.
    pub error: [f64; 6],
    /// The last state's `q` (the one the error refers to).
    pub q: [f64; 6],
    /// `ρ̂` (0 for CTC/TDE).
    pub rho_hat: [f64; 3],
    /// `‖Ŵ‖_F` (0 for CTC/TDE).
    pub w_norm: f64,
    /// Seq of the trajectory message in force, 0 = none.
    pub traj_active_seq: u64,
}

// SAFETY: repr(C), integers/floats/plain structs, no implicit padding
// (checked by the layout test), first field the u64 seq.
unsafe impl PlainRecord for ControllerCycle {
    const TYPE_NAME: &'static str = "omm::ControllerCycle.v1";
    const SCHEMA_NAME: &'static str = "omm_msgs/msg/ControllerCycle";
    const TOPIC: &'static str = "/controller/cycle";
    const SCHEMA: &'static str = "\
# One cycle of omm-controller (omm::ControllerCycle.v1). Times CLOCK_MONOTONIC ns unless sim_.
uint64 seq
uint64 t_read_ns
uint64 wake_ns
uint64 wake_latency_ns
uint64 compute_ns
uint64 state_age_ns
uint64 overruns
uint32 flags
uint32 hold_reason
uint64 state_seq
uint64 state_sim_time_ns
uint64 state_stamp_ns
uint64 state_applied_command_seq
float64[6] state_q
float64[6] state_qd
float64[6] state_wheel
float64[6] state_wheel_rate
uint32 state_status
uint32 state_pad
uint64 command_seq
uint64 command_state_seq
uint64 command_stamp_ns
uint64 command_valid_until_ns
float64[6] command_wheel_rate
float64[3] command_arm_torque
uint32 command_mode
uint32 command_pad
uint64 sim_time_ns
float64[6] q_des
float64[6] qd_des
float64[6] qdd_des
float64[6] error
float64[6] q
float64[3] rho_hat
float64 w_norm
uint64 traj_active_seq
";
}

/// One trajectory message the controller took from `omm/<robot>/trajectory`
/// (type `omm::TrajectoryEvent.v1`, 9 784 bytes).
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct TrajectoryEvent {
    /// Event number, 1, 2, …
    pub seq: u64,
    /// The [`ControllerCycle::seq`] of the cycle that took it.
    pub cycle: u64,
    /// 0 accepted, else the `TRAJ_REFUSED_*` reason.
    pub outcome: u32,
    /// Always 0.
    pub pad: u32,
    /// The message as received.
    pub msg: Trajectory,
}

// SAFETY: as for ControllerCycle.
unsafe impl PlainRecord for TrajectoryEvent {
    const TYPE_NAME: &'static str = "omm::TrajectoryEvent.v1";
    const SCHEMA_NAME: &'static str = "omm_msgs/msg/TrajectoryEvent";
    const TOPIC: &'static str = "/controller/trajectory";
    const SCHEMA: &'static str = "\
# A trajectory message taken by omm-controller (omm::TrajectoryEvent.v1). outcome 0 accepted, else TRAJ_REFUSED_*.
uint64 seq
uint64 cycle
uint32 outcome
uint32 pad
uint64 msg_seq
uint64 msg_stamp_ns
uint64 msg_start_time_ns
uint32 msg_n_points
uint32 msg_flags
uint64[64] msg_time_from_start_ns
float64[384] msg_q
float64[384] msg_qd
float64[384] msg_qdd
";
}

/// `PlantCycle.flags`: the safe state was applied this period.
pub const PLANT_SAFE_STATE: u32 = 1 << 0;
/// `PlantCycle.flags`: a command was applied (`command` holds it).
pub const PLANT_COMMAND_APPLIED: u32 = 1 << 1;
/// `PlantCycle.flags`: lockstep timeout or paced deadline missed.
pub const PLANT_LATE: u32 = 1 << 2;

/// One period of the plant/bridge runtime (type `omm::PlantCycle.v1`, 376 bytes).
#[derive(Debug, Clone, Copy, PartialEq)]
#[repr(C)]
pub struct PlantCycle {
    /// Period number, 1, 2, …
    pub seq: u64,
    /// `CLOCK_MONOTONIC` [ns] of the record.
    pub stamp_ns: u64,
    /// Safe-state periods so far.
    pub safe_state_cycles: u64,
    /// `PLANT_*` bits.
    pub flags: u32,
    /// Safe-state reason code of the runtime's verdict (0 = command applied).
    pub reason: u32,
    /// The state published this period.
    pub state: PlantState,
    /// The command applied (zeros in the safe state without one).
    pub command: Command,
}

// SAFETY: as for ControllerCycle.
unsafe impl PlainRecord for PlantCycle {
    const TYPE_NAME: &'static str = "omm::PlantCycle.v1";
    const SCHEMA_NAME: &'static str = "omm_msgs/msg/PlantCycle";
    const TOPIC: &'static str = "/plant/cycle";
    const SCHEMA: &'static str = "\
# One period of the omm plant/bridge runtime (omm::PlantCycle.v1). Times CLOCK_MONOTONIC ns unless sim_.
uint64 seq
uint64 stamp_ns
uint64 safe_state_cycles
uint32 flags
uint32 reason
uint64 state_seq
uint64 state_sim_time_ns
uint64 state_stamp_ns
uint64 state_applied_command_seq
float64[6] state_q
float64[6] state_qd
float64[6] state_wheel
float64[6] state_wheel_rate
uint32 state_status
uint32 state_pad
uint64 command_seq
uint64 command_state_seq
uint64 command_stamp_ns
uint64 command_valid_until_ns
float64[6] command_wheel_rate
float64[3] command_arm_torque
uint32 command_mode
uint32 command_pad
";
}

impl file::Stamped for ControllerCycle {
    fn stamp_ns(&self) -> u64 {
        self.command.stamp_ns
    }
}

impl file::Stamped for TrajectoryEvent {
    fn stamp_ns(&self) -> u64 {
        self.msg.stamp_ns
    }
}

impl file::Stamped for PlantCycle {
    fn stamp_ns(&self) -> u64 {
        self.stamp_ns
    }
}

/// Bytes a ros2msg flat definition occupies in CDR (after the 4-byte
/// header), with CDR alignment; `None` for a type this parser does not know.
/// Used to check that a schema matches its struct.
pub fn cdr_size_of_schema(schema: &str) -> Option<usize> {
    let mut off = 0usize;
    for line in schema.lines() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let ty = line.split_whitespace().next()?;
        let (base, n) = match ty.split_once('[') {
            Some((b, rest)) => (b, rest.trim_end_matches(']').parse::<usize>().ok()?),
            None => (ty, 1),
        };
        let size = match base {
            "uint64" | "int64" | "float64" => 8,
            "uint32" | "int32" | "float32" => 4,
            _ => return None,
        };
        off = off.div_ceil(size) * size + size * n;
    }
    Some(off)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::mem::{offset_of, size_of};

    #[test]
    fn layouts_are_their_cdr_encoding() {
        assert_eq!(size_of::<ControllerCycle>(), 696);
        assert_eq!(size_of::<TrajectoryEvent>(), 9784);
        assert_eq!(size_of::<PlantCycle>(), 376);
        assert_eq!(offset_of!(ControllerCycle, state), 64);
        assert_eq!(offset_of!(ControllerCycle, command), 296);
        assert_eq!(offset_of!(ControllerCycle, traj_active_seq), 688);
        assert_eq!(offset_of!(PlantCycle, command), 264);
        assert_eq!(
            cdr_size_of_schema(ControllerCycle::SCHEMA),
            Some(size_of::<ControllerCycle>())
        );
        assert_eq!(
            cdr_size_of_schema(TrajectoryEvent::SCHEMA),
            Some(size_of::<TrajectoryEvent>())
        );
        assert_eq!(
            cdr_size_of_schema(PlantCycle::SCHEMA),
            Some(size_of::<PlantCycle>())
        );
    }
}
