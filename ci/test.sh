#!/usr/bin/env bash
# The test command (README): installs what the project needs (ci/install-system.sh: gcc, can-utils,
# with apt where missing), lints, then tests the product as users get it: the wheel built, installed
# into a fresh venv and run from outside the checkout (ci/wheel-stage.sh: the README's commands and the
# whole test suite against the installed package), then the SocketCAN tests for real: on this host if
# it has vcan0, otherwise inside a VM with a real Linux kernel (ci/vcan-vm.sh), with the same installed
# package. MTJSIM_SKIP_VCAN_VM=1 leaves the VM stage out (a quick local run). Arguments go to pytest.
# Python packages come at the versions of ci/constraints.txt (MTJSIM_CONSTRAINTS= for the newest allowed).
set -euo pipefail
cd "$(dirname "$0")/.."
bash ci/install-system.sh
constraints=${MTJSIM_CONSTRAINTS-ci/constraints.txt}  # (empty: the newest versions pyproject.toml allows)
pip_constraints=()
[[ -z $constraints ]] || pip_constraints=(-c "$constraints")
python3 -m pip install --quiet "${pip_constraints[@]}" -e '.[test]'
python3 -m ruff check .
python3 -m mypy  # the packages and settings: pyproject.toml, [tool.mypy]
venv_python=$(MTJSIM_REQUIRE_BROWSER=1 bash ci/wheel-stage.sh "$@" | tail -n 1)
if [[ -e /sys/class/net/vcan0 ]]; then
  echo "ci/test.sh: vcan0 is here: the vcan tests ran above"
elif [[ ${MTJSIM_SKIP_VCAN_VM:-0} == 1 ]]; then
  echo "ci/test.sh: MTJSIM_SKIP_VCAN_VM=1: the vcan tests were not run" >&2
else
  MTJSIM_PYTHON=$venv_python bash ci/vcan-vm.sh
fi
