#!/usr/bin/env bash
# System packages the project needs, installed where missing (apt): a C compiler to build the plant
# FMUs (the mujoco wheel ships the headers and libmujoco) and the C controller (examples/c_controller, with
# libcrypto's headers: libssl-dev), can-utils for the vcan tests and chromium for
# the HTML reports in a real browser (tests/test_browser.py). What the
# VM for those tests needs (qemu, a kernel, busybox) ci/vcan-vm.sh installs itself.
set -euo pipefail
missing=()
command -v cc >/dev/null 2>&1 || missing+=(gcc libc6-dev)
[[ -e /usr/include/openssl/cmac.h ]] || missing+=(libssl-dev)  # the C controller (examples/c_controller): libcrypto
command -v candump >/dev/null 2>&1 || missing+=(can-utils)
command -v chromium >/dev/null 2>&1 || missing+=(chromium)  # the HTML reports in a real browser (tests)
if ((${#missing[@]})); then
  if command -v apt-get >/dev/null 2>&1; then
    SUDO=""; [[ $(id -u) -eq 0 ]] || SUDO="sudo"
    $SUDO apt-get update -qq
    DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
  else
    echo "ci/install-system.sh: please install: ${missing[*]}" >&2
    exit 1
  fi
fi
