"""The ABI of omm for Python: the fixed-layout samples exchanged over iceoryx2.

This module mirrors ``shared/src/abi.rs`` (``docs/abi.md``) field for
field: same order, same types, same explicit padding. ``tests/tests/abi_bindings.rs``
imports it and compares every size, alignment, field offset, field type,
constant and string with the Rust definitions, so the two cannot drift. Edit
both together; changing a layout means a new type name (``.v2``).

Every field is little-endian (the native byte order of the supported targets),
SI units and angles in rad. Times are ``CLOCK_MONOTONIC`` nanoseconds unless
the name starts with ``sim_``.

The structures are plain ``ctypes.Structure`` classes; iceoryx2's Python
binding (``iceoryx2==0.9.3``, the version the Rust side pins) takes the
payload type name from their ``type_name()`` staticmethod and the size and
alignment from ``ctypes.sizeof`` / ``ctypes.alignment``, so a service created
here matches the Rust processes::

    import iceoryx2 as iox2
    from omm_abi import PlantState, state_service

    service = (
        node.service_builder(iox2.ServiceName.new(state_service("robot0")))
        .publish_subscribe(PlantState)
        .open_or_create()
    )

This module does not import iceoryx2, so it can be used (and tested) without it.
"""

from __future__ import annotations

import ctypes
import re

__all__ = [
    "PlantState",
    "Command",
    "ControllerStatus",
    "STATUS_SAFE_STATE",
    "STATUS_ESTOP",
    "STATUS_ACTUATOR_FAULT",
    "STATUS_SIMULATED",
    "MODE_RUN",
    "MODE_HOLD",
    "HOLD_NO_STATE",
    "HOLD_STALE",
    "HOLD_SEQ_STUCK",
    "HOLD_NON_FINITE",
    "HOLD_OUT_OF_RANGE",
    "HOLD_REARMING",
    "HOLD_PLANT_FAULT",
    "HOLD_SHUTDOWN",
    "HOLD_FOREIGN",
    "CONTROLLER_AHC",
    "CONTROLLER_CTC",
    "REFERENCE_SCENARIO",
    "REFERENCE_TRAJECTORY",
    "Trajectory",
    "TRAJ_MAX_POINTS",
    "TRAJ_FLAG_QD",
    "TRAJ_FLAG_QDD",
    "TRAJ_REFUSED_N_POINTS",
    "TRAJ_REFUSED_NON_FINITE",
    "TRAJ_REFUSED_TIMES",
    "TRAJ_REFUSED_ENVELOPE",
    "TRAJ_REFUSED_RATE",
    "TRAJ_REFUSED_PAST",
    "TRAJ_REFUSED_JUMP",
    "TRAJ_REFUSED_QUEUE_FULL",
    "TRAJ_REFUSED_NOT_FOLLOWING",
    "TRAJ_REFUSAL_REASONS",
    "refusal_reason_name",
    "trajectory_service",
    "QOS_TRAJECTORY_MAX_PUBLISHERS",
    "QOS_TRAJECTORY_HISTORY_SIZE",
    "QOS_TRAJECTORY_SUBSCRIBER_BUFFER",
    "CONTROLLER_TDE",
    "CONTROLLER_AHC_TDE",
    "DEFAULT_ROBOT",
    "MAX_ROBOT_NAME_LEN",
    "validate_robot_name",
    "state_service",
    "command_service",
    "status_service",
    "QOS_HISTORY_SIZE",
    "QOS_SUBSCRIBER_BUFFER",
    "QOS_MAX_SUBSCRIBERS",
    "QOS_MAX_NODES",
    "QOS_COMMAND_MAX_PUBLISHERS",
    "QOS_MAX_PUBLISHERS",
]

_u64 = ctypes.c_uint64
_u32 = ctypes.c_uint32
_f64 = ctypes.c_double

# ---------------------------------------------------------------------------
# PlantState
# ---------------------------------------------------------------------------

