#!/usr/bin/env bash
# Runs inside the virtme-ng guest (a real Linux kernel with CAN): creates vcan0 (CAN FD capable) and
# vcan1, a multicast-capable dummy interface for udp_multicast, then the vcan tests. Skips fail.
set -euo pipefail
python=$1
root=$2
shift 2
modprobe vcan
for dev in vcan0 vcan1; do
  ip link add "$dev" type vcan
  ip link set "$dev" mtu 72   # CAN FD frames
  ip link set up "$dev"
done
ip link add dummy0 type dummy
ip link set dummy0 multicast on up
ip -br link
export MTJSIM_REQUIRE_VCAN=1 MTJSIM_CACHE="${MTJSIM_CACHE:-/tmp/mtjsim-cache}"
# from outside the checkout (MTJSIM_TEST_INSTALLED=1: the package installed beside $python, as
# ci/wheel-stage.sh tests it; conftest checks it does not come from the checkout)
cd /tmp
# Each test has its own time limit, well inside ci/vcan-vm.sh's 1800 s for the whole VM: the 9 tests take about
# 14 minutes together on an idle host under software emulation (about 1.5 minutes each; one runs
# three co-simulations), so 600 s is a hung test, not a slow one. The thread method fires even when the test
# is stuck in a C call: it prints every thread's stack and ends pytest (-v has named the test as it started),
# and the VM goes down with whatever the test left running. --durations=0: each test's time, to tune this by.
exec "$python" -m pytest --import-mode=importlib -m vcan -p no:cacheprovider -rA -v --durations=0 \
  --timeout 600 --timeout-method=thread --rootdir "$root" -c "$root/pyproject.toml" "$root/tests" "$@"
