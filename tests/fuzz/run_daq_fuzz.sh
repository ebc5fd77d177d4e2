#!/usr/bin/env bash
# Builds the comedi option fuzzer (tests/fuzz/daq) with clang + libFuzzer + ASan/UBSan in its
# own build directory and runs it for a bounded time, starting from the seed corpus.
#
#   tests/fuzz/run_daq_fuzz.sh [SECONDS]        default 20
#   NANOLOOP_FUZZ_BUILD_DIR=...                 default <repo>/build-fuzz-daq
#
# New inputs go to a scratch directory, not into the repo: copy an interesting one (or a crash
# artifact, printed at the end) into tests/fuzz/daq/corpus/ by hand, and the normal test suite
# replays it from then on (ctest -R daq_fuzz_options_corpus).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
build=${NANOLOOP_FUZZ_BUILD_DIR:-$root/build-fuzz-daq}
seconds=${1:-20}
work=$(mktemp -d "${TMPDIR:-/tmp}/nanoloop-daq-fuzz.XXXXXX")

# Everything instrumented for coverage and the sanitizers (the option parser lives in hal/);
# the fuzz target adds -fsanitize=fuzzer, which brings libFuzzer's main.
sanitize="-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer"
cmake -S "$root" -B "$build" -G Ninja \
  -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS="$sanitize" \
  -DNANOLOOP_FUZZ=ON -DNANOLOOP_BUILD_BENCH=OFF -DNANOLOOP_BUILD_TESTS=ON >/dev/null
cmake --build "$build" --target fuzz_daq_options

mkdir -p "$work/corpus"
echo "nanoloop: fuzzing the comedi options for ${seconds} s (scratch: $work)"
status=0
"$build/tests/fuzz/daq/fuzz_daq_options" \
  -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
  -dict="$root/tests/fuzz/daq/daq_options.dict" \
  -artifact_prefix="$work/" \
  "$work/corpus" "$root/tests/fuzz/daq/corpus" || status=$?
artifacts=$(find "$work" -maxdepth 1 -type f \( -name 'crash-*' -o -name 'leak-*' -o -name 'timeout-*' -o -name 'oom-*' \) | sort)
if [ -n "$artifacts" ]; then
  echo "nanoloop: the fuzzer found problems; reproduce with $build/tests/fuzz/daq/fuzz_daq_options <file>:"
  echo "$artifacts"
fi
echo "nanoloop: $(find "$work/corpus" -type f | wc -l) new corpus inputs in $work/corpus"
exit "$status"
