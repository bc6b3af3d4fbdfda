//! Scenario files (TOML): everything a transition or a LUT depends on, so that a LUT records its
//! provenance as the scenario text and two shards can check they simulated the same thing.
//!
//! Defaults come from `hw_config` (dough volume, density, radius count, lowest pin height) and from
//! the chapter (section 9.8.2: 1.25 mm particles, 250 Pa s, the 7 x 8 action grid). Every table
//! refuses unknown keys so that a typo is an error, not a silently ignored setting.

use std::path::Path;

use hw_config::dough::DoughShape;
use hw_config::plate::DoughConfig;

use crate::sph::{SolverError, SolverParams};

/// Errors reading or checking a scenario.
#[derive(Debug, thiserror::Error)]
pub enum ScenarioError {
    /// The file could not be read.
    #[error("scenario file {path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// Not valid TOML or not the schema.
    #[error("scenario {path}: {message}")]
    Parse {
        /// File.
        path: String,
        /// What the parser said (names the key).
        message: String,
    },
    /// A value out of range.
    #[error("scenario: {0}")]
    Invalid(String),
    /// A solver parameter out of range. Its message is in this one's, so it is not also the
    /// error's source: an anyhow chain would print it twice.
    #[error("scenario: {0}")]
    Solver(SolverError),
}

impl From<SolverError> for ScenarioError {
    fn from(e: SolverError) -> Self {
        ScenarioError::Solver(e)
    }
}

/// Speeds of the pin accepted, m/s: a robot's pass (the chapter's 0.2 m/s) and the slow pins
/// the divergence tests use (1 mm/s), not a pin creeping for ever.
pub const PIN_SPEED_RANGE: [f64; 2] = [1e-3, 10.0];
/// Longest rest after a pass accepted, s (the chapter's 0.25 s; a minute is 7500 longest steps).
pub const REST_TIME_MAX: f64 = 60.0;
/// Largest pin radius accepted, m (the robot's is 25 mm).
pub const PIN_RADIUS_MAX: f64 = 0.5;
/// Largest pin clearance accepted, m (5 mm by default).
pub const PIN_MARGIN_MAX: f64 = 0.1;

/// How the dough starts.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "shape", rename_all = "snake_case", deny_unknown_fields)]
pub enum InitialShape {
    /// A ball of `volume` m^3 resting on the plate (the default dough).
    Ball {
        /// Volume, m^3.
        volume: f64,
    },
    /// A flat disk of `radius` and `thickness`.
    Disk {
        /// Radius, m.
        radius: f64,
        /// Thickness, m.
        thickness: f64,
    },
    /// A state from perception (or a LUT state) extruded to its thickness.
    State {
        /// The state.
        state: DoughShape,
    },
}

impl InitialShape {
    /// Volume of the dough, m^3.
    pub fn volume(&self) -> f64 {
        match self {
            InitialShape::Ball { volume } => *volume,
            InitialShape::Disk { radius, thickness } => {
                std::f64::consts::PI * radius * radius * thickness
            }
            InitialShape::State { state } => state.volume(),
        }
    }

    /// The state descriptor of this shape in the local frame (the ball is described as
    /// `DoughShape::ball`: a disk of its radius, thickness its diameter).
    pub fn describe(&self, n_radii: usize) -> DoughShape {
        match self {
            InitialShape::Ball { volume } => DoughShape::ball(*volume, n_radii),
            InitialShape::Disk { radius, thickness } => {
                DoughShape::disk([0.0, 0.0], *radius, n_radii, *thickness)
            }
            InitialShape::State { state } => state.local(),
        }
    }
}

/// The rolling pin and its pass.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PinSpec {
    /// Radius of the pin, m.
    pub radius: f64,
    /// Speed of travel, m/s.
    pub speed: f64,
    /// Whether the pin rolls on the dough (spin = speed / radius) or slides without turning.
    pub rolling: bool,
    /// Clearance before the dough edge at the start and beyond it at the end of the pass, m.
    pub margin: f64,
    /// Rest time after the pass, pin lifted, s.
    pub rest_time: f64,
}

impl Default for PinSpec {
    fn default() -> Self {
        PinSpec {
            radius: 0.025,
            speed: 0.2,
            rolling: true,
            margin: 0.005,
            rest_time: 0.25,
        }
    }
}

