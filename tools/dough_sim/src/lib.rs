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
//! Two solvers (measured by `validate`; coarse | fine level).
//!
//! - Split (the defaults; the first shipped LUT was made with it): implicit viscosity, then
//!   IISPH. With `dt nu / spacing^2` near 100, as here, the projection does not see the
//!   viscosity: pressure-driven flow meets a resistance of order `rho spacing^2 / dt` instead of
//!   the viscous one, and the Stefan squeeze force comes out 90 % | 94 % too small. The gravity
//!   slump (3 % | 3.5 %), the calendering exit and the rested volume (0.02 % | 0.1 %) are within
//!   their limits, but during a pass the stretched dough opens up by up to 20 % (IISPH clamps
//!   pressure at zero, so nothing resists tension) and closes again within the rest.
//! - Coupled ([`sph::SolverParams::coupled`], the shipped LUT's): Uzawa iterations between the
//!   viscous solve and a pressure update of the Stokes Schur complement's scale (`mu div u`).
//!   The pressure is two-sided inside the dough and zero on its free surface
//!   ([`sph::Sim::surface_metric`]), a wall pushes but never pulls, a wall's mirrored pressure
//!   has the weight 2 under which a uniform pressure leaves the layer next to it in balance
//!   (`wall_pressure_factor`), and each inner viscous solve stops at 1e-3 (inexact Uzawa). All
//!   four cases pass: volume 0.06 % | 0.01 % (0.14 % at worst during the pass), Stefan
//!   0.5 % | 2.2 %, slump 9.3 % | 7.7 %, calendering 5.2 % | 2.8 % under Middleman's
//!   lubrication theory for the case's strip and pin. A transition costs about 2.4 times the
//!   split solver's.

pub mod figure;
pub mod kernel;
pub mod lutgen;
pub mod scenario;
pub mod sph;
pub mod transition;
pub mod validate;
