#!/usr/bin/env bash
# System packages the project needs: a C compiler to build the plant FMUs (the mujoco wheel ships
# the headers and libmujoco). Installs only what is missing, with apt where it is available.
set -euo pipefail
missing=()
command -v cc >/dev/null 2>&1 || missing+=(gcc libc6-dev)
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
