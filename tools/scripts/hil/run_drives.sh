#!/usr/bin/env bash
# Runs inside `rodyman hil` (the map's vcan interfaces are up): an external bus peer (candump),
# the emulated drives (`rodyman drives --transport socketcan`) and the CANopen master
# (`rodyman-can-master`), all on the same vcan buses. Results go to OUT (pass it as --rwdir):
#   candump.log  every frame on every CAN interface, candump -L format
#   drives.json  the emulator's summary;  master.json  the master's report;  master.rc  its exit code
# Usage: run_drives.sh OUT [rodyman drives args...] -- [rodyman-can-master args...]
set -euo pipefail
out=$1
shift
drives_args=()
while [ $# -gt 0 ] && [ "$1" != "--" ]; do
    drives_args+=("$1")
    shift
done
[ $# -gt 0 ] && shift
bin=$(dirname "$(command -v "${RODYMAN:-target/release/rodyman}")")
[ -x "$bin/rodyman" ] || bin=target/release

# candump writes to local /tmp (fast; in the VM an overlay) and the log is copied to OUT at the
# end: writing through the VM's shared --rwdir is slow enough to make candump drop frames.
log=$(mktemp /tmp/rodyman-candump.XXXXXX)
candump -L -r 16777216 any > "$log" 2> "$out/candump.err" &
dump=$!
"$bin/rodyman" drives --transport socketcan "${drives_args[@]}" > "$out/drives.json" 2> "$out/drives.err" &
drives=$!
# Start the master only once the emulator has its sockets open (it says so on stderr): a cold
# start of the binaries inside the emulated VM can take seconds on a loaded host.
for _ in $(seq 1 600); do
    grep -q "^drives: emulating" "$out/drives.err" 2>/dev/null && break
    kill -0 "$drives" 2>/dev/null || { echo "run_drives: rodyman drives exited early" >&2; break; }
    sleep 0.1
done
sleep 0.3
set +e
"$bin/rodyman-can-master" --transport socketcan "$@" > "$out/master.json" 2> "$out/master.err"
rc=$?
set -e
echo "$rc" > "$out/master.rc"
kill -INT "$drives" 2>/dev/null || true
wait "$drives" || true
sleep 0.2
kill -INT "$dump" 2>/dev/null || true
wait "$dump" || true
cp "$log" "$out/candump.log"
rm -f "$log"
echo "run_drives: master exit code $rc; $(wc -l < "$out/candump.log") frames logged" >&2
