#!/usr/bin/env python3
"""omm hardware-bridge runtime in Python (ABI v1 over iceoryx2 0.9.3).

Replaces ``omm-plant`` beside the motor drivers: publishes
``omm/<robot>/state`` (``omm::PlantState.v1``) from a :class:`robot.Backend`
and applies the commands of ``omm/<robot>/command`` (``omm::Command.v1``)
from ``omm-controller``. The semantics are those of the Rust bridge runtime
(``plant/src/bridge.rs``) and docs/abi.md, docs/timing.md, docs/safety.md:

* Each topic is a publish-subscribe service plus an event service of the same
  name; the publisher notifies after every send. QoS exactly as
  ``shared/src/ipc.rs``: history 1, subscriber buffer 1, safe overflow,
  max_subscribers 8, max_nodes 16, ``max_publishers = 1`` on the command
  service (so a second controller cannot join because of us), 2 on the state
  service. ``OMM_IOX_PREFIX`` selects iceoryx2's file prefix.
* Per period: take the newest command; no command, ``Hold`` (or an unknown
  mode), ``now > valid_until_ns`` (realtime only) or a non-finite value ⇒
  safe state (wheel rates 0, arm torque 0) and status bit 0; the backend's
  e-stop / actuator-fault bits also force the safe state. Status bit 3
  (simulated) comes from the backend. ``seq`` starts at 1 (the initial
  state), ``stamp_ns`` is ``CLOCK_MONOTONIC`` at publish,
  ``applied_command_seq`` the command obeyed during the step (also a Hold),
  0 if none.
* ``--mode realtime``: 1 kHz on absolute deadlines (``time.sleep`` to the
  deadline, optionally a busy-wait tail ``--spin-us``). Overruns as in every
  omm loop: a deadline that has passed when the period's work is done is
  skipped and counted, never caught up (no burst).
* ``--mode paced``: the bridge's cycle paces the controller. At each deadline
  read the sensors and publish state k, wait until ``--deadline-us`` after
  the period's start for the command answering k (by polling: the Python
  binding's timed wait has jiffy granularity), then write the command in
  force in the same period: the answer, or, when it is late, the last
  command while it is valid (else safe state). Late answers are counted.
* ``--mode lockstep``: publish state k, wait for the command with
  ``state_seq == k`` (woken by the command event), step, publish k+1.
  Without an answer the bridge pauses (simulated time stands still) and
  re-publishes state k every ``--republish-ms``, so a controller that starts
  later picks it up.
* Round trip: publish stamp of state k → receipt of the first command with
  ``state_seq == k``; in realtime the command is read at the next tick, so it
  includes the phase between the two clocks (as ``omm-plant``'s
  ``latency_ns.round_trip``). Also ``answer``: the command's own
  ``stamp_ns`` − the publish stamp of k (independent of when we poll).
  Percentiles are printed at exit and written to ``--report FILE`` (JSON).
* SIGINT/SIGTERM: safe state to the backend, ports deleted, report written,
  exit 0.

Waiting on events from Python: the iceoryx2 0.9.3 Python binding exposes no
file descriptor of the listener, so ``Listener.timed_wait_one`` is the only
blocking wait. It wakes quickly when an event arrives, but its *timeout* is
implemented with ``SO_RCVTIMEO`` and lasts about 8 ms for any value from
1 µs to 2 ms (CONFIG_HZ=250; /tmp/iox-proto/NOTES.md section 2). It is
therefore used only in lockstep (wait for the answer; the timeout just bounds
how often the stop flag is checked), never as the realtime timer.

Usage (from the repository root, with a venv made by ``.ci/python-venv.sh``)::

    target/python-venv/bin/python examples/python-bridge/bridge.py --robot robot0
    target/release/omm-controller --robot robot0

See ``examples/python-bridge/README.md``.
"""

from __future__ import annotations

import argparse
import array
import ctypes
import gc
import importlib
import json
import math
import os
import signal
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
# The ABI module lives in the repository (shared/python/omm_abi.py) and is
# imported from there, never copied. Outside the repository point
# OMM_PYTHON_ABI at the directory that holds omm_abi.py.
ABI_DIR = os.environ.get(
    "OMM_PYTHON_ABI", os.path.join(HERE, os.pardir, os.pardir, "shared", "python")
)
sys.path.insert(0, os.path.abspath(ABI_DIR))
sys.path.insert(0, HERE)

