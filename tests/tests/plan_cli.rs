//! `rodyman plan` and `rodyman stretch` end to end on files: plans from the default ball to disks
//! and ellipses the dough can cover, greedy against beam, and the refusal of bad input (infeasible
//! target, unknown target syntax, LUT/grid mismatch, a state with the wrong number of radii, a
//! corrupted LUT) with a clear error each.
//!
//! The LUT here is built with `planner::standin`, the analytic TEST FIXTURE (not the SPH model):
//! these tests check the planner's machinery, not the dough physics.

use std::path::{Path, PathBuf};

use hw_config::dough::DoughShape;
use planner::lut::{ActionGrid, Lut};

fn fixture_lut(dir: &Path) -> PathBuf {
    let ball = DoughShape::ball(300e-6, 36);
    let lut = planner::standin::lut(&ball, 400, &ActionGrid::default());
    let p = dir.join("standin.lut");
    lut.write(&p).unwrap();
    p
}

fn plan(args: &[&str]) -> anyhow::Result<serde_json::Value> {
    let a: Vec<String> = args.iter().map(|s| s.to_string()).collect();
    tools::cmd::plan::plan_json(&a)
}

fn error_of(args: &[&str]) -> String {
    let e = plan(args).expect_err("the command should refuse this input");
    format!("{e:#}")
}

#[test]
fn plans_from_the_ball_reach_coverable_disks_and_ellipses_within_twelve_actions() {
    let dir = tempfile::tempdir().unwrap();
    let lut = fixture_lut(dir.path());
    let lut = lut.to_str().unwrap();
    // Targets on which greedy reached too, so that the beam's length could be compared.
    let mut compared = 0;
    let targets = [
        "circle:0.16",
        "circle:0.18",
        "ellipse:0.22x0.14@30",
        "ellipse:0.25x0.12@0",
        "ellipse:0.20x0.15@-60",
    ];
    for t in targets {
        let g = plan(&["--lut", lut, "--target", t, "--search", "greedy"]).unwrap();
        let b = plan(&["--lut", lut, "--target", t, "--search", "beam"]).unwrap();
        for (name, p) in [("greedy", &g), ("beam", &b)] {
            let actions = p["actions"].as_array().unwrap();
            assert!(actions.len() <= 12, "{name} {t}");
            for a in actions {
                let h = a["height"].as_f64().unwrap();
                assert!((0.008 - 1e-9..=0.020 + 1e-9).contains(&h));
                assert!(a["angle"].as_f64().unwrap().abs() <= 180.0 + 1e-9);
            }
        }
        // The beam search reaches every one of these targets; greedy may stall (no single action
        // improves the cost) where a look-ahead finds a way.
        let actions = b["actions"].as_array().unwrap();
        assert!(
            b["reached"].as_bool().unwrap(),
            "beam {t}: {}",
            b["stop_reason"]
        );
        let last = actions.last().unwrap();
        assert!(last["predicted_cost_raw"].as_f64().unwrap() <= 0.1);
        assert_eq!(last["predicted_cost"].as_f64().unwrap(), 0.0);
        // The beam is never longer than greedy (docs/DEVIATIONS.md item 15): where greedy
        // reaches the target too, in at most as many actions. Not "shorter on most": on most
        // targets greedy's plan is already as short as plans get. Where greedy stalls, the beam
        // has reached the target (above), whatever its length.
        let nb = actions.len();
        let ng = g["actions"].as_array().unwrap().len();
        if g["reached"].as_bool().unwrap() {
            assert!(nb <= ng, "{t}: beam {nb} > greedy {ng}");
            compared += 1;
        }
    }
    // Not vacuous: greedy reaches 4 of these 5 on the fixture (it stalls on the last ellipse).
    assert!(
        compared >= 1,
        "greedy reached none of the targets: no length was compared"
    );
}

