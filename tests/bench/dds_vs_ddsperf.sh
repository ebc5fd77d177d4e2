#!/usr/bin/env bash
# nanoloopd over DDS at 50 kHz x 2 axes (simulated FSM), next to Cyclone's own ddsperf on the same
# machine in one run (issue 5, "Measured in tests/bench/"). Reported, not asserted.
#
#   tests/bench/dds_vs_ddsperf.sh [--duration S] [--setpoints N]   (or DURATION=S SETPOINTS=N)
#
# Runs, one after the other (never two measurements at once), every participant on loopback
# (CYCLONEDDS_URI=config/cyclonedds-loopback.xml) and on a domain id of its own:
#   1. nanoloopd --config config/fsm-pid-alpha.yaml --domain 225 --stats-json TMP (SIGTERM at the
#      end), `nanoloop arm`, then bench_dds --domain 225: N set-points (400) at 40/s on x, then
#      telemetry for S s (10). bench_dds prints its own tables first (set-point latency; telemetry
#      samples/s, batches/s, loss, payload MB/s estimated from the IDL's CDR layout).
#      From the daemon's stats: CPU of its DDS publisher thread (publisher_cpu_s / run_time_s,
#      % of one core, whole run; it drains the loop's ring and writes the batches and Status)
#      and of its reader thread (set-points, commands, replies).
#   2. ddsperf -i 226 -D S+1 ping 40Hz   against   ddsperf -i 226 pong
#      round trips of a 12-byte sample, 40 a second like the set-points. ddsperf prints one
#      summary per second (its 50 % / 99 % over that second's ~40 pings) and no overall one:
#      the first second (discovery: pings before pong's reader matched) is dropped; min and max
#      are exact, p50 is the median of the per-second medians, and p99 is given as bounds
#      (lo..hi: the 1 % largest round trips are at least the k-th largest per-second max and at
#      most the max).
#   3. ddsperf -i 226 -u sub   against   ddsperf -i 226 -D S+2 -u pub RHz size B
#      best-effort, R and B from step 1: the telemetry's nominal batches/s (loop rate / batch) and
#      the bytes of a batch, so ddsperf publishes the same message size at the same rate. Its
#      received rate and loss from sub's per-second lines (first and last partial seconds
#      dropped); CPU from /proc over S s from 1 s into the run (utime + stime of the "pub" thread
#      and of each process, CLK_TCK resolution), next to what
#      ddsperf prints itself ("pub:U%+S%", "recvUC:U%+S%": whole % per second, too coarse alone).
#
# Reading the output: "set-point reply" and "ddsperf ping/pong" are both client -> peer -> client
# round trips on loopback (the daemon's includes validating the set-point and pushing it into the
# loop's command ring); "there" and "back" split the set-point's at the Reply's source timestamp
# (the daemon's clock at its dds_write, same host). "write -> applying cycle" is the set-point's write to the deadline of the
# loop cycle that applied it: the one-way DDS path plus the wait for the next 20 us cycle (negative
# when that cycle ran late and found the set-point already there); "> 1 ms" counts the tail. The
# throughput rows compare the daemon's publisher thread (draining 50 000 samples/s from the ring,
# batching, serializing, writing) with ddsperf's pub thread writing ready-made samples of the same
# size at the same rate. Load averages are printed next to each step; a busy machine inflates p99,
# max and CPU.
#
# Environment: NANOLOOPD, NANOLOOP (default build/daemon/{nanoloopd,nanoloop}), BENCH_DDS (default
# build/tests/bench/bench_dds; build them with `ninja -C build nanoloopd nanoloop bench_dds`),
# CONFIG (config/fsm-pid-alpha.yaml), DURATION (10), SETPOINTS (400), SETPOINT_RATE (40),
# DOMAIN_DAEMON (225), DOMAIN_DDSPERF (226), OUT (JSON of the tables, default
# /tmp/nanoloop-dds-bench.json), KEEP=1 keeps the temp dir (logs, raw ddsperf output).
# Needs root (nanoloopd runs SCHED_FIFO), python3, ddsperf (Debian: cyclonedds-tools). Builds
# nothing, changes no system setting, and stops every process it started when it exits.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
NANOLOOPD="${NANOLOOPD:-$ROOT/build/daemon/nanoloopd}"
NANOLOOP="${NANOLOOP:-$ROOT/build/daemon/nanoloop}"
BENCH_DDS="${BENCH_DDS:-$ROOT/build/tests/bench/bench_dds}"
CONFIG="${CONFIG:-$ROOT/config/fsm-pid-alpha.yaml}"
DURATION="${DURATION:-10}"
SETPOINTS="${SETPOINTS:-400}"
SETPOINT_RATE="${SETPOINT_RATE:-40}"
DOMAIN_DAEMON="${DOMAIN_DAEMON:-225}"
DOMAIN_DDSPERF="${DOMAIN_DDSPERF:-226}"
OUT="${OUT:-/tmp/nanoloop-dds-bench.json}"
PING_RATE=40

