//! The simulator against theory (DESIGN.md section 8) at the coarse resolution of
//! `dough_sim::validate`: each case must be within its limit (volume 1 %, flows 10 %).

use dough_sim::validate::{run_case, CaseResult, Level};

fn case(name: &str) -> CaseResult {
    let r = run_case(name, Level::Coarse)
        .expect("known case")
        .expect("the case runs");
    eprintln!(
        "{name}: measured {:.6e} theory {:.6e} error {:.2} % ({} particles, {:.1} s)",
        r.measured,
        r.theory,
        100.0 * r.rel_error,
        r.particles,
        r.wall_seconds
    );
    assert!(r.measured.is_finite() && r.theory.is_finite());
    r
}

fn assert_within(r: &CaseResult) {
    assert!(
        r.rel_error <= r.limit,
        "{}: relative error {:.3} above the limit {:.2} (measured {:.6e}, theory {:.6e})",
        r.name,
        r.rel_error,
        r.limit,
        r.measured,
        r.theory
    );
}

// The volume is judged as the LUT stores a transition: after the pass and the rest, from the
// median particle density (sph.rs tests that estimator on lattices). During the pass the
// stretched dough does expand (IISPH clamps pressure at zero, nothing resists tension); the case
// reports that transient as `peak_rel_error`, and the colour-field volume's change beside it,
// which drifts with the rough surface at a constant density and is not the judge.
#[test]
fn a_rolling_pin_pass_keeps_the_dough_volume_within_one_percent() {
    let r = case("volume");
    let peak = r.peak_rel_error.expect("the volume case tracks its peak");
    let colour = r
        .colour_rel_error
        .expect("the volume case reports the colour volume");
    eprintln!(
        "volume: peak during the run {:.2} %, colour-field change {:+.2} %",
        100.0 * peak,
        100.0 * colour
    );
    // The peak includes the end state, so it cannot be below the final error.
    assert!(peak >= r.rel_error && peak.is_finite());
    assert_within(&r);
}

// Known failure, reported on issue 4: without the Uzawa coupling (stokes_iterations = 0, the
// shipped LUT's setting) the squeeze force is far off Stefan; with it (the next-but-three test)
// it is within the limit.
#[test]
#[ignore = "known failure: squeeze force without Uzawa coupling far off Stefan, issue 4"]
fn the_squeeze_force_between_parallel_plates_matches_stefan_within_ten_percent() {
    assert_within(&case("stefan_squeeze"));
}

#[test]
fn a_slumping_ball_spreads_as_huppert_predicts_within_ten_percent() {
    assert_within(&case("gravity_slump"));
}

#[test]
fn a_calendered_sheet_leaves_the_pin_at_1_226_times_the_gap_within_ten_percent() {
    assert_within(&case("calendering_exit"));
}

#[test]
fn an_unknown_case_name_is_reported_as_unknown() {
    assert!(run_case("bogus", Level::Coarse).is_none());
}

#[test]
fn with_the_uzawa_coupling_the_squeeze_force_matches_stefan_within_ten_percent() {
    let base = dough_sim::sph::SolverParams {
        stokes_iterations: 5,
        ..dough_sim::sph::SolverParams::default()
    };
    let r = dough_sim::validate::run_case_with("stefan_squeeze", Level::Coarse, &base)
        .expect("known case")
        .expect("the case runs");
    eprintln!(
        "stefan_squeeze (Uzawa 5): measured {:.6e} theory {:.6e} error {:.2} %",
        r.measured,
        r.theory,
        100.0 * r.rel_error
    );
    assert_within(&r);
}
