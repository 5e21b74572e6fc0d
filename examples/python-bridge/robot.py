"""The device side of the Python bridge: where a real motor driver goes.

``bridge.py`` (the runtime: timing, iceoryx2, ABI v1, command staleness, safe
state, round trip) talks to the robot only through the :class:`Backend`
interface below. To drive a real robot, write a subclass that talks to your
motor drivers (CAN, EtherCAT, a vendor SDK, a serial line, ...) and select it
with ``bridge.py --backend module:Class``; nothing else changes.

Per period the runtime calls, in this order::

    backend.write_actuators(wheel_rate, arm_torque)   # already judged: a stale,
                                                      # missing or Hold command
                                                      # arrives as all zeros
    backend.advance(dt_s)                             # simulators only
    backend.read_sensors(state)                       # fill the measured fields
    # ... the runtime publishes `state` with seq, stamp_ns, status

Before the first period it calls ``read_sensors`` once (the initial state, seq
1); on exit it calls ``write_actuators`` with zeros and then ``close()``.

All of these run inside the 1 kHz loop: keep them short and non-blocking
(no logging, no waiting on a socket longer than a fraction of the period).

This module does not import iceoryx2; it only needs the ABI module
``omm_abi`` (for the ``STATUS_*`` bits and the ``PlantState`` fields).
"""

from __future__ import annotations

import math
from typing import Sequence

from omm_abi import STATUS_SIMULATED, PlantState

# ---------------------------------------------------------------------------
# The seam
# ---------------------------------------------------------------------------


class Backend:
    """Interface between the bridge runtime and the robot's drivers.

    Units are those of ABI v1 (docs/abi.md): SI, angles in rad,
    ``ζ = [φ1, η1, φ2, η2, φ3, η3]`` (rolling, steering of each castor wheel),
    ``q = [x, y, θb, θ1, θ2, θ3]``.
    """

    def read_sensors(self, out: PlantState) -> None:
        """Fill ``out.sim_time_ns`` (the device clock, e.g. the drive's
        timestamp or CLOCK_MONOTONIC since start), ``out.q``, ``out.qd``,
        ``out.wheel``, ``out.wheel_rate``.

        REAL DRIVER: read the six wheel encoders (rolling and steering) and
        the three arm joint encoders here; the platform pose ``q[0:3]`` comes
        from odometry (``platform_rates`` below, integrated) or, better, a
        localisation system. Do not touch ``seq``, ``stamp_ns``,
        ``applied_command_seq`` or ``status``: they are the runtime's.
        """
        raise NotImplementedError

    def write_actuators(
        self, wheel_rate: Sequence[float], arm_torque: Sequence[float]
    ) -> None:
        """Apply ``wheel_rate`` (6 drive-rate set-points ``ζ̇`` [rad/s]) and
        ``arm_torque`` (3 joint torques ``τ2`` [N·m]) for the coming period.

        REAL DRIVER: send the wheel-rate set-points to the six wheel servos
        (velocity mode) and the torques to the three arm drives (torque /
        current mode) here. Zeros mean the safe state: the runtime passes
        zeros whenever the command is missing, stale (past ``valid_until_ns``),
        ``Hold`` or non-finite.
        """
        raise NotImplementedError

    def advance(self, dt_s: float) -> None:
        """Let one period of ``dt_s`` seconds pass. A simulator integrates its
        model here; hardware does nothing (time passes by itself)."""

    def status_bits(self) -> int:
        """Status bits the device contributes: ``STATUS_ESTOP``,
        ``STATUS_ACTUATOR_FAULT``, ``STATUS_SIMULATED`` (omm_abi). With e-stop
        or actuator fault set, the runtime also writes the safe state.

        REAL DRIVER: map the drives' e-stop / fault flags here."""
        return 0

    def close(self) -> None:
        """Called once at exit, after the safe state was written. REAL
        DRIVER: disable the drives / close the bus here."""


# ---------------------------------------------------------------------------
# Kinematics: eq. (2) of the paper, as in shared/src/kinematics.rs
# ---------------------------------------------------------------------------

#: Mounting angles α_i of the three castor wheels (shared/src/kinematics.rs ALPHA).
ALPHA = (0.0, -2.0 * math.pi / 3.0, 2.0 * math.pi / 3.0)