import omm_abi  # noqa: E402
from omm_abi import (  # noqa: E402
    MODE_HOLD,
    MODE_RUN,
    QOS_COMMAND_MAX_PUBLISHERS,
    QOS_HISTORY_SIZE,
    QOS_MAX_NODES,
    QOS_MAX_PUBLISHERS,
    QOS_MAX_SUBSCRIBERS,
    QOS_SUBSCRIBER_BUFFER,
    STATUS_ACTUATOR_FAULT,
    STATUS_ESTOP,
    STATUS_SAFE_STATE,
    Command,
    PlantState,
    command_service,
    state_service,
    validate_robot_name,
)

try:
    import iceoryx2 as iox  # noqa: E402
except ImportError as _e:
    sys.exit(
        f"bridge.py: this needs the Python package iceoryx2==0.9.3 ({_e}): run "
        "`.ci/python-venv.sh` once (it creates ./.venv), then "
        "`.venv/bin/python examples/python-bridge/bridge.py ...`"
    )

#: The iceoryx2 version the Rust side pins (Cargo.toml: iceoryx2 = "=0.9.3").
#: Both sides must be the exact same version.
IOX_VERSION = "0.9.3"
PREFIX_ENV = "OMM_IOX_PREFIX"


def now_ns() -> int:
    """CLOCK_MONOTONIC [ns], the time base of every ``*_ns`` ABI field."""
    return time.clock_gettime_ns(time.CLOCK_MONOTONIC)


# ---------------------------------------------------------------------------
# Latency histogram: fixed memory (1 µs buckets up to 100 ms), exact max.
# ---------------------------------------------------------------------------


class Histogram:
    BUCKET_NS = 1_000
    BUCKETS = 100_000

    def __init__(self):
        self.counts = array.array("Q", bytes(8 * (self.BUCKETS + 1)))
        self.n = 0
        self.max = 0

    def record(self, v_ns: int) -> None:
        if v_ns < 0:
            v_ns = 0
        i = v_ns // self.BUCKET_NS
        self.counts[i if i < self.BUCKETS else self.BUCKETS] += 1
        self.n += 1
        if v_ns > self.max:
            self.max = v_ns

    def percentile(self, p: float) -> int:
        """Upper edge of the bucket holding the p-th percentile [ns]."""
        if self.n == 0:
            return 0
        rank = max(1, math.ceil(p / 100.0 * self.n))
        seen = 0
        for i, c in enumerate(self.counts):
            seen += c
            if seen >= rank:
                return min((i + 1) * self.BUCKET_NS, self.max)
        return self.max

    def summary(self) -> dict:
        return {
            "count": self.n,
            "p50": self.percentile(50),
            "p90": self.percentile(90),
            "p99": self.percentile(99),
            "p999": self.percentile(99.9),
            "max": self.max,
        }


# ---------------------------------------------------------------------------
# iceoryx2 plumbing (the QoS of shared/src/ipc.rs)
# ---------------------------------------------------------------------------


class IpcError(Exception):
    pass


class PlantRunning(Exception):
    """Another plant or bridge already serves this robot (exit status 3)."""


#: Node-name prefixes of processes that publish a robot's state.
PLANT_NODE_PREFIXES = ("omm-plant-", "omm-pybridge-", "omm-c-bridge-")


def iox_config():
    cfg = iox.config.default()  # never reads a config file
    prefix = os.environ.get(PREFIX_ENV)
    if prefix:
        cfg.global_cfg.prefix = iox.FileName.new(prefix)
    return cfg


