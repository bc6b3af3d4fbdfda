//! rt_control: RoDyMan's real-time layer (DESIGN.md sections 3 to 5).
//!
//! ```text
//! planner --ToolPath--> [node: 1 kHz loop thread] --ring--> [publisher thread] --RobotState/
//!                          |  controller: safety, modes,         RtStats/FaultReport-->
//!                          |    ToolPath ring, clik (bimanual CLIK), neck (camera pointing)
//!                          v
//!                       hardware::Drives (CANopen DriveSet over can transports, or a test double)
//! ```
//!
//! Everything the loop thread runs each cycle is real-time safe: fixed-size data, no
//! allocation, no lock, no blocking call, no panic (proven for allocation by
//! `tests/no_alloc.rs`). It only polls iceoryx2's `receive()`; what it publishes goes through
//! [`ring`]'s lock-free ring to a publisher thread ([`node::run_publisher`]), because an
//! iceoryx2 0.10 loan allocates. Logging from the loop goes through [`log`]'s ring the same way.

pub mod can;
pub mod clik;
pub mod controller;
pub mod hardware;
pub mod limits;
pub mod log;
pub mod neck;
pub mod node;
pub mod rig;
pub mod ring;
pub mod rt;