#[test]
fn a_target_larger_than_the_dough_can_cover_is_refused_as_infeasible() {
    let dir = tempfile::tempdir().unwrap();
    let lut = fixture_lut(dir.path());
    let e = error_of(&["--lut", lut.to_str().unwrap(), "--target", "circle:0.26"]);
    assert!(e.contains("infeasible target") && e.contains("cm^2"), "{e}");
    let e = error_of(&[
        "--lut",
        lut.to_str().unwrap(),
        "--target",
        "ellipse:0.39x0.1@0",
    ]);
    assert!(e.contains("does not fit on the"), "{e}");
}

#[test]
fn an_unknown_target_syntax_is_refused_with_the_accepted_forms() {
    let dir = tempfile::tempdir().unwrap();
    let lut = fixture_lut(dir.path());
    let e = error_of(&["--lut", lut.to_str().unwrap(), "--target", "square:0.2"]);
    assert!(
        e.contains("unknown state `square:0.2`") && e.contains("ellipse:LxW@DEG"),
        "{e}"
    );
    let e = error_of(&["--lut", lut.to_str().unwrap(), "--target", "ellipse:0.2x@5"]);
    assert!(e.contains("bad ellipse"), "{e}");
    // L is the long axis at DEG: shorter than W, the long axis would lie 90 degrees off.
    let e = error_of(&[
        "--lut",
        lut.to_str().unwrap(),
        "--target",
        "ellipse:0.14x0.2@0",
    ]);
    assert!(
        e.contains("bad ellipse `ellipse:0.14x0.2@0`") && e.contains("shorter than the width"),
        "{e}"
    );
    let e = error_of(&[
        "--lut",
        lut.to_str().unwrap(),
        "--target",
        "circle:0.16",
        "--search",
        "astar",
    ]);
    assert!(e.contains("unknown search `astar`"), "{e}");
}

#[test]
fn a_bad_settings_file_is_refused_in_one_line_by_its_file_and_line_or_by_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let lut = fixture_lut(dir.path());
    let with = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        let e = error_of(&[
            "--lut",
            lut.to_str().unwrap(),
            "--target",
            "circle:0.16",
            "--config",
            p.to_str().unwrap(),
        ]);
        assert!(!e.contains('\n'), "{name}: {e}");
        (p, e)
    };
    // Not TOML: where, not the parser's snippet with a caret.
    let (p, e) = with("bad.toml", "[search]\nbeam_width = 3\n[monitor\n");
    assert!(e.starts_with(&format!("{}:3: ", p.display())), "{e}");
    assert!(!e.contains('^'), "{e}");
    // TOML, but a value the planner cannot use: by its key.
    for (text, says) in [
        (
            "[search]\nbeam_width = 0\n",
            "search.beam_width must be an integer from 1 to 56, got 0",
        ),
        (
            "[search]\nfine_angle_subdivisions = 100000\nfine_height_subdivisions = 100000\n",
            "search.fine_angle_subdivisions must be an integer from 1 to 8, got 100000",
        ),
        (
            "[search]\nsheet_floor_margin = -1.0\n",
            "search.sheet_floor_margin must be finite and >= 0, got -1",
        ),
    ] {
        let (_, e) = with("range.toml", text);
        assert!(e.ends_with(&format!("planner settings: {says}")), "{e}");
    }
}

#[test]
fn a_lut_of_another_grid_is_refused_with_the_mismatch_named() {
    let dir = tempfile::tempdir().unwrap();
    let ball = DoughShape::ball(300e-6, 36);
    let grid = ActionGrid {
        heights_m: vec![0.008, 0.012],
        angles_deg: vec![0.0, 90.0, 180.0, 270.0],
    };
    let p = dir.path().join("coarse.lut");
    planner::standin::lut(&ball, 10, &grid).write(&p).unwrap();
    let e = error_of(&["--lut", p.to_str().unwrap(), "--target", "circle:0.16"]);
    assert!(e.contains("LUT grid mismatch: heights"), "{e}");
    let ball24 = DoughShape::ball(300e-6, 24);
    planner::standin::lut(&ball24, 10, &ActionGrid::default())
        .write(&p)
        .unwrap();
    let e = error_of(&["--lut", p.to_str().unwrap(), "--target", "circle:0.16"]);
    assert!(e.contains("radii per state is 24, expected 36"), "{e}");
}

