//! CAN for the RoDyMan drives: CANopen CiA 402 cyclic synchronous position (CSP) over SocketCAN
//! or a stand-in bus, the master state machine ([`DriveSet`]) the 1 kHz loop calls, and the drive
//! emulator used by tests and `rodyman drives`.
//!
//! Data flow: `rt_control` loop --q_cmd--> [`DriveSet::write`] --RPDO1 + SYNC--> bus --> drives
//! --TPDO1 / EMCY / heartbeat--> bus --> [`DriveSet::poll`] --> [`JointFeedback`] --> loop.
//!
//! # Protocol
//!
//! CiA 301 predefined connection set, 11-bit identifiers, little-endian fields. Node ids 1..=127
//! are per bus (the hardware map's `node_id`); the same layouts on every bus. The DBC
//! `hw_config/can/rodyman.dbc` ([`dbc::render`]) describes the same frames for candump/cantools.
//!
//! | frame | COB-ID | dir | bytes | content |
//! | --- | --- | --- | --- | --- |
//! | NMT | 0x000 | master -> all | 2 | command (0x01 start, 0x02 stop, 0x80 pre-op, 0x81 reset node, 0x82 reset comm), node (0 = all) |
//! | SYNC | 0x080 | master -> all | 1 | counter 1..=240 (CiA 301 0x1019 = 240), once per cycle per bus after the RPDOs |
//! | EMCY | 0x080 + node | drive -> master | 8 | error code u16 (0x0000 = error reset), error register u8, 5 manufacturer bytes |
//! | TPDO1 | 0x180 + node | drive -> master | 8 | statusword u16, actual position i32 (encoder counts, 0x6064), actual velocity i16 (joint side, 0.001 rad/s per bit) |
//! | RPDO1 | 0x200 + node | master -> drive | 6 | controlword u16, target position i32 (encoder counts, 0x607A) |
//! | heartbeat | 0x700 + node | drive -> master | 1 | NMT state (0x00 boot-up, 0x04 stopped, 0x05 operational, 0x7F pre-operational), every 100 ms |
//!
//! Cycle: the master sends RPDO1 to each drive then SYNC; each drive applies its target at the
//! SYNC and answers with TPDO1 (synchronous, transmission type 1). The statusword's
//! manufacturer-specific bits 8, 14 and 15 echo the SYNC counter mod 8, so the master knows which
//! SYNC a TPDO1 answers and detects late feedback exactly (0x1019's 240 is a multiple of 8, so the
//! echo stays continuous across the counter wrap).
//!
//! Counts and radians ([`hw_config::map::DriveConfig`]): `counts = round(sign * gear_ratio *
//! counts_per_rad * (q - offset))`. Velocity is reported at the joint in 0.001 rad/s (the drive's
//! factor group scales it), range +-32.767 rad/s.
//!
//! CAN FD: on a bus with `fd = true` the same frames are sent as FD frames with bit-rate switch
//! (same identifiers, same lengths, all of them valid FD lengths), so one DBC decodes both. The
//! bus-load model of `hw_config::map` counts exactly these frames (RPDO 6 bytes, TPDO 8 bytes, one
//! SYNC per cycle).
//!
//! State machine (CiA 402): Not Ready to Switch On -> Switch On Disabled -(shutdown 0x06)->
//! Ready to Switch On -(switch on 0x07)-> Switched On -(enable operation 0x0F)-> Operation
//! Enabled; quick stop 0x02 -> Quick Stop Active (option code 6: ramp and hold); disable voltage
//! 0x00 -> Switch On Disabled; any fault -> Fault Reaction Active -> Fault; fault reset (rising
//! edge of bit 7, 0x80) -> Switch On Disabled. See [`cia402`].

pub mod cia402;
pub mod codec;
pub mod dbc;
pub mod drive_set;
pub mod emulator;
pub mod frame;
pub mod transport;

pub use cia402::Cia402State;
pub use drive_set::{
    BusStats, DriveError, DriveFault, DriveFaultKind, DriveSet, DriveSetLimits, EnableProgress,
    JointFeedback, JOINTS,
};
pub use frame::{CanFrame, CanTransport, FrameError, TransportError};
pub use transport::{
    AnyTransport, MemoryBus, MemoryEndpoint, OpenError, ShmBus, SocketCanTransport, TransportKind,
};

#[cfg(test)]
mod tests;
