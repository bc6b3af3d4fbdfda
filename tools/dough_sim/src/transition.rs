//! One transition of eq. 9.9: a dough state, one rolling-pin pass, the rest time, the new state.
//!
//! The start state is sampled into particles (a ball resting on the plate, or the state's star
//! polygon extruded to its thickness), the pin (a rigid cylinder) comes straight down onto the
//! dough at its area centroid until its lowest line is at the action's height, rolls outward in a
//! straight line along the action's angle until it is past the dough's front edge, is lifted, and the
//! dough rests. The new state is described from the particles' top-view footprint (see
//! [`describe_particles`]). The LUT generator calls this for every (state, action) of the grid,
//! the dough plant for every pass the robot makes.

use std::time::Instant;

use hw_config::dough::{DoughError, DoughShape, ScalarGrid};
use nalgebra::Vector3;

use crate::scenario::{InitialShape, Scenario, ScenarioError};
use crate::sph::{Sim, SimStats, SolverError, Wall, MAX_PARTICLES};

type V3 = Vector3<f64>;

/// An action of eq. 9.8 in the frame of the start state.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Action {
    /// Height of the pin's lowest line above the plate, m.
    pub height: f64,
    /// Direction of travel from +x, radians.
    pub angle: f64,
}

/// Errors of a transition.
#[derive(Debug, thiserror::Error)]
pub enum TransitionError {
    /// Bad scenario.
    #[error(transparent)]
    Scenario(#[from] ScenarioError),
    /// The solver refused or diverged.
    #[error(transparent)]
    Solver(#[from] SolverError),
    /// The dough could not be described (e.g. it vanished from the grid).
    #[error("describing the dough: {0}")]
    Dough(#[from] DoughError),
    /// A bad action.
    #[error("action height {0} m is not positive")]
    BadAction(f64),
    /// An action angle that is not a finite number.
    #[error("action angle {0} rad is not finite")]
    BadAngle(f64),
    /// The pass would take, or took, more time steps than [`MAX_TRANSITION_STEPS`] allows.
    #[error(
        "the pass {what}, more than the limit of {limit} time steps of one transition: check \
         pin.speed, pin.rest_time and solver.dt_max"
    )]
    TooLong {
        /// How many steps it would take (at the least) or took, and why.
        what: String,
        /// The limit.
        limit: u64,
    },
    /// The particles blew up (a time step too long for the pin's contact) and no shorter step
    /// in [`STEP_RETRIES`] halvings kept them in hand.
    #[error(
        "the pass diverged at t = {time:.3} s: 90 % of the particles under {p90_speed:.2} m/s, \
         limit {limit:.2} m/s ({DIVERGED_SPEED_FACTOR} x the pin speed), after {retries} \
         shorter-step retries"
    )]
    Diverged {
        /// Simulated time of the last try when it was stopped, s.
        time: f64,
        /// Speed under which 90 % of the particles moved then, m/s.
        p90_speed: f64,
        /// The limit, [`DIVERGED_SPEED_FACTOR`] times the pin speed, m/s.
        limit: f64,
        /// Retries with halved steps made before giving up.
        retries: u32,
    },
}

/// A pass is stopped as diverged when 90 % of the particles are not all slower than this many
/// times the pin speed. A dough of 250 Pa s squeezed by a pin at u moves at about u (the
/// 90th-percentile speed peaked at 0.7u to 2.6u over the healthy passes measured); the blow-up this guards
/// against (the plant's 2.5 mm particles, 12 mm at 140 degrees on a 14 mm slab, 8 ms steps)
/// reached 230u and threw half the dough 0.7 m off the plate, and the describer kept it as dough.
/// The 90th percentile, not the maximum: one particle squirting out at the pin's contact reaches
/// 100u in healthy passes too.
pub const DIVERGED_SPEED_FACTOR: f64 = 10.0;

/// How often a diverged pass is rerun with the CFL number and the longest step halved.
pub const STEP_RETRIES: u32 = 2;

/// Most time steps one try at a pass may take. A pass of the shipped scenarios takes 100 to 300
/// (a 10 cm pass at 0.2 m/s and a 0.25 s rest, steps of a few ms); a pin creeping at 1e-9 m/s or
/// a rest of 1e9 s would take billions and hang the LUT generator without a word. A pass that
/// cannot finish within this many steps of `dt_max` is refused before it starts
/// ([`TransitionError::TooLong`]), and one that reaches it is stopped.
pub const MAX_TRANSITION_STEPS: u64 = 100_000;

/// Cells of the sampling box per particle allowed (the lattice is laid over the box around the
/// longest ray, and each cell is tested): a ball's box holds 1.9 cells per particle, a round
/// sheet's 1.3; a star with one long spike has a huge box and little volume.
pub const BOX_CELLS_PER_PARTICLE: f64 = 16.0;

/// Particles `shape` samples into at `spacing`, estimated before anything is sampled or
/// allocated: its volume over the lattice cell `spacing^3`. Refuses a spacing that is not finite
/// and > 0, an estimate above [`MAX_PARTICLES`] (0.2 mm particles in the 300 cm^3 dough asked for
/// 10.8 GB and aborted; 1e-300 overflowed the lattice's index range and came out as "no
/// particles"), and a sampling box of more than [`BOX_CELLS_PER_PARTICLE`] times that many cells.
pub fn particle_estimate(shape: &InitialShape, spacing: f64) -> Result<f64, SolverError> {
    let s = spacing;
    if !(s.is_finite() && s > 0.0) {
        return Err(SolverError::BadParam {
            name: "spacing (twice the particle radius)",
            value: s,
            why: "finite and > 0",
        });
    }
    let volume = shape.volume();
    let estimate = volume / (s * s * s);
    let refuse = |what: String, estimate: f64| {
        Err(SolverError::TooManyParticles {
            what,
            estimate,
            limit: MAX_PARTICLES,
        })
    };
    if estimate.is_nan() || estimate > MAX_PARTICLES as f64 {
        return refuse(
            format!(
                "a spacing of {s:e} m in {:.1} cm^3 of dough makes about {estimate:.3e} particles",
                volume * 1e6
            ),
            estimate,
        );
    }
    // The box the sampler walks (see `particles_for_turned`).
    let cells = match shape {
        InitialShape::Ball { volume } => {
            let r = (3.0 * volume / (4.0 * std::f64::consts::PI)).cbrt();
            (2.0 * ((r / s).ceil() + 1.0)).powi(3)
        }
        InitialShape::Disk { radius, thickness } => {
            (2.0 * ((radius / s).ceil() + 1.0)).powi(2) * (thickness / s).round().max(1.0)
        }
        InitialShape::State { state } => {
            let rmax = state.radii.iter().cloned().fold(0.0, f64::max);
            (2.0 * ((rmax / s).ceil() + 1.0)).powi(2) * (state.thickness / s).round().max(1.0)
        }
    };
    if cells.is_nan() || cells > BOX_CELLS_PER_PARTICLE * MAX_PARTICLES as f64 {
        return refuse(
            format!(
                "a spacing of {s:e} m gives the shape's sampling box {cells:.3e} lattice cells \
                 (its longest ray over its volume)"
            ),
            cells / BOX_CELLS_PER_PARTICLE,
        );
    }
    Ok(estimate)
}

