//! The `rodyman` command-line tool and the offline/simulation pieces around the stack: LUT
//! generation, the dough plant, the drive emulator, benchmarks and the report.

pub mod bench;
pub mod cli;
pub mod cmd;
pub mod demo;
pub mod figures;
