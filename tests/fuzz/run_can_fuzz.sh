#!/usr/bin/env bash
# Builds the socketcan fuzzers (tests/fuzz/can: the frame decoder and the option / frame-map
# parser) with clang + libFuzzer + ASan/UBSan in their own build directory and runs each for a
# bounded time, starting from the seed corpus.
#
#   tests/fuzz/run_can_fuzz.sh [SECONDS]        per fuzzer, default 20
#   NANOLOOP_FUZZ_BUILD_DIR=...                 default <repo>/build-fuzz-can
#
# New inputs go to a scratch directory, not into the repo: copy an interesting one (or a crash
# artifact, printed at the end) into tests/fuzz/can/corpus/<decoder|options>/ by hand, and the
# normal test suite replays it from then on (ctest -R can_fuzz_).
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
build=${NANOLOOP_FUZZ_BUILD_DIR:-$root/build-fuzz-can}
seconds=${1:-20}
work=$(mktemp -d "${TMPDIR:-/tmp}/nanoloop-can-fuzz.XXXXXX")
command -v clang++ >/dev/null || { echo "nanoloop: clang++ is needed (apt-get install clang)" >&2; exit 2; }

# Everything instrumented for coverage and the sanitizers (the option reader lives in hal/); the
# fuzz targets add -fsanitize=fuzzer, which brings libFuzzer's main.
sanitize="-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer"
cmake -S "$root" -B "$build" -G Ninja \
  -DCMAKE_CXX_COMPILER=clang++ -DCMAKE_BUILD_TYPE=RelWithDebInfo \
  -DCMAKE_CXX_FLAGS="$sanitize" \
  -DNANOLOOP_FUZZ=ON -DNANOLOOP_BUILD_BENCH=OFF -DNANOLOOP_BUILD_TESTS=ON >/dev/null
cmake --build "$build" --target fuzz_can_decoder fuzz_can_options

status=0
for target in decoder options; do
  mkdir -p "$work/$target"
  dict=()
  [ "$target" = options ] && dict=(-dict="$root/tests/fuzz/can/can_options.dict")
  echo "nanoloop: fuzzing the CAN $target for ${seconds} s (scratch: $work/$target)"
  "$build/tests/fuzz/can/fuzz_can_$target" \
    -max_total_time="$seconds" -timeout=10 -rss_limit_mb=2048 -print_final_stats=1 \
    "${dict[@]}" -artifact_prefix="$work/$target-" \
    "$work/$target" "$root/tests/fuzz/can/corpus/$target" || status=$?
  echo "nanoloop: $(find "$work/$target" -type f | wc -l) new $target corpus inputs in $work/$target"
done
artifacts=$(find "$work" -maxdepth 1 -type f \( -name '*crash-*' -o -name '*leak-*' -o -name '*timeout-*' -o -name '*oom-*' \) | sort)
if [ -n "$artifacts" ]; then
  echo "nanoloop: the fuzzers found problems; reproduce with $build/tests/fuzz/can/fuzz_can_<target> <file>:"
  echo "$artifacts"
fi
exit "$status"
