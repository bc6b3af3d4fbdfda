//! Encoding and decoding of every CANopen frame the stack sends or expects (CiA 301 predefined
//! connection set, CiA 402 CSP process data). The layouts are also in `hw_config/can/rodyman.dbc`
//! (rendered by [`super::dbc`]); the module doc of [`super`] is the protocol description.
//!
//! Decoding never panics: a frame with an unknown identifier or a wrong length is a
//! [`CodecError`], which the master counts and otherwise ignores.

use super::frame::{CanFrame, FrameError};

/// COB-ID bases (function code << 7) of the predefined connection set.
pub mod cob {
    /// NMT module control (master -> all).
    pub const NMT: u32 = 0x000;
    /// SYNC (master -> all); EMCY is `EMCY + node` for nodes 1..=127.
    pub const SYNC: u32 = 0x080;
    /// EMCY base.
    pub const EMCY: u32 = 0x080;
    /// TPDO1 base: drive -> master, statusword + actual position + actual velocity.
    pub const TPDO1: u32 = 0x180;
    /// RPDO1 base: master -> drive, controlword + target position.
    pub const RPDO1: u32 = 0x200;
    /// Heartbeat (NMT error control) base.
    pub const HEARTBEAT: u32 = 0x700;
}

/// Payload lengths.
pub mod len {
    /// NMT: command, node.
    pub const NMT: usize = 2;
    /// RPDO1: controlword u16 + target position i32.
    pub const RPDO1: usize = 6;
    /// TPDO1: statusword u16 + position i32 + velocity i16.
    pub const TPDO1: usize = 8;
    /// EMCY: error code u16 + error register u8 + 5 manufacturer bytes.
    pub const EMCY: usize = 8;
    /// Heartbeat: NMT state.
    pub const HEARTBEAT: usize = 1;
}

/// Joint velocity in TPDO1: 0.001 rad/s per bit (the drive's factor group scales it).
pub const VELOCITY_UNIT_RAD_S: f64 = 0.001;

/// NMT module-control commands.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum NmtCommand {
    /// To Operational (PDOs flow).
    Start,
    /// To Stopped.
    Stop,
    /// To Pre-operational.
    EnterPreOperational,
    /// Application reset.
    ResetNode,
    /// Communication reset.
    ResetCommunication,
}

impl NmtCommand {
    /// Wire byte.
    pub const fn code(self) -> u8 {
        match self {
            NmtCommand::Start => 0x01,
            NmtCommand::Stop => 0x02,
            NmtCommand::EnterPreOperational => 0x80,
            NmtCommand::ResetNode => 0x81,
            NmtCommand::ResetCommunication => 0x82,
        }
    }
    /// From the wire byte.
    pub const fn from_code(c: u8) -> Option<Self> {
        match c {
            0x01 => Some(NmtCommand::Start),
            0x02 => Some(NmtCommand::Stop),
            0x80 => Some(NmtCommand::EnterPreOperational),
            0x81 => Some(NmtCommand::ResetNode),
            0x82 => Some(NmtCommand::ResetCommunication),
            _ => None,
        }
    }
}

/// NMT states a heartbeat reports.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum NmtState {
    /// Boot-up message (sent once after reset).
    BootUp,
    /// Stopped.
    Stopped,
    /// Operational.
    Operational,
    /// Pre-operational.
    #[default]
    PreOperational,
}

impl NmtState {
    /// Wire byte.
    pub const fn code(self) -> u8 {
        match self {
            NmtState::BootUp => 0x00,
            NmtState::Stopped => 0x04,
            NmtState::Operational => 0x05,
            NmtState::PreOperational => 0x7F,
        }
    }
    /// From the wire byte.
    pub const fn from_code(c: u8) -> Option<Self> {
        match c {
            0x00 => Some(NmtState::BootUp),
            0x04 => Some(NmtState::Stopped),
            0x05 => Some(NmtState::Operational),
            0x7F => Some(NmtState::PreOperational),
            _ => None,
        }
    }
}

/// RPDO1: what the master commands each cycle.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Rpdo1 {
    /// Controlword (0x6040).
    pub controlword: u16,
    /// Target position in encoder counts (0x607A).
    pub target_position: i32,
}

/// TPDO1: what each drive answers a SYNC with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Tpdo1 {
    /// Statusword (0x6041); bits 8, 14, 15 echo the SYNC counter mod 8.
    pub statusword: u16,
    /// Actual position in encoder counts (0x6064).
    pub position: i32,
    /// Actual joint velocity, [`VELOCITY_UNIT_RAD_S`] per bit, saturated to i16.
    pub velocity: i16,
}

