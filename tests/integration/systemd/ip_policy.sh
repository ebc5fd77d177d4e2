#!/bin/sh
# `nanoloopd --ip-policy FILE`: the drop-in that lets the unit (IPAddressDeny=any) reach exactly
# the hosts a Cyclone config names. Checks, against configs written here (the truth is the
# config's own <Peers>):
#   - the loopback config needs nothing beyond the unit's IPAddressAllow=localhost;
#   - a unicast config allows each peer once (port stripped, loopback left out), nothing else;
#   - a multicasting config without peers is refused naming --allow; with --allow the SPDP
#     group and the prefix are allowed; a bad prefix is refused naming it;
#   - the units deny every address but localhost and bound memory; unit + drop-in pass
#     systemd-analyze verify (when systemd-analyze is installed).
# usage: ip_policy.sh NANOLOOPD WORK_DIR LOOPBACK_XML UNIT_FILE...
set -u
nanoloopd=$1
work=$2
loopback=$3
shift 3
rm -rf "$work"
mkdir -p "$work"
failed=0
fail() {
  echo "FAIL: $*"
  failed=1
}

echo "--- loopback config"
out=$("$nanoloopd" --ip-policy "$loopback") || fail "--ip-policy on the loopback config exited $?"
echo "$out"
echo "$out" | grep -q '^IPAddressAllow=' && fail "the loopback config needs no IPAddressAllow= line"
echo "$out" | grep -qx '\[Service\]' || fail "no [Service] section"

echo "--- unicast peers"
cat >"$work/peers.xml" <<'XML'
<CycloneDDS xmlns="https://cdds.io/config"><Domain Id="any">
  <General><Interfaces><NetworkInterface name="eth1"/></Interfaces><AllowMulticast>false</AllowMulticast></General>
  <!-- <Peer Address="10.99.99.99"/> a commented-out peer is not a peer -->
  <Discovery><Peers><Peer Address="10.213.0.2"/><Peer Address="10.213.0.3:7410"/><Peer Address="127.0.0.1"/>
  <Peer Address="[fd00::5]:7400"/><Peer Address="10.213.0.2"/></Peers></Discovery>
</Domain></CycloneDDS>
XML
out=$("$nanoloopd" --ip-policy "$work/peers.xml") || fail "--ip-policy on peers.xml exited $?"
echo "$out"
got=$(echo "$out" | grep '^IPAddressAllow=' | sort | tr '\n' ' ')
want="IPAddressAllow=10.213.0.2 IPAddressAllow=10.213.0.3 IPAddressAllow=fd00::5 "
[ "$got" = "$want" ] || fail "allowed '$got', expected '$want'"
printf '%s\n' "$out" >"$work/10-dds-peers.conf"

echo "--- multicast without peers"
cat >"$work/lan.xml" <<'XML'
<CycloneDDS xmlns="https://cdds.io/config"><Domain Id="any">
  <General><Interfaces><NetworkInterface autodetermine="true"/></Interfaces></General>
</Domain></CycloneDDS>
XML
err=$("$nanoloopd" --ip-policy "$work/lan.xml" 2>&1 >/dev/null)
rc=$?
echo "$err"
[ "$rc" -eq 78 ] || fail "a multicasting config without peers: exit $rc, expected 78"
echo "$err" | grep -q -- '--allow' || fail "the refusal does not name --allow"
out=$("$nanoloopd" --ip-policy "$work/lan.xml" --allow 10.213.0.0/24) || fail "--allow 10.213.0.0/24 exited $?"
got=$(echo "$out" | grep '^IPAddressAllow=' | sort | tr '\n' ' ')
want="IPAddressAllow=10.213.0.0/24 IPAddressAllow=239.255.0.1 "
[ "$got" = "$want" ] || fail "allowed '$got', expected '$want'"
err=$("$nanoloopd" --ip-policy "$work/lan.xml" --allow 10.0.0.0/33 2>&1 >/dev/null)
rc=$?
echo "$err"
[ "$rc" -eq 78 ] || fail "--allow 10.0.0.0/33: exit $rc, expected 78"
echo "$err" | grep -q "10.0.0.0/33" || fail "the refusal does not name the prefix"
err=$("$nanoloopd" --ip-policy "$work/missing.xml" 2>&1 >/dev/null)
rc=$?
echo "$err"
[ "$rc" -eq 78 ] && echo "$err" | grep -q "missing.xml" || fail "a missing file: exit $rc, message '$err'"

echo "--- the units"
for unit in "$@"; do
  name=$(basename "$unit")
  grep -qx 'IPAddressDeny=any' "$unit" || fail "$name: no IPAddressDeny=any"
  grep -qx 'IPAddressAllow=localhost' "$unit" || fail "$name: no IPAddressAllow=localhost"
  grep -qx 'MemoryMax=512M' "$unit" || fail "$name: no MemoryMax=512M"
done
if command -v systemd-analyze >/dev/null 2>&1; then
  mkdir -p "$work/bin" "$work/units"
  printf '#!/bin/sh\nexit 0\n' >"$work/bin/nanoloopd"
  chmod +x "$work/bin/nanoloopd"
  for unit in "$@"; do
    name=$(basename "$unit")
    case $name in *@.service) continue ;; esac
    # A drop-in's [Service] lines add to the unit's: here they go at the end of its [Service]
    # section (before [Install]), as systemd merges them.
    grep -v '^\[Service\]' "$work/10-dds-peers.conf" >"$work/dropin.lines"
    awk -v lines="$work/dropin.lines" '
      /^\[Install\]/ { while ((getline l < lines) > 0) print l; print; next }
      { print }' "$unit" | sed "s|^ExecStart=[^ ]*|ExecStart=$work/bin/nanoloopd|" >"$work/units/$name"
    grep -q '^IPAddressAllow=10.213.0.2' "$work/units/$name" || fail "the drop-in lines are not in the copy of $name"
    out=$(systemd-analyze verify --man=no --recursive-errors=no "$work/units/$name" 2>&1) ||
      fail "systemd-analyze verify of $name with the drop-in: $out"
    echo "$out" | grep -q nanoloopd && fail "systemd-analyze verify reported: $out"
    echo "systemd-analyze verify $name + 10-dds-peers.conf: ok"
  done
else
  echo "systemd-analyze is not installed: unit + drop-in not verified"
fi

if [ "$failed" -ne 0 ]; then
  echo "RESULT: FAIL"
  exit 1
fi
echo "RESULT: PASS"
