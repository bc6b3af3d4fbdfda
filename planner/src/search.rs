//! Action search (chapter 9.5): the chapter's greedy choice of the best-scoring action, with the
//! full score table of each decision (Fig. 9.16), and a beam search over predicted states that
//! reaches the target in fewer actions. Both return the predicted state after every action.
//!
//! Candidate actions are the LUT grid's actions in the local frame of the current state (phi =
//! theta + local angle), so every prediction uses simulated transitions directly. An action is
//! feasible when its predicted dough stays on the plate and the robot's arms can hold the pin
//! along its whole routine, in one of the pin's two senses ([`Bounds::pass_yaw`]); the target
//! itself is checked once (on the plate, coverable by the dough's volume at the lowest pin
//! height) before any search.

use std::sync::Arc;

use hw_config::dough::{wrap_angle, DoughShape};
use hw_config::map::HardwareMap;
use hw_config::plate::PlateConfig;
use hw_config::reach::{PinReach, ReachError, ReachGrid, ReachMap};

use crate::cost::{Cost, CostModel};
use crate::interp::{sim_x, InterpError, Predictor};
use crate::lut::ActionGrid;
use crate::pinpath::{self, PinPathParams};
use crate::state::{elongation, resample_smooth, Action};

/// Why no plan could be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlanError {
    /// The target cannot be reached whatever the actions.
    #[error("infeasible target: {0}")]
    Infeasible(String),
    /// The start state has no LUT support or another radius count.
    #[error("start state: {0}")]
    Start(#[from] InterpError),
    /// A state from outside is malformed.
    #[error("bad state: {0}")]
    BadState(String),
    /// A search setting out of its range (`Planner::new` refuses these first; a [`Problem`]
    /// can be given any [`SearchConfig`]). Not its `source`, as for `SetupError::Setting`.
    #[error("planner settings: {0}")]
    Setting(crate::BadSetting),
}

impl From<crate::BadSetting> for PlanError {
    fn from(b: crate::BadSetting) -> Self {
        PlanError::Setting(b)
    }
}

/// Limits that make an action or a target feasible.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Bounds {
    /// Plate half extents (x, y) in D, metres.
    pub plate_half: [f64; 2],
    /// The dough must keep this far from the plate edge (perception needs to see it whole).
    pub plate_margin: f64,
    /// Region of D the pin's holding points can reach: [x_min, y_min, x_max, y_max].
    pub reach: [f64; 4],
    /// Distance between the holding points along the pin axis, metres.
    pub grip_separation: f64,
    /// How far beyond the dough edge a pass starts and ends, metres.
    pub pass_margin: f64,
    /// Thickness of the sheet the lowest pin height leaves, metres (DESIGN.md 6: about 10 mm).
    pub sheet_thickness: f64,
    /// Lowest pin height a decision may choose, metres (0: any grid height). See
    /// [`SearchConfig::sheet_floor`].
    #[serde(default)]
    pub min_pass_height: f64,
    /// A pass below `min_pass_height` but at least this high is still allowed when it is
    /// predicted to reach the target (a finishing pass); `None`: no exception. See
    /// [`SearchConfig::sheet_floor_finish`].
    #[serde(default)]
    pub min_finishing_height: Option<f64>,
    /// The arms' reach ([`RobotReach`]); `None`: the box [`Bounds::reach`] alone.
    #[serde(skip)]
    pub robot: Option<RobotReach>,
}

/// The robot's reach for the planner: the routine of an action ([`pinpath::routine`]) is
/// feasible when every pin pose along it, from the ready pose back to the ready pose, is in
/// the reach map ([`hw_config::reach`]: bimanual IK within the commanded joint ranges, nearest
/// node of a 2 cm / 1 cm / 5 degree grid).
#[derive(Clone)]
pub struct RobotReach {
    /// The memoised reach, shared by the planner's clones.
    pub map: Arc<ReachMap>,
    /// The routine's geometry (ready and final poses, clearance, pin radius, pass margin).
    pub path: PinPathParams,
}

impl std::fmt::Debug for RobotReach {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RobotReach")
            .field("grid", self.map.grid())
            .field("solved", &self.map.solved())
            .finish()
    }
}

impl PartialEq for RobotReach {
    fn eq(&self, other: &Self) -> bool {
        Arc::ptr_eq(&self.map, &other.map) && self.path == other.path
    }
}

/// Longest step between two poses checked along a move, metres and rad: half the reach grid's
/// spacing, so no node along the line is skipped.
const REACH_SAMPLE_STEP: (f64, f64) = (0.01, 2.5 * std::f64::consts::PI / 180.0);

impl RobotReach {
    /// The reach of the robot of `map` (the shipped URDF), for a plate of half extents
    /// `plate_half`: nodes over the plate enlarged by 0.3 m, up to 0.25 m above it.
    pub fn new(map: &HardwareMap, plate_half: [f64; 2]) -> Result<Self, ReachError> {
        let reach = PinReach::new(map, &hw_config::model::rodyman_urdf())?;
        let path = PinPathParams::from_map(map);
        let z_max = path.ready[2].max(path.final_pose[2]).max(0.20) + 0.05;
        let grid = ReachGrid::around_plate(plate_half, 0.3, z_max);
        Ok(RobotReach {
            map: Arc::new(ReachMap::new(reach, grid)),
            path,
        })
    }

    /// Whether the hands can follow the routine of `action` on `s` with the pin axis at `yaw`
    /// during the pass. Each move is a straight line in (x, y, z, yaw) (pinpath), sampled here.
    pub fn routine_reachable(&self, s: &DoughShape, action: Action, yaw: f64) -> bool {
        let mut at: pinpath::Waypoint = (self.path.ready, 0.0);
        if !self.map.reachable(at.0, at.1) {
            return false;
        }
        for (_, _, to, _) in pinpath::routine(&self.path, s, action, yaw) {
            let d = (0..3)
                .map(|k| (to.0[k] - at.0[k]).powi(2))
                .sum::<f64>()
                .sqrt();
            // The shorter way round, as pinpath turns.
            let turn = wrap_angle(to.1 - at.1);
            let n = ((d / REACH_SAMPLE_STEP.0)
                .max(turn.abs() / REACH_SAMPLE_STEP.1)
                .ceil() as usize)
                .max(1);
            for k in 1..=n {
                let f = k as f64 / n as f64;
                let p = [
                    at.0[0] + f * (to.0[0] - at.0[0]),
                    at.0[1] + f * (to.0[1] - at.0[1]),
                    at.0[2] + f * (to.0[2] - at.0[2]),
                ];
                if !self.map.reachable(p, at.1 + f * turn) {
                    return false;
                }
            }
            at = to;
        }
        true
    }
}

impl Bounds {
    /// Bounds from the plate and the pin, without the robot: the reach is the box alone, the
    /// plate enlarged by 0.25 m on each side. [`crate::Planner::new`] adds the arms' reach
    /// ([`Bounds::robot`], [`RobotReach`]), and rt_control still refuses a reference its arms
    /// cannot follow (`UnreachableReference`) at run time.
    pub fn new(plate: &PlateConfig, grip_separation: f64, pass_margin: f64) -> Self {
        let (hx, hy) = (0.5 * plate.width, 0.5 * plate.height);
        Bounds {
            plate_half: [hx, hy],
            plate_margin: 0.005,
            reach: [-hx - 0.25, -hy - 0.25, hx + 0.25, hy + 0.25],
            grip_separation,
            pass_margin,
            sheet_thickness: 0.010,
            min_pass_height: 0.0,
            min_finishing_height: None,
            robot: None,
        }
    }

    fn on_plate(&self, s: &DoughShape) -> bool {
        let (hx, hy) = (
            self.plate_half[0] - self.plate_margin,
            self.plate_half[1] - self.plate_margin,
        );
        s.boundary()
            .iter()
            .all(|p| p[0].abs() <= hx && p[1].abs() <= hy)
    }

    fn reachable(&self, p: [f64; 2]) -> bool {
        p[0] >= self.reach[0]
            && p[1] >= self.reach[1]
            && p[0] <= self.reach[2]
            && p[1] <= self.reach[3]
    }

    /// Start and end of the pass of `action` on `s` (pin midpoint in D, xy): from the centroid
    /// outward past the edge (pinpath::plan, dough_sim::transition).
    pub fn pass_ends(&self, s: &DoughShape, action: Action) -> ([f64; 2], [f64; 2]) {
        let (sn, cs) = action.angle.sin_cos();
        let fwd = s.radius_at(action.angle) + self.pass_margin;
        (s.center, [s.center[0] + fwd * cs, s.center[1] + fwd * sn])
    }

    /// The pin axis yaw for the pass of `action` on `s`, `None` when the routine is out of
    /// reach: the holding points at both ends of the pass inside the box [`Bounds::reach`] and,
    /// with a [`RobotReach`], the whole routine within the arms' reach, with the pin in the
    /// sense [`pinpath::axis_yaw`] gives or else in the other ([`pinpath::other_sense`]).
    pub fn pass_yaw(&self, s: &DoughShape, action: Action) -> Option<f64> {
        if !self.pass_reachable(s, action) {
            return None;
        }
        let yaw = pinpath::axis_yaw(action.angle);
        match &self.robot {
            None => Some(yaw),
            Some(r) => [yaw, pinpath::other_sense(yaw)]
                .into_iter()
                .find(|&w| r.routine_reachable(s, action, w)),
        }
    }

