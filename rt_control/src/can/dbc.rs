//! Renders the DBC file that describes every frame of the protocol (module doc of [`super`]) for
//! the nodes of a hardware map, so that `candump` logs decode with cantools or any DBC tool.
//!
//! `hw_config/can/rodyman.dbc` is this function's output for the default map; a unit test keeps
//! the two identical (regenerate with `rodyman drives --write-dbc hw_config/can/rodyman.dbc`, or
//! `RODYMAN_BLESS_DBC=1 cargo test --release -p rt_control --lib can::dbc`).
//! Node ids repeat across buses, and a DBC has one message per identifier, so messages are named
//! by node (`TPDO1_N3`) and their comment lists the bus and joint of every drive behind them.

use std::collections::BTreeMap;
use std::fmt::Write;

use hw_config::map::HardwareMap;

use super::codec::cob;

const STATUS_BITS: [(u8, &str); 16] = [
    (0, "SW_ReadyToSwitchOn"),
    (1, "SW_SwitchedOn"),
    (2, "SW_OperationEnabled"),
    (3, "SW_Fault"),
    (4, "SW_VoltageEnabled"),
    (5, "SW_QuickStop"),
    (6, "SW_SwitchOnDisabled"),
    (7, "SW_Warning"),
    (8, "SW_SyncEcho0"),
    (9, "SW_Remote"),
    (10, "SW_TargetReached"),
    (11, "SW_InternalLimit"),
    (12, "SW_CspFollowing"),
    (13, "SW_FollowingError"),
    (14, "SW_SyncEcho1"),
    (15, "SW_SyncEcho2"),
];

const CONTROL_BITS: [(u8, &str); 5] = [
    (0, "CW_SwitchOn"),
    (1, "CW_EnableVoltage"),
    (2, "CW_QuickStop"),
    (3, "CW_EnableOperation"),
    (7, "CW_FaultReset"),
];

