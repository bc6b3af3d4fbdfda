//! Benchmark kinds of `rodyman bench`.
pub mod all;
pub mod clik;
pub mod ipc;
pub mod perception;
pub mod planner;
pub mod rt_loop;
pub mod sph;
pub mod stats;