#[test]
fn a_start_state_with_the_wrong_number_of_radii_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let lut = fixture_lut(dir.path());
    let s = dir.path().join("start.json");
    let state = DoughShape::disk([0.0, 0.0], 0.05, 24, 0.03);
    std::fs::write(&s, serde_json::to_string(&state).unwrap()).unwrap();
    let e = error_of(&[
        "--lut",
        lut.to_str().unwrap(),
        "--start",
        s.to_str().unwrap(),
        "--target",
        "circle:0.16",
    ]);
    assert!(e.contains("has 24 radii, the LUT has 36"), "{e}");
}

#[test]
fn a_corrupted_or_missing_lut_is_refused_as_such() {
    let dir = tempfile::tempdir().unwrap();
    let lut = fixture_lut(dir.path());
    let mut bytes = std::fs::read(&lut).unwrap();
    let i = bytes.len() / 2;
    bytes[i] ^= 1;
    std::fs::write(&lut, &bytes).unwrap();
    let e = error_of(&["--lut", lut.to_str().unwrap(), "--target", "circle:0.16"]);
    assert!(e.contains("corrupted"), "{e}");
    let e = error_of(&["--lut", "/nonexistent.lut", "--target", "circle:0.16"]);
    assert!(e.contains("/nonexistent.lut"), "{e}");
    assert!(Lut::read("/nonexistent.lut").is_err());
}

/// `rodyman stretch --lut LUT --target circle:0.16 --out OUT EXTRA...`, its error as text.
fn stretch(lut: &Path, out: &Path, extra: &[&str]) -> Result<(), String> {
    let mut a: Vec<String> = ["--lut", lut.to_str().unwrap(), "--target", "circle:0.16"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    a.extend(["--out".to_string(), out.to_str().unwrap().to_string()]);
    a.extend(extra.iter().map(|s| s.to_string()));
    tools::cmd::stretch::run(&a)
        .map(|_| ())
        .map_err(|e| format!("{e:#}"))
}

#[test]
fn stretch_refuses_an_unknown_plant_and_a_lut_without_a_simulator_scenario() {
    let dir = tempfile::tempdir().unwrap();
    let lut = fixture_lut(dir.path());
    let out = dir.path().join("out");
    let run = |extra: &[&str]| stretch(&lut, &out, extra).map(|_| ());
    let e = run(&["--plant", "fem"]).unwrap_err();
    assert!(e.contains("unknown plant `fem`"), "{e}");
    // The stand-in LUT carries no dough_sim scenario: the plant cannot guess one.
    let e = run(&[]).unwrap_err();
    assert!(e.contains("--plant-scenario"), "{e}");
}

#[test]
fn stretch_runs_its_plant_finer_than_the_table_unless_told_and_refuses_a_bad_radius() {
    let lut = concat!(env!("CARGO_MANIFEST_DIR"), "/../planner/data/default.lut");
    let table = Lut::read(lut).unwrap();
    let scn =
        dough_sim::scenario::Scenario::from_toml_str(&table.header.sim_params, "LUT").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let run = |extra: &[&str]| {
        let out = dir.path().join("out");
        let mut a = vec!["--max-actions", "0"];
        a.extend_from_slice(extra);
        stretch(Path::new(lut), &out, &a)?;
        let summary: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap())
                .unwrap();
        Ok::<f64, String>(summary["plant_particle_radius"].as_f64().unwrap())
    };
    // No action taken: only the set-up and the summary, with the plant's resolution in it.
    let r = run(&[]).unwrap();
    assert!(
        (r - scn.solver.particle_radius * 5.0 / 6.0).abs() < 1e-12,
        "plant {r}, table {}",
        scn.solver.particle_radius
    );
    assert!(r < scn.solver.particle_radius);
    assert_eq!(run(&["--plant-particle-radius", "0.004"]).unwrap(), 0.004);
    let e = run(&["--plant-particle-radius=-0.001"]).unwrap_err();
    assert!(e.contains("`particle_radius` = -0.001"), "{e}");
    // Said once: the scenario error carries the solver's message, not also as its source.
    assert_eq!(e.matches("out of range").count(), 1, "{e}");
}

