//! One module per `rodyman` subcommand.
pub mod kin;
pub mod hwmap;
pub mod perceive;
pub mod plan;
pub mod stretch;
pub mod lutgen;
pub mod drives;
pub mod hil;
pub mod demo;
pub mod bench;
