#!/usr/bin/env bash
# Configures and builds nanoloop into ${NANOLOOP_BUILD_DIR:-build}. Extra args go to cmake.
set -euo pipefail
cd "$(dirname "$0")/.."
build="${NANOLOOP_BUILD_DIR:-build}"
cmake -S . -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DNANOLOOP_WERROR=ON "$@" >/dev/null
cmake --build "$build" -j "$(nproc)"
