#!/usr/bin/env bash
# Creates (or reuses) the venv of the ROS 2 bridge (`omm ros2`,
# examples/ros2/omm_ros2.py) and of its test (tests/tests/ros2.rs): rclpy on Fast DDS
# from PyPI's ROS 2 wheels and iceoryx2==0.9.3, pinned in
# examples/ros2/requirements.txt. No ROS installation is needed.
#
# Usage: .ci/ros2-venv.sh [VENV_DIR]         (default: target/ros2-venv)
# Env:   PYTHON=python3.x to choose the interpreter (the wheels used here are
#        cp311 manylinux_2_28 x86_64; pip names what is missing elsewhere).
# Prints the venv's python on the last line of stdout. Idempotent: a venv
# whose packages already import is reused without network access.
# Exits non-zero with a message naming what is missing.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

venv="${1:-target/ros2-venv}"
py="${PYTHON:-python3}"
req="examples/ros2/requirements.txt"

check() {
  "$venv/bin/python" - <<'PY' 2>/dev/null
import sys
from importlib.metadata import version
import iceoryx2  # noqa: F401
import rclpy  # noqa: F401
from sensor_msgs.msg import JointState  # noqa: F401
from trajectory_msgs.msg import JointTrajectory  # noqa: F401
from diagnostic_msgs.msg import DiagnosticArray  # noqa: F401
from std_msgs.msg import Float64MultiArray  # noqa: F401
want = {}
for line in open("examples/ros2/requirements.txt"):
    line = line.split("#")[0].strip()
    if "==" in line:
        name, v = line.split("==")
        want[name.strip()] = v.strip()
sys.exit(0 if all(version(n) == v for n, v in want.items()) else 1)
PY
}

if [ -x "$venv/bin/python" ] && check; then
  echo "ros2-venv: $venv has the packages of $req" >&2
  echo "$venv/bin/python"
  exit 0
fi
command -v "$py" >/dev/null 2>&1 || {
  echo "ros2-venv: '$py' not found: install python3 and python3-venv" >&2; exit 1; }
if [ ! -x "$venv/bin/python" ]; then
  if ! "$py" -m venv "$venv" >&2; then
    echo "ros2-venv: '$py -m venv' failed: install the venv module (Debian: apt-get install python3-venv)" >&2
    exit 1
  fi
fi
if ! "$venv/bin/python" -m pip install --disable-pip-version-check --no-input -q -r "$req" >&2; then
  echo "ros2-venv: 'pip install -r $req' failed (is PyPI reachable? is there a wheel for this python and platform?)" >&2
  exit 1
fi
if ! check; then
  echo "ros2-venv: the packages of $req are installed in $venv but do not import" >&2
  exit 1
fi
echo "ros2-venv: made $venv with the packages of $req" >&2
echo "$venv/bin/python"