#[test]
fn a_pass_the_plant_refuses_as_diverged_stops_the_run_with_its_record_written() {
    // The shipped LUT's scenario with the pin at 1 mm/s: the divergence limit (10 x the pin
    // speed) is then 1 cm/s, which the ball falling onto the plate exceeds in its first step, so
    // the plant refuses the first pass whatever it is (dough_sim's transition tests).
    let lut = concat!(env!("CARGO_MANIFEST_DIR"), "/../planner/data/default.lut");
    let table = Lut::read(lut).unwrap();
    let mut scn =
        dough_sim::scenario::Scenario::from_toml_str(&table.header.sim_params, "LUT").unwrap();
    scn.pin.speed = 1e-3;
    let dir = tempfile::tempdir().unwrap();
    let plant = dir.path().join("slow_pin.toml");
    std::fs::write(&plant, scn.to_toml()).unwrap();
    let out = dir.path().join("out");
    let e = stretch(
        Path::new(lut),
        &out,
        &[
            "--plant-scenario",
            plant.to_str().unwrap(),
            "--plant-particle-radius",
            "0.004",
        ],
    )
    .unwrap_err();
    assert!(
        e.starts_with("the SPH plant failed on action 1 (height"),
        "{e}"
    );
    assert!(e.contains("the 0 actions before it are recorded in"), "{e}");
    assert!(e.contains("summary.json: the pass diverged"), "{e}");
    // The run's record up to the failure is there: the summary says why it stopped, and the
    // start figure and the pin routine of the refused action were drawn.
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    let reason = summary["stop_reason"].as_str().unwrap();
    assert!(
        reason.starts_with("the SPH plant failed on action 1: the pass diverged"),
        "{reason}"
    );
    assert_eq!(summary["actions"].as_array().unwrap().len(), 0);
    assert_eq!(summary["reached"], false);
    assert!(out.join("shape_00.png").exists());
    assert!(out.join("pin_01.png").exists());
}

