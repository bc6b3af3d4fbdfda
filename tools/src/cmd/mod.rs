//! One module per `rodyman` subcommand.
pub mod bench;
pub mod can_up;
pub mod check_system;
pub mod demo;
pub mod drives;
pub mod hil;
pub mod hwmap;
pub mod kin;
pub mod lutgen;
pub mod perceive;
pub mod plan;
pub mod plant;
pub mod stretch;
pub mod up;
