#!/usr/bin/env bash
# The cost of DDS Security on nanoloopd (README "Securing the lab network", tests/bench/README.md): the
# bench_dds measurements (set-point write -> applying cycle, set-point Reply round trip,
# telemetry samples/s and loss) three times, one after the other on loopback, same config:
#   plain       no security (today's setup)
#   auth        a lab CA from `nanoloop security init`: authentication and access control,
#               data in clear
#   encrypt     `nanoloop security init --encrypt`: the topics' data encrypted too
# Reported, not asserted.
#
#   tests/bench/dds_security.sh [--duration S] [--setpoints N]   (or DURATION=S SETPOINTS=N)
#
# Environment: NANOLOOPD, NANOLOOP, BENCH_DDS (default build/daemon/..., build/tests/bench/...),
# CONFIG (config/fsm-pid-alpha.yaml), DURATION (5), SETPOINTS (200), DOMAIN_DAEMON (224),
# OUT (default /tmp/nanoloop-dds-security.json), MODES ("plain auth encrypt"). Stops every process it started; the CA lives in
# a temporary directory removed at the end.
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)"
NANOLOOPD="${NANOLOOPD:-$ROOT/build/daemon/nanoloopd}"
NANOLOOP="${NANOLOOP:-$ROOT/build/daemon/nanoloop}"
BENCH_DDS="${BENCH_DDS:-$ROOT/build/tests/bench/bench_dds}"
CONFIG="${CONFIG:-$ROOT/config/fsm-pid-alpha.yaml}"
DURATION="${DURATION:-5}"
SETPOINTS="${SETPOINTS:-200}"
DOMAIN_DAEMON="${DOMAIN_DAEMON:-224}"
OUT="${OUT:-/tmp/nanoloop-dds-security.json}"
while [[ $# -gt 0 ]]; do
  case "$1" in
    --duration) DURATION="$2"; shift 2 ;;
    --setpoints) SETPOINTS="$2"; shift 2 ;;
    *) echo "dds_security: unknown argument $1" >&2; exit 2 ;;
  esac
done
for b in "$NANOLOOPD" "$NANOLOOP" "$BENCH_DDS"; do
  [[ -x "$b" ]] || { echo "dds_security: $b not found; build it: ninja -C $ROOT/build nanoloopd nanoloop bench_dds" >&2; exit 2; }
done
export CYCLONEDDS_URI="file://$ROOT/config/cyclonedds-loopback.xml"
TMP="$(mktemp -d /tmp/nanoloop-dds-security.XXXXXX)"
DAEMON_PID=""
cleanup() {
  if [[ -n "$DAEMON_PID" ]]; then kill -TERM "$DAEMON_PID" 2>/dev/null || true; wait "$DAEMON_PID" 2>/dev/null || true; fi
  rm -rf "$TMP"
}
trap cleanup EXIT

NAME="bench-sec"
for lab in auth encrypt; do
  flags=(); [[ $lab == encrypt ]] && flags=(--encrypt)
  "$NANOLOOP" security init "$TMP/$lab" "${flags[@]}" >/dev/null
  "$NANOLOOP" security add "$NAME" --role daemon --dir "$TMP/$lab" >/dev/null
  "$NANOLOOP" security add op --role operator --dir "$TMP/$lab" >/dev/null
done

for mode in ${MODES:-plain auth encrypt}; do
  cfg="$TMP/$mode.yaml"
  sed "s/^name: .*/name: $NAME/" "$CONFIG" > "$cfg"
  id=()
  if [[ $mode != plain ]]; then
    printf '\ndds:\n  security:\n    dir: %s\n' "$TMP/$mode/identities/$NAME" >> "$cfg"
    id=(--security "$TMP/$mode/identities/op")
  fi
  "$NANOLOOPD" --config "$cfg" --domain "$DOMAIN_DAEMON" > "$TMP/$mode.log" 2>&1 &
  DAEMON_PID=$!
  for _ in $(seq 1 30); do
    "$NANOLOOP" "${id[@]}" status --domain "$DOMAIN_DAEMON" --daemon "$NAME" --timeout 1 >/dev/null 2>&1 && break
  done
  if ! "$NANOLOOP" "${id[@]}" arm --domain "$DOMAIN_DAEMON" --daemon "$NAME" --timeout 10 >/dev/null; then
    echo "dds_security: $mode: the daemon did not answer; its log:" >&2
    cat "$TMP/$mode.log" >&2
    exit 3
  fi
  read -r load _ < /proc/loadavg
  echo "== $mode (load average $load)"
  "$BENCH_DDS" "${id[@]}" --domain "$DOMAIN_DAEMON" --daemon "$NAME" --setpoints "$SETPOINTS" \
    --duration "$DURATION" --timeout 5 --json "$TMP/$mode.json" | sed 's/^/   /'
  python3 - "$TMP/$mode.json" "$load" <<'PY' > "$TMP/$mode.row"
import json, sys
j = json.load(open(sys.argv[1])); sp, tel = j["setpoint"], j["telemetry"]
print(json.dumps({"load": float(sys.argv[2]), "applied": sp["applied"], "reply": sp["reply_round_trip"],
                  "samples_per_s": tel.get("samples_per_s"), "lost": tel.get("lost")}))
PY
  kill -TERM "$DAEMON_PID"; wait "$DAEMON_PID" || true; DAEMON_PID=""
done

python3 - "$TMP" "$OUT" <<'PY'
import json, sys
tmp, out = sys.argv[1], sys.argv[2]
import os
rows = {m: json.loads(open(f"{tmp}/{m}.row").read()) for m in ("plain", "auth", "encrypt") if os.path.exists(f"{tmp}/{m}.row")}
json.dump(rows, open(out, "w"), indent=1)
f = lambda v: "-" if v is None else f"{v:.0f}"
print(f"\n{'':<10} {'write->cycle p50':>16} {'p99':>6} {'reply p50':>10} {'p99':>6} {'samples/s':>10} {'lost':>6} {'load':>5}  (us)")
for m, r in rows.items():
    print(f"{m:<10} {f(r['applied']['p50_us']):>16} {f(r['applied']['p99_us']):>6} {f(r['reply']['p50_us']):>10} "
          f"{f(r['reply']['p99_us']):>6} {f(r['samples_per_s']):>10} {f(r['lost']):>6} {r['load']:>5.1f}")
print(f"(JSON: {out})")
PY
