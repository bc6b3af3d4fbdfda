//! The RoDyMan dough planner (chapter 9.5 and 9.6): the transition LUT, dough states and their
//! cost, kernel interpolation of transitions, action search, the replanning monitor and the
//! rolling-pin path. It sits between perception (DoughState in) and rt_control (ToolPath out);
//! the `planner` process, `rodyman plan` and `rodyman stretch` all go through [`Planner`].

pub mod cost;
pub mod interp;
pub mod lut;
pub mod monitor;
pub mod pinpath;
pub mod process;
pub mod search;
#[cfg(any(test, feature = "test-fixture"))]
pub mod standin;
pub mod state;
pub mod target;

use hw_config::dough::DoughShape;
use hw_config::map::HardwareMap;

use crate::cost::{CostConfig, CostModel};
use crate::interp::{InterpConfig, Predictor};
use crate::lut::{ActionGrid, Lut, LutError};
use crate::monitor::MonitorConfig;
use crate::search::{ActionLattice, Bounds, Plan, PlanError, Problem, RobotReach, SearchConfig};

/// Every tunable of the planner, with the defaults documented on each part.
#[derive(Debug, Clone, PartialEq, Default, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// The action grid the LUT must have (the chapter's by default).
    pub grid: ActionGrid,
    /// Cost grid, kappa, saturation.
    pub cost: CostConfig,
    /// Similarity weights and kernel ranges.
    pub interp: InterpConfig,
    /// Search budget and beam width.
    pub search: SearchConfig,
    /// Replanning bounds.
    pub monitor: MonitorConfig,
}

/// Why a planner settings file could not be loaded; both name the file, on one line (DESIGN.md
/// section 9: a bad input is one clear line on stderr).
#[derive(Debug, thiserror::Error)]
pub enum ConfigFileError {
    /// The file could not be read.
    #[error("planner config {}: {error}", path.display())]
    Read {
        /// The settings file.
        path: std::path::PathBuf,
        /// What reading it said. Not the error's `source`: the message already says it, and
        /// `{:#}` would say it twice.
        error: std::io::Error,
    },
    /// The file is not planner settings (bad TOML, an unknown key, a wrong type), as `FILE:LINE:
    /// message` like the hardware map's errors: the TOML parser's own text is a snippet of the
    /// file over several lines with a caret under the fault.
    #[error("{}:{line}: {message}", path.display())]
    Parse {
        /// The settings file.
        path: std::path::PathBuf,
        /// 1-based line of the error (0 when the parser gives no position).
        line: usize,
        /// The parser's message, on one line.
        message: String,
    },
}

impl PlannerConfig {
    /// The settings of a TOML file (`rodyman plan --config`, the planner process, the
    /// examples); keys left out keep their defaults, unknown keys are refused.
    pub fn load(path: &std::path::Path) -> Result<Self, ConfigFileError> {
        let text = std::fs::read_to_string(path).map_err(|error| ConfigFileError::Read {
            path: path.to_path_buf(),
            error,
        })?;
        let mut config: PlannerConfig =
            toml::from_str(&text).map_err(|e: toml::de::Error| ConfigFileError::Parse {
                path: path.to_path_buf(),
                line: e
                    .span()
                    .map(|s| text[..s.start.min(text.len())].matches('\n').count() + 1)
                    .unwrap_or(0),
                message: one_line(e.message()),
            })?;
        // The action kernel's gamma and range follow the grid when the file sets a grid but
        // not them: their defaults are the chapter's 45 degree and 2 mm steps, and on another
        // grid they would blend actions that are not neighbours, or none.
        let table: toml::Table = toml::from_str(&text).unwrap_or_default();
        let interp = table.get("interp").and_then(|v| v.as_table());
        let set = |key: &str| interp.is_some_and(|t| t.contains_key(key));
        if table.contains_key("grid") {
            let fit = InterpConfig::for_grid(&config.grid);
            if !set("gamma") {
                config.interp.gamma = fit.gamma;
            }
            if !set("h_a") {
                config.interp.h_a = fit.h_a;
            }
        }
        Ok(config)
    }

