//! The bus budget of `hw_config::map` (frame sizes, frames per cycle, bus time) is computed from
//! constants in hw_config, which cannot depend on this crate; these tests tie them to what the
//! codec encodes and what the master puts on each bus in one cycle, so that a change of the
//! frames here cannot leave validation budgeting other frames.

use hw_config::map::{HardwareMap, PdoLayout, RPDO1_BYTES, SYNC_BYTES, TPDO1_BYTES};
use rt_control::can::codec::{self, encode, Message, Rpdo1, Tpdo1};
use rt_control::can::{CanTransport, DriveSet, MemoryBus};

#[test]
fn the_bus_models_frame_sizes_are_the_lengths_the_codec_encodes() {
    assert_eq!(usize::from(RPDO1_BYTES), codec::len::RPDO1);
    assert_eq!(usize::from(TPDO1_BYTES), codec::len::TPDO1);
    for fd in [false, true] {
        let rpdo = Message::Rpdo1 {
            node: 5,
            pdo: Rpdo1 {
                controlword: 0x0F,
                target_position: -1,
            },
        };
        let tpdo = Message::Tpdo1 {
            node: 5,
            pdo: Tpdo1 {
                statusword: 0x0237,
                position: i32::MIN,
                velocity: i16::MAX,
            },
        };
        let sync = Message::Sync { counter: Some(240) };
        for (msg, bytes) in [(rpdo, RPDO1_BYTES), (tpdo, TPDO1_BYTES), (sync, SYNC_BYTES)] {
            let f = encode(&msg, fd).unwrap();
            // Same length and frame format (FD on an FD bus) as the model counts.
            assert_eq!((f.len, f.fd), (bytes, fd), "{msg:?}");
        }
    }
    assert_eq!(
        PdoLayout::default(),
        PdoLayout {
            rpdo_bytes: vec![RPDO1_BYTES],
            tpdo_bytes: vec![TPDO1_BYTES],
            sync: true,
        }
    );
}

#[test]
fn one_master_cycle_puts_on_each_bus_exactly_the_frames_the_bus_load_counts() {
    let fd_map = HardwareMap::default_map();
    let mut classical_map = fd_map.clone();
    for b in &mut classical_map.buses {
        b.fd = false;
        b.data_bitrate = None;
    }
    for map in [fd_map, classical_map] {
        let wires: Vec<MemoryBus> = map.buses.iter().map(|_| MemoryBus::new()).collect();
        let mut taps: Vec<_> = wires.iter().map(MemoryBus::endpoint).collect();
        let ends = wires.iter().map(MemoryBus::endpoint).collect();
        let mut master = DriveSet::new(&map, ends).unwrap();
        master.write(&[0.0; 18], 1).unwrap();
        let loads = map.bus_loads();
        for (i, b) in map.buses.iter().enumerate() {
            let mut frames = Vec::new();
            while let Some(f) = taps[i].recv().unwrap() {
                frames.push(f);
            }
            let n = loads[i].drives.len();
            let rpdos = frames
                .iter()
                .filter(|f| (codec::cob::RPDO1 + 1..=codec::cob::RPDO1 + 127).contains(&f.id))
                .count();
            let syncs = frames.iter().filter(|f| f.id == codec::cob::SYNC).count();
            assert_eq!(
                (rpdos, syncs, frames.len()),
                (n, 1, n + 1),
                "bus {}: {frames:?}",
                b.name
            );
            // Each drive answers the SYNC with one TPDO1 (its length is checked above).
            assert_eq!(
                loads[i].frames_per_cycle,
                frames.len() + n,
                "bus {}",
                b.name
            );
            let sent: f64 = frames
                .iter()
                .map(|f| {
                    assert_eq!(f.fd, b.fd, "bus {}: {f:?}", b.name);
                    b.frame_time(f.len, true)
                })
                .sum();
            let answered = n as f64 * b.frame_time(TPDO1_BYTES, true);
            let load = (sent + answered) / map.period();
            assert!(
                (load - loads[i].load).abs() < 1e-12,
                "bus {}: {load} on the wire, {} in the model",
                b.name,
                loads[i].load
            );
        }
    }
}
