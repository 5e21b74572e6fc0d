#!/usr/bin/env python3
"""The ROS 2 side of tests/tests/ros2.rs: a plain rclpy node (PyPI wheels,
Fast DDS) that watches and commands omm's ROS 2 bridge like any ROS 2 tool.

    ros2_probe.py observe --robot R --out FILE.json
        /joint_states for 2 s from the first message, /diagnostics (Run),
        /omm/R/tracking_error; publishes JointTrajectory messages on
        /omm/R/joint_trajectory and records how many subscriptions matched.
    ros2_probe.py send --robot R --cases CASES.json --out FILE.json
        publishes each case's JointTrajectory once the bridge subscribes,
        and waits for the bridge's verdict on /diagnostics (refused or
        accepted); after the last case, waits `settle_s` and averages 1 s of
        /joint_states.
    --then-hold (either mode): at the end print "PROBE: stop the plant" and
        wait for the controller's Hold on /diagnostics.

Exit 0 with the JSON written, 1 on a timeout (the JSON says how far it got).
Assertions are the Rust test's.
"""

import argparse
import json
import sys
import time

import os

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir, "examples", "ros2"))

import rclpy  # noqa: E402
from omm_ros2 import ros_robot_name  # noqa: E402
from builtin_interfaces.msg import Duration
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory, JointTrajectoryPoint

QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


class Probe:
    def __init__(self, robot):
        self.node = rclpy.create_node("omm_test_probe")
        robot = ros_robot_name(robot)
        self.robot = robot
        self.js = []
        self.err = []
        self.diag_ctl = []
        self.diag_bridge = []
        self.node.create_subscription(JointState, "/joint_states", self.on_js, QOS)
        self.node.create_subscription(
            JointState, f"/omm/{robot}/tracking_error", self.on_err, QOS
        )
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self.on_diag, QOS)
        self.traj_pub = self.node.create_publisher(
            JointTrajectory, f"/omm/{robot}/joint_trajectory", QoSProfile(
                history=HistoryPolicy.KEEP_LAST, depth=10,
                reliability=ReliabilityPolicy.RELIABLE,
                durability=DurabilityPolicy.VOLATILE)
        )

    def on_js(self, m):
        t = m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec
        self.js.append((time.monotonic(), t, list(m.name), list(m.position), list(m.velocity),
                        list(m.effort)))

    def on_err(self, m):
        self.err.append((list(m.name), list(m.position)))

    def on_diag(self, m):
        for s in m.status:
            d = dict(level=int.from_bytes(s.level, "little") if isinstance(s.level, bytes)
                     else int(s.level), message=s.message,
                     values={kv.key: kv.value for kv in s.values}, at=time.monotonic())
            if s.name.endswith(": controller"):
                self.diag_ctl.append(d)
            elif s.name.endswith(": ros2 bridge"):
                self.diag_bridge.append(d)

    def spin_until(self, cond, timeout):
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            rclpy.spin_once(self.node, timeout_sec=0.01)
            if cond():
                return True
        return False

    def spin_for(self, s):
        t_end = time.monotonic() + s
        while time.monotonic() < t_end:
            rclpy.spin_once(self.node, timeout_sec=0.01)


def trajectory(case):
    m = JointTrajectory()
    stamp = case.get("stamp_ns", 0)
    m.header.stamp.sec = stamp // 1_000_000_000
    m.header.stamp.nanosec = stamp % 1_000_000_000
    m.joint_names = case["joint_names"]
    for p in case["points"]:
        pt = JointTrajectoryPoint()
        pt.positions = [float(x) for x in p["positions"]]
        ns = round(p["t"] * 1e9)
        pt.time_from_start = Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
        m.points.append(pt)
    return m


def observe(p, a, res):
    if not p.spin_until(lambda: p.js, 60):
        res["error"] = "no /joint_states within 60 s"
        return 1
    t0 = p.js[0][0]
    p.spin_for(max(0.0, t0 + a.window_s - time.monotonic()))
    window = [x for x in p.js if x[0] - t0 <= a.window_s]
    res["window_s"] = a.window_s
    res["joint_states"] = [dict(stamp_ns=x[1], names=x[2], position=x[3], velocity=x[4],
                                effort=x[5]) for x in window]
    ok = p.spin_until(lambda: any(d["message"] == "Run" for d in p.diag_ctl) and p.err, 30)
    res["diag_run"] = next((d for d in p.diag_ctl if d["message"] == "Run"), None)
    res["tracking_error"] = p.err[:3]
    if not ok:
        res["error"] = "no Run on /diagnostics or no tracking_error within 30 s"
        return 1
    # The same publisher as the inbound test: nothing may subscribe to it.
    matched = 0
    q = [1.0, 1.0, 1.0]
    for k in range(6):
        matched = max(matched, p.traj_pub.get_subscription_count())
        p.traj_pub.publish(trajectory(dict(joint_names=["theta1", "theta2", "theta3"],
                                           points=[dict(t=1.0 + k, positions=q)])))
        p.spin_for(0.5)
    res["trajectory_subscriptions"] = matched
    res["bridge_before_stop"] = p.diag_bridge[-1] if p.diag_bridge else None
    res["controller_end"] = p.diag_ctl[-1] if p.diag_ctl else None
    if a.then_hold:
        return wait_hold(p, res)
    return 0