    /// Whether the pin's holding points stay in the box [`Bounds::reach`] at both ends of the
    /// pass.
    pub fn pass_reachable(&self, s: &DoughShape, action: Action) -> bool {
        let (a, b) = self.pass_ends(s, action);
        let (sn, cs) = action.angle.sin_cos();
        // Pin axis perpendicular to the travel.
        let half = [
            -sn * 0.5 * self.grip_separation,
            cs * 0.5 * self.grip_separation,
        ];
        [a, b].iter().all(|p| {
            self.reachable([p[0] + half[0], p[1] + half[1]])
                && self.reachable([p[0] - half[0], p[1] - half[1]])
        })
    }

    /// Refuses a target that is off the plate or larger than the dough can cover.
    pub fn check_target(
        &self,
        target: &DoughShape,
        dough_volume: f64,
        saturation: f64,
    ) -> Result<(), PlanError> {
        target
            .validate()
            .map_err(|e| PlanError::BadState(format!("target: {e}")))?;
        if !self.on_plate(target) {
            return Err(PlanError::Infeasible(format!(
                "the target does not fit on the {:.2} x {:.2} m plate with a {:.3} m margin",
                2.0 * self.plate_half[0],
                2.0 * self.plate_half[1],
                self.plate_margin
            )));
        }
        let max_area = dough_volume / self.sheet_thickness;
        let need = (1.0 - saturation) * target.area();
        if need > max_area {
            return Err(PlanError::Infeasible(format!(
                "the target's area {:.0} cm^2 needs {:.0} cm^2 covered, but {:.0} cm^3 of dough \
                 covers at most {:.0} cm^2 at a {:.0} mm sheet",
                target.area() * 1e4,
                need * 1e4,
                dough_volume * 1e6,
                max_area * 1e4,
                self.sheet_thickness * 1e3
            )));
        }
        Ok(())
    }
}

/// Search settings.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SearchConfig {
    /// Most actions in a plan.
    pub max_actions: usize,
    /// States kept per depth by the beam search.
    pub beam_width: usize,
    /// Before the beam, predict every sequence of up to this many grid actions
    /// ([`Problem::fewest_actions`]) and plan the cheapest of the shortest that reach the target;
    /// the beam plans only when none does (0, the default: beam only; at most
    /// [`MAX_EXACT_DEPTH`]). A beam of `beam_width` states can drop the first action of the
    /// shortest plan; the exhaustive search cannot.
    ///
    /// Measured on the shipped 13-state table and the 23 evaluation targets (2026-12-23):
    /// - open loop (`planner/examples/fewest_actions.rs --config`), 2 makes the beam plan as
    ///   short as possible on all 23, where the beam alone is on 22 (circle:0.16: 2 actions,
    ///   predicted 0.074, instead of 3); a plan takes 22-36 ms instead of 5-8 ms
    ///   (`rodyman bench planner --config`);
    /// - closed loop (`tools/examples/closed_loop.rs --config`, 2.5 mm plant), 2 reaches 22 of
    ///   23, where the default reaches 23: on circle:0.16 the plant ends the two-action plan's
    ///   second pass at 0.132 (predicted 0.074), and five passes end at 0.123. Every other run
    ///   takes as many actions as with the default (circle:0.14, 0.15 and 0.18 by other
    ///   plans of the same length, ending 0.003-0.005 apart). The beam's 3-action plan to circle:0.16 is the one
    ///   the plant follows, as with `beam_width` 12, which finds the same 2-action plan. So
    ///   it stays off: the table's shortest plans are not the ones the dough follows best.
    pub exact_depth: usize,
    /// Smallest predicted cost decrease for greedy to take an action.
    pub min_gain: f64,
    /// When no sequence of the LUT's grid actions is predicted to improve the cost, search again
    /// with this many actions per step of the angle grid (1: no second search). Between grid
    /// angles the prediction is eq. 9.14's kernel mix of the two neighbouring transitions, which
    /// is why it is a fallback and not the first search: from the ball, off-grid actions
    /// predicted a plan to 0.078 and the demo's plant ended at 0.38.
    pub fine_angle_subdivisions: usize,
    /// The same for the height grid.
    pub fine_height_subdivisions: usize,
    /// No pass lower than the target's sheet thickness (dough volume over target area) minus
    /// `sheet_floor_margin` ([`Bounds::min_pass_height`]): the sheet a pass leaves is about as
    /// thick as the pin is high, and passes only thin it, so a sheet thinner than the target's
    /// has more area than the target for good. `false` lets every grid height be chosen.
    ///
    /// Measured in closed loop (`rodyman stretch`, 2.5 mm plant, 2026-12-21): it turned
    /// circle:0.16 (0.218 after 12 actions, its first passes at 12 mm against a 14.9 mm target
    /// sheet) and circle:0.18 (0.155, stopped after an 8 mm pass) into reached in 4 actions
    /// each, left four targets as they were, and lost ellipse:0.18x0.12@90 (reached in 2 with a
    /// 14 mm pass, below its 15.7 mm floor; 0.146 after 7 without it). Falling back to the lower
    /// passes when nothing above the floor improves was tried and made that ellipse worse
    /// (0.177 after 12). Margins of 3 and 4 mm reached 5 of 7 (3 mm: circle:0.16 and that
    /// ellipse missed; 4 mm: circle:0.16 and circle:0.18), as no floor does.
    pub sheet_floor: bool,
    /// The floor's distance below the target's sheet thickness, metres; default 2 mm, one step
    /// of the height grid.
    pub sheet_floor_margin: f64,
    /// Let a pass below the sheet floor through when it is predicted to reach the target. The
    /// floor is there for the passes after a thin one, whose predictions (a table of 10 states
    /// rounding off a sheet it has hardly seen) were the ones the plant did not follow; a pass
    /// that finishes has no pass after it, and its own prediction is one step from the observed
    /// state, the table's best case. Only down to `sheet_floor_finish_min_height`.
    ///
    /// Measured in closed loop (`rodyman stretch`, 2.5 mm plant, the 23 evaluation targets,
    /// 2026-12-22): 21 reached with it, 19 without. ellipse:0.18x0.12 at 0 and 90 degrees are
    /// reached in 2 actions (0.089, a 14 mm pass below their 15.7 mm floor, predicted 0.095)
    /// instead of missing at 0.115 and 0.112 after 4; no other run changed. With no lowest
    /// height, 18: circle:0.17, 0.18 and 0.19 were lost to 8 and 10 mm finishing passes.
    pub sheet_floor_finish: bool,
    /// The lowest finishing pass below the floor, metres; default 12 mm, two particle spacings
    /// of the shipped table (3 mm particles). Thinner sheets are under two particles thick in
    /// the table and in the plant, and one-step predictions of them were off: finishing passes
    /// at 8 and 10 mm were predicted to reach circle:0.17-0.19 (0.059 for a 10 mm pass) and the
    /// plant showed 0.13-0.16 (closed loop, 2026-12-22), where a 14 mm pass on ellipse:0.18x0.12
    /// was predicted 0.095 and observed 0.092.
    pub sheet_floor_finish_min_height: f64,
    /// When no action is predicted to improve the cost, plan again with the table read as
    /// changes ([`InterpConfig::change`]): each neighbour's change added to the observed shape,
    /// instead of eq. 9.13's mix of the neighbours' results. A state far from every table state
    /// (a sheet the table has seen few of) is predicted to become its neighbours' results
    /// whatever it is, and those can say that every pass makes it worse.
    ///
    /// Measured in closed loop (`rodyman stretch`, 2.5 mm plant, the 23 evaluation targets,
    /// the 13-state table, 2026-12-23): 23 reached with it, 22 without. On
    /// ellipse:0.20x0.14@135 two passes leave a 13.6 mm sheet at 0.103, where eq. 9.13
    /// predicts every pass above the floor to end at 0.23-0.30 (a 14 mm pass on a 13.6 mm
    /// sheet cannot move it that far); read as changes, a 12 mm pass along the target's axis is
    /// predicted to 0.078 and the plant ends at 0.068. No other run changed: a fallback acts
    /// only where the run would otherwise stop. Reading the table as changes for every decision
    /// reached 21 (circle:0.17 and 0.18 lost at 0.104 and 0.116).
    ///
    /// [`InterpConfig::change`]: crate::interp::InterpConfig::change
    pub change_fallback: bool,
    /// Measure a round dough's local angles from the target's long axis
    /// ([`ActionLattice::round_elongation`]): off by default, see [`InterpConfig::smooth_axis`]
    /// for what the two together were measured to do (the chapter's frame is the longest ray).
    ///
    /// [`InterpConfig::smooth_axis`]: crate::interp::InterpConfig::smooth_axis
    pub round_frame: bool,
}

impl Default for SearchConfig {
    fn default() -> Self {
        SearchConfig {
            max_actions: 12,
            beam_width: 6,
            exact_depth: 0,
            min_gain: 1e-3,
            fine_angle_subdivisions: 1,
            fine_height_subdivisions: 1,
            sheet_floor: true,
            sheet_floor_margin: 0.002,
            sheet_floor_finish: true,
            sheet_floor_finish_min_height: 0.012,
            change_fallback: true,
            round_frame: false,
        }
    }
}