def open_channel(node, name: str, payload, max_publishers: int):
    """Opens or creates the publish-subscribe service ``name`` and its event
    service of the same name, with the omm QoS."""
    sn = iox.ServiceName.new(name)
    try:
        ps = (
            node.service_builder(sn)
            .publish_subscribe(payload)
            .history_size(QOS_HISTORY_SIZE)
            .subscriber_max_buffer_size(QOS_SUBSCRIBER_BUFFER)
            .enable_safe_overflow(True)
            .max_subscribers(QOS_MAX_SUBSCRIBERS)
            .max_publishers(max_publishers)
            .max_nodes(QOS_MAX_NODES)
            .open_or_create()
        )
    except iox.PublishSubscribeOpenOrCreateError as e:
        raise IpcError(
            f"{name}: cannot open or create the publish-subscribe service ({e}); "
            "is a peer running a different ABI, QoS or iceoryx2 version?"
        ) from e
    created = ps.static_config.max_publishers
    if created != max_publishers:
        raise IpcError(
            f"{name}: was created by another process with max_publishers = {created}, "
            f"expected {max_publishers}"
        )
    try:
        ev = (
            node.service_builder(sn)
            .event()
            .max_nodes(QOS_MAX_NODES)
            .max_notifiers(max_publishers)
            .max_listeners(QOS_MAX_SUBSCRIBERS)
            .open_or_create()
        )
    except iox.EventOpenOrCreateError as e:
        raise IpcError(f"{name}: cannot open or create the event service ({e})") from e
    return ps, ev


# ---------------------------------------------------------------------------
# The runtime
# ---------------------------------------------------------------------------

V_APPLY, V_NONE, V_HOLD, V_STALE, V_NONFINITE = range(5)
SAFE_WHEELS = (0.0,) * 6
SAFE_TORQUE = (0.0,) * 3
RING = 4096  # publish stamps of the last 4096 states (4 s at 1 kHz)


def judge(cmd, now: int, check_expiry: bool) -> int:
    """docs/safety.md, identical to plant/src/bridge.rs::judge."""
    if cmd is None:
        return V_NONE
    if cmd.mode != MODE_RUN:  # MODE_HOLD or an unknown mode
        return V_HOLD
    if check_expiry and now > cmd.valid_until_ns:
        return V_STALE
    for v in cmd.wheel_rate:
        if not math.isfinite(v):
            return V_NONFINITE
    for v in cmd.arm_torque:
        if not math.isfinite(v):
            return V_NONFINITE
    return V_APPLY