while [[ $# -gt 0 ]]; do
  case "$1" in
    --duration) DURATION="$2"; shift 2 ;;
    --duration=*) DURATION="${1#*=}"; shift ;;
    --setpoints) SETPOINTS="$2"; shift 2 ;;
    --setpoints=*) SETPOINTS="${1#*=}"; shift ;;
    -h|--help) sed -n '2,48p' "$0"; exit 0 ;;
    *) echo "dds_vs_ddsperf: unknown argument '$1' (use --duration S, --setpoints N)" >&2; exit 2 ;;
  esac
done
[[ "$DURATION" =~ ^[0-9]+$ && "$DURATION" -ge 3 ]] || { echo "dds_vs_ddsperf: --duration must be whole seconds, >= 3" >&2; exit 2; }
[[ "$SETPOINTS" =~ ^[0-9]+$ && "$SETPOINTS" -ge 1 ]] || { echo "dds_vs_ddsperf: --setpoints must be a positive integer" >&2; exit 2; }

if ! command -v ddsperf >/dev/null 2>&1; then
  echo "SKIP: ddsperf not found (Debian: apt-get install cyclonedds-tools); nothing measured."
  exit 0
fi
[[ "$(id -u)" -eq 0 ]] || { echo "dds_vs_ddsperf: needs root (nanoloopd runs SCHED_FIFO and refuses otherwise)" >&2; exit 2; }
command -v python3 >/dev/null 2>&1 || { echo "dds_vs_ddsperf: python3 is needed to parse the results" >&2; exit 2; }
for b in "$NANOLOOPD" "$NANOLOOP" "$BENCH_DDS"; do
  [[ -x "$b" ]] || { echo "dds_vs_ddsperf: $b not found; build it: ninja -C $ROOT/build nanoloopd nanoloop bench_dds" >&2; exit 2; }
done
[[ -r "$CONFIG" ]] || { echo "dds_vs_ddsperf: cannot read $CONFIG" >&2; exit 2; }
DAEMON="$(sed -n 's/^name:[[:space:]]*\([^#[:space:]]*\).*/\1/p' "$CONFIG" | head -1)"
[[ -n "$DAEMON" ]] || { echo "dds_vs_ddsperf: $CONFIG has no top-level 'name:'" >&2; exit 2; }

export CYCLONEDDS_URI="file://$ROOT/config/cyclonedds-loopback.xml"
CLK_TCK="$(getconf CLK_TCK)"

TMP="$(mktemp -d /tmp/nanoloop-dds-bench.XXXXXX)"
PIDS=()
cleanup() {
  local pid
  for pid in "${PIDS[@]}"; do
    if kill -0 "$pid" 2>/dev/null; then kill -TERM "$pid" 2>/dev/null || true; fi
  done
  for pid in "${PIDS[@]}"; do
    for _ in $(seq 20); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    if kill -0 "$pid" 2>/dev/null; then kill -KILL "$pid" 2>/dev/null || true; fi
    wait "$pid" 2>/dev/null || true
  done
  if [[ "${KEEP:-0}" == 1 ]]; then echo "temp dir kept: $TMP"; else rm -rf "$TMP"; fi
}
trap cleanup EXIT
trap 'exit 130' INT TERM

