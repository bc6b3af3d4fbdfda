//! SPH dough simulator of the LUT generator and the dough plant (DESIGN.md section 8).
pub mod figure;
pub mod kernel;
pub mod lutgen;
pub mod scenario;
pub mod sph;
pub mod transition;