/// How the LUT's states are found (breadth-first expansion from the ball, as Fig. 9.16's
/// sequence), and the action grid.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LutSpec {
    /// Pin heights, m.
    pub heights_m: Vec<f64>,
    /// Directions of travel relative to the longest ray, degrees.
    pub angles_deg: Vec<f64>,
    /// States in the table (the ball included).
    pub states: usize,
    /// Actions tried, in order, on each state to discover new ones: (height m, angle deg).
    pub expansion: Vec<[f64; 2]>,
    /// beta of S_X in eq. 9.11 (weight of the thickness against the radii).
    pub beta: f64,
    /// A result whose eq. 9.11 similarity to every known state is above this is a new state, m.
    pub min_similarity: f64,
    /// States put in the table right after the ball and before the expansion, in any frame
    /// (each is taken in the local frame of eq. 9.10, and dropped when it is within
    /// `min_similarity` of a state already in): the states that plans and closed-loop runs
    /// actually reach (e.g. `rodyman stretch`'s `state` records), which the breadth-first
    /// expansion from the ball may take many levels to find. Written into the LUT's header with
    /// the rest of the scenario, so a table regenerates from its own header.
    #[serde(deserialize_with = "seeds_strict")]
    pub seeds: Vec<hw_config::dough::DoughShape>,
    /// Put the seeds after the breadth-first expansion instead of right after the ball: the
    /// expansion finds `states - seeds.len()` states first (the same states, in the same places,
    /// as a table of that size without seeds), then the novel seeds follow, and the expansion
    /// goes on if near-duplicate seeds left room. So a table can gain the states plans reach
    /// without moving the states it already has: seeds placed first steer the expansion onto
    /// other states (tools/batch/README.md).
    pub seeds_after_expansion: bool,
    /// When not empty, every transition is simulated once per lattice turn listed (degrees, see
    /// [`Scenario::lattice_turn_deg`]) and the table holds the mean footprint
    /// ([`crate::transition::mean_footprint`]): the pass's result, less the particular
    /// lattice's. Costs one simulation per turn. Empty: one simulation on the scenario's lattice.
    pub lattice_turns_deg: Vec<f64>,
}

impl Default for LutSpec {
    fn default() -> Self {
        LutSpec {
            heights_m: (0..7).map(|i| 0.008 + 0.002 * i as f64).collect(),
            angles_deg: (0..8).map(|i| 45.0 * i as f64).collect(),
            states: 10,
            // The useful stretches first: low passes along the longest ray both ways (each pass
            // rolls from the centroid outward, so 0 and 180 degrees stretch opposite halves) and
            // across it, then medium heights and the diagonal.
            expansion: vec![
                [0.008, 0.0],
                [0.008, 180.0],
                [0.008, 90.0],
                [0.012, 0.0],
                [0.008, 270.0],
                [0.012, 90.0],
                [0.016, 180.0],
                [0.008, 45.0],
            ],
            beta: 10.0,
            min_similarity: 0.12,
            seeds: Vec::new(),
            seeds_after_expansion: false,
            lattice_turns_deg: Vec::new(),
        }
    }
}

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Scenario {
    /// Solver parameters.
    pub solver: SolverParams,
    /// Starting dough of a single transition (the LUT always starts from the ball of this
    /// volume when the shape is a ball).
    pub dough: InitialShape,
    /// Pin and pass.
    pub pin: PinSpec,
    /// Radii per state N.
    pub n_radii: usize,
    /// LUT generation.
    pub lut: LutSpec,
    /// Smooth the particles' top-view footprint over half a spacing before it is described
    /// ([`crate::transition::describe_particles`]). Off by default, the shipped table's setting:
    /// on, the description turns with the particles (1 - IoU 0.005 instead of 0.061 for a
    /// turned lattice slab) and a table made with it cross-validates better (eq. 9.13 mean
    /// 1 - IoU 0.141 against 0.149), but closed-loop `stretch` and the demo ended worse on 5 of
    /// 8 runs (issue 5 note, session 6).
    pub smooth_footprint: bool,
    /// Turn of the particle lattice against the dough's own frame, degrees (0: the shipped
    /// table's lattice). The same dough and pass on a turned lattice are the same physics on
    /// other particles: the spread of the results over turns is the discretisation's share of
    /// a transition (`examples/smoothness.rs`).
    pub lattice_turn_deg: f64,
}