def wheel_jacobian(r: float, d: float, big_d: float, theta_b: float, eta):
    """``J0(β, η)`` of eq. (2) exactly as ``omm_shared::kinematics::wheel_jacobian``:
    maps platform rates ``[ẋ, ẏ, θ̇b]`` to drive rates ``ζ̇`` (6×3, rows of
    ``[φ̇1, η̇1, φ̇2, η̇2, φ̇3, η̇3]``). ``tests/tests/python_bridge.rs`` compares
    it with the Rust function."""
    rows = []
    for i in range(3):
        beta = eta[i] + ALPHA[i] + theta_b
        sb, cb = math.sin(beta), math.cos(beta)
        se, ce = math.sin(eta[i]), math.cos(eta[i])
        rows.append((-cb / r, -sb / r, -big_d / r * se))
        rows.append((sb / d, -cb / d, -big_d / d * ce - 1.0))
    return rows


def platform_rates(j0, zeta_dot):
    """Least-squares platform rates ``q̇1 = J0⁺ ζ̇ = (J0ᵀJ0)⁻¹ J0ᵀ ζ̇``
    (eqs. 3–4); ``None`` if ``J0ᵀJ0`` is singular (never for d/D ≤ ½)."""
    # b = J0ᵀ ζ̇, a = J0ᵀ J0 (3×3, symmetric)
    b = [sum(j0[k][c] * zeta_dot[k] for k in range(6)) for c in range(3)]
    a = [[sum(j0[k][i] * j0[k][c] for k in range(6)) for c in range(3)] for i in range(3)]
    # Solve a x = b by Cramer's rule (3×3).
    det = (
        a[0][0] * (a[1][1] * a[2][2] - a[1][2] * a[2][1])
        - a[0][1] * (a[1][0] * a[2][2] - a[1][2] * a[2][0])
        + a[0][2] * (a[1][0] * a[2][1] - a[1][1] * a[2][0])
    )
    if not math.isfinite(det) or abs(det) < 1e-12:
        return None
    out = []
    for c in range(3):
        m = [row[:] for row in a]
        for i in range(3):
            m[i][c] = b[i]
        dc = (
            m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
        )
        out.append(dc / det)
    return out


# ---------------------------------------------------------------------------
# The example backend: a small simulated motor model
# ---------------------------------------------------------------------------


