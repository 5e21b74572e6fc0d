#!/usr/bin/env python3
"""omm's ROS 2 bridge: joint states, diagnostics and trajectories on real DDS.

A ROS 2 node (rclpy on Fast DDS, from the PyPI wheels in
``examples/ros2/requirements.txt``) beside ``omm-controller``. It reads omm's
iceoryx2 services with the official iceoryx2 Python package (pinned to the
Rust side's 0.9.3) and never takes part in the 1 kHz loop: it subscribes to
``omm/<robot>/state`` (the plant's publisher) and ``omm/<robot>/status``
(the controller's telemetry thread), and only with
``--allow-inbound-trajectory`` publishes on ``omm/<robot>/trajectory``.
It never subscribes to ``omm/<robot>/command`` unless ``--effort`` asks for it
(see docs/ros2.md, "Effort").

Out (always):

* ``/joint_states`` (``sensor_msgs/JointState``) at ``--rate`` (default
  100 Hz): the newest state, published only when it is new. 12 joints: the
  six of ``q`` and the six wheel drives; ``position``, ``velocity``;
  ``header.stamp`` = the state's ``stamp_ns`` (``CLOCK_MONOTONIC``) on the
  ROS clock (``CLOCK_REALTIME``, offset taken at start).
* ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``) at 1 Hz: the
  controller (Run/Hold and why, counters, compute and wake-up figures,
  trajectories) and this bridge (messages, refusals with their reason).
* ``/omm/<robot>/tracking_error`` (``sensor_msgs/JointState``): ``q_d − q``
  of the six axes in ``position``, one message per new status sample.

In (only with ``--allow-inbound-trajectory``):

* ``/omm/<robot>/joint_trajectory`` (``trajectory_msgs/JointTrajectory``),
  joint_trajectory_controller's topic semantics: joints by name, joints left
  out keep their current desired value, ``time_from_start`` from the
  message, ``header.stamp`` 0 = now. Converted to ``omm::Trajectory.v1``,
  checked as ``omm trajectory send`` checks a file, streamed in messages of
  up to 64 points as it streams, and the controller's verdict is read from
  its status. Refusals go to ``/diagnostics`` and the log, with the reason.

Exit status: 0 after SIGINT/SIGTERM (or ``--duration``), 1 when set-up fails
(IPC, ROS 2, a second trajectory sender), 2 for bad arguments.

Usually started as ``omm ros2 --robot R`` (bench/src/cmd_ros2.rs), which
finds the venv. docs/ros2.md has the set-up, the topics and QoS.
"""

from __future__ import annotations

import argparse
import collections
import math
import os
import re
import signal
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ABI_DIR = os.environ.get(
    "OMM_PYTHON_ABI", os.path.join(HERE, os.pardir, os.pardir, "shared", "python")
)
sys.path.insert(0, os.path.abspath(ABI_DIR))

from omm_abi import (  # noqa: E402
    HOLD_NO_STATE,
    HOLD_NON_FINITE,
    HOLD_OUT_OF_RANGE,
    HOLD_PLANT_FAULT,
    HOLD_REARMING,
    HOLD_SEQ_STUCK,
    HOLD_SHUTDOWN,
    HOLD_STALE,
    MODE_RUN,
    QOS_COMMAND_MAX_PUBLISHERS,
    QOS_HISTORY_SIZE,
    QOS_MAX_NODES,
    QOS_MAX_PUBLISHERS,
    QOS_MAX_SUBSCRIBERS,
    QOS_SUBSCRIBER_BUFFER,
    QOS_TRAJECTORY_HISTORY_SIZE,
    QOS_TRAJECTORY_MAX_PUBLISHERS,
    QOS_TRAJECTORY_SUBSCRIBER_BUFFER,
    REFERENCE_TRAJECTORY,
    TRAJ_FLAG_QD,
    TRAJ_FLAG_QDD,
    TRAJ_MAX_POINTS,
    Command,
    ControllerStatus,
    PlantState,
    Trajectory,
    command_service,
    refusal_reason_name,
    state_service,
    status_service,
    trajectory_service,
    validate_robot_name,
)
from omm_trajectory import chunks  # noqa: E402  (the streaming of omm trajectory send)

IOX_VERSION = "0.9.3"
PREFIX_ENV = "OMM_IOX_PREFIX"