class Bridge:
    def __init__(self, args, backend):
        self.args = args
        self.backend = backend
        self.period_ns = int(args.period_us * 1000)
        self.stop = False
        iox.set_log_level_from_env_or(iox.LogLevel.Error)
        self.cfg = iox_config()
        # Clean the stale resources of a peer killed with kill -9.
        try:
            iox.Node.try_cleanup_dead_nodes(iox.ServiceType.Ipc, self.cfg)
        except Exception as e:  # best effort
            print(f"omm-pybridge: dead-node cleanup: {e}", file=sys.stderr)
        self.node = (
            iox.NodeBuilder.new()
            .name(iox.NodeName.new(f"omm-pybridge-{args.robot}"))
            .config(self.cfg)
            .signal_handling_mode(iox.SignalHandlingMode.Disabled)
            .create(iox.ServiceType.Ipc)
        )
        self.state_ps, self.state_ev = open_channel(
            self.node, state_service(args.robot), PlantState, QOS_MAX_PUBLISHERS
        )
        self.cmd_ps, self.cmd_ev = open_channel(
            self.node, command_service(args.robot), Command, QOS_COMMAND_MAX_PUBLISHERS
        )
        self.refuse_second_plant()
        self.publisher = self.state_ps.publisher_builder().create()
        self.notifier = self.state_ev.notifier_builder().create()
        self.subscriber = self.cmd_ps.subscriber_builder().create()
        self.listener = self.cmd_ev.listener_builder().create()

        self.state = PlantState()
        self.last_cmd = None
        self.first_stamp = None  # publish stamp of seq 1
        self.ring_seq = [0] * RING
        self.ring_stamp = [0] * RING
        self.ring_answered = [False] * RING
        self.round_trip = Histogram()
        self.answer = Histogram()
        self.c = dict(
            cycles=0,
            overruns=0,
            late_answers=0,
            states_published=0,
            republished=0,
            commands_received=0,
            answered_states=0,
            repeat_commands=0,
            old_commands=0,
            pre_start_commands=0,
            unmatched_run_commands=0,
            unmatched_hold_commands=0,
            discarded_commands=0,
            run_applied=0,
            safe_state_cycles=0,
            no_command=0,
            hold_commands=0,
            stale_commands=0,
            non_finite_commands=0,
            device_fault_cycles=0,
            send_errors=0,
        )

    # -- IPC ----------------------------------------------------------------

    def refuse_second_plant(self) -> None:
        """One plant per robot, as omm-plant enforces: two publishers on one
        state service would interleave two robots' states. The Python
        binding exposes no publisher count (omm-plant checks
        ``number_of_publishers``), so this looks for a live plant or bridge
        node attached to the state service by its name (``omm-plant-*``, the
        Rust runtime and every Rust backend; ``omm-pybridge-*``;
        ``omm-c-bridge-*``). Dead nodes were cleaned before."""
        mine = f"omm-pybridge-{self.args.robot}"
        me = self.node.id.value
        for state in self.state_ps.nodes:
            view = getattr(state, "_0", None)
            if type(state).__name__ != "Alive" or view is None:
                continue
            try:
                if view.id.value == me:
                    continue
                name = view.details.name.as_str()
            except Exception:
                continue
            if name == mine or name.startswith(PLANT_NODE_PREFIXES):
                raise PlantRunning(
                    f"another plant or bridge owns robot {self.args.robot} "
                    f"(node '{name}' is attached to {state_service(self.args.robot)})"
                )

    def publish(self, applied: int, safe: bool) -> None:
        """Reads the backend and publishes the next state (seq + 1)."""
        s = self.state
        self.backend.read_sensors(s)
        s.seq += 1
        s.applied_command_seq = applied
        s.status = self.backend.status_bits() | (STATUS_SAFE_STATE if safe else 0)
        s._pad = 0
        self.send_state()
        self.c["states_published"] += 1

    def send_state(self) -> None:
        s = self.state
        s.stamp_ns = now_ns()
        i = s.seq % RING
        self.ring_seq[i] = s.seq
        self.ring_stamp[i] = s.stamp_ns
        self.ring_answered[i] = False
        if self.first_stamp is None:
            self.first_stamp = s.stamp_ns
        try:
            self.publisher.send_copy(s)
            self.notifier.notify()
        except Exception:
            self.c["send_errors"] += 1

    def newest_command(self):
        """The newest command since the last call (newest wins), or None."""
        last = None
        while True:
            sample = self.subscriber.receive()
            if sample is None:
                break
            last = Command.from_buffer_copy(sample.payload().contents)
            sample.delete()
        return last

    def link(self, cmd, now: int) -> bool:
        """Books a received command against the published states. Returns
        False for a command from before this bridge started (ignored)."""
        if self.first_stamp is None or cmd.stamp_ns < self.first_stamp:
            # history 1 hands us the last command of a previous session
            self.c["pre_start_commands"] += 1
            return False
        self.c["commands_received"] += 1
        k = cmd.state_seq
        if k == 0 or k > self.state.seq:
            key = "unmatched_run_commands" if cmd.mode == MODE_RUN else "unmatched_hold_commands"
            self.c[key] += 1
            return True
        i = k % RING
        if self.ring_seq[i] != k:
            self.c["old_commands"] += 1
        elif self.ring_answered[i]:
            self.c["repeat_commands"] += 1
        else:
            self.ring_answered[i] = True
            self.c["answered_states"] += 1
            self.round_trip.record(now - self.ring_stamp[i])
            self.answer.record(cmd.stamp_ns - self.ring_stamp[i])
        return True

    def drain_events(self) -> None:
        try:
            self.listener.try_wait_all()
        except Exception:
            pass

    # -- one step -----------------------------------------------------------

    def decide(self, cmd, verdict: int):
        """(wheel_rate, arm_torque, applied_command_seq, safe)"""
        if self.backend.status_bits() & (STATUS_ESTOP | STATUS_ACTUATOR_FAULT):
            self.c["device_fault_cycles"] += 1
            self.c["safe_state_cycles"] += 1
            return SAFE_WHEELS, SAFE_TORQUE, 0, True
        if verdict == V_APPLY:
            self.c["run_applied"] += 1
            return cmd.wheel_rate, cmd.arm_torque, cmd.seq, False
        self.c["safe_state_cycles"] += 1
        if verdict == V_HOLD:
            self.c["hold_commands"] += 1
            return SAFE_WHEELS, SAFE_TORQUE, cmd.seq, True
        key = {V_NONE: "no_command", V_STALE: "stale_commands", V_NONFINITE: "non_finite_commands"}[verdict]
        self.c[key] += 1
        return SAFE_WHEELS, SAFE_TORQUE, 0, True

    def step(self, wheel_rate, arm_torque, applied: int, safe: bool) -> None:
        # ---- the driver seam: actuators out, time passes, sensors in ----
        self.backend.write_actuators(wheel_rate, arm_torque)
        self.backend.advance(self.period_ns * 1e-9)
        self.publish(applied, safe)
        self.c["cycles"] += 1

    # -- modes --------------------------------------------------------------

    def sleep_until(self, deadline: int) -> None:
        spin = self.args.spin_us * 1000
        rem = deadline - now_ns()
        if rem > spin:
            time.sleep((rem - spin) * 1e-9)
        while now_ns() < deadline:
            pass

    def run_realtime(self) -> None:
        period = self.period_ns
        self.publish(0, True)  # the initial state, seq 1
        start = now_ns()
        end = start + int(self.args.duration * 1e9) if self.args.duration else None
        nxt = start + period
        while not self.stop:
            self.sleep_until(nxt)
            now = now_ns()
            if end is not None and now >= end:
                break
            cmd = self.newest_command()
            if cmd is not None and self.link(cmd, now):
                self.last_cmd = cmd
            self.drain_events()
            cmd = self.last_cmd
            self.step(*self.decide(cmd, judge(cmd, now, True)))
            nxt = self.next_deadline(nxt)

    def wait_answer(self, k: int):
        """Lockstep: the command for state k, or None if stopped."""
        slice_ = iox.Duration.from_millis(10)  # lasts ~8–16 ms (jiffies)
        republish_ns = int(self.args.republish_ms * 1e6)
        last_send = now_ns()
        while not self.stop:
            cmd = self.newest_command()
            if cmd is not None and self.link(cmd, now_ns()):
                if cmd.state_seq == k:
                    return cmd
                self.c["discarded_commands"] += 1
            if now_ns() - last_send >= republish_ns:
                # Nobody answered: pause and offer state k again (a controller
                # that started late, or restarted, takes it from here).
                self.send_state()
                self.c["republished"] += 1
                last_send = now_ns()
            try:
                if self.listener.timed_wait_one(slice_) is not None:
                    self.drain_events()
            except Exception:
                time.sleep(0.001)
        return None

    def run_paced(self) -> None:
        period = self.period_ns
        deadline = int(self.args.deadline_us * 1000)
        start = now_ns()
        end = start + int(self.args.duration * 1e9) if self.args.duration else None
        tick = start
        applied, safe = 0, True
        while not self.stop:
            self.sleep_until(tick)
            if end is not None and now_ns() >= end:
                break
            self.drain_events()
            self.publish(applied, safe)
            k = self.state.seq
            until = tick + deadline
            answered = False
            while not answered:
                cmd = self.newest_command()
                if cmd is not None and self.link(cmd, now_ns()):
                    self.last_cmd = cmd
                    answered = cmd.state_seq == k
                if now_ns() >= until:
                    break
            if not answered:
                self.c["late_answers"] += 1
            cmd = self.last_cmd
            wheel, torque, applied, safe = self.decide(cmd, judge(cmd, now_ns(), True))
            self.backend.write_actuators(wheel, torque)
            self.backend.advance(period * 1e-9)
            self.c["cycles"] += 1
            tick = self.next_deadline(tick)

    def next_deadline(self, deadline: int) -> int:
        """The deadline after ``deadline``, skipping (and counting as
        overruns) those already passed: the one overrun definition of every
        omm loop."""
        period = self.period_ns
        nxt = deadline + period
        now = now_ns()
        if now >= nxt:
            missed = (now - nxt) // period + 1
            self.c["overruns"] += missed
            nxt += missed * period
        return nxt

    def run_lockstep(self) -> None:
        end_sim = int(self.args.duration * 1e9) if self.args.duration else None
        self.publish(0, True)
        while not self.stop:
            if end_sim is not None and self.state.sim_time_ns >= end_sim:
                return  # the last state (sim time = duration) is published
            cmd = self.wait_answer(self.state.seq)
            if cmd is None:
                return
            self.step(*self.decide(cmd, judge(cmd, 0, False)))

    def run(self) -> None:
        t0 = now_ns()
        try:
            if self.args.mode == "realtime":
                self.run_realtime()
            elif self.args.mode == "paced":
                self.run_paced()
            else:
                self.run_lockstep()
        finally:
            self.wall_s = (now_ns() - t0) * 1e-9
            self.backend.write_actuators(SAFE_WHEELS, SAFE_TORQUE)
            self.backend.close()

    def close(self) -> None:
        """Deletes the ports, then drops the services and the node, so no
        stale resources are left behind."""
        for port in (self.listener, self.subscriber, self.notifier, self.publisher):
            try:
                port.delete()
            except Exception:
                pass
        del self.listener, self.subscriber, self.notifier, self.publisher
        del self.state_ps, self.state_ev, self.cmd_ps, self.cmd_ev
        del self.node
        gc.collect()

    # -- report -------------------------------------------------------------

    def report(self) -> dict:
        return dict(
            bridge="python",
            iceoryx2=IOX_VERSION,
            mode=self.args.mode,
            robot=self.args.robot,
            period_ns=self.period_ns,
            first_seq=1 if self.state.seq else 0,
            last_seq=self.state.seq,
            sim_time_s=self.state.sim_time_ns * 1e-9,
            wall_s=getattr(self, "wall_s", 0.0),
            **self.c,
            latency_ns=dict(round_trip=self.round_trip.summary(), answer=self.answer.summary()),
        )


