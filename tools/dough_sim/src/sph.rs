//! The SPH solver: neighbour search on a uniform grid, implicit viscosity, IISPH pressure, and
//! analytic walls (plate, rolling pin, squeeze plates). One [`Sim::step`] advances the dough by
//! one CFL-bounded time step; [`crate::transition`] drives it through a rolling-pin pass.
//!
//! Per step (semi-implicit splitting, Ihmsen et al. 2014 section 3):
//! 1. neighbours: counting sort of particles into cells of the support radius, fixed-stride lists;
//! 2. density: kernel sum plus the walls' half-space integrals ([`crate::kernel::WallTables`]);
//! 3. viscosity, implicit: `(I - dt nu L) v_adv = v + dt g`, `L` the Laplacian of Morris et al.
//!    1997 (symmetric, so conjugate gradient with a Jacobi preconditioner applies; the walls add a
//!    mirrored no-slip term scaled by the wall friction). Optional regularised Bingham yield
//!    stress: `mu_eff = min(mu + tau_y / max(gamma_dot, eps), mu_max)` from the last velocity;
//! 4. pressure, IISPH: relaxed Jacobi on `dt^2 sum m (a_i - a_j).gradW = rho0 - rho_adv`, the
//!    walls mirroring the particle's pressure (Akinci et al. 2012), clamped at zero (free surface),
//!    until the mean compression is below the tolerance;
//! 5. integration: `v = v_adv + dt a_p`, `x += dt v` (symplectic Euler).
//!
//! Determinism: every per-particle pass is independent of the others, neighbour lists are in a
//! fixed order, and every sum over particles is reduced in fixed chunks in a fixed order, so a run
//! gives the same bits whatever the number of rayon threads.

use nalgebra::Vector3;
use rayon::prelude::*;

use crate::kernel::{CubicKernel, WallTables};

type V3 = Vector3<f64>;

/// Most neighbours kept per particle (a particle at rest has about 33 with the support of two
/// spacings; the rest is margin for compression).
pub const MAX_NEIGHBOURS: usize = 96;
/// Half-size of the neighbour grid around the body's median, metres (the plate is 0.40 x 0.30 m).
const STRAY_REACH: f64 = 0.35;
/// Most walls a particle can be near at once (plate, pin, a second plate).
const MAX_WALLS: usize = 3;
/// Chunk of the fixed-order reductions.
const CHUNK: usize = 1024;

/// Most particles a simulation takes. A particle costs about 3.8 kB of solver state (its
/// neighbour list of [`MAX_NEIGHBOURS`] indices, kernel gradients and Laplacian weights, 3.5 kB,
/// plus positions, velocities, pressures and wall contacts) and some 0.5 kB more of per-step
/// temporaries, so 2 million take about 9 GB: comfortable on a 24 GB machine, and 100 times the
/// chapter's 1.25 mm ball (19 200 particles). 0.2 mm particles (4.7 million for the 300 cm^3
/// dough) asked for 10.8 GB in one allocation and aborted.
pub const MAX_PARTICLES: usize = 2_000_000;

/// Approximate solver memory per particle, bytes (see [`MAX_PARTICLES`]).
pub const BYTES_PER_PARTICLE: usize = 4300;

/// Physical and numerical parameters of the solver (SI units).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SolverParams {
    /// Particle radius; the lattice spacing is twice it and the support radius four times it.
    pub particle_radius: f64,
    /// Rest density rho0, kg/m^3.
    pub density: f64,
    /// Dynamic viscosity mu, Pa s.
    pub viscosity: f64,
    /// Bingham yield stress tau_y, Pa (0: Newtonian).
    pub yield_stress: f64,
    /// Cap of the effective viscosity of the regularised Bingham model, Pa s.
    pub max_viscosity: f64,
    /// Strain rate below which the Bingham term is regularised, 1/s.
    pub bingham_epsilon: f64,
    /// Gravity along -z, m/s^2.
    pub gravity: f64,
    /// Wall friction in [0, 1]: 0 free slip, 1 no slip (mirrored velocity).
    pub wall_friction: f64,
    /// CFL number: dt <= cfl * spacing / v_max.
    pub cfl: f64,
    /// Smallest time step, s.
    pub dt_min: f64,
    /// Largest time step, s.
    pub dt_max: f64,
    /// IISPH stops when the mean compression is below this fraction.
    pub pressure_tolerance: f64,
    /// IISPH iteration cap.
    pub pressure_max_iterations: usize,
    /// Conjugate gradient stops at this relative residual.
    pub viscosity_tolerance: f64,
    /// Conjugate gradient iteration cap.
    pub viscosity_max_iterations: usize,
    /// Uzawa iterations per step coupling pressure and viscosity (0: the plain splitting). Each
    /// iteration solves the viscous system with the current pressure force and raises the
    /// pressure by `mu * compression / dt`, the Stokes Schur complement's scale, so that
    /// pressure-driven flow meets the viscous resistance; IISPH then removes what compression is
    /// left. Costs one viscous solve per iteration.
    pub stokes_iterations: usize,
    /// Weight of a wall's mirrored pressure in the pressure force (Akinci mirroring, the wall
    /// taking the particle's pressure): 2 is the symmetric pair formula with `p_wall = p_i`, under
    /// which a uniform pressure pushes a particle next to a wall as much away from it as the
    /// fluid pushes it toward it, and the wall force is the pressure integral; 1, the shipped
    /// LUT's setting, leaves half of that push to the density error and the safety projection,
    /// and the force on a wall reads 75 to 85 % of the pressure on it.
    pub wall_pressure_factor: f64,
}

impl Default for SolverParams {
    /// The chapter's dough (section 9.8.2, DESIGN.md section 8): 1.25 mm particles, 1276 kg/m^3,
    /// 250 Pa s, Newtonian, no-slip plate.
    fn default() -> Self {
        SolverParams {
            particle_radius: 1.25e-3,
            density: 1276.0,
            viscosity: 250.0,
            yield_stress: 0.0,
            max_viscosity: 25_000.0,
            bingham_epsilon: 1e-3,
            gravity: 9.81,
            wall_friction: 1.0,
            cfl: 0.4,
            dt_min: 1e-5,
            dt_max: 8e-3,
            pressure_tolerance: 1e-3,
            pressure_max_iterations: 100,
            viscosity_tolerance: 1e-5,
            viscosity_max_iterations: 400,
            stokes_iterations: 0,
            wall_pressure_factor: 1.0,
        }
    }
}

/// Errors of a solver set-up.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolverError {
    /// A parameter out of its range.
    #[error("solver parameter `{name}` = {value} is out of range ({why})")]
    BadParam {
        /// Parameter.
        name: &'static str,
        /// Value.
        value: f64,
        /// Range.
        why: &'static str,
    },
    /// No particles.
    #[error("the dough has no particles (shape smaller than one particle?)")]
    NoParticles,
    /// More particles than [`MAX_PARTICLES`], refused before anything is allocated.
    #[error(
        "{what}: more than the limit of {limit} particles (about {BYTES_PER_PARTICLE} bytes of \
         solver memory each); use larger particles"
    )]
    TooManyParticles {
        /// Which input and value (e.g. the spacing and the dough volume).
        what: String,
        /// Estimated particle count (volume / spacing^3; may be infinite).
        estimate: f64,
        /// [`MAX_PARTICLES`].
        limit: usize,
    },
    /// The state diverged (NaN or particles flying off).
    #[error("the simulation diverged at t = {time:.4} s ({what})")]
    Diverged {
        /// Simulated time.
        time: f64,
        /// What was seen.
        what: &'static str,
    },
}

impl SolverParams {
    /// The coupled solver: 40 Uzawa iterations per step (a step's loop stops on the pressure
    /// tolerance, typically after 10 to 20), the momentum-consistent wall pressure, and inner
    /// viscous solves stopped at a relative residual of 1e-3. It is the setting that passes all
    /// four validation cases (`validate`); it costs about 2.4 times the split solver per
    /// transition (`bench sph`, one run: 11.9 s against 5.0 s for an 8 mm pass over the 3 mm
    /// ball on 2 cores of a loaded VM).
    pub fn coupled() -> Self {
        SolverParams::default().with_coupling()
    }

    /// These settings with the coupled pressure solve of [`SolverParams::coupled`] (the Uzawa
    /// iterations, the wall pressure weight and the inner solves' tolerance); everything else
    /// as it was.
    pub fn with_coupling(self) -> Self {
        SolverParams {
            stokes_iterations: 40,
            wall_pressure_factor: 2.0,
            // Inexact Uzawa: the outer loop corrects what a loose inner viscous solve leaves,
            // so solving each one to 1e-5 (the split solver's setting) buys nothing. At 1e-3 a
            // transition is 2.4 times faster and the four validation cases move by under 2
            // points (calendering 3.7 -> 5.2 % at the coarse level).
            viscosity_tolerance: 1e-3,
            ..self
        }
    }

