#!/usr/bin/env bash
# Installs everything mocapdb needs to build and test on Debian 12 (as root,
# or with sudo available). Idempotent; only Debian's own packages.
set -euo pipefail
pkgs=(build-essential cmake pkg-config git
      liblmdb-dev lmdb-utils libflatbuffers-dev flatbuffers-compiler
      libeigen3-dev libspectra-dev libzstd-dev
      doctest-dev libcli11-dev nlohmann-json3-dev)
if [[ "${MOCAPDB_WITH_CLANG:-0}" == 1 ]]; then pkgs+=(clang libclang-rt-14-dev); fi
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
  SUDO=""; [[ $(id -u) -ne 0 ]] && SUDO=sudo
  export DEBIAN_FRONTEND=noninteractive
  $SUDO apt-get update -qq
  $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