def send(p, a, res):
    with open(a.cases) as f:
        cases = json.load(f)
    if not p.spin_until(lambda: p.traj_pub.get_subscription_count() > 0 and p.diag_bridge, 60):
        res["error"] = "the bridge did not subscribe to joint_trajectory within 60 s"
        return 1
    res["cases"] = []
    for case in cases:
        b0 = p.diag_bridge[-1]["values"]
        refused0 = int(b0["refused_by_bridge"]) + int(b0["refused_by_controller"])
        accepted0 = int(b0["messages_accepted"])
        n0 = len(p.diag_bridge)
        p.traj_pub.publish(trajectory(case))

        def verdict():
            for d in p.diag_bridge[n0:]:
                v = d["values"]
                if int(v["refused_by_bridge"]) + int(v["refused_by_controller"]) > refused0:
                    return ("refused", d)
                if int(v["messages_accepted"]) > accepted0 and v["last_accepted"]:
                    return ("accepted", d)
            return None

        if not p.spin_until(lambda: verdict() is not None, 60):
            res["cases"].append(dict(name=case["name"], verdict=None))
            res["error"] = f"no verdict on case {case['name']} within 60 s"
            return 1
        v, d = verdict()
        res["cases"].append(dict(name=case["name"], verdict=v, bridge=d,
                                 controller=p.diag_ctl[-1] if p.diag_ctl else None))
    last = cases[-1]
    if a.settle_s > 0:
        # Wait in trajectory time (the plant's clock, which lags the wall
        # clock when the loaded VM makes the paced plant skip periods).
        sim0 = float(res["cases"][-1]["controller"]["values"]["sim_time_s"])
        target = sim0 + last["points"][-1]["t"] + a.settle_s
        if not p.spin_until(lambda: p.diag_ctl and
                            float(p.diag_ctl[-1]["values"].get("sim_time_s", 0)) >= target, 180):
            res["error"] = f"the controller's trajectory time did not reach {target} s"
            return 1
        n0 = len(p.js)
        p.spin_for(1.0)
        tail = p.js[n0:]
        if not tail:
            res["error"] = "no /joint_states after the trajectory"
            return 1
        res["final"] = dict(names=tail[-1][2],
                            mean=[sum(x[3][i] for x in tail) / len(tail)
                                  for i in range(len(tail[-1][3]))],
                            samples=len(tail))
    res["controller_end"] = p.diag_ctl[-1] if p.diag_ctl else None
    if a.then_hold:
        return wait_hold(p, res)
    return 0


def wait_hold(p, res):
    """Asks the test to stop the plant; waits for the controller's Hold."""
    print("PROBE: stop the plant", flush=True)
    ok = p.spin_until(lambda: p.diag_ctl and p.diag_ctl[-1]["message"].startswith("Hold"), 30)
    res["diag_hold"] = p.diag_ctl[-1] if p.diag_ctl else None
    if not ok:
        res["error"] = "no Hold on /diagnostics within 30 s of the stop"
        return 1
    return 0


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("mode", choices=["observe", "send"])
    ap.add_argument("--robot", required=True)
    ap.add_argument("--out", required=True)
    ap.add_argument("--cases")
    ap.add_argument("--window-s", type=float, default=2.0)
    ap.add_argument("--settle-s", type=float, default=0.0)
    ap.add_argument("--then-hold", action="store_true",
                    help="at the end, print the stop mark and wait for Hold")
    a = ap.parse_args()
    rclpy.init()
    p = Probe(a.robot)
    res = {}
    try:
        rc = observe(p, a, res) if a.mode == "observe" else send(p, a, res)
    finally:
        with open(a.out + ".tmp", "w") as f:
            json.dump(res, f)
        os.replace(a.out + ".tmp", a.out)
        p.node.destroy_node()
        rclpy.try_shutdown()
    return rc


if __name__ == "__main__":
    sys.exit(main())