    /// These settings with the split solve of [`SolverParams::default`] instead (no Uzawa
    /// iterations, weight 1 walls, tight inner solves): the undo of
    /// [`SolverParams::with_coupling`], for baselines.
    pub fn without_coupling(self) -> Self {
        let plain = SolverParams::default();
        SolverParams {
            stokes_iterations: plain.stokes_iterations,
            wall_pressure_factor: plain.wall_pressure_factor,
            viscosity_tolerance: plain.viscosity_tolerance,
            ..self
        }
    }

    /// Checks ranges.
    pub fn validate(&self) -> Result<(), SolverError> {
        let pos = |name: &'static str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(SolverError::BadParam {
                    name,
                    value: v,
                    why: "finite and > 0",
                })
            }
        };
        let nonneg = |name: &'static str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(SolverError::BadParam {
                    name,
                    value: v,
                    why: "finite and >= 0",
                })
            }
        };
        pos("particle_radius", self.particle_radius)?;
        pos("density", self.density)?;
        pos("viscosity", self.viscosity)?;
        nonneg("yield_stress", self.yield_stress)?;
        pos("max_viscosity", self.max_viscosity)?;
        pos("bingham_epsilon", self.bingham_epsilon)?;
        nonneg("gravity", self.gravity)?;
        pos("cfl", self.cfl)?;
        if self.cfl > 1.0 {
            return Err(SolverError::BadParam {
                name: "cfl",
                value: self.cfl,
                why: "<= 1: a particle may not cross more than a spacing per step",
            });
        }
        pos("dt_min", self.dt_min)?;
        pos("dt_max", self.dt_max)?;
        pos("pressure_tolerance", self.pressure_tolerance)?;
        pos("viscosity_tolerance", self.viscosity_tolerance)?;
        if !(0.0..=1.0).contains(&self.wall_friction) {
            return Err(SolverError::BadParam {
                name: "wall_friction",
                value: self.wall_friction,
                why: "in [0, 1]",
            });
        }
        if !(1.0..=2.0).contains(&self.wall_pressure_factor) {
            return Err(SolverError::BadParam {
                name: "wall_pressure_factor",
                value: self.wall_pressure_factor,
                why: "in [1, 2]",
            });
        }
        if self.dt_min > self.dt_max {
            return Err(SolverError::BadParam {
                name: "dt_min",
                value: self.dt_min,
                why: "<= dt_max",
            });
        }
        if self.pressure_max_iterations == 0 || self.viscosity_max_iterations == 0 {
            return Err(SolverError::BadParam {
                name: "max_iterations",
                value: 0.0,
                why: ">= 1",
            });
        }
        Ok(())
    }

    /// Lattice spacing (twice the particle radius).
    pub fn spacing(&self) -> f64 {
        2.0 * self.particle_radius
    }
}

/// A rigid wall seen by the particles through its signed distance.
#[derive(Debug, Clone, PartialEq)]
pub enum Wall {
    /// The half-space behind a plane; `normal` points into the fluid.
    Plane {
        /// A point of the plane.
        point: V3,
        /// Unit normal toward the fluid.
        normal: V3,
        /// Velocity of the plane.
        velocity: V3,
    },
    /// A solid cylinder (the rolling pin), infinitely long along `axis`.
    Cylinder {
        /// A point of the axis.
        center: V3,
        /// Unit axis.
        axis: V3,
        /// Radius.
        radius: f64,
        /// Velocity of the axis.
        velocity: V3,
        /// Angular velocity about the axis, rad/s (the pin rolls when it equals speed / radius).
        spin: f64,
    },
}

impl Wall {
    /// Signed distance from `x` (positive outside the solid), the unit normal toward the fluid,
    /// and the wall's velocity at the closest point.
    #[inline]
    pub fn query(&self, x: &V3) -> (f64, V3, V3) {
        match self {
            Wall::Plane {
                point,
                normal,
                velocity,
            } => ((x - point).dot(normal), *normal, *velocity),
            Wall::Cylinder {
                center,
                axis,
                radius,
                velocity,
                spin,
            } => {
                let r = x - center;
                let radial = r - axis * r.dot(axis);
                let len = radial.norm();
                let n = if len > 1e-12 {
                    radial / len
                } else {
                    V3::new(0.0, 0.0, 1.0)
                };
                let v = velocity + axis.cross(&n) * (spin * radius);
                (len - radius, n, v)
            }
        }
    }

    /// Moves the wall by its velocity for `dt`.
    pub fn advance(&mut self, dt: f64) {
        match self {
            Wall::Plane {
                point, velocity, ..
            } => *point += *velocity * dt,
            Wall::Cylinder {
                center, velocity, ..
            } => *center += *velocity * dt,
        }
    }

    /// Speed at which the wall's surface moves (its translation; a cylinder's spin moves its
    /// points along the surface, not the surface).
    pub fn translation_speed(&self) -> f64 {
        match self {
            Wall::Plane { velocity, .. } | Wall::Cylinder { velocity, .. } => velocity.norm(),
        }
    }

    /// Speed of the fastest point of the wall that can touch the fluid.
    pub fn max_speed(&self) -> f64 {
        match self {
            Wall::Plane { velocity, .. } => velocity.norm(),
            Wall::Cylinder {
                velocity,
                spin,
                radius,
                ..
            } => velocity.norm() + (spin * radius).abs(),
        }
    }
}

/// Counters of the work done, for benchmarks and logs.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct SimStats {
    /// Time steps taken.
    pub steps: u64,
    /// Sum over steps of the particle count (particle-steps).
    pub particle_steps: u64,
    /// IISPH iterations, all steps.
    pub pressure_iterations: u64,
    /// Conjugate gradient iterations, all steps.
    pub viscosity_iterations: u64,
    /// Steps whose pressure solve hit the iteration cap.
    pub pressure_unconverged: u64,
    /// Steps whose viscosity solve hit the iteration cap.
    pub viscosity_unconverged: u64,
    /// Uzawa iterations, all steps (zero without the coupling).
    pub stokes_iterations: u64,
    /// Steps whose Uzawa loop hit `stokes_iterations` before its residual met the tolerance.
    pub stokes_unconverged: u64,
    /// Largest mean compression left by a pressure solve.
    pub max_density_error: f64,
    /// Particles pushed back out of a wall by the safety projection.
    pub wall_projections: u64,
    /// Neighbours dropped because a list was full.
    pub neighbour_overflows: u64,
    /// Largest particle speed at the end of any step (m/s): a viscous dough pressed by a pin
    /// moving at u never gets far above u, so this is how a caller sees a blow-up before the
    /// positions stop being finite.
    pub max_speed: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct WallHit {
    d: f64,
    n: V3,
    v: V3,
}

/// The particle dough and its walls.
#[derive(Debug, Clone)]
pub struct Sim {
    /// Parameters.
    pub params: SolverParams,
    kernel: CubicKernel,
    tables: WallTables,
    /// Mass of one particle in the SPH sums, kg: the dough's mass per particle times the lattice
    /// normalisation (so that a particle inside a cubic lattice of the spacing reads rho0).
    pub mass: f64,
    /// Total dough mass, kg.
    pub mass_total: f64,
    /// Positions.
    pub x: Vec<V3>,
    /// Velocities.
    pub v: Vec<V3>,
    /// Pressures (kept as the next solve's warm start).
    pub p: Vec<f64>,
    /// Pressures of the Uzawa coupling (zero unless `stokes_iterations > 0`).
    pub p_stokes: Vec<f64>,
    /// Densities of the last step.
    pub rho: Vec<f64>,
    /// The walls.
    pub walls: Vec<Wall>,
    /// Simulated time, s.
    pub time: f64,
    /// Work counters.
    pub stats: SimStats,
    // Scratch, sized once per particle count.
    nb_count: Vec<u16>,
    nb_j: Vec<u32>,
    nb_grad: Vec<V3>,
    nb_lap: Vec<f64>,
    hits: Vec<[WallHit; MAX_WALLS]>,
    hit_count: Vec<u8>,
    mu: Vec<f64>,
}

/// `surface_metric` above which a particle is on the free surface: interior and plate particles
/// of a lattice read below 0.25, surface ones 0.7 and more.
const SURFACE_METRIC: f64 = 0.5;

