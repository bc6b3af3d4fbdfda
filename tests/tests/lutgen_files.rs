//! `rodyman lutgen` end to end on files: a small generation in two shards, merge, info, resume,
//! and the refusal of truncated, corrupted, wrong-version and wrong-grid files with an error that
//! says which.

use std::path::{Path, PathBuf};

use planner::lut::{ActionGrid, Lut, LutBuilder, LutHeader};

fn lutgen(args: &[&str]) -> anyhow::Result<()> {
    let a: Vec<String> = args.iter().map(|s| s.to_string()).collect();
    tools::cmd::lutgen::run(&a)
}

const TINY: &str = r#"
n_radii = 36
[solver]
particle_radius = 0.003
[dough]
shape = "ball"
volume = 20e-6
[pin]
speed = 0.3
rest_time = 0.0
[lut]
heights_m = [0.008, 0.012]
angles_deg = [0.0, 90.0]
states = 2
expansion = [[0.008, 0.0], [0.012, 90.0]]
min_similarity = 0.0
"#;

fn tiny_lut(dir: &Path) -> PathBuf {
    let scn = dir.join("tiny.toml");
    std::fs::write(&scn, TINY).unwrap();
    let s = scn.to_str().unwrap();
    let shard = |i: usize| dir.join(format!("tiny{i}.lut"));
    for i in 0..2 {
        lutgen(&[
            "--scenario",
            s,
            "--shards",
            "2",
            "--shard",
            &i.to_string(),
            "--out",
            shard(i).to_str().unwrap(),
        ])
        .unwrap();
    }
    let out = dir.join("tiny.lut");
    lutgen(&[
        "merge",
        out.to_str().unwrap(),
        shard(0).to_str().unwrap(),
        shard(1).to_str().unwrap(),
    ])
    .unwrap();
    out
}

#[test]
fn two_shards_merge_into_a_complete_table_and_a_rerun_resumes_without_simulating() {
    let dir = tempfile::tempdir().unwrap();
    let out = tiny_lut(dir.path());
    let lut = Lut::read(&out).unwrap();
    let info = tools::cmd::lutgen::info_json(&lut);
    assert_eq!(info["states"], 2);
    assert_eq!(info["actions"], 4);
    assert_eq!(info["transitions"], 8);
    assert_eq!(info["complete"], true);
    assert_eq!(info["particle_radius"], 0.003);
    // Every (state, action) once.
    let mut seen: Vec<(usize, usize)> = lut
        .transitions
        .iter()
        .map(|t| (t.state, t.action))
        .collect();
    seen.sort();
    seen.dedup();
    assert_eq!(seen.len(), 8);
    // The shard's checkpoint is complete: regenerating it writes the same bytes.
    let shard0 = dir.path().join("tiny0.lut");
    let before = std::fs::read(&shard0).unwrap();
    lutgen(&[
        "--scenario",
        dir.path().join("tiny.toml").to_str().unwrap(),
        "--shards",
        "2",
        "--shard",
        "0",
        "--out",
        shard0.to_str().unwrap(),
    ])
    .unwrap();
    assert_eq!(std::fs::read(&shard0).unwrap(), before);
}

#[test]
fn passes_that_diverge_are_left_out_of_the_table_and_info_lists_them_as_missing() {
    // A pin at 1 mm/s: every pass of the ball diverges (dough_sim's lutgen tests have the case).
    let dir = tempfile::tempdir().unwrap();
    let scn = dir.path().join("slow.toml");
    let toml = TINY
        .replace("speed = 0.3", "speed = 0.001")
        .replace("states = 2", "states = 1");
    std::fs::write(&scn, toml).unwrap();
    let out = dir.path().join("slow.lut");
    lutgen(&[
        "--scenario",
        scn.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ])
    .unwrap();
    let info = tools::cmd::lutgen::info_json(&Lut::read(&out).unwrap());
    assert_eq!(info["transitions"], 0);
    assert_eq!(info["complete"], false);
    assert_eq!(
        info["missing"],
        serde_json::json!([[0, 0], [0, 1], [0, 2], [0, 3]])
    );
    // A complete table has none missing.
    let full = Lut::read(tiny_lut(dir.path())).unwrap();
    assert_eq!(
        tools::cmd::lutgen::info_json(&full)["missing"],
        serde_json::json!([])
    );
}

fn err_of(args: &[&str]) -> String {
    let e = lutgen(args).unwrap_err();
    e.chain()
        .map(|c| c.to_string())
        .collect::<Vec<_>>()
        .join(": ")
}