impl Default for Scenario {
    fn default() -> Self {
        let d = DoughConfig::default();
        Scenario {
            solver: SolverParams {
                density: d.density,
                ..SolverParams::default()
            },
            dough: InitialShape::Ball { volume: d.volume },
            pin: PinSpec::default(),
            n_radii: d.n_radii,
            lut: LutSpec::default(),
            smooth_footprint: false,
            lattice_turn_deg: 0.0,
        }
    }
}

impl Scenario {
    /// Parses TOML text (`what` names the source in errors) and validates it.
    pub fn from_toml_str(text: &str, what: &str) -> Result<Scenario, ScenarioError> {
        let s: Scenario = toml::from_str(text).map_err(|e| ScenarioError::Parse {
            path: what.to_string(),
            message: e.message().to_string()
                + &e.span()
                    .map(|r| format!(" (at byte {})", r.start))
                    .unwrap_or_default(),
        })?;
        s.validate()?;
        Ok(s)
    }

    /// Reads and validates a scenario file.
    pub fn from_file(path: &Path) -> Result<Scenario, ScenarioError> {
        let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::Io {
            path: path.display().to_string(),
            source,
        })?;
        Scenario::from_toml_str(&text, &path.display().to_string())
    }

    /// The canonical text of the scenario (what a LUT stores as its simulator parameters).
    pub fn to_toml(&self) -> String {
        // Serialising a struct of plain numbers, strings and vectors cannot fail.
        toml::to_string(self).unwrap_or_default()
    }

    /// Checks every number: finite, and in its range (named by its key in errors). What a
    /// transition cannot finish with (a pin creeping at 1e-9 m/s, a rest of 1e9 s, a NaN angle
    /// that never lets a pass end) and a resolution that cannot be allocated are refused here,
    /// before anything runs.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        self.solver.validate()?;
        let bad = |m: String| Err(ScenarioError::Invalid(m));
        match &self.dough {
            InitialShape::Ball { volume } => {
                if !(volume.is_finite() && *volume > 0.0) {
                    return bad(format!(
                        "dough.volume = {volume} m^3 must be finite and > 0"
                    ));
                }
            }
            InitialShape::Disk { radius, thickness } => {
                for (name, x) in [("dough.radius", radius), ("dough.thickness", thickness)] {
                    if !(x.is_finite() && *x > 0.0) {
                        return bad(format!("{name} = {x} m must be finite and > 0"));
                    }
                }
            }
            InitialShape::State { state } => {
                state
                    .validate()
                    .map_err(|e| ScenarioError::Invalid(format!("dough.state: {e}")))?;
            }
        }
        let v = self.dough.volume();
        if !(v.is_finite() && v > 0.0) {
            return bad(format!("dough volume {v} m^3 is not positive"));
        }
        crate::transition::particle_estimate(&self.dough, self.solver.spacing()).map_err(|e| {
            ScenarioError::Invalid(format!(
                "solver.particle_radius = {} m: {e}",
                self.solver.particle_radius
            ))
        })?;
        let p = &self.pin;
        for (name, x, lo, hi, unit) in [
            ("pin.radius", p.radius, 0.0, PIN_RADIUS_MAX, "m"),
            (
                "pin.speed",
                p.speed,
                PIN_SPEED_RANGE[0],
                PIN_SPEED_RANGE[1],
                "m/s",
            ),
            ("pin.margin", p.margin, 0.0, PIN_MARGIN_MAX, "m"),
        ] {
            // The lower bounds are exclusive for the lengths, inclusive for the speed.
            let above = if lo == 0.0 { x > lo } else { x >= lo };
            if !(x.is_finite() && above && x <= hi) {
                return bad(format!(
                    "{name} = {x} {unit} must be > 0 and in {lo}..={hi} {unit}"
                ));
            }
        }
        if !(p.rest_time.is_finite() && (0.0..=REST_TIME_MAX).contains(&p.rest_time)) {
            return bad(format!(
                "pin.rest_time = {} s must be >= 0 and <= {REST_TIME_MAX} s",
                p.rest_time
            ));
        }
        if !self.lattice_turn_deg.is_finite() {
            return bad(format!(
                "lattice_turn_deg = {} must be finite",
                self.lattice_turn_deg
            ));
        }
        if !(3..=hw_config::dough::MAX_RADII).contains(&self.n_radii) {
            return bad(format!("n_radii = {} out of 3..=72", self.n_radii));
        }
        let l = &self.lut;
        if l.heights_m.is_empty() || l.angles_deg.is_empty() {
            return bad("lut.heights_m and lut.angles_deg must not be empty".into());
        }
        if l.heights_m.iter().any(|h| !(h.is_finite() && *h > 0.0)) {
            return bad(format!("lut.heights_m {:?} must be > 0", l.heights_m));
        }
        if l.angles_deg.iter().any(|a| !a.is_finite()) {
            return bad(format!("lut.angles_deg {:?} must be finite", l.angles_deg));
        }
        for (k, [h, a]) in l.expansion.iter().enumerate() {
            if !(h.is_finite() && *h > 0.0 && a.is_finite()) {
                return bad(format!(
                    "lut.expansion[{k}] = [{h}, {a}]: the height must be finite and > 0 m, the \
                     angle finite"
                ));
            }
        }
        if l.lattice_turns_deg.iter().any(|t| !t.is_finite()) {
            return bad(format!(
                "lut.lattice_turns_deg {:?} must be finite",
                l.lattice_turns_deg
            ));
        }
        if l.states == 0 {
            return bad("lut.states must be >= 1".into());
        }
        if !(l.beta.is_finite() && l.beta > 0.0 && l.min_similarity.is_finite()) {
            return bad("lut.beta must be > 0 and lut.min_similarity finite".into());
        }
        if l.states > 1 && l.expansion.is_empty() && l.seeds.is_empty() {
            return bad("lut.expansion is empty but lut.states > 1".into());
        }
        for (k, seed) in l.seeds.iter().enumerate() {
            if seed.radii.len() != self.n_radii {
                return bad(format!(
                    "lut.seeds[{k}] has {} radii, the scenario n_radii = {}",
                    seed.radii.len(),
                    self.n_radii
                ));
            }
            let finite_positive = |x: f64| x.is_finite() && x > 0.0;
            if !seed.radii.iter().all(|r| finite_positive(*r)) || !finite_positive(seed.thickness) {
                return bad(format!(
                    "lut.seeds[{k}]: radii and thickness must be finite and > 0"
                ));
            }
            seed.validate()
                .map_err(|e| ScenarioError::Invalid(format!("lut.seeds[{k}]: {e}")))?;
        }
        Ok(())
    }
}