/// Widest beam [`SearchConfig::beam_width`] may ask for: as many states as the chapter's grid has
/// actions. Each depth predicts `beam_width` x 56 states, so at this width a depth predicts as
/// many (56^2) as the exhaustive search's second depth, which is the tool for looking that wide
/// ([`SearchConfig::exact_depth`]); the measured plans were found at 6 and 12. Without a bound a
/// file's `beam_width = 1000000000000` reserved room for that many states (120 TB) and aborted.
pub const MAX_BEAM_WIDTH: usize = 56;

/// Most actions per grid step [`SearchConfig::fine_angle_subdivisions`] and
/// [`SearchConfig::fine_height_subdivisions`] may ask for. On the chapter's grid (45 degrees,
/// 2 mm) 8 is 5.6 degree and 0.25 mm steps: finer than the 10 degrees between the rays of the
/// 36-ray state the predictions are made on, and a twelfth of the table's 3 mm particle
/// spacing; between two grid actions every prediction is a kernel mix of the same two grid
/// transitions, and a finer lattice only samples that mix more densely. At 8 x 8 a
/// decision scores 64 x 49 = 3136 = 56^2 actions, as many states as the exhaustive search's
/// second depth; a beam over it from the ball to circle:0.16 on the shipped table plans in
/// 0.7 s and 15 MB (2026-12-24). Every decision scores (and keeps a table of) every lattice
/// action, so 100000 x 100000 asked for 5 x 10^11 cells per decision (`rodyman plan` was seen
/// at 12.5 GB).
pub const MAX_FINE_SUBDIVISIONS: usize = 8;

impl SearchConfig {
    /// Refuses, by key, settings the search cannot use or would silently use otherwise:
    /// - `min_gain` not finite and >= 0: with NaN no action ever counts as a gain, so greedy
    ///   silently plans nothing; a negative one takes actions that worsen the cost (1 or more,
    ///   which no action can gain, is how tests ask for a run with no action);
    /// - `beam_width` 0 (no state would be kept; it was taken as 1 while the plan said "beam")
    ///   or above [`MAX_BEAM_WIDTH`];
    /// - `exact_depth` above [`MAX_EXACT_DEPTH`];
    /// - `fine_*_subdivisions` 0 (1 is "no finer search") or above [`MAX_FINE_SUBDIVISIONS`];
    /// - with the sheet floor on, a `sheet_floor_margin` or `sheet_floor_finish_min_height` that
    ///   is not a finite length >= 0: a negative margin raises the floor above the target's
    ///   sheet, and past the grid's top height it excludes every action. With the floor off
    ///   they are not used, and not checked.
    pub fn validate(&self) -> Result<(), crate::BadSetting> {
        crate::finite_non_negative("search.min_gain", self.min_gain)?;
        in_range("search.beam_width", self.beam_width, 1, MAX_BEAM_WIDTH)?;
        in_range("search.exact_depth", self.exact_depth, 0, MAX_EXACT_DEPTH)?;
        for (field, v) in [
            (
                "search.fine_angle_subdivisions",
                self.fine_angle_subdivisions,
            ),
            (
                "search.fine_height_subdivisions",
                self.fine_height_subdivisions,
            ),
        ] {
            in_range(field, v, 1, MAX_FINE_SUBDIVISIONS)?;
        }
        if self.sheet_floor {
            crate::finite_non_negative("search.sheet_floor_margin", self.sheet_floor_margin)?;
            crate::finite_non_negative(
                "search.sheet_floor_finish_min_height",
                self.sheet_floor_finish_min_height,
            )?;
        }
        Ok(())
    }
}

/// Refuses a count outside `lo..=hi`.
fn in_range(field: &'static str, v: usize, lo: usize, hi: usize) -> Result<(), crate::BadSetting> {
    if (lo..=hi).contains(&v) {
        return Ok(());
    }
    Err(crate::BadSetting {
        field,
        rule: format!("an integer from {lo} to {hi}").into(),
        value: v as f64,
    })
}

/// The score table of one decision (Fig. 9.16): predicted cost of every grid action.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ScoreTable {
    /// Rows: pin heights, metres.
    pub heights_m: Vec<f64>,
    /// Columns: local angles (relative to the longest ray), degrees.
    pub angles_deg: Vec<f64>,
    /// theta of the state decided on: column `j` is `phi = theta + angles_deg[j]` in D.
    pub theta: f64,
    /// Cost (raw) before the action.
    pub cost_before: f64,
    /// `cost[i][j]`: predicted raw cost after (height i, angle j); None when not predictable or
    /// infeasible.
    pub cost: Vec<Vec<Option<f64>>>,
    /// Why the empty cells are empty.
    pub excluded: Excluded,
}

/// How far above the dough's thickness a pin height still counts as touching it, metres: the
/// thickness is a mean (volume over area, or from depth), and rims stand higher.
pub const ABOVE_DOUGH_MARGIN: f64 = 0.002;

/// With [`SearchConfig::round_frame`], a dough whose elongation ([`elongation`]) is at most this
/// has no direction of its own: its
/// longest ray is wherever the boundary happens to bulge (the ball: every ray ties). The grid's
/// local angles are measured from that ray, so such a state would be offered passes at directions
/// that owe everything to the bulge, none of them along the target's axis unless by chance. A
/// disk is the same state in every frame (eq. 9.10 with chi unchanged), so a decision on it
/// can measure the local angles from the target's long axis instead.
pub const ROUND_ELONGATION: f64 = 1.03;

/// `y` described from the direction `theta`: the same boundary, its rays starting there (the
/// longest of them kept first).
fn reframed(y: &DoughShape, theta: f64) -> DoughShape {
    let mut radii = resample_smooth(y, theta, y.radii.len());
    radii[0] = radii.iter().cloned().fold(0.0, f64::max);
    DoughShape {
        theta: wrap_angle(theta),
        radii,
        ..y.clone()
    }
}

/// Counts of grid actions left out of a decision, by reason.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
pub struct Excluded {
    /// The pin's holding points would leave the robot's reach.
    pub unreachable: usize,
    /// No LUT transition near the action on the neighbouring states.
    pub no_transition: usize,
    /// The predicted dough would leave the plate (or its margin).
    pub off_plate: usize,
    /// The pin would pass above the dough without touching it.
    #[serde(default)]
    pub above_dough: usize,
    /// The pin would press the sheet thinner than the target's ([`Bounds::min_pass_height`]),
    /// and the pass is not a finishing one ([`Bounds::min_finishing_height`]).
    #[serde(default)]
    pub below_target_sheet: usize,
}

impl std::fmt::Display for Excluded {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} off the plate, {} out of reach, {} without a LUT transition, {} above the dough, \
             {} below the target's sheet",
            self.off_plate,
            self.unreachable,
            self.no_transition,
            self.above_dough,
            self.below_target_sheet
        )
    }
}

impl ScoreTable {
    /// Score of a cell: the predicted cost decrease (higher is better).
    pub fn score(&self, i: usize, j: usize) -> Option<f64> {
        self.cost[i][j].map(|c| self.cost_before - c)
    }
}

/// One planned action with its prediction.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Step {
    /// The action in D.
    pub action: Action,
    /// Yaw of the pin axis in D during the pass: [`pinpath::axis_yaw`] of the action's angle, or
    /// its other sense when only that one is in the robot's reach ([`Bounds::pass_yaw`]).
    pub pin_yaw: f64,
    /// Grid indices (height, local angle) of the action.
    pub cell: (usize, usize),
    /// Predicted state after the action, in D.
    pub predicted: DoughShape,
    /// Predicted cost after the action.
    pub cost: Cost,
    /// The score table of the decision that chose this action.
    pub table: ScoreTable,
}

/// A plan: actions with the predicted state after each.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct Plan {
    /// Which search made it.
    pub search: String,
    /// Cost of the start state.
    pub start_cost: Cost,
    /// The actions.
    pub steps: Vec<Step>,
    /// Whether the last predicted cost is at or below the saturation threshold.
    pub reached: bool,
    /// Why the search stopped.
    pub stop_reason: String,
    /// The score table of the decision on the plan's last state when that decision ended the
    /// plan (no action improves the predicted cost by `min_gain`): the one table that shows why
    /// the plan is as short as it is. None when the target was reached, the budget was spent,
    /// or the state left the LUT.
    pub final_table: Option<ScoreTable>,
}

impl Plan {
    /// Predicted cost at the end (the start cost for an empty plan).
    pub fn final_cost(&self) -> Cost {
        self.steps.last().map(|s| s.cost).unwrap_or(self.start_cost)
    }
}

/// The search problem: a transition model, a cost, and bounds.
#[derive(Debug, Clone, Copy)]
pub struct Problem<'a> {
    /// T-bar.
    pub predictor: &'a Predictor,
    /// Cost against the target.
    pub cost: &'a CostModel,
    /// Feasibility.
    pub bounds: &'a Bounds,
    /// The actions searched: the LUT's grid, or a finer lattice over it
    /// ([`ActionLattice::refine`]).
    pub actions: &'a ActionLattice,
}

/// The heights and local angles a decision scores: the LUT's action grid (eq. 9.8's
/// discretisation), optionally subdivided.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionLattice {
    /// Pin heights, metres, ascending.
    pub heights_m: Vec<f64>,
    /// Local angles (relative to the longest ray), degrees, ascending over one turn.
    pub angles_deg: Vec<f64>,
    /// A dough at most this elongated has its local angles measured from the target's long
    /// axis, not from its longest ray ([`ROUND_ELONGATION`] with `search.round_frame`; 0 is off,
    /// the chapter's frame).
    pub round_elongation: f64,
}

