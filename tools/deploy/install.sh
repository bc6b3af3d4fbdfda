#!/usr/bin/env bash
# Installs the RoDyMan stack on the robot's onboard PC: binaries, hardware map, URDF, LUT, DBC and
# systemd units. Idempotent; run as root from a built workspace (`cargo build --profile dist`).
# Nothing starts moving: rt_control comes up holding with the drives disabled until told.
set -euo pipefail
cd "$(dirname "$0")/../.."
PROFILE=${PROFILE:-dist}
BIN=target/$PROFILE
PREFIX=${PREFIX:-/usr/local}
# DESTDIR stages the installation under another root (packaging, and the test that runs this
# script): no user is created and systemd is not touched there.
ROOT=${DESTDIR:-}
if [ ! -x "$BIN/rodyman" ]; then
  echo "building with --profile $PROFILE"; cargo build --profile "$PROFILE" --workspace --bins
fi
if [ -z "$ROOT" ]; then
  id -u rodyman >/dev/null 2>&1 || useradd --system --no-create-home --groups dialout,video rodyman
fi
install -d "$ROOT$PREFIX/bin" "$ROOT$PREFIX/share/rodyman" "$ROOT/etc/rodyman" "$ROOT/etc/systemd/system"
for b in rodyman rt_control planner perception; do install -m 0755 "$BIN/$b" "$ROOT$PREFIX/bin/$b"; done
# Keep a calibrated map/URDF the operator already put in place.
[ -f "$ROOT/etc/rodyman/rodyman.toml" ] || install -m 0644 hw_config/config/rodyman.toml "$ROOT/etc/rodyman/rodyman.toml"
[ -f "$ROOT/etc/rodyman/rodyman.urdf" ] || install -m 0644 hw_config/rodyman.urdf "$ROOT/etc/rodyman/rodyman.urdf"
install -m 0644 planner/data/default.lut "$ROOT$PREFIX/share/rodyman/default.lut"
install -m 0644 hw_config/can/rodyman.dbc "$ROOT$PREFIX/share/rodyman/rodyman.dbc"
install -m 0644 tools/deploy/systemd/*.service "$ROOT/etc/systemd/system/"
if [ -z "$ROOT" ]; then
  systemctl daemon-reload
  systemctl enable rodyman-can.service rodyman-rt-control.service rodyman-perception.service rodyman-planner.service
else
  echo "staged under $ROOT (no user created, systemd untouched)"
fi
echo "installed. Check the machine with: rodyman check-system --map /etc/rodyman/rodyman.toml"