/// Similarity of eq. 9.11 between two states in the local frame: sqrt of the diagonal
/// Mahalanobis norm with `S_X = diag(1, 1/beta)` over (radii, thickness), i.e. radii weighted 1
/// and the thickness beta. Radii are compared ray by ray (both states start at their longest).
pub fn similarity_x(a: &DoughShape, b: &DoughShape, beta: f64) -> f64 {
    let n = a.radii.len().min(b.radii.len());
    let r2: f64 = (0..n).map(|k| (a.radii[k] - b.radii[k]).powi(2)).sum();
    let h2 = beta * (a.thickness - b.thickness).powi(2);
    (r2 + h2).sqrt().sqrt()
}

/// [`similarity_x`] minimised over the cyclic shifts of `b`'s rays: how far apart two shapes
/// are whatever ray each starts at. The discovery of LUT states deduplicates with it, because
/// "longest ray first" is a coin toss on a nearly round dough, and first passes in eight
/// directions would otherwise give eight copies of one shape.
pub fn shape_distance(a: &DoughShape, b: &DoughShape, beta: f64) -> f64 {
    let n = a.radii.len().min(b.radii.len());
    let h2 = beta * (a.thickness - b.thickness).powi(2);
    (0..n.max(1))
        .map(|shift| {
            let r2: f64 = (0..n)
                .map(|k| (a.radii[k] - b.radii[(k + shift) % n]).powi(2))
                .sum();
            (r2 + h2).sqrt().sqrt()
        })
        .fold(f64::INFINITY, f64::min)
}

/// A seed as a scenario writes it: a state's fields and no others. TOML puts every key written
/// after a `[[lut.seeds]]` header into that seed, so a `[lut]` key placed below the seeds (an easy
/// slip when appending one) would otherwise vanish without a word and the default take its place.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct SeedToml {
    center: [f64; 2],
    theta: f64,
    radii: Vec<f64>,
    thickness: f64,
}

