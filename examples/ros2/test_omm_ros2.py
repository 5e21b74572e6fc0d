#!/usr/bin/env python3
"""Unit tests of the JointTrajectory → omm::Trajectory.v1 conversion of
omm_ros2.py (no IPC, no DDS: the real trajectory_msgs types). Run by
tests/tests/ros2.rs with the ROS 2 venv's python; exit 0 when all pass."""

import math
import os
import sys
import unittest

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

import omm_ros2 as b  # noqa: E402
from builtin_interfaces.msg import Duration  # noqa: E402
from trajectory_msgs.msg import JointTrajectoryPoint  # noqa: E402

AXES = list(b.DEFAULT_JOINT_NAMES[:6])
Q0 = [2.0, 2.0, 0.5, 1.0, 1.0, 1.0]


def pt(t, pos, vel=None):
    p = JointTrajectoryPoint()
    p.positions = [float(v) for v in pos]
    if vel is not None:
        p.velocities = [float(v) for v in vel]
    ns = round(t * 1e9)
    p.time_from_start = Duration(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    return p


class Convert(unittest.TestCase):
    def test_a_partial_set_keeps_the_other_joints_at_their_desired_value(self):
        out = b.convert(["theta2", "x"], [pt(1.0, [0.3, 5.0]), pt(2.5, [0.4, 6.0])], AXES, Q0)
        self.assertEqual([t for t, *_ in out], [1_000_000_000, 2_500_000_000])
        self.assertEqual(out[0][1], [5.0, 2.0, 0.5, 1.0, 0.3, 1.0])
        self.assertEqual(out[1][1], [6.0, 2.0, 0.5, 1.0, 0.4, 1.0])
        self.assertIsNone(out[0][2])

    def test_velocities_fill_qd_with_zero_for_the_others(self):
        out = b.convert(["theta1"], [pt(1.0, [1.2], [0.1])], AXES, Q0)
        self.assertEqual(out[0][2], [0.0, 0.0, 0.0, 0.1, 0.0, 0.0])
        m = b.messages(out, 0, 1)
        self.assertEqual(m[0].flags, b.TRAJ_FLAG_QD)

    def refused(self, names, points, text):
        with self.assertRaises(b.Refusal) as e:
            b.convert(names, points, AXES, Q0)
        self.assertIn(text, str(e.exception))

    def test_refusals_name_the_reason(self):
        self.refused(["theta1", "elbow"], [pt(1, [1, 1])], "unknown joint 'elbow'")
        self.refused(["theta1", "theta1"], [pt(1, [1, 1])], "listed twice")
        self.refused(["theta1"], [], "no points")
        self.refused([], [pt(1, [])], "joint_names is empty")
        self.refused(["theta1"], [pt(1, [math.nan])], "is not finite")
        self.refused(["theta1"], [pt(1, [1.0], [math.inf])], "velocities[0] (theta1) = inf")
        self.refused(["theta1"], [pt(1, [1.0]), pt(1, [1.1])], "strictly increasing")
        self.refused(["theta1"], [pt(1, [1.0], [0.0]), pt(2, [1.1])], "every point or on none")
        self.refused(["theta1", "theta2"], [pt(1, [1.0])], "1 positions for 2 joint_names")
        p = pt(1, [1.0])
        p.time_from_start = Duration(sec=-1, nanosec=0)
        self.refused(["theta1"], [p], "must be ≥ 0")


class Messages(unittest.TestCase):
    def test_one_message_with_stamp_zero_starts_now(self):
        out = b.convert(["theta1"], [pt(1, [1.1]), pt(2, [1.2])], AXES, Q0)
        (m,) = b.messages(out, 0, 7)
        self.assertEqual((m.seq, m.start_time_ns, m.n_points), (7, 0, 2))
        self.assertEqual(list(m.time_from_start_ns[:2]), [1_000_000_000, 2_000_000_000])

    def test_a_long_trajectory_is_streamed_as_omm_trajectory_send_streams_a_file(self):
        n = 150
        out = b.convert(["theta1"], [pt(0.1 * (k + 1), [1 + 0.001 * k]) for k in range(n)],
                        AXES, Q0)
        ms = b.messages(out, 5_000_000_000, 1)
        self.assertEqual(len(ms), len(b.chunks(n)))
        self.assertEqual([m.n_points for m in ms], [64, 64, 24])
        for m, (base, first, end) in zip(ms, b.chunks(n)):
            t_base = 0 if base is None else out[base][0]
            self.assertEqual(m.start_time_ns, 5_000_000_000 + t_base)
            for j in range(m.n_points):
                self.assertEqual(m.time_from_start_ns[j], out[first + j][0] - t_base)
                self.assertEqual(m.q[j][3], out[first + j][1][3])
        self.assertEqual([m.seq for m in ms], [1, 2, 3])


if __name__ == "__main__":
    r = unittest.main(exit=False, verbosity=2).result
    sys.exit(0 if r.wasSuccessful() else 1)