/// EMCY: error code (CiA 301/402 tables), error register (0x1001), manufacturer bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Emcy {
    /// Error code; 0x0000 means "error reset / no error".
    pub error_code: u16,
    /// Error register 0x1001.
    pub error_register: u8,
    /// Manufacturer-specific bytes.
    pub manufacturer: [u8; 5],
}

/// One decoded frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Message {
    /// NMT module control; `node == 0` addresses every node.
    Nmt {
        /// Command.
        command: NmtCommand,
        /// Target node, 0 = all.
        node: u8,
    },
    /// SYNC with the optional CiA 301 counter (1..=240).
    Sync {
        /// Counter, `None` for a zero-length SYNC.
        counter: Option<u8>,
    },
    /// Emergency from `node`.
    Emcy {
        /// Sender.
        node: u8,
        /// Content.
        emcy: Emcy,
    },
    /// Master -> drive process data.
    Rpdo1 {
        /// Receiver.
        node: u8,
        /// Content.
        pdo: Rpdo1,
    },
    /// Drive -> master process data.
    Tpdo1 {
        /// Sender.
        node: u8,
        /// Content.
        pdo: Tpdo1,
    },
    /// Heartbeat of `node`.
    Heartbeat {
        /// Sender.
        node: u8,
        /// Its NMT state.
        state: NmtState,
    },
}

/// Why a frame could not be decoded (or a message not encoded).
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum CodecError {
    /// The identifier is none of the frames this protocol uses.
    #[error("unknown CAN identifier {0:#05x}")]
    UnknownId(u32),
    /// The payload length does not match the frame's layout.
    #[error("frame {id:#05x} has {got} bytes, expected {expected}")]
    WrongLength {
        /// Identifier.
        id: u32,
        /// Layout length.
        expected: u8,
        /// Received length.
        got: u8,
    },
    /// An NMT command or heartbeat state byte that CiA 301 does not define.
    #[error("frame {id:#05x} carries the undefined code {code:#04x}")]
    BadCode {
        /// Identifier.
        id: u32,
        /// The byte.
        code: u8,
    },
    /// A node id outside 1..=127 (0 only for NMT broadcast).
    #[error("node id {0} outside 1..=127")]
    BadNode(u8),
    /// The SYNC counter outside 1..=240.
    #[error("SYNC counter {0} outside 1..=240")]
    BadSyncCounter(u8),
}

fn expect_len(f: &CanFrame, expected: usize) -> Result<(), CodecError> {
    if f.len as usize != expected {
        return Err(CodecError::WrongLength {
            id: f.id,
            expected: expected as u8,
            got: f.len,
        });
    }
    Ok(())
}

/// Decodes a received frame.
pub fn decode(f: &CanFrame) -> Result<Message, CodecError> {
    let node = (f.id & 0x7F) as u8;
    let base = f.id & !0x7F;
    let d = &f.data;
    if f.id > 0x7FF {
        return Err(CodecError::UnknownId(f.id));
    }
    match (base, node) {
        (cob::NMT, 0) => {
            expect_len(f, len::NMT)?;
            let command = NmtCommand::from_code(d[0]).ok_or(CodecError::BadCode {
                id: f.id,
                code: d[0],
            })?;
            if d[1] > 127 {
                return Err(CodecError::BadNode(d[1]));
            }
            Ok(Message::Nmt {
                command,
                node: d[1],
            })
        }
        (cob::SYNC, 0) => match f.len {
            0 => Ok(Message::Sync { counter: None }),
            1 if (1..=240).contains(&d[0]) => Ok(Message::Sync {
                counter: Some(d[0]),
            }),
            1 => Err(CodecError::BadSyncCounter(d[0])),
            got => Err(CodecError::WrongLength {
                id: f.id,
                expected: 1,
                got,
            }),
        },
        (cob::EMCY, 1..) => {
            expect_len(f, len::EMCY)?;
            let mut manufacturer = [0u8; 5];
            manufacturer.copy_from_slice(&d[3..8]);
            Ok(Message::Emcy {
                node,
                emcy: Emcy {
                    error_code: u16::from_le_bytes([d[0], d[1]]),
                    error_register: d[2],
                    manufacturer,
                },
            })
        }
        (cob::TPDO1, 1..) => {
            expect_len(f, len::TPDO1)?;
            Ok(Message::Tpdo1 {
                node,
                pdo: Tpdo1 {
                    statusword: u16::from_le_bytes([d[0], d[1]]),
                    position: i32::from_le_bytes([d[2], d[3], d[4], d[5]]),
                    velocity: i16::from_le_bytes([d[6], d[7]]),
                },
            })
        }
        (cob::RPDO1, 1..) => {
            expect_len(f, len::RPDO1)?;
            Ok(Message::Rpdo1 {
                node,
                pdo: Rpdo1 {
                    controlword: u16::from_le_bytes([d[0], d[1]]),
                    target_position: i32::from_le_bytes([d[2], d[3], d[4], d[5]]),
                },
            })
        }
        (cob::HEARTBEAT, 1..) => {
            expect_len(f, len::HEARTBEAT)?;
            let state = NmtState::from_code(d[0]).ok_or(CodecError::BadCode {
                id: f.id,
                code: d[0],
            })?;
            Ok(Message::Heartbeat { node, state })
        }
        _ => Err(CodecError::UnknownId(f.id)),
    }
}