load() { cut -d' ' -f1-3 /proc/loadavg; }
# Long children run in the background and are waited for: bash runs the INT/TERM trap (and so the
# cleanup) only between commands, and `wait` is one it can interrupt.
pause() { sleep "$1" & wait $!; }
run_bg() { "$@" & local pid=$!; PIDS+=("$pid"); wait "$pid"; }
# Other nanoloopd instances (tests, a service) share the loop's CPU and disturb every figure here.
others() { pgrep -x nanoloopd | grep -vx "${DPID:-0}" | tr '\n' ' ' || true; }
OTHERS=""
note_others() { local o; o="$(others)"; [[ -z "$o" ]] || OTHERS="$OTHERS $1:[${o% }]"; }
now() { date +%s.%N; }
# utime + stime (ticks) of a process, or of its threads called NAME: "pid|NAME".
cpu_ticks() {
  local pid="${1%%|*}" name="" t=0 f comm rest
  [[ "$1" == *"|"* ]] && name="${1#*|}"
  [[ -d "/proc/$pid/task" ]] || { echo -1; return; }
  if [[ -z "$name" ]]; then
    rest="$(sed 's/^.*) //' "/proc/$pid/stat" 2>/dev/null)" || { echo -1; return; }
    read -r -a f <<<"$rest"
    echo $((f[11] + f[12]))
    return
  fi
  for d in /proc/"$pid"/task/*; do
    comm="$(cat "$d/comm" 2>/dev/null)" || continue
    [[ "$comm" == "$name" ]] || continue
    rest="$(sed 's/^.*) //' "$d/stat" 2>/dev/null)" || continue
    read -r -a f <<<"$rest"
    t=$((t + f[11] + f[12]))
  done
  echo "$t"
}

# ---- machine ----------------------------------------------------------------------------------
MODEL="$(lscpu | sed -n 's/^Model name:[[:space:]]*//p' | head -1)"
echo "machine: ${MODEL:-?}, nproc $(nproc), kernel $(uname -r), load average $(load)"
echo "DDS:     CYCLONEDDS_URI=$CYCLONEDDS_URI; ddsperf $(command -v ddsperf) ($(dpkg-query -W -f='${Version}' cyclonedds-tools 2>/dev/null || echo '?'))"
echo

# ---- 1. nanoloopd + bench_dds -----------------------------------------------------------------
# --duration as a backstop only (SIGTERM ends it long before): no daemon outlives a killed script.
BACKSTOP=$(( SETPOINTS / SETPOINT_RATE + DURATION + 120 ))
echo "1. $NANOLOOPD --config $CONFIG --domain $DOMAIN_DAEMON --stats-json ... (daemon '$DAEMON')"
load >"$TMP/daemon.load0"
note_others "before 1"
"$NANOLOOPD" --config "$CONFIG" --domain "$DOMAIN_DAEMON" --stats-json "$TMP/nanoloopd.json" \
  --duration "$BACKSTOP" >"$TMP/nanoloopd.log" 2>&1 &
DPID=$!
PIDS+=("$DPID")
if ! "$NANOLOOP" arm all --domain "$DOMAIN_DAEMON" --daemon "$DAEMON" --timeout 10 >"$TMP/arm.log" 2>&1; then
  echo "dds_vs_ddsperf: nanoloop arm failed:" >&2
  sed 's/^/  | /' "$TMP/arm.log" "$TMP/nanoloopd.log" >&2
  exit 1
fi
echo "   armed; $BENCH_DDS --daemon $DAEMON --domain $DOMAIN_DAEMON --setpoints $SETPOINTS --rate-hz $SETPOINT_RATE --duration $DURATION"
echo
rc=0
run_bg "$BENCH_DDS" --daemon "$DAEMON" --domain "$DOMAIN_DAEMON" --setpoints "$SETPOINTS" \
  --rate-hz "$SETPOINT_RATE" --duration "$DURATION" --json "$TMP/bench.json" >"$TMP/bench.txt" 2>&1 || rc=$?
sed 's/^/   | /' "$TMP/bench.txt"
load >"$TMP/daemon.load"
note_others "after 1"
kill -TERM "$DPID"
drc=0
wait "$DPID" || drc=$?
if [[ $rc -ne 0 || ! -s "$TMP/bench.json" ]]; then
  echo "dds_vs_ddsperf: bench_dds failed; nanoloopd's log:" >&2
  sed 's/^/  | /' "$TMP/nanoloopd.log" >&2
  exit 1
fi
if [[ $drc -ne 0 || ! -s "$TMP/nanoloopd.json" ]]; then
  echo "dds_vs_ddsperf: nanoloopd exited with $drc (no stats):" >&2
  sed 's/^/  | /' "$TMP/nanoloopd.log" >&2
  exit 1
fi
# The telemetry's nominal shape: batches/s = loop rate / batch (not the measured rate, which a
# stall lowers), and the bytes of a full batch.
read -r PUB_RATE PUB_SIZE < <(python3 -c '
import json, sys
s, t = json.load(open(sys.argv[1])), json.load(open(sys.argv[2]))["telemetry"]
print(max(1, round(s["rate_hz"] / s["dds"]["telemetry_batch"])), max(12, int(t["batch_bytes"])))' \
  "$TMP/nanoloopd.json" "$TMP/bench.json")
echo

# ---- 2. ddsperf ping / pong -------------------------------------------------------------------
PING_CMD=(ddsperf -i "$DOMAIN_DDSPERF" -D $((DURATION + 1)) ping "${PING_RATE}Hz")
PONG_CMD=(ddsperf -i "$DOMAIN_DDSPERF" pong)
echo "2. ${PING_CMD[*]}   against   ${PONG_CMD[*]}"
"${PONG_CMD[@]}" >"$TMP/pong.txt" 2>&1 &
PONG=$!
PIDS+=("$PONG")
pause 1
load >"$TMP/ping.load0"
note_others "before 2"
rc=0
run_bg "${PING_CMD[@]}" >"$TMP/ping.txt" 2>&1 || rc=$?
load >"$TMP/ping.load"
kill -TERM "$PONG" 2>/dev/null || true
wait "$PONG" 2>/dev/null || true
if [[ $rc -ne 0 ]]; then
  echo "dds_vs_ddsperf: ddsperf ping exited with $rc:" >&2
  sed 's/^/  | /' "$TMP/ping.txt" "$TMP/pong.txt" >&2
  exit 1
fi

# ---- 3. ddsperf pub / sub at the telemetry's shape --------------------------------------------
PUB_CMD=(ddsperf -i "$DOMAIN_DDSPERF" -D $((DURATION + 2)) -u pub "${PUB_RATE}Hz" size "$PUB_SIZE")
SUB_CMD=(ddsperf -i "$DOMAIN_DDSPERF" -u sub)
echo "3. ${SUB_CMD[*]}   against   ${PUB_CMD[*]}"
"${SUB_CMD[@]}" >"$TMP/sub.txt" 2>&1 &
SUB=$!
PIDS+=("$SUB")
pause 1
load >"$TMP/pub.load0"
"${PUB_CMD[@]}" >"$TMP/pub.txt" 2>&1 &
PUB=$!
PIDS+=("$PUB")
# CPU over S s from 1 s into the publisher's S + 2 s: after discovery, before it winds down.
pause 1
t0="$(now)"; p0="$(cpu_ticks "$PUB")"; pt0="$(cpu_ticks "$PUB|pub")"; s0="$(cpu_ticks "$SUB")"; st0="$(cpu_ticks "$SUB|recvUC")"
pause "$DURATION"
t1="$(now)"; p1="$(cpu_ticks "$PUB")"; pt1="$(cpu_ticks "$PUB|pub")"; s1="$(cpu_ticks "$SUB")"; st1="$(cpu_ticks "$SUB|recvUC")"
rc=0
wait "$PUB" || rc=$?
load >"$TMP/pub.load"
note_others "after 3"
pause 0.5
kill -TERM "$SUB" 2>/dev/null || true
wait "$SUB" 2>/dev/null || true
if [[ $rc -ne 0 ]]; then
  echo "dds_vs_ddsperf: ddsperf pub exited with $rc:" >&2
  sed 's/^/  | /' "$TMP/pub.txt" "$TMP/sub.txt" >&2
  exit 1
fi
echo "$t0 $t1 $p0 $p1 $pt0 $pt1 $s0 $s1 $st0 $st1 $CLK_TCK" >"$TMP/pubsub.cpu"
echo "$OTHERS" >"$TMP/others"
echo

# ---- table and JSON ---------------------------------------------------------------------------
python3 - "$TMP" "$OUT" <<PY
import json, math, re, sys
tmp, out = sys.argv[1], sys.argv[2]
duration = int("$DURATION")
bench = json.load(open(f"{tmp}/bench.json"))
stats = json.load(open(f"{tmp}/nanoloopd.json"))
rd = lambda name: open(f"{tmp}/{name}").read().strip()
notes = []

# -- nanoloopd
d = stats["dds"]
run_s = stats["run_time_s"]
daemon = {
    "run_time_s": run_s, "cycles": stats["cycles"], "overruns": stats["overruns"],
    "skipped_periods": stats["skipped_periods"], "telemetry_dropped": stats["telemetry_dropped"],
    "faults": {k: v for k, v in stats.get("faults", {}).items() if v}, "realtime": stats["realtime"],
    "telemetry_messages": d["telemetry_messages"], "telemetry_samples": d["telemetry_samples"],
    "telemetry_batch": d["telemetry_batch"], "publisher_cpu_s": d["publisher_cpu_s"],
    "reader_cpu_s": d["reader_cpu_s"],
    "publisher_cpu_pct": 100.0 * d["publisher_cpu_s"] / run_s, "reader_cpu_pct": 100.0 * d["reader_cpu_s"] / run_s,
    "load_average_before": rd("daemon.load0"), "load_average_after": rd("daemon.load"),
}
if not stats["realtime"]:
    notes.append("nanoloopd ran without real-time scheduling: its figures are not comparable")
if daemon["faults"]:
    notes.append(f"nanoloopd: safety trips during the run: {daemon['faults']} (set-points after a trip are rejected)")
if stats["skipped_periods"]:
    notes.append(f"nanoloopd: {stats['skipped_periods']} periods skipped, {stats['overruns']} overruns over {run_s:.1f} s")

# -- ddsperf ping: one line per second per pong
lat_re = re.compile(r"^\[\d+\]\s+([\d.]+)\s+\S+\s+size (\d+) mean ([\d.]+)us min ([\d.]+)us 50% ([\d.]+)us "
                    r"90% ([\d.]+)us 99% ([\d.]+)us max ([\d.]+)us cnt (\d+)")
secs = []
for line in open(f"{tmp}/ping.txt"):
    m = lat_re.match(line)
    if m:
        t, size, mean, mn, p50, p90, p99, mx, cnt = m.groups()
        secs.append({"t_s": float(t), "size": int(size), "mean_us": float(mean), "min_us": float(mn),
                     "p50_us": float(p50), "p90_us": float(p90), "p99_us": float(p99), "max_us": float(mx), "cnt": int(cnt)})
used = [s for s in secs if s["t_s"] > 1.5]  # the first second is discovery
if not used:
    sys.exit("dds_vs_ddsperf: no latency lines in ddsperf ping's output (see KEEP=1 $TMP/ping.txt)")
n = sum(s["cnt"] for s in used)
k = n - max(1, math.ceil(0.99 * n)) + 1          # the p99 is the k-th largest round trip
maxes = sorted((s["max_us"] for s in used), reverse=True)
medians = sorted(s["p50_us"] for s in used)
ping = {"n": n, "seconds": len(used), "min_us": min(s["min_us"] for s in used), "max_us": maxes[0],
        "p50_us": medians[(len(medians) - 1) // 2], "p50_range_us": [medians[0], medians[-1]],
        "p99_bounds_us": [maxes[k - 1] if k <= len(maxes) else min(s["p90_us"] for s in used), maxes[0]],
        "mean_us": sum(s["mean_us"] * s["cnt"] for s in used) / n,
        "per_second": secs, "dropped_first_second": [s for s in secs if s["t_s"] <= 1.5],
        "load_average_before": rd("ping.load0"), "load_average_after": rd("ping.load"),
        "command": "${PING_CMD[*]}", "against": "${PONG_CMD[*]}"}

# -- ddsperf pub/sub
sub_re = re.compile(r"^\[\d+\]\s+([\d.]+)\s+size (\d+) total (\d+) lost (\d+) delta (\d+) lost (\d+) rate ([\d.]+) kS/s ([\d.]+) Mb/s")
sl = []
for line in open(f"{tmp}/sub.txt"):
    m = sub_re.match(line)
    if m:
        t, size, total, lost, delta, dlost, ks, mbit = m.groups()
        sl.append({"t_s": float(t), "size": int(size), "total": int(total), "lost": int(lost), "delta": int(delta),
                   "delta_lost": int(dlost), "kS_s": float(ks), "Mb_s": float(mbit)})
busy = [s for s in sl if s["delta"] > 0]
steady = busy[1:-1] if len(busy) > 2 else busy
if not steady:
    sys.exit("dds_vs_ddsperf: no rate lines in ddsperf sub's output (see KEEP=1 $TMP/sub.txt)")
own_cpu = lambda f, thread: [int(a) + int(b) for a, b in re.findall(rf"\b{thread}:(\d+)%\+(\d+)%", open(f).read())]
t0, t1, p0, p1, pt0, pt1, s0, s1, st0, st1, tck = (float(x) for x in rd("pubsub.cpu").split())
pct = lambda a, b: 100.0 * (b - a) / tck / (t1 - t0) if a >= 0 and b >= 0 else None
pub_own = own_cpu(f"{tmp}/pub.txt", "pub")
sub_own = own_cpu(f"{tmp}/sub.txt", "recvUC")
pubsub = {
    "size": steady[0]["size"], "rate_hz": int("$PUB_RATE"),
    "received_per_s": sum(s["delta"] for s in steady) / len(steady),
    "mbit_s": sum(s["Mb_s"] for s in steady) / len(steady),
    "received": sl[-1]["total"] if sl else 0, "lost": sl[-1]["lost"] if sl else 0,
    "cpu_window_s": t1 - t0,
    "pub_thread_cpu_pct": pct(pt0, pt1), "pub_process_cpu_pct": pct(p0, p1),
    "sub_recv_thread_cpu_pct": pct(st0, st1), "sub_process_cpu_pct": pct(s0, s1),
    "pub_thread_cpu_pct_own": sum(pub_own) / len(pub_own) if pub_own else None,
    "sub_recv_thread_cpu_pct_own": sum(sub_own) / len(sub_own) if sub_own else None,
    "per_second": sl, "load_average_before": rd("pub.load0"), "load_average_after": rd("pub.load"),
    "command": "${PUB_CMD[*]}", "against": "${SUB_CMD[*]}",
}
pubsub["payload_mb_s"] = pubsub["received_per_s"] * pubsub["size"] / 1e6

# -- print
sp, tel = bench["setpoint"], bench["telemetry"]
f1 = lambda v: "-" if v is None else f"{v:.1f}"
print(f"latency, us (nearest rank; ddsperf: see the notes)      n      min      p50          p99      max  > 1 ms   load average")
rows = [
    ("set-point write -> applying cycle (bench_dds)", sp["applied"], f1(sp["applied"]["p99_us"]), daemon["load_average_before"]),
    ("set-point write -> Reply, round trip (bench_dds)", sp["reply_round_trip"], f1(sp["reply_round_trip"]["p99_us"]), daemon["load_average_before"]),
    ("  there: write -> daemon writes the Reply", sp["reply_written"], f1(sp["reply_written"]["p99_us"]), ""),
    ("  back: daemon writes the Reply -> received", sp["reply_way_back"], f1(sp["reply_way_back"]["p99_us"]), ""),
    ("ddsperf ping -> pong -> ping, 12 B, 40/s", ping, f"{ping['p99_bounds_us'][0]:.1f}..{ping['p99_bounds_us'][1]:.1f}", ping["load_average_before"]),
]
for name, s, p99, la in rows:
    over = s.get("over_1ms")
    print(f"  {name:<50} {s['n']:>5} {f1(s['min_us']):>8} {f1(s['p50_us']):>8} {p99:>12} {f1(s['max_us']):>8} "
          f"{'-' if over is None else over:>7}   {la}")
print(f"  (set-points: {sp['count']} sent, {sp['not_observed']} not observed in telemetry, {sp['rejected']} rejected, "
      f"{sp['no_reply']} without reply; there/back split at the Reply's source timestamp; ddsperf: "
      f"{ping['seconds']} one-second summaries after the first)")
print()
print(f"throughput, best-effort            msgs/s  samples/s  B/msg   MB/s   lost   CPU % of one core (thread; process)   load average")
print(f"  {'nanoloopd telemetry (bench_dds)':<32} {tel['batches_per_s']:>7.1f} {tel['samples_per_s']:>10.0f} {tel['batch_bytes']:>6} "
      f"{tel['payload_mb_s']:>6.2f} {tel['lost']:>6}   publisher {daemon['publisher_cpu_pct']:.1f}, reader {daemon['reader_cpu_pct']:.2f}"
      f"{'':>5}{daemon['load_average_before']}")
pc = pubsub
fmt_pct = lambda v: "?" if v is None else f"{v:.1f}"
print(f"  {'ddsperf pub -> sub':<32} {pc['received_per_s']:>7.1f} {'-':>10} {pc['size']:>6} {pc['payload_mb_s']:>6.2f} {pc['lost']:>6}   "
      f"pub {fmt_pct(pc['pub_thread_cpu_pct'])} ({fmt_pct(pc['pub_process_cpu_pct'])}), "
      f"sub recvUC {fmt_pct(pc['sub_recv_thread_cpu_pct'])} ({fmt_pct(pc['sub_process_cpu_pct'])})   {pc['load_average_before']}")
print(f"  (nanoloopd: CPU = thread CPU time / run time over its {run_s:.1f} s run, telemetry samples of "
      f"{tel['bytes_per_sample']:.0f} B ({tel['data_representation']}, CDR estimate), {tel['daemon_dropped']} dropped in its ring, "
      f"batch {daemon['telemetry_batch']}; lost: samples (seq gaps) for nanoloopd, messages for ddsperf; ddsperf: /proc utime+stime over {pc['cpu_window_s']:.1f} s, "
      f"its own per-second report pub {fmt_pct(pc['pub_thread_cpu_pct_own'])} %, recvUC {fmt_pct(pc['sub_recv_thread_cpu_pct_own'])} %; "
      f"{pc['mbit_s']:.2f} Mb/s as sub counts it)")
print()
notes.append(f"ddsperf latency: per-second summaries only; p50 is the median of {ping['seconds']} per-second medians "
             f"(range {ping['p50_range_us'][0]:.1f}..{ping['p50_range_us'][1]:.1f} us), p99 lies in the printed bounds "
             f"(k-th largest per-second max .. max, k = {k} of {n}); the first second (discovery) is dropped")
notes.append("CPU figures are not from the same window: nanoloopd's over its whole run (set-points and telemetry phases "
             "included; its publisher does the same work throughout), ddsperf's over the middle of the pub run")
if sp.get("applied_in_late_cycle"):
    notes.append(f"{sp['applied_in_late_cycle']} set-point(s) were applied by a cycle due before the write (negative "
                 "latency): that cycle ran late (an overrun) and found the set-point in the ring")
if rd("others"):
    notes.append(f"other nanoloopd processes were running (pids by step):{rd('others')}: they share the loop's CPU, "
                 "the figures are disturbed")
if tel["lost"] or pc["lost"]:
    notes.append(f"loss: telemetry {tel['lost']} samples in {tel['gaps']} gaps; ddsperf sub {pc['lost']} samples")
print("notes:")
for x in notes:
    print("  - " + x)

doc = {"machine": {"model": """$MODEL""", "nproc": int("$(nproc)"), "kernel": "$(uname -r)"},
       "cyclonedds_uri": "$CYCLONEDDS_URI", "duration_s": duration,
       "nanoloopd": {"binary": "$NANOLOOPD", "config": "$CONFIG", "domain": int("$DOMAIN_DAEMON"), **daemon},
       "bench_dds": bench, "ddsperf_ping": ping, "ddsperf_pubsub": pubsub, "notes": notes}
with open(out, "w") as f:
    json.dump(doc, f, indent=2)
    f.write("\n")
print(f"JSON: {out}")
PY
