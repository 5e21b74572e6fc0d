#!/usr/bin/env python3
"""Drive the platform around a circle while the arm waves, from Python.

Builds 200 waypoints (more than one 64-point message, so they are streamed)
around the paper scenario's initial pose and sends them with
``shared/python/omm_trajectory.py`` to a controller started with
``--reference trajectory``::

    .ci/python-venv.sh           # once: ./.venv with iceoryx2==0.9.3
    target/release/omm-plant --robot robot0 &
    target/release/omm-controller --robot robot0 --reference trajectory &
    .venv/bin/python examples/trajectory/circle.py --robot robot0

It prints a line as it waits for the controller and as each message is
accepted (each starts when the previous one's points run out, so the
whole motion takes about 21 s).
"""

import argparse
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "shared", "python"))

from omm_trajectory import Refused, SendError, TrajectorySender  # noqa: E402


def circle(n=200, period=20.0, radius=0.5):
    """n points over one period [s]: the platform on a circle of `radius` [m]
    (starting at rest at its initial pose), the arm joints on sines."""
    q0 = [2.0, 2.0, 0.5, 1.0, 1.0, 1.0]
    pts = []
    for k in range(n):
        t = 1.0 + period * k / (n - 1)
        a = 2 * math.pi * (t - 1.0) / period
        pts.append(
            (
                t,
                [
                    q0[0] + radius * math.sin(a),
                    q0[1] + radius * (1 - math.cos(a)),
                    q0[2],
                    q0[3] + 0.5 * math.sin(a),
                    q0[4] + 0.3 * math.sin(2 * a),
                    q0[5] - 0.3 * math.sin(a),
                ],
            )
        )
    return pts


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", default="robot0")
    ap.add_argument("--start-in", type=float, default=0.5)
    ap.add_argument("--points", type=int, default=200)
    a = ap.parse_args()
    def progress(seq, n, start_s):
        print(f"circle: message {seq}/{n} accepted (starts at trajectory time {start_s:.3f} s)",
              flush=True)

    print(f"circle: waiting for omm-controller's status on omm/{a.robot}/status "
          "(started with --reference trajectory)", flush=True)
    try:
        with TrajectorySender(a.robot) as s:
            t0 = s.send(circle(a.points), start_in=a.start_in, progress=progress)
    except (Refused, SendError) as e:
        print(f"circle: {e}", file=sys.stderr)
        return 1
    print(f"circle: {a.points} points accepted, t = 0 at trajectory time {t0} ns")
    return 0


if __name__ == "__main__":
    sys.exit(main())