#[test]
fn truncated_corrupted_and_wrong_version_files_are_refused_saying_which() {
    let dir = tempfile::tempdir().unwrap();
    let good = std::fs::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../planner/data/default.lut"
    ))
    .unwrap();
    let path = dir.path().join("bad.lut");
    let p = path.to_str().unwrap();

    std::fs::write(&path, &good[..good.len() / 2]).unwrap();
    let e = err_of(&["info", p, "--json"]);
    assert!(e.contains("truncated"), "{e}");

    let mut corrupt = good.clone();
    let mid = corrupt.len() / 2;
    corrupt[mid] ^= 0x40;
    std::fs::write(&path, &corrupt).unwrap();
    let e = err_of(&["info", p]);
    assert!(e.contains("corrupted"), "{e}");

    let mut version = good.clone();
    version[8..12].copy_from_slice(&99u32.to_le_bytes());
    // Keep the checksum right, so that only the version is wrong.
    let n = version.len();
    let crc = crc32fast::hash(&version[..n - 4]);
    version[n - 4..].copy_from_slice(&crc.to_le_bytes());
    std::fs::write(&path, &version).unwrap();
    let e = err_of(&["info", p]);
    assert!(e.contains("version 99"), "{e}");

    let e = err_of(&["info", dir.path().join("missing.lut").to_str().unwrap()]);
    assert!(e.contains("missing.lut"), "{e}");
}

#[test]
fn merging_shards_of_another_grid_is_refused_naming_the_grid() {
    let dir = tempfile::tempdir().unwrap();
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/../planner/data/default.lut");
    let lut = Lut::read(shipped).unwrap();
    let mut b = LutBuilder::new(LutHeader {
        n_radii: lut.header.n_radii,
        grid: ActionGrid {
            heights_m: vec![0.008, 0.010],
            angles_deg: lut.header.grid.angles_deg.clone(),
        },
        sim_params: lut.header.sim_params.clone(),
    })
    .unwrap();
    b.add_state(&lut.states[0]).unwrap();
    let other = dir.path().join("other.lut");
    b.build().write(&other).unwrap();
    let out = dir.path().join("merged.lut");
    let e = err_of(&[
        "merge",
        out.to_str().unwrap(),
        shipped,
        other.to_str().unwrap(),
    ]);
    assert!(e.contains("grid mismatch") && e.contains("heights"), "{e}");
    assert!(!out.exists());
}

#[test]
fn bad_generator_arguments_are_refused_with_one_clear_error() {
    let e = err_of(&["--shards", "2", "--shard", "2"]);
    assert!(e.contains("shard 2 of 2"), "{e}");
    let e = err_of(&["--scenario", "/nonexistent/s.toml"]);
    assert!(e.contains("/nonexistent/s.toml"), "{e}");
    let e = err_of(&["validate", "--case", "bogus"]);
    assert!(e.contains("unknown case `bogus`"), "{e}");
    let e = err_of(&["validate", "--scenario", "/nonexistent/s.toml"]);
    assert!(e.contains("/nonexistent/s.toml"), "{e}");
    let e = err_of(&["validate", "--wall-pressure-factor", "3"]);
    assert!(e.contains("wall_pressure_factor"), "{e}");
    let e = err_of(&["validate", "--solver", "implicit"]);
    assert!(e.contains("implicit"), "{e}");
    let e = err_of(&[
        "validate",
        "--solver",
        "split",
        "--scenario",
        "tools/scenarios/default_lut.toml",
    ]);
    assert!(e.contains("cannot be used with"), "{e}");
}

#[test]
fn validate_checks_the_coupled_solver_by_default_and_the_shipped_luts_scenario_passes_too() {
    // The squeeze case is the one the two solvers disagree on (3 s each at the coarse level).
    lutgen(&["validate", "--coarse", "--case", "stefan_squeeze"]).unwrap();
    // The shipped LUT's scenario carries the coupled solve (tools/scenarios/default_lut.toml).
    let shipped = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tools/scenarios/default_lut.toml"
    );
    lutgen(&[
        "validate",
        "--coarse",
        "--case",
        "stefan_squeeze",
        "--scenario",
        shipped,
    ])
    .unwrap();
    // Either way of asking for the split solver fails it, as does the shipped scenario with
    // its coupling taken out.
    for args in [
        vec!["--solver", "split"],
        vec!["--stokes", "0", "--wall-pressure-factor", "1"],
        vec!["--scenario", shipped, "--stokes", "0"],
    ] {
        let mut all = vec!["validate", "--coarse", "--case", "stefan_squeeze"];
        all.extend(args.iter().copied());
        let e = err_of(&all);
        assert!(
            e.contains("validation failed: stefan_squeeze"),
            "{args:?}: {e}"
        );
    }
}

/// TINY with `states`, these `[lut]` keys and, at the end, `seeds` (`[[lut.seeds]]` tables),
/// written to DIR/NAME.toml; its path.
fn tiny_with(dir: &Path, name: &str, states: usize, keys: &str, seeds: &str) -> PathBuf {
    let p = dir.join(format!("{name}.toml"));
    let toml = TINY.replace("states = 2", &format!("states = {states}\n{keys}")) + seeds;
    std::fs::write(&p, toml).unwrap();
    p
}

/// A seed 36 radii long: an ellipse of 50 x 30 mm semi-axes, 10 mm thick, off the centre.
const SEED: &str = "[[lut.seeds]]\ncenter = [0.004, -0.002]\ntheta = 0.3\nthickness = 0.01\n";