/// A descent shorter than this fraction of the longest step (`dt_max` at the pin speed: 0.2 mm
/// and 1 ms by default) is not stepped ([`skips_descent`]). A first step of `dt` turns the start
/// lattice's density error into speeds of about 0.24 mm / `dt` (2.5 mm particles, 13 mm sheet:
/// 90th-percentile speeds of 23.8, 9.1, 4.7 and 2.35 m/s at 10, 25, 50 and 100 us); from 1 ms on
/// that is the pin's own speed. None of the shipped 3 mm table's descents is that short (one is
/// 0.37 mm), so it is still what this build makes (tests/tests/lutgen_shipped.rs).
pub const DESCENT_SKIP_FRACTION: f64 = 0.125;

/// Why one try at a pass stopped.
enum TryError {
    /// The particles blew up at simulated `time` with 90 % of them under `p90_speed`.
    Blowup {
        time: f64,
        p90_speed: f64,
    },
    Other(TransitionError),
}

impl<E: Into<TransitionError>> From<E> for TryError {
    fn from(e: E) -> Self {
        TryError::Other(e.into())
    }
}

/// What a transition produced.
#[derive(Debug, Clone)]
pub struct TransitionOutcome {
    /// Particles before the pass.
    pub before: Vec<V3>,
    /// Particles of the dough's main body after the rest ([`main_body`]).
    pub after: Vec<V3>,
    /// Particles dropped as debris (thrown off the body, see [`main_body`]).
    pub debris: usize,
    /// The start state as described from its own particles (same descriptor as the result).
    pub start: DoughShape,
    /// The new state (in the frame of the start state: centre offset, theta, radii, thickness).
    pub result: DoughShape,
    /// Pin centre (x, y) at the start and at the end of the pass.
    pub pin_path: [[f64; 2]; 2],
    /// Pin radius and axis height.
    pub pin: [f64; 2],
    /// Solver counters.
    pub stats: SimStats,
    /// Simulated seconds.
    pub sim_time: f64,
    /// Wall-clock seconds.
    pub wall_seconds: f64,
    /// Relative volume change measured from the densities at the end.
    pub volume_error: f64,
    /// Particle count.
    pub particles: usize,
    /// Reruns with halved steps before the pass stayed in hand (0: the scenario's solver
    /// settings as they are).
    pub step_retries: u32,
}

impl TransitionOutcome {
    /// What a log line of the pass adds when it had to be rerun with shorter steps (empty when
    /// it was not).
    pub fn rerun_note(&self) -> String {
        match self.step_retries {
            0 => String::new(),
            n => format!(" (the pass blew up and was rerun with {n}x halved steps)"),
        }
    }
}

/// Particles for a start shape on a lattice of `spacing`; returns positions and the volume the
/// lattice represents (particle count times cell volume). A spacing [`particle_estimate`]
/// refuses (not finite and > 0, or too many particles) gives no particles: call that first for
/// the reason, as [`simulate_transition`] does.
pub fn particles_for(shape: &InitialShape, spacing: f64) -> (Vec<V3>, f64) {
    particles_for_turned(shape, spacing, 0.0)
}

/// [`particles_for`] with the lattice turned by `turn` radians about the vertical through the
/// dough's centre (the shape stays where it is): the same dough sampled into other particles, to
/// tell what a pass does from what the lattice does. `turn = 0` is [`particles_for`] to the bit.
pub fn particles_for_turned(shape: &InitialShape, spacing: f64, turn: f64) -> (Vec<V3>, f64) {
    if particle_estimate(shape, spacing).is_err() {
        return (Vec::new(), 0.0);
    }
    let s = spacing;
    let (tsn, tcs) = turn.sin_cos();
    let mut pts = Vec::new();
    match shape {
        InitialShape::Ball { volume } => {
            let r = (3.0 * volume / (4.0 * std::f64::consts::PI)).cbrt();
            let n = (r / s).ceil() as i64 + 1;
            for k in 0..(2 * n) {
                let z = (k as f64 + 0.5) * s;
                for j in -n..n {
                    for i in -n..n {
                        let (u, v) = ((i as f64 + 0.5) * s, (j as f64 + 0.5) * s);
                        // sin 0 = 0 and cos 0 = 1 exactly: unturned, this is (u, v) to the bit.
                        let (x, y) = (u * tcs - v * tsn, u * tsn + v * tcs);
                        if x * x + y * y + (z - r) * (z - r) <= r * r {
                            pts.push(V3::new(x, y, z));
                        }
                    }
                }
            }
            let v = pts.len() as f64 * s * s * s;
            (pts, v)
        }
        InitialShape::Disk { radius, thickness } => particles_for_turned(
            &InitialShape::State {
                state: DoughShape::disk([0.0, 0.0], *radius, 72, *thickness),
            },
            spacing,
            turn,
        ),
        InitialShape::State { state } => {
            // Layers of equal height so that the slab has exactly the state's thickness.
            let nz = ((state.thickness / s).round() as usize).max(1);
            let sz = state.thickness / nz as f64;
            let rmax = state.radii.iter().cloned().fold(0.0, f64::max);
            let n = (rmax / s).ceil() as i64 + 1;
            let c = state.center;
            // The lattice is laid in the state's own frame (centroid, longest ray), not along the
            // plate's axes, so that a state and the same state moved on the plate sample into
            // the same particles moved with it, and a pass gives the same result relative to
            // the dough. At a few particles per sheet thickness the lattice's orientation
            // against the pass is not a rounding detail: with plate-aligned lattices the plant
            // at the LUT's own resolution and parameters gave 0.178 for a pass the table (built
            // in the local frame of eq. 9.10) predicted at 0.079. In the local frame (theta = 0)
            // this is the plate-aligned lattice to the bit, so tables made before still hold.
            // `theta + 0.0` is `theta`: the unturned lattice is the one tables were made with.
            let (sn, cs) = (state.theta + turn).sin_cos();
            for k in 0..nz {
                let z = (k as f64 + 0.5) * sz;
                for j in -n..n {
                    for i in -n..n {
                        let (u, v) = ((i as f64 + 0.5) * s, (j as f64 + 0.5) * s);
                        let p = [c[0] + (u * cs - v * sn), c[1] + (u * sn + v * cs)];
                        if state.contains(p) {
                            pts.push(V3::new(p[0], p[1], z));
                        }
                    }
                }
            }
            let v = pts.len() as f64 * s * s * sz;
            (pts, v)
        }
    }
}

