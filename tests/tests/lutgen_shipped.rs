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
fn the_shipped_lut_holds_at_least_ten_states_on_the_chapter_grid_and_is_complete() {
    let lut = shipped();
    assert!(lut.states.len() >= 10, "{} states", lut.states.len());
    lut.expect_grid(36, &ActionGrid::default()).unwrap();
    assert_eq!(lut.transitions.len(), lut.states.len() * 56);
    let info = tools::cmd::lutgen::info_json(&lut);
    assert_eq!(info["actions"], 56);
    assert_eq!(info["complete"], true);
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
    // Shard 0 of n/2: transitions 0 and n/2 (state 0 and a state from the middle of the table).
    let spec = ShardSpec {
        shards: n / 2,
        shard: 0,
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
    assert_eq!(out.entries.len(), 2);
    for e in &out.entries {
        let t = lut
            .transitions
            .iter()
            .find(|t| t.state == e.state && t.action == e.action)
            .expect("the shipped table has this transition");
        assert_eq!(t.result, e.result, "state {} action {}", e.state, e.action);
    }
}

#[test]
fn no_pass_of_the_shipped_table_has_a_descent_short_enough_to_be_skipped() {
    // dough_sim::transition::skips_descent changed how a pass starts when its pin comes down
    // less than half a step; the shipped table was made before that, so it is still what this
    // build makes only if none of its passes is such a pass. Every start of the table, every
    // height (the descent does not depend on the angle).
    use dough_sim::scenario::InitialShape;
    use dough_sim::transition::{particles_for_turned, skips_descent};
    let lut = shipped();
    let scn = Scenario::from_toml_str(&lut.header.sim_params, "sim_params").unwrap();
    assert!(scn.lut.lattice_turns_deg.is_empty());
    let mut stepped = 0;
    for (s, state) in lut.states.iter().enumerate() {
        let start = if s == 0 {
            scn.dough.clone()
        } else {
            InitialShape::State {
                state: state.clone(),
            }
        };
        let (pts, _) = particles_for_turned(
            &start,
            scn.solver.spacing(),
            scn.lattice_turn_deg.to_radians(),
        );
        let top = pts.iter().fold(0.0f64, |m, p| m.max(p.z));
        for &h in &lut.header.grid.heights_m {
            // No descent at all (the pin starts at its height) was never stepped either.
            if top + scn.pin.margin - h > 0.0 {
                stepped += 1;
                assert!(
                    !skips_descent(&scn, &scn.solver, top, h),
                    "state {s}, height {h}: top {top}"
                );
            }
        }
    }
    // The ball and the sheets under the higher pins do come down.
    assert!(stepped >= lut.header.grid.heights_m.len(), "{stepped}");
}
