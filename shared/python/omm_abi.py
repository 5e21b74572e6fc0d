"""ABI v1 of omm for Python: the fixed-layout samples exchanged over iceoryx2.

This module mirrors ``shared/src/abi.rs`` (DESIGN.md section 2) field for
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
    "CONTROLLER_AHC",
    "CONTROLLER_CTC",
    "CONTROLLER_TDE",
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

#: ``ControllerStatus.controller``: adaptive hybrid controller (CTC + RBFNN).
CONTROLLER_AHC = 0
#: ``ControllerStatus.controller``: computed-torque baseline.
CONTROLLER_CTC = 1
#: ``ControllerStatus.controller``: time-delay estimation baseline.
CONTROLLER_TDE = 2


class ControllerStatus(ctypes.Structure):
    """Low-rate status of the controller for monitors
    (type name ``omm::ControllerStatus.v1``, 192 bytes).

    ====== =================== ======== ==========================================
    offset field               type     meaning
    ====== =================== ======== ==========================================
    0      seq                 u64      +1 per status sample, starts at 1
    8      stamp_ns            u64      ``CLOCK_MONOTONIC`` when published
    16     state_seq           u64      seq of the last state used
    24     sim_time_ns         u64      ``sim_time_ns`` of that state
    32     cycles              u64      loop cycles since start
    40     overruns            u64      missed periods (skipped, never caught up)
    48     hold_cycles         u64      cycles that published ``Hold``
    56     seq_gaps            u64      states skipped because newest wins
    64     faults              u64      transitions from Run to Hold
    72     error               [f64; 6] ``q_d − q`` at the last Run cycle
    120    rho_hat             [f64; 3] RBFNN output ``ρ̂ = Ŵφ`` [rad/s²] (0 for CTC)
    144    w_norm              f64      Frobenius norm of ``Ŵ``
    152    compute_ns_last     u64      compute time of the last cycle
    160    compute_ns_max      u64      largest compute time so far
    168    wake_latency_ns_max u64      largest wake-up latency so far
    176    mode                u32      mode of the last command (0 Run, 1 Hold)
    180    controller          u32      0 AHC, 1 CTC, 2 TDE
    184    hold_reason         u32      ``HOLD_*`` bits of the last cycle, 0 in Run
    188    _pad                u32      0
    ====== =================== ======== ==========================================

    Fields:

    * ``seq``: +1 per status sample, starts at 1.
    * ``stamp_ns``: ``CLOCK_MONOTONIC`` [ns] when published.
    * ``state_seq``: seq of the last state used.
    * ``sim_time_ns``: ``sim_time_ns`` of that state.
    * ``cycles``: loop cycles since start.
    * ``overruns``: missed periods.
    * ``hold_cycles``: cycles that published ``Hold``.
    * ``seq_gaps``: states skipped because newest wins.
    * ``faults``: transitions from Run to Hold.
    * ``error``: ``q_d − q`` at the last Run cycle.
    * ``rho_hat``: RBFNN output ``ρ̂`` (0 for CTC).
    * ``w_norm``: Frobenius norm of ``Ŵ``.
    * ``compute_ns_last``: compute time of the last cycle [ns].
    * ``compute_ns_max``: largest compute time so far [ns].
    * ``wake_latency_ns_max``: largest wake-up latency so far [ns].
    * ``mode``: mode of the last command.
    * ``controller``: ``CONTROLLER_AHC``, ``CONTROLLER_CTC`` or ``CONTROLLER_TDE``.
    * ``hold_reason``: ``HOLD_*`` bits of the last cycle, 0 in Run.
    * ``_pad``: explicit padding, always 0.
    """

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
    ]

    @staticmethod
    def type_name() -> str:
        """The ABI type name iceoryx2 matches against the Rust ``#[type_name]``."""
        return "omm::ControllerStatus.v1"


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


# ---------------------------------------------------------------------------
# QoS shared by all omm services (DESIGN.md section 2)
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