#: ``PlantState.status`` bit 0: safe state engaged (no command, or a stale / invalid one).
STATUS_SAFE_STATE = 1 << 0
#: ``PlantState.status`` bit 1: emergency stop engaged.
STATUS_ESTOP = 1 << 1
#: ``PlantState.status`` bit 2: actuator fault.
STATUS_ACTUATOR_FAULT = 1 << 2
#: ``PlantState.status`` bit 3: the state comes from a simulator, not hardware.
STATUS_SIMULATED = 1 << 3


class PlantState(ctypes.Structure):
    """State of the robot as published by the plant or a hardware bridge
    (type name ``omm::PlantState.v1``, 232 bytes).

    ====== =================== ========
    offset field               type
    ====== =================== ========
    0      seq                 u64
    8      sim_time_ns         u64
    16     stamp_ns            u64
    24     applied_command_seq u64
    32     q                   [f64; 6]
    80     qd                  [f64; 6]
    128    wheel               [f64; 6]
    176    wheel_rate          [f64; 6]
    224    status              u32
    228    _pad                u32
    ====== =================== ========

    Fields:

    * ``seq``: +1 per published sample, starts at 1.
    * ``sim_time_ns``: plant time [ns] (simulated or hardware clock); the
      controller evaluates the desired trajectory at this time.
    * ``stamp_ns``: ``CLOCK_MONOTONIC`` [ns] when published.
    * ``applied_command_seq``: seq of the command applied during the step that
      produced this state, 0 if none.
    * ``q``: ``q = [x, y, θb, θ1, θ2, θ3]`` [m, m, rad, rad, rad, rad].
    * ``qd``: ``q̇`` [m/s, rad/s].
    * ``wheel``: ``ζ = [φ1, η1, φ2, η2, φ3, η3]`` [rad] (rolling, steering of
      each castor).
    * ``wheel_rate``: ``ζ̇`` [rad/s].
    * ``status``: bit 0 safe state, bit 1 e-stop, bit 2 actuator fault, bit 3
      simulated (``STATUS_*``).
    * ``_pad``: explicit padding, always 0.
    """

    _fields_ = [
        ("seq", _u64),
        ("sim_time_ns", _u64),
        ("stamp_ns", _u64),
        ("applied_command_seq", _u64),
        ("q", _f64 * 6),
        ("qd", _f64 * 6),
        ("wheel", _f64 * 6),
        ("wheel_rate", _f64 * 6),
        ("status", _u32),
        ("_pad", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        """The ABI type name iceoryx2 matches against the Rust ``#[type_name]``."""
        return "omm::PlantState.v1"


# ---------------------------------------------------------------------------
# Command
# ---------------------------------------------------------------------------

#: ``Command.mode``: track (apply ``wheel_rate`` and ``arm_torque``).
MODE_RUN = 0
#: ``Command.mode``: hold (wheels to zero rate, arm torque zero).
MODE_HOLD = 1


class Command(ctypes.Structure):
    """Command from the controller (type name ``omm::Command.v1``, 112 bytes).

    ====== ============== ========
    offset field          type
    ====== ============== ========
    0      seq            u64
    8      state_seq      u64
    16     stamp_ns       u64
    24     valid_until_ns u64
    32     wheel_rate     [f64; 6]
    80     arm_torque     [f64; 3]
    104    mode           u32
    108    _pad           u32
    ====== ============== ========

    Fields:

    * ``seq``: +1 per command, starts at 1.
    * ``state_seq``: ``PlantState.seq`` this command was computed from.
    * ``stamp_ns``: ``CLOCK_MONOTONIC`` [ns] when published.
    * ``valid_until_ns``: after this ``CLOCK_MONOTONIC`` instant [ns] the
      receiver must treat the command as stale.
    * ``wheel_rate``: ``ζ̇`` command, eq. (10) ``u1`` [rad/s], order
      ``φ̇1, η̇1, φ̇2, η̇2, φ̇3, η̇3``.
    * ``arm_torque``: ``τ2``, eq. (16) ``u2`` [N·m].
    * ``mode``: ``MODE_RUN`` or ``MODE_HOLD``.
    * ``_pad``: explicit padding, always 0.
    """

    _fields_ = [
        ("seq", _u64),
        ("state_seq", _u64),
        ("stamp_ns", _u64),
        ("valid_until_ns", _u64),
        ("wheel_rate", _f64 * 6),
        ("arm_torque", _f64 * 3),
        ("mode", _u32),
        ("_pad", _u32),
    ]

    @staticmethod
    def type_name() -> str:
        """The ABI type name iceoryx2 matches against the Rust ``#[type_name]``."""
        return "omm::Command.v1"


# ---------------------------------------------------------------------------
# ControllerStatus
# ---------------------------------------------------------------------------

#: ``ControllerStatus.hold_reason`` bit: no state received yet.
HOLD_NO_STATE = 1 << 0
#: ``ControllerStatus.hold_reason`` bit: state older than ``state_timeout``.
HOLD_STALE = 1 << 1
#: ``ControllerStatus.hold_reason`` bit: state seq did not advance within ``state_timeout``.
HOLD_SEQ_STUCK = 1 << 2
#: ``ControllerStatus.hold_reason`` bit: non-finite value in the state.
HOLD_NON_FINITE = 1 << 3
#: ``ControllerStatus.hold_reason`` bit: a value outside its configured range.
HOLD_OUT_OF_RANGE = 1 << 4
#: ``ControllerStatus.hold_reason`` bit: re-arming, waiting for N consecutive good states.
HOLD_REARMING = 1 << 5
#: ``ControllerStatus.hold_reason`` bit: the plant reports e-stop or actuator fault.
HOLD_PLANT_FAULT = 1 << 6
#: ``ControllerStatus.hold_reason`` bit: shutting down (final Hold).
HOLD_SHUTDOWN = 1 << 7
#: ``ControllerStatus.hold_reason`` bit: samples from a publisher other than the armed one kept arriving on ``omm/<robot>/state`` for longer than ``state_timeout``.
HOLD_FOREIGN = 1 << 8

#: ``ControllerStatus.controller``: adaptive hybrid controller (CTC + RBFNN).
CONTROLLER_AHC = 0
#: ``ControllerStatus.controller``: computed-torque baseline.
CONTROLLER_CTC = 1
#: ``ControllerStatus.controller``: time-delay estimation baseline.
CONTROLLER_TDE = 2
#: ``ControllerStatus.controller``: TDE with an RBF network learning its error (AHC-TDE).
CONTROLLER_AHC_TDE = 3


#: ``ControllerStatus.reference``: the scenario's built-in trajectory.
REFERENCE_SCENARIO = 0
#: ``ControllerStatus.reference``: trajectories received on ``omm/<robot>/trajectory``.
REFERENCE_TRAJECTORY = 1

#: Number of refusal reasons (``ControllerStatus.traj_refused`` length).
TRAJ_REFUSAL_REASONS = 9


class ControllerStatus(ctypes.Structure):
    """Low-rate status of the controller for monitors
    (type name ``omm::ControllerStatus.v3``, 336 bytes). Offsets 0..192 are
    those of ``ControllerStatus.v1``; v2 added the trajectory fields
    (192..320); v3 adds ``foreign_samples`` and ``seq_resets`` (320..336).

    ====== ====================== ========= ===================================    """

    _fields_ = [
        ("seq", _u64),
        ("stamp_ns", _u64),
        ("state_seq", _u64),
        ("sim_time_ns", _u64),
        ("cycles", _u64),
        ("overruns", _u64),
        ("hold_cycles", _u64),
        ("seq_gaps", _u64),
        ("faults", _u64),
        ("error", _f64 * 6),
        ("rho_hat", _f64 * 3),
        ("w_norm", _f64),
        ("compute_ns_last", _u64),
        ("compute_ns_max", _u64),
        ("wake_latency_ns_max", _u64),
        ("mode", _u32),
        ("controller", _u32),
        ("hold_reason", _u32),
        ("_pad", _u32),
        ("traj_active_seq", _u64),
        ("traj_time_left_ns", _u64),
        ("traj_accepted", _u64),
        ("traj_last_accepted_seq", _u64),
        ("traj_last_refused_seq", _u64),
        ("traj_refused", _u64 * TRAJ_REFUSAL_REASONS),
        ("traj_last_refusal", _u32),
        ("reference", _u32),
        ("traj_pending", _u32),
        ("_pad2", _u32),
        ("foreign_samples", _u64),
        ("seq_resets", _u64),
    ]

    @staticmethod
    def type_name() -> str:
        """The ABI type name iceoryx2 matches against the Rust ``#[type_name]``."""
        return "omm::ControllerStatus.v3"


# ---------------------------------------------------------------------------
# Trajectory
# ---------------------------------------------------------------------------

#: Points in one ``Trajectory`` message.
TRAJ_MAX_POINTS = 64
#: ``Trajectory.flags`` bit 0: ``qd`` given (else the controller derives the rates).
TRAJ_FLAG_QD = 1 << 0
#: ``Trajectory.flags`` bit 1: ``qdd`` given (else the controller derives the accelerations).
TRAJ_FLAG_QDD = 1 << 1

#: Refusal reason: ``n_points`` outside ``1..=64``, or unknown ``flags`` bits.
TRAJ_REFUSED_N_POINTS = 1
#: Refusal reason: a non-finite value among the points in use.
TRAJ_REFUSED_NON_FINITE = 2
#: Refusal reason: ``time_from_start_ns`` not strictly increasing.
TRAJ_REFUSED_TIMES = 3
#: Refusal reason: a position outside the configured envelope.
TRAJ_REFUSED_ENVELOPE = 4
#: Refusal reason: an implied or given rate above the configured limit.
TRAJ_REFUSED_RATE = 5
#: Refusal reason: every point lies in the past.
TRAJ_REFUSED_PAST = 6
#: Refusal reason: a first point at ``time_from_start = 0`` farther than ``max_jump`` from the desired state.
TRAJ_REFUSED_JUMP = 7
#: Refusal reason: 16 accepted messages already wait for their start.
TRAJ_REFUSED_QUEUE_FULL = 8
#: Refusal reason: the controller follows its scenario (``reference = "scenario"``).
TRAJ_REFUSED_NOT_FOLLOWING = 9

_REFUSALS = {
    TRAJ_REFUSED_N_POINTS: "n_points out of 1..=64 (or unknown flag bits)",
    TRAJ_REFUSED_NON_FINITE: "a non-finite value",
    TRAJ_REFUSED_TIMES: "time_from_start_ns not strictly increasing",
    TRAJ_REFUSED_ENVELOPE: "a position outside the configured envelope",
    TRAJ_REFUSED_RATE: "a rate above the configured limit",
    TRAJ_REFUSED_PAST: "every point is in the past",
    TRAJ_REFUSED_JUMP: "the first point at time_from_start = 0 is farther than max_jump from the desired state",
    TRAJ_REFUSED_QUEUE_FULL: "16 accepted messages already wait for their start",
    TRAJ_REFUSED_NOT_FOLLOWING: "the controller follows its scenario (reference = scenario)",
}


def refusal_reason_name(code: int) -> str:
    """A short description of a ``TRAJ_REFUSED_*`` code (the Rust text)."""
    return _REFUSALS.get(code, "unknown reason")


class Trajectory(ctypes.Structure):
    """The desired motion, joint-trajectory-controller style
    (type name ``omm::Trajectory.v1``, 9 760 bytes).

    ====== ================== ============== ==========================================
    offset field              type           meaning
    ====== ================== ============== ==========================================
    0      seq                u64            +1 per message, starts at 1
    8      stamp_ns           u64            ``CLOCK_MONOTONIC`` when published
    16     start_time_ns      u64            trajectory time (``PlantState.sim_time_ns`` base) of ``time_from_start = 0``; 0 = the first state handled after receipt
    24     n_points           u32            1..=64
    28     flags              u32            bit 0 ``qd`` given, bit 1 ``qdd`` given
    32     time_from_start_ns [u64; 64]      strictly increasing over the first ``n_points``
    544    q                  [[f64; 6]; 64] waypoints x, y [m], θb, θ1, θ2, θ3 [rad]
    3616   qd                 [[f64; 6]; 64] their rates (if bit 0)
    6688   qdd                [[f64; 6]; 64] their accelerations (if bit 1)
    ====== ================== ============== ==========================================
    """

    _fields_ = [
        ("seq", _u64),
        ("stamp_ns", _u64),
        ("start_time_ns", _u64),
        ("n_points", _u32),
        ("flags", _u32),
        ("time_from_start_ns", _u64 * TRAJ_MAX_POINTS),
        ("q", _f64 * 6 * TRAJ_MAX_POINTS),
        ("qd", _f64 * 6 * TRAJ_MAX_POINTS),
        ("qdd", _f64 * 6 * TRAJ_MAX_POINTS),
    ]

    @staticmethod
    def type_name() -> str:
        """The ABI type name iceoryx2 matches against the Rust ``#[type_name]``."""
        return "omm::Trajectory.v1"


# ---------------------------------------------------------------------------
# Service names
# ---------------------------------------------------------------------------

#: Default robot name in the service names.
DEFAULT_ROBOT = "robot0"

#: Longest accepted robot name (service names must stay short and portable).
MAX_ROBOT_NAME_LEN = 64

_ROBOT_NAME = re.compile(r"[A-Za-z0-9_-]+")


def validate_robot_name(name: str) -> None:
    """Checks a robot name: 1..=64 characters of ``[A-Za-z0-9_-]``.

    Raises ``ValueError`` with the same message as the Rust check. The length
    is counted in bytes of UTF-8, like Rust's ``str::len``.
    """
    if len(name) == 0 or len(name.encode("utf-8")) > MAX_ROBOT_NAME_LEN:
        raise ValueError(
            f"robot name '{name}' must have 1..={MAX_ROBOT_NAME_LEN} characters"
        )
    if _ROBOT_NAME.fullmatch(name) is None:
        raise ValueError(
            f"robot name '{name}' may contain only letters, digits, '_' and '-'"
        )


def state_service(robot: str) -> str:
    """``omm/<robot>/state``: ``PlantState`` publish-subscribe and its event service."""
    return f"omm/{robot}/state"


def command_service(robot: str) -> str:
    """``omm/<robot>/command``: ``Command`` publish-subscribe (max_publishers = 1) and its event service."""
    return f"omm/{robot}/command"


def status_service(robot: str) -> str:
    """``omm/<robot>/status``: ``ControllerStatus`` publish-subscribe and its event service."""
    return f"omm/{robot}/status"


def trajectory_service(robot: str) -> str:
    """``omm/<robot>/trajectory``: ``Trajectory`` publish-subscribe (max_publishers = 1,
    history 0, subscriber buffer 16) and its event service."""
    return f"omm/{robot}/trajectory"


# ---------------------------------------------------------------------------
# QoS shared by all omm services (docs/abi.md)
# ---------------------------------------------------------------------------

#: History size of every publisher.
QOS_HISTORY_SIZE = 1
#: Buffer size of every subscriber (newest wins through safe overflow).
QOS_SUBSCRIBER_BUFFER = 1
#: Maximum subscribers per service (monitors and tools may attach).
QOS_MAX_SUBSCRIBERS = 8
#: Maximum nodes per service.
QOS_MAX_NODES = 16
#: Maximum publishers on the command service: one controller per robot.
QOS_COMMAND_MAX_PUBLISHERS = 1
#: Maximum publishers on the state and status services.
QOS_MAX_PUBLISHERS = 2
#: Maximum publishers on the trajectory service: one sender at a time.
QOS_TRAJECTORY_MAX_PUBLISHERS = 1
#: History of the trajectory service: 0, so a restarted controller never replays an old trajectory.
QOS_TRAJECTORY_HISTORY_SIZE = 0
#: Subscriber buffer of the trajectory service: a burst of 16 messages is seen whole.
QOS_TRAJECTORY_SUBSCRIBER_BUFFER = 16
