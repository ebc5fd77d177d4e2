#!/usr/bin/env bash
# Installs the Debian 12 packages nanoloop builds and tests with (needs root).
set -euo pipefail
packages=(
  cmake ninja-build g++ pkg-config clang-format
  libeigen3-dev libcli11-dev nlohmann-json3-dev libfmt-dev libspdlog-dev libyaml-cpp-dev libsystemd-dev
  libgtest-dev libgmock-dev libbenchmark-dev libcomedi-dev libfftw3-dev
  libssl-dev openssl
  libboost-dev libjs-dygraphs python3-websocket python3-numpy
  libhdf5-dev python3-h5py python3-yaml chromium
  systemd rt-tests strace cyclonedds-dev cyclonedds-tools iproute2
)
missing=()
for p in "${packages[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "nanoloop: installing ${missing[*]}"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -q
  apt-get install -y -q "${missing[@]}"
fi
