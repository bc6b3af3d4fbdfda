//! rt_control: RoDyMan's real-time layer (DESIGN.md sections 3 to 5).
//!
//! ```text
//! planner --ToolPath--> [node: 1 kHz loop thread] --RobotState/RtStats/FaultReport-->
//!                          |  controller: safety, modes, ToolPath ring
//!                          |    clik (bimanual CLIK) + neck (camera pointing) + limits
//!                          v
//!                       hardware::Drives (CANopen DriveSet over can transports, or a test double)
//! ```
//!
//! Everything reachable from [`controller::Controller::update`] is real-time safe: fixed-size
//! data, no allocation, no lock, no blocking call, no panic (proven for allocation by
//! `tests/no_alloc.rs`). Logging from the loop goes through [`log`]'s lock-free ring.

pub mod can;
pub mod clik;
pub mod controller;
pub mod hardware;
pub mod limits;
pub mod log;
pub mod neck;
pub mod node;
pub mod rig;
pub mod rt;