#: Default joint names: ``q = [x, y, θb, θ1, θ2, θ3]``, then the wheel drives
#: ``ζ = [φ1, η1, φ2, η2, φ3, η3]`` (rolling and steering of each castor).
#: docs/ros2.md has the table; ``--joint-names`` renames them.
DEFAULT_JOINT_NAMES = (
    "x",
    "y",
    "theta_b",
    "theta1",
    "theta2",
    "theta3",
    "wheel1_roll",
    "wheel1_steer",
    "wheel2_roll",
    "wheel2_steer",
    "wheel3_roll",
    "wheel3_steer",
)
#: The axes a JointTrajectory may command: the first six names (``q``).
N_AXES = 6

#: ``HOLD_*`` bits and their names (bench/src/holds.rs).
HOLD_NAMES = (
    (HOLD_NO_STATE, "no_state"),
    (HOLD_STALE, "stale"),
    (HOLD_SEQ_STUCK, "seq_stuck"),
    (HOLD_NON_FINITE, "non_finite"),
    (HOLD_OUT_OF_RANGE, "out_of_range"),
    (HOLD_REARMING, "rearming"),
    (HOLD_PLANT_FAULT, "plant_fault"),
    (HOLD_SHUTDOWN, "shutdown"),
)

#: Controller counters put on /diagnostics, in this order, when the status
#: type has them. ``foreign_samples`` and ``seq_resets`` come with
#: ``omm::ControllerStatus.v3``; with v2 they are left out.
STATUS_COUNTERS = (
    "cycles",
    "overruns",
    "hold_cycles",
    "faults",
    "seq_gaps",
    "foreign_samples",
    "seq_resets",
)

#: Without a new status for this long the controller is reported missing [s].
STATUS_TIMEOUT_S = 2.0
#: A refusal keeps the bridge's diagnostic at WARN this long [s].
REFUSAL_WARN_S = 10.0
#: Wait for the controller's verdict this long after a message's start [s].
VERDICT_TIMEOUT_S = 10.0
#: Several messages (more than 64 points) with header.stamp 0 start this
#: long after the controller's trajectory time, so they share one time base [s].
STREAM_LEAD_S = 0.2
#: Compute-time percentiles over the status samples of this window [s].
PERCENTILE_WINDOW_S = 60.0


def ros_robot_name(robot: str) -> str:
    """The robot name as a ROS name token: omm allows ``-``, ROS names only
    letters, digits and single ``_``, not starting with a digit. Each run of
    other characters becomes ``_``; a leading digit gets an ``r`` before it
    (``robot-1`` → ``robot_1``, ``7x`` → ``r7x``)."""
    out = re.sub(r"[^A-Za-z0-9]+", "_", robot)
    return "r" + out if out[:1].isdigit() else out


def hold_text(bits: int) -> str:
    parts = [n for b, n in HOLD_NAMES if bits & b]
    known = 0
    for b, _ in HOLD_NAMES:
        known |= b
    if bits & ~known:
        parts.append(hex(bits & ~known))
    return "+".join(parts)


def mono_ns() -> int:
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


