#!/usr/bin/env bash
# Wake-up latency of nanoloopd at 50 kHz on the simulated FSM, next to cyclictest at the same
# interval, priority and CPU, on the same machine in one run (issue 4, "Measured, in tests/bench/").
# Reported, not asserted.
#
#   tests/bench/latency_vs_cyclictest.sh [--duration S]        (default 10 s; or DURATION=S)
#
# Runs, one after the other (never two at once: they would share CPU 1):
#   1. nanoloopd, config/fsm-pid-alpha.yaml copied to a temp file with loop.realtime.wait: sleep
#   2. the same with wait: hybrid (the config's spin-us kept: 12 us)
#      both: nanoloopd --config TMP --run "arm all" --duration S --stats-json TMP.json
#   3. cyclictest -m -p 80 -i 20 -a 1 -l LOOPS -q -h 400
#      (interval = 1e6 / rate-hz us, priority and CPU from the config's loop.realtime; LOOPS =
#      rate-hz * S, the number of periods in S seconds; nanoloopd's own "loops" are the wake-ups
#      it measured, fewer when periods were skipped: its stats "cycles" counts those too)
# and prints one table: wake latency min / p50 / p99 / p99.9 / max in us, nanoloopd's overruns
# and skipped periods, and the ratios nanoloopd p99 / cyclictest p99 and max / max.
#
# max-consecutive-overruns is raised to 1000000 (the config's largest allowed value; 20 s of
# missed periods at 50 kHz) in the temp copies. The shipped 500 (10 ms) trips the safe state on a
# single RT-throttling freeze (~50 ms = 2500 missed periods, counted as consecutive overruns), and a
# tripped run would stop measuring the loop the way it runs undisturbed. The trips that would have
# happened are still visible: overruns, skipped periods and the max latency / period.
#
# Percentiles are nearest-rank for both. nanoloopd's come from its histogram (bins of 128 ns at
# 20 us, reported as the bin's top, so never low by more than that). cyclictest's are computed here
# from its -h histogram: 1 us buckets of truncated latency (a "21" is 21.0..21.99 us) plus an
# overflow count of loops >= 400 us; the loops are the buckets plus the overflows, and a
# percentile that lands in the overflow is printed as ">= 400". Its min and max are its own
# "# Min/Max Latencies" lines (exact to the us, overflows included).
#
# Environment: NANOLOOPD (default build/daemon/nanoloopd; build it with
# `ninja -C build nanoloopd`), CONFIG (default config/fsm-pid-alpha.yaml), DURATION (10),
# OUT (JSON of the table, default /tmp/nanoloop-latency.json), KEEP=1 keeps the temp dir.
# Needs root (SCHED_FIFO, mlockall), python3. Changes no system setting.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
NANOLOOPD="${NANOLOOPD:-$ROOT/build/daemon/nanoloopd}"
CONFIG="${CONFIG:-$ROOT/config/fsm-pid-alpha.yaml}"
DURATION="${DURATION:-10}"
OUT="${OUT:-/tmp/nanoloop-latency.json}"
HIST_US=400
MAX_CONSEC=1000000

while [[ $# -gt 0 ]]; do
  case "$1" in
    --duration) DURATION="$2"; shift 2 ;;
    --duration=*) DURATION="${1#*=}"; shift ;;
    -h|--help) sed -n '2,34p' "$0"; exit 0 ;;
    *) echo "latency_vs_cyclictest: unknown argument '$1' (use --duration S)" >&2; exit 2 ;;
  esac