fn seed_radii() -> String {
    let r: Vec<String> = (0..36)
        .map(|i| {
            let t = i as f64 * std::f64::consts::TAU / 36.0;
            let (a, b) = (0.05, 0.03);
            format!(
                "{}",
                a * b / ((b * t.cos()).powi(2) + (a * t.sin()).powi(2)).sqrt()
            )
        })
        .collect();
    format!("radii = [{}]\n", r.join(", "))
}

fn generate(scn: &Path, out: &Path, extra: &[&str]) -> anyhow::Result<()> {
    let mut a = vec![
        "--scenario",
        scn.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ];
    a.extend_from_slice(extra);
    lutgen(&a)
}

/// The tiny scenario's 2-state table, to be extended: (its scenario, the table) in `d`.
fn table_to_extend(d: &Path) -> (PathBuf, PathBuf) {
    let scn = tiny_with(d, "old", 2, "", "");
    let table = d.join("old.lut");
    generate(&scn, &table, &[]).unwrap();
    (scn, table)
}

#[test]
fn extending_a_table_with_a_seed_takes_its_transitions_and_equals_a_run_from_scratch() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (_, old) = table_to_extend(d);
    let seed = format!("{SEED}{}", seed_radii());
    let new_scn = tiny_with(d, "new", 3, "seeds_after_expansion = true", &seed);
    let extended = d.join("extended.lut");
    generate(&new_scn, &extended, &["--extend", old.to_str().unwrap()]).unwrap();
    // The independent reference: the same scenario generated from nothing.
    let scratch = d.join("scratch.lut");
    generate(&new_scn, &scratch, &[]).unwrap();
    let [old, ext, full] = [&old, &extended, &scratch].map(|p| Lut::read(p).unwrap());
    assert_eq!(ext.states.len(), 3);
    assert_eq!(ext.states, full.states);
    assert_eq!(ext.states[..2], old.states[..]);
    let key = |l: &Lut| {
        let mut t: Vec<_> = l
            .transitions
            .iter()
            .map(|t| (t.state, t.action, t.result.clone()))
            .collect();
        t.sort_by_key(|x| (x.0, x.1));
        t
    };
    assert_eq!(
        key(&ext),
        key(&full),
        "the extension differs from a full run"
    );
    assert_eq!(ext.transitions.len(), 12);
    assert_eq!(
        std::fs::read(&extended).unwrap(),
        std::fs::read(&scratch).unwrap()
    );
    // Only the new state's 4 passes were simulated: the taken ones carry no particle steps in
    // the checkpoint, the simulated ones do.
    let ck = std::fs::read_to_string(d.join("extended.lut.ckpt")).unwrap();
    let mut steps = [0usize; 2];
    for line in ck.lines().skip(1) {
        let v: serde_json::Value = serde_json::from_str(line).unwrap();
        let state = v["state"].as_u64().unwrap();
        let simulated = v["particle_steps"].as_u64().unwrap() > 0;
        assert_eq!(simulated, state == 2, "{line}");
        steps[simulated as usize] += 1;
    }
    assert_eq!(steps, [8, 4]);
}

#[test]
fn a_table_is_not_extended_by_another_scenario_or_seeds_that_move_its_states() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let (old_scn, old) = table_to_extend(d);
    let ext = ["--extend", old.to_str().unwrap()];
    let out = d.join("x.lut");
    let refused = |scn: &Path| {
        let mut a = vec![
            "--scenario",
            scn.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ];
        a.extend_from_slice(&ext);
        err_of(&a)
    };
    // Another pin speed: the difference is named.
    let other = d.join("other.toml");
    std::fs::write(&other, TINY.replace("speed = 0.3", "speed = 0.2")).unwrap();
    let e = refused(&other);
    assert!(
        e.contains("not this scenario's")
            && e.contains("`speed = 0.3`, this scenario `speed = 0.2`"),
        "{e}"
    );
    // Fewer states than the table.
    let fewer = tiny_with(d, "fewer", 1, "", "");
    let e = refused(&fewer);
    assert!(e.contains("1 states asked, the table has 2"), "{e}");
    // A seed placed before the expansion takes state 1's place: refused when found, and the
    // checkpoint holds nothing of the table for the moved state.
    let first = tiny_with(d, "first", 3, "", &format!("{SEED}{}", seed_radii()));
    let e = refused(&first);
    assert!(
        e.contains("state 1 of this discovery is not the extended table's state 1"),
        "{e}"
    );
    assert!(!out.exists());
    let ck = std::fs::read_to_string(d.join("x.lut.ckpt")).unwrap();
    assert_eq!(ck.lines().count(), 1, "{ck}");
    // A missing table.
    let e = err_of(&[
        "--scenario",
        old_scn.to_str().unwrap(),
        "--extend",
        "/nonexistent/t.lut",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(e.contains("--extend /nonexistent/t.lut"), "{e}");
}
