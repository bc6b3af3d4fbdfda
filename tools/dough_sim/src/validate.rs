//! Validation of the simulator against theory (DESIGN.md section 8), run by the tests and by
//! `rodyman lutgen validate`:
//!
//! - `volume`: a rolling-pin pass on a thick disk, then the pin lifted and the scenario's rest
//!   time, as in a transition; the volume from the median particle density at the end against
//!   the dough's volume (incompressibility, limit 1 %), with the largest deviation during the
//!   pass beside it, and the colour-field volume's change over the run, a geometric estimate
//!   independent of the densities the pressure solve drives to rho0 (limit
//!   [`COLOUR_VOLUME_LIMIT`], set by that estimate's resolution);
//! - `stefan_squeeze`: a disk squeezed between the plate and a parallel plate moving down at a
//!   constant speed, no gravity; the force on the moving plate against lubrication theory
//!   `F = 3 pi mu R^4 (-dh/dt) / (2 h^3)` with `R = sqrt(V / (pi h))` (limit 10 %);
//! - `gravity_slump`: the default ball slumping on the plate; the radius of its footprint at a late
//!   time against Huppert 1982, `r = 0.894 (rho g V^3 t / (3 mu))^(1/8)` (limit 10 %);
//! - `calendering_exit`: a strip 3 gaps thick rolled by the pin at a gap, no gravity; the
//!   thickness left behind the pin (particle volume over footprint area, in the middle of the
//!   strip) against Middleman's lubrication theory for that feed and that pin
//!   ([`calendering_exit_thickness`]: 1.145 x gap; DESIGN.md's 1.226 x gap is the flooded limit
//!   with `R >> gap`, which this strip and pin are not) (limit 10 %).
//!
//! Each case has a coarse level (tests: seconds to tens of seconds on 2 cores) and a fine one
//! (`validate`, minutes); the numbers are what they are at that level, never tuned to pass.

use std::f64::consts::PI;
use std::time::Instant;

use nalgebra::Vector3;

use crate::scenario::{InitialShape, PinSpec};
use crate::sph::{Sim, SolverError, SolverParams, Wall};
use crate::transition::{describe_particles, particles_for};

type V3 = Vector3<f64>;

/// Resolution of a validation run.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// For the test suite.
    Coarse,
    /// For `rodyman lutgen validate`.
    Fine,
}

/// One case's outcome.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct CaseResult {
    /// Case name.
    pub name: &'static str,
    /// |measured - theory| / |theory|.
    pub rel_error: f64,
    /// Measured value (SI units).
    pub measured: f64,
    /// Theory value.
    pub theory: f64,
    /// Largest relative error accepted.
    pub limit: f64,
    /// Whether rel_error <= limit.
    pub passed: bool,
    /// Particle radius used, m.
    pub particle_radius: f64,
    /// Particles.
    pub particles: usize,
    /// Wall-clock seconds.
    pub wall_seconds: f64,
    /// Largest relative error seen during the run, where the case tracks it (volume: every step
    /// of the pass and the rest).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub peak_rel_error: Option<f64>,
    /// Volume case: signed relative change of the colour-field volume over the run, for
    /// comparison with the density-based `measured`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub colour_rel_error: Option<f64>,
    /// Volume case: largest |`colour_rel_error`| accepted; `passed` needs both limits.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub colour_limit: Option<f64>,
}

