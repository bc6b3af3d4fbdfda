//! SPH dough simulator of the LUT generator and the dough plant (DESIGN.md section 8).
pub mod kernel;
pub mod sph;
