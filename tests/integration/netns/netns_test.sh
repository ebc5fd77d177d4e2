#!/bin/bash
# Daemon and clients on different hosts: three network namespaces (daemon, operator, observer)
# joined through a fourth that holds a bridge (veth pairs, addresses 10.213.77.0/24 that exist
# only inside them, all removed at the end), Cyclone on unicast peers (no multicast), DDS
# Security on (a lab CA made here by `nanoloop security`). Domain 187.
#
# While the daemon's link is down for 2 s during a move:
#   - the loop keeps its period: no trip, its cycles advance through the outage, and across the
#     gap in the observer's recording loop time advances by exactly (seq difference) x period
#     (no cycle lost); the rate against the wall clock is reported (tests assert no wall-clock
#     time: a loaded VM's scheduling is not the network's doing);
#   - the observer's `status --watch` shows the daemon LOST and then alive again;
#   - the telemetry gap is counted exactly: the lost count `record` reports equals the seq
#     numbers missing from its CSV, and the gap spans the outage;
#   - a command sent during the outage (set-limits, from a session that was connected before)
#     is applied once or refused, never twice: accepted, its request id shows exactly once in
#     the daemon's log of accepted changes; refused, never, and the operator gets the reason.
# What a pulled cable does to the daemon (seen here, a veth without carrier): its DDS sockets'
# queues fill, the publisher thread blocks in the kernel for the outage, the telemetry ring
# drops (counted, exactly the gap) while the RT loop runs on; reported, not asserted.
#
# usage: netns_test.sh NANOLOOPD NANOLOOP OUTAGE_CLIENT CONFIG_DIR WORK_DIR
#   OUTAGE_CLIENT: outage_client.cpp, the operator whose session lives across the outage
# exit: 0 pass, 1 fail, 77 skip (not root, or namespaces/veth/bridge not permitted here)
set -u
nanoloopd=$1
nanoloop=$2
outage_client=$3
config_dir=$4
work=$5
domain=187
rate=50000

if [ "$(id -u)" -ne 0 ]; then
  echo "SKIP: network namespaces need root (run the suite as root)"
  exit 77
fi
if ! command -v ip >/dev/null 2>&1; then
  echo "SKIP: the ip tool is not installed (Debian package: iproute2)"
  exit 77
fi

tag=nl$$
ns_d=${tag}d ns_op=${tag}o ns_ob=${tag}b ns_sw=${tag}s
pids=()
# Every process inside the namespaces (the daemon, clients), then the namespaces themselves.
cleanup() {
  local n left
  for n in $ns_d $ns_op $ns_ob $ns_sw; do ip netns pids "$n" 2>/dev/null | xargs -r kill 2>/dev/null; done
  for _ in $(seq 1 30); do
    left=$(for n in $ns_d $ns_op $ns_ob $ns_sw; do ip netns pids "$n" 2>/dev/null; done)
    [ -z "$left" ] && break
    sleep 0.1
  done
  [ -n "$left" ] && echo "cleanup: SIGKILL to $left" && echo "$left" | xargs -r kill -9 2>/dev/null
  for p in "${pids[@]}"; do kill -9 "$p" 2>/dev/null; done
  for n in $ns_d $ns_op $ns_ob $ns_sw; do ip netns del "$n" 2>/dev/null; done
}
trap cleanup EXIT

if ! ip netns add "$ns_sw" 2>"$work.err"; then
  echo "SKIP: cannot create a network namespace here: $(cat "$work.err")"
  exit 77
fi
rm -rf "$work"
mkdir -p "$work"
if ! ip -n "$ns_sw" link add br0 type bridge 2>"$work/err"; then
  echo "SKIP: cannot create a bridge in a namespace: $(cat "$work/err")"
  exit 77