class SimulatedRobot(Backend):
    """A deliberately small motor-level model, structured like hardware:

    * **Wheel drives** (6: rolling φ_i and steering η_i of each castor) are
      velocity servos with a first-order lag: ``ζ̈ = (u − ζ̇) / T_w``,
      ``T_w = 1/(2π·20 Hz)`` ≈ 8 ms (the bandwidth of the Rust plant's
      ``first_order`` servo model), discretised exactly per period.
      The "encoders" report ``ζ`` and ``ζ̇``.
    * **Platform pose** ``[x, y, θb]`` is wheel odometry, exactly what a
      hardware bridge without a localisation system would publish: the
      least-squares rates ``q̇1 = J0⁺(β, η) ζ̇`` (eqs. 3–4), integrated.
    * **Arm joints** are independent torque-driven motors
      ``J_i θ̈_i + b_i θ̇_i = τ_i`` (exact discretisation per period), with
      ``J = [1.422, 0.5851, 0.0367] kg·m²`` — the diagonal of the actual
      robot's arm inertia ``M22`` at the paper's ``q(0)`` (``omm model
      --params actual --q 2,2,0.5,1,1,1``) — and ``b = [0.5, 0.3, 0.2]
      N·m·s/rad``. The coupling between the links and with the platform, the
      friction ``Δ2`` and the disturbance ``d2`` of the paper scenario are
      *not* modelled: this is a template for a bridge, not the reference
      plant (that is ``omm-plant``), so the controller tracks less well here.

    Wheel geometry: TABLE I, ``r = 0.1``, ``d = 0.05``, ``D = 0.2`` m.
    Initial state: the paper scenario's ``q(0) = [2, 2, 0.5, 1, 1, 1]``,
    ``q̇(0) = 0``, ``η(0) = 0``. ``sim_time_ns`` counts advanced periods.
    """

    R, D_OFFSET, BIG_D = 0.1, 0.05, 0.2
    WHEEL_TAU_S = 1.0 / (2.0 * math.pi * 20.0)
    ARM_INERTIA = (1.422, 0.5851, 0.0367)
    ARM_DAMPING = (0.5, 0.3, 0.2)

    def __init__(self, q0: Sequence[float] = (2.0, 2.0, 0.5, 1.0, 1.0, 1.0)):
        self.q = [float(v) for v in q0]
        self.qd = [0.0] * 6
        self.zeta = [0.0] * 6
        self.zeta_dot = [0.0] * 6
        self.u = [0.0] * 6
        self.tau = [0.0] * 3
        self.time_ns = 0

    def read_sensors(self, out: PlantState) -> None:
        out.sim_time_ns = self.time_ns
        out.q[:] = self.q
        out.qd[:] = self.qd
        out.wheel[:] = self.zeta
        out.wheel_rate[:] = self.zeta_dot

    def write_actuators(self, wheel_rate, arm_torque) -> None:
        self.u[:] = wheel_rate
        self.tau[:] = arm_torque

    def advance(self, dt_s: float) -> None:
        # Wheel servos: exact first-order step toward the set-point.
        a = 1.0 - math.exp(-dt_s / self.WHEEL_TAU_S)
        zeta, zd = self.zeta, self.zeta_dot
        for i in range(6):
            new = zd[i] + (self.u[i] - zd[i]) * a
            zeta[i] += 0.5 * (zd[i] + new) * dt_s
            zd[i] = new
        # Platform: odometry through the least-squares inverse of eq. (2).
        j0 = wheel_jacobian(
            self.R, self.D_OFFSET, self.BIG_D, self.q[2], (zeta[1], zeta[3], zeta[5])
        )
        v = platform_rates(j0, zd)
        if v is not None:
            for i in range(3):
                self.q[i] += 0.5 * (self.qd[i] + v[i]) * dt_s
                self.qd[i] = v[i]
        # Arm: J θ̈ + b θ̇ = τ per joint, exact step for constant τ.
        for i in range(3):
            j, b = self.ARM_INERTIA[i], self.ARM_DAMPING[i]
            e = math.exp(-b * dt_s / j)
            w0, w_inf = self.qd[3 + i], self.tau[i] / b
            w1 = w_inf + (w0 - w_inf) * e
            # ∫ w dt over the step, exactly
            self.q[3 + i] += w_inf * dt_s + (w0 - w_inf) * (j / b) * (1.0 - e)
            self.qd[3 + i] = w1
        self.time_ns += int(round(dt_s * 1e9))

    def status_bits(self) -> int:
        return STATUS_SIMULATED


# ---------------------------------------------------------------------------
# A skeleton for real hardware (copy it, fill in the driver calls)
# ---------------------------------------------------------------------------


class HardwareRobotSkeleton(Backend):
    """Where a real motor driver goes. Not runnable as is: every method says
    what to call. Select your finished class with
    ``bridge.py --backend mymodule:MyRobot``."""

    def __init__(self):
        # Open the bus / SDK, home or read absolute encoders, enable the
        # drives in velocity mode (wheels) and torque mode (arm) with zero
        # set-points. Do everything slow here, before the loop starts.
        raise NotImplementedError("HardwareRobotSkeleton: fill in your driver calls")

    def read_sensors(self, out: PlantState) -> None:
        # out.sim_time_ns = drive timestamp [ns] (or CLOCK_MONOTONIC - t0)
        # out.wheel[:] = [phi1, eta1, phi2, eta2, phi3, eta3]   (encoders, rad)
        # out.wheel_rate[:] = their rates                        (rad/s)
        # out.q[3:6], out.qd[3:6] = arm joint encoders and rates
        # out.q[0:3], out.qd[0:3] = odometry (platform_rates, integrated) or localisation
        raise NotImplementedError

    def write_actuators(self, wheel_rate, arm_torque) -> None:
        # drives.set_velocity(wheel_rate)    # six wheel servos [rad/s]
        # drives.set_torque(arm_torque)      # three arm joints [N·m]
        raise NotImplementedError

    def status_bits(self) -> int:
        # return (STATUS_ESTOP if estop_pressed else 0) | (STATUS_ACTUATOR_FAULT if drive_fault else 0)
        return 0

    def close(self) -> None:
        # drives.disable(); bus.close()
        pass