done
[[ "$DURATION" =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "latency_vs_cyclictest: --duration must be a number of seconds" >&2; exit 2; }

if ! command -v cyclictest >/dev/null 2>&1; then
  echo "SKIP: cyclictest not found (Debian: apt-get install rt-tests); nothing measured."
  exit 0
fi
command -v python3 >/dev/null 2>&1 || { echo "latency_vs_cyclictest: python3 is needed to parse the results" >&2; exit 2; }
[[ -x "$NANOLOOPD" ]] || { echo "latency_vs_cyclictest: $NANOLOOPD not found; build it: ninja -C $ROOT/build nanoloopd" >&2; exit 2; }
[[ -r "$CONFIG" ]] || { echo "latency_vs_cyclictest: cannot read $CONFIG" >&2; exit 2; }

TMP="$(mktemp -d /tmp/nanoloop-latency.XXXXXX)"
if [[ "${KEEP:-0}" != 1 ]]; then trap 'rm -rf "$TMP"' EXIT; fi

# ---- machine ----------------------------------------------------------------------------------
MODEL="$(lscpu | sed -n 's/^Model name:[[:space:]]*//p' | head -1)"
NPROC="$(nproc)"
KREL="$(uname -r)"
KVER="$(uname -v)"
if [[ "$KVER" == *PREEMPT_RT* || "$KVER" == *"PREEMPT RT"* ]]; then PREEMPT_RT=yes; else PREEMPT_RT=no; fi
RT_RUNTIME="$(cat /proc/sys/kernel/sched_rt_runtime_us 2>/dev/null || echo '?')"
RT_PERIOD="$(cat /proc/sys/kernel/sched_rt_period_us 2>/dev/null || echo '?')"
CLOCKSRC="$(cat /sys/devices/system/clocksource/clocksource0/current_clocksource 2>/dev/null || echo '?')"
echo "machine: ${MODEL:-?}, nproc ${NPROC}, kernel ${KREL}, PREEMPT_RT: ${PREEMPT_RT} (uname -v: ${KVER})"
echo "         RT throttling ${RT_RUNTIME}/${RT_PERIOD} us, clocksource ${CLOCKSRC}, load average $(cut -d' ' -f1-3 /proc/loadavg)"

# ---- the two configs --------------------------------------------------------------------------
# Text edit of the copy (comments kept): loop.realtime.wait and max-consecutive-overruns.
read -r RATE PRIO CPU SPIN < <(python3 - "$CONFIG" "$TMP" "$MAX_CONSEC" <<'PY'
import re, sys
src, tmp, max_consec = sys.argv[1], sys.argv[2], sys.argv[3]
text = open(src).read()
lines = text.split("\n")
# Find loop: -> realtime: block and its indentation.
def block(lines, start, indent):
    """Index range of lines more indented than `indent` after `start`."""
    end = start + 1
    while end < len(lines) and (not lines[end].strip() or lines[end].lstrip().startswith("#")
                                or len(lines[end]) - len(lines[end].lstrip()) > indent):
        end += 1
    return start + 1, end
loop = next((i for i, l in enumerate(lines) if re.match(r"^loop:\s*(#.*)?$", l)), None)
if loop is None:
    sys.exit(f"{src}: no top-level 'loop:'")
lb, le = block(lines, loop, 0)
rate = next((float(m.group(1)) for l in lines[lb:le] if (m := re.match(r"^\s+rate-hz:\s*([0-9.eE+-]+)", l))), None)
rt = next((i for i in range(lb, le) if re.match(r"^\s+realtime:\s*(#.*)?$", lines[i])), None)
if rate is None or rt is None:
    sys.exit(f"{src}: loop.rate-hz or loop.realtime missing")
rt_indent = len(lines[rt]) - len(lines[rt].lstrip())
rb, re_ = block(lines, rt, rt_indent)
key_indent = " " * (rt_indent + 2)
def get(key, default):
    for l in lines[rb:re_]:
        m = re.match(rf"^\s+{key}:\s*([^#\s]+)", l)
        if m:
            return m.group(1)
    return default
prio, cpu, spin = get("priority", "80"), get("cpu", "-1"), get("spin-us", "20")
def with_keys(values):
    out = lines[:rb]
    seen = set()
    for l in lines[rb:re_]:
        m = re.match(r"^(\s+)([a-z-]+):", l)
        if m and m.group(2) in values and len(m.group(1)) == rt_indent + 2:
            out.append(f"{m.group(1)}{m.group(2)}: {values[m.group(2)]}  # set by latency_vs_cyclictest.sh")
            seen.add(m.group(2))
        else:
            out.append(l)
    for k, v in values.items():
        if k not in seen:
            out.append(f"{key_indent}{k}: {v}  # set by latency_vs_cyclictest.sh")
    return "\n".join(out + lines[re_:])
for mode in ("sleep", "hybrid"):
    open(f"{tmp}/{mode}.yaml", "w").write(with_keys({"wait": mode, "max-consecutive-overruns": max_consec}))
print(rate, prio, cpu, spin)
PY
)
[[ -n "${RATE:-}" && -s "$TMP/sleep.yaml" ]] || { echo "latency_vs_cyclictest: cannot make the temp configs from $CONFIG" >&2; exit 2; }
INTERVAL_US="$(python3 -c "r=$RATE; i=1e6/r; print(int(round(i)) if abs(i-round(i))<1e-9 else '')")"
[[ -n "$INTERVAL_US" ]] || { echo "latency_vs_cyclictest: rate-hz $RATE has no whole-us period for cyclictest -i" >&2; exit 2; }
[[ "$CPU" -ge 0 ]] || { echo "latency_vs_cyclictest: $CONFIG pins no CPU (loop.realtime.cpu); cyclictest -a needs one" >&2; exit 2; }
LOOPS="$(python3 -c "print(int(round($RATE*$DURATION)))")"
CT_CMD=(cyclictest -m -p "$PRIO" -i "$INTERVAL_US" -a "$CPU" -l "$LOOPS" -q -h "$HIST_US")

echo "config:  $CONFIG at $RATE Hz, SCHED_FIFO $PRIO on CPU $CPU, hybrid spin-us $SPIN;"
echo "         temp copies with wait: sleep / hybrid and max-consecutive-overruns: $MAX_CONSEC (so a throttling"
echo "         freeze does not trip the safe state and end the measurement; the shipped value is in $CONFIG)"
echo "runs:    $NANOLOOPD --config {sleep,hybrid}.yaml --run \"arm all\" --duration $DURATION --stats-json ..."
echo "         ${CT_CMD[*]}"
echo

# ---- runs -------------------------------------------------------------------------------------
run_nanoloopd() {
  local mode="$1"
  echo "running nanoloopd, wait: $mode, ${DURATION} s ..."
  local rc=0 t0
  cut -d' ' -f1 /proc/loadavg >"$TMP/$mode.load0"
  t0="$(date +%s.%N)"
  "$NANOLOOPD" --config "$TMP/$mode.yaml" --run "arm all" --duration "$DURATION" \
    --stats-json "$TMP/$mode.json" >"$TMP/$mode.log" 2>&1 || rc=$?
  python3 -c "import sys; print(float(sys.argv[2]) - float(sys.argv[1]))" "$t0" "$(date +%s.%N)" >"$TMP/$mode.time"
  cut -d' ' -f1-3 /proc/loadavg >"$TMP/$mode.load"
  if [[ $rc -ne 0 || ! -s "$TMP/$mode.json" ]]; then
    echo "latency_vs_cyclictest: nanoloopd ($mode) failed with exit code $rc:" >&2
    sed 's/^/  | /' "$TMP/$mode.log" >&2
    exit 1
  fi
}
run_nanoloopd sleep
sleep 1
run_nanoloopd hybrid
sleep 1
echo "running ${CT_CMD[*]} ..."
rc=0
cut -d' ' -f1 /proc/loadavg >"$TMP/cyclictest.load0"
t0="$(date +%s.%N)"
"${CT_CMD[@]}" >"$TMP/cyclictest.txt" 2>"$TMP/cyclictest.err" || rc=$?
python3 -c "import sys; print(float(sys.argv[2]) - float(sys.argv[1]))" "$t0" "$(date +%s.%N)" >"$TMP/cyclictest.time"
cut -d' ' -f1-3 /proc/loadavg >"$TMP/cyclictest.load"
if [[ $rc -ne 0 ]] || ! grep -q '^# Total:' "$TMP/cyclictest.txt"; then
  echo "latency_vs_cyclictest: cyclictest failed with exit code $rc:" >&2
  sed 's/^/  | /' "$TMP/cyclictest.err" "$TMP/cyclictest.txt" >&2
  exit 1
fi
echo

# ---- table and JSON ---------------------------------------------------------------------------
python3 - "$TMP" "$OUT" <<PY
import json, math, re, sys
tmp, out = sys.argv[1], sys.argv[2]
HIST = $HIST_US
machine = {"model": """$MODEL""", "nproc": int("$NPROC"), "kernel": "$KREL", "uname_v": """$KVER""",
           "preempt_rt": "$PREEMPT_RT" == "yes", "sched_rt_runtime_us": "$RT_RUNTIME",
           "sched_rt_period_us": "$RT_PERIOD", "clocksource": "$CLOCKSRC"}
rate, duration, loops = float("$RATE"), float("$DURATION"), int("$LOOPS")
period_us = 1e6 / rate

rows = {}
notes = []
for mode in ("sleep", "hybrid"):
    s = json.load(open(f"{tmp}/{mode}.json"))
    w = s["wake_latency_ns"]
    us = lambda k: w[k] / 1e3
    faults = {k: v for k, v in s.get("faults", {}).items() if v}
    rows[f"nanoloopd {mode}"] = {
        # loops: wake-ups measured (the histogram's count). The stats' "cycles" is the timeline
        # index (heartbeat), which also counts the skipped periods: cycles = loops + skipped.
        "tool": "nanoloopd", "wait": s.get("wait", mode), "loops": w["count"], "cycles_key": s["cycles"],
        "wall_s": float(open(f"{tmp}/{mode}.time").read()),
        "min_us": us("min"), "p50_us": us("p50"), "p99_us": us("p99"), "p999_us": us("p999"),
        "max_us": us("max"), "mean_us": w["mean"] / 1e3, "at_least_us": {},
        "overruns": s["overruns"], "skipped_periods": s["skipped_periods"],
        "exec_p99_us": s["exec_time_ns"]["p99"] / 1e3, "exec_max_us": s["exec_time_ns"]["max"] / 1e3,
        "period_max_us": s["period_ns"]["max"] / 1e3,
        "realtime": s["realtime"], "faults": faults, "stop_reason": s.get("stop_reason"),
        "rt_allocations": s.get("rt_thread", {}).get("allocations"),
        "load_average_before_1min": float(open(f"{tmp}/{mode}.load0").read()),
        "load_average_after": open(f"{tmp}/{mode}.load").read().strip(),
    }
    r = rows[f"nanoloopd {mode}"]
    if not s["realtime"]:
        notes.append(f"nanoloopd {mode}: NOT real-time (SCHED_FIFO/mlockall refused): its figures are not comparable")
    if faults:
        notes.append(f"nanoloopd {mode}: trips during the run: {faults}")
    lost_s = s["skipped_periods"] * period_us / 1e6
    if s["skipped_periods"]:
        periods = w["count"] + s["skipped_periods"]
        notes.append(f"nanoloopd {mode}: {s['skipped_periods']} of {periods} periods skipped ({lost_s*1e3:.1f} ms without a "
                     f"cycle, {100*s['skipped_periods']/periods:.2f} %); longest period {r['period_max_us']/1e3:.2f} ms")
    if r["max_us"] >= 10000:
        notes.append(f"nanoloopd {mode}: max wake latency {r['max_us']/1e3:.1f} ms: a freeze of the thread, not a late timer "
                     f"(RT throttling stops a FIFO thread over {machine['sched_rt_runtime_us']} us of RT time per "
                     f"{machine['sched_rt_period_us']} us; a spinning wait gets there)" if mode == "hybrid" else
                     f"nanoloopd {mode}: max wake latency {r['max_us']/1e3:.1f} ms: a freeze of the thread (hypervisor or throttling)")

# cyclictest -h: "NNNNNN CCCCCC" per-us buckets (one thread: one count column), then summary lines.
buckets = [0] * HIST
ct = {}
overflow_at = []
for line in open(f"{tmp}/cyclictest.txt"):
    m = re.match(r"^# Thread \d+:\s*([\d\s]*)$", line)
    if m:
        overflow_at += [int(x) for x in m.group(1).split()]
        continue
    m = re.match(r"^(\d+)\s+(\d+)\s*$", line)
    if m:
        buckets[int(m.group(1))] += int(m.group(2))
        continue
    m = re.match(r"^# (Total|Min Latencies|Avg Latencies|Max Latencies|Histogram Overflows):\s*(\d+)", line)
    if m:
        ct[m.group(1)] = int(m.group(2))
binned = sum(buckets)
overflows = ct.get("Histogram Overflows", 0)
n = binned + overflows
if ct.get("Total", binned) != binned:
    notes.append(f"cyclictest: '# Total: {ct['Total']}' differs from the bucket sum {binned}")
if n != loops:
    notes.append(f"cyclictest: {n} loops in the histogram (+ overflows), {loops} asked for")
def ct_percentile(p):
    """Nearest rank: smallest bucket b with count(<= b) >= ceil(p/100 n); None if in the overflow."""
    rank = max(1, math.ceil(p / 100.0 * n))
    c = 0
    for b, k in enumerate(buckets):
        c += k
        if c >= rank:
            return b
    return None
cyc = {"tool": "cyclictest", "loops": n, "min_us": ct.get("Min Latencies"), "max_us": ct.get("Max Latencies"),
       "mean_us": ct.get("Avg Latencies"), "histogram_overflows": overflows, "histogram_limit_us": HIST,
       "at_least_us": {}, "wall_s": float(open(f"{tmp}/cyclictest.time").read()),
       "load_average_before_1min": float(open(f"{tmp}/cyclictest.load0").read()), "load_average_after": open(f"{tmp}/cyclictest.load").read().strip()}
for key, p in (("p50_us", 50), ("p99_us", 99), ("p999_us", 99.9)):
    v = ct_percentile(p)
    cyc[key] = v
    if v is None:
        cyc["at_least_us"][key] = HIST
if overflows:
    where = ""
    if overflow_at and n:
        tenths = [0] * 10
        for k in overflow_at:
            tenths[min(9, k * 10 // n)] += 1
        where = "; by tenth of the run: " + " ".join(str(t) for t in tenths)
    notes.append(f"cyclictest: {overflows} loop(s) at or over {HIST} us (histogram overflow){where}; max {cyc['max_us']} us")
# cyclictest skips missed periods as overrun-policy skip does, but does not count them: estimate.
ct_periods = cyc["wall_s"] * rate
if ct_periods > 1.02 * n:
    notes.append(f"cyclictest: {n} loops took {cyc['wall_s']:.1f} s = ~{ct_periods:.0f} periods: ~{ct_periods - n:.0f} "
                 f"(~{100 * (ct_periods - n) / ct_periods:.0f} %) passed without a loop (it skips missed periods, uncounted)")
cyc["overflow_at_loop"] = overflow_at
rows["cyclictest"] = cyc

def ratio(a, b, b_at_least):
    """a / b, or an upper bound when b is only known to be >= b_at_least."""
    if b_at_least is not None:
        return {"value": a / b_at_least, "bound": "<="}
    if not b:
        return {"value": None, "bound": None}
    return {"value": a / b, "bound": "="}
for name in ("nanoloopd sleep", "nanoloopd hybrid"):
    r = rows[name]
    r["ratio_p99"] = ratio(r["p99_us"], cyc["p99_us"], cyc["at_least_us"].get("p99_us"))
    r["ratio_max"] = ratio(r["max_us"], cyc["max_us"], None)

# ---- print ----
def fmt_us(row, key):
    if key in row["at_least_us"]:
        return f">= {row['at_least_us'][key]}"
    v = row[key]
    if v is None:
        return "?"
    return f"{v:.0f}" if row["tool"] == "cyclictest" else f"{v:.1f}"
def fmt_ratio(r):
    if r is None or r["value"] is None:
        return "-"
    return ("<= " if r["bound"] == "<=" else "") + f"{r['value']:.2f}"
hdr = ["", "wall s", "loops", "min", "p50", "p99", "p99.9", "max", "overruns", "skipped", "p99/ct", "max/ct"]
table = [hdr]
for name, r in rows.items():
    table.append([name, f"{r['wall_s']:.1f}", str(r["loops"]), fmt_us(r, "min_us"), fmt_us(r, "p50_us"), fmt_us(r, "p99_us"),
                  fmt_us(r, "p999_us"), fmt_us(r, "max_us"),
                  str(r.get("overruns", "-")), str(r.get("skipped_periods", "-")),
                  fmt_ratio(r.get("ratio_p99")), fmt_ratio(r.get("ratio_max"))])
widths = [max(len(row[i]) for row in table) for i in range(len(hdr))]
print(f"wake-up latency at {rate:g} Hz (interval {period_us:g} us), us; {duration:g} s / {loops} loops each")
for i, row in enumerate(table):
    print("  ".join(c.ljust(widths[j]) if j == 0 else c.rjust(widths[j]) for j, c in enumerate(row)))
    if i == 0:
        print("  ".join("-" * w for w in widths))
print("(loops: wake-ups measured; overruns: the loop came back to wait after the next deadline had passed;")
print(" skipped: periods left without a cycle (overrun-policy skip); p99/ct, max/ct: nanoloopd's figure over")
print(" cyclictest's; cyclictest in whole us, truncated; wall s: the whole run, nanoloopd's start-up included)")
for name in ("nanoloopd sleep", "nanoloopd hybrid"):
    r = rows[name]
    print(f"{name}: exec time p99 {r['exec_p99_us']:.2f} us, max {r['exec_max_us']:.2f} us; longest period "
          f"{r['period_max_us']:.1f} us; RT-thread allocations {r['rt_allocations']}; load average {r['load_average_before_1min']} before, {r['load_average_after']} after")
print(f"cyclictest: mean {cyc['mean_us']} us; load average {cyc['load_average_before_1min']} before, {cyc['load_average_after']} after")
print("(the runs are sequential: other work on the machine can differ between them; compare the load averages)")
if notes:
    print("notes:")
    for x in notes:
        print("  - " + x)

doc = {"machine": machine, "rate_hz": rate, "interval_us": period_us, "duration_s": duration, "loops": loops,
       "nanoloopd": {"binary": "$NANOLOOPD", "config": "$CONFIG", "spin_us": float("$SPIN"),
                     "run": "arm all", "max_consecutive_overruns": $MAX_CONSEC},
       "cyclictest_command": "${CT_CMD[*]}",
       "percentiles": "nearest rank; nanoloopd: top of a 128 ns bin; cyclictest: 1 us bucket, truncated; "
                      "null with at_least_us: in cyclictest's histogram overflow",
       "rows": rows, "notes": notes}
with open(out, "w") as f:
    json.dump(doc, f, indent=2)
    f.write("\n")
print(f"JSON: {out}")
PY