#[test]
fn a_batch_of_stretch_runs_keeps_the_targets_order_and_reports_a_failed_run_as_a_row() {
    let lut = concat!(env!("CARGO_MANIFEST_DIR"), "/../planner/data/default.lut");
    let dir = tempfile::tempdir().unwrap();
    let targets: Vec<String> = ["circle:0.16", "square:0.1", "ellipse:0.20x0.14@45"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    // A summary left in the bad target's directory by an earlier run must not be taken for its.
    let stale = dir.path().join("square_0.1");
    std::fs::create_dir_all(&stale).unwrap();
    std::fs::write(
        stale.join("summary.json"),
        r#"{"final_cost": 0.05, "reached": true, "actions": [], "stop_reason": "old"}"#,
    )
    .unwrap();
    let common: Vec<String> = [
        "--lut",
        lut,
        "--max-actions",
        "1",
        "--plant-particle-radius",
        "0.004",
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let seen = std::sync::Mutex::new(Vec::new());
    let rows = tools::cmd::stretch::run_batch(&targets, &common, dir.path(), 2, &|r, k, n| {
        seen.lock().unwrap().push((r.target.clone(), k, n));
    });
    let names: Vec<&str> = rows.iter().map(|r| r.target.as_str()).collect();
    assert_eq!(names, ["circle:0.16", "square:0.1", "ellipse:0.20x0.14@45"]);
    let mut progress: Vec<usize> = seen.lock().unwrap().iter().map(|s| s.1).collect();
    progress.sort();
    assert_eq!(progress, [1, 2, 3]);
    for r in [&rows[0], &rows[2]] {
        // One pass each, and the row is what that run's summary says.
        assert_eq!(r.error, None, "{r:?}");
        assert_eq!(r.actions, 1, "{r:?}");
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(r.out.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(r.final_cost, s["final_cost"].as_f64());
        assert_eq!(r.reached, s["reached"].as_bool().unwrap());
        assert_eq!(r.stop_reason, s["stop_reason"].as_str().unwrap());
    }
    let bad = &rows[1];
    let e = bad.error.as_deref().unwrap();
    assert!(e.contains("square:0.1"), "{e}");
    assert_eq!((bad.final_cost, bad.reached), (None, false));
    assert_eq!(bad.stop_reason, "no summary written");
    // The end shapes: one action each, over the target the run parsed.
    assert!(rows[0].final_state.is_some() && rows[0].target_state.is_some());
    assert_eq!(bad.final_state, None);
    let png = dir.path().join("batch.png");
    tools::cmd::stretch::batch_figure(&png, &rows).unwrap();
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");
    // Three panels in one row of 240 x 200 pixels (IHDR width and height).
    assert_eq!(u32::from_be_bytes(bytes[16..20].try_into().unwrap()), 720);
    assert_eq!(u32::from_be_bytes(bytes[20..24].try_into().unwrap()), 200);
    let md = tools::cmd::stretch::batch_markdown(&rows);
    assert!(md.contains("| square:0.1 | - | - | 0 | **no** |"), "{md}");
    let reached = rows.iter().filter(|r| r.reached).count();
    assert!(
        md.ends_with(&format!("reached {reached} of 3 (1 runs failed)\n")),
        "{md}"
    );
}

#[test]
fn stretch_stops_when_a_pass_raised_the_cost_and_missed_by_what_the_next_one_promises() {
    // The SPH plant against the shipped LUT on ellipse:0.18x0.12 at 90 degrees (a 17.7 mm sheet)
    // with no finishing pass below the sheet floor, as the planner was before they were allowed:
    // its fourth pass raises the cost, 0.108 -> 0.112 (2026-12-22, the 13-state table; with the
    // 10-state table the same happened at 0 degrees, and without the stop rule the planner went
    // on to 0.151 after 7 passes). The rule's arithmetic is tested in planner::monitor; this
    // checks that `stretch` applies it to what it observed.
    let s = stretch_shipped_lut(
        "ellipse:0.18x0.12@90",
        Some("[search]\nsheet_floor_finish = false\n"),
    );
    let reason = s["stop_reason"].as_str().unwrap();
    assert!(reason.contains("did not lower the cost"), "{reason}");
    assert_eq!(s["reached"], false);
    let actions = s["actions"].as_array().unwrap();
    let cost = |k: usize| actions[k]["cost"].as_f64().unwrap();
    let n = actions.len();
    assert!((2..12).contains(&n), "{n} actions");
    // Each action says why it was taken: the first plan's, then the decision on the observation
    // before it (a Continue only where the monitor's own record says so).
    assert_eq!(actions[0]["why"], planner::monitor::FIRST_PLAN);
    for a in &actions[1..] {
        let why = a["why"].as_str().unwrap();
        if why.starts_with("Continue: ") {
            assert_eq!(a["monitor"]["verdict"], "Continue", "{why}");
        } else {
            assert!(why.starts_with("Replan: "), "{why}");
        }
    }
    // The last pass did raise the observed cost, as the reason says, and the run ends on it.
    assert!(
        cost(n - 1) > cost(n - 2),
        "{} -> {}",
        cost(n - 2),
        cost(n - 1)
    );
    assert_eq!(s["final_cost"].as_f64().unwrap(), cost(n - 1));
    assert!(
        reason.contains(&format!("-> {:.3}", cost(n - 1))),
        "{reason}"
    );
    // Before it, no pass both failed to lower the cost and missed by the next one's promise.
    for k in 1..n - 1 {
        let last = planner::monitor::ActionOutcome {
            before: cost(k - 1),
            predicted: actions[k]["predicted_cost"].as_f64().unwrap(),
            observed: cost(k),
        };
        let next = actions[k + 1]["predicted_cost"].as_f64().unwrap();
        assert_eq!(
            planner::monitor::overworked(&last, next),
            None,
            "after {}",
            k + 1
        );
    }
}

#[test]
fn stretch_reaches_the_thick_ellipse_with_a_finishing_pass_below_the_sheet_floor() {
    // With the defaults the same target is reached: the last pass is below the target's sheet
    // floor (17.7 mm sheet, 15.7 mm floor) and not below the finishing passes' 12 mm, and the
    // model had predicted it to reach the target. Every pass before it keeps to the floor.
    let s = stretch_shipped_lut("ellipse:0.18x0.12@0", None);
    assert_eq!(s["reached"], true, "{}", s["stop_reason"]);
    let final_cost = s["final_cost"].as_f64().unwrap();
    assert!(final_cost <= 0.1, "{final_cost}");
    let map = hw_config::map::HardwareMap::default_map();
    let target =
        planner::target::parse_state("ellipse:0.18x0.12@0", 36, map.dough.volume, 0.01).unwrap();
    let floor = map.dough.volume / target.area() - 0.002;
    let actions = s["actions"].as_array().unwrap();
    let (last, before) = actions.split_last().unwrap();
    let h = last["height"].as_f64().unwrap();
    assert!(
        (0.012..floor).contains(&h),
        "last pass {h} m, floor {floor} m"
    );
    assert!(last["predicted_cost"].as_f64().unwrap() <= 0.1);
    for a in before {
        assert!(a["height"].as_f64().unwrap() >= floor, "{a}");
    }
}

#[test]
fn stretch_plans_on_the_table_read_as_changes_when_eq_9_13_finds_no_action() {
    // ellipse:0.20x0.14@135 with the shipped LUT and the 2.5 mm plant (2026-12-23): two passes
    // leave a 13.6 mm sheet at 0.103, and eq. 9.13's mix of the neighbours' results predicts
    // every pass the floor allows to end at 0.23-0.30. Without the fallback the run ends there,
    // with that decision's table written; with it (the default) the table read as changes
    // predicts a 12 mm pass along the target's axis to 0.078, and the plant reaches the target.
    let off = stretch_shipped_lut_in(
        "ellipse:0.20x0.14@135",
        Some("[search]\nchange_fallback = false\n"),
    );
    let (s, out) = (&off.0, off.1.path().join("out"));
    assert_eq!(s["reached"], false);
    let reason = s["stop_reason"].as_str().unwrap();
    assert!(
        reason.starts_with("no action to take: no action improves"),
        "{reason}"
    );
    let n = s["actions"].as_array().unwrap().len();
    let t = &s["final_score_table"];
    assert_eq!(t["cost_before"].as_f64(), s["final_cost"].as_f64());
    let scored: Vec<f64> = t["cost"]
        .as_array()
        .unwrap()
        .iter()
        .flat_map(|row| row.as_array().unwrap().iter().filter_map(|c| c.as_f64()))
        .collect();
    assert!(!scored.is_empty());
    let before = t["cost_before"].as_f64().unwrap();
    assert!(
        scored.iter().all(|c| *c > before - 1e-3),
        "{scored:?} from {before}"
    );
    assert!(out.join(format!("scores_{:02}.png", n + 1)).is_file());

    let (s, _dir) = stretch_shipped_lut_in("ellipse:0.20x0.14@135", None);
    assert_eq!(s["reached"], true, "{}", s["stop_reason"]);
    let actions = s["actions"].as_array().unwrap();
    // The runs agree up to the stop, and the pass after it was planned by the fallback.
    assert_eq!(actions.len(), n + 1);
    let last = &actions[n];
    let search = last["search"].as_str().unwrap();
    assert!(search.contains("read as changes"), "{search}");
    assert!(last["predicted_cost"].as_f64().unwrap() <= 0.1);
    assert!(s["final_cost"].as_f64().unwrap() <= 0.1);
    assert!(s["final_score_table"].is_null());
}

#[test]
fn plan_verbose_prints_the_decision_that_ended_a_plan_short_of_the_target() {
    let dir = tempfile::tempdir().unwrap();
    let lut = fixture_lut(dir.path());
    let cfg = dir.path().join("strict.toml");
    // No pass gains a whole cost unit, under either reading of the table.
    std::fs::write(&cfg, "[search]\nmin_gain = 1.0\n").unwrap();
    let args = |verbose: bool| {
        let mut a = vec![
            "--lut",
            lut.to_str().unwrap(),
            "--target",
            "circle:0.16",
            "--search",
            "greedy",
            "--config",
            cfg.to_str().unwrap(),
        ];
        if verbose {
            a.push("--verbose");
        }
        plan(&a).unwrap()
    };
    let v = args(true);
    assert_eq!(v["actions"].as_array().unwrap().len(), 0);
    let t = &v["final_score_table"];
    assert_eq!(t["cost_before"], v["start_cost"]);
    assert_eq!(t["cost"].as_array().unwrap().len(), 7);
    assert!(args(false).get("final_score_table").is_none());
}

/// `rodyman stretch` on the shipped LUT to `target`, with planner settings `config` (TOML) if
/// given; its summary.json.
fn stretch_shipped_lut(target: &str, config: Option<&str>) -> serde_json::Value {
    stretch_shipped_lut_in(target, config).0
}

/// [`stretch_shipped_lut`], with the directory its figures are in (`DIR/out`).
fn stretch_shipped_lut_in(
    target: &str,
    config: Option<&str>,
) -> (serde_json::Value, tempfile::TempDir) {
    let lut = concat!(env!("CARGO_MANIFEST_DIR"), "/../planner/data/default.lut");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("out");
    let mut a: Vec<String> = ["--lut", lut, "--target", target, "--out"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    a.push(out.to_str().unwrap().into());
    if let Some(toml) = config {
        let path = dir.path().join("planner.toml");
        std::fs::write(&path, toml).unwrap();
        a.extend(["--config".to_string(), path.to_str().unwrap().into()]);
    }
    tools::cmd::stretch::run(&a).unwrap();
    let s =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    (s, dir)
}

#[test]
fn bench_planner_times_the_settings_it_is_given_and_refuses_a_bad_settings_file() {
    let dir = tempfile::tempdir().unwrap();
    let bench = |extra: &[&str]| {
        let mut a: Vec<String> = [
            "--json",
            "--target",
            "circle:0.16",
            "--decisions",
            "3",
            "--plans",
            "2",
            "--costs",
            "10",
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        a.extend(extra.iter().map(|s| s.to_string()));
        tools::bench::planner::report(&a).map(|r| r.json)
    };
    let file = |name: &str, text: &str| {
        let p = dir.path().join(name);
        std::fs::write(&p, text).unwrap();
        p.to_str().unwrap().to_string()
    };
    // The shipped table to circle:0.16: the beam plans 3 actions, with an exhaustive prefix
    // of two the shortest plan there is, 2 (docs/DEVIATIONS.md item 15).
    let plain = bench(&[]).unwrap();
    assert_eq!(plain["search"], "beam");
    assert_eq!(plain["config"], serde_json::Value::Null);
    assert_eq!(plain["beam_plan"]["actions"], 3);
    let exact = file("exact.toml", "[search]\nexact_depth = 2\n");
    let j = bench(&["--config", &exact]).unwrap();
    assert_eq!(j["search"], "beam (exhaustive over the first actions)");
    assert_eq!(j["config"], exact.as_str());
    assert_eq!(j["beam_plan"]["actions"], 2);
    assert_eq!(j["beam_plan"]["reached"], true);
    assert_eq!(j["beam_plan_ms"]["n"], 2);
    // Bad files: named, with what is wrong in them.
    for (name, text, needle) in [
        ("typo.toml", "[search]\nexact_dept = 2\n", "exact_dept"),
        (
            "deep.toml",
            "[search]\nexact_depth = 5\n",
            "search.exact_depth must be an integer from 0 to 3, got 5",
        ),
        ("broken.toml", "[search\n", "broken.toml:1: "),
    ] {
        let p = file(name, text);
        let e = format!("{:#}", bench(&["--config", &p]).unwrap_err());
        assert!(e.contains(needle), "{name}: {e}");
    }
    let missing = dir.path().join("none.toml");
    let e = format!(
        "{:#}",
        bench(&["--config", missing.to_str().unwrap()]).unwrap_err()
    );
    assert!(e.contains("none.toml"), "{e}");
}