/// Largest change of the colour-field volume ([`Sim::colour_volume`]) the `volume` case
/// accepts over its run. The colour field is the independent check: a kernel sum evaluated at
/// voxels and thresholded at one half, i.e. where the particles are, not the particle densities
/// IISPH drives to rho0 by construction (a body that lost particles through a wall, or whose
/// particles piled into one another while the density sums read rho0, shows here). It is a
/// coarse one, and the limit is its resolution, not a tuning:
/// - its c = 1/2 level on a disordered free surface lies a few hundredths of a spacing from
///   where it lay on the start lattice, and the rested sheet has about 100 m^2 of free surface
///   per m^3 (top 1 / 19 mm, rim 2 / 45 mm; the plate face is bounded by the wall): 0.1 spacing
///   would be 4 % at the coarse 4 mm. Measured at the end of the run: -2.6 % (split) and
///   +3.6 % (coupled) coarse, -2.0 % and +1.8 % fine;
/// - it sees 70 to 85 % of a real uniform compression of a block (sph.rs:
///   `the_colour_volume_sees_a_lattice_compressed_or_expanded_by_its_geometry`), less on
///   thinner bodies.
///
/// So 5 % flags a gain or loss of some 6 to 10 % of the dough that the density would not show;
/// the 1 % judgement stays with the density.
pub const COLOUR_VOLUME_LIMIT: f64 = 0.05;

/// Names of the cases, in order.
pub const CASES: [&str; 4] = [
    "volume",
    "stefan_squeeze",
    "gravity_slump",
    "calendering_exit",
];

fn plate() -> Wall {
    Wall::Plane {
        point: V3::zeros(),
        normal: V3::new(0.0, 0.0, 1.0),
        velocity: V3::zeros(),
    }
}

fn result(
    name: &'static str,
    measured: f64,
    theory: f64,
    limit: f64,
    sim: &Sim,
    t0: Instant,
) -> CaseResult {
    let rel_error = ((measured - theory) / theory).abs();
    CaseResult {
        name,
        rel_error,
        measured,
        theory,
        limit,
        passed: rel_error <= limit,
        particle_radius: sim.params.particle_radius,
        particles: sim.len(),
        wall_seconds: t0.elapsed().as_secs_f64(),
        peak_rel_error: None,
        colour_rel_error: None,
        colour_limit: None,
    }
}

/// Runs case `name` at `level` with the default solver; `None` for an unknown name.
pub fn run_case(name: &str, level: Level) -> Option<Result<CaseResult, SolverError>> {
    run_case_with(name, level, &SolverParams::default())
}

/// Runs case `name` at `level` with the numerical settings of `base` (iterations, tolerances,
/// Uzawa coupling, CFL); the case sets the physics (radius, viscosity, gravity) itself.
pub fn run_case_with(
    name: &str,
    level: Level,
    base: &SolverParams,
) -> Option<Result<CaseResult, SolverError>> {
    Some(match name {
        "volume" => volume(level, base),
        "stefan_squeeze" => stefan_squeeze(level, base),
        "gravity_slump" => gravity_slump(level, base),
        "calendering_exit" => calendering(level, base),
        _ => return None,
    })
}

