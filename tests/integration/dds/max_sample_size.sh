#!/bin/sh
# The loopback config's MaxSampleSize (4 MiB) is in force where it matters, on the receiving
# side: a remote writer WITHOUT the bound (a peer's own config) sends 3 MB and 5 MB samples to a
# subscriber with the project's config (ddsperf, Cyclone's own tool, two processes on loopback,
# domain 227). 3 MB is received (the largest legitimate nanoloop sample, a full Telemetry batch, is
# 1.97 MB); 5 MB is dropped by Cyclone before anything reassembles or deserializes it.
# usage: max_sample_size.sh LOOPBACK_XML WORK_DIR     exit 0 pass, 1 fail, 77 skip (no ddsperf)
set -u
config=$1
work=$2
if ! command -v ddsperf >/dev/null 2>&1; then
  echo "SKIP: ddsperf is not installed (Debian package: cyclonedds-tools)"
  exit 77
fi
rm -rf "$work"
mkdir -p "$work"
# The peer's config: the same loopback settings without the <Internal> bound.
sed '/<Internal>/,/<\/Internal>/d' "$config" >"$work/peer.xml"
grep -q MaxSampleSize "$work/peer.xml" && { echo "FAIL: could not remove the bound for the peer"; exit 1; }
failed=0
for size in 3M 5M; do
  CYCLONEDDS_URI=file://$config timeout 6 ddsperf -i 227 -D 4 sub >"$work/sub-$size.log" 2>&1 &
  sub=$!
  sleep 0.7
  CYCLONEDDS_URI=file://$work/peer.xml timeout 6 ddsperf -i 227 -D 2.5 -R 5 pub 5Hz size $size >"$work/pub-$size.log" 2>&1
  wait $sub
  received=$(grep -o 'size [0-9]* total [0-9]*' "$work/sub-$size.log" | tail -n 1 | awk '{print $4}')
  dropped=$(grep -c 'dropping oversize' "$work/sub-$size.log")
  echo "$size: received ${received:-0}, dropped as oversize $dropped"
  case $size in
    3M) [ "${received:-0}" -gt 0 ] && [ "$dropped" -eq 0 ] || { echo "FAIL: 3 MB samples must arrive"; failed=1; } ;;
    5M) [ "${received:-0}" -eq 0 ] && [ "$dropped" -gt 0 ] || { echo "FAIL: 5 MB samples must be dropped"; failed=1; } ;;
  esac
done
[ "$failed" -eq 0 ] && echo "RESULT: PASS" || { echo "RESULT: FAIL"; tail -n 5 "$work"/sub-*.log; exit 1; }