impl ActionLattice {
    /// `grid` with `angle_sub` actions per angle step (wrapping over the turn when the grid
    /// covers it) and `height_sub` per height step (the top height kept once); 0 counts as 1.
    pub fn refine(grid: &ActionGrid, angle_sub: usize, height_sub: usize) -> ActionLattice {
        let (na, nh) = (angle_sub.max(1), height_sub.max(1));
        let mut heights_m = Vec::new();
        for w in grid.heights_m.windows(2) {
            heights_m.extend((0..nh).map(|k| w[0] + (w[1] - w[0]) * k as f64 / nh as f64));
        }
        heights_m.extend(grid.heights_m.last().copied());
        let a = &grid.angles_deg;
        let mut angles_deg = Vec::new();
        for (j, &a0) in a.iter().enumerate() {
            // The step to the next grid angle; past the last one, round the turn to the first
            // when the grid is evenly spread over it (else the last angle stands alone).
            let next = match a.get(j + 1) {
                Some(&n) => Some(n),
                None if a.len() > 1 && ((a[0] + 360.0 - a0) - (a[1] - a[0])).abs() < 1e-6 => {
                    Some(a[0] + 360.0)
                }
                None => None,
            };
            match next {
                Some(n) => angles_deg.extend((0..na).map(|k| a0 + (n - a0) * k as f64 / na as f64)),
                None => angles_deg.push(a0),
            }
        }
        ActionLattice {
            heights_m,
            angles_deg,
            round_elongation: 0.0,
        }
    }
}

struct Child {
    action: Action,
    pin_yaw: f64,
    cell: (usize, usize),
    state: DoughShape,
    cost: Cost,
}

impl Problem<'_> {
    /// Every feasible, predictable grid action on `y`, with the score table.
    fn expand(
        &self,
        y: &DoughShape,
        cost_y: &Cost,
    ) -> Result<(Vec<Child>, ScoreTable), InterpError> {
        let grid = self.actions;
        let framed;
        let y = if grid.round_elongation > 0.0 && elongation(y) <= grid.round_elongation {
            framed = reframed(y, self.cost.target().theta);
            &framed
        } else {
            y
        };
        let nb = self.predictor.neighbours(y)?;
        let (nh, na) = (grid.heights_m.len(), grid.angles_deg.len());
        let mut table = ScoreTable {
            heights_m: grid.heights_m.clone(),
            angles_deg: grid.angles_deg.clone(),
            theta: y.theta,
            cost_before: cost_y.raw,
            cost: vec![vec![None; na]; nh],
            excluded: Excluded::default(),
        };
        let mut children = Vec::with_capacity(nh * na);
        for i in 0..nh {
            for j in 0..na {
                let height = grid.heights_m[i];
                let local = grid.angles_deg[j].to_radians();
                let action = Action {
                    height,
                    angle: wrap_angle(y.theta + local),
                };
                // A pin that passes above the sheet does nothing to it, whatever the table's
                // kernel mixes in from thicker neighbours (seen in the demo: a 20 mm pass over a
                // 12 mm sheet chosen ten times, predicted to help, observed to do nothing).
                if height > y.thickness + ABOVE_DOUGH_MARGIN {
                    table.excluded.above_dough += 1;
                    continue;
                }
                let below_floor = height < self.bounds.min_pass_height;
                let may_finish = self
                    .bounds
                    .min_finishing_height
                    .is_some_and(|h| height >= h);
                if below_floor && !may_finish {
                    table.excluded.below_target_sheet += 1;
                    continue;
                }
                let Ok(l) = self.predictor.predict_local(&nb, height, local) else {
                    table.excluded.no_transition += 1;
                    continue;
                };
                let state = crate::state::extend(y, &l);
                if !self.bounds.on_plate(&state) {
                    table.excluded.off_plate += 1;
                    continue;
                }
                let cost = self.cost.cost(&state);
                if below_floor && cost.value > 0.0 {
                    table.excluded.below_target_sheet += 1;
                    continue;
                }
                // Last, as the dearest check: its first query of a reach node solves an IK.
                let Some(pin_yaw) = self.bounds.pass_yaw(y, action) else {
                    table.excluded.unreachable += 1;
                    continue;
                };
                table.cost[i][j] = Some(cost.raw);
                children.push(Child {
                    action,
                    pin_yaw,
                    cell: (i, j),
                    state,
                    cost,
                });
            }
        }
        Ok((children, table))
    }

    fn check_start(&self, start: &DoughShape) -> Result<Cost, PlanError> {
        start
            .validate()
            .map_err(|e| PlanError::BadState(format!("start: {e}")))?;
        self.predictor.neighbours(start)?;
        Ok(self.cost.cost(start))
    }

    /// One greedy decision on `y`: the best-scoring action (lowest predicted cost) and the table.
    pub fn decide(&self, y: &DoughShape) -> Result<(Option<Step>, ScoreTable), InterpError> {
        let c = self.cost.cost(y);
        let (children, table) = self.expand(y, &c)?;
        let best = children
            .into_iter()
            .min_by(|a, b| a.cost.raw.total_cmp(&b.cost.raw))
            .map(|ch| Step {
                action: ch.action,
                pin_yaw: ch.pin_yaw,
                cell: ch.cell,
                predicted: ch.state,
                cost: ch.cost,
                table: table.clone(),
            });
        Ok((best, table))
    }

    /// The chapter's greedy planner: take the best-scoring action until the target is reached,
    /// no action improves the cost by `min_gain`, or `max_actions` are planned.
    pub fn greedy(&self, start: &DoughShape, cfg: &SearchConfig) -> Result<Plan, PlanError> {
        cfg.validate()?;
        let start_cost = self.check_start(start)?;
        let mut plan = Plan {
            search: "greedy".into(),
            start_cost,
            steps: Vec::new(),
            reached: start_cost.value == 0.0,
            stop_reason: String::new(),
            final_table: None,
        };
        let mut y = start.clone();
        let mut c = start_cost;
        while !plan.reached && plan.steps.len() < cfg.max_actions {
            let (best, table) = match self.decide(&y) {
                Ok(d) => d,
                Err(e) => {
                    plan.stop_reason = format!("predicted state left the LUT: {e}");
                    return Ok(plan);
                }
            };
            let Some(step) = best.filter(|s| s.cost.raw <= c.raw - cfg.min_gain) else {
                plan.stop_reason = format!(
                    "no action improves the predicted cost (excluded: {})",
                    table.excluded
                );
                plan.final_table = Some(table);
                return Ok(plan);
            };
            y = step.predicted.clone();
            c = step.cost;
            plan.reached = c.value == 0.0;
            plan.steps.push(step);
        }
        plan.stop_reason = if plan.reached {
            "target reached".into()
        } else {
            format!("action budget of {} spent", cfg.max_actions)
        };
        Ok(plan)
    }

    /// Beam search over predicted states: keeps the `beam_width` lowest-cost distinct states per
    /// depth and stops at the first depth where one reaches the target, so it finds plans of
    /// fewer actions than greedy where greedy's early choices are short-sighted. The greedy plan
    /// is computed too and returned instead when it is shorter, or cheaper when neither reaches
    /// the target, so the result is never worse than greedy (`search` says which one won).
    pub fn beam(&self, start: &DoughShape, cfg: &SearchConfig) -> Result<Plan, PlanError> {
        // A beam of width 0 keeps no state; refused here too, not taken as 1.
        cfg.validate()?;
        let start_cost = self.check_start(start)?;
        let greedy = self.greedy(start, cfg)?;
        #[derive(Clone)]
        struct Node {
            state: DoughShape,
            cost: Cost,
            steps: Vec<Step>,
        }
        let mut beam = vec![Node {
            state: start.clone(),
            cost: start_cost,
            steps: Vec::new(),
        }];
        let mut best = beam[0].clone();
        let mut found: Option<Node> = None;
        let mut search = "beam";
        if cfg.exact_depth > 0 && start_cost.value > 0.0 {
            let f =
                self.fewest_actions(start, cfg.exact_depth, exact_node_budget(cfg.exact_depth))?;
            if let Some(steps) = f.reached.and_then(|(seq, _)| self.replay(start, &seq)) {
                let last = steps.last().map(|s| (s.predicted.clone(), s.cost));
                if let Some((state, cost)) = last {
                    found = Some(Node { state, cost, steps });
                    search = "beam (exhaustive over the first actions)";
                }
            }
        }
        let beta = self.predictor.config().beta;
        if start_cost.value > 0.0 && found.is_none() {
            'depth: for _ in 0..cfg.max_actions {
                // The children of a depth refer to their parent and its decision's table by
                // index; only the few kept become nodes with their steps. Copying the table
                // and the steps into every child made a depth cost beam_width x actions x
                // (steps x table): quadratic in the lattice size, 2.4 GB and 8.5 s for four
                // depths over an 8 x 8 finer lattice from the ball, 15 MB and 0.7 s this way
                // (the same plan).
                let mut tables: Vec<ScoreTable> = Vec::with_capacity(beam.len());
                let mut next: Vec<(usize, usize, Child)> = Vec::new();
                for (parent, node) in beam.iter().enumerate() {
                    let Ok((children, table)) = self.expand(&node.state, &node.cost) else {
                        continue;
                    };
                    let t = tables.len();
                    tables.push(table);
                    next.extend(children.into_iter().map(|ch| (parent, t, ch)));
                }
                if next.is_empty() {
                    break;
                }
                let node_of = |(parent, t, ch): (usize, usize, Child)| {
                    let mut steps = beam[parent].steps.clone();
                    steps.push(Step {
                        action: ch.action,
                        pin_yaw: ch.pin_yaw,
                        cell: ch.cell,
                        predicted: ch.state.clone(),
                        cost: ch.cost,
                        table: tables[t].clone(),
                    });
                    Node {
                        state: ch.state,
                        cost: ch.cost,
                        steps,
                    }
                };
                next.sort_by(|a, b| a.2.cost.raw.total_cmp(&b.2.cost.raw));
                if next[0].2.cost.value == 0.0 {
                    found = Some(node_of(next.swap_remove(0)));
                    break 'depth;
                }
                let mut kept: Vec<(usize, usize, Child)> = Vec::with_capacity(cfg.beam_width);
                for n in next {
                    if kept.len() >= cfg.beam_width {
                        break;
                    }
                    let dup = kept.iter().any(|k| {
                        sim_x(&k.2.state, &n.2.state, beta) < 0.05
                            && (k.2.state.center[0] - n.2.state.center[0])
                                .hypot(k.2.state.center[1] - n.2.state.center[1])
                                < 0.003
                    });
                    if !dup {
                        kept.push(n);
                    }
                }
                let kept: Vec<Node> = kept.into_iter().map(node_of).collect();
                if kept[0].cost.raw < best.cost.raw {
                    best = kept[0].clone();
                }
                beam = kept;
            }
        }
        let (node, reached) = match found {
            Some(n) => (n, true),
            None => (best, start_cost.value == 0.0),
        };
        // Why the beam's best state is where the plan ends: its own decision, when the depth
        // budget was not what stopped it (the beam does not keep tables of states it dropped).
        let final_table = if reached || node.steps.len() >= cfg.max_actions {
            None
        } else if node.steps.is_empty() {
            greedy.final_table.clone()
        } else {
            self.decide(&node.state).ok().map(|(_, t)| t)
        };
        let beam_plan = Plan {
            search: search.into(),
            start_cost,
            reached,
            stop_reason: if reached {
                "target reached".into()
            } else if node.steps.is_empty() {
                greedy.stop_reason.clone()
            } else {
                "no beam state reached the target".into()
            },
            steps: node.steps,
            final_table,
        };
        let greedy_better = match (greedy.reached, beam_plan.reached) {
            (true, true) => greedy.steps.len() < beam_plan.steps.len(),
            (true, false) => true,
            (false, true) => false,
            (false, false) => greedy.final_cost().raw < beam_plan.final_cost().raw,
        };
        Ok(if greedy_better {
            Plan {
                search: "beam (greedy plan kept: it was better)".into(),
                ..greedy
            }
        } else {
            beam_plan
        })
    }
}

