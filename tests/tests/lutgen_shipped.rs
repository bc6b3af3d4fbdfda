//! The shipped LUT (planner/data/default.lut): what it holds, and that regenerating one of its
//! shards with this build's simulator reproduces its entries bit for bit.

use dough_sim::lutgen::{run_shard, ShardSpec};
use dough_sim::scenario::Scenario;
use planner::lut::{ActionGrid, Lut};

fn shipped() -> Lut {
    Lut::read(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../planner/data/default.lut"
    ))
    .unwrap()
}

#[test]
fn the_shipped_lut_holds_at_least_ten_states_on_the_chapter_grid_and_all_but_its_diverged_passes() {
    let lut = shipped();
    assert!(lut.states.len() >= 10, "{} states", lut.states.len());
    lut.expect_grid(36, &ActionGrid::default()).unwrap();
    let info = tools::cmd::lutgen::info_json(&lut);
    assert_eq!(info["actions"], 56);
    // Every transition is there but the few the simulator refused as diverged (the next test
    // regenerates one of them and sees it refused).
    let missing = info["missing"].as_array().unwrap().len();
    assert!((1..=4).contains(&missing), "{missing} missing");
    assert_eq!(lut.transitions.len() + missing, lut.states.len() * 56);
    // Made with the coupled solver, the one that passes `lutgen validate` (DEVIATIONS item 11).
    let coupled = dough_sim::sph::SolverParams::coupled();
    assert_eq!(info["stokes_iterations"], coupled.stokes_iterations);
    assert_eq!(info["wall_pressure_factor"], coupled.wall_pressure_factor);
    assert_eq!(info["viscosity_tolerance"], coupled.viscosity_tolerance);
    // State 0 is the default ball, and every state is distinct.
    let ball = hw_config::dough::DoughShape::ball(300e-6, 36);
    assert!((lut.states[0].radii[0] - ball.radii[0]).abs() < 1e-9);
    for i in 0..lut.states.len() {
        for j in 0..i {
            assert_ne!(lut.states[i], lut.states[j], "states {i} and {j}");
        }
    }
    // Provenance: the scenario the table was generated with parses, and it is the one in the
    // repository that says how to make it again.
    let made_with = Scenario::from_toml_str(&lut.header.sim_params, "sim_params").unwrap();
    let in_repo = Scenario::from_file(std::path::Path::new(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../tools/scenarios/default_lut.toml"
    )))
    .unwrap();
    assert_eq!(made_with.to_toml(), in_repo.to_toml());
}

#[test]
fn regenerating_a_small_shard_reproduces_the_shipped_entries_bit_for_bit() {
    let lut = shipped();
    let scn = Scenario::from_toml_str(&lut.header.sim_params, "sim_params").unwrap();
    let dir = tempfile::tempdir().unwrap();
    let n = lut.states.len() * 56;
    // One shard of n/2 (two transitions, k and k + n/2) that holds a transition missing from the
    // table: regenerating it must refuse that pass as diverged, and reproduce the other.
    let info = tools::cmd::lutgen::info_json(&lut);
    let [s, a] = [0, 1].map(|i| info["missing"][0][i].as_u64().unwrap() as usize);
    let spec = ShardSpec {
        shards: n / 2,
        shard: (s * 56 + a) % (n / 2),
    };
    let out = run_shard(
        &scn,
        spec,
        lut.states.len(),
        &dir.path().join("s.ckpt"),
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(out.states, lut.states, "state discovery differs");
    assert!(
        out.diverged.iter().any(|d| (d.state, d.action) == (s, a)),
        "({s}, {a}) did not diverge: {:?}",
        out.diverged
    );
    assert_eq!(out.entries.len(), 1);
    for e in &out.entries {
        let t = lut
            .transitions
            .iter()
            .find(|t| t.state == e.state && t.action == e.action)
            .expect("the shipped table has this transition");
        assert_eq!(t.result, e.result, "state {} action {}", e.state, e.action);
    }
}
