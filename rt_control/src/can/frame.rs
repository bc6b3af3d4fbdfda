//! The CAN frame as the rest of the stack sees it, and the transport error type.
//!
//! One plain `Copy` struct for classical and FD frames, so that transports, the codec, the drive
//! emulator and the 1 kHz loop pass frames by value without allocating. Only 11-bit identifiers:
//! CANopen's predefined connection set needs no more.

use core::fmt;

/// Largest payload of a CAN FD frame.
pub const CAN_MAX_DATA: usize = 64;
/// Largest payload of a classical CAN frame.
pub const CAN_CLASSIC_MAX_DATA: usize = 8;
/// Largest 11-bit identifier.
pub const CAN_MAX_STD_ID: u32 = 0x7FF;

/// One CAN data frame (classical or FD), 11-bit identifier.
#[derive(Clone, Copy, PartialEq, Eq)]
pub struct CanFrame {
    /// 11-bit identifier.
    pub id: u32,
    /// Bytes used in `data`.
    pub len: u8,
    /// Payload; bytes past `len` are zero.
    pub data: [u8; CAN_MAX_DATA],
    /// True for a CAN FD frame (sent with bit-rate switch where the bus has a data bit rate).
    pub fd: bool,
}

/// Why a [`CanFrame`] could not be built.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// Identifier above 0x7FF.
    #[error("CAN identifier {0:#x} does not fit 11 bits")]
    IdTooLarge(u32),
    /// Payload longer than the frame kind allows (8 classical, 64 FD).
    #[error("payload of {len} bytes does not fit a {kind} frame")]
    TooLong {
        /// Bytes requested.
        len: usize,
        /// "classical" or "FD".
        kind: &'static str,
    },
}

impl CanFrame {
    /// An empty classical frame with identifier 0.
    pub const EMPTY: CanFrame = CanFrame {
        id: 0,
        len: 0,
        data: [0; CAN_MAX_DATA],
        fd: false,
    };

    /// A classical frame (`fd == false`) or an FD frame carrying `payload`.
    ///
    /// FD payloads are not padded here: the transport rounds the length up to the next valid
    /// FD length (12, 16, 20, 24, 32, 48, 64) when it must.
    pub fn new(id: u32, payload: &[u8], fd: bool) -> Result<Self, FrameError> {
        if id > CAN_MAX_STD_ID {
            return Err(FrameError::IdTooLarge(id));
        }
        let max = if fd {
            CAN_MAX_DATA
        } else {
            CAN_CLASSIC_MAX_DATA
        };
        if payload.len() > max {
            return Err(FrameError::TooLong {
                len: payload.len(),
                kind: if fd { "FD" } else { "classical" },
            });
        }
        let mut data = [0u8; CAN_MAX_DATA];
        data[..payload.len()].copy_from_slice(payload);
        Ok(CanFrame {
            id,
            len: payload.len() as u8,
            data,
            fd,
        })
    }

    /// The used part of the payload.
    pub fn payload(&self) -> &[u8] {
        &self.data[..(self.len as usize).min(CAN_MAX_DATA)]
    }
}

impl Default for CanFrame {
    fn default() -> Self {
        CanFrame::EMPTY
    }
}

impl fmt::Debug for CanFrame {
    // candump-like: `181 [8] 27 06 ...`, only the used bytes.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{:03X} {}[{}]",
            self.id,
            if self.fd { "FD " } else { "" },
            self.len
        )?;
        for b in self.payload() {
            write!(f, " {b:02X}")?;
        }
        Ok(())
    }
}

/// Smallest valid CAN FD data length not below `len` (FD lengths jump above 8 bytes).
pub const fn fd_padded_len(len: usize) -> usize {
    match len {
        0..=8 => len,
        9..=12 => 12,
        13..=16 => 16,
        17..=20 => 20,
        21..=24 => 24,
        25..=32 => 32,
        33..=48 => 48,
        _ => 64,
    }
}

/// What a non-blocking transport operation can report. Small and `Copy` so that the 1 kHz loop
/// can keep, count and forward it without allocation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum TransportError {
    /// The transmit queue is full (ENOBUFS / EAGAIN on a socket, a full ring in memory): the frame
    /// was not sent. On a healthy bus this means the bus is overloaded or nobody acknowledges.
    #[error("transmit queue full")]
    BufferFull,
    /// The controller reported bus-off (error frame), or the interface is down.
    #[error("bus off or interface down")]
    BusOff,
    /// An FD frame on a transport opened for classical CAN only.
    #[error("CAN FD frame on a classical-CAN transport")]
    FdNotEnabled,
    /// The frame cannot be represented on the wire (bad id or length).
    #[error("malformed frame")]
    Malformed,
    /// The shared-memory stand-in's iceoryx2 port failed.
    #[error("shared-memory bus port failed")]
    Ipc,
    /// Any other operating-system error, with its errno.
    #[error("I/O error (errno {0})")]
    Io(i32),
}

/// A CAN bus endpoint: non-blocking send and receive of [`CanFrame`]s.
///
/// Both calls must return at once (real-time safe: no allocation, no blocking, no lock). Whether
/// an endpoint receives its own frames depends on the medium: SocketCAN does not echo them by
/// default and the in-process and shared-memory stand-ins skip them, so no implementation does.
pub trait CanTransport {
    /// Queues `frame` for transmission; `Err(BufferFull)` when it cannot be queued now.
    fn send(&mut self, frame: &CanFrame) -> Result<(), TransportError>;
    /// The next received frame, `Ok(None)` when none is waiting.
    fn recv(&mut self) -> Result<Option<CanFrame>, TransportError>;
    /// The bus or interface name, for logs and reports.
    fn name(&self) -> &str;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_frame_keeps_its_payload_and_zero_fills_the_rest() {
        let f = CanFrame::new(0x181, &[1, 2, 3], false).unwrap();
        assert_eq!(f.payload(), &[1, 2, 3]);
        assert!(f.data[3..].iter().all(|&b| b == 0));
    }

    #[test]
    fn an_identifier_above_11_bits_is_refused() {
        assert_eq!(
            CanFrame::new(0x800, &[], false),
            Err(FrameError::IdTooLarge(0x800))
        );
    }

    #[test]
    fn a_classical_frame_refuses_nine_bytes_and_an_fd_frame_takes_them() {
        assert!(matches!(
            CanFrame::new(0x10, &[0; 9], false),
            Err(FrameError::TooLong { len: 9, .. })
        ));
        assert_eq!(CanFrame::new(0x10, &[0; 9], true).unwrap().len, 9);
        assert!(CanFrame::new(0x10, &[0; 65], true).is_err());
    }

    #[test]
    fn fd_lengths_round_up_to_the_next_valid_data_length_code() {
        let cases = [
            (0, 0),
            (8, 8),
            (9, 12),
            (12, 12),
            (13, 16),
            (21, 24),
            (33, 48),
            (49, 64),
            (64, 64),
        ];
        for (len, padded) in cases {
            assert_eq!(fd_padded_len(len), padded, "len {len}");
        }
    }
}
