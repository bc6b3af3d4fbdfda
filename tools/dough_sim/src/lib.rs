//! SPH dough simulator of the LUT generator and the dough plant (DESIGN.md section 8; chapter
//! sections 9.5.4 and 9.8.2).
//!
//! Place in the data flow: offline, `rodyman lutgen` calls [`lutgen::run_shard`] to simulate every
//! (state, action) of the action grid and writes the planner's LUT; in simulation, the dough plant
//! calls [`transition::simulate_transition`] for each pass the robot makes.
//!
//! - [`sph`]: the solver. 3-D SPH, cubic spline kernel with a support of four particle radii,
//!   neighbour search by counting sort on a uniform grid, rayon across cores with fixed-order
//!   reductions (bit-identical results for any thread count), IISPH pressure (Ihmsen et al.
//!   2014), implicit viscosity (Morris Laplacian, preconditioned CG: stable at 250 Pa s with
//!   millisecond steps), optional regularised Bingham yield stress, analytic walls (plate,
//!   rolling pin as a rolling rigid cylinder, squeeze plates) with Akinci-style pressure
//!   mirroring and a no-slip friction term;
//! - [`transition`]: one pass of the pin plus the rest time, and the dough state of the result;
//! - [`scenario`]: the TOML scenario (dough, solver, pin, LUT grid) and eq. 9.11's similarity;
//! - [`lutgen`]: state discovery, shards, checkpoint and resume;
//! - [`validate`]: the four theory cases; [`figure`]: PNG top and side views.
//!
//! Why not salva3d: its viscosity models (DFSPH viscosity, XSPH, artificial) are not an implicit
//! Laplacian solve, its DFSPH viscosity has no wall term (so no plate friction, which the squeeze,
//! slump and calendering cases need), it has no yield stress and no kinematic rolling cylinder;
//! at 250 Pa s with millisecond steps the explicit and strain-iteration models are not the
//! solver the chapter (IISPH) or DESIGN.md section 8 ask for.
//!
//! Known limit (measured by `validate`; coarse | fine level). The pressure solve follows the
//! viscosity solve (the usual splitting). With `dt nu / spacing^2` near 100, as here, the
//! projection does not see the viscosity: pressure-driven flow meets a resistance of order
//! `rho spacing^2 / dt` instead of the viscous one, and the Stefan squeeze force comes out 94 % |
//! 94 % too small, while the gravity slump (3 % | 3.5 %) and the calendering exit thickness
//! (9 % | 1.7 %) are within their limits. The volume after a pass and the rest, from the median
//! particle density, is within 0.02 % | 0.1 % (limit 1 %); during the pass the stretched dough
//! expands by up to 20 % | 18 % by that measure (IISPH clamps pressure at zero, so nothing
//! resists tension) and closes up within the rest. The option `stokes_iterations` (default 0)
//! couples pressure and viscosity by Uzawa iterations with a viscosity-scaled pressure update:
//! with 5 per step the squeeze force is within 8 % | 23 %, but the calendered sheet comes out
//! 27 % | 16.5 % thin and the rested volume 16 % | 12 % large (the loop meets its compression
//! tolerance after two iterations, so 10 or 20 change nothing), and it is not the default. Solving pressure before viscosity instead gave a third of the squeeze force and lost
//! 11 % of the volume. A converged coupled Stokes solve is the fix and is not done.
pub mod figure;
pub mod kernel;
pub mod lutgen;
pub mod scenario;
pub mod sph;
pub mod transition;
pub mod validate;
