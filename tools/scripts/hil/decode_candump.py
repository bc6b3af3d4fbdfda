#!/usr/bin/env python3
"""Decode a `candump -L` log with cantools and the RoDyMan DBC: the external bus peer of the HIL
tests. Prints one JSON object on stdout: per (interface, node) what the bus showed (statusword
states seen, whether Operation Enabled was reached, last actual position, controlwords sent,
EMCY codes), plus frame and decode-error counts.

Usage: decode_candump.py --dbc hw_config/can/rodyman.dbc --log OUT/candump.log
"""
import argparse
import json
import re
import sys

import cantools

LINE = re.compile(r"^\((?P<ts>[0-9.]+)\)\s+(?P<iface>\S+)\s+(?P<id>[0-9A-Fa-f]+)(?P<sep>##?)(?P<rest>\S*)")


def state_of(sig):
    """CiA 402 state from the decoded statusword bits (same masks as rt_control::can::cia402)."""
    sw = (sig["SW_ReadyToSwitchOn"] | sig["SW_SwitchedOn"] << 1 | sig["SW_OperationEnabled"] << 2
          | sig["SW_Fault"] << 3 | sig["SW_QuickStop"] << 5 | sig["SW_SwitchOnDisabled"] << 6)
    low = sw & 0x4F
    if low == 0x00:
        return "not_ready_to_switch_on"
    if low == 0x40:
        return "switch_on_disabled"
    if low == 0x0F:
        return "fault_reaction_active"
    if low == 0x08:
        return "fault"
    return {0x21: "ready_to_switch_on", 0x23: "switched_on", 0x27: "operation_enabled",
            0x07: "quick_stop_active"}.get(sw & 0x6F, "invalid")


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--dbc", required=True)
    ap.add_argument("--log", required=True)
    a = ap.parse_args()
    db = cantools.database.load_file(a.dbc)
    nodes = {}
    totals = {"frames": 0, "fd_frames": 0, "decoded": 0, "decode_errors": 0, "unknown_ids": 0,
              "sync": 0, "nmt": 0}
    errors = []
    with open(a.log) as f:
        for line in f:
            m = LINE.match(line.strip())
            if not m:
                continue
            totals["frames"] += 1
            iface, can_id, rest = m["iface"], int(m["id"], 16), m["rest"]
            if m["sep"] == "##":
                totals["fd_frames"] += 1
                rest = rest[1:]  # FD flags nibble
            data = bytes.fromhex(rest)
            try:
                msg = db.get_message_by_frame_id(can_id)
            except KeyError:
                totals["unknown_ids"] += 1
                continue
            try:
                sig = msg.decode(data, decode_choices=False)
            except Exception as e:  # noqa: BLE001 - any decode failure is counted and shown
                totals["decode_errors"] += 1
                if len(errors) < 10:
                    errors.append(f"{iface} {can_id:03X}: {e}")
                continue
            totals["decoded"] += 1
            if msg.name == "SYNC":
                totals["sync"] += 1
                continue
            if msg.name == "NMT":
                totals["nmt"] += 1
                continue
            node = can_id & 0x7F
            n = nodes.setdefault(f"{iface}/{node}", {"interface": iface, "node": node, "tpdos": 0,
                                                    "states": [], "operation_enabled": False,
                                                    "last_position": None, "controlwords": [],
                                                    "emcy": [], "heartbeats": 0})
            if msg.name.startswith("TPDO1"):
                n["tpdos"] += 1
                st = state_of(sig)
                if not n["states"] or n["states"][-1] != st:
                    n["states"].append(st)
                n["operation_enabled"] |= st == "operation_enabled"
                n["last_position"] = sig["ActualPosition"]
            elif msg.name.startswith("RPDO1"):
                cw = (sig["CW_SwitchOn"] | sig["CW_EnableVoltage"] << 1 | sig["CW_QuickStop"] << 2
                      | sig["CW_EnableOperation"] << 3 | sig["CW_FaultReset"] << 7)
                if not n["controlwords"] or n["controlwords"][-1] != cw:
                    n["controlwords"].append(cw)
            elif msg.name.startswith("EMCY"):
                n["emcy"].append(sig["EMCY_ErrorCode"])
            elif msg.name.startswith("HEARTBEAT"):
                n["heartbeats"] += 1
    json.dump({"totals": totals, "errors": errors, "nodes": nodes}, sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