/// The DBC text for `map`.
pub fn render(map: &HardwareMap) -> String {
    // node id -> "bus/joint" of every drive with that id.
    let mut nodes: BTreeMap<u8, Vec<String>> = BTreeMap::new();
    for d in &map.drives {
        nodes
            .entry(d.node_id)
            .or_default()
            .push(format!("{}/{}", d.bus, d.joint));
    }
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(w, "VERSION \"rodyman-cia402-csp 1\"\n");
    let _ = writeln!(w, "NS_ :\n\tCM_\n\tVAL_\n");
    let _ = writeln!(w, "BS_:\n");
    let _ = writeln!(w, "BU_: RT_CONTROL DRIVES\n");

    let _ = writeln!(w, "BO_ {} NMT: 2 RT_CONTROL", cob::NMT);
    let _ = writeln!(w, " SG_ NMT_Command : 0|8@1+ (1,0) [0|255] \"\" DRIVES");
    let _ = writeln!(w, " SG_ NMT_Node : 8|8@1+ (1,0) [0|127] \"\" DRIVES\n");
    let _ = writeln!(w, "BO_ {} SYNC: 1 RT_CONTROL", cob::SYNC);
    let _ = writeln!(w, " SG_ SYNC_Counter : 0|8@1+ (1,0) [1|240] \"\" DRIVES\n");

    for &n in nodes.keys() {
        let n32 = u32::from(n);
        let _ = writeln!(w, "BO_ {} TPDO1_N{n}: 8 DRIVES", cob::TPDO1 + n32);
        for (bit, name) in STATUS_BITS {
            let _ = writeln!(w, " SG_ {name} : {bit}|1@1+ (1,0) [0|1] \"\" RT_CONTROL");
        }
        let _ = writeln!(
            w,
            " SG_ ActualPosition : 16|32@1- (1,0) [-2147483648|2147483647] \"counts\" RT_CONTROL"
        );
        let _ = writeln!(
            w,
            " SG_ ActualVelocity : 48|16@1- (0.001,0) [-32.768|32.767] \"rad/s\" RT_CONTROL\n"
        );

        let _ = writeln!(w, "BO_ {} RPDO1_N{n}: 6 RT_CONTROL", cob::RPDO1 + n32);
        for (bit, name) in CONTROL_BITS {
            let _ = writeln!(w, " SG_ {name} : {bit}|1@1+ (1,0) [0|1] \"\" DRIVES");
        }
        let _ = writeln!(
            w,
            " SG_ TargetPosition : 16|32@1- (1,0) [-2147483648|2147483647] \"counts\" DRIVES\n"
        );

        let _ = writeln!(w, "BO_ {} EMCY_N{n}: 8 DRIVES", cob::EMCY + n32);
        let _ = writeln!(
            w,
            " SG_ EMCY_ErrorCode : 0|16@1+ (1,0) [0|65535] \"\" RT_CONTROL"
        );
        let _ = writeln!(
            w,
            " SG_ EMCY_ErrorRegister : 16|8@1+ (1,0) [0|255] \"\" RT_CONTROL"
        );
        let _ = writeln!(
            w,
            " SG_ EMCY_Manufacturer : 24|40@1+ (1,0) [0|1099511627775] \"\" RT_CONTROL\n"
        );

        let _ = writeln!(w, "BO_ {} HEARTBEAT_N{n}: 1 DRIVES", cob::HEARTBEAT + n32);
        let _ = writeln!(w, " SG_ NMT_State : 0|8@1+ (1,0) [0|127] \"\" RT_CONTROL\n");
    }

    let _ = writeln!(
        w,
        "CM_ \"RoDyMan CANopen CiA 402 cyclic synchronous position. Per cycle and bus: RPDO1 to each drive, then SYNC; each drive answers TPDO1. Statusword bits 8, 14, 15 echo the SYNC counter mod 8. Positions in encoder counts: counts = round(sign * gear_ratio * counts_per_rad * (q - offset)) from the hardware map. Buses with fd = true carry the same frames as CAN FD with bit-rate switch.\";"
    );
    let _ = writeln!(
        w,
        "CM_ BO_ {} \"NMT module control, node 0 = all nodes.\";",
        cob::NMT
    );
    let _ = writeln!(
        w,
        "CM_ BO_ {} \"SYNC with CiA 301 counter 1..240, once per control cycle.\";",
        cob::SYNC
    );
    for (&n, drives) in &nodes {
        let n32 = u32::from(n);
        let who = drives.join(", ");
        let _ = writeln!(w, "CM_ BO_ {} \"TPDO1 of node {n} ({who}): statusword, actual position, actual velocity.\";", cob::TPDO1 + n32);
        let _ = writeln!(
            w,
            "CM_ BO_ {} \"RPDO1 of node {n} ({who}): controlword, CSP target position.\";",
            cob::RPDO1 + n32
        );
        let _ = writeln!(
            w,
            "CM_ BO_ {} \"EMCY of node {n} ({who}); error code 0 = error reset.\";",
            cob::EMCY + n32
        );
        let _ = writeln!(
            w,
            "CM_ BO_ {} \"Heartbeat of node {n} ({who}), every 100 ms.\";",
            cob::HEARTBEAT + n32
        );
        let _ = writeln!(
            w,
            "CM_ SG_ {} SW_QuickStop \"Active low: 0 = quick stop active.\";",
            cob::TPDO1 + n32
        );
        let _ = writeln!(
            w,
            "CM_ SG_ {} CW_QuickStop \"Active low: 0 = quick stop.\";",
            cob::RPDO1 + n32
        );
    }
    let _ = writeln!(
        w,
        "VAL_ {} NMT_Command 1 \"start\" 2 \"stop\" 128 \"enter_pre_operational\" 129 \"reset_node\" 130 \"reset_communication\" ;",
        cob::NMT
    );
    for &n in nodes.keys() {
        let _ = writeln!(
            w,
            "VAL_ {} NMT_State 0 \"boot_up\" 4 \"stopped\" 5 \"operational\" 127 \"pre_operational\" ;",
            cob::HEARTBEAT + u32::from(n)
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_checked_in_dbc_is_the_rendering_of_the_default_map() {
        let checked_in = include_str!("../../../hw_config/can/rodyman.dbc");
        let rendered = render(&HardwareMap::default_map());
        if std::env::var_os("RODYMAN_BLESS_DBC").is_some() {
            let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../hw_config/can/rodyman.dbc");
            std::fs::write(path, &rendered).unwrap();
            return;
        }
        assert!(
            checked_in == rendered,
            "hw_config/can/rodyman.dbc is stale: regenerate it with `RODYMAN_BLESS_DBC=1 cargo test --release -p rt_control --lib can::dbc`"
        );
    }

    #[test]
    fn every_node_of_the_map_has_its_four_messages() {
        let map = HardwareMap::default_map();
        let dbc = render(&map);
        for d in &map.drives {
            let n = u32::from(d.node_id);
            for (base, name) in [
                (0x180, "TPDO1"),
                (0x200, "RPDO1"),
                (0x080, "EMCY"),
                (0x700, "HEARTBEAT"),
            ] {
                let line = format!("BO_ {} {name}_N{}:", base + n, d.node_id);
                assert!(dbc.contains(&line), "missing `{line}`");
            }
            assert!(dbc.contains(&format!("{}/{}", d.bus, d.joint)));
        }
    }
}