/// Deepest exhaustive prefix [`SearchConfig::exact_depth`] may ask for: depth 4 is up to ten
/// million predicted states, minutes per decision.
pub const MAX_EXACT_DEPTH: usize = 3;

/// States [`SearchConfig::exact_depth`] may predict: what iterative deepening to that depth
/// predicts when each state offers the whole 7 x 8 grid (depth `d` predicts `56 + ... + 56^d`
/// again), and no more: past it the search falls to the beam.
fn exact_node_budget(depth: usize) -> u64 {
    let per_depth = |d: u32| (1..=d).map(|k| 56u64.saturating_pow(k)).sum::<u64>();
    (1..=depth as u32).map(per_depth).sum()
}

impl Problem<'_> {
    /// The steps of a sequence of grid actions from `start`, each with its decision's table;
    /// `None` when one of them is no longer among the feasible actions of its state (it was
    /// found by the same expansion, so only if the model changed in between).
    fn replay(&self, start: &DoughShape, seq: &[Action]) -> Option<Vec<Step>> {
        let mut y = start.clone();
        let mut steps = Vec::with_capacity(seq.len());
        for a in seq {
            let c = self.cost.cost(&y);
            let (children, table) = self.expand(&y, &c).ok()?;
            let ch = children.into_iter().find(|ch| ch.action == *a)?;
            y = ch.state.clone();
            steps.push(Step {
                action: ch.action,
                pin_yaw: ch.pin_yaw,
                cell: ch.cell,
                predicted: ch.state,
                cost: ch.cost,
                table,
            });
        }
        Some(steps)
    }
}

/// What [`Problem::fewest_actions`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct Fewest {
    /// The fewest grid actions predicted to reach the target: the sequence of that length with
    /// the lowest predicted cost, and that cost; `None` when no sequence of up to
    /// `searched_depth` actions does.
    pub reached: Option<(Vec<Action>, Cost)>,
    /// Every sequence of up to this many actions was predicted (the length of `reached` when
    /// one was found; of that length, maybe not all when `budget_spent`).
    pub searched_depth: usize,
    /// The lowest predicted raw cost over all sequences of each length `1..`, for the lengths
    /// searched to the end without reaching the target.
    pub best_cost_by_depth: Vec<f64>,
    /// States predicted.
    pub nodes: u64,
    /// The node budget ran out (during depth `searched_depth + 1` when nothing was reached).
    pub budget_spent: bool,
}

/// The state of one depth of the exhaustive search.
struct Descent<'p> {
    path: Vec<Action>,
    /// Lowest raw cost at the depth's leaves.
    best: f64,
    /// The cheapest leaf that reaches the target.
    found: Option<(Vec<Action>, Cost)>,
    nodes: &'p mut u64,
    max_nodes: u64,
}