/// Gauge pressure of vacuum, Pa: the most tension the Uzawa pressure may carry.
const VACUUM_PRESSURE: f64 = 101_325.0;

/// Fixed-order sum of `f(i)` over `0..n` (deterministic whatever the thread count).
fn det_sum(n: usize, f: impl Fn(usize) -> f64 + Sync) -> f64 {
    let parts: Vec<f64> = (0..n.div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| {
            let lo = c * CHUNK;
            let hi = (lo + CHUNK).min(n);
            (lo..hi).map(&f).sum::<f64>()
        })
        .collect();
    parts.iter().sum()
}

impl Sim {
    /// A dough of particles at `positions`, at rest, with total `mass_total` kg, and `walls`.
    pub fn new(
        params: SolverParams,
        positions: Vec<V3>,
        mass_total: f64,
        walls: Vec<Wall>,
    ) -> Result<Sim, SolverError> {
        params.validate()?;
        if positions.is_empty() {
            return Err(SolverError::NoParticles);
        }
        let n = positions.len();
        if n > MAX_PARTICLES {
            return Err(SolverError::TooManyParticles {
                what: format!("a dough of {n} particles"),
                estimate: n as f64,
                limit: MAX_PARTICLES,
            });
        }
        let h = 2.0 * params.spacing();
        let kernel = CubicKernel::new(h);
        let tables = WallTables::new(&kernel);
        let s = params.spacing();
        let reach = (h / s).ceil() as i64;
        let mut lattice_sum = 0.0;
        for i in -reach..=reach {
            for j in -reach..=reach {
                for k in -reach..=reach {
                    lattice_sum += kernel.w(s * ((i * i + j * j + k * k) as f64).sqrt());
                }
            }
        }
        let kappa = 1.0 / (s * s * s * lattice_sum);
        let mut sim = Sim {
            kernel,
            tables,
            mass: kappa * mass_total / n as f64,
            mass_total,
            v: vec![V3::zeros(); n],
            p: vec![0.0; n],
            p_stokes: vec![0.0; n],
            rho: vec![params.density; n],
            x: positions,
            walls,
            time: 0.0,
            stats: SimStats::default(),
            nb_count: vec![0; n],
            nb_j: vec![0; n * MAX_NEIGHBOURS],
            nb_grad: vec![V3::zeros(); n * MAX_NEIGHBOURS],
            nb_lap: vec![0.0; n * MAX_NEIGHBOURS],
            hits: vec![[WallHit::default(); MAX_WALLS]; n],
            hit_count: vec![0; n],
            mu: vec![params.viscosity; n],
            params,
        };
        sim.update_neighbours();
        sim.update_density();
        Ok(sim)
    }

    /// Particle count.
    pub fn len(&self) -> usize {
        self.x.len()
    }

    /// Whether there are no particles (never true for a built simulation).
    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    /// Support radius of the kernel.
    pub fn support(&self) -> f64 {
        self.kernel.h
    }

    /// Volume of the dough at rest density (mass / rho0): what incompressibility preserves.
    pub fn rest_volume(&self) -> f64 {
        self.mass_total / self.params.density
    }

    /// Volume measured from the densities: total mass over the mean density of the denser half
    /// of the particles. Free-surface particles miss neighbours and read low whatever the
    /// compression, so they are left out; in a body a few particles thick the denser half is its
    /// interior, which is where compression shows.
    pub fn measured_volume(&self) -> f64 {
        let mut r = self.rho.clone();
        r.sort_by(f64::total_cmp);
        let upper = &r[r.len() / 2..];
        let mean = upper.iter().sum::<f64>() / upper.len() as f64;
        self.rest_volume() * self.params.density / mean
    }

    /// Volume measured from the densities: total mass over the median particle density.
    /// Incompressibility is about the density of the dough's interior, and the median reads it
    /// as long as fewer than half the particles sit in the two layers whose sums are off by
    /// construction: the free surface, whose kernel sums miss neighbours (low, 0.6-0.85 rho0),
    /// and the layer on the plate, whose wall term reads a lattice up to 4 % high. Unlike the
    /// colour volume it does not depend on where the free surface is drawn: over a second of
    /// rest after a pass, at a constant median density, the colour volume of the same dough
    /// drifted by 3 % as its rough surface settled (`lutgen validate`'s volume case).
    pub fn median_density_volume(&self) -> f64 {
        let mut r: Vec<f64> = self.rho.iter().copied().filter(|v| v.is_finite()).collect();
        if r.is_empty() {
            return f64::NAN;
        }
        let m = r.len() / 2;
        let (_, median, _) = r.select_nth_unstable_by(m, |a, b| a.total_cmp(b));
        self.mass_total / *median
    }