fn check_node(node: u8) -> Result<u32, CodecError> {
    if (1..=127).contains(&node) {
        Ok(node as u32)
    } else {
        Err(CodecError::BadNode(node))
    }
}

fn frame(id: u32, payload: &[u8], fd: bool) -> CanFrame {
    match CanFrame::new(id, payload, fd) {
        Ok(f) => f,
        // Ids are < 0x800 and payloads <= 8 bytes by construction of every caller here.
        Err(FrameError::IdTooLarge(_)) | Err(FrameError::TooLong { .. }) => CanFrame::EMPTY,
    }
}

/// Encodes `msg`; `fd` selects the CAN FD frame format (same layout, see the module doc of
/// [`super`]).
pub fn encode(msg: &Message, fd: bool) -> Result<CanFrame, CodecError> {
    Ok(match *msg {
        Message::Nmt { command, node } => {
            if node > 127 {
                return Err(CodecError::BadNode(node));
            }
            frame(cob::NMT, &[command.code(), node], fd)
        }
        Message::Sync { counter: None } => frame(cob::SYNC, &[], fd),
        Message::Sync { counter: Some(c) } => {
            if !(1..=240).contains(&c) {
                return Err(CodecError::BadSyncCounter(c));
            }
            frame(cob::SYNC, &[c], fd)
        }
        Message::Emcy { node, emcy } => {
            let n = check_node(node)?;
            let c = emcy.error_code.to_le_bytes();
            let m = emcy.manufacturer;
            frame(
                cob::EMCY + n,
                &[
                    c[0],
                    c[1],
                    emcy.error_register,
                    m[0],
                    m[1],
                    m[2],
                    m[3],
                    m[4],
                ],
                fd,
            )
        }
        Message::Tpdo1 { node, pdo } => {
            let n = check_node(node)?;
            let s = pdo.statusword.to_le_bytes();
            let p = pdo.position.to_le_bytes();
            let v = pdo.velocity.to_le_bytes();
            frame(
                cob::TPDO1 + n,
                &[s[0], s[1], p[0], p[1], p[2], p[3], v[0], v[1]],
                fd,
            )
        }
        Message::Rpdo1 { node, pdo } => {
            let n = check_node(node)?;
            let c = pdo.controlword.to_le_bytes();
            let p = pdo.target_position.to_le_bytes();
            frame(cob::RPDO1 + n, &[c[0], c[1], p[0], p[1], p[2], p[3]], fd)
        }
        Message::Heartbeat { node, state } => {
            let n = check_node(node)?;
            frame(cob::HEARTBEAT + n, &[state.code()], fd)
        }
    })
}