def print_table(rep: dict) -> None:
    c = rep
    print(
        f"omm-pybridge: {c['mode']}, robot '{c['robot']}': {c['cycles']} cycles, "
        f"{c['overruns']} overruns, states 1..{c['last_seq']}, "
        f"{c['commands_received']} commands ({c['answered_states']} states answered, "
        f"{c['unmatched_run_commands']} unmatched Run), {c['run_applied']} applied, "
        f"{c['safe_state_cycles']} safe-state cycles (none {c['no_command']}, hold "
        f"{c['hold_commands']}, stale {c['stale_commands']}, non-finite "
        f"{c['non_finite_commands']}), sim {c['sim_time_s']:.3f} s in {c['wall_s']:.3f} s"
    )
    print(f"{'latency [µs]':<14}{'count':>8}{'p50':>9}{'p90':>9}{'p99':>9}{'p99.9':>9}{'max':>9}")
    for name, h in c["latency_ns"].items():
        print(
            f"{name:<14}{h['count']:>8}"
            + "".join(f"{h[k] / 1000:>9.1f}" for k in ("p50", "p90", "p99", "p999", "max"))
        )
    sys.stdout.flush()


# ---------------------------------------------------------------------------
# Best-effort real-time set-up (as omm-controller does; warnings, never fatal)
# ---------------------------------------------------------------------------


