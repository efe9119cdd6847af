#!/usr/bin/env bash
# Create the *separate* virtual environment used only by the Crocoddyl
# reference scripts in scripts/reference/ (crocoddyl is never a dependency of
# the ioc library).
#
# Usage:  scripts/reference/setup_venv.sh [VENV_DIR]
#         (default VENV_DIR: <repo root>/.venv-crocoddyl, gitignored by .venv*)
#         PYTHON=python3.11 scripts/reference/setup_venv.sh   # choose interpreter
#
# Pins: crocoddyl 3.2.1 crashes with pin 4.1, hence pin==4.0.0.
#   example-robot-data-loaders 5.0.0 provides the python module
#   `example_robot_data` (it depends on example-robot-data 5.0.0, which only
#   ships the URDF/mesh files, and on pin).
# Prints the path of the venv's python on the last line of stdout.
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
venv="${1:-$repo/.venv-crocoddyl}"
python="${PYTHON:-python3}"

if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
"$venv/bin/python" -m pip install --quiet --upgrade pip >&2
"$venv/bin/python" -m pip install --quiet \
    "pin==4.0.0" "crocoddyl==3.2.1" "example-robot-data-loaders==5.0.0" >&2

# smoke test: versions and the loader used by crocoddyl_problems.py
"$venv/bin/python" - >&2 <<'EOF'
import crocoddyl, pinocchio, example_robot_data
assert crocoddyl.__version__ == "3.2.1", crocoddyl.__version__
assert pinocchio.__version__ == "4.0.0", pinocchio.__version__
example_robot_data.load("ur5")
print("crocoddyl", crocoddyl.__version__, "pinocchio", pinocchio.__version__,
      "example_robot_data OK")
EOF
echo "$venv/bin/python"
