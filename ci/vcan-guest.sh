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
# Each test has its own time limit, well inside ci/vcan-vm.sh's limit for the whole VM: under software
# emulation a process start costs tens of seconds and a test a minute or two (the split set-up starts two
# processes), so 600 s is a hung test, not a slow one. The signal method (SIGALRM in the test's own thread):
# pytest-timeout's thread method keeps a timer thread beside every test, and with a second thread in the
# process the engine may not fork its nodes (mtjsim.engine.fork.can_fork) and spawns them instead, each
# importing everything afresh: minutes a run under emulation. A test stuck in a C call that SIGALRM cannot
# end is ended by ci/vcan-vm.sh's limit; -v has named it as it started. --durations=0: each test's time.
# Only the test files with vcan tests are collected: collecting the others imports all they import, which
# under emulation takes minutes.
mapfile -t files < <(grep -l "mark.vcan" "$root"/tests/test_*.py)
exec "$python" -m pytest --import-mode=importlib -m vcan -p no:cacheprovider -rA -v --durations=0 \
  --timeout 600 --timeout-method=signal --rootdir "$root" -c "$root/pyproject.toml" "${files[@]}" "$@"
