#!/bin/sh
# Checks the generated nanoloopd units with systemd's own tools, offline (systemd need not be
# PID 1, as in a container or CI):
#   - systemd-analyze verify: fails on any warning or error about our units;
#   - the instance template keeps the same settings as nanoloopd.service;
#   - systemd-sysusers --dry-run parses the sysusers file;
#   - systemd-analyze security --offline=yes: prints the exposure, never fails on it.
# verify insists that ExecStart='s binary exists, and nanoloopd is not installed at test time,
# so it checks copies whose ExecStart= names a stand-in this script creates.
#
# usage: verify_units.sh WORK_DIR SYSUSERS_FILE UNIT_FILE...
# exit: 0 pass, 1 fail, 77 skip (systemd-analyze is not installed).
set -u

if [ $# -lt 3 ]; then
  echo "usage: $0 WORK_DIR SYSUSERS_FILE UNIT_FILE..." >&2
  exit 1
fi
work=$1
sysusers=$2
shift 2

if ! command -v systemd-analyze >/dev/null 2>&1; then
  echo "SKIP: systemd-analyze is not installed (Debian package: systemd)"
  exit 77
fi
systemd-analyze --version | head -n 1

rm -rf "$work"
mkdir -p "$work/bin" "$work/units" "$work/root"
standin="$work/bin/nanoloopd"
printf '#!/bin/sh\nexit 0\n' >"$standin"
chmod +x "$standin"

failed=0
fail() {
  echo "FAIL: $*"
  failed=1
}

# Copies with the stand-in; a template is checked as itself and as an instance, so that
# every %i is expanded once.
checked=""
main_unit=""
template_unit=""
for unit in "$@"; do
  name=$(basename "$unit")
  copy="$work/units/$name"
  sed "s|^ExecStart=[^ ]*|ExecStart=$standin|" "$unit" >"$copy"
  grep -q "^ExecStart=$standin " "$copy" || fail "$name: no ExecStart= line to point at the stand-in"
  checked="$checked $copy"
  case $name in
    *@.service)
      template_unit=$copy
      instance="$work/units/${name%@.service}@verify.service"
      cp "$copy" "$instance"
      checked="$checked $instance"
      ;;
    *) main_unit=$copy ;;
  esac
done

echo "--- systemd-analyze verify --man=no --recursive-errors=no$checked"
# --recursive-errors=no: the exit status is about our units only, not about the host's
# targets they are ordered against. The word-split of $checked is intended (no spaces in paths).
# shellcheck disable=SC2086
out=$(systemd-analyze verify --man=no --recursive-errors=no $checked 2>&1)
rc=$?
if [ -n "$out" ]; then echo "$out"; else echo "(no output)"; fi
[ "$rc" -eq 0 ] || fail "systemd-analyze verify exited with $rc"
if echo "$out" | grep -q -e 'nanoloopd'; then
  fail "systemd-analyze verify reported on our units (lines above)"
fi

# Settings that do not involve the instance name must be the same in both units.
if [ -n "$main_unit" ] && [ -n "$template_unit" ]; then
  echo "--- settings shared by $(basename "$main_unit") and $(basename "$template_unit")"
  instance_keys=$(grep -E '^[A-Za-z]+=.*%i' "$template_unit" | cut -d= -f1 | sort -u)
  settings() {
    grep -E '^([A-Za-z]+=|\[)' "$1" | while IFS= read -r line; do
      key=${line%%=*}
      echo "$instance_keys" | grep -qxF -e "$key" || echo "$line"
    done
  }
  settings "$main_unit" >"$work/main.settings"
  settings "$template_unit" >"$work/template.settings"
  if diff -u "$work/main.settings" "$work/template.settings"; then
    echo "same $(wc -l <"$work/main.settings") lines (keys that use %i left out:" \
      "$(echo "$instance_keys" | tr '\n' ' ')"")"
  else
    fail "nanoloopd.service and nanoloopd@.service differ beyond the instance name (diff above)"
  fi
fi

if command -v systemd-sysusers >/dev/null 2>&1; then
  echo "--- systemd-sysusers --dry-run $(basename "$sysusers")"
  systemd-sysusers --dry-run --root="$work/root" "$sysusers" 2>&1 ||
    fail "systemd-sysusers rejected $sysusers"
else
  echo "--- systemd-sysusers is not installed: sysusers file not checked"
fi

# The exposure is reported, not asserted: realtime, devices and network are the job.
for copy in $checked; do
  case $copy in *@.service) continue ;; esac
  echo "--- systemd-analyze security --offline=yes $(basename "$copy")"
  sec=$(systemd-analyze security --offline=yes "$copy" 2>&1)
  echo "$sec" | grep -e '✗' -e 'Overall exposure' || echo "$sec"
done

if [ "$failed" -ne 0 ]; then
  echo "RESULT: FAIL"
  exit 1
fi
echo "RESULT: PASS"