/// The next SYNC counter after `c` (1..=240, CiA 301 object 0x1019 = 240).
pub const fn next_sync_counter(c: u8) -> u8 {
    if c >= 240 || c == 0 {
        1
    } else {
        c + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn every_message() -> Vec<Message> {
        let mut v = vec![
            Message::Sync { counter: None },
            Message::Sync { counter: Some(1) },
            Message::Sync { counter: Some(240) },
        ];
        for command in [
            NmtCommand::Start,
            NmtCommand::Stop,
            NmtCommand::EnterPreOperational,
            NmtCommand::ResetNode,
            NmtCommand::ResetCommunication,
        ] {
            v.push(Message::Nmt { command, node: 0 });
            v.push(Message::Nmt { command, node: 127 });
        }
        for node in [1u8, 17, 127] {
            v.push(Message::Rpdo1 {
                node,
                pdo: Rpdo1 {
                    controlword: 0x000F,
                    target_position: -123_456_789,
                },
            });
            v.push(Message::Tpdo1 {
                node,
                pdo: Tpdo1 {
                    statusword: 0xC137,
                    position: i32::MIN,
                    velocity: -32768,
                },
            });
            v.push(Message::Emcy {
                node,
                emcy: Emcy {
                    error_code: 0x8611,
                    error_register: 0x81,
                    manufacturer: [1, 2, 3, 4, 5],
                },
            });
            for state in [
                NmtState::BootUp,
                NmtState::Stopped,
                NmtState::Operational,
                NmtState::PreOperational,
            ] {
                v.push(Message::Heartbeat { node, state });
            }
        }
        v
    }

    #[test]
    fn every_message_round_trips_through_classical_and_fd_frames() {
        for m in every_message() {
            for fd in [false, true] {
                let f = encode(&m, fd).unwrap();
                assert_eq!(f.fd, fd);
                assert!(f.len <= 8);
                assert_eq!(decode(&f), Ok(m), "{f:?}");
            }
        }
    }

    #[test]
    fn pdo_bytes_are_little_endian_at_the_documented_offsets() {
        let f = encode(
            &Message::Tpdo1 {
                node: 5,
                pdo: Tpdo1 {
                    statusword: 0x1237,
                    position: 0x0A0B0C0D,
                    velocity: 0x0102,
                },
            },
            false,
        )
        .unwrap();
        assert_eq!(f.id, 0x185);
        assert_eq!(
            f.payload(),
            &[0x37, 0x12, 0x0D, 0x0C, 0x0B, 0x0A, 0x02, 0x01]
        );
        let r = encode(
            &Message::Rpdo1 {
                node: 5,
                pdo: Rpdo1 {
                    controlword: 0x000F,
                    target_position: -2,
                },
            },
            false,
        )
        .unwrap();
        assert_eq!(r.id, 0x205);
        assert_eq!(r.payload(), &[0x0F, 0x00, 0xFE, 0xFF, 0xFF, 0xFF]);
    }

    #[test]
    fn a_pdo_of_the_wrong_length_is_a_typed_error() {
        let f = CanFrame::new(0x185, &[0; 6], false).unwrap();
        assert_eq!(
            decode(&f),
            Err(CodecError::WrongLength {
                id: 0x185,
                expected: 8,
                got: 6
            })
        );
        let f = CanFrame::new(0x205, &[0; 8], false).unwrap();
        assert!(matches!(
            decode(&f),
            Err(CodecError::WrongLength {
                expected: 6,
                got: 8,
                ..
            })
        ));
        let f = CanFrame::new(0x705, &[], false).unwrap();
        assert!(matches!(decode(&f), Err(CodecError::WrongLength { .. })));
        let f = CanFrame::new(0x080, &[1, 2], false).unwrap();
        assert!(matches!(decode(&f), Err(CodecError::WrongLength { .. })));
    }

    #[test]
    fn identifiers_outside_the_connection_set_are_unknown() {
        for id in [
            0x001, 0x100, 0x281, 0x301, 0x581, 0x601, 0x7E5, 0x7FF, 0x800, 0x1234,
        ] {
            let mut f = CanFrame::new(0x001, &[0; 8], false).unwrap();
            f.id = id;
            assert_eq!(decode(&f), Err(CodecError::UnknownId(id)), "{id:#x}");
        }
    }

    #[test]
    fn undefined_nmt_and_heartbeat_codes_and_sync_counters_are_refused() {
        let f = CanFrame::new(0x000, &[0x03, 1], false).unwrap();
        assert_eq!(decode(&f), Err(CodecError::BadCode { id: 0, code: 3 }));
        let f = CanFrame::new(0x000, &[0x01, 200], false).unwrap();
        assert_eq!(decode(&f), Err(CodecError::BadNode(200)));
        let f = CanFrame::new(0x701, &[0x06], false).unwrap();
        assert_eq!(decode(&f), Err(CodecError::BadCode { id: 0x701, code: 6 }));
        let f = CanFrame::new(0x080, &[241], false).unwrap();
        assert_eq!(decode(&f), Err(CodecError::BadSyncCounter(241)));
        assert_eq!(
            encode(&Message::Sync { counter: Some(0) }, false),
            Err(CodecError::BadSyncCounter(0))
        );
        assert_eq!(
            encode(
                &Message::Heartbeat {
                    node: 0,
                    state: NmtState::Operational
                },
                false
            ),
            Err(CodecError::BadNode(0))
        );
    }

    #[test]
    fn the_sync_counter_wraps_from_240_to_1() {
        assert_eq!(next_sync_counter(1), 2);
        assert_eq!(next_sync_counter(239), 240);
        assert_eq!(next_sync_counter(240), 1);
        assert_eq!(next_sync_counter(0), 1);
    }
}