impl Problem<'_> {
    /// The fewest actions that reach the target under the model, by predicting every sequence
    /// of grid actions (iterative deepening, no pruning beyond the feasibility rules every
    /// search applies) up to `max_depth` actions or `max_nodes` predicted states; of the
    /// sequences of that length that reach it, the cheapest. It is the yardstick for the other
    /// two searches: a plan of `n` actions is the shortest there is when this finds nothing
    /// shorter. Exponential (each depth multiplies the states by the feasible actions per state,
    /// up to 56; about 14 us per state on the shipped LUT), so a check and not a planner: on the
    /// evaluation targets the beam plan is as short as this finds on 20 of 21.
    pub fn fewest_actions(
        &self,
        start: &DoughShape,
        max_depth: usize,
        max_nodes: u64,
    ) -> Result<Fewest, PlanError> {
        let c0 = self.check_start(start)?;
        let mut out = Fewest {
            reached: (c0.value == 0.0).then(|| (Vec::new(), c0)),
            searched_depth: 0,
            best_cost_by_depth: Vec::new(),
            nodes: 0,
            budget_spent: false,
        };
        if out.reached.is_some() {
            return Ok(out);
        }
        for depth in 1..=max_depth {
            let mut d = Descent {
                path: Vec::with_capacity(depth),
                best: f64::INFINITY,
                found: None,
                nodes: &mut out.nodes,
                max_nodes,
            };
            let complete = self.descend(start, &c0, depth, &mut d);
            let (best, found) = (d.best, d.found);
            out.budget_spent = !complete;
            if found.is_some() {
                out.searched_depth = depth;
                out.reached = found;
                return Ok(out);
            }
            if !complete {
                return Ok(out);
            }
            out.searched_depth = depth;
            out.best_cost_by_depth.push(best);
        }
        Ok(out)
    }

    /// Every sequence of `remaining` more actions from `y`; false when the budget ran out.
    fn descend(&self, y: &DoughShape, cost_y: &Cost, remaining: usize, d: &mut Descent) -> bool {
        // A predicted state outside the table's support has no successors the model can
        // predict: that branch ends, as it does for the beam search.
        let Ok((children, _)) = self.expand(y, cost_y) else {
            return true;
        };
        *d.nodes += children.len() as u64;
        if *d.nodes > d.max_nodes {
            return false;
        }
        for ch in &children {
            if remaining == 1 {
                d.best = d.best.min(ch.cost.raw);
                let cheaper = d.found.as_ref().is_none_or(|(_, c)| ch.cost.raw < c.raw);
                if ch.cost.value == 0.0 && cheaper {
                    let mut seq = d.path.clone();
                    seq.push(ch.action);
                    d.found = Some((seq, ch.cost));
                }
                continue;
            }
            d.path.push(ch.action);
            let complete = self.descend(&ch.state, &ch.cost, remaining - 1, d);
            d.path.pop();
            if !complete {
                return false;
            }
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::cost::CostConfig;
    use crate::interp::InterpConfig;
    use std::f64::consts::PI;

    fn setup(target: &DoughShape) -> Setup {
        let ball = DoughShape::ball(300e-6, 36);
        let lut = crate::standin::lut(&ball, 400, &ActionGrid::default());
        let plate = PlateConfig::default();
        (
            Predictor::new(lut, InterpConfig::default()),
            CostModel::new(&plate, target, CostConfig::default()).unwrap(),
            Bounds::new(&plate, 0.30, 0.03),
            ActionLattice::refine(&ActionGrid::default(), 1, 1),
        )
    }

    type Setup = (Predictor, CostModel, Bounds, ActionLattice);

    fn problem(s: &Setup) -> Problem<'_> {
        Problem {
            predictor: &s.0,
            cost: &s.1,
            bounds: &s.2,
            actions: &s.3,
        }
    }

    #[test]
    fn greedy_and_beam_plans_reach_a_coverable_disk_and_beam_is_not_longer() {
        let target = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        let s = setup(&target);
        let pr = problem(&s);
        let ball = DoughShape::ball(300e-6, 36);
        let g = pr.greedy(&ball, &SearchConfig::default()).unwrap();
        let bm = pr.beam(&ball, &SearchConfig::default()).unwrap();
        assert!(bm.reached, "beam: {}", bm.stop_reason);
        if g.reached {
            assert!(bm.steps.len() <= g.steps.len());
        }
        // Each step's prediction is the model's prediction of the previous state.
        let mut y = ball.clone();
        for s in &bm.steps {
            let again = pr.predictor.predict(&y, s.action).unwrap();
            assert!(sim_x(&again, &s.predicted, 10.0) < 1e-6);
            y = s.predicted.clone();
        }
        assert!(bm.final_cost().raw <= 0.1);
    }

    #[test]
    fn a_beam_of_width_zero_is_refused_by_name_and_not_taken_as_one() {
        let target = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        let s = setup(&target);
        let pr = problem(&s);
        let ball = DoughShape::ball(300e-6, 36);
        let width = |w: usize| SearchConfig {
            beam_width: w,
            ..SearchConfig::default()
        };
        for w in [0, MAX_BEAM_WIDTH + 1] {
            let e = pr.beam(&ball, &width(w)).unwrap_err();
            assert!(
                matches!(&e, PlanError::Setting(b) if b.field == "search.beam_width"),
                "{e}"
            );
            // Said once: the setting is the message, not also its cause.
            assert!(std::error::Error::source(&e).is_none(), "{e}");
        }
        // Greedy refuses it too: `Planner::plan` runs either with the same settings.
        assert!(matches!(
            pr.greedy(&ball, &width(0)),
            Err(PlanError::Setting(_))
        ));
        // The narrowest and the widest beam plan.
        for w in [1, MAX_BEAM_WIDTH] {
            let p = pr.beam(&ball, &width(w)).unwrap();
            assert!(p.reached, "width {w}: {}", p.stop_reason);
        }
    }

    #[test]
    fn a_plan_that_stops_for_want_of_a_good_action_keeps_the_table_that_stopped_it() {
        let target = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        let s = setup(&target);
        let pr = problem(&s);
        let ball = DoughShape::ball(300e-6, 36);
        // No pass gains a whole cost unit: the first decision ends the plan.
        let strict = SearchConfig {
            min_gain: 1.0,
            ..SearchConfig::default()
        };
        let (_, first) = pr.decide(&ball).unwrap();
        let g = pr.greedy(&ball, &strict).unwrap();
        assert!(g.steps.is_empty() && !g.reached);
        assert!(
            g.stop_reason.starts_with("no action improves"),
            "{}",
            g.stop_reason
        );
        assert_eq!(g.final_table.as_ref(), Some(&first));
        assert!(first.cost.iter().flatten().any(Option::is_some));
        // A reached plan and a spent budget have no such decision.
        let reached = pr.greedy(&ball, &SearchConfig::default()).unwrap();
        assert!(reached.reached && reached.final_table.is_none());
        let one = SearchConfig {
            max_actions: 1,
            ..SearchConfig::default()
        };
        for p in [
            pr.greedy(&ball, &one).unwrap(),
            pr.beam(&ball, &one).unwrap(),
        ] {
            assert!(!p.reached && p.steps.len() == 1, "{}", p.stop_reason);
            assert!(p.final_table.is_none(), "{}", p.search);
        }
    }

    #[test]
    fn a_target_larger_than_the_dough_can_cover_is_infeasible() {
        let target = DoughShape::ellipse([0.0, 0.0], 0.14, 0.12, 0.0, 36, 0.01);
        let (_, _, b, _) = setup(&DoughShape::disk([0.0, 0.0], 0.05, 36, 0.01));
        let e = b.check_target(&target, 300e-6, 0.1).unwrap_err();
        assert!(matches!(e, PlanError::Infeasible(_)), "{e}");
        assert!(e.to_string().contains("cm^2"), "{e}");
        let off = DoughShape::disk([0.18, 0.0], 0.05, 36, 0.01);
        assert!(matches!(
            b.check_target(&off, 300e-6, 0.1),
            Err(PlanError::Infeasible(_))
        ));
        let ok = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        assert!(b.check_target(&ok, 300e-6, 0.1).is_ok());
    }

    #[test]
    fn a_start_state_with_the_wrong_radius_count_is_refused() {
        let target = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        let s = setup(&target);
        let pr = problem(&s);
        let e = pr
            .greedy(&DoughShape::ball(300e-6, 24), &SearchConfig::default())
            .unwrap_err();
        assert!(
            matches!(
                e,
                PlanError::Start(InterpError::RadiusCount {
                    got: 24,
                    expected: 36
                })
            ),
            "{e}"
        );
    }

    #[test]
    fn the_score_table_has_every_grid_cell_and_the_choice_is_its_best() {
        let target = DoughShape::ellipse([0.0, 0.0], 0.11, 0.07, 0.5, 36, 0.01);
        let s = setup(&target);
        let pr = problem(&s);
        let (best, table) = pr.decide(&DoughShape::ball(300e-6, 36)).unwrap();
        let best = best.unwrap();
        assert_eq!(table.cost.len(), 7);
        assert!(table.cost.iter().all(|r| r.len() == 8));
        let min = table
            .cost
            .iter()
            .flatten()
            .flatten()
            .cloned()
            .fold(f64::INFINITY, f64::min);
        assert_eq!(table.cost[best.cell.0][best.cell.1], Some(min));
    }

    #[test]
    fn passes_below_the_floor_are_excluded_and_counted_and_the_planner_sets_it_from_the_target() {
        let target = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        let (p, c, mut b, l) = setup(&target);
        b.min_pass_height = 0.0125;
        let pr = Problem {
            predictor: &p,
            cost: &c,
            bounds: &b,
            actions: &l,
        };
        // 8, 10 and 12 mm are below 12.5 mm: 3 rows of 8 angles.
        let (_, table) = pr.decide(&DoughShape::ball(300e-6, 36)).unwrap();
        assert_eq!(
            table.excluded.below_target_sheet,
            3 * 8,
            "{}",
            table.excluded
        );
        for (i, h) in table.heights_m.iter().enumerate() {
            assert_eq!(
                table.cost[i].iter().any(Option::is_some),
                *h > 0.0125,
                "row {h}"
            );
        }
        assert!(table
            .excluded
            .to_string()
            .contains("24 below the target's sheet"));
        // Planner::new: volume over target area, minus the margin; none without one.
        let map = hw_config::map::HardwareMap::default_map();
        let lut = crate::standin::lut(&DoughShape::ball(300e-6, 36), 20, &ActionGrid::default());
        let mut cfg = crate::PlannerConfig::default();
        cfg.search.sheet_floor = false;
        let none = crate::Planner::new(lut.clone(), &target, &map, cfg.clone()).unwrap();
        assert_eq!(none.bounds.min_pass_height, 0.0);
        cfg.search.sheet_floor = true;
        cfg.search.sheet_floor_margin = 0.003;
        let floor = crate::Planner::new(lut, &target, &map, cfg).unwrap();
        let expect = map.dough.volume / target.area() - 0.003;
        assert!((floor.bounds.min_pass_height - expect).abs() < 1e-15);
        assert_eq!(
            floor.bounds.min_finishing_height,
            Some(0.012),
            "the settings' default"
        );
        // The default is on, one 2 mm height step below the target's sheet.
        let d = SearchConfig::default();
        assert!(d.sheet_floor);
        assert_eq!(d.sheet_floor_margin, 0.002);
    }

    #[test]
    fn a_pass_below_the_floor_is_kept_only_when_it_is_predicted_to_reach_the_target() {
        // The target is the model's own prediction of an 8 mm pass from the ball: that pass
        // reaches it (cost 0) and is below a 12.5 mm floor, as are the 10 and 12 mm rows.
        let ball = DoughShape::ball(300e-6, 36);
        let finishing = Action {
            height: 0.008,
            angle: ball.theta,
        };
        let target = {
            let s = setup(&DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01));
            s.0.predict(&ball, finishing).unwrap()
        };
        let (p, c, mut b, l) = setup(&target);
        b.min_pass_height = 0.0125;
        let table_with = |min_finishing_height: Option<f64>| {
            let b = Bounds {
                min_finishing_height,
                ..b.clone()
            };
            let pr = Problem {
                predictor: &p,
                cost: &c,
                bounds: &b,
                actions: &l,
            };
            pr.decide(&ball).unwrap()
        };
        let (strict_best, strict) = table_with(None);
        let (best, table) = table_with(Some(0.0));
        let below = |i: usize| table.heights_m[i] < 0.0125;
        let mut kept_below = 0;
        for i in 0..table.heights_m.len() {
            for j in 0..table.angles_deg.len() {
                let a = Action {
                    height: table.heights_m[i],
                    angle: wrap_angle(ball.theta + table.angles_deg[j].to_radians()),
                };
                // What the model says of the cell, computed here from the predictor and cost.
                let finishes = p.predict(&ball, a).map(|y| c.cost(&y).value == 0.0);
                if below(i) {
                    assert_eq!(strict.cost[i][j], None, "no floor exception when off");
                    let kept = table.cost[i][j].is_some();
                    assert_eq!(kept, finishes == Ok(true), "cell {i},{j}");
                    kept_below += usize::from(kept);
                } else {
                    assert_eq!(table.cost[i][j], strict.cost[i][j], "cell {i},{j}");
                }
            }
        }
        assert!(
            kept_below >= 1,
            "the 8 mm pass the target came from is kept"
        );
        assert_eq!(table.cost[0][0], Some(0.0));
        assert_eq!(
            table.excluded.below_target_sheet + kept_below,
            strict.excluded.below_target_sheet
        );
        // The decision takes the finishing pass (raw cost 0); without the exception it cannot.
        let best = best.unwrap();
        assert_eq!((best.cost.raw, best.action.height), (0.0, 0.008));
        assert!(strict_best.is_none_or(|s| s.action.height > 0.0125));
        // The exception stops at its lowest height: from 10 mm, the 8 mm row is excluded again.
        let (_, from_10) = table_with(Some(0.010));
        assert!(from_10.cost[0].iter().all(Option::is_none));
        for i in 1..table.heights_m.len() {
            assert_eq!(from_10.cost[i], table.cost[i], "row {i}");
        }
        // Planner::new takes the exception from the settings, on by default.
        assert!(SearchConfig::default().sheet_floor_finish);
    }

    #[test]
    fn passes_above_a_thin_sheet_are_excluded_as_doing_nothing() {
        let target = DoughShape::disk([0.0, 0.0], 0.09, 36, 0.01);
        let s = setup(&target);
        let pr = problem(&s);
        // A 12 mm sheet: heights 16, 18 and 20 mm (3 rows of 8 angles) cannot touch it.
        let mut sheet = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.012);
        let (_, table) = pr.decide(&sheet).unwrap();
        assert_eq!(table.excluded.above_dough, 3 * 8, "{}", table.excluded);
        for (i, h) in table.heights_m.iter().enumerate() {
            if *h > 0.014 + 1e-9 {
                assert!(table.cost[i].iter().all(Option::is_none), "row {h}");
            }
        }
        // The ball is taller than every height: nothing is excluded for that reason.
        sheet = DoughShape::ball(300e-6, 36);
        let (_, table) = pr.decide(&sheet).unwrap();
        assert_eq!(table.excluded.above_dough, 0);
    }

    #[test]
    fn a_round_dough_is_framed_on_the_targets_axis_and_a_long_one_on_its_own() {
        // The target's axis, 0.5 rad (28.6 degrees), is no multiple of the grid's 45 degrees.
        let axis = 0.5;
        let target = DoughShape::ellipse([0.0, 0.0], 0.11, 0.07, axis, 36, 0.01);
        let (p, c, b, mut l) = setup(&target);
        let ball = DoughShape::ball(300e-6, 36);
        let chapter = Problem {
            predictor: &p,
            cost: &c,
            bounds: &b,
            actions: &l,
        };
        // Off (the default): the ball's own frame, theta 0.
        let (_, table) = chapter.decide(&ball).unwrap();
        assert_eq!(table.theta, 0.0);
        l.round_elongation = ROUND_ELONGATION;
        let pr = Problem {
            predictor: &p,
            cost: &c,
            bounds: &b,
            actions: &l,
        };
        let on_grid_from = |angle: f64, frame: f64| {
            let steps = wrap_angle(angle - frame) / (PI / 4.0);
            (steps - steps.round()).abs() < 1e-9
        };
        // The ball (theta 0, every ray the same): its passes are offered along the target's axis
        // and every 45 degrees from it, not from its own theta.
        let (best, table) = pr.decide(&ball).unwrap();
        assert!((table.theta - axis).abs() < 1e-12, "frame {}", table.theta);
        let best = best.unwrap();
        assert!(
            on_grid_from(best.action.angle, axis),
            "{}",
            best.action.angle
        );
        assert!(!on_grid_from(best.action.angle, 0.0));
        // An elongated dough keeps its own frame, its longest ray.
        let long = DoughShape::ellipse([0.0, 0.0], 0.09, 0.06, 1.0, 36, 0.015);
        assert!(elongation(&long) > ROUND_ELONGATION);
        let (best, table) = pr.decide(&long).unwrap();
        assert!((table.theta - 1.0).abs() < 1e-12, "frame {}", table.theta);
        assert!(on_grid_from(best.unwrap().action.angle, 1.0));
    }

    #[test]
    fn a_refined_lattice_subdivides_every_step_and_wraps_the_angles_round_the_turn() {
        let g = ActionGrid::default();
        let l = ActionLattice::refine(&g, 5, 4);
        // 7 heights, 6 steps of 2 mm in quarters, the top kept once; 8 angles round the turn in
        // fifths of 45 degrees.
        assert_eq!((l.heights_m.len(), l.angles_deg.len()), (6 * 4 + 1, 8 * 5));
        for w in l.heights_m.windows(2) {
            assert!((w[1] - w[0] - 0.0005).abs() < 1e-12, "{w:?}");
        }
        for w in l.angles_deg.windows(2) {
            assert!((w[1] - w[0] - 9.0).abs() < 1e-9, "{w:?}");
        }
        assert_eq!(*l.angles_deg.last().unwrap(), 315.0 + 36.0);
        // Every grid action is on the lattice, and 1 x 1 is the grid itself.
        for h in &g.heights_m {
            assert!(l.heights_m.iter().any(|x| (x - h).abs() < 1e-12));
        }
        assert_eq!(
            ActionLattice::refine(&g, 1, 0),
            ActionLattice {
                heights_m: g.heights_m.clone(),
                angles_deg: g.angles_deg.clone(),
                round_elongation: 0.0,
            }
        );
        // A grid that does not go round the turn is not wrapped.
        let half = ActionGrid {
            angles_deg: vec![0.0, 45.0, 90.0],
            ..g.clone()
        };
        assert_eq!(
            ActionLattice::refine(&half, 3, 1).angles_deg,
            vec![0.0, 15.0, 30.0, 45.0, 60.0, 75.0, 90.0]
        );
    }

    #[test]
    fn the_score_table_of_a_refined_search_has_every_lattice_action() {
        let target = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        let (p, c, b, _) = setup(&target);
        let fine = ActionLattice::refine(&ActionGrid::default(), 3, 2);
        let pr = Problem {
            predictor: &p,
            cost: &c,
            bounds: &b,
            actions: &fine,
        };
        let (best, table) = pr.decide(&DoughShape::ball(300e-6, 36)).unwrap();
        assert_eq!(table.heights_m, fine.heights_m);
        assert_eq!(table.angles_deg, fine.angles_deg);
        assert_eq!(table.cost.len(), 13);
        assert!(table.cost.iter().all(|r| r.len() == 24));
        // Off-grid cells are predicted (eq. 9.14 between grid neighbours), not left empty.
        let off_grid = table.cost[1].iter().filter(|c| c.is_some()).count();
        assert!(off_grid > 0, "{:?}", table.cost[1]);
        let best = best.unwrap();
        let min = table
            .cost
            .iter()
            .flatten()
            .flatten()
            .cloned()
            .fold(f64::INFINITY, f64::min);
        assert_eq!(best.cost.raw, min);
    }

    /// Every sequence of two grid actions, enumerated with two nested loops over the score
    /// tables of [`Problem::decide`] and [`Predictor::predict`] (not the depth-first code):
    /// whether any reaches the target, and the lowest raw cost of those that do not.
    fn two_action_enumeration(pr: &Problem<'_>, start: &DoughShape) -> (bool, f64) {
        let (_, t1) = pr.decide(start).unwrap();
        let (mut reached, mut best) = (false, f64::INFINITY);
        for (i, row) in t1.cost.iter().enumerate() {
            for (j, c) in row.iter().enumerate() {
                if c.is_none() {
                    continue;
                }
                let action = Action {
                    height: t1.heights_m[i],
                    angle: wrap_angle(t1.theta + t1.angles_deg[j].to_radians()),
                };
                let y1 = pr.predictor.predict(start, action).unwrap();
                let Ok((Some(step), _)) = pr.decide(&y1) else {
                    continue;
                };
                reached |= step.cost.value == 0.0;
                best = best.min(step.cost.raw);
            }
        }
        (reached, best)
    }

    #[test]
    fn the_exhaustive_search_agrees_with_a_plain_enumeration_and_bounds_beam_and_greedy() {
        let ball = DoughShape::ball(300e-6, 36);
        // The stand-in model needs three passes to this disk (measured: greedy and beam both
        // take 3), so depth 2 is searched to the end and depth 3 finds a sequence.
        {
            let target = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
            let two_reach = false;
            let s = setup(&target);
            let pr = problem(&s);
            let (reached2, best2) = two_action_enumeration(&pr, &ball);
            assert_eq!(reached2, two_reach, "target {:?}", target.radii[0]);
            let f = pr.fewest_actions(&ball, 2, u64::MAX).unwrap();
            assert!(!f.budget_spent);
            match &f.reached {
                Some((seq, cost)) => {
                    assert!(reached2);
                    assert!(seq.len() <= 2 && cost.value == 0.0);
                }
                None => {
                    assert!(!reached2);
                    assert_eq!(f.searched_depth, 2);
                    assert!((f.best_cost_by_depth[1] - best2).abs() < 1e-12);
                }
            }
            // Deeper, against the two planners: nobody reaches in fewer actions.
            let f = pr.fewest_actions(&ball, 3, 1_000_000).unwrap();
            let (seq, cost) = f.reached.clone().expect("reachable in 3");
            assert_eq!(f.searched_depth, seq.len());
            let g = pr.greedy(&ball, &SearchConfig::default()).unwrap();
            let bm = pr.beam(&ball, &SearchConfig::default()).unwrap();
            assert!(bm.reached);
            assert!(
                seq.len() <= bm.steps.len(),
                "{} > beam {}",
                seq.len(),
                bm.steps.len()
            );
            if g.reached {
                assert!(bm.steps.len() <= g.steps.len());
            }
            // The sequence found, predicted again action by action, reaches the target at its
            // last action and not before (iterative deepening would have stopped there).
            let mut y = ball.clone();
            for (k, a) in seq.iter().enumerate() {
                y = pr.predictor.predict(&y, *a).unwrap();
                let here = pr.cost.cost(&y);
                assert_eq!(here.value == 0.0, k + 1 == seq.len(), "action {k}");
            }
            assert!((pr.cost.cost(&y).raw - cost.raw).abs() < 1e-9);
        }
    }

    #[test]
    fn the_exhaustive_search_stops_at_its_budget_and_says_how_deep_it_got() {
        let target = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        let s = setup(&target);
        let pr = problem(&s);
        let ball = DoughShape::ball(300e-6, 36);
        let one = pr.fewest_actions(&ball, 1, u64::MAX).unwrap();
        assert_eq!(one.searched_depth, 1);
        assert!(one.reached.is_none());
        let per_state = one.nodes;
        assert!(per_state > 0 && per_state <= 56);
        // Enough for depth 1 and a part of depth 2.
        let f = pr.fewest_actions(&ball, 5, 3 * per_state).unwrap();
        assert!(f.budget_spent);
        assert_eq!(f.searched_depth, 1);
        assert!(f.reached.is_none());
        assert_eq!(f.best_cost_by_depth.len(), 1);
        // A start already at the target needs no action.
        let there = pr.fewest_actions(&target, 3, 1).unwrap();
        assert_eq!(there.reached.map(|(s, _)| s.len()), Some(0));
        assert_eq!(there.nodes, 0);
    }

    #[test]
    fn an_exhaustive_prefix_plans_the_cheapest_shortest_sequence_and_else_leaves_it_to_the_beam() {
        // The stand-in model needs three passes to this disk, none of two reaches it.
        let target = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        let s = setup(&target);
        let pr = problem(&s);
        let ball = DoughShape::ball(300e-6, 36);
        let shortest = pr.fewest_actions(&ball, 3, u64::MAX).unwrap();
        let (seq, cost) = shortest.reached.expect("reachable in 3");
        assert_eq!(seq.len(), 3);
        let exact = SearchConfig {
            exact_depth: 3,
            ..SearchConfig::default()
        };
        let p = pr.beam(&ball, &exact).unwrap();
        assert!(p.reached, "{}", p.stop_reason);
        assert_eq!(p.search, "beam (exhaustive over the first actions)");
        let planned: Vec<Action> = p.steps.iter().map(|s| s.action).collect();
        assert_eq!(planned, seq);
        assert!((p.final_cost().raw - cost.raw).abs() < 1e-12);
        // Each step is what the model predicts from the one before, with that decision's table.
        let mut y = ball.clone();
        for st in &p.steps {
            let (_, table) = pr.decide(&y).unwrap();
            assert_eq!(st.table, table);
            let again = pr.predictor.predict(&y, st.action).unwrap();
            assert!(sim_x(&again, &st.predicted, 10.0) < 1e-6);
            y = st.predicted.clone();
        }
        // Two actions reach nothing here: the plan is the beam's own.
        let two = SearchConfig {
            exact_depth: 2,
            ..SearchConfig::default()
        };
        let beam_only = pr.beam(&ball, &SearchConfig::default()).unwrap();
        assert_eq!(pr.beam(&ball, &two).unwrap(), beam_only);
        assert_eq!(beam_only.search, "beam");
    }

    #[test]
    fn the_exhaustive_prefix_budget_covers_iterative_deepening_over_the_whole_grid() {
        let target = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        let s = setup(&target);
        let pr = problem(&s);
        let ball = DoughShape::ball(300e-6, 36);
        let per_state = pr.fewest_actions(&ball, 1, u64::MAX).unwrap().nodes;
        // Depth 2 predicts the first depth twice, and the second once.
        assert_eq!(exact_node_budget(1), 56);
        assert_eq!(exact_node_budget(2), 56 + 56 + 56 * 56);
        let f = pr.fewest_actions(&ball, 2, exact_node_budget(2)).unwrap();
        assert!(!f.budget_spent, "{} states over budget", f.nodes);
        assert!(f.nodes > per_state && f.nodes <= exact_node_budget(2));
    }

    fn robot_bounds(map: &HardwareMap) -> Bounds {
        let mut b = Bounds::new(
            &map.plate,
            map.rolling_pin.grip_separation,
            map.pin_path.pass_margin,
        );
        b.robot = Some(RobotReach::new(map, b.plate_half).unwrap());
        b
    }

    #[test]
    fn a_pass_to_the_left_from_the_right_of_the_plate_holds_the_pin_the_other_way_round() {
        let map = HardwareMap::default_map();
        let b = robot_bounds(&map);
        let r = b.robot.as_ref().unwrap();
        let mut y = DoughShape::ball(map.dough.volume, map.dough.n_radii);
        y.center = [0.12, 0.0];
        let a = Action {
            height: 0.012,
            angle: PI,
        };
        // The first sense puts the left hand near the robot, which the arms cannot keep on the
        // plate's right (x > 0.07 m, measured in hw_config::reach).
        let first = pinpath::axis_yaw(a.angle);
        assert!((first - PI / 2.0).abs() < 1e-12);
        assert!(!r.routine_reachable(&y, a, first));
        let yaw = b.pass_yaw(&y, a).expect("in reach with the hands swapped");
        assert!((yaw - pinpath::other_sense(first)).abs() < 1e-12);
        // The IK at the start of the primitive, off the grid: forward kinematics of its joints
        // put the hands on the pin in the swapped grasp and not in the first.
        let start = [y.center[0], y.center[1], a.height + map.rolling_pin.radius];
        let ik = r.map.pin_reach();
        assert!(!ik.solve(start, first).reached());
        assert!(ik.solve(start, yaw).reached());
        // The box alone would have sent the first.
        assert!(b.pass_reachable(&y, a));
        assert_eq!(
            Bounds {
                robot: None,
                ..b.clone()
            }
            .pass_yaw(&y, a),
            Some(first)
        );
    }

    #[test]
    fn a_pass_beyond_the_arms_is_out_of_reach_in_both_senses_though_inside_the_box() {
        let map = HardwareMap::default_map();
        let b = robot_bounds(&map);
        let mut y = DoughShape::ball(map.dough.volume, map.dough.n_radii);
        // Past the plate's far edge, rolling away from the robot: the pass ends 0.37 m out.
        y.center = [0.0, 0.30];
        let a = Action {
            height: 0.012,
            angle: PI / 2.0,
        };
        assert!(b.pass_reachable(&y, a), "inside the box");
        assert_eq!(b.pass_yaw(&y, a), None);
        let (_, end) = b.pass_ends(&y, a);
        let z = a.height + map.rolling_pin.radius;
        let ik = b.robot.as_ref().unwrap().map.pin_reach();
        for yaw in [0.0, PI] {
            assert!(!ik.solve([end[0], end[1], z], yaw).reached(), "yaw {yaw}");
        }
    }

    #[test]
    fn a_plate_set_farther_from_the_robot_leaves_passes_out_of_reach_and_the_plan_avoids_them() {
        let mut map = HardwareMap::default_map();
        // The plate 0.15 m farther out along base x (D's y, away from the robot).
        map.plate_in_base.xyz[0] += 0.15;
        let ball = DoughShape::ball(map.dough.volume, map.dough.n_radii);
        let lut = crate::standin::lut(&ball, 400, &ActionGrid::default());
        let target = DoughShape::disk([0.0, 0.0], 0.08, map.dough.n_radii, 0.01);
        let planner =
            crate::Planner::new(lut, &target, &map, crate::PlannerConfig::default()).unwrap();
        let (best, table) = planner.problem().decide(&ball).unwrap();
        assert!(
            table.excluded.unreachable > 0,
            "no pass out of reach: {}",
            table.excluded
        );
        // The box alone leaves none of them out: the arms' reach does.
        let boxed = Bounds {
            robot: None,
            ..planner.bounds.clone()
        };
        let (_, t) = Problem {
            bounds: &boxed,
            ..planner.problem()
        }
        .decide(&ball)
        .unwrap();
        assert_eq!(t.excluded.unreachable, 0, "{}", t.excluded);
        let step = best.expect("some pass is in reach");
        // The chosen routine, checked pose by pose with the IK itself at its waypoints.
        let ik = planner.bounds.robot.as_ref().unwrap().map.pin_reach();
        let params = PinPathParams::from_map(&map);
        for (name, _, (p, yaw), _) in pinpath::routine(&params, &ball, step.action, step.pin_yaw) {
            assert!(ik.solve(p, yaw).reached(), "{name} at {p:?} yaw {yaw}");
        }
        // The same decision on the shipped plate leaves nothing out of reach.
        let near = crate::Planner::new(
            crate::standin::lut(&ball, 400, &ActionGrid::default()),
            &target,
            &HardwareMap::default_map(),
            crate::PlannerConfig::default(),
        )
        .unwrap();
        let (_, t) = near.problem().decide(&ball).unwrap();
        assert_eq!(t.excluded.unreachable, 0, "{}", t.excluded);
    }
}
