//! Benchmark kinds of `rodyman bench`.
pub mod clik;
pub mod rt_loop;
pub mod ipc;
pub mod all;
pub mod stats;
pub mod sph;