    /// Refuses values no part of the planner can use. The file only checks types, and a NaN or
    /// a negative weight, range or threshold otherwise surfaces far from its cause: a NaN kernel
    /// range reports every observation as outside the LUT, a NaN replanning bound never fires.
    pub fn validate(&self) -> Result<(), BadSetting> {
        self.cost.validate()?;
        self.interp.validate()?;
        self.search.validate()?;
        self.monitor.validate()?;
        // One sim_X of eq. 9.11: the monitor's bound max_sim_x is calibrated on the similarity
        // the interpolation uses, and a beta set in one table only would change its meaning.
        if self.monitor.beta != self.interp.beta {
            return Err(BadSetting {
                field: "monitor.beta",
                rule: format!(
                    "equal to interp.beta ({}), one sim_X of eq. 9.11",
                    self.interp.beta
                )
                .into(),
                value: self.monitor.beta,
            });
        }
        Ok(())
    }
}

/// A planner setting out of its range, named as in the settings file (`interp.gamma`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{field} must be {rule}, got {value}")]
pub struct BadSetting {
    /// Table and key, e.g. `interp.gamma`.
    pub field: &'static str,
    /// What it must be, e.g. `finite and > 0` (owned when it names a bound's value).
    pub rule: std::borrow::Cow<'static, str>,
    /// What it is.
    pub value: f64,
}

/// `s` with every run of whitespace, newlines included, made one space.
fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// Refuses `value` unless it is finite and > 0.
pub(crate) fn finite_positive(field: &'static str, value: f64) -> Result<(), BadSetting> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(BadSetting {
            field,
            rule: "finite and > 0".into(),
            value,
        })
    }
}

/// Refuses `value` unless it is finite and >= 0.
pub(crate) fn finite_non_negative(field: &'static str, value: f64) -> Result<(), BadSetting> {
    if value.is_finite() && value >= 0.0 {
        Ok(())
    } else {
        Err(BadSetting {
            field,
            rule: "finite and >= 0".into(),
            value,
        })
    }
}

