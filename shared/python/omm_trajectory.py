#!/usr/bin/env python3
"""Send trajectories to ``omm-controller --reference trajectory`` from Python.

The Python twin of ``omm trajectory send``: the same messages
(``omm::Trajectory.v1`` on ``omm/<robot>/trajectory``), the same streaming of
more than 64 points and the same verdicts read from
``omm::ControllerStatus.v3`` on ``omm/<robot>/status``. Needs the official
iceoryx2 Python package at the version the Rust side pins
(``iceoryx2==0.9.3``, see ``examples/python-bridge/requirements.txt``).

As a library::

    from omm_trajectory import TrajectorySender

    with TrajectorySender("robot0") as s:
        s.send([(1.0, [2.3, 2.2, 0.6, 1.3, 0.8, 1.2]),
                (3.0, [2.0, 2.0, 0.5, 1.0, 1.0, 1.0])], start_in=0.5)

Each point is ``(t, q)`` or ``(t, q, qd)``: ``t`` [s] from the start,
strictly increasing; ``q = [x, y, θb, θ1, θ2, θ3]`` [m, rad]; ``qd`` their
rates (on every point or on none). ``send`` returns once the last message is
accepted and raises :class:`Refused` (with the controller's reason) or
:class:`SendError`.

As a program: ``python omm_trajectory.py FILE.csv [--robot R] [--start-in S]``
with the CSV of ``omm trajectory send`` (header
``t,x,y,theta_b,theta1,theta2,theta3``, optionally followed by
``xd,yd,theta_bd,theta1d,theta2d,theta3d``). Exit 0 accepted, 1 refused or
no verdict, 2 bad file or arguments.

``OMM_IOX_PREFIX`` selects iceoryx2's file prefix (as for every omm process).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

from omm_abi import (
    QOS_MAX_NODES,
    QOS_MAX_PUBLISHERS,
    QOS_MAX_SUBSCRIBERS,
    QOS_HISTORY_SIZE,
    QOS_SUBSCRIBER_BUFFER,
    QOS_TRAJECTORY_HISTORY_SIZE,
    QOS_TRAJECTORY_MAX_PUBLISHERS,
    QOS_TRAJECTORY_SUBSCRIBER_BUFFER,
    REFERENCE_TRAJECTORY,
    TRAJ_FLAG_QD,
    TRAJ_MAX_POINTS,
    ControllerStatus,
    Trajectory,
    refusal_reason_name,
    status_service,
    trajectory_service,
    validate_robot_name,
)

PREFIX_ENV = "OMM_IOX_PREFIX"
CSV_HEADER = ["t", "x", "y", "theta_b", "theta1", "theta2", "theta3"]
CSV_RATES = ["xd", "yd", "theta_bd", "theta1d", "theta2d", "theta3d"]


class SendError(Exception):
    """The trajectory could not be sent (no controller, second sender, timeout)."""


class Refused(Exception):
    """The controller refused a message; ``reason`` is its ``TRAJ_REFUSED_*`` code."""

    def __init__(self, seq: int, reason: int):
        self.seq = seq
        self.reason = reason
        super().__init__(
            f"the controller refused message {seq}: {refusal_reason_name(reason)}"
        )


def chunks(n: int):
    """The points ``0..n`` cut into messages ``(base, first, end)``, as
    ``omm trajectory send`` does: message k + 1 starts at the second-to-last
    point of message k (``base``) and holds up to 64 points after it."""
    out = [(None, 0, min(n, TRAJ_MAX_POINTS))]
    while out[-1][2] < n:
        base = out[-1][2] - 2
        out.append((base, base + 1, min(base + 1 + TRAJ_MAX_POINTS, n)))
    return out


def parse_csv(text: str, origin: str):
    """Points of a CSV file; ``ValueError('FILE:LINE:COLUMN: ...')`` when bad."""
    lines = [
        (i + 1, l.strip())
        for i, l in enumerate(text.splitlines())
        if l.strip() and not l.strip().startswith("#")
    ]
    if not lines:
        raise ValueError(f"{origin}: empty file (expected the header {','.join(CSV_HEADER)})")
    hline, header = lines[0]
    names = [c.strip() for c in header.split(",")]
    if names == CSV_HEADER:
        rates = False
    elif names == CSV_HEADER + CSV_RATES:
        rates = True
    else:
        raise ValueError(
            f"{origin}:{hline}:1: header must be {','.join(CSV_HEADER)} "
            f"(optionally followed by {','.join(CSV_RATES)}), got '{header}'"
        )
    ncol = 13 if rates else 7
    pts = []
    for ln, l in lines[1:]:
        cells = [c.strip() for c in l.split(",")]
        if len(cells) != ncol:
            raise ValueError(
                f"{origin}:{ln}:{min(len(cells), ncol) + 1}: expected {ncol} columns, got {len(cells)}"
            )
        v = []
        for c, cell in enumerate(cells):
            name = CSV_HEADER[c] if c < 7 else CSV_RATES[c - 7]
            try:
                x = float(cell)
            except ValueError:
                raise ValueError(f"{origin}:{ln}:{c + 1}: {name}: '{cell}' is not a number") from None
            if not math.isfinite(x):
                raise ValueError(f"{origin}:{ln}:{c + 1}: {name}: '{cell}' is not finite")
            v.append(x)
        t = v[0]
        if t < 0:
            raise ValueError(f"{origin}:{ln}:1: t = {t} must be ≥ 0 [s]")
        if pts and t <= pts[-1][0]:
            raise ValueError(
                f"{origin}:{ln}:1: t = {t} must be greater than t = {pts[-1][0]} (strictly increasing)"
            )
        pts.append((t, v[1:7], v[7:13]) if rates else (t, v[1:7]))
    if not pts:
        raise ValueError(f"{origin}:{hline + 1}:1: no points after the header")
    return pts


def _iox():
    try:
        import iceoryx2 as iox  # imported here so parse_csv works without it
    except ImportError as e:
        raise SendError(
            f"this needs the Python package iceoryx2==0.9.3 ({e}): run "
            "`.ci/python-venv.sh` once (it creates ./.venv), then run the script "
            "with `.venv/bin/python`"
        ) from None
    return iox


class TrajectorySender:
    """The single publisher of ``omm/<robot>/trajectory`` and a reader of
    ``omm/<robot>/status``. Use as a context manager (or call ``close``)."""

    def __init__(self, robot: str = "robot0", timeout: float = 30.0):
        validate_robot_name(robot)
        iox = _iox()
        self.iox = iox
        self.robot = robot
        self.timeout = timeout
        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        cfg = iox.config.default()
        prefix = os.environ.get(PREFIX_ENV)
        if prefix:
            cfg.global_cfg.prefix = iox.FileName.new(prefix)
        self.node = (
            iox.NodeBuilder.new()
            .name(iox.NodeName.new(f"omm-pytraj-{robot}"))
            .config(cfg)
            .signal_handling_mode(iox.SignalHandlingMode.Disabled)
            .create(iox.ServiceType.Ipc)
        )
        tname = trajectory_service(robot)
        self.traj_ps, self.traj_ev = self._open(
            tname,
            Trajectory,
            QOS_TRAJECTORY_MAX_PUBLISHERS,
            QOS_TRAJECTORY_HISTORY_SIZE,
            QOS_TRAJECTORY_SUBSCRIBER_BUFFER,
        )
        try:
            self.publisher = self.traj_ps.publisher_builder().create()
        except Exception as e:
            raise SendError(
                f"{tname}: another sender is already publishing trajectories to robot {robot} "
                f"(max_publishers = {QOS_TRAJECTORY_MAX_PUBLISHERS}); wait until it exits ({e})"
            ) from None
        self.notifier = self.traj_ev.notifier_builder().create()
        st_ps, st_ev = self._open(
            status_service(robot),
            ControllerStatus,
            QOS_MAX_PUBLISHERS,
            QOS_HISTORY_SIZE,
            QOS_SUBSCRIBER_BUFFER,
        )
        self.subscriber = st_ps.subscriber_builder().create()
        self.last_status = None

    def _open(self, name, payload, max_publishers, history, buffer):
        iox = self.iox
        sn = iox.ServiceName.new(name)
        try:
            ps = (
                self.node.service_builder(sn)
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
                self.node.service_builder(sn)
                .event()
                .max_nodes(QOS_MAX_NODES)
                .max_notifiers(max_publishers)
                .max_listeners(QOS_MAX_SUBSCRIBERS)
                .open_or_create()
            )
        except Exception as e:
            raise SendError(
                f"{name}: cannot open or create the service ({e}); is a peer running a "
                "different ABI, QoS or iceoryx2 version?"
            ) from None
        return ps, ev

    def close(self):
        """Deletes the ports, then drops the services and the node, so no
        stale resources are left behind."""
        for p in ("publisher", "notifier", "subscriber"):
            obj = getattr(self, p, None)
            if obj is not None:
                try:
                    obj.delete()
                except Exception:
                    pass
                setattr(self, p, None)
        self.traj_ps = self.traj_ev = None
        self.node = None
        import gc

        gc.collect()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def status(self, wait: float):
        """The newest ``ControllerStatus`` within ``wait`` seconds, or None."""
        deadline = time.monotonic() + wait
        while True:
            last = None
            while True:
                sample = self.subscriber.receive()
                if sample is None:
                    break
                last = ControllerStatus.from_buffer_copy(sample.payload().contents)
                sample.delete()
            if last is not None:
                self.last_status = last
                return last
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.002)

    def send(self, points, start_in: float = 0.5, progress=None):
        """Sends ``points`` starting ``start_in`` seconds after the
        controller's trajectory time; returns the trajectory time [ns] of
        ``t = 0``. Raises :class:`Refused` or :class:`SendError`.
        ``progress(seq, n_messages, start_s)``, when given, is called as each
        message is accepted."""
        if not points:
            raise ValueError("no points")
        parts = chunks(len(points))
        if start_in <= 0 and len(parts) > 1:
            raise ValueError("more than 64 points need start_in > 0 (one time base)")
        st = self.status(self.timeout)
        if st is None:
            raise SendError(
                f"no ControllerStatus on omm/{self.robot}/status within {self.timeout} s: "
                f"is omm-controller running for robot {self.robot}?"
            )
        if st.reference != REFERENCE_TRAJECTORY:
            raise SendError(
                f"the controller of robot {self.robot} follows its scenario: start it with "
                "--reference trajectory"
            )
        t0 = 0 if start_in <= 0 else st.sim_time_ns + round(start_in * 1e9)
        for k, (base, first, end) in enumerate(parts):
            seq = k + 1
            t_base = 0.0 if base is None else points[base][0]
            start = t0 if base is None else t0 + round(points[base][0] * 1e9)
            m = Trajectory()
            m.seq = seq
            m.start_time_ns = start
            m.n_points = end - first
            m.flags = TRAJ_FLAG_QD if len(points[first]) > 2 else 0
            for j, p in enumerate(points[first:end]):
                m.time_from_start_ns[j] = round((p[0] - t_base) * 1e9)
                for i in range(6):
                    m.q[j][i] = p[1][i]
                    if len(p) > 2:
                        m.qd[j][i] = p[2][i]
            m.stamp_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
            acc0, ref0 = st.traj_accepted, sum(st.traj_refused)
            self.publisher.send_copy(m)
            self.notifier.notify()
            wall = max(0, start - st.sim_time_ns) * 1e-9
            deadline = time.monotonic() + wall + self.timeout
            while True:
                s = self.status(max(0.0, deadline - time.monotonic()))
                if s is None:
                    raise SendError(f"no verdict on message {seq} within {self.timeout} s after its start")
                st = s
                if sum(st.traj_refused) > ref0 and st.traj_last_refused_seq == seq:
                    raise Refused(seq, st.traj_last_refusal)
                if st.traj_accepted > acc0 and st.traj_last_accepted_seq == seq:
                    break
            if progress is not None:
                progress(seq, len(parts), start * 1e-9)
        return t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("file", help="CSV waypoint file")
    ap.add_argument("--robot", default="robot0")
    ap.add_argument("--start-in", type=float, default=0.5, help="[s] after the controller's trajectory time")
    ap.add_argument("--timeout", type=float, default=30.0, help="[s] wait for status / verdicts")
    a = ap.parse_args(argv)
    try:
        with open(a.file, encoding="utf-8") as f:
            pts = parse_csv(f.read(), a.file)
    except (OSError, ValueError) as e:
        print(f"omm_trajectory: {e}", file=sys.stderr)
        return 2
    try:
        with TrajectorySender(a.robot, a.timeout) as s:
            t0 = s.send(pts, a.start_in)
    except (Refused, SendError, ValueError) as e:
        print(f"omm_trajectory: {e}", file=sys.stderr)
        return 1
    print(
        f"omm_trajectory: {len(pts)} point(s) in {len(chunks(len(pts)))} message(s) accepted, "
        f"t = 0 at trajectory time {t0} ns"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