/// The particles of the dough's main body: the largest set connected by links shorter than 1.6
/// spacings, plus any other piece of at least 5 % of the particles. A lone particle thrown off
/// by a wall contact is numerical debris, not dough: one such particle 1.4 m away made a
/// radius of 1.49 m in an earlier LUT, and on the camera it would be a second blob.
pub fn main_body(x: &[V3], spacing: f64) -> Vec<V3> {
    let n = x.len();
    if n == 0 {
        return Vec::new();
    }
    let link = 1.6 * spacing;
    let key = |p: &V3| {
        (
            (p.x / link).floor() as i64,
            (p.y / link).floor() as i64,
            (p.z / link).floor() as i64,
        )
    };
    let mut cells: std::collections::HashMap<(i64, i64, i64), Vec<usize>> =
        std::collections::HashMap::new();
    for (i, p) in x.iter().enumerate() {
        cells.entry(key(p)).or_default().push(i);
    }
    let mut parent: Vec<usize> = (0..n).collect();
    fn find(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for (i, p) in x.iter().enumerate() {
        let (cx, cy, cz) = key(p);
        for dz in -1..=1 {
            for dy in -1..=1 {
                for dx in -1..=1 {
                    let Some(others) = cells.get(&(cx + dx, cy + dy, cz + dz)) else {
                        continue;
                    };
                    for &j in others {
                        if j > i && (x[j] - p).norm() < link {
                            let (a, b) = (find(&mut parent, i), find(&mut parent, j));
                            if a != b {
                                parent[a] = b;
                            }
                        }
                    }
                }
            }
        }
    }
    let mut size = vec![0usize; n];
    let roots: Vec<usize> = (0..n).map(|i| find(&mut parent, i)).collect();
    for &r in &roots {
        size[r] += 1;
    }
    let largest = size.iter().copied().max().unwrap_or(0);
    let keep = |r: usize| size[r] == largest || size[r] * 20 >= n;
    x.iter()
        .zip(&roots)
        .filter(|(_, &r)| keep(r))
        .map(|(p, _)| *p)
        .collect()
}

/// The dough state (DESIGN.md section 6) of a particle set seen from above.
///
/// Each particle covers a disk of radius 0.55 spacing on a top-view grid of spacing / 4 (the
/// continuum edge of a particle body lies half a spacing beyond the outermost centres; the extra
/// 0.05 closes the gaps between neighbours at the edge); with `smooth` the grid is smoothed over
/// half a spacing so that the edge is the body's, not its particles'. The radii, centre and angle are then
/// those of [`DoughShape::from_grid`]; the thickness is volume / area (DESIGN.md section 6: the
/// thickness from depth, else volume over area), the volume being what incompressibility keeps.
pub fn describe_particles(
    x: &[V3],
    spacing: f64,
    n_radii: usize,
    volume: f64,
    smooth: bool,
) -> Result<DoughShape, DoughError> {
    if x.is_empty() {
        return Err(DoughError::EmptyGrid);
    }
    let rc = 0.55 * spacing;
    let cell = 0.25 * spacing;
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for p in x {
        lo = [lo[0].min(p.x), lo[1].min(p.y)];
        hi = [hi[0].max(p.x), hi[1].max(p.y)];
    }
    let pad = rc + 4.0 * cell;
    let nx = ((hi[0] - lo[0] + 2.0 * pad) / cell).ceil() as usize;
    let ny = ((hi[1] - lo[1] + 2.0 * pad) / cell).ceil() as usize;
    let mut g = ScalarGrid::new(lo[0] - pad, lo[1] - pad, cell, nx, ny);
    let reach = (rc / cell).ceil() as i64 + 1;
    for p in x {
        let ci = ((p.x - g.x0) / cell).floor() as i64;
        let cj = ((p.y - g.y0) / cell).floor() as i64;
        for dj in -reach..=reach {
            for di in -reach..=reach {
                let (i, j) = (ci + di, cj + dj);
                if i < 0 || j < 0 || i >= nx as i64 || j >= ny as i64 {
                    continue;
                }
                let c = g.cell_center(i as usize, j as usize);
                if (c[0] - p.x).hypot(c[1] - p.y) <= rc {
                    g.set(i as usize, j as usize, 1.0);
                }
            }
        }
    }
    // The stamped edge is rough at the particle scale (notches between edge particles, single
    // particles standing out), and the 36 rays sample it at the longest ray's angle: a 2 degree
    // rotation of the same particles moved the footprint by 1 - IoU 0.019 (0.039 at 4 degrees),
    // as much as a 2 degree change of the pass itself. Smoothing to the particle scale (two
    // box passes, a triangle of standard deviation half a spacing, which keeps a straight
    // edge's 0.5 crossing where it was) brings that to 0.003-0.008 (and see the test
    // `with_a_smoothed_footprint_turning_the_particles_turns_their_description`).
    if smooth {
        box_blur(&mut g, BLUR_CELLS);
        box_blur(&mut g, BLUR_CELLS);
    }
    let mut s = DoughShape::from_grid(&g, n_radii, 0.0)?;
    let a = s.area();
    s.thickness = if a > 0.0 { volume / a } else { 0.0 };
    Ok(s)
}

/// The box (lower and upper corner) that holds every shape's longest ray around its centre.
fn footprint_box<'a>(shapes: impl IntoIterator<Item = &'a DoughShape>) -> ([f64; 2], [f64; 2]) {
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for s in shapes {
        let r = s.radii.iter().cloned().fold(0.0, f64::max);
        lo = [lo[0].min(s.center[0] - r), lo[1].min(s.center[1] - r)];
        hi = [hi[0].max(s.center[0] + r), hi[1].max(s.center[1] + r)];
    }
    (lo, hi)
}

/// Intersection over union of two footprints, sampled at the centres of a grid of `cell` metres
/// over the box that holds both.
pub fn footprint_iou(a: &DoughShape, b: &DoughShape, cell: f64) -> f64 {
    let (lo, hi) = footprint_box([a, b]);
    let (nx, ny) = (
        ((hi[0] - lo[0]) / cell).ceil() as usize,
        ((hi[1] - lo[1]) / cell).ceil() as usize,
    );
    let (mut inter, mut union) = (0usize, 0usize);
    for j in 0..ny {
        for i in 0..nx {
            let p = [
                lo[0] + (i as f64 + 0.5) * cell,
                lo[1] + (j as f64 + 0.5) * cell,
            ];
            let (ia, ib) = (a.contains(p), b.contains(p));
            inter += usize::from(ia && ib);
            union += usize::from(ia || ib);
        }
    }
    if union == 0 {
        return 0.0;
    }
    inter as f64 / union as f64
}

/// The mean of several descriptions of one dough (the same transition on turned lattices): the
/// footprint where at least half of them cover the plate, described on a grid of `cell` metres
/// (the 0.5 level of the covering fraction), with the mean volume spread over its area.
pub fn mean_footprint(
    shapes: &[DoughShape],
    cell: f64,
    n_radii: usize,
) -> Result<DoughShape, DoughError> {
    let Some(first) = shapes.first() else {
        return Err(DoughError::EmptyGrid);
    };
    if shapes.len() == 1 {
        return Ok(first.clone());
    }
    let (lo, hi) = footprint_box(shapes);
    let pad = 3.0 * cell;
    let nx = ((hi[0] - lo[0] + 2.0 * pad) / cell).ceil() as usize;
    let ny = ((hi[1] - lo[1] + 2.0 * pad) / cell).ceil() as usize;
    let mut g = ScalarGrid::new(lo[0] - pad, lo[1] - pad, cell, nx, ny);
    let w = 1.0 / shapes.len() as f32;
    for j in 0..ny {
        for i in 0..nx {
            let c = g.cell_center(i, j);
            let covered = shapes.iter().filter(|s| s.contains(c)).count();
            g.set(i, j, covered as f32 * w);
        }
    }
    let mut m = DoughShape::from_grid(&g, n_radii, 0.0)?;
    let volume = shapes.iter().map(|s| s.volume()).sum::<f64>() / shapes.len() as f64;
    let a = m.area();
    m.thickness = if a > 0.0 { volume / a } else { 0.0 };
    Ok(m)
}

