#!/usr/bin/env bash
# Creates (or reuses) the Python venv of the Python bridge test
# (tests/tests/python_bridge.rs) and installs the pinned iceoryx2 from PyPI:
#   examples/python-bridge/requirements.txt  (iceoryx2==0.9.3)
# and the tests' own packages (tests/requirements.txt: the MCAP readers of
# the flight-record test).
#
# Usage: .ci/python-venv.sh [VENV_DIR]       (default: ./.venv at the repository root;
#        the tests pass target/python-venv)
# Env:   PYTHON=python3.x to choose the interpreter (>= 3.8; the wheel is
#        abi3 manylinux_2_34, i.e. glibc >= 2.34 on x86_64/aarch64).
# Prints the venv's python on the last line of stdout. Idempotent: a venv
# that already has the pinned version is reused without network access.
# Exits non-zero with a message naming what is missing.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."

venv="${1:-.venv}"
py="${PYTHON:-python3}"
req="examples/python-bridge/requirements.txt"
treq="tests/requirements.txt"
want="$(sed -n 's/^iceoryx2==\([0-9.]*\).*/\1/p' "$req")"
[ -n "$want" ] || { echo "python-venv: no 'iceoryx2==X.Y.Z' pin in $req" >&2; exit 2; }

check() {
  "$venv/bin/python" - "$want" <<'PY' 2>/dev/null
import sys
from importlib.metadata import version
import iceoryx2  # noqa: F401  (the compiled module must load)
import mcap.reader  # noqa: F401  (tests/requirements.txt)
import mcap_ros2.decoder  # noqa: F401
sys.exit(0 if version("iceoryx2") == sys.argv[1] else 1)
PY
}

if [ -x "$venv/bin/python" ] && check; then
  :
elif [ -x "$venv/bin/python" ] && "$venv/bin/python" -m pip install --disable-pip-version-check \
       --no-input -q -r "$req" -r "$treq" >&2 && check; then
  echo "python-venv: added the missing packages to $venv" >&2
fi
if [ -x "$venv/bin/python" ] && check; then
  echo "python-venv: $venv has iceoryx2==$want and the tests' packages" >&2
  echo "$venv/bin/python"
  exit 0
fi

command -v "$py" >/dev/null 2>&1 || {
  echo "python-venv: '$py' not found: install python3 (>= 3.8) and python3-venv" >&2; exit 1; }
if ! "$py" -m venv --clear "$venv" >&2; then
  echo "python-venv: '$py -m venv' failed: install the venv module (Debian: apt-get install python3-venv)" >&2
  exit 1
fi
if ! "$venv/bin/python" -m pip install --disable-pip-version-check --no-input -q -r "$req" -r "$treq" >&2; then
  echo "python-venv: 'pip install -r $req -r $treq' failed (is PyPI reachable? a wheel for this platform: abi3, manylinux_2_34)" >&2
  exit 1
fi
if ! check; then
  echo "python-venv: iceoryx2==$want (and $treq) installed but do not import in $venv" >&2
  exit 1
fi
echo "python-venv: created $venv with iceoryx2==$want" >&2
echo "$venv/bin/python"