fn volume(level: Level, base: &SolverParams) -> Result<CaseResult, SolverError> {
    let t0 = Instant::now();
    let r = match level {
        Level::Coarse => 0.002,
        Level::Fine => 0.0015,
    };
    let params = SolverParams {
        particle_radius: r,
        ..base.clone()
    };
    let disk = InitialShape::Disk {
        radius: 0.04,
        thickness: 0.024,
    };
    let (pts, vol) = particles_for(&disk, params.spacing());
    let u = 0.2;
    let pin = Wall::Cylinder {
        center: V3::new(-0.04 - 0.025 - 0.005, 0.0, 0.016 + 0.025),
        axis: V3::new(0.0, 1.0, 0.0),
        radius: 0.025,
        velocity: V3::new(u, 0.0, 0.0),
        spin: u / 0.025,
    };
    let mut sim = Sim::new(
        params.clone(),
        pts,
        vol * params.density,
        vec![plate(), pin],
    )?;
    // Volume from the interior density (the median particle density; see
    // `Sim::median_density_volume`): it reads lattice bodies 4 to 8 layers thick within 0.5 %
    // and a 3 % expansion of them within 0.2 % (sph.rs's tests). The rested dough here is
    // about 19 mm thick, 4.7 layers at the coarse level.
    let voxel = 0.25 * params.spacing();
    let colour_start = sim.colour_volume(voxel);
    let mut peak = 0.0f64;
    // Steps to `until`, keeping the largest volume error seen.
    let run_to = |sim: &mut Sim, until: f64, peak: &mut f64| -> Result<(), SolverError> {
        while sim.time < until {
            sim.step()?;
            *peak = peak.max((sim.median_density_volume() / vol - 1.0).abs());
        }
        Ok(())
    };
    run_to(&mut sim, 0.16 / u, &mut peak)?;
    // Then as in every transition the LUT records: the pin lifts and the dough rests for the
    // scenario's rest time; the volume is judged there, on the state the table stores. During
    // the pass the dough stretched behind and over the pin expands (pressure is clamped at
    // zero, so nothing resists tension: median density down to 0.85 rho0 with 2 mm particles)
    // and closes up again within the rest. The peak is an upper bound on that expansion: where
    // the sheet under and behind the pin is under 4 layers thick the median reads surface
    // particles too (a 3-layer lattice reads 10 % high).
    sim.walls.truncate(1);
    let t_end = sim.time + PinSpec::default().rest_time;
    run_to(&mut sim, t_end, &mut peak)?;
    let measured = sim.median_density_volume();
    peak = peak.max((measured / vol - 1.0).abs());
    let mut r = result("volume", measured, vol, 0.01, &sim, t0);
    r.peak_rel_error = Some(peak);
    // The colour-field volume, calibrated on the start (its voxel and kernel discretisation
    // cancel there): geometry, independent of the densities, judged at its own resolution
    // ([`COLOUR_VOLUME_LIMIT`]: it depends on how the rough surface lies, not only on the
    // volume, and drifts by percents during the rest at a constant density).
    let colour = sim.colour_volume(voxel) / colour_start - 1.0;
    r.colour_rel_error = Some(colour);
    r.colour_limit = Some(COLOUR_VOLUME_LIMIT);
    r.passed = r.passed && colour.abs() <= COLOUR_VOLUME_LIMIT;
    Ok(r)
}

fn stefan_squeeze(level: Level, base: &SolverParams) -> Result<CaseResult, SolverError> {
    let t0 = Instant::now();
    let (r, r0, h0) = match level {
        Level::Coarse => (0.002, 0.05, 0.016),
        Level::Fine => (0.0015, 0.05, 0.012),
    };
    let params = SolverParams {
        particle_radius: r,
        gravity: 0.0,
        ..base.clone()
    };
    let disk = InitialShape::Disk {
        radius: r0,
        thickness: h0,
    };
    let (pts, vol) = particles_for(&disk, params.spacing());
    let u = 0.002;
    let top = Wall::Plane {
        point: V3::new(0.0, 0.0, h0),
        normal: V3::new(0.0, 0.0, -1.0),
        velocity: V3::new(0.0, 0.0, -u),
    };
    let mut sim = Sim::new(
        params.clone(),
        pts,
        vol * params.density,
        vec![plate(), top],
    )?;
    // Squeeze by a sixth of the gap (the flow settles within a few steps: Stokes), then average
    // the force over the last third against the theory at each step's gap.
    let t_end = h0 / 6.0 / u;
    let (mut fm, mut ft, mut n) = (0.0, 0.0, 0usize);
    while sim.time < t_end {
        sim.step()?;
        if sim.time > t_end * 2.0 / 3.0 {
            let h = match &sim.walls[1] {
                Wall::Plane { point, .. } => point.z,
                Wall::Cylinder { .. } => h0,
            };
            let radius = (vol / (PI * h)).sqrt();
            fm += sim.wall_force(1).z;
            ft += 3.0 * PI * params.viscosity * radius.powi(4) * u / (2.0 * h.powi(3));
            n += 1;
        }
    }
    let n = n.max(1) as f64;
    Ok(result("stefan_squeeze", fm / n, ft / n, 0.1, &sim, t0))
}