/// Why a planner could not be set up.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The LUT was refused.
    #[error(transparent)]
    Lut(#[from] LutError),
    /// The target or its cost grid was refused.
    #[error(transparent)]
    Cost(#[from] cost::CostError),
    /// The target is infeasible.
    #[error(transparent)]
    Plan(#[from] PlanError),
    /// The robot's reach model cannot be built from the map.
    #[error(transparent)]
    Reach(#[from] hw_config::reach::ReachError),
    /// A planner setting out of range, by field. Not its `source`: the message says it, and
    /// `{:#}` (the planner process's error line) would say it twice.
    #[error("planner settings: {0}")]
    Setting(BadSetting),
}

impl From<BadSetting> for SetupError {
    fn from(b: BadSetting) -> Self {
        SetupError::Setting(b)
    }
}

/// A LUT, a target and the robot's bounds, ready to plan.
#[derive(Debug, Clone)]
pub struct Planner {
    /// T-bar over the LUT.
    pub predictor: Predictor,
    /// Cost against the target.
    pub cost: CostModel,
    /// Plate and reach bounds.
    pub bounds: Bounds,
    /// Settings.
    pub config: PlannerConfig,
    /// Volume of the dough, m^3.
    pub dough_volume: f64,
    /// The actions each decision scores: the LUT's grid.
    pub actions: ActionLattice,
    /// The finer lattice of the fallback search (`config.search.fine_*`), when it is finer.
    pub fine_actions: Option<ActionLattice>,
    /// The same LUT read as changes ([`InterpConfig::change`]) for the last fallback
    /// (`config.search.change_fallback`), when the main model does not already read it so.
    pub change_predictor: Option<Predictor>,
}

impl Planner {
    /// Checks the LUT against the map's radius count and the configured grid and the target
    /// against the plate and the dough volume.
    pub fn new(
        lut: Lut,
        target: &DoughShape,
        map: &HardwareMap,
        config: PlannerConfig,
    ) -> Result<Planner, SetupError> {
        // First: the target check below already uses cost.saturation.
        config.validate()?;
        lut.expect_grid(map.dough.n_radii, &config.grid)?;
        let mut bounds = Bounds::new(
            &map.plate,
            map.rolling_pin.grip_separation,
            map.pin_path.pass_margin,
        );
        bounds.check_target(target, map.dough.volume, config.cost.saturation)?;
        bounds.robot = Some(RobotReach::new(map, bounds.plate_half)?);
        if config.search.sheet_floor {
            // Both lengths were checked finite and >= 0 by `validate` above.
            bounds.min_pass_height =
                map.dough.volume / target.area() - config.search.sheet_floor_margin;
            bounds.min_finishing_height = config
                .search
                .sheet_floor_finish
                .then_some(config.search.sheet_floor_finish_min_height);
        }
        let cost = CostModel::new(&map.plate, target, config.cost.clone())?;
        let round = if config.search.round_frame {
            search::ROUND_ELONGATION
        } else {
            0.0
        };
        let actions = ActionLattice {
            round_elongation: round,
            ..ActionLattice::refine(&lut.header.grid, 1, 1)
        };
        let fine = ActionLattice {
            round_elongation: round,
            ..ActionLattice::refine(
                &lut.header.grid,
                config.search.fine_angle_subdivisions,
                config.search.fine_height_subdivisions,
            )
        };
        let change_predictor =
            (config.search.change_fallback && !config.interp.change).then(|| {
                Predictor::new(
                    lut.clone(),
                    InterpConfig {
                        change: true,
                        ..config.interp.clone()
                    },
                )
            });
        Ok(Planner {
            change_predictor,
            fine_actions: (fine != actions).then_some(fine),
            actions,
            predictor: Predictor::new(lut, config.interp.clone()),
            cost,
            bounds,
            config,
            dough_volume: map.dough.volume,
        })
    }

    /// The search problem.
    pub fn problem(&self) -> Problem<'_> {
        Problem {
            predictor: &self.predictor,
            cost: &self.cost,
            bounds: &self.bounds,
            actions: &self.actions,
        }
    }

    /// A plan from `start` with the greedy (`beam == false`) or the beam search over the grid
    /// actions. When that finds no action predicted to improve, two fallbacks are tried in turn
    /// and the first that finds an action is the plan (its `search` says which):
    /// - the same search over the finer lattice, when one is configured (`search.fine_*`);
    /// - the same search with the table read as changes (`search.change_fallback`).
    ///
    /// Otherwise the grid's empty plan is returned, with its reason and table.
    pub fn plan(&self, start: &DoughShape, beam: bool) -> Result<Plan, PlanError> {
        let run = |p: Problem<'_>| {
            if beam {
                p.beam(start, &self.config.search)
            } else {
                p.greedy(start, &self.config.search)
            }
        };
        let plan = run(self.problem())?;
        if !plan.steps.is_empty() || plan.reached {
            return Ok(plan);
        }
        let fallbacks = [
            self.fine_actions.as_ref().map(|fine| {
                let p = Problem {
                    actions: fine,
                    ..self.problem()
                };
                (p, "over the finer action lattice (the grid's found none)")
            }),
            self.change_predictor.as_ref().map(|change| {
                let p = Problem {
                    predictor: change,
                    ..self.problem()
                };
                (
                    p,
                    "on the table read as changes (eq. 9.13 as written found none)",
                )
            }),
        ];
        for (problem, how) in fallbacks.into_iter().flatten() {
            let mut p = run(problem)?;
            if !p.steps.is_empty() {
                p.search = format!("{} {how}", p.search);
                return Ok(p);
            }
        }
        Ok(plan)
    }
}

#[cfg(test)]
mod tests {
    use super::{ConfigFileError, InterpConfig, PlannerConfig};

    #[test]
    fn a_settings_file_is_loaded_over_the_defaults_and_a_bad_one_is_refused_by_name() {
        let d = tempfile::tempdir().unwrap();
        let file = |name: &str, text: &str| {
            let p = d.path().join(name);
            std::fs::write(&p, text).unwrap();
            p
        };
        let c = PlannerConfig::load(&file("ok.toml", "[search]\nbeam_width = 3\n")).unwrap();
        assert_eq!(c.search.beam_width, 3);
        assert_eq!(c.cost, PlannerConfig::default().cost);
        for (name, text, kind) in [
            ("typo.toml", "[search]\nbeam_widht = 3\n", "parse"),
            ("broken.toml", "[search\n", "parse"),
            ("gone.toml", "", "read"),
        ] {
            let p = d.path().join(name);
            if kind == "parse" {
                file(name, text);
            }
            let e = PlannerConfig::load(&p).unwrap_err();
            assert_eq!(
                matches!(e, ConfigFileError::Read { .. }),
                kind == "read",
                "{e}"
            );
            assert!(e.to_string().contains(name), "{e}");
        }
    }

    #[test]
    fn the_change_fallback_is_built_only_when_the_main_model_reads_the_table_otherwise() {
        use hw_config::dough::DoughShape;
        let ball = DoughShape::ball(300e-6, 36);
        let lut = crate::standin::lut(&ball, 20, &crate::lut::ActionGrid::default());
        let map = hw_config::map::HardwareMap::default_map();
        let target = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        let with = |f: &dyn Fn(&mut PlannerConfig)| {
            let mut c = PlannerConfig::default();
            f(&mut c);
            super::Planner::new(lut.clone(), &target, &map, c).unwrap()
        };
        let d = with(&|_| {});
        assert!(!d.predictor.config().change);
        assert!(d.change_predictor.as_ref().unwrap().config().change);
        assert!(with(&|c| c.search.change_fallback = false)
            .change_predictor
            .is_none());
        // Already the main model's reading: a fallback to it would repeat the same search.
        assert!(with(&|c| c.interp.change = true).change_predictor.is_none());
    }

    #[test]
    fn a_settings_file_may_name_one_search_field_and_a_typo_is_refused_by_name() {
        let c: PlannerConfig = toml::from_str("[search]\nfine_angle_subdivisions = 5\n").unwrap();
        assert_eq!(c.search.fine_angle_subdivisions, 5);
        let d = PlannerConfig::default();
        assert_eq!(
            (
                c.search.max_actions,
                c.search.beam_width,
                c.search.fine_height_subdivisions
            ),
            (
                d.search.max_actions,
                d.search.beam_width,
                d.search.fine_height_subdivisions
            )
        );
        let deep: PlannerConfig = toml::from_str("[search]\nexact_depth = 4\n").unwrap();
        let map = hw_config::map::HardwareMap::default_map();
        let ball = hw_config::dough::DoughShape::ball(300e-6, 36);
        let target = hw_config::dough::DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        let lut = crate::standin::lut(&ball, 20, &deep.grid);
        let e = super::Planner::new(lut, &target, &map, deep)
            .err()
            .unwrap()
            .to_string();
        assert!(
            e.ends_with("search.exact_depth must be an integer from 0 to 3, got 4"),
            "{e}"
        );
        let e = toml::from_str::<PlannerConfig>("[search]\nbeam_widht = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("beam_widht"), "{e}");
    }

    #[test]
    fn every_table_takes_one_field_and_keeps_the_others_and_refuses_a_typo() {
        let d = PlannerConfig::default();
        let c: PlannerConfig = toml::from_str(
            "[interp]\nchange = true\n[cost]\nkappa = 2.0\n[monitor]\nmax_center_drift = 0.02\n\
             [grid]\nheights_m = [0.008, 0.01]\n",
        )
        .unwrap();
        assert!(c.interp.change);
        assert_eq!((c.interp.beta, c.interp.h_y), (d.interp.beta, d.interp.h_y));
        assert_eq!(c.cost.kappa, 2.0);
        assert_eq!(c.cost.cell, d.cost.cell);
        assert_eq!(c.monitor.max_center_drift, 0.02);
        assert_eq!(c.monitor.max_sim_x, d.monitor.max_sim_x);
        assert_eq!(c.grid.heights_m, vec![0.008, 0.01]);
        assert_eq!(c.grid.angles_deg, d.grid.angles_deg);
        for (table, typo) in [
            ("interp", "chnage"),
            ("cost", "kapa"),
            ("monitor", "max_centre_drift"),
            ("grid", "height_m"),
        ] {
            let e = toml::from_str::<PlannerConfig>(&format!("[{table}]\n{typo} = 1\n"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(typo), "{e}");
        }
    }

    #[test]
    fn a_settings_file_with_another_grid_gets_the_action_kernel_of_that_grid_unless_it_sets_it() {
        let dir = tempfile::tempdir().unwrap();
        let file = |name: &str, text: &str| {
            let p = dir.path().join(name);
            std::fs::write(&p, text).unwrap();
            PlannerConfig::load(&p).unwrap()
        };
        let grid = "[grid]\nheights_m = [0.008, 0.011, 0.014]\nangles_deg = [0.0, 60.0, 120.0, 180.0, 240.0, 300.0]\n";
        let c = file("grid.toml", grid);
        let fit = crate::interp::InterpConfig::for_grid(&c.grid);
        assert_eq!((c.interp.gamma, c.interp.h_a), (fit.gamma, fit.h_a));
        assert_ne!(c.interp.gamma, InterpConfig::default().gamma);
        // What the file sets stays as set.
        let c = file("both.toml", &format!("{grid}[interp]\ngamma = 50.0\n"));
        assert_eq!((c.interp.gamma, c.interp.h_a), (50.0, fit.h_a));
        // Without a grid, the defaults.
        let c = file("none.toml", "[search]\nbeam_width = 4\n");
        assert_eq!(c.interp, InterpConfig::default());
    }

    #[test]
    fn a_weight_range_saturation_gain_or_bound_out_of_range_is_refused_by_name() {
        use hw_config::dough::DoughShape;
        let ball = DoughShape::ball(300e-6, 36);
        let map = hw_config::map::HardwareMap::default_map();
        let target = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        let lut = crate::standin::lut(&ball, 5, &crate::lut::ActionGrid::default());
        // Each of these is accepted by the file's types and would surface far from its cause.
        for (text, field, value) in [
            ("[interp]\nbeta = -10.0\n", "interp.beta", "-10"),
            ("[interp]\ngamma = nan\n", "interp.gamma", "NaN"),
            ("[interp]\nh_y = 0.0\n", "interp.h_y", "0"),
            ("[interp]\nh_a = inf\n", "interp.h_a", "inf"),
            ("[cost]\nsaturation = nan\n", "cost.saturation", "NaN"),
            ("[cost]\nsaturation = -0.1\n", "cost.saturation", "-0.1"),
            ("[cost]\nsaturation = 1.0\n", "cost.saturation", "1"),
            ("[search]\nmin_gain = nan\n", "search.min_gain", "NaN"),
            ("[search]\nmin_gain = -0.01\n", "search.min_gain", "-0.01"),
            ("[monitor]\nmax_sim_x = nan\n", "monitor.max_sim_x", "NaN"),
            ("[monitor]\nbeta = 20.0\n", "monitor.beta", "20"),
            ("[interp]\nbeta = 1.0\n", "interp.beta", "1"),
            (
                "[monitor]\nmax_center_drift = -0.01\n",
                "monitor.max_center_drift",
                "-0.01",
            ),
            (
                "[monitor]\nmax_angle_drift = inf\n",
                "monitor.max_angle_drift",
                "inf",
            ),
            (
                "[monitor]\nmin_elongation = nan\n",
                "monitor.min_elongation",
                "NaN",
            ),
            ("[monitor]\nbeta = 0.0\n", "monitor.beta", "0"),
            // 15 meant as degrees: an axis drift (at most pi/2) never exceeds it.
            (
                "[monitor]\nmax_angle_drift = 15.0\n",
                "monitor.max_angle_drift",
                "15",
            ),
            (
                "[monitor]\nmax_angle_drift = 1.5707963267948966\n",
                "monitor.max_angle_drift",
                "1.5707963267948966",
            ),
            // Taken as 1 while the plan said "beam", and too wide to reserve.
            ("[search]\nbeam_width = 0\n", "search.beam_width", "0"),
            ("[search]\nbeam_width = 57\n", "search.beam_width", "57"),
            (
                "[search]\nbeam_width = 1000000000000\n",
                "search.beam_width",
                "1000000000000",
            ),
            // The 12.5 GB lattice, refused by its first key.
            (
                "[search]\nfine_angle_subdivisions = 100000\nfine_height_subdivisions = 100000\n",
                "search.fine_angle_subdivisions",
                "100000",
            ),
            (
                "[search]\nfine_height_subdivisions = 9\n",
                "search.fine_height_subdivisions",
                "9",
            ),
            (
                "[search]\nfine_angle_subdivisions = 0\n",
                "search.fine_angle_subdivisions",
                "0",
            ),
            (
                "[search]\nfine_height_subdivisions = 0\n",
                "search.fine_height_subdivisions",
                "0",
            ),
            // A floor above the target's sheet, over the grid's top height: no action left.
            (
                "[search]\nsheet_floor_margin = -1.0\n",
                "search.sheet_floor_margin",
                "-1",
            ),
            (
                "[search]\nsheet_floor_finish_min_height = -0.001\n",
                "search.sheet_floor_finish_min_height",
                "-0.001",
            ),
        ] {
            let cfg: PlannerConfig = toml::from_str(text).unwrap();
            let e = super::Planner::new(lut.clone(), &target, &map, cfg).unwrap_err();
            assert!(
                matches!(&e, super::SetupError::Setting(b) if b.field == field),
                "{text}: {e}"
            );
            let e = e.to_string();
            assert!(e.contains(&format!("{field} must be ")), "{text}: {e}");
            assert!(e.ends_with(&format!("got {value}")), "{text}: {e}");
        }
        // The defaults pass, and so do the edges that mean something: no saturation, no kappa,
        // no least gain, the axis compared on every shape and on almost any drift, the
        // narrowest and widest beam, the deepest exhaustive prefix, the finest lattice, a
        // floor at the target's sheet and finishing passes at any height.
        let edges = [
            "[cost]\nsaturation = 0.0\nkappa = 0.0\n[search]\nmin_gain = 0.0\n\
             [monitor]\nmin_elongation = 0.0\nmax_angle_drift = 1.5707\n",
            "[search]\nbeam_width = 1\nexact_depth = 3\nsheet_floor_margin = 0.0\n\
             sheet_floor_finish_min_height = 0.0\n",
            "[search]\nbeam_width = 56\nfine_angle_subdivisions = 8\n\
             fine_height_subdivisions = 8\n",
        ];
        assert!(PlannerConfig::default().validate().is_ok());
        for text in edges {
            let cfg: PlannerConfig = toml::from_str(text).unwrap();
            let p = super::Planner::new(lut.clone(), &target, &map, cfg);
            assert!(p.is_ok(), "{text}: {:?}", p.err());
        }
    }

    #[test]
    fn the_finest_lattice_allowed_scores_as_many_actions_as_the_exhaustive_searchs_second_depth() {
        // What MAX_FINE_SUBDIVISIONS is chosen by: 8 x 8 on the chapter's 7 x 8 grid.
        use hw_config::dough::DoughShape;
        let ball = DoughShape::ball(300e-6, 36);
        let map = hw_config::map::HardwareMap::default_map();
        let target = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        let lut = crate::standin::lut(&ball, 5, &crate::lut::ActionGrid::default());
        let mut cfg = PlannerConfig::default();
        cfg.search.fine_angle_subdivisions = crate::search::MAX_FINE_SUBDIVISIONS;
        cfg.search.fine_height_subdivisions = crate::search::MAX_FINE_SUBDIVISIONS;
        let p = super::Planner::new(lut, &target, &map, cfg).unwrap();
        let fine = p.fine_actions.unwrap();
        assert_eq!((fine.angles_deg.len(), fine.heights_m.len()), (64, 49));
        assert_eq!(fine.angles_deg.len() * fine.heights_m.len(), 56 * 56);
        assert!((fine.angles_deg[1] - 5.625).abs() < 1e-9);
        assert!((fine.heights_m[1] - fine.heights_m[0] - 0.00025).abs() < 1e-12);
    }

    #[test]
    fn a_malformed_settings_file_is_refused_on_one_line_with_its_file_and_line() {
        let d = tempfile::tempdir().unwrap();
        for (name, text, line, says) in [
            ("broken.toml", "# planner\n[search\n", 2, "unclosed table"),
            (
                "typo.toml",
                "[search]\nbeam_width = 3\nbeam_widht = 3\n",
                3,
                "beam_widht",
            ),
            (
                "type.toml",
                "[monitor]\nbeta = 10.0\n\n[search]\nmax_actions = \"twelve\"\n",
                5,
                "invalid type",
            ),
        ] {
            let p = d.path().join(name);
            std::fs::write(&p, text).unwrap();
            let e = PlannerConfig::load(&p).unwrap_err();
            assert!(
                matches!(&e, ConfigFileError::Parse { line: l, .. } if *l == line),
                "{name}: {e:?}"
            );
            // As the process and `rodyman plan` print it: the error and its causes.
            let shown = format!("{:#}", anyhow::Error::new(e));
            assert!(
                shown.starts_with(&format!("{}:{line}: ", p.display())),
                "{name}: {shown}"
            );
            assert!(shown.contains(says), "{name}: {shown}");
            assert!(
                !shown.contains('\n') && !shown.contains('^'),
                "{name}: {shown}"
            );
        }
        // An unreadable file says why once, on one line.
        let gone = d.path().join("gone.toml");
        let shown = format!(
            "{:#}",
            anyhow::Error::new(PlannerConfig::load(&gone).unwrap_err())
        );
        assert!(shown.starts_with("planner config "), "{shown}");
        assert_eq!(shown.matches("No such file").count(), 1, "{shown}");
    }

    #[test]
    fn a_sheet_floor_margin_that_is_not_a_number_is_refused_by_name() {
        use hw_config::dough::DoughShape;
        let ball = DoughShape::ball(300e-6, 36);
        let map = hw_config::map::HardwareMap::default_map();
        let target = DoughShape::disk([0.0, 0.0], 0.08, 36, 0.01);
        let lut = crate::standin::lut(&ball, 5, &crate::lut::ActionGrid::default());
        let mut cfg: PlannerConfig =
            toml::from_str("[search]\nsheet_floor_margin = nan\n").unwrap();
        let e = super::Planner::new(lut.clone(), &target, &map, cfg.clone())
            .unwrap_err()
            .to_string();
        assert!(e.contains("search.sheet_floor_margin"), "{e}");
        assert!(e.contains("NaN"), "{e}");
        // The finishing passes' lowest height likewise.
        let inf: PlannerConfig =
            toml::from_str("[search]\nsheet_floor_finish_min_height = inf\n").unwrap();
        let e = super::Planner::new(lut.clone(), &target, &map, inf)
            .unwrap_err()
            .to_string();
        assert!(e.contains("search.sheet_floor_finish_min_height"), "{e}");
        assert!(e.contains("inf"), "{e}");
        // With the floor off neither length is used, and neither is checked.
        cfg.search.sheet_floor = false;
        assert!(super::Planner::new(lut.clone(), &target, &map, cfg.clone()).is_ok());
        cfg.search.sheet_floor_margin = -1.0;
        cfg.search.sheet_floor_finish_min_height = -1.0;
        assert!(super::Planner::new(lut.clone(), &target, &map, cfg.clone()).is_ok());
        cfg.search.sheet_floor = true;
        let e = super::Planner::new(lut, &target, &map, cfg).unwrap_err();
        assert!(
            matches!(&e, super::SetupError::Setting(b) if b.field == "search.sheet_floor_margin"),
            "{e}"
        );
    }
}