fi
ip -n "$ns_sw" link set br0 up
declare -A addr=([d]=10.213.77.1 [o]=10.213.77.2 [b]=10.213.77.3)
for r in d o b; do
  ns=${tag}$r
  ip netns add "$ns"
  ip -n "$ns" link set lo up
  # One veth per host: "eth0" inside its namespace, "$ns-sw" on the bridge.
  if ! ip link add "${tag}$r" type veth peer name "${tag}${r}s" 2>"$work/err"; then
    echo "SKIP: cannot create veth pairs here: $(cat "$work/err")"
    exit 77
  fi
  ip link set "${tag}$r" netns "$ns" name eth0
  ip link set "${tag}${r}s" netns "$ns_sw"
  ip -n "$ns_sw" link set "${tag}${r}s" master br0 up
  ip -n "$ns" addr add "${addr[$r]}/24" dev eth0
  ip -n "$ns" link set eth0 up
  # The Cyclone config of this host: its interface, no multicast, the other two as peers.
  {
    echo '<CycloneDDS xmlns="https://cdds.io/config"><Domain Id="any">'
    echo '<General><Interfaces><NetworkInterface name="eth0"/></Interfaces><AllowMulticast>false</AllowMulticast></General>'
    echo '<Discovery><ParticipantIndex>auto</ParticipantIndex><Peers>'
    for p in d o b; do [ "$p" = "$r" ] || echo "<Peer Address=\"${addr[$p]}\"/>"; done
    echo '</Peers></Discovery><Internal><MaxSampleSize>4MiB</MaxSampleSize></Internal></Domain></CycloneDDS>'
  } >"$work/cyclone-$r.xml"
done
echo "namespaces: daemon ${addr[d]} ($ns_d), operator ${addr[o]} ($ns_op), observer ${addr[b]} ($ns_ob)"

# The lab: a CA, the daemon's, an operator's and an observer's identity.
"$nanoloop" security init "$work/lab" >/dev/null || { echo "FAIL: security init"; exit 1; }
for who in "netns-daemon --role daemon" "alice --role operator" "bob --role observer"; do
  # shellcheck disable=SC2086
  "$nanoloop" security add $who --dir "$work/lab" >/dev/null || { echo "FAIL: security add $who"; exit 1; }
done
name=netns-fsm
sed -e "s/^name: .*/name: $name/" "$config_dir/fsm-pid-alpha.yaml" >"$work/daemon.yaml"
grep -q "^name: $name" "$work/daemon.yaml" || { echo "FAIL: could not rename the config"; exit 1; }
printf '\ndds:\n  security:\n    dir: %s\n' "$work/lab/identities/netns-daemon" >>"$work/daemon.yaml"

on() {  # on ROLE CMD...: run in that host's namespace with its network config
  local r=$1
  shift
  ip netns exec "${tag}$r" env CYCLONEDDS_URI="file://$work/cyclone-$r.xml" NANOLOOP_DOMAIN=$domain \
    NANOLOOP_DAEMON=$name "$@"
}
op() { on o env NANOLOOP_SECURITY="$work/lab/identities/alice" "$nanoloop" "$@"; }
ob() { on b env NANOLOOP_SECURITY="$work/lab/identities/bob" "$nanoloop" "$@"; }

on d "$nanoloopd" --config "$work/daemon.yaml" --domain $domain --stats-json "$work/stats.json" \
  >"$work/daemon.log" 2>&1 &
pids+=($!)
daemon_pid=$!
# The observer records and watches the status from the start (each client's secure discovery
# takes seconds on a loaded VM: they start first, and the outage waits for them).
ob --timeout 10 record --json --duration 120 --axis x --csv "$work/record.csv" >"$work/record.json" 2>"$work/record.err" &
rec_pid=$!
# Each status line with the wall time it arrived (for the loop-period check).
ob --timeout 10 status --json --watch --interval 0.1 --duration 45 2>"$work/watch.err" |
  while IFS= read -r l; do printf '{"wall":%s,"s":%s}\n' "$(date +%s.%N)" "$l"; done >"$work/watch.jsonl" &
watch_pid=$!
pids+=($rec_pid $watch_pid)
for _ in $(seq 1 150); do
  [ "$(cat "$work/watch.jsonl" 2>/dev/null | grep -c '"alive":true')" -ge 3 ] && break
  kill -0 $daemon_pid 2>/dev/null || break
  sleep 0.1