fn gravity_slump(level: Level, base: &SolverParams) -> Result<CaseResult, SolverError> {
    let t0 = Instant::now();
    let r = match level {
        Level::Coarse => 0.0025,
        Level::Fine => 0.002,
    };
    let params = SolverParams {
        particle_radius: r,
        ..base.clone()
    };
    let (pts, vol) = particles_for(&InitialShape::Ball { volume: 300e-6 }, params.spacing());
    let mut sim = Sim::new(params.clone(), pts, vol * params.density, vec![plate()])?;
    // Late enough for the similarity solution (radius about four times the height).
    let t_end = 3.0;
    while sim.time < t_end {
        sim.step()?;
    }
    let s = describe_particles(&sim.x, params.spacing(), 72, vol, false)
        .map_err(|_| SolverError::NoParticles)?;
    let measured = (s.area() / PI).sqrt();
    let theory = 0.894
        * (params.density * params.gravity * vol.powi(3) * sim.time / (3.0 * params.viscosity))
            .powf(0.125);
    Ok(result("gravity_slump", measured, theory, 0.1, &sim, t0))
}

fn calendering(level: Level, base: &SolverParams) -> Result<CaseResult, SolverError> {
    let t0 = Instant::now();
    let (r, gap) = match level {
        Level::Coarse => (0.0015, 0.008),
        Level::Fine => (0.001, 0.008),
    };
    let params = SolverParams {
        particle_radius: r,
        gravity: 0.0,
        ..base.clone()
    };
    let s = params.spacing();
    // A strip 3 gaps thick, wide across the pass so that the middle flows as in plane strain.
    let (len, width, thick) = (0.12, 0.06, 3.0 * gap);
    let (nx, ny, nz) = (
        (len / s).round() as usize,
        (width / s).round() as usize,
        (thick / s).round() as usize,
    );
    let mut pts = Vec::with_capacity(nx * ny * nz);
    for k in 0..nz {
        for j in 0..ny {
            for i in 0..nx {
                pts.push(V3::new(
                    (i as f64 + 0.5) * s - 0.5 * len,
                    (j as f64 + 0.5) * s - 0.5 * width,
                    (k as f64 + 0.5) * s,
                ));
            }
        }
    }
    let vol = pts.len() as f64 * s * s * s;
    let (u, rp) = (0.1, 0.025);
    let pin = Wall::Cylinder {
        center: V3::new(-0.5 * len - rp - 0.005, 0.0, gap + rp),
        axis: V3::new(0.0, 1.0, 0.0),
        radius: rp,
        velocity: V3::new(u, 0.0, 0.0),
        spin: u / rp,
    };
    let mut sim = Sim::new(
        params.clone(),
        pts,
        vol * params.density,
        vec![plate(), pin],
    )?;
    // Roll until the pin is three quarters along the strip: behind it lies the rolled sheet.
    let x_stop = 0.25 * len;
    loop {
        let x = match &sim.walls[1] {
            Wall::Cylinder { center, .. } => center.x,
            Wall::Plane { .. } => x_stop,
        };
        if x >= x_stop {
            break;
        }
        sim.step()?;
    }
    // Thickness = particle volume over footprint area in a window behind the pin, away from the
    // strip's start and sides.
    let (x0, x1) = (-0.5 * len + 0.02, x_stop - 0.03);
    let y1 = 0.25 * width;
    let count = sim
        .x
        .iter()
        .filter(|p| p.x > x0 && p.x < x1 && p.y.abs() < y1)
        .count();
    let vp = sim.rest_volume() / sim.len() as f64;
    let measured = count as f64 * vp / ((x1 - x0) * 2.0 * y1);
    let theory = calendering_exit_thickness(gap, thick, rp, PinProfile::Circle);
    Ok(result("calendering_exit", measured, theory, 0.1, &sim, t0))
}

/// Shape of the gap under the pin in the lubrication integral.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PinProfile {
    /// `h = gap + x^2 / (2 R)`: Middleman's approximation, good for `R >> gap`.
    Parabola,
    /// `h = gap + R - sqrt(R^2 - x^2)`: the pin as it is.
    Circle,
}

