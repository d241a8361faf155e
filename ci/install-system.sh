#!/usr/bin/env bash
# System packages the project needs, installed where missing (apt): a C compiler to build the plant
# FMUs (the mujoco wheel ships the headers and libmujoco), and can-utils for the vcan tests. What the
# VM for those tests needs (qemu, a kernel, busybox) ci/vcan-vm.sh installs itself.
set -euo pipefail
missing=()
command -v cc >/dev/null 2>&1 || missing+=(gcc libc6-dev)
command -v candump >/dev/null 2>&1 || missing+=(can-utils)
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