done
grep -q '"alive":true' "$work/watch.jsonl" || { echo "FAIL: the observer never saw the daemon"; tail -n 20 "$work/daemon.log"; exit 1; }
echo "the observer sees the daemon"
op --timeout 8 arm all >"$work/arm.out" 2>&1 || { echo "FAIL: operator arm: $(cat "$work/arm.out")"; exit 1; }
ob --timeout 8 arm all >"$work/observer-arm.out" 2>&1 && { echo "FAIL: the observer's arm was accepted"; exit 1; }
echo "operator armed; observer's arm refused: $(tail -n 1 "$work/observer-arm.out")"

# The operator's session: a move, then a set-limits written while the link is down.
coproc OC { on o "$outage_client" --daemon $name --domain $domain --timeout 8 \
  --security "$work/lab/identities/alice" --axis x --spec sine:amplitude=2e-5,freq=2 \
  --limits reference=-0.02,0.02 2>"$work/outage.err"; }
pids+=($OC_PID)
read -r -t 30 moving <&"${OC[0]}" || moving="(nothing within 30 s)"
echo "operator: $moving"
echo "$moving" | grep -q '"code":0' || { echo "FAIL: the move was not accepted: $(cat "$work/outage.err")"; exit 1; }
sleep 1
echo "link of the daemon down for 2 s"
ip -n "$ns_sw" link set "${tag}ds" down
sleep 0.3
echo send >&"${OC[1]}"
sleep 1.7
ip -n "$ns_sw" link set "${tag}ds" up
echo "link up"
read -r -t 20 during <&"${OC[0]}" || during="(no answer within 20 s)"
echo "set-limits written during the outage: $during"
sleep 1
echo stop >&"${OC[1]}"
read -r -t 20 stopped <&"${OC[0]}" || stopped="(no answer within 20 s)"
echo "operator: $stopped"
# The watch has seen the daemon come back by now (the stop was answered): Ctrl-C ends it and the
# recording (which then writes what it has and exits 4, "interrupted").
sleep 1
ip netns pids "$ns_ob" | xargs -r kill -INT
wait $rec_pid
rec_rc=$?
wait $watch_pid

failed=0
fail() {
  echo "FAIL: $*"
  failed=1
}
kill -0 $daemon_pid 2>/dev/null || fail "the daemon died: $(tail -n 5 "$work/daemon.log")"
echo "record exit $rec_rc: $(cat "$work/record.err")"
[ $rec_rc -eq 4 ] && grep -q interrupted "$work/record.err" || fail "record exited $rec_rc, not 4 (interrupted)"

# Status LOST, then back.
python3 - "$work/watch.jsonl" "$name" <<'PY' || fail "status --watch did not show LOST and then alive (above)"
import json, sys
seq = []
for line in open(sys.argv[1]):
    line = line.strip()
    if not line:
        continue
    for d in json.loads(line)["s"]["daemons"]:
        if d["name"] == sys.argv[2]:
            seq.append("LOST" if d["lost"] else "alive")
changes = [s for i, s in enumerate(seq) if i == 0 or s != seq[i - 1]]
print("status --watch:", " -> ".join(changes), f"({len(seq)} refreshes)")
sys.exit(0 if changes[:3] == ["alive", "LOST", "alive"] else 1)
PY

# The telemetry gap, counted exactly; the loop's period across it.
python3 - "$work/record.csv" "$work/record.json" "$rate" <<'PY' || fail "the recording's gap (above)"
import csv, json, sys
rows = [r for r in csv.reader(l for l in open(sys.argv[1]) if not l.startswith("#"))]
head, rows = rows[0], rows[1:]
seq = [int(r[head.index("seq")]) for r in rows]
t = [float(r[head.index("t_s")]) for r in rows]
rep = json.load(open(sys.argv[2]))
period = 1.0 / float(sys.argv[3])
missing = sum(b - a - 1 for a, b in zip(seq, seq[1:]))
gaps = [(i, seq[i + 1] - seq[i] - 1) for i in range(len(seq) - 1) if seq[i + 1] - seq[i] > 1]
ok = True
print(f"record: {len(seq)} samples, reported lost {rep['lost_samples']} in {rep['gaps']} gap(s); "
      f"missing from the CSV {missing}; daemon ring dropped {rep['daemon_telemetry_dropped']}")