/// Lubrication theory of calendering (Middleman 1977, ch. 7) for a sheet `feed` thick rolled at
/// `gap` by a pin of radius `pin_radius` over a plate, both surfaces at the pin's speed in its
/// frame: the pressure is zero where the sheet meets the pin and where it leaves with
/// `dp/dx = 0`, so the exit thickness `h_e` solves `int (h - h_e) / h^3 dx = 0` from entry to
/// exit. A flooded entry with the parabola gives the classic `1.226 x gap`; the validation's
/// strip (3 gaps thick) under a pin of 3 gaps radius gives 1.145 x gap with the circle (1.169
/// with the parabola): a starved feed leaves a thinner sheet.
pub fn calendering_exit_thickness(
    gap: f64,
    feed: f64,
    pin_radius: f64,
    profile: PinProfile,
) -> f64 {
    let r = pin_radius;
    let h = |x: f64| match profile {
        PinProfile::Parabola => gap + x * x / (2.0 * r),
        PinProfile::Circle => gap + r - (r * r - x * x).max(0.0).sqrt(),
    };
    // Where the gap is `t` thick (downstream side); the circle's gap stops growing at x = R.
    let x_at = |t: f64| match profile {
        PinProfile::Parabola => (2.0 * r * (t - gap)).sqrt(),
        PinProfile::Circle => {
            let d = (t - gap).min(r);
            (r * r - (r - d) * (r - d)).sqrt()
        }
    };
    let x_in = -x_at(feed);
    // Simpson on a fine grid: the integrand is smooth and bounded (h >= gap).
    let residual = |he: f64| {
        let (a, b) = (x_in, x_at(he));
        let n = 4000;
        let step = (b - a) / n as f64;
        let f = |x: f64| (h(x) - he) / h(x).powi(3);
        let mut sum = f(a) + f(b);
        for i in 1..n {
            sum += f(a + i as f64 * step) * if i % 2 == 1 { 4.0 } else { 2.0 };
        }
        sum * step / 3.0
    };
    // The residual falls from positive (h_e at the gap: all the film thicker than the exit) to
    // negative before h_e reaches the feed; bisection on that bracket.
    let (mut lo, mut hi) = (gap * (1.0 + 1e-9), feed.min(1.5 * gap));
    for _ in 0..80 {
        let mid = 0.5 * (lo + hi);
        if residual(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_flooded_entry_gives_middlemans_1_226_and_a_starved_one_a_thinner_sheet() {
        // Middleman's published solution: lambda = 0.475, exit = (1 + lambda^2) x gap.
        let (gap, r) = (0.008, 0.025);
        let flooded = calendering_exit_thickness(gap, 1e4 * gap, r, PinProfile::Parabola) / gap;
        assert!(
            (flooded - 1.226).abs() < 0.001,
            "flooded parabola {flooded}"
        );
        // Less feed, thinner sheet, never below the gap; the circle's gap opens faster than the
        // parabola's, so the same feed meets the pin nearer the nip.
        let mut last = 1.0;
        for feed in [1.5, 2.0, 3.0, 4.0, 6.0] {
            let e = calendering_exit_thickness(gap, feed * gap, r, PinProfile::Parabola) / gap;
            assert!(e > last && e < flooded, "feed {feed}: {e}");
            let c = calendering_exit_thickness(gap, feed * gap, r, PinProfile::Circle) / gap;
            assert!(c > 1.0 && c < e, "feed {feed}: circle {c}, parabola {e}");
            last = e;
        }
        // A pin much larger than the gap: the circle is the parabola.
        let big = 100.0 * gap;
        let (p, c) = (
            calendering_exit_thickness(gap, 3.0 * gap, big, PinProfile::Parabola),
            calendering_exit_thickness(gap, 3.0 * gap, big, PinProfile::Circle),
        );
        assert!((p - c).abs() / p < 1e-3, "parabola {p} circle {c}");
    }
}