def realtime_setup(args) -> None:
    gc.collect()
    gc.freeze()  # move everything to the permanent generation ...
    gc.disable()  # ... and no cyclic GC pauses in the loop (the loop makes no cycles)
    if args.cpu is not None:
        try:
            os.sched_setaffinity(0, {args.cpu})
        except OSError as e:
            print(f"omm-pybridge: warning: pinning to CPU {args.cpu} refused ({e})", file=sys.stderr)
    if args.priority > 0:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.priority))
        except OSError as e:
            print(
                f"omm-pybridge: warning: SCHED_FIFO {args.priority} refused ({e}); "
                "needs root, CAP_SYS_NICE or LimitRTPRIO (docs/deploy.md)",
                file=sys.stderr,
            )
    if args.mlock:
        libc = ctypes.CDLL(None, use_errno=True)
        MCL_CURRENT, MCL_FUTURE = 1, 2
        if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
            err = ctypes.get_errno()
            print(
                f"omm-pybridge: warning: mlockall refused ({os.strerror(err)}); "
                "raise `ulimit -l` / LimitMEMLOCK (docs/deploy.md)",
                file=sys.stderr,
            )


def load_backend(spec: str):
    """``sim`` or ``module:Class`` (a robot.Backend subclass, constructed
    without arguments)."""
    if spec == "sim":
        from robot import SimulatedRobot

        return SimulatedRobot()
    mod, _, cls = spec.partition(":")
    if not cls:
        raise SystemExit(f"omm-pybridge: --backend: '{spec}' is not 'sim' or 'module:Class'")
    return getattr(importlib.import_module(mod), cls)()