if rep["lost_samples"] != missing or rep["gaps"] != len(gaps):
    print("the reported loss differs from the CSV's"); ok = False
big = max(gaps, key=lambda g: g[1]) if gaps else None
# The gap is shorter than the 2 s outage by what the interface queue held and sent when the link
# came back (txqueuelen packets of ~10 ms batches): at least 1 s of it must show.
if big is None or big[1] * period < 1.0:
    print(f"no gap spanning the 2 s outage: {gaps[:5]}"); ok = False
else:
    i, n = big
    dt = t[i + 1] - t[i]
    print(f"largest gap: {n} samples ({n * period:.3f} s); loop time across it {dt:.6f} s, "
          f"(seq difference) x period {(seq[i + 1] - seq[i]) * period:.6f} s")
    if abs(dt - (seq[i + 1] - seq[i]) * period) > 0.5 * period:
        print("loop time across the gap is not (seq difference) x period"); ok = False
sys.exit(0 if ok else 1)
PY

# The loop's period through the outage, from the observer's status lines (first and last alive).
python3 - "$work/watch.jsonl" "$rate" <<'PY' || fail "the loop did not keep its period (above)"
import json, sys
lines = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
alive = [l for l in lines if l["s"]["daemons"] and l["s"]["daemons"][0]["alive"]]
a, b = alive[0], alive[-1]
da, db = a["s"]["daemons"][0], b["s"]["daemons"][0]
wall = (b["wall"] - db["status_age_s"]) - (a["wall"] - da["status_age_s"])
periods = (db["cycles"] - da["cycles"]) + (db["overruns"] - da["overruns"])
expected = wall * float(sys.argv[2])
print(f"loop (reported): {db['cycles'] - da['cycles']} cycles + {db['overruns'] - da['overruns']} skipped in {wall:.3f} s "
      f"of wall time: {periods / expected:.4f} of the configured rate; trips {da['trips']} -> {db['trips']}; "
      f"commands rejected {da['commands_rejected']} -> {db['commands_rejected']} (a lease renewal that "
      f"arrives after its lease expired is refused)")
ok = db["trips"] == da["trips"] and db["cycles"] > da["cycles"]
sys.exit(0 if ok else 1)
PY

# The command sent during the outage: once or refused, never twice.
client=$(echo "$moving" | python3 -c 'import json,sys; print(json.load(sys.stdin)["client"])')
rid=$(echo "$during" | python3 -c 'import json,sys; print(json.load(sys.stdin)["limits"]["request_id"])' 2>/dev/null)
if [ -z "$rid" ]; then
  fail "the operator got no reply to the command sent during the outage: $during"
else
  lines=$(grep -c "request $rid from client '$client': set-limits" "$work/daemon.log")
  echo "set-limits request $rid of $client: in the daemon's log of accepted changes $lines time(s)"
  if echo "$during" | grep -q '"code":0'; then
    [ "$lines" -eq 1 ] || fail "accepted, but applied $lines times"
  else
    [ "$lines" -eq 0 ] || fail "refused, but applied $lines times"
  fi
fi

# SIGTERM stops the daemon through its safe ramp, exit 0.
ip netns pids "$ns_d" | xargs -r kill -TERM
for _ in $(seq 1 50); do kill -0 $daemon_pid 2>/dev/null || break; sleep 0.1; done
if kill -0 $daemon_pid 2>/dev/null; then
  fail "the daemon did not stop within 5 s of SIGTERM"
else
  wait $daemon_pid
  rc=$?
  [ $rc -eq 0 ] || fail "the daemon exited $rc on SIGTERM"
  echo "daemon stopped on SIGTERM, exit $rc"
fi

if [ $failed -ne 0 ]; then
  echo "--- daemon log"; tail -n 30 "$work/daemon.log"
  echo "RESULT: FAIL"
  exit 1
fi
rm -f "$work/record.csv"  # ~100 MB; kept when the test fails
echo "RESULT: PASS"