fn seeds_strict<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Vec<DoughShape>, D::Error> {
    let seeds: Vec<SeedToml> = serde::Deserialize::deserialize(d)?;
    Ok(seeds
        .into_iter()
        .map(|s| DoughShape {
            center: s.center,
            theta: s.theta,
            radii: s.radii,
            thickness: s.thickness,
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_shape_is_at_no_distance_from_itself_started_at_another_ray() {
        let a = DoughShape::ellipse([0.0, 0.0], 0.1, 0.06, 0.0, 36, 0.01);
        let mut b = a.clone();
        b.radii.rotate_left(7);
        assert!(similarity_x(&a, &b, 10.0) > 0.1);
        assert!(shape_distance(&a, &b, 10.0) < 1e-12);
    }

    #[test]
    fn the_default_scenario_round_trips_through_toml() {
        let s = Scenario::default();
        let back = Scenario::from_toml_str(&s.to_toml(), "test").unwrap();
        assert_eq!(s, back);
    }

    #[test]
    fn a_partial_file_takes_the_defaults_for_the_rest() {
        let s = Scenario::from_toml_str(
            "[solver]\nparticle_radius = 0.003\n[pin]\nspeed = 0.2\n",
            "t",
        )
        .unwrap();
        assert_eq!(s.solver.particle_radius, 0.003);
        assert_eq!(s.solver.viscosity, 250.0);
        assert_eq!(s.pin.speed, 0.2);
        assert_eq!(s.n_radii, 36);
    }

    #[test]
    fn a_typo_or_a_bad_value_is_refused_naming_it() {
        let e = Scenario::from_toml_str("[solver]\nviscosty = 3.0\n", "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("viscosty"), "{e}");
        let e = Scenario::from_toml_str("[pin]\nspeed = -1.0\n", "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("pin.speed"), "{e}");
        let e = Scenario::from_toml_str("[solver]\nwall_friction = 3.0\n", "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("wall_friction"), "{e}");
        let e = Scenario::from_toml_str("[dough]\nshape = \"cube\"\n", "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("cube"), "{e}");
        let e = Scenario::from_toml_str("lattice_turn_deg = inf\n", "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("lattice_turn_deg"), "{e}");
        let e = Scenario::from_toml_str("[lut]\nlattice_turns_deg = [0.0, nan]\n", "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("lut.lattice_turns_deg"), "{e}");
        // A [lut] key below a seed lands in the seed: refused, not dropped.
        let seed = "n_radii = 3\n[[lut.seeds]]\ncenter = [0.0, 0.0]\ntheta = 0.0\n\
                    thickness = 0.01\nradii = [0.05, 0.05, 0.05]\n";
        let ok = Scenario::from_toml_str(seed, "t").unwrap();
        assert_eq!(ok.lut.seeds[0].radii, vec![0.05; 3]);
        let e = Scenario::from_toml_str(&format!("{seed}min_similarity = 0.3\n"), "t")
            .unwrap_err()
            .to_string();
        assert!(e.contains("unknown field `min_similarity`"), "{e}");
        let e = Scenario::from_file(Path::new("/nonexistent/x.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/x.toml"), "{e}");
    }

    #[test]
    fn every_number_is_checked_when_loading_naming_its_key() {
        let refused = |text: &str, key: &str| {
            let e = Scenario::from_toml_str(text, "t")
                .expect_err(text)
                .to_string();
            assert!(e.contains(key), "{text:?}: {e}");
            e
        };
        // A NaN angle would never let a pass end (transition.rs's loop waits for the distance
        // left to be <= 1e-9).
        refused("[lut]\nangles_deg = [0.0, nan]\n", "lut.angles_deg");
        refused("[lut]\nangles_deg = [inf]\n", "lut.angles_deg");
        refused("[lut]\nexpansion = [[0.008, nan]]\n", "lut.expansion[0]");
        refused(
            "[lut]\nexpansion = [[0.008, 0.0], [-0.01, 90.0]]\n",
            "lut.expansion[1]",
        );
        // A pin creeping or resting for ever.
        refused("[pin]\nspeed = 1e-9\n", "pin.speed");
        refused("[pin]\nspeed = nan\n", "pin.speed");
        refused("[pin]\nrest_time = 1e9\n", "pin.rest_time");
        refused("[pin]\nrest_time = nan\n", "pin.rest_time");
        refused("[pin]\nradius = 1e6\n", "pin.radius");
        refused("[pin]\nmargin = inf\n", "pin.margin");
        // A disk of negative radius and thickness has a positive volume: each is checked.
        refused(
            "[dough]\nshape = \"disk\"\nradius = -0.1\nthickness = -0.01\n",
            "dough.radius",
        );
        refused("[dough]\nshape = \"ball\"\nvolume = nan\n", "dough.volume");
        // A resolution that cannot be allocated, or that overflows the lattice's indices.
        let e = refused(
            "[solver]\nparticle_radius = 2e-4\n",
            "solver.particle_radius",
        );
        assert!(
            e.contains("4.688e6 particles") && e.contains("limit of 2000000"),
            "{e}"
        );
        refused(
            "[solver]\nparticle_radius = 1e-300\n",
            "solver.particle_radius",
        );
        refused("[solver]\ncfl = 5.0\n", "cfl");
        // A seed placed off at infinity.
        let seed = "n_radii = 3\n[[lut.seeds]]\ncenter = [nan, 0.0]\ntheta = 0.0\n\
                    thickness = 0.01\nradii = [0.05, 0.05, 0.05]\n";
        refused(seed, "lut.seeds[0]");
        // A state needs 3 rays to have an area, and hw_config's states hold at most MAX_RADII.
        refused("n_radii = 2\n", "n_radii");
        refused(
            &format!("n_radii = {}\n", hw_config::dough::MAX_RADII + 1),
            "n_radii",
        );
        // An empty action grid has no action to index (lutgen.rs's action_of divides by the
        // number of angles and indexes the heights); each list is checked on its own.
        refused("[lut]\nheights_m = []\n", "lut.heights_m");
        refused("[lut]\nangles_deg = []\n", "lut.angles_deg");
        // A pin at or below the plate, or at no height at all.
        refused("[lut]\nheights_m = [0.008, 0.0]\n", "lut.heights_m");
        refused("[lut]\nheights_m = [-0.01]\n", "lut.heights_m");
        refused("[lut]\nheights_m = [nan]\n", "lut.heights_m");
        // A table of no states cannot even hold the ball.
        refused("[lut]\nstates = 0\n", "lut.states");
        // beta weighs the thickness in eq. 9.11: zero or negative ignores or rewards a thickness
        // difference; a NaN threshold makes every comparison false, so no state is ever new.
        refused("[lut]\nbeta = 0.0\n", "lut.beta");
        refused("[lut]\nbeta = -10.0\n", "lut.beta");
        refused("[lut]\nbeta = nan\n", "lut.beta");
        // An infinite beta makes eq. 9.11 infinite for any thickness difference and NaN (inf x 0)
        // for none.
        refused("[lut]\nbeta = inf\n", "lut.beta");
        refused("[lut]\nmin_similarity = nan\n", "lut.min_similarity");
        refused("[lut]\nmin_similarity = inf\n", "lut.min_similarity");
        // More states than the ball and nothing to find them with: discovery could never end.
        refused("[lut]\nexpansion = []\n", "lut.expansion");
        // The same empty expansion is fine when the ball is the only state, or when seeds fill
        // the table (the branch's own bounds, so the checks above are not refusing everything).
        Scenario::from_toml_str("[lut]\nstates = 1\nexpansion = []\n", "t").unwrap();
        Scenario::from_toml_str(
            "n_radii = 3\n[lut]\nstates = 2\nexpansion = []\n[[lut.seeds]]\ncenter = [0.0, 0.0]\n\
             theta = 0.0\nthickness = 0.01\nradii = [0.05, 0.05, 0.05]\n",
            "t",
        )
        .unwrap();
        Scenario::from_toml_str(&format!("n_radii = {}\n", hw_config::dough::MAX_RADII), "t")
            .unwrap();
        // The range ends themselves are accepted (the divergence tests run a pin at 1 mm/s).
        let edge = format!(
            "[pin]\nspeed = {}\nrest_time = {REST_TIME_MAX}\n",
            PIN_SPEED_RANGE[0]
        );
        Scenario::from_toml_str(&edge, "t").unwrap();
    }

    #[test]
    fn similarity_is_zero_for_equal_states_and_weighs_thickness_by_beta() {
        let a = DoughShape::disk([0.0, 0.0], 0.1, 36, 0.01);
        let mut b = a.clone();
        assert_eq!(similarity_x(&a, &b, 10.0), 0.0);
        b.thickness += 0.001;
        let s = similarity_x(&a, &b, 10.0);
        assert!((s - (10.0f64 * 1e-6).sqrt().sqrt()).abs() < 1e-12);
    }
}
