#!/usr/bin/env bash
# The test command (README): installs the project with its test extra, lints, runs the test suite,
# then the SocketCAN tests for real: on this host if it has vcan0, otherwise inside a VM with a real
# Linux kernel (ci/vcan-vm.sh). MTJSIM_SKIP_VCAN_VM=1 leaves the VM stage out (a quick local run).
set -euo pipefail
cd "$(dirname "$0")/.."
bash ci/install-system.sh
python3 -m pip install --quiet -e '.[test]'
python3 -m ruff check .
python3 -m pytest "$@"
if [[ -e /sys/class/net/vcan0 ]]; then
  echo "ci/test.sh: vcan0 is here: the vcan tests ran above"
elif [[ ${MTJSIM_SKIP_VCAN_VM:-0} == 1 ]]; then
  echo "ci/test.sh: MTJSIM_SKIP_VCAN_VM=1: the vcan tests were not run" >&2
else
  bash ci/vcan-vm.sh
fi