    /// Volume of the dough as the region where the SPH colour field
    /// `c(x) = sum_j (m_j / rho0) W(x - x_j) + sum_walls phi(d)` is at least one half, counted on
    /// voxels of `voxel` metres. Independent of the particles' own density estimates: a flat free
    /// surface of a lattice puts `c = 1/2` half a spacing beyond the last particle layer, where the
    /// continuum body ends, and a compressed body covers less space.
    pub fn colour_volume(&self, voxel: f64) -> f64 {
        let h = self.kernel.h;
        // Voxels span the body, not the strays (as the neighbour grid does): a particle thrown
        // far off made the grid ask for terabytes and abort the process. A stray alone cannot
        // reach c = 1/2 (its own peak is V W(0), about 0.3), so leaving it out changes nothing.
        let mid = self.median_position();
        let near = |x: &&V3| (*x - mid).amax() <= STRAY_REACH;
        let (mut lo, mut hi) = (V3::repeat(f64::INFINITY), V3::repeat(f64::NEG_INFINITY));
        for x in self.x.iter().filter(near) {
            lo = lo.inf(x);
            hi = hi.sup(x);
        }
        lo -= V3::repeat(h);
        hi += V3::repeat(h);
        let dims = ((hi - lo) / voxel).map(|d| d.ceil() as usize);
        let (nx, ny, nz) = (dims.x, dims.y, dims.z);
        let vol = self.mass / self.params.density;
        let mut c = vec![0.0f64; nx * ny * nz];
        let reach = (h / voxel).ceil() as i64;
        for x in self.x.iter().filter(near) {
            let ci = ((x - lo) / voxel).map(|v| v.floor() as i64);
            for dk in -reach..=reach {
                let k = ci.z + dk;
                if k < 0 || k >= nz as i64 {
                    continue;
                }
                for dj in -reach..=reach {
                    let j = ci.y + dj;
                    if j < 0 || j >= ny as i64 {
                        continue;
                    }
                    for di in -reach..=reach {
                        let i = ci.x + di;
                        if i < 0 || i >= nx as i64 {
                            continue;
                        }
                        let p =
                            lo + V3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * voxel;
                        let w = self.kernel.w((p - x).norm());
                        if w > 0.0 {
                            c[(k as usize * ny + j as usize) * nx + i as usize] += vol * w;
                        }
                    }
                }
            }
        }
        let mut count = 0usize;
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    let p = lo + V3::new(i as f64 + 0.5, j as f64 + 0.5, k as f64 + 0.5) * voxel;
                    // Only the fluid side of the walls counts.
                    let mut inside_wall = false;
                    let mut cw = 0.0;
                    for w in &self.walls {
                        let (d, _, _) = w.query(&p);
                        if d < 0.0 {
                            inside_wall = true;
                        }
                        cw += self.tables.phi(d);
                    }
                    let v = c[(k * ny + j) * nx + i];
                    if !inside_wall && v > 0.0 && v + cw >= 0.5 {
                        count += 1;
                    }
                }
            }
        }
        count as f64 * voxel * voxel * voxel
    }

    /// Per-axis median of the particle positions (robust centre of the body).
    fn median_position(&self) -> V3 {
        let mut c = V3::zeros();
        let mut buf: Vec<f64> = Vec::with_capacity(self.x.len());
        for axis in 0..3 {
            buf.clear();
            buf.extend(self.x.iter().map(|p| p[axis]).filter(|v| v.is_finite()));
            if buf.is_empty() {
                continue;
            }
            let m = buf.len() / 2;
            let (_, v, _) = buf.select_nth_unstable_by(m, |a, b| a.total_cmp(b));
            c[axis] = *v;
        }
        c
    }

    fn update_neighbours(&mut self) {
        let n = self.len();
        let h = self.kernel.h;
        let (mut lo, mut hi) = (V3::repeat(f64::INFINITY), V3::repeat(f64::NEG_INFINITY));
        for x in &self.x {
            lo = lo.inf(x);
            hi = hi.sup(x);
        }
        // The dense grid spans the body, not the strays: one particle thrown a metre off made the
        // grid millions of cells, cleared every step (minutes per transition). Particles outside
        // the box are clamped into its border cells, which keeps the search exact: clamping is
        // monotone, so two particles within h of each other still land in the same or adjacent
        // cells, and the distance test below does the rest.
        let reach = V3::repeat(STRAY_REACH);
        let mid = self.median_position();
        lo = lo.sup(&(mid - reach));
        hi = hi.inf(&(mid + reach)).sup(&lo);
        let dims = ((hi - lo) / h).map(|d| d.floor() as usize + 1);
        let cell_of = |x: &V3| -> [usize; 3] {
            let c = (x - lo) / h;
            [
                (c.x.floor() as usize).min(dims.x - 1),
                (c.y.floor() as usize).min(dims.y - 1),
                (c.z.floor() as usize).min(dims.z - 1),
            ]
        };
        let lin = |c: [usize; 3]| (c[2] * dims.y + c[1]) * dims.x + c[0];
        let ncell = dims.x * dims.y * dims.z;
        // Counting sort of particle indices by cell.
        let mut start = vec![0u32; ncell + 1];
        let cells: Vec<usize> = self.x.iter().map(|x| lin(cell_of(x))).collect();
        for &c in &cells {
            start[c + 1] += 1;
        }
        for c in 0..ncell {
            start[c + 1] += start[c];
        }
        let mut fill = start.clone();
        let mut sorted = vec![0u32; n];
        for (i, &c) in cells.iter().enumerate() {
            sorted[fill[c] as usize] = i as u32;
            fill[c] += 1;
        }
        let kernel = self.kernel;
        let eta2 = 0.01 * h * h;
        let x = &self.x;
        let overflow: u64 = self
            .nb_count
            .par_iter_mut()
            .zip(self.nb_j.par_chunks_mut(MAX_NEIGHBOURS))
            .zip(self.nb_grad.par_chunks_mut(MAX_NEIGHBOURS))
            .zip(self.nb_lap.par_chunks_mut(MAX_NEIGHBOURS))
            .enumerate()
            .map(|(i, (((cnt, js), gs), ls))| {
                let xi = x[i];
                let c = cell_of(&xi);
                let mut k = 0usize;
                let mut over = 0u64;
                for dz in -1i64..=1 {
                    let cz = c[2] as i64 + dz;
                    if cz < 0 || cz >= dims.z as i64 {
                        continue;
                    }
                    for dy in -1i64..=1 {
                        let cy = c[1] as i64 + dy;
                        if cy < 0 || cy >= dims.y as i64 {
                            continue;
                        }
                        for dx in -1i64..=1 {
                            let cx = c[0] as i64 + dx;
                            if cx < 0 || cx >= dims.x as i64 {
                                continue;
                            }
                            let cl = lin([cx as usize, cy as usize, cz as usize]);
                            for &j in &sorted[start[cl] as usize..start[cl + 1] as usize] {
                                if j as usize == i {
                                    continue;
                                }
                                let r = xi - x[j as usize];
                                let d2 = r.norm_squared();
                                if d2 >= h * h {
                                    continue;
                                }
                                if k == MAX_NEIGHBOURS {
                                    over += 1;
                                    continue;
                                }
                                let d = d2.sqrt();
                                let dw = kernel.dw(d);
                                js[k] = j;
                                gs[k] = if d > 1e-12 { r * (dw / d) } else { V3::zeros() };
                                ls[k] = 2.0 * (-d * dw) / (d2 + eta2);
                                k += 1;
                            }
                        }
                    }
                }
                *cnt = k as u16;
                over
            })
            .sum();
        self.stats.neighbour_overflows += overflow;
        // Walls within the support.
        let walls = &self.walls;
        self.hits
            .par_iter_mut()
            .zip(self.hit_count.par_iter_mut())
            .enumerate()
            .for_each(|(i, (hs, hc))| {
                let mut k = 0;
                for w in walls {
                    let (d, nrm, vw) = w.query(&x[i]);
                    if d < h && k < MAX_WALLS {
                        hs[k] = WallHit { d, n: nrm, v: vw };
                        k += 1;
                    }
                }
                *hc = k as u8;
            });
    }

    fn update_density(&mut self) {
        let m = self.mass;
        let rho0 = self.params.density;
        let w0 = self.kernel.w(0.0);
        let kernel = self.kernel;
        let (x, nb_count, nb_j, hits, hit_count, tables) = (
            &self.x,
            &self.nb_count,
            &self.nb_j,
            &self.hits,
            &self.hit_count,
            &self.tables,
        );
        self.rho.par_iter_mut().enumerate().for_each(|(i, r)| {
            let mut s = m * w0;
            let base = i * MAX_NEIGHBOURS;
            for k in 0..nb_count[i] as usize {
                let j = nb_j[base + k] as usize;
                s += m * kernel.w((x[i] - x[j]).norm());
            }
            for hh in &hits[i][..hit_count[i] as usize] {
                s += rho0 * tables.phi(hh.d);
            }
            *r = s;
        });
    }

    /// The particle speed below which a fraction `q` (0..=1) of the particles move (m/s).
    pub fn speed_quantile(&self, q: f64) -> f64 {
        let mut speeds: Vec<f64> = self.v.iter().map(|v| v.norm()).collect();
        if speeds.is_empty() {
            return 0.0;
        }
        let k = ((speeds.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
        *speeds.select_nth_unstable_by(k, f64::total_cmp).1
    }

    /// Time step for the current velocities (CFL on the particles and on the wall velocities
    /// where particles touch a wall: the top of a rolling pin moves at twice its speed but never
    /// touches the dough, so it must not shrink the step), within the bounds.
    ///
    /// A wall not yet touching the dough counts too when it could reach it within one longest
    /// step: when any particle is closer than the support plus the wall's travel in `dt_max`,
    /// the wall's translation speed (what moves its surface; a spin does not) enters the CFL
    /// bound, so the wall moves at most `cfl` spacings per step while near (under half the
    /// support), and a wall further off cannot reach the support in one step. Counting only the
    /// walls within the support let a pin faster than `support / dt_max` jump into the dough
    /// before contact was seen.
    pub fn next_dt(&self) -> f64 {
        let vmax = self
            .v
            .iter()
            .map(|v| v.norm_squared())
            .fold(0.0f64, f64::max)
            .sqrt();
        let wmax = self
            .hits
            .iter()
            .zip(&self.hit_count)
            .flat_map(|(h, &c)| h[..c as usize].iter().map(|h| h.v.norm()))
            .fold(0.0, f64::max);
        let approach = self
            .walls
            .iter()
            .map(|w| {
                let speed = w.translation_speed();
                if speed == 0.0 {
                    return 0.0;
                }
                let reach = self.kernel.h + speed * self.params.dt_max;
                let near = self.x.par_iter().any(|x| w.query(x).0 < reach);
                if near {
                    speed
                } else {
                    0.0
                }
            })
            .fold(0.0, f64::max);
        let vm = vmax.max(wmax).max(approach);
        let dt = if vm > 0.0 {
            self.params.cfl * self.params.spacing() / vm
        } else {
            self.params.dt_max
        };
        dt.clamp(self.params.dt_min, self.params.dt_max)
    }

    fn update_viscosity(&mut self) {
        let p = &self.params;
        let nu_mu = p.viscosity;
        if p.yield_stress <= 0.0 {
            self.mu.iter_mut().for_each(|m| *m = nu_mu);
            return;
        }
        let vol = self.mass / p.density;
        let (v, nb_count, nb_j, nb_grad) = (&self.v, &self.nb_count, &self.nb_j, &self.nb_grad);
        let (tau, eps, cap) = (p.yield_stress, p.bingham_epsilon, p.max_viscosity);
        self.mu.par_iter_mut().enumerate().for_each(|(i, mu)| {
            let base = i * MAX_NEIGHBOURS;
            let mut g = nalgebra::Matrix3::<f64>::zeros();
            for k in 0..nb_count[i] as usize {
                let j = nb_j[base + k] as usize;
                g += (v[j] - v[i]) * nb_grad[base + k].transpose() * vol;
            }
            let d = (g + g.transpose()) * 0.5;
            let gamma = (2.0 * d.component_mul(&d).sum()).sqrt();
            *mu = (nu_mu + tau / gamma.max(eps)).min(cap);
        });
    }

    /// Advances by one time step; returns the step taken.
    pub fn step(&mut self) -> Result<f64, SolverError> {
        let dt = self.next_dt();
        self.step_dt(dt)?;
        Ok(dt)
    }

    /// Advances by exactly `dt`.
    pub fn step_dt(&mut self, dt: f64) -> Result<(), SolverError> {
        self.update_neighbours();
        self.update_density();
        self.update_viscosity();
        // Viscosity first, pressure last (Ihmsen et al. 2014): the velocity that moves the
        // particles is divergence-free, so the volume is kept. See the crate docs for what this
        // splitting costs in pressure-driven flow at dt nu / spacing^2 >> 1.
        let g = V3::new(0.0, 0.0, -self.params.gravity * dt);
        let vin = std::mem::take(&mut self.v);
        let vadv = if self.params.stokes_iterations > 0 {
            self.solve_stokes(dt, &vin, g)
        } else {
            self.solve_viscosity(dt, &vin, g, None)
        };
        self.v = self.solve_pressure(dt, vadv);
        let (v, walls) = (&mut self.v, &self.walls);
        let dmin = 0.25 * self.params.spacing();
        // The projection count and the largest speed squared the step ends with, in one pass.
        let (projections, vmax2) = self
            .x
            .par_iter_mut()
            .zip(v.par_iter_mut())
            .map(|(x, v)| {
                *x += *v * dt;
                let mut c = 0;
                for w in walls {
                    let (d, n, vw) = w.query(x);
                    if d < dmin {
                        *x += n * (dmin - d);
                        let vn = (*v - vw).dot(&n);
                        if vn < 0.0 {
                            *v -= n * vn;
                        }
                        c += 1;
                    }
                }
                (c, v.norm_squared())
            })
            .reduce(|| (0u64, 0.0f64), |a, b| (a.0 + b.0, a.1.max(b.1)));
        self.stats.wall_projections += projections;
        self.stats.max_speed = self.stats.max_speed.max(vmax2.sqrt());
        for w in &mut self.walls {
            w.advance(dt);
        }
        self.time += dt;
        self.stats.steps += 1;
        self.stats.particle_steps += self.len() as u64;
        if self.x.iter().any(|x| !x.iter().all(|c| c.is_finite())) {
            return Err(SolverError::Diverged {
                time: self.time,
                what: "non-finite position",
            });
        }
        Ok(())
    }

    /// Implicit viscosity: solves `(I - dt nu L) v_adv = v + dt g` by preconditioned CG.
    fn solve_viscosity(&mut self, dt: f64, vin: &[V3], dv: V3, x0: Option<&[V3]>) -> Vec<V3> {
        let n = self.len();
        let p = &self.params;
        let vol = self.mass / p.density;
        let rho0 = p.density;
        let wall_k = 2.0 * p.wall_friction;
        let (mu, nb_count, nb_j, hits, hit_count, tables) = (
            &self.mu,
            &self.nb_count,
            &self.nb_j,
            &self.hits,
            &self.hit_count,
            &self.tables,
        );
        // Off-diagonal coefficients dt nu_ij V c_ij, the diagonal and the right-hand side.
        let mut coef = vec![0.0; n * MAX_NEIGHBOURS];
        coef.par_chunks_mut(MAX_NEIGHBOURS)
            .enumerate()
            .for_each(|(i, cs)| {
                let base = i * MAX_NEIGHBOURS;
                for k in 0..nb_count[i] as usize {
                    let j = nb_j[base + k] as usize;
                    let nu = 0.5 * (mu[i] + mu[j]) / rho0;
                    cs[k] = dt * nu * vol * self.nb_lap[base + k];
                }
            });
        let (diag, b): (Vec<f64>, Vec<V3>) = (0..n)
            .into_par_iter()
            .map(|i| {
                let base = i * MAX_NEIGHBOURS;
                let mut dg = 1.0;
                for k in 0..nb_count[i] as usize {
                    dg += coef[base + k];
                }
                let mut rhs = vin[i] + dv;
                let nu_i = mu[i] / rho0;
                for hh in &hits[i][..hit_count[i] as usize] {
                    let c = dt * nu_i * wall_k * tables.visc(hh.d);
                    dg += c;
                    rhs += hh.v * c;
                }
                (dg, rhs)
            })
            .unzip();
        let apply = |x: &[V3], out: &mut [V3]| {
            out.par_iter_mut().enumerate().for_each(|(i, o)| {
                let base = i * MAX_NEIGHBOURS;
                let mut s = x[i] * diag[i];
                for k in 0..nb_count[i] as usize {
                    s -= x[nb_j[base + k] as usize] * coef[base + k];
                }
                *o = s;
            });
        };
        // Warm start from the explicit prediction.
        let mut x: Vec<V3> = match x0 {
            Some(x0) => x0.to_vec(),
            None => b.clone(),
        };
        let mut ax = vec![V3::zeros(); n];
        apply(&x, &mut ax);
        let mut r: Vec<V3> = b.par_iter().zip(&ax).map(|(b, a)| b - a).collect();
        let bnorm = det_sum(n, |i| b[i].norm_squared()).sqrt().max(1e-30);
        let mut z: Vec<V3> = r.par_iter().zip(&diag).map(|(r, d)| r / *d).collect();
        let mut pdir = z.clone();
        let mut rz = det_sum(n, |i| r[i].dot(&z[i]));
        let mut it = 0;
        let tol = p.viscosity_tolerance;
        let mut converged = det_sum(n, |i| r[i].norm_squared()).sqrt() <= tol * bnorm;
        while !converged && it < p.viscosity_max_iterations {
            apply(&pdir, &mut ax);
            let pap = det_sum(n, |i| pdir[i].dot(&ax[i]));
            if pap <= 0.0 {
                break;
            }
            let alpha = rz / pap;
            x.par_iter_mut()
                .zip(r.par_iter_mut())
                .zip(pdir.par_iter().zip(ax.par_iter()))
                .for_each(|((x, r), (pd, a))| {
                    *x += pd * alpha;
                    *r -= a * alpha;
                });
            it += 1;
            if det_sum(n, |i| r[i].norm_squared()).sqrt() <= tol * bnorm {
                converged = true;
                break;
            }
            z.par_iter_mut()
                .zip(r.par_iter().zip(diag.par_iter()))
                .for_each(|(z, (r, d))| *z = r / *d);
            let rz_new = det_sum(n, |i| r[i].dot(&z[i]));
            let beta = rz_new / rz;
            rz = rz_new;
            pdir.par_iter_mut()
                .zip(z.par_iter())
                .for_each(|(pd, z)| *pd = z + *pd * beta);
        }
        self.stats.viscosity_iterations += it as u64;
        if !converged {
            self.stats.viscosity_unconverged += 1;
        }
        x
    }

    /// Pressure accelerations of the pressures `p` (pairs and walls, Akinci mirroring).
    fn pressure_acc(&self, p: &[f64]) -> Vec<V3> {
        let gamma = self.params.wall_pressure_factor;
        let m = self.mass;
        let rho0 = self.params.density;
        let (rho, nb_count, nb_j, nb_grad, hits, hit_count, tables) = (
            &self.rho,
            &self.nb_count,
            &self.nb_j,
            &self.nb_grad,
            &self.hits,
            &self.hit_count,
            &self.tables,
        );
        (0..self.len())
            .into_par_iter()
            .map(|i| {
                let base = i * MAX_NEIGHBOURS;
                let pi = p[i] / (rho[i] * rho[i]);
                let mut s = V3::zeros();
                for hh in &hits[i][..hit_count[i] as usize] {
                    // A wall pushes and never pulls: the dough's tension stops at a wall, or
                    // the dough behind the pin would stick to it and ride round on it.
                    s += hh.n * (tables.grad(hh.d) * rho0 * gamma * pi.max(0.0));
                }
                for k in 0..nb_count[i] as usize {
                    let j = nb_j[base + k] as usize;
                    s -= nb_grad[base + k] * (m * (pi + p[j] / (rho[j] * rho[j])));
                }
                s
            })
            .collect()
    }

    /// Density each particle would reach moving with `u` for `dt`.
    fn predicted_density(&self, dt: f64, u: &[V3]) -> Vec<f64> {
        let m = self.mass;
        let rho0 = self.params.density;
        let (rho, nb_count, nb_j, nb_grad, hits, hit_count, tables) = (
            &self.rho,
            &self.nb_count,
            &self.nb_j,
            &self.nb_grad,
            &self.hits,
            &self.hit_count,
            &self.tables,
        );
        (0..self.len())
            .into_par_iter()
            .map(|i| {
                let base = i * MAX_NEIGHBOURS;
                let mut div = 0.0;
                for hh in &hits[i][..hit_count[i] as usize] {
                    div += rho0 * (u[i] - hh.v).dot(&(-hh.n * tables.grad(hh.d)));
                }
                for k in 0..nb_count[i] as usize {
                    let j = nb_j[base + k] as usize;
                    div += m * (u[i] - u[j]).dot(&nb_grad[base + k]);
                }
                rho[i] + dt * div
            })
            .collect()
    }

    /// `h |grad rho| / rho0` at each particle, walls included (their mirrored volume fills the
    /// kernel as the density sum does): about zero inside the dough and on the plate, of order
    /// one where the kernel reaches past a free surface.
    pub fn surface_metric(&self) -> Vec<f64> {
        let m = self.mass;
        let rho0 = self.params.density;
        let h = self.kernel.h;
        let (nb_count, nb_grad, hits, hit_count, tables) = (
            &self.nb_count,
            &self.nb_grad,
            &self.hits,
            &self.hit_count,
            &self.tables,
        );
        (0..self.len())
            .into_par_iter()
            .map(|i| {
                let base = i * MAX_NEIGHBOURS;
                let mut g = V3::zeros();
                for k in 0..nb_count[i] as usize {
                    g += nb_grad[base + k] * m;
                }
                for hh in &hits[i][..hit_count[i] as usize] {
                    g -= hh.n * (rho0 * tables.grad(hh.d));
                }
                h * g.norm() / rho0
            })
            .collect()
    }

    /// Uzawa coupling of pressure and implicit viscosity (see `stokes_iterations`).
    fn solve_stokes(&mut self, dt: f64, vin: &[V3], dv: V3) -> Vec<V3> {
        let rho0 = self.params.density;
        let n = self.len();
        // Warm start from the last step: the pressure of a slow viscous flow changes little
        // between steps, and a few iterations per step then track it.
        let mut p = std::mem::take(&mut self.p_stokes);
        let mut u: Option<Vec<V3>> = None;
        let mut converged = false;
        // The free surface is the pressure's Dirichlet boundary (p = 0). Inside, the pressure
        // is two-sided: a stretched liquid carries tension (down to vacuum), and clamping it at
        // zero, as IISPH does, lets the dough open up under the pin and lets a pressure left
        // from the pin decay only by blowing the dough up (16 % of volume after the rest).
        let surface: Vec<bool> = self
            .surface_metric()
            .iter()
            .map(|&g| g > SURFACE_METRIC)
            .collect();
        for it in 0..self.params.stokes_iterations {
            let ap = self.pressure_acc(&p);
            let rhs: Vec<V3> = vin.iter().zip(&ap).map(|(v, a)| v + a * dt).collect();
            let next = self.solve_viscosity(dt, &rhs, dv, u.as_deref());
            let rp = self.predicted_density(dt, &next);
            let err = det_sum(n, |i| {
                if surface[i] {
                    0.0
                } else {
                    (rp[i] - rho0).abs()
                }
            }) / (n as f64 * rho0);
            let mu = &self.mu;
            p.par_iter_mut().enumerate().for_each(|(i, pi)| {
                *pi = if surface[i] {
                    0.0
                } else {
                    (*pi + mu[i] * (rp[i] - rho0) / (rho0 * dt)).max(-VACUUM_PRESSURE)
                };
            });
            u = Some(next);
            self.stats.stokes_iterations += 1;
            if err <= self.params.pressure_tolerance && it >= 1 {
                converged = true;
                break;
            }
        }
        if !converged {
            self.stats.stokes_unconverged += 1;
        }
        self.p_stokes = p;
        u.unwrap_or_else(|| vin.to_vec())
    }

    /// IISPH: pressures that make the predicted density the rest density; returns the new
    /// velocities.
    fn solve_pressure(&mut self, dt: f64, vadv: Vec<V3>) -> Vec<V3> {
        let gamma = self.params.wall_pressure_factor;
        let n = self.len();
        let m = self.mass;
        let rho0 = self.params.density;
        let dt2 = dt * dt;
        let omega = 0.5;
        let (rho, nb_count, nb_j, nb_grad, hits, hit_count, tables) = (
            &self.rho,
            &self.nb_count,
            &self.nb_j,
            &self.nb_grad,
            &self.hits,
            &self.hit_count,
            &self.tables,
        );
        // Wall gradient g_i (points into the walls), advected density, diagonal a_ii.
        let pre: Vec<(V3, f64, f64)> = (0..n)
            .into_par_iter()
            .map(|i| {
                let base = i * MAX_NEIGHBOURS;
                let mut gw = V3::zeros();
                let mut div = 0.0;
                for hh in &hits[i][..hit_count[i] as usize] {
                    let gi = -hh.n * tables.grad(hh.d);
                    gw += gi;
                    div += rho0 * (vadv[i] - hh.v).dot(&gi);
                }
                let mut gsum = V3::zeros();
                let mut g2 = 0.0;
                for k in 0..nb_count[i] as usize {
                    let j = nb_j[base + k] as usize;
                    let gr = nb_grad[base + k];
                    gsum += gr;
                    g2 += gr.norm_squared();
                    div += m * (vadv[i] - vadv[j]).dot(&gr);
                }
                // The diagonal of the density change in p_i: the wall weight enters the force
                // (gamma) but not the density sum.
                let big_g = gsum * m + gw * rho0;
                let big_g_force = gsum * m + gw * (rho0 * gamma);
                let aii = -dt2 * (big_g_force.dot(&big_g) + m * m * g2) / (rho[i] * rho[i]);
                (gw, rho[i] + dt * div, aii)
            })
            .collect();
        let mut p: Vec<f64> = self.p.iter().map(|p| 0.5 * p).collect();
        let mut acc = vec![V3::zeros(); n];
        let compute_acc = |p: &[f64], acc: &mut [V3]| {
            acc.par_iter_mut().enumerate().for_each(|(i, a)| {
                let base = i * MAX_NEIGHBOURS;
                let pi = p[i] / (rho[i] * rho[i]);
                let mut s = -pre[i].0 * (rho0 * gamma * pi);
                for k in 0..nb_count[i] as usize {
                    let j = nb_j[base + k] as usize;
                    s -= nb_grad[base + k] * (m * (pi + p[j] / (rho[j] * rho[j])));
                }
                *a = s;
            });
        };
        let mut it = 0;
        let mut err = f64::INFINITY;
        let tol = self.params.pressure_tolerance;
        while it < self.params.pressure_max_iterations {
            compute_acc(&p, &mut acc);
            let acc_r = &acc;
            let ap: Vec<f64> = (0..n)
                .into_par_iter()
                .map(|i| {
                    let base = i * MAX_NEIGHBOURS;
                    let mut s = rho0 * acc_r[i].dot(&pre[i].0);
                    for k in 0..nb_count[i] as usize {
                        let j = nb_j[base + k] as usize;
                        s += m * (acc_r[i] - acc_r[j]).dot(&nb_grad[base + k]);
                    }
                    dt2 * s
                })
                .collect();
            err = det_sum(n, |i| (pre[i].1 + ap[i] - rho0).max(0.0)) / (n as f64 * rho0);
            it += 1;
            if err <= tol && it >= 2 {
                break;
            }
            p.par_iter_mut().enumerate().for_each(|(i, pi)| {
                let (_, radv, aii) = pre[i];
                *pi = if aii.abs() > 1e-30 {
                    (*pi + omega * (rho0 - radv - ap[i]) / aii).max(0.0)
                } else {
                    0.0
                };
            });
        }
        self.stats.pressure_iterations += it as u64;
        if err > tol {
            self.stats.pressure_unconverged += 1;
        }
        self.stats.max_density_error = self.stats.max_density_error.max(err);
        compute_acc(&p, &mut acc);
        self.p = p;
        vadv.par_iter()
            .zip(acc.par_iter())
            .map(|(v, a)| v + a * dt)
            .collect()
    }

    /// Force the fluid exerts on wall `w` (pressure and viscous traction), newtons, from the
    /// last step's pressures and the current velocities.
    pub fn wall_force(&self, w: usize) -> V3 {
        let gamma = self.params.wall_pressure_factor;
        let wall = &self.walls[w];
        let h = self.kernel.h;
        let rho0 = self.params.density;
        let m = self.mass;
        let wall_k = 2.0 * self.params.wall_friction;
        let mut f = V3::zeros();
        for i in 0..self.len() {
            let (d, n, vw) = wall.query(&self.x[i]);
            if d >= h {
                continue;
            }
            let rho = self.rho[i];
            // Pressure: the reaction of the particle's acceleration -rho0 p/rho^2 g_i.
            let gi = -n * self.tables.grad(d);
            f += gi * (m * rho0 * gamma * (self.p[i] + self.p_stokes[i].max(0.0)) / (rho * rho));
            // Viscous traction: the reaction of the wall term of the Laplacian.
            let nu = self.mu[i] / rho0;
            f += (self.v[i] - vw) * (m * nu * wall_k * self.tables.visc(d));
        }
        f
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_coupling_undoes_with_coupling_and_keeps_the_rest() {
        let p = SolverParams {
            particle_radius: 2e-3,
            viscosity: 300.0,
            ..SolverParams::default()
        };
        assert_eq!(p.clone().with_coupling().without_coupling(), p);
        assert_ne!(p.clone().with_coupling(), p);
    }

    fn block(params: &SolverParams, nx: usize, ny: usize, nz: usize) -> Vec<V3> {
        let s = params.spacing();
        let mut v = Vec::new();
        for k in 0..nz {
            for j in 0..ny {
                for i in 0..nx {
                    v.push(V3::new(
                        (i as f64 - 0.5 * nx as f64) * s,
                        (j as f64 - 0.5 * ny as f64) * s,
                        (k as f64 + 0.5) * s,
                    ));
                }
            }
        }
        v
    }

    fn plate() -> Wall {
        Wall::Plane {
            point: V3::zeros(),
            normal: V3::new(0.0, 0.0, 1.0),
            velocity: V3::zeros(),
        }
    }

    /// The defaults at 2 mm particles: the resolution of these tests.
    fn two_mm() -> SolverParams {
        SolverParams {
            particle_radius: 2e-3,
            ..SolverParams::default()
        }
    }

    /// A lattice block of `nx x ny x nz` particles at rest on the plate, and its volume.
    fn block_on_plate(params: &SolverParams, nx: usize, ny: usize, nz: usize) -> (Sim, f64) {
        let s = params.spacing();
        let pos = block(params, nx, ny, nz);
        let vol = pos.len() as f64 * s * s * s;
        let sim = Sim::new(params.clone(), pos, vol * params.density, vec![plate()]).unwrap();
        (sim, vol)
    }

    #[test]
    fn a_block_resting_on_the_plate_keeps_its_volume_and_stays_above_it() {
        let params = two_mm();
        let (mut sim, vol) = block_on_plate(&params, 10, 10, 5);
        for _ in 0..50 {
            sim.step().unwrap();
        }
        let v = sim.measured_volume();
        assert!((v - vol).abs() / vol < 0.01, "volume {v} vs {vol}");
        assert!(sim.x.iter().all(|x| x.z > 0.0));
        assert_eq!(sim.stats.neighbour_overflows, 0);
    }

    #[test]
    fn the_median_density_volume_reads_a_lattice_and_sees_its_expansion() {
        // Bodies at rest density by construction (cubic lattice of the spacing on the plate),
        // 4 to 8 layers thick like the rolled sheets, and the same bodies spread 1 % along each
        // axis: a 3.03 % larger volume at the same mass, which the estimator must see. A body of
        // 3 layers has no interior (every particle is in the surface or the plate layer) and
        // reads 10 % high: the estimator needs 4 layers, 16 mm at 2 mm particles.
        let params = two_mm();
        let s = params.spacing();
        for nz in 4..=8 {
            let body = block(&params, 12, 12, nz);
            let vol = body.len() as f64 * s * s * s;
            let mass = vol * params.density;
            let at_rest = Sim::new(params.clone(), body.clone(), mass, vec![plate()]).unwrap();
            let v = at_rest.median_density_volume();
            assert!((v / vol - 1.0).abs() < 0.005, "{nz} layers: {v} vs {vol}");
            let spread: Vec<V3> = body.iter().map(|x| x * 1.01).collect();
            let spread = Sim::new(params.clone(), spread, mass, vec![plate()]).unwrap();
            let ratio = spread.median_density_volume() / v;
            assert!(
                (ratio - 1.01f64.powi(3)).abs() < 0.002,
                "{nz} layers spread 1 %: volume x {ratio}"
            );
        }
    }

    #[test]
    fn the_colour_volume_sees_a_lattice_compressed_or_expanded_by_its_geometry() {
        // Theory: the same particles (same mass) spread by a factor k along each axis fill k^3
        // the volume. The colour field is a kernel sum evaluated at voxels, not at particles,
        // and its c = 1/2 level is drawn from where the particles are: an estimate of the volume
        // from geometry, not from the densities IISPH drives to rho0. It is a biased one: the
        // level is at a fixed colour, so on a compressed body (interior colour 1/k^3) it lies
        // further out than the body's edge, by a share of the kernel's surface layer; the
        // estimate sees 1 - O(h A / V) of a compression (0.8 for this block, less for a thinner
        // one), and a face aligned with the voxels moves in voxel steps.
        let params = two_mm();
        let s = params.spacing();
        let body = block(&params, 20, 20, 10);
        let vol = body.len() as f64 * s * s * s;
        let mass = vol * params.density;
        let at_rest = Sim::new(params.clone(), body.clone(), mass, vec![plate()]).unwrap();
        let v0 = at_rest.colour_volume(0.25 * s);
        assert!(
            (v0 / vol - 1.0).abs() < 0.005,
            "lattice block {v0} vs {vol}"
        );
        for k in [0.97, 0.98, 1.02, 1.03] {
            let moved: Vec<V3> = body.iter().map(|x| x * k).collect();
            let sim = Sim::new(params.clone(), moved, mass, vec![plate()]).unwrap();
            let seen = sim.colour_volume(0.25 * s) / v0 - 1.0;
            let theory = f64::powi(k, 3) - 1.0;
            let share = seen / theory;
            assert!(
                (0.7..=1.0).contains(&share),
                "spread x {k}: colour volume {seen:+.4}, geometry {theory:+.4}"
            );
        }
    }

    #[test]
    fn a_fast_pin_coming_down_from_beyond_the_support_does_not_jump_into_the_dough() {
        // The pin comes down at 2 m/s from 1.5 supports above the block: 16 mm in a longest step
        // of 8 ms, twice its gap. No particle touches it yet, so the particles' CFL bound is
        // nothing (all at rest); the step must still keep the pin's travel to a CFL fraction of
        // a spacing, or it lands 4 mm deep in the dough before any contact is computed.
        let params = two_mm();
        let s = params.spacing();
        let pos = block(&params, 10, 10, 4);
        let top = pos.iter().fold(0.0f64, |m, p| m.max(p.z));
        let vol = pos.len() as f64 * s * s * s;
        let (radius, u) = (0.025, 2.0);
        let pin_at = |gap: f64| Wall::Cylinder {
            center: V3::new(0.0, 0.0, top + gap + radius),
            axis: V3::new(0.0, 1.0, 0.0),
            radius,
            velocity: V3::new(0.0, 0.0, -u),
            spin: 0.0,
        };
        let mut sim = Sim::new(
            params.clone(),
            pos.clone(),
            vol * params.density,
            vec![plate(), pin_at(1.5 * 2.0 * s)],
        )
        .unwrap();
        let h = sim.support();
        assert!(1.5 * h < u * params.dt_max, "the case needs u dt_max > gap");
        let dt = sim.step().unwrap();
        assert!(
            u * dt <= params.cfl * s * (1.0 + 1e-12),
            "the pin moved {} m in one step",
            u * dt
        );
        let deepest = sim
            .x
            .iter()
            .map(|x| sim.walls[1].query(x).0)
            .fold(f64::INFINITY, f64::min);
        assert!(deepest > 0.0, "a particle {} m inside the pin", -deepest);
        // Out of reach (further than the support plus a longest step's travel) it does not
        // shorten the step.
        let far = Sim::new(
            params.clone(),
            pos,
            vol * params.density,
            vec![plate(), pin_at(h + 1.1 * u * params.dt_max)],
        )
        .unwrap();
        assert_eq!(far.next_dt(), params.dt_max);
    }

    #[test]
    fn more_particles_than_the_limit_are_refused_before_the_solver_allocates() {
        let n = MAX_PARTICLES + 1;
        let pos = vec![V3::new(0.0, 0.0, 0.01); n];
        match Sim::new(two_mm(), pos, 1.0, vec![plate()]) {
            Err(SolverError::TooManyParticles {
                estimate, limit, ..
            }) => {
                assert_eq!((estimate, limit), (n as f64, MAX_PARTICLES));
            }
            other => panic!(
                "expected TooManyParticles, got {:?}",
                other.map(|s| s.len())
            ),
        }
    }

    #[test]
    fn a_stray_particle_far_off_leaves_the_colour_volume_as_it_was() {
        let params = two_mm();
        let s = params.spacing();
        let body = block(&params, 8, 8, 4);
        let n = body.len() as f64;
        let vol = n * s * s * s;
        let alone = Sim::new(
            params.clone(),
            body.clone(),
            vol * params.density,
            vec![plate()],
        )
        .unwrap();
        // Same mass per particle, plus one particle ten kilometres away (a diverging run's stray):
        // the voxel grid would have been some 10^10 cells (120 GB, refused by the allocator).
        let mut with_stray = body;
        with_stray.push(V3::new(1.0e4, 0.0, 0.5 * s));
        let strayed = Sim::new(
            params.clone(),
            with_stray,
            vol * (n + 1.0) / n * params.density,
            vec![plate()],
        )
        .unwrap();
        let v = alone.colour_volume(0.25 * s);
        assert!((v - vol).abs() / vol < 0.01, "lattice block {v} vs {vol}");
        assert_eq!(strayed.colour_volume(0.25 * s), v);
    }

    #[test]
    fn results_do_not_depend_on_the_thread_count() {
        let params = SolverParams {
            particle_radius: 2.5e-3,
            ..SolverParams::default()
        };
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            pool.install(|| {
                let pos = block(&params, 8, 8, 4);
                let mut sim = Sim::new(params.clone(), pos, 0.01, vec![plate()]).unwrap();
                for _ in 0..10 {
                    sim.step().unwrap();
                }
                sim.x
            })
        };
        assert_eq!(run(1), run(2));
    }

    #[test]
    fn the_surface_metric_tells_the_free_surface_from_the_interior_and_the_plate_layer() {
        let params = two_mm();
        let s = params.spacing();
        let (nx, ny, nz) = (10, 10, 6);
        let (sim, _) = block_on_plate(&params, nx, ny, nz);
        let pos = sim.x.clone();
        let g = sim.surface_metric();
        // Layers from the nearest free face (sides and top; the plate is not one).
        let lo = -0.5 * nx as f64 * s;
        let hi = lo + (nx - 1) as f64 * s;
        let top = (nz as f64 - 0.5) * s;
        let (mut faces, mut inner) = (0, 0);
        for (x, g) in pos.iter().zip(&g) {
            let depth = [x.x - lo, hi - x.x, x.y - lo, hi - x.y, top - x.z]
                .into_iter()
                .fold(f64::INFINITY, f64::min)
                / s;
            if depth < 0.5 {
                faces += 1;
                assert!(*g > SURFACE_METRIC, "face particle at {x:?}: {g}");
            } else {
                assert!(
                    *g < SURFACE_METRIC,
                    "particle {depth} layers in at {x:?}: {g}"
                );
                if depth > 1.5 {
                    inner += 1;
                    assert!(*g < 0.1, "particle {depth} layers in at {x:?}: {g}");
                }
            }
        }
        assert!(faces > 0 && inner > 0);
    }

    #[test]
    fn with_the_wall_pressure_doubled_a_uniform_pressure_leaves_the_plate_layer_in_balance() {
        // Theory: in a uniform pressure the pair forces push a particle next to the plate toward
        // it with 2 p / rho0 times the wall's kernel gradient; the mirrored wall pressure pushes
        // back with gamma p / rho0 times the same. Balance needs gamma = 2.
        let params = two_mm();
        let s = params.spacing();
        let (mut sim, _) = block_on_plate(&params, 10, 10, 6);
        let pos = sim.x.clone();
        let p = vec![1000.0; pos.len()];
        // Acceleration of a 1000 Pa jump over one spacing: the scale of the imbalance.
        let scale = 1000.0 / (params.density * s);
        let mut mean_az = |gamma: f64| {
            sim.params.wall_pressure_factor = gamma;
            let acc = sim.pressure_acc(&p);
            let (mut a, mut n) = (0.0, 0);
            for (x, acc) in pos.iter().zip(&acc) {
                if x.z < s && x.x.abs() < 2.5 * s && x.y.abs() < 2.5 * s {
                    a += acc.z;
                    n += 1;
                }
            }
            a / n as f64 / scale
        };
        let (one, two) = (mean_az(1.0), mean_az(2.0));
        eprintln!("plate layer a_z / (p / (rho0 s)): gamma 1 {one:.3}, gamma 2 {two:.3}");
        assert!(
            one < -0.2,
            "gamma 1 should push the layer into the plate: {one}"
        );
        // What gamma 2 leaves is the lattice's pair sum against the wall table's continuum
        // integral: 0.98 against 2 x 0.45 here (8 %), so a fifth of gamma 1's imbalance at most.
        assert!(two.abs() < 0.2 * one.abs(), "gamma 2 leaves {two} of {one}");
    }

    #[test]
    fn a_block_set_expanding_keeps_its_volume_under_the_coupled_solve() {
        // A uniform dilatation v = eps x is harmonic, so viscosity does not slow it inside; only
        // tension stops an incompressible body from opening up (theory: the volume stays, the
        // flow left is the divergence-free part). Under the pin the dough is stretched the same
        // way; a pressure clamped at zero let it open by 16 % there.
        let params = SolverParams {
            gravity: 0.0,
            ..two_mm()
        }
        .with_coupling();
        let s = params.spacing();
        let (mut sim, vol) = block_on_plate(&params, 12, 12, 6);
        let colour_start = sim.colour_volume(0.25 * s);
        let eps = 0.5;
        let centre = V3::new(0.0, 0.0, 3.0 * s);
        sim.v = sim.x.iter().map(|x| (x - centre) * eps).collect();
        while sim.time < 0.1 {
            sim.step().unwrap();
        }
        let v = sim.median_density_volume();
        let colour = sim.colour_volume(0.25 * s) / colour_start;
        eprintln!(
            "dilatation: volume x {:.4}, colour-field volume x {colour:.4}",
            v / vol
        );
        assert!(sim.stats.stokes_iterations > 0);
        // The same from geometry (the colour field, independent of the densities the pressure
        // solve works on): x 1.002 here, x 1.013 with the split solve, which this refuses. On a
        // block this small, with faces still near the lattice's moving in voxel steps, the
        // estimate sees only part of a uniform change (0.14 to 0.7 of a 1-2 % spread of this
        // lattice; the test above has a larger block), so this checks that the body did not
        // open up unseen by the densities; it is not a second 1 % judgement.
        assert!(
            (colour - 1.0).abs() < 0.01,
            "colour-field volume x {colour}"
        );
        // Unresisted, it would grow by exp(3 eps t) - 1 = 16 %; the plate's friction and the
        // surface slow it, and with the pressure clamped at zero it still opened by 3.3 %.
        assert!((v / vol - 1.0).abs() < 0.01, "volume {v} vs {vol}");
    }

    #[test]
    fn the_speed_quantile_orders_the_particles_by_speed() {
        let params = two_mm();
        let pts = block(&params, 10, 1, 1);
        let mut sim = Sim::new(params, pts, 1e-3, vec![plate()]).unwrap();
        assert_eq!(sim.speed_quantile(0.9), 0.0);
        // Speeds 0, 1, ..., 9 m/s in scrambled order and directions.
        for (i, v) in sim.v.iter_mut().enumerate() {
            let s = ((i * 7) % 10) as f64;
            *v = V3::new(0.6, -0.8, 0.0) * s;
        }
        assert!((sim.speed_quantile(0.0) - 0.0).abs() < 1e-12);
        assert!((sim.speed_quantile(0.9) - 8.0).abs() < 1e-12);
        assert!((sim.speed_quantile(1.0) - 9.0).abs() < 1e-12);
    }

    #[test]
    fn out_of_range_parameters_are_refused_by_name() {
        let p = SolverParams {
            viscosity: -1.0,
            ..SolverParams::default()
        };
        assert!(matches!(
            p.validate(),
            Err(SolverError::BadParam {
                name: "viscosity",
                ..
            })
        ));
        let p = SolverParams {
            wall_friction: 2.0,
            ..SolverParams::default()
        };
        assert!(matches!(
            p.validate(),
            Err(SolverError::BadParam {
                name: "wall_friction",
                ..
            })
        ));
        let p = SolverParams {
            wall_pressure_factor: 3.0,
            ..SolverParams::default()
        };
        assert!(matches!(
            p.validate(),
            Err(SolverError::BadParam {
                name: "wall_pressure_factor",
                ..
            })
        ));
        assert!(matches!(
            Sim::new(SolverParams::default(), vec![], 1.0, vec![]),
            Err(SolverError::NoParticles)
        ));
    }
}