/// Half-width of the footprint's box filter, cells of a quarter spacing.
const BLUR_CELLS: usize = 2;

/// Separable box filter of half-width `w` cells (zero outside the grid), in place.
fn box_blur(g: &mut ScalarGrid, w: usize) {
    let (nx, ny) = (g.nx, g.ny);
    let norm = 1.0 / (2 * w + 1) as f32;
    let mut row = vec![0.0f32; nx.max(ny)];
    for j in 0..ny {
        let line = &mut g.data[j * nx..(j + 1) * nx];
        let mut acc: f32 = line[..w.min(nx)].iter().sum();
        for i in 0..nx {
            if i + w < nx {
                acc += line[i + w];
            }
            if i > w {
                acc -= line[i - w - 1];
            }
            row[i] = acc * norm;
        }
        line.copy_from_slice(&row[..nx]);
    }
    for i in 0..nx {
        let mut acc: f32 = (0..w.min(ny)).map(|j| g.data[j * nx + i]).sum();
        for (j, out) in row[..ny].iter_mut().enumerate() {
            if j + w < ny {
                acc += g.data[(j + w) * nx + i];
            }
            if j > w {
                acc -= g.data[(j - w - 1) * nx + i];
            }
            *out = acc * norm;
        }
        for (j, v) in row[..ny].iter().enumerate() {
            g.data[j * nx + i] = *v;
        }
    }
}

/// Simulates `action` on `start` with the scenario's solver, pin and rest time.
///
/// A pass that blows up (see [`DIVERGED_SPEED_FACTOR`]) is rerun from the start with the CFL
/// number and the longest time step halved, up to [`STEP_RETRIES`] times; the outcome says how
/// many reruns it took ([`TransitionOutcome::step_retries`]) and the solver settings used.
pub fn simulate_transition(
    scn: &Scenario,
    start: &InitialShape,
    action: Action,
) -> Result<TransitionOutcome, TransitionError> {
    simulate_transition_capped(scn, start, action, MAX_TRANSITION_STEPS)
}

/// [`simulate_transition`] with at most `max_steps` time steps per try.
fn simulate_transition_capped(
    scn: &Scenario,
    start: &InitialShape,
    action: Action,
    max_steps: u64,
) -> Result<TransitionOutcome, TransitionError> {
    scn.validate()?;
    if !(action.height.is_finite() && action.height > 0.0) {
        return Err(TransitionError::BadAction(action.height));
    }
    if !action.angle.is_finite() {
        return Err(TransitionError::BadAngle(action.angle));
    }
    if let InitialShape::State { state } = start {
        state
            .validate()
            .map_err(|e| ScenarioError::Invalid(format!("the start state: {e}")))?;
    }
    let t0 = Instant::now();
    let mut solver = scn.solver.clone();
    let mut retries = 0;
    loop {
        match try_pass(scn, &solver, start, action, max_steps) {
            Ok(mut out) => {
                out.step_retries = retries;
                out.wall_seconds = t0.elapsed().as_secs_f64();
                return Ok(out);
            }
            Err(TryError::Other(e)) => return Err(e),
            Err(TryError::Blowup { time, p90_speed }) if retries == STEP_RETRIES => {
                return Err(TransitionError::Diverged {
                    time,
                    p90_speed,
                    limit: DIVERGED_SPEED_FACTOR * scn.pin.speed,
                    retries,
                })
            }
            Err(TryError::Blowup { .. }) => {
                retries += 1;
                solver.cfl *= 0.5;
                solver.dt_max = (solver.dt_max * 0.5).max(solver.dt_min);
            }
        }
    }
}

/// Whether a pass at `height` over a dough whose highest particle is at `top` skips the pin's
/// descent and starts at its height: when the descent is shorter than
/// [`DESCENT_SKIP_FRACTION`] of a longest step and than the pin's margin. The pin comes down from
/// `margin` above the dough's top, so that short move does not reach the dough, while stepping
/// it would take one step of descent / speed, as short as `dt_min`, and a first step that short
/// blows the dough apart. Seen in a 2.5 mm table: an 18 mm pass on a 13.2 mm sheet, the pin
/// 1e-7 m above its height, diverged at 24 m/s on every retry (halving the CFL number cannot
/// lengthen that step).
pub fn skips_descent(scn: &Scenario, sp: &crate::sph::SolverParams, top: f64, height: f64) -> bool {
    // The pin starts with its lowest line `margin` above the top (or at its height, if higher).
    let descent = (top + scn.pin.margin - height).max(0.0);
    descent < DESCENT_SKIP_FRACTION * scn.pin.speed * sp.dt_max && descent < scn.pin.margin
}

