//! One module per `rodyman` subcommand.
pub mod kin;
pub mod hwmap;
pub mod perceive;
pub mod plant;
pub mod plan;
pub mod stretch;
pub mod lutgen;
pub mod drives;
pub mod hil;
pub mod demo;
pub mod bench;
pub mod can_up;
pub mod check_system;