def epoch_offset_ns() -> int:
    """``CLOCK_REALTIME − CLOCK_MONOTONIC`` [ns], the tightest of a few reads."""
    best = None
    for _ in range(5):
        a = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        r = time.clock_gettime_ns(time.CLOCK_REALTIME)
        b = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
        if best is None or b - a < best[0]:
            best = (b - a, r - (a + b) // 2)
    return best[1]


def percentile(sorted_vals, p: float) -> int:
    if not sorted_vals:
        return 0
    k = max(0, min(len(sorted_vals) - 1, math.ceil(p / 100.0 * len(sorted_vals)) - 1))
    return sorted_vals[k]


class Refusal(Exception):
    """A JointTrajectory the bridge does not forward; the text is the reason."""


# ---------------------------------------------------------------------------
# JointTrajectory → omm::Trajectory.v1 (pure functions, tested without IPC)
# ---------------------------------------------------------------------------


def duration_ns(d) -> int:
    return int(d.sec) * 1_000_000_000 + int(d.nanosec)


def convert(joint_names, points, axis_names, q_des):
    """The points of a JointTrajectory as omm waypoints.

    ``joint_names``/``points`` as in the message; ``axis_names`` the six
    commandable names; ``q_des`` the current desired ``q`` (joints left out
    keep it). Returns ``[(t_ns, q[6], qd[6] or None, qdd[6] or None)]``.
    Raises :class:`Refusal` with the reason, checking what ``omm trajectory
    send`` checks of a file: finite values, times ≥ 0 and strictly
    increasing, rates on every point or none.
    """
    names = list(joint_names)
    if not names:
        raise Refusal("joint_names is empty")
    idx = []
    seen = set()
    for n in names:
        if n in seen:
            raise Refusal(f"joint '{n}' is listed twice in joint_names")
        seen.add(n)
        if n not in axis_names:
            raise Refusal(
                f"unknown joint '{n}' (the commandable joints are {', '.join(axis_names)})"
            )
        idx.append(axis_names.index(n))
    if len(points) == 0:
        raise Refusal(
            "no points (an empty trajectory cancels in joint_trajectory_controller; "
            "omm cannot cancel: send the pose to hold instead)"
        )
    if len(q_des) != N_AXES or not all(math.isfinite(v) for v in q_des):
        raise Refusal("no finite desired state of the controller yet")
    has_v = len(points[0].velocities) > 0
    has_a = len(points[0].accelerations) > 0
    out = []
    prev_t = None
    for k, p in enumerate(points):
        if len(p.positions) != len(names):
            raise Refusal(
                f"point {k}: {len(p.positions)} positions for {len(names)} joint_names"
            )
        for field, given, want in (
            ("velocities", len(p.velocities), has_v),
            ("accelerations", len(p.accelerations), has_a),
        ):
            if (given > 0) != want:
                raise Refusal(f"point {k}: {field} must be given on every point or on none")
            if want and given != len(names):
                raise Refusal(f"point {k}: {given} {field} for {len(names)} joint_names")
        t = duration_ns(p.time_from_start)
        if t < 0:
            raise Refusal(f"point {k}: time_from_start = {t * 1e-9} s must be ≥ 0")
        if prev_t is not None and t <= prev_t:
            raise Refusal(
                f"point {k}: time_from_start = {t * 1e-9} s must be greater than "
                f"{prev_t * 1e-9} s of point {k - 1} (strictly increasing)"
            )
        prev_t = t
        q = list(q_des)
        qd = [0.0] * N_AXES if has_v else None
        qdd = [0.0] * N_AXES if has_a else None
        for j, axis in enumerate(idx):
            for field, arr, dst in (
                ("positions", p.positions, q),
                ("velocities", p.velocities, qd),
                ("accelerations", p.accelerations, qdd),
            ):
                if dst is None:
                    continue
                v = float(arr[j])
                if not math.isfinite(v):
                    raise Refusal(f"point {k}: {field}[{j}] ({names[j]}) = {v} is not finite")
                dst[axis] = v
        out.append((t, q, qd, qdd))
    return out


def messages(pts, start_ns: int, first_seq: int):
    """``pts`` (from :func:`convert`) as ``omm::Trajectory.v1`` messages,
    cut as ``omm trajectory send`` cuts a file (``omm_trajectory.chunks``):
    message k + 1 starts at the second-to-last point of message k."""
    out = []
    for k, (base, first, end) in enumerate(chunks(len(pts))):
        t_base = 0 if base is None else pts[base][0]
        m = Trajectory()
        m.seq = first_seq + k
        m.start_time_ns = start_ns + t_base if (base is not None or start_ns) else 0
        m.n_points = end - first
        flags = 0
        if pts[first][2] is not None:
            flags |= TRAJ_FLAG_QD
        if pts[first][3] is not None:
            flags |= TRAJ_FLAG_QDD
        m.flags = flags
        for j, (t, q, qd, qdd) in enumerate(pts[first:end]):
            m.time_from_start_ns[j] = t - t_base
            for i in range(N_AXES):
                m.q[j][i] = q[i]
                if qd is not None:
                    m.qd[j][i] = qd[i]
                if qdd is not None:
                    m.qdd[j][i] = qdd[i]
        out.append(m)
    return out


# ---------------------------------------------------------------------------
# iceoryx2
# ---------------------------------------------------------------------------


def iox_config(iox):
    cfg = iox.config.default()
    prefix = os.environ.get(PREFIX_ENV)
    if prefix:
        cfg.global_cfg.prefix = iox.FileName.new(prefix)
    return cfg


def open_ps(iox, node, name, payload, max_publishers, history, buffer):
    sn = iox.ServiceName.new(name)
    try:
        ps = (
            node.service_builder(sn)
            .publish_subscribe(payload)
            .history_size(history)
            .subscriber_max_buffer_size(buffer)
            .enable_safe_overflow(True)
            .max_subscribers(QOS_MAX_SUBSCRIBERS)
            .max_publishers(max_publishers)
            .max_nodes(QOS_MAX_NODES)
            .open_or_create()
        )
        ev = (
            node.service_builder(sn)
            .event()
            .max_nodes(QOS_MAX_NODES)
            .max_notifiers(max_publishers)
            .max_listeners(QOS_MAX_SUBSCRIBERS)
            .open_or_create()
        )
    except Exception as e:
        raise RuntimeError(
            f"{name}: cannot open or create the service ({e}); is a peer running a "
            f"different ABI, QoS or iceoryx2 version (this bridge needs iceoryx2=={IOX_VERSION})?"
        ) from None
    return ps, ev


def newest(sub, payload):
    last = None
    while True:
        s = sub.receive()
        if s is None:
            return last
        last = payload.from_buffer_copy(s.payload().contents)
        s.delete()


# ---------------------------------------------------------------------------
# The node
# ---------------------------------------------------------------------------


class Ros2Bridge:
    def __init__(self, args):
        import iceoryx2 as iox
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        self.args = args
        self.iox = iox
        self.JointState = JointState
        self.DiagnosticArray = DiagnosticArray
        self.DiagnosticStatus = DiagnosticStatus
        self.KeyValue = KeyValue
        self.names = list(args.joint_names)
        self.axis_names = self.names[:N_AXES]
        self.offset = epoch_offset_ns()
        robot = args.robot
        self.ros_robot = ros_robot_name(robot)

        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        cfg = iox_config(iox)
        self.inode = (
            iox.NodeBuilder.new()
            .name(iox.NodeName.new(f"omm-ros2-{robot}"))
            .config(cfg)
            .signal_handling_mode(iox.SignalHandlingMode.Disabled)
            .create(iox.ServiceType.Ipc)
        )
        ps, _ = open_ps(
            iox, self.inode, state_service(robot), PlantState, QOS_MAX_PUBLISHERS,
            QOS_HISTORY_SIZE, QOS_SUBSCRIBER_BUFFER,
        )
        self.state_sub = ps.subscriber_builder().create()
        ps, _ = open_ps(
            iox, self.inode, status_service(robot), ControllerStatus, QOS_MAX_PUBLISHERS,
            QOS_HISTORY_SIZE, QOS_SUBSCRIBER_BUFFER,
        )
        self.status_sub = ps.subscriber_builder().create()
        self.cmd_sub = None
        if args.effort:
            ps, _ = open_ps(
                iox, self.inode, command_service(robot), Command, QOS_COMMAND_MAX_PUBLISHERS,
                QOS_HISTORY_SIZE, QOS_SUBSCRIBER_BUFFER,
            )
            self.cmd_sub = ps.subscriber_builder().create()
        self.traj_pub = self.traj_notifier = None
        if args.allow_inbound_trajectory:
            ps, ev = open_ps(
                iox, self.inode, trajectory_service(robot), Trajectory,
                QOS_TRAJECTORY_MAX_PUBLISHERS, QOS_TRAJECTORY_HISTORY_SIZE,
                QOS_TRAJECTORY_SUBSCRIBER_BUFFER,
            )
            try:
                self.traj_pub = ps.publisher_builder().create()
            except Exception:
                raise RuntimeError(
                    f"{trajectory_service(robot)}: another sender is already publishing "
                    f"trajectories to robot {robot} (max_publishers = "
                    f"{QOS_TRAJECTORY_MAX_PUBLISHERS}); stop it, or run without "
                    "--allow-inbound-trajectory"
                ) from None
            self.traj_notifier = ev.notifier_builder().create()

        # ROS 2
        self.node = rclpy.create_node(
            f"omm_ros2_{self.ros_robot}",
            enable_rosout=True,
        )
        self.log = self.node.get_logger()
        # Reliable, volatile, keep last 10: what joint_state_broadcaster and
        # diagnostic_updater publish with (the ROS 2 default profile); a
        # reliable writer also serves best-effort readers (RViz, Foxglove).
        out_qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=10,
            reliability=ReliabilityPolicy.RELIABLE,
            durability=DurabilityPolicy.VOLATILE,
        )
        self.js_pub = self.node.create_publisher(JointState, "/joint_states", out_qos)
        self.diag_pub = self.node.create_publisher(DiagnosticArray, "/diagnostics", out_qos)
        self.err_pub = self.node.create_publisher(
            JointState, f"/omm/{self.ros_robot}/tracking_error", out_qos
        )
        self.traj_sub = None
        if args.allow_inbound_trajectory:
            from trajectory_msgs.msg import JointTrajectory

            # joint_trajectory_controller subscribes with the system
            # default profile: reliable, volatile; keep last 10 here.
            self.traj_sub = self.node.create_subscription(
                JointTrajectory, f"/omm/{self.ros_robot}/joint_trajectory", self.on_trajectory,
                out_qos,
            )

        # State of the bridge
        self.state = None
        self.last_js_seq = 0
        self.q_by_seq = collections.OrderedDict()  # seq -> q, the last 512 states
        self.status = None
        self.status_at = None  # monotonic s of the last new status
        self.last_status_seq = 0
        self.compute_window = collections.deque()  # (t_s, compute_ns_last)
        self.cmd = None
        self.next_seq = 1
        self.plan = None
        self.c = dict(
            joint_states=0,
            tracking_errors=0,
            diagnostics=0,
            trajectories_received=0,
            trajectories_forwarded=0,
            messages_sent=0,
            messages_accepted=0,
            refused_by_bridge=0,
            refused_by_controller=0,
            no_verdict=0,
            superseded=0,
        )
        self.last_refusal = ""
        self.last_refusal_at = None
        self.last_accepted = ""

    def run(self, executor, stop, t_end):
        """The bridge's loop: its own deadlines on the monotonic clock (rclpy's
        Python timers cost more CPU than the work, which on a loaded 2-core
        machine cut /joint_states to about half the rate), and the executor
        only for the inbound subscription, waiting in rcl until the next
        deadline or a message. A late tick skips the missed ones: no burst."""
        period = 1.0 / self.args.rate
        now = time.monotonic()
        next_js, next_status, next_diag = now, now, now + 1.0
        while not stop and (t_end is None or now < t_end):
            if now >= next_js:
                self.tick_joint_states()
                next_js += period
                if next_js <= now:
                    next_js = now + period
            if now >= next_status:
                self.tick_status()
                next_status = now + 0.02
            if now >= next_diag:
                self.tick_diagnostics()
                next_diag += 1.0
                if next_diag <= now:
                    next_diag = now + 1.0
            wait = min(next_js, next_status, next_diag) - time.monotonic()
            if wait > 0:
                executor.spin_once(timeout_sec=wait)
            now = time.monotonic()

    # -- out ------------------------------------------------------------------

    def stamp(self, mono: int):
        from builtin_interfaces.msg import Time

        t = mono + self.offset
        return Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)

    def tick_joint_states(self):
        s = newest(self.state_sub, PlantState)
        if s is not None:
            self.state = s
            self.q_by_seq[s.seq] = list(s.q)
            while len(self.q_by_seq) > 512:
                self.q_by_seq.popitem(last=False)
        if self.cmd_sub is not None:
            c = newest(self.cmd_sub, Command)
            if c is not None:
                self.cmd = c
        s = self.state
        if s is None or s.seq == self.last_js_seq:
            return
        self.last_js_seq = s.seq
        m = self.JointState()
        m.header.stamp = self.stamp(s.stamp_ns)
        m.name = self.names
        m.position = list(s.q) + list(s.wheel)
        m.velocity = list(s.qd) + list(s.wheel_rate)
        if self.cmd_sub is not None:
            nan = float("nan")
            tau = list(self.cmd.arm_torque) if self.cmd is not None else [nan] * 3
            m.effort = [nan] * 3 + tau + [nan] * 6
        self.js_pub.publish(m)
        self.c["joint_states"] += 1

    def tick_status(self):
        st = newest(self.status_sub, ControllerStatus)
        now = time.monotonic()
        if st is not None and st.seq != self.last_status_seq:
            self.last_status_seq = st.seq
            self.status = st
            self.status_at = now
            self.compute_window.append((now, st.compute_ns_last))
            e = self.JointState()
            e.header.stamp = self.stamp(st.stamp_ns)
            e.name = self.axis_names
            e.position = list(st.error)
            self.err_pub.publish(e)
            self.c["tracking_errors"] += 1
        while self.compute_window and self.compute_window[0][0] < now - PERCENTILE_WINDOW_S:
            self.compute_window.popleft()
        self.advance_plan(now)

    def controller_status(self, now):
        DS, KV = self.DiagnosticStatus, self.KeyValue
        d = DS(name=f"omm/{self.args.robot}: controller", hardware_id=self.args.robot)
        st = self.status
        if st is None or now - self.status_at > STATUS_TIMEOUT_S:
            d.level = DS.ERROR
            d.message = (
                f"no ControllerStatus on {status_service(self.args.robot)}"
                + ("" if st is None else f" for {now - self.status_at:.1f} s")
                + ": is omm-controller running?"
            )
            if st is None:
                return d
        elif st.mode == MODE_RUN:
            d.level = DS.OK
            d.message = "Run"
        else:
            d.level = DS.WARN
            d.message = f"Hold: {hold_text(st.hold_reason) or 'hold'}"
        comp = sorted(v for _, v in self.compute_window)
        vals = [("mode", "Run" if st.mode == MODE_RUN else "Hold"),
                ("hold_reason", hold_text(st.hold_reason))]
        for name in STATUS_COUNTERS:
            if hasattr(st, name):
                vals.append((name, str(getattr(st, name))))
        vals += [
            ("compute_us_last", f"{st.compute_ns_last / 1e3:.1f}"),
            ("compute_us_p50", f"{percentile(comp, 50) / 1e3:.1f}"),
            ("compute_us_p99", f"{percentile(comp, 99) / 1e3:.1f}"),
            ("compute_us_max", f"{st.compute_ns_max / 1e3:.1f}"),
            ("compute_samples", str(len(comp))),
            ("wake_latency_us_max", f"{st.wake_latency_ns_max / 1e3:.1f}"),
            ("state_seq", str(st.state_seq)),
            ("sim_time_s", f"{st.sim_time_ns * 1e-9:.3f}"),
            ("reference", "trajectory" if st.reference == REFERENCE_TRAJECTORY else "scenario"),
            ("traj_accepted", str(st.traj_accepted)),
            ("traj_refused", str(sum(st.traj_refused))),
            ("traj_active_seq", str(st.traj_active_seq)),
            ("traj_last_refusal",
             refusal_reason_name(st.traj_last_refusal) if st.traj_last_refusal else ""),
        ]
        d.values = [KV(key=k, value=v) for k, v in vals]
        return d

    def bridge_status(self, now):
        DS, KV = self.DiagnosticStatus, self.KeyValue
        d = DS(name=f"omm/{self.args.robot}: ros2 bridge", hardware_id=self.args.robot)
        inbound = self.args.allow_inbound_trajectory
        if self.last_refusal_at is not None and now - self.last_refusal_at < REFUSAL_WARN_S:
            d.level = DS.WARN
            d.message = f"refused a trajectory: {self.last_refusal}"
        else:
            d.level = DS.OK
            d.message = (
                "inbound trajectories allowed" if inbound else "read-only (no inbound trajectories)"
            )
        vals = [("inbound_trajectory", "allowed" if inbound else "off"),
                ("rate_hz", f"{self.args.rate:g}")]
        vals += [(k, str(v)) for k, v in self.c.items()]
        vals += [("last_refusal", self.last_refusal), ("last_accepted", self.last_accepted)]
        d.values = [KV(key=k, value=v) for k, v in vals]
        return d

    def tick_diagnostics(self):
        now = time.monotonic()
        a = self.DiagnosticArray()
        a.header.stamp = self.node.get_clock().now().to_msg()
        a.status = [self.controller_status(now), self.bridge_status(now)]
        self.diag_pub.publish(a)
        self.c["diagnostics"] += 1

    # -- in -------------------------------------------------------------------

    def refuse(self, what: str, reason: str, by_controller: bool):
        self.c["refused_by_controller" if by_controller else "refused_by_bridge"] += 1
        self.last_refusal = f"{what}: {reason}"
        self.last_refusal_at = time.monotonic()
        self.log.error(f"refused {what}: {reason}")

    def desired_q(self):
        """The controller's current desired ``q``: ``q + (q_d − q)`` from the
        newest status and the state of the nearest seq this bridge saw."""
        st, s = self.status, self.state
        if st is None or s is None:
            return None
        q = self.q_by_seq.get(st.state_seq)
        if q is None:
            best = min(self.q_by_seq, key=lambda k: abs(k - st.state_seq), default=None)
            q = self.q_by_seq[best] if best is not None else list(s.q)
        return [q[i] + st.error[i] for i in range(N_AXES)]

    def on_trajectory(self, msg):
        self.c["trajectories_received"] += 1
        k = self.c["trajectories_received"]
        what = f"JointTrajectory #{k} ({len(msg.points)} points, joints {list(msg.joint_names)})"
        st = self.status
        if st is None or time.monotonic() - self.status_at > STATUS_TIMEOUT_S:
            self.refuse(what, f"no ControllerStatus on {status_service(self.args.robot)}: "
                        "is omm-controller running?", False)
            return
        if st.reference != REFERENCE_TRAJECTORY:
            self.refuse(what, "the controller follows its scenario: start it with "
                        "--reference trajectory", False)
            return
        try:
            q_des = self.desired_q()
            pts = convert(msg.joint_names, msg.points, self.axis_names,
                          q_des if q_des is not None else [])
        except Refusal as e:
            self.refuse(what, str(e), False)
            return
        stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
        if stamp != 0:
            # ROS time → the controller's trajectory time (sim_time_ns base).
            start = st.sim_time_ns + (stamp - (st.stamp_ns + self.offset))
            start = max(1, start)
        elif len(pts) > TRAJ_MAX_POINTS:
            start = st.sim_time_ns + round(STREAM_LEAD_S * 1e9)
        else:
            start = 0
        msgs = messages(pts, start, self.next_seq)
        self.next_seq += len(msgs)
        if self.plan is not None:
            self.c["superseded"] += 1
            self.log.info(f"{what} supersedes the rest of {self.plan['what']}")
        self.c["trajectories_forwarded"] += 1
        self.plan = dict(what=what, msgs=msgs, i=0, sent_at=None, wall_deadline=None,
                         acc0=0, ref0=0)
        self.send_next(time.monotonic())

    def send_next(self, now):
        p = self.plan
        st = self.status
        m = p["msgs"][p["i"]]
        m.stamp_ns = mono_ns()
        p["acc0"], p["ref0"] = st.traj_accepted, sum(st.traj_refused)
        self.traj_pub.send_copy(m)
        self.traj_notifier.notify()
        self.c["messages_sent"] += 1
        to_start = max(0, m.start_time_ns - st.sim_time_ns) * 1e-9 if m.start_time_ns else 0.0
        p["wall_deadline"] = now + to_start + VERDICT_TIMEOUT_S

    def advance_plan(self, now):
        p = self.plan
        if p is None:
            return
        st = self.status
        m = p["msgs"][p["i"]]
        part = f"message {p['i'] + 1}/{len(p['msgs'])} (omm seq {m.seq})"
        if st is not None and sum(st.traj_refused) > p["ref0"] and st.traj_last_refused_seq == m.seq:
            self.refuse(p["what"], f"the controller refused {part}: "
                        f"{refusal_reason_name(st.traj_last_refusal)}", True)
            self.plan = None
            return
        if st is not None and st.traj_accepted > p["acc0"] and st.traj_last_accepted_seq == m.seq:
            self.c["messages_accepted"] += 1
            p["i"] += 1
            if p["i"] == len(p["msgs"]):
                self.last_accepted = p["what"]
                self.log.info(f"accepted {p['what']} in {len(p['msgs'])} message(s)")
                self.plan = None
            else:
                self.send_next(now)
            return
        if now > p["wall_deadline"]:
            self.c["no_verdict"] += 1
            self.refuse(p["what"], f"no verdict from the controller on {part} within "
                        f"{VERDICT_TIMEOUT_S:g} s after its start", False)
            self.plan = None

    def close(self):
        for name in ("state_sub", "status_sub", "cmd_sub", "traj_pub", "traj_notifier"):
            port = getattr(self, name, None)
            if port is not None:
                try:
                    port.delete()
                except Exception:
                    pass
                setattr(self, name, None)
        self.node.destroy_node()


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="omm ros2",
        description="omm's ROS 2 bridge: /joint_states, /diagnostics, "
        "/omm/<robot>/tracking_error; with --allow-inbound-trajectory also "
        "/omm/<robot>/joint_trajectory (docs/ros2.md).",
    )
    p.add_argument("--robot", default="robot0", help="omm robot name (services omm/<robot>/…)")
    p.add_argument("--rate", type=float, default=100.0,
                   help="/joint_states rate [Hz], 1..=1000 (default 100)")
    p.add_argument("--allow-inbound-trajectory", action="store_true",
                   help="subscribe to /omm/<robot>/joint_trajectory and forward to the controller")
    p.add_argument("--effort", action="store_true",
                   help="fill JointState.effort with the commanded arm torque (subscribes to "
                   "omm/<robot>/command: costs the controller's loop allocations when the "
                   "bridge attaches and leaves; docs/ros2.md)")
    p.add_argument("--joint-names", default=",".join(DEFAULT_JOINT_NAMES),
                   help="12 comma-separated names: x, y, θb, θ1..θ3, then φ1, η1, φ2, η2, φ3, η3")
    p.add_argument("--duration", type=float, default=0.0,
                   help="stop after this many seconds (default 0: until SIGINT/SIGTERM)")
    a = p.parse_args(argv)
    try:
        validate_robot_name(a.robot)
    except ValueError as e:
        p.error(f"--robot: {e}")
    if not (math.isfinite(a.rate) and 1.0 <= a.rate <= 1000.0):
        p.error(f"--rate: {a.rate} must be in 1..=1000 [Hz]")
    if not (math.isfinite(a.duration) and a.duration >= 0):
        p.error(f"--duration: {a.duration} must be ≥ 0 [s]")
    names = [n.strip() for n in a.joint_names.split(",")]
    if len(names) != len(DEFAULT_JOINT_NAMES) or any(not n for n in names):
        p.error(f"--joint-names: expected 12 non-empty comma-separated names, got {len(names)}")
    if len(set(names)) != len(names):
        p.error("--joint-names: the names must be distinct")
    a.joint_names = names
    return a


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        from importlib.metadata import version

        have = version("iceoryx2")
        if have != IOX_VERSION:
            print(f"omm ros2: iceoryx2 {have} is installed, omm needs exactly "
                  f"iceoryx2=={IOX_VERSION} (examples/ros2/requirements.txt)", file=sys.stderr)
            return 1
        import rclpy
        from rclpy.signals import SignalHandlerOptions
    except Exception as e:
        print(f"omm ros2: {e}: install the wheels of examples/ros2/requirements.txt "
              "(bash ros2/setup-venv.sh; docs/ros2.md)", file=sys.stderr)
        return 1
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        bridge = Ros2Bridge(args)
    except Exception as e:
        print(f"omm ros2: {e}", file=sys.stderr)
        rclpy.try_shutdown()
        return 1
    stop = []
    signal.signal(signal.SIGINT, lambda *_: stop.append(1))
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
    print(
        f"omm ros2: robot '{args.robot}' (ROS topics /omm/{ros_robot_name(args.robot)}/…), "
        f"/joint_states at {args.rate:g} Hz, "
        f"inbound trajectories {'ALLOWED' if args.allow_inbound_trajectory else 'off'}, "
        f"effort {'on' if args.effort else 'off'}, ROS_DOMAIN_ID "
        f"{os.environ.get('ROS_DOMAIN_ID', '0 (default)')}, "
        f"iceoryx2 prefix {os.environ.get(PREFIX_ENV, '(default)')}",
        file=sys.stderr,
        flush=True,
    )
    from rclpy.executors import SingleThreadedExecutor

    ex = SingleThreadedExecutor()
    ex.add_node(bridge.node)
    t_end = time.monotonic() + args.duration if args.duration > 0 else None
    try:
        bridge.run(ex, stop, t_end)
    finally:
        c = bridge.c
        bridge.close()
        rclpy.try_shutdown()
        print("omm ros2: " + ", ".join(f"{k} {v}" for k, v in c.items()), file=sys.stderr,
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
