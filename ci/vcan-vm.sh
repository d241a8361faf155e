#!/usr/bin/env bash
# The SocketCAN tests on a real Linux kernel: boots Debian's kernel with the host's filesystem under
# qemu in software emulation (virtme-ng; KVM does not work here), creates vcan0/vcan1 inside and runs
# `pytest -m vcan` there. Exits non-zero when the VM cannot start or any vcan test fails or is skipped.
set -euo pipefail
cd "$(dirname "$0")/.."
missing=()
command -v qemu-system-x86_64 >/dev/null 2>&1 || missing+=(qemu-system-x86)
command -v candump >/dev/null 2>&1 || missing+=(can-utils)
[[ -x /bin/busybox ]] || missing+=(busybox-static)
ls /boot/vmlinuz-* >/dev/null 2>&1 || missing+=(linux-image-amd64)
if ((${#missing[@]})); then
  SUDO=""; [[ $(id -u) -eq 0 ]] || SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi
# the tests run with MTJSIM_PYTHON (ci/test.sh: the venv of the installed wheel), else this python
python=${MTJSIM_PYTHON:-$(python3 -c 'import sys; print(sys.executable)')}
vng="$(dirname "$python")/vng"  # beside the interpreter: pyenv's shims may not know a new script yet
[[ -x $vng ]] || "$python" -m pip install --quiet -c ci/constraints.txt "virtme-ng>=1.30"
[[ -x $vng ]] || vng=$(command -v vng)
kernel=$(ls /boot/vmlinuz-* | sort -V | tail -n 1)
echo "vcan-vm: booting $kernel (software emulation)"
# the built FMU is cached on the host first: compiling inside the slow guest is not needed
MTJSIM_CACHE=${MTJSIM_CACHE:-$HOME/.cache/mtjsim} "$python" -c 'from plant_fmu.build import fmu_path; fmu_path("two_link")'
# and so is the C controller of examples/c_controller (tests/test_c_controller.py uses it where it is newer than its
# sources; the host suite builds it itself, with -Werror): under emulation its build costs a minute
c_controller=/tmp/mtjsim-c-controller
if command -v cc >/dev/null 2>&1 && [[ -e /usr/include/openssl/cmac.h ]]; then
  mkdir -p "$c_controller" && make -s -B -C examples/c_controller OUT="$c_controller" >/dev/null
fi
# and so is matplotlib's font cache (built in the guest, it costs a minute): under /tmp, which the guest sees
# (and may write, copy-on-write), where its home is read-only
mplconfig=${MPLCONFIGDIR:-/tmp/mtjsim-mplconfig}
MPLCONFIGDIR=$mplconfig "$python" -c 'import matplotlib.font_manager'
# The guest sees this filesystem copy-on-write: what the tests write there is discarded with the VM.
# Its console goes through a pipe: written straight to a log file, it truncated what came before.
status=0
timeout 1800 "$vng" --disable-kvm --force-9p -r "$kernel" -m 2G -p 2 -- \
  "MTJSIM_TEST_INSTALLED=${MTJSIM_PYTHON:+1} MTJSIM_C_CONTROLLER=$c_controller/mtj_ctrl MTJSIM_CACHE=${MTJSIM_CACHE:-$HOME/.cache/mtjsim} MPLCONFIGDIR=$mplconfig bash $PWD/ci/vcan-guest.sh $python $PWD $*" </dev/null 2>&1 \
  | cat || status=$?
if [[ $status -ne 0 ]]; then
  echo "vcan-vm: the vcan tests failed, were skipped, or the VM did not run (status $status)" >&2
fi
exit $status
