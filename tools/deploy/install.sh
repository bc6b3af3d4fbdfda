#!/usr/bin/env bash
# Installs the RoDyMan stack on the robot's onboard PC: binaries, hardware map, URDF, LUT, DBC and
# systemd units. Idempotent; run as root from a built workspace (`cargo build --profile dist`).
# Nothing starts moving: rt_control comes up holding with the drives disabled until told.
set -euo pipefail
cd "$(dirname "$0")/../.."
PROFILE=${PROFILE:-dist}
BIN=target/$PROFILE
PREFIX=${PREFIX:-/usr/local}
if [ ! -x "$BIN/rodyman" ]; then
  echo "building with --profile $PROFILE"; cargo build --profile "$PROFILE" --workspace --bins
fi
id -u rodyman >/dev/null 2>&1 || useradd --system --no-create-home --groups dialout,video rodyman
install -d "$PREFIX/bin" "$PREFIX/share/rodyman" /etc/rodyman
for b in rodyman rt_control planner perception; do install -m 0755 "$BIN/$b" "$PREFIX/bin/$b"; done
# Keep a calibrated map/URDF the operator already put in place.
[ -f /etc/rodyman/rodyman.toml ] || install -m 0644 hw_config/config/rodyman.toml /etc/rodyman/rodyman.toml
[ -f /etc/rodyman/rodyman.urdf ] || install -m 0644 hw_config/rodyman.urdf /etc/rodyman/rodyman.urdf
install -m 0644 planner/data/default.lut "$PREFIX/share/rodyman/default.lut"
install -m 0644 hw_config/can/rodyman.dbc "$PREFIX/share/rodyman/rodyman.dbc"
install -m 0644 tools/deploy/systemd/*.service /etc/systemd/system/
systemctl daemon-reload
systemctl enable rodyman-can.service rodyman-rt-control.service rodyman-perception.service rodyman-planner.service
echo "installed. Check the machine with: rodyman check-system --map /etc/rodyman/rodyman.toml"