/// One try at [`simulate_transition`] with the solver settings `sp` (the caller fills in
/// `wall_seconds` and `step_retries`, which count all tries).
fn try_pass(
    scn: &Scenario,
    sp: &crate::sph::SolverParams,
    start: &InitialShape,
    action: Action,
    max_steps: u64,
) -> Result<TransitionOutcome, TryError> {
    let s = sp.spacing();
    particle_estimate(start, s)?;
    let (pts, volume) = particles_for_turned(start, s, scn.lattice_turn_deg.to_radians());
    if pts.is_empty() {
        return Err(SolverError::NoParticles.into());
    }
    let limit = DIVERGED_SPEED_FACTOR * scn.pin.speed;
    let step = |sim: &mut Sim, dt: f64| -> Result<(), TryError> {
        if sim.stats.steps >= max_steps {
            return Err(TryError::Other(TransitionError::TooLong {
                what: format!(
                    "took {} steps by t = {:.3} s (steps of {:.2e} s)",
                    sim.stats.steps, sim.time, dt
                ),
                limit: max_steps,
            }));
        }
        sim.step_dt(dt)?;
        let p90 = sim.speed_quantile(0.9);
        if p90 > limit {
            return Err(TryError::Blowup {
                time: sim.time,
                p90_speed: p90,
            });
        }
        Ok(())
    };
    let start_state = describe_particles(&pts, s, scn.n_radii, volume, scn.smooth_footprint)?;
    let plate = Wall::Plane {
        point: V3::zeros(),
        normal: V3::new(0.0, 0.0, 1.0),
        velocity: V3::zeros(),
    };
    let dir = V3::new(action.angle.cos(), action.angle.sin(), 0.0);
    let axis = V3::new(-action.angle.sin(), action.angle.cos(), 0.0);
    let c0 = V3::new(start_state.center[0], start_state.center[1], 0.0);
    let along = |x: &[V3]| {
        x.iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                let t = (p - c0).dot(&dir);
                (lo.min(t), hi.max(t))
            })
    };
    let (_, front0) = along(&pts);
    let r = scn.pin.radius;
    let u = scn.pin.speed;
    // The primitive starts at the centroid (the chapter's "passing through the dough's centre";
    // the cook's "stretch forward"): the pin comes down onto the dough there and rolls outward. A
    // pass from beyond the back edge would bulldoze a ball taller than the pin ahead of it
    // instead of flattening it (seen: the centroid pushed 14 cm along, off a 0.40 m plate).
    let start_t = 0.0;
    let axis_z = action.height + r;
    let top = pts.iter().fold(0.0f64, |m, p| m.max(p.z));
    let descend_from = axis_z.max(top + r + scn.pin.margin);
    let pin = Wall::Cylinder {
        center: c0 + V3::new(0.0, 0.0, descend_from),
        axis,
        radius: r,
        velocity: V3::new(0.0, 0.0, -u),
        spin: 0.0,
    };
    // Descent: straight down at the pin speed until the pin's lowest line is at the height
    // (none at all when [`skips_descent`]).
    let skip_descent = skips_descent(scn, sp, top, action.height);
    // The pass ends where the planned path ends: past the front edge the dough had before the
    // action (the robot follows a path planned on the observed state; it does not chase dough
    // that piles up ahead of the pin).
    let end_t = front0 + r + scn.pin.margin;
    // No step is longer than `dt_max`: the fewest steps the pin's travel and the rest can take.
    let descent = if skip_descent {
        0.0
    } else {
        descend_from - axis_z
    };
    let fewest = ((descent + (end_t - start_t).max(0.0)) / (u * sp.dt_max)).ceil()
        + (scn.pin.rest_time / sp.dt_max).ceil();
    if fewest.is_nan() || fewest > max_steps as f64 {
        return Err(TryError::Other(TransitionError::TooLong {
            what: format!(
                "would take at least {fewest:.3e} steps ({:.3} m of pin travel at {} m/s and \
                 {} s of rest, steps of at most {} s)",
                descent + (end_t - start_t).max(0.0),
                u,
                scn.pin.rest_time,
                sp.dt_max
            ),
            limit: max_steps,
        }));
    }
    let mass = volume * sp.density;
    let mut sim = Sim::new(sp.clone(), pts.clone(), mass, vec![plate, pin])?;
    loop {
        let remaining = match &sim.walls[1] {
            Wall::Cylinder { center, .. } => center.z - axis_z,
            Wall::Plane { .. } => 0.0,
        };
        if skip_descent || remaining <= 1e-9 {
            break;
        }
        let dt = sim.next_dt().min(remaining / u).max(sp.dt_min);
        step(&mut sim, dt)?;
    }
    if let Wall::Cylinder {
        center,
        velocity,
        spin,
        ..
    } = &mut sim.walls[1]
    {
        center.z = axis_z;
        *velocity = dir * u;
        *spin = if scn.pin.rolling { u / r } else { 0.0 };
    }
    let pin_t = |sim: &Sim| -> f64 {
        match &sim.walls[1] {
            Wall::Cylinder { center, .. } => (center - c0).dot(&dir),
            Wall::Plane { .. } => 0.0,
        }
    };
    loop {
        let remaining = end_t - pin_t(&sim);
        if remaining <= 1e-9 {
            break;
        }
        let dt = sim.next_dt().min(remaining / u).max(sp.dt_min);
        step(&mut sim, dt)?;
    }
    sim.walls.truncate(1);
    let t_end = sim.time + scn.pin.rest_time;
    while sim.time < t_end {
        let dt = sim.next_dt().min(t_end - sim.time).max(sp.dt_min);
        step(&mut sim, dt)?;
    }
    let body = main_body(&sim.x, s);
    let debris = sim.len() - body.len();
    let result = describe_particles(&body, s, scn.n_radii, volume, scn.smooth_footprint)?;
    let volume_error = sim.measured_volume() / sim.rest_volume() - 1.0;
    let ps = |t: f64| [c0.x + dir.x * t, c0.y + dir.y * t];
    Ok(TransitionOutcome {
        before: pts,
        particles: sim.len(),
        after: body,
        debris,
        start: start_state,
        result,
        pin_path: [ps(start_t), ps(end_t)],
        pin: [r, axis_z],
        stats: sim.stats,
        sim_time: sim.time,
        wall_seconds: 0.0,
        volume_error,
        step_retries: 0,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_pin_a_hair_above_its_height_skips_the_descent_and_leaves_the_dough_as_a_higher_pass_does()
    {
        // The 2.5 mm blow-up: the pin starts 1e-7 m above its height over a 13 mm sheet, so the
        // descent was one dt_min step, which threw the sheet apart at 24 m/s on every retry.
        let scn = Scenario {
            solver: crate::sph::SolverParams {
                particle_radius: 0.0025,
                dt_max: 0.008,
                ..crate::sph::SolverParams::coupled()
            },
            ..Scenario::default()
        };
        let sheet = InitialShape::Disk {
            radius: 0.06,
            thickness: 0.013,
        };
        let (pts, _) = particles_for(&sheet, scn.solver.spacing());
        let top = pts.iter().fold(0.0f64, |m, p| m.max(p.z));
        let pass = |gap: f64| {
            let action = Action {
                height: top + scn.pin.margin + gap,
                angle: 0.0,
            };
            let skip = skips_descent(&scn, &scn.solver, top, action.height);
            (skip, simulate_transition(&scn, &sheet, action))
        };
        let (skip, hair) = pass(-1e-7);
        assert!(skip);
        let hair = hair.unwrap_or_else(|e| panic!("a pin 1e-7 m above its height: {e}"));
        assert_eq!(hair.step_retries, 0);
        // 1 mm higher, where there never was a descent: the pin rolls 4-5 mm over the sheet in
        // both passes, so the sheet only settles, the same in both up to the pin's wall kernel.
        let (skip, higher) = pass(1e-3);
        assert!(skip);
        let higher = higher.unwrap().result;
        let iou = footprint_iou(&higher, &hair.result, 2e-4);
        assert!(iou > 0.95, "IoU {iou}");
        assert!((higher.thickness - hair.result.thickness).abs() < 1e-3);
        assert!(
            hair.result.radii.iter().all(|&r| r < 0.07),
            "{:?}",
            hair.result.radii
        );
        // A descent longer than an eighth of a step (0.2 mm here) is stepped as before.
        assert!(!skips_descent(
            &scn,
            &scn.solver,
            top,
            top + scn.pin.margin - 1e-3
        ));
        assert!(!skips_descent(&scn, &scn.solver, top, top - 0.004));
    }

    #[test]
    fn a_slab_of_a_state_is_described_as_that_state() {
        let e = DoughShape::ellipse([0.0, 0.0], 0.09, 0.06, 0.0, 36, 0.01);
        let s = 0.004;
        let (pts, vol) = particles_for(&InitialShape::State { state: e.clone() }, s);
        assert!((vol - e.volume()).abs() / e.volume() < 0.05, "{vol}");
        let d = describe_particles(&pts, s, 36, vol, false).unwrap();
        // The lattice edge is within a spacing of the polygon.
        for k in 0..36 {
            let a = d.ray_angle(k);
            assert!((d.radii[k] - e.radius_at(a)).abs() < s, "ray {k}");
        }
        assert!((d.thickness - 0.01).abs() < 0.0015, "{}", d.thickness);
    }

    #[test]
    fn footprint_iou_of_two_offset_disks_is_the_lens_formula() {
        // Two disks of radius r, centres d apart: the lens area 2 r^2 acos(d / 2r) - d/2
        // sqrt(4 r^2 - d^2) over the union 2 pi r^2 - lens.
        let (r, d) = (0.05f64, 0.03f64);
        let a = DoughShape::disk([0.0, 0.0], r, 72, 0.01);
        let b = DoughShape::disk([d, 0.0], r, 72, 0.01);
        let lens = 2.0 * r * r * (d / (2.0 * r)).acos() - 0.5 * d * (4.0 * r * r - d * d).sqrt();
        let theory = lens / (2.0 * std::f64::consts::PI * r * r - lens);
        let got = footprint_iou(&a, &b, 2e-4);
        // The 72-gon inscribed in the circle loses 0.13 % of its area.
        assert!((got - theory).abs() < 0.005, "{got} vs {theory}");
        assert_eq!(footprint_iou(&a, &a, 1e-3), 1.0);
    }

    #[test]
    fn a_turned_lattice_samples_the_same_dough_into_other_particles() {
        let s = 0.004;
        let slab = InitialShape::State {
            state: DoughShape::ellipse([0.01, -0.02], 0.09, 0.06, 0.3, 36, 0.012),
        };
        let (a, va) = particles_for(&slab, s);
        let (b, vb) = particles_for_turned(&slab, s, 30f64.to_radians());
        assert_ne!(a, b);
        // The same dough: volume within a few particles' worth, footprints alike.
        assert!((va - vb).abs() < 0.03 * va, "{va} vs {vb}");
        let da = describe_particles(&a, s, 36, va, true).unwrap();
        let db = describe_particles(&b, s, 36, vb, true).unwrap();
        assert!(footprint_iou(&da, &db, 5e-4) > 0.95);
        // The ball too.
        let ball = InitialShape::Ball { volume: 300e-6 };
        let (c, vc) = particles_for(&ball, s);
        let (d, vd) = particles_for_turned(&ball, s, 30f64.to_radians());
        assert_ne!(c, d);
        assert!((vc - vd).abs() < 0.03 * vc, "{vc} vs {vd}");
    }

    #[test]
    fn the_mean_footprint_of_three_offset_disks_is_where_two_of_them_overlap() {
        // Disks L, M, R of radius r at x = -d, 0, d. Covered by at least two of three:
        // (L n M) u (M n R), as L n R lies inside M; its area is 2 lens(d) - lens(2d), with
        // lens(c) = 2 r^2 acos(c / 2r) - c/2 sqrt(4 r^2 - c^2).
        let (r, d) = (0.08f64, 0.02f64);
        let lens =
            |c: f64| 2.0 * r * r * (c / (2.0 * r)).acos() - 0.5 * c * (4.0 * r * r - c * c).sqrt();
        let disks: Vec<DoughShape> = [-d, 0.0, d]
            .iter()
            .map(|&x| DoughShape::disk([x, 0.0], r, 72, 0.01))
            .collect();
        let m = mean_footprint(&disks, 2.5e-4, 72).unwrap();
        let theory = 2.0 * lens(d) - lens(2.0 * d);
        assert!(
            (m.area() - theory).abs() < 0.01 * theory,
            "area {} vs {theory}",
            m.area()
        );
        assert!(
            m.center[0].abs() < 5e-4 && m.center[1].abs() < 5e-4,
            "{:?}",
            m.center
        );
        // The volume is the disks' (each pi r^2 x 1 cm), spread over the smaller footprint.
        let v = disks[0].volume();
        assert!((m.volume() - v).abs() < 0.01 * v, "{} vs {v}", m.volume());
        // One shape is itself; identical shapes give themselves back to the grid's accuracy.
        assert_eq!(mean_footprint(&disks[..1], 1e-3, 72).unwrap(), disks[0]);
        let same = mean_footprint(&[disks[1].clone(), disks[1].clone()], 2.5e-4, 72).unwrap();
        assert!(footprint_iou(&same, &disks[1], 2e-4) > 0.995);
        assert!(mean_footprint(&[], 1e-3, 36).is_err());
    }

    #[test]
    fn the_box_filter_is_the_windowed_mean_with_zeros_outside() {
        let mut g = ScalarGrid::new(0.0, 0.0, 1.0, 7, 5);
        for (k, v) in g.data.iter_mut().enumerate() {
            *v = ((k * 37) % 11) as f32;
        }
        let orig = g.clone();
        box_blur(&mut g, 2);
        for j in 0..5i64 {
            for i in 0..7i64 {
                // Separable: the mean over rows of the means over columns, zeros outside.
                let mut sum = 0.0f32;
                for dj in -2..=2i64 {
                    for di in -2..=2i64 {
                        let (x, y) = (i + di, j + dj);
                        if (0..7).contains(&x) && (0..5).contains(&y) {
                            sum += orig.get(x as usize, y as usize);
                        }
                    }
                }
                let want = sum / 25.0;
                let got = g.get(i as usize, j as usize);
                assert!((got - want).abs() < 1e-4, "({i}, {j}): {got} vs {want}");
            }
        }
    }

    /// Worst 1 - IoU over turns of 1-5 degrees between the description of turned particles and
    /// the turned description of the particles, for a plate-aligned lattice slab of an ellipse
    /// (the staircase edge of a particle body).
    fn worst_turn_error(smooth: bool) -> f64 {
        let e = DoughShape::ellipse([0.0, 0.0], 0.10, 0.065, 0.3, 36, 0.012);
        let s = 0.006;
        let (pts, vol) = particles_for(&InitialShape::State { state: e }, s);
        let d0 = describe_particles(&pts, s, 36, vol, smooth).unwrap();
        let c = d0.center;
        let mut worst = 0.0f64;
        for deg in 1..=5 {
            let a = (deg as f64).to_radians();
            let (sn, cs) = a.sin_cos();
            let turned: Vec<V3> = pts
                .iter()
                .map(|p| {
                    let (dx, dy) = (p.x - c[0], p.y - c[1]);
                    V3::new(c[0] + cs * dx - sn * dy, c[1] + sn * dx + cs * dy, p.z)
                })
                .collect();
            let d1 = describe_particles(&turned, s, 36, vol, smooth).unwrap();
            let expected = DoughShape {
                theta: d0.theta + a,
                ..d0.clone()
            };
            worst = worst.max(1.0 - footprint_iou(&d1, &expected, 5e-4));
        }
        worst
    }

    #[test]
    fn the_scenario_switch_smooths_what_a_transition_reports() {
        let mut scn =
            Scenario::from_toml_str("smooth_footprint = true\n[pin]\nrest_time = 0.0\n", "test")
                .unwrap();
        assert!(scn.smooth_footprint);
        scn.solver.particle_radius = 0.003;
        let start = InitialShape::Ball { volume: 20e-6 };
        let pass = Action {
            height: 0.012,
            angle: 0.0,
        };
        let on = simulate_transition(&scn, &start, pass).unwrap();
        scn.smooth_footprint = false;
        let off = simulate_transition(&scn, &start, pass).unwrap();
        // Each run reports its particles described its own way (the pass goes through the
        // described centre, so the particles themselves differ in the last digits too).
        let s = scn.solver.spacing();
        let (_, vol) = particles_for(&start, s);
        let described = |x: &[V3], smooth| describe_particles(x, s, scn.n_radii, vol, smooth);
        assert_eq!(on.result, described(&on.after, true).unwrap());
        assert_eq!(off.result, described(&off.after, false).unwrap());
        assert_ne!(on.result, described(&on.after, false).unwrap());
    }

    #[test]
    fn with_a_smoothed_footprint_turning_the_particles_turns_their_description() {
        // Measured: 0.0053 smoothed, 0.061 as the particles stamp it (the default, which the
        // shipped table was made with).
        let (smoothed, raw) = (worst_turn_error(true), worst_turn_error(false));
        assert!(smoothed < 0.01, "smoothed: worst 1 - IoU {smoothed:.4}");
        assert!(
            raw > 3.0 * smoothed,
            "raw {raw:.4} against smoothed {smoothed:.4}"
        );
    }

    #[test]
    fn a_state_moved_on_the_plate_samples_into_the_same_particles_moved_with_it() {
        let local = DoughShape::ellipse([0.0, 0.0], 0.09, 0.06, 0.0, 36, 0.012);
        let s = 0.006;
        let (a, va) = particles_for(
            &InitialShape::State {
                state: local.clone(),
            },
            s,
        );
        let (phi, t) = (0.9f64, [0.031, -0.017]);
        let moved = DoughShape {
            center: t,
            theta: phi,
            ..local.clone()
        };
        let (b, vb) = particles_for(&InitialShape::State { state: moved }, s);
        assert_eq!(a.len(), b.len());
        assert_eq!(va, vb);
        let (sn, cs) = phi.sin_cos();
        for (p, q) in a.iter().zip(&b) {
            let r = V3::new(t[0] + p.x * cs - p.y * sn, t[1] + p.x * sn + p.y * cs, p.z);
            assert!((r - q).norm() < 1e-12, "{p} -> {q}, expected {r}");
        }
        // theta = 0 is the plate-aligned lattice of tables made before, to the bit.
        let plain: Vec<V3> = {
            let n = (0.09f64 / s).ceil() as i64 + 1;
            let nz = (0.012f64 / s).round() as usize;
            let sz = 0.012 / nz as f64;
            let mut v = Vec::new();
            for k in 0..nz {
                for j in -n..n {
                    for i in -n..n {
                        let p = [(i as f64 + 0.5) * s, (j as f64 + 0.5) * s];
                        if local.contains(p) {
                            v.push(V3::new(p[0], p[1], (k as f64 + 0.5) * sz));
                        }
                    }
                }
            }
            v
        };
        assert_eq!(a, plain);
    }

    #[test]
    fn a_particle_thrown_off_the_body_is_debris_and_a_large_second_piece_is_kept() {
        let s = 0.006;
        let mut x: Vec<V3> = (0..10)
            .flat_map(|i| (0..10).map(move |j| V3::new(i as f64 * s, j as f64 * s, 0.5 * s)))
            .collect();
        let body = x.len();
        x.push(V3::new(1.4, 0.0, 0.003));
        assert_eq!(main_body(&x, s).len(), body);
        // A second piece of 9 particles (over 5 % of 110) is dough, not debris.
        x.pop();
        x.extend((0..9).map(|k| V3::new(0.3 + (k % 3) as f64 * s, (k / 3) as f64 * s, 0.5 * s)));
        assert_eq!(main_body(&x, s).len(), body + 9);
    }

    #[test]
    fn the_ball_sample_has_the_ball_volume() {
        let (pts, vol) = particles_for(&InitialShape::Ball { volume: 300e-6 }, 0.004);
        assert!((vol - 300e-6).abs() / 300e-6 < 0.03, "{vol}");
        assert!(pts.iter().all(|p| p.z > 0.0));
    }

    /// One pass along x at `height` over a ball of `volume`.
    fn pass_over_ball(
        scn: &Scenario,
        volume: f64,
        height: f64,
    ) -> Result<TransitionOutcome, TransitionError> {
        simulate_transition(
            scn,
            &InitialShape::Ball { volume },
            Action { height, angle: 0.0 },
        )
    }

    #[test]
    fn a_non_positive_pin_height_is_refused() {
        let e = pass_over_ball(&Scenario::default(), 1e-6, 0.0);
        assert!(matches!(e, Err(TransitionError::BadAction(_))));
    }

    /// `f` run on its own thread; a panic naming `what` if it takes more than `secs` (what
    /// used to hang fails instead of holding the test suite).
    fn within<T: Send + 'static>(
        secs: u64,
        what: &str,
        f: impl FnOnce() -> T + Send + 'static,
    ) -> T {
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            let _ = tx.send(f());
        });
        rx.recv_timeout(std::time::Duration::from_secs(secs))
            .unwrap_or_else(|_| panic!("{what}: no answer within {secs} s"))
    }

    /// The lutgen tests' tiny scenario: a 20 cm^3 ball in 3 mm particles, no rest.
    fn tiny() -> Scenario {
        let mut s = Scenario::default();
        s.solver.particle_radius = 0.003;
        s.pin.rest_time = 0.0;
        s.pin.speed = 0.3;
        s
    }

    const TINY_BALL: InitialShape = InitialShape::Ball { volume: 20e-6 };

    #[test]
    fn a_nan_angle_is_refused_in_the_action_and_in_the_scenario_instead_of_never_ending() {
        let scn = tiny();
        let e = within(60, "a NaN action angle", move || {
            simulate_transition(
                &scn,
                &TINY_BALL,
                Action {
                    height: 0.008,
                    angle: f64::NAN,
                },
            )
            .map(|o| o.sim_time)
        });
        assert!(
            matches!(e, Err(TransitionError::BadAngle(a)) if a.is_nan()),
            "{e:?}"
        );
        // A scenario built in code, not read from a file, is checked by the transition.
        let mut scn = tiny();
        scn.lut.angles_deg = vec![0.0, f64::NAN];
        let e = within(60, "a NaN grid angle", move || {
            let a = crate::lutgen::action_of(&scn, 1);
            simulate_transition(&scn, &TINY_BALL, a).map(|o| o.sim_time)
        });
        let msg = format!("{}", e.unwrap_err());
        assert!(msg.contains("lut.angles_deg"), "{msg}");
    }

    #[test]
    fn a_pass_that_cannot_finish_within_the_step_limit_is_refused_before_it_starts() {
        // Valid numbers each, hopeless together: a 2 s rest in steps of at most 10 us is 200 000
        // steps; a pass of some 8 cm at 1 mm/s in steps of at most 0.1 ms, 780 000.
        let mut rest = tiny();
        rest.solver.dt_max = 1e-5;
        rest.pin.rest_time = 2.0;
        let mut creep = tiny();
        creep.solver.dt_max = 1e-4;
        creep.pin.speed = 1e-3;
        // The fewest steps each must take, from the scenario alone: the rest in steps of
        // dt_max; the pin, which rolls from the centroid to pin.radius + pin.margin past the
        // dough's front edge, at least that far at pin.speed in steps of dt_max.
        let rest_steps = rest.pin.rest_time / rest.solver.dt_max;
        let creep_steps =
            (creep.pin.radius + creep.pin.margin) / (creep.pin.speed * creep.solver.dt_max);
        for (name, scn, fewest) in [("rest", rest, rest_steps), ("creep", creep, creep_steps)] {
            assert!(fewest > MAX_TRANSITION_STEPS as f64, "{name}: {fewest}");
            let e = within(60, name, move || {
                pass_over_ball(&scn, 20e-6, 0.008).map(|o| o.sim_time)
            });
            // Refused before it starts, not stopped at the limit: a pass stopped in its loop
            // says "took N steps by t = ..." (the next test), one refused at the start says how
            // many it would take, an estimate made before the first step, which is at least the
            // count above. (Not a wall-clock bound: "refused at once" is this branch, not a time.)
            match e {
                Err(TransitionError::TooLong { what, limit }) => {
                    assert_eq!(limit, MAX_TRANSITION_STEPS);
                    assert!(!what.contains("took"), "{name}: {what}");
                    let estimate: f64 = what
                        .strip_prefix("would take at least ")
                        .and_then(|tail| tail.split_whitespace().next())
                        .and_then(|n| n.parse().ok())
                        .unwrap_or_else(|| panic!("{name}: no estimate in {what:?}"));
                    // The message rounds the estimate to 4 digits.
                    assert!(
                        estimate >= fewest * (1.0 - 1e-3),
                        "{name}: {estimate} < {fewest}"
                    );
                }
                other => panic!("{name}: expected TooLong, got {other:?}"),
            }
        }
    }

    #[test]
    fn a_pass_that_reaches_the_step_limit_is_stopped_there() {
        let scn = tiny();
        let pass = Action {
            height: 0.008,
            angle: 0.0,
        };
        let full = simulate_transition(&scn, &TINY_BALL, pass).unwrap();
        assert_eq!(full.step_retries, 0);
        let n = full.stats.steps;
        // Exactly its steps is enough; one fewer stops it in the loop (the pin's travel and the
        // rest alone need fewer steps of dt_max, so it is not refused at the start).
        let same = simulate_transition_capped(&scn, &TINY_BALL, pass, n).unwrap();
        assert_eq!(same.result, full.result);
        match simulate_transition_capped(&scn, &TINY_BALL, pass, n - 1) {
            Err(TransitionError::TooLong { what, limit }) => {
                assert_eq!(limit, n - 1);
                assert!(what.contains(&format!("took {} steps", n - 1)), "{what}");
            }
            other => panic!("expected TooLong, got {:?}", other.map(|o| o.stats.steps)),
        }
    }

    #[test]
    fn too_many_particles_are_refused_before_sampling_naming_the_estimate() {
        // 0.2 mm particles (spacing 0.4 mm) in the 300 cm^3 ball: 300e-6 / 0.4e-3^3 = 4.69e6.
        let ball = InitialShape::Ball { volume: 300e-6 };
        match particle_estimate(&ball, 4e-4) {
            Err(SolverError::TooManyParticles {
                estimate, limit, ..
            }) => {
                assert!((estimate - 300e-6 / 6.4e-11).abs() < 1.0, "{estimate}");
                assert_eq!(limit, MAX_PARTICLES);
            }
            other => panic!("expected TooManyParticles, got {other:?}"),
        }
        // Within the limit the estimate is what the sampler makes, to the lattice's edge.
        let est = particle_estimate(&ball, 0.006).unwrap();
        let (pts, _) = particles_for(&ball, 0.006);
        assert!(
            (pts.len() as f64 / est - 1.0).abs() < 0.05,
            "{} vs {est}",
            pts.len()
        );
        // 1e-300 used to overflow the lattice's index (`as i64 + 1`) into "no particles".
        assert!(matches!(
            particle_estimate(&ball, 2e-300),
            Err(SolverError::TooManyParticles { .. })
        ));
        let b = ball.clone();
        assert!(within(10, "sampling at 2e-300", move || particles_for(
            &b, 2e-300
        )
        .0
        .is_empty()));
        for bad in [0.0, -0.006, f64::NAN, f64::INFINITY] {
            assert!(
                matches!(
                    particle_estimate(&ball, bad),
                    Err(SolverError::BadParam { .. })
                ),
                "spacing {bad}"
            );
        }
        // A star with one 500 m spike has little volume and a box of 3e10 lattice cells.
        let mut spike = DoughShape::disk([0.0, 0.0], 0.05, 36, 0.01);
        spike.radii[0] = 500.0;
        let spike = InitialShape::State { state: spike };
        assert!(spike.volume() / 0.006f64.powi(3) < MAX_PARTICLES as f64);
        let e = particle_estimate(&spike, 0.006).unwrap_err().to_string();
        assert!(e.contains("sampling box"), "{e}");
        // The transition refuses a start state too big for its resolution with the reason, not
        // with "the dough has no particles".
        let sheet = InitialShape::Disk {
            radius: 20.0,
            thickness: 0.01,
        };
        let e = simulate_transition(
            &tiny(),
            &sheet,
            Action {
                height: 0.008,
                angle: 0.0,
            },
        )
        .unwrap_err();
        assert!(
            matches!(
                e,
                TransitionError::Solver(SolverError::TooManyParticles { .. })
            ),
            "{e}"
        );
    }

    #[test]
    fn a_pass_that_keeps_blowing_up_is_refused_after_the_retries() {
        // A pin at 1 mm/s puts the limit at 1 cm/s: the ball falling onto the plate for one
        // 8 ms step already moves faster, on every try.
        let mut scn = Scenario::default();
        scn.solver.particle_radius = 0.005;
        scn.pin.speed = 1e-3;
        let e = pass_over_ball(&scn, 100e-6, 0.02);
        match e {
            Err(TransitionError::Diverged {
                p90_speed,
                limit,
                retries,
                ..
            }) => {
                assert_eq!(retries, STEP_RETRIES);
                assert!(p90_speed > limit, "{p90_speed} {limit}");
                assert!((limit - DIVERGED_SPEED_FACTOR * 1e-3).abs() < 1e-12);
            }
            other => panic!(
                "expected a divergence, got {:?}",
                other.map(|o| o.step_retries)
            ),
        }
    }

    #[test]
    fn the_plants_blown_up_pass_is_rerun_with_shorter_steps_and_the_dough_stays_on_the_plate() {
        // Seen in `rodyman stretch --target circle:0.17`: the plant (the LUT's scenario at 2.5 mm
        // particles) rolls 14 mm at -45 degrees on the ball, then 12 mm at 140 degrees on the
        // slab. With 8 ms steps the second pass threw half the particles 0.6-0.8 m along its
        // axis (90th-percentile speed 46 m/s) and the describer reported 0.8 m rays.
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios/default_lut.toml");
        let mut scn = Scenario::from_file(std::path::Path::new(path)).unwrap();
        scn.solver.particle_radius = 0.0025;
        let pass = |start: &InitialShape, height: f64, deg: f64| {
            simulate_transition(
                &scn,
                start,
                Action {
                    height,
                    angle: f64::to_radians(deg),
                },
            )
            .unwrap()
        };
        let first = pass(&InitialShape::Ball { volume: 300e-6 }, 0.014, -45.0);
        assert_eq!(first.step_retries, 0);
        let slab = InitialShape::State {
            state: first.result.clone(),
        };
        let second = pass(&slab, 0.012, 140.0);
        assert!(second.step_retries >= 1, "the first try was not caught");
        // A 12 mm pass on a ~14 mm slab of 9 cm radius spreads it by a few centimetres at most.
        let c = second.result.center;
        let far = second
            .after
            .iter()
            .map(|p| (p.x - c[0]).hypot(p.y - c[1]))
            .fold(0.0, f64::max);
        assert!(far < 0.16, "a particle {far} m from the centre");
        assert!(second.result.radii.iter().all(|&r| r < 0.16));
        assert!(second.stats.max_speed < 20.0 * scn.pin.speed);
    }
}
