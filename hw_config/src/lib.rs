//! RoDyMan's description and configuration: the URDF, the hardware map (buses, drives, gains),
//! plate and camera geometry, the dough state convention, validation, and kinematic chains.
//!
//! This is the bottom layer of the workspace next to `ipc_schema`: every process reads its
//! configuration through here, so a value has one definition and one validation.

pub mod cli;
pub mod dough;
pub mod error;
pub mod kinematics;
pub mod map;
pub mod model;
pub mod plate;
pub mod reach;

pub use error::ConfigError;
