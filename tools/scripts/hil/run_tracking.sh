#!/usr/bin/env bash
# Runs inside `rodyman hil` (the map's vcan interfaces are up): an external bus peer (candump),
# the emulated drives (`rodyman drives --transport socketcan`), the real `rt_control
# --transport socketcan` and `path_feeder` (the planner's stand-in: one primitive action's
# ToolPath, RobotState recorded), rt_control and the feeder on their own iceoryx2 service prefix.
# Results go to OUT (pass it as --rwdir):
#   candump.log  every frame on every CAN interface, candump -L format
#   drives.json  the emulator's summary;  rt_control.json  its loop summary;  rt_control.rc
#   feeder.json  the tracking summary;  feeder.rc;  trace.csv  one line per RobotState received
# Usage: run_tracking.sh OUT MAP PREFIX [path_feeder args...]
set -euo pipefail
out=$1
map=$2
prefix=$3
shift 3
bin=$(dirname "$(command -v "${RODYMAN:-target/release/rodyman}")")
[ -x "$bin/rodyman" ] || bin=target/release
feeder=${PATH_FEEDER:-$bin/path_feeder}  # rt_control is taken from beside rodyman

# iceoryx2 needs a writable /dev/shm (and /tmp): inside the VM make sure there is one.
if ! { : > /dev/shm/.rodyman-probe; } 2>/dev/null; then
    mkdir -p /dev/shm
    mount -t tmpfs -o mode=1777 tmpfs /dev/shm
fi
rm -f /dev/shm/.rodyman-probe

# candump writes to local /tmp (fast; in the VM an overlay) and the log is copied to OUT at the
# end: writing through the VM's shared --rwdir is slow enough to make candump drop frames.
log=$(mktemp /tmp/rodyman-candump.XXXXXX)
trace=$(mktemp /tmp/rodyman-trace.XXXXXX)
candump -L -r 16777216 any > "$log" 2> "$out/candump.err" &
dump=$!
# The emulated drives stand for hardware that is never descheduled: where permitted (root, as in
# the VM) they run SCHED_FIFO just below rt_control (the map's rt.priority, 80), so that candump
# and the feeder cannot starve them into answering a burst of SYNCs at once.
rt_prio=()
if chrt -f 70 true 2>/dev/null; then
    rt_prio=(chrt -f 70)
fi
"${rt_prio[@]}" "$bin/rodyman" drives --transport socketcan --map "$map" > "$out/drives.json" 2> "$out/drives.err" &
drives=$!
for _ in $(seq 1 600); do
    grep -q "^drives: emulating" "$out/drives.err" 2>/dev/null && break
    kill -0 "$drives" 2>/dev/null || { echo "run_tracking: rodyman drives exited early" >&2; break; }
    sleep 0.1
done
sleep 0.3
# rt_control: a long --duration as a safety net only; it is stopped with SIGINT (controlled stop,
# drives disabled, exit 0) once the feeder is done.
"$bin/rt_control" --map "$map" --transport socketcan --service-prefix "$prefix" --json \
    --duration 600 > "$out/rt_control.json" 2> "$out/rt_control.err" &
rt=$!
set +e
"$feeder" --map "$map" --service-prefix "$prefix" --trace "$trace" "$@" \
    > "$out/feeder.json" 2> "$out/feeder.err"
frc=$?
echo "$frc" > "$out/feeder.rc"
kill -INT "$rt" 2>/dev/null
wait "$rt"
echo "$?" > "$out/rt_control.rc"
set -e
kill -INT "$drives" 2>/dev/null || true
wait "$drives" || true
# The bus is silent now, but candump (not real-time) may still be reading its socket's backlog:
# under emulation it fell seconds behind, and stopping it then lost the end of the motion (a CI
# run's torso setpoints spanned 3.6 % less on the log than rt_control commanded). Wait until the
# log stops growing (at most 15 s), then stop it.
size=-1
for _ in $(seq 1 50); do
    sleep 0.3
    now=$(stat -c %s "$log")
    [ "$now" = "$size" ] && break
    size=$now
done
kill -INT "$dump" 2>/dev/null || true
wait "$dump" || true
cp "$log" "$out/candump.log"
cp "$trace" "$out/trace.csv"
rm -f "$log" "$trace"
echo "run_tracking: feeder exit code $frc, rt_control $(cat "$out/rt_control.rc"); $(wc -l < "$out/candump.log") frames logged" >&2