def parse_args(argv):
    p = argparse.ArgumentParser(
        prog="bridge.py", description="omm ABI v1 bridge in Python (iceoryx2 0.9.3)"
    )
    p.add_argument("--robot", default=omm_abi.DEFAULT_ROBOT, help="robot name in omm/<robot>/... (default robot0)")
    p.add_argument("--mode", choices=("realtime", "paced", "lockstep"), default="realtime")
    p.add_argument("--deadline-us", type=float, default=500.0,
                   help="paced: deadline inside the period for the answer to its state [µs] (default 500)")
    p.add_argument("--duration", type=float, default=None,
                   help="run length [s]: wall-clock in realtime, simulated in lockstep (default: until SIGINT/SIGTERM)")
    p.add_argument("--period-us", type=int, default=1000, help="period [µs] (default 1000 = 1 kHz)")
    p.add_argument("--backend", default="sim", help="'sim' (robot.SimulatedRobot) or module:Class (default sim)")
    p.add_argument("--report", default=None, help="write the counters and latency percentiles to this JSON file at exit")
    p.add_argument("--spin-us", type=int, default=0,
                   help="realtime: busy-wait the last N µs before each deadline (less jitter, burns CPU; default 0)")
    p.add_argument("--republish-ms", type=float, default=100.0,
                   help="lockstep: re-publish an unanswered state every N ms (default 100)")
    p.add_argument("--cpu", type=int, default=None, help="pin to this CPU (best effort)")
    p.add_argument("--priority", type=int, default=0, help="SCHED_FIFO priority 1..99, 0 = SCHED_OTHER (default 0; best effort)")
    p.add_argument("--mlock", action="store_true", help="mlockall(MCL_CURRENT|MCL_FUTURE) (best effort)")
    a = p.parse_args(argv)
    try:
        validate_robot_name(a.robot)
    except ValueError as e:
        p.error(f"--robot: {e}")
    if not 100 <= a.period_us <= 100_000:
        p.error(f"--period-us: {a.period_us} must be in 100..=100000 (the period bounds of omm-controller and omm-plant)")
    if not 1 <= a.deadline_us < a.period_us:
        p.error(f"--deadline-us: {a.deadline_us} must be in [1, {a.period_us}) µs (inside the period)")
    if a.duration is not None and not (math.isfinite(a.duration) and a.duration > 0):
        p.error(f"--duration: {a.duration} must be > 0")
    if not 0 <= a.priority <= 99:
        p.error(f"--priority: {a.priority} must be in 0..=99")
    if a.spin_us < 0 or a.republish_ms <= 0:
        p.error("--spin-us must be >= 0 and --republish-ms > 0")
    return a


def main(argv=None) -> int:
    args = parse_args(sys.argv[1:] if argv is None else argv)
    have = getattr(iox, "__version__", None)
    try:
        from importlib.metadata import version

        have = version("iceoryx2")
    except Exception:
        pass
    if have is not None and have != IOX_VERSION:
        print(
            f"omm-pybridge: iceoryx2 {have} is installed, the Rust side pins {IOX_VERSION}; "
            f"install exactly iceoryx2=={IOX_VERSION} (requirements.txt)",
            file=sys.stderr,
        )
        return 1
    backend = load_backend(args.backend)
    try:
        bridge = Bridge(args, backend)
    except PlantRunning as e:
        print(f"omm-pybridge: {e}", file=sys.stderr)
        return 3
    except Exception as e:  # IpcError and iceoryx2's own exceptions
        print(f"omm-pybridge: {e}", file=sys.stderr)
        return 1

    def on_signal(signum, _frame):
        bridge.stop = True

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    realtime_setup(args)
    print(
        f"omm-pybridge: robot '{args.robot}', {args.mode} mode, period {args.period_us} µs, "
        f"backend {type(backend).__name__}, iceoryx2 {IOX_VERSION}, "
        f"prefix {os.environ.get(PREFIX_ENV, '(default)')}",
        file=sys.stderr,
        flush=True,
    )
    try:
        bridge.run()
    finally:
        gc.enable()
        rep = bridge.report()
        bridge.close()
        print_table(rep)
        if args.report:
            tmp = args.report + ".tmp"
            with open(tmp, "w") as f:
                json.dump(rep, f, indent=2)
                f.write("\n")
            os.replace(tmp, args.report)
    return 0


if __name__ == "__main__":
    sys.exit(main())
