//! The simulator against theory (DESIGN.md section 8) at the coarse resolution of
//! `dough_sim::validate`: each case must be within its limit (volume 1 %, flows 10 %).

use dough_sim::sph::SolverParams;
use dough_sim::validate::{run_case, run_case_with, CaseResult, Level};

/// Largest relative volume error these tests accept (DESIGN.md section 8: incompressible to
/// 1 %). Fixed here, not taken from the case's own `limit`: a limit loosened in validate.rs
/// must fail these tests, not pass them.
const VOLUME_LIMIT: f64 = 0.01;
/// Largest relative error of a flow against its theory (Stefan, Huppert, calendering: 10 %).
const FLOW_LIMIT: f64 = 0.10;
/// Largest change of the colour-field volume accepted (validate.rs's `COLOUR_VOLUME_LIMIT` says
/// why 5 %: the estimate's resolution); fixed here for the same reason.
const COLOUR_LIMIT: f64 = 0.05;

/// Case `name` at the coarse level with the split solver (viscosity, then IISPH: the defaults,
/// which the first shipped LUT was made with; the baseline of the coupled solve).
fn case(name: &str) -> CaseResult {
    report(run_case(name, Level::Coarse))
}

/// Case `name` at the coarse level with the coupled solver (`SolverParams::coupled`).
fn coupled(name: &str) -> CaseResult {
    report(run_case_with(name, Level::Coarse, &SolverParams::coupled()))
}

fn report(r: Option<Result<CaseResult, dough_sim::sph::SolverError>>) -> CaseResult {
    let r = r.expect("known case").expect("the case runs");
    eprintln!(
        "{}: measured {:.6e} theory {:.6e} error {:.2} % ({} particles, {:.1} s)",
        r.name,
        r.measured,
        r.theory,
        100.0 * r.rel_error,
        r.particles,
        r.wall_seconds
    );
    assert!(r.measured.is_finite() && r.theory.is_finite());
    r
}

/// `r` within `limit`, this file's limit for its kind of case. The case's own `limit` must be
/// the same number: `passed` and `rodyman lutgen validate` judge by it, and a loosened one
/// would let that report pass what these tests refuse.
fn assert_within(r: &CaseResult, limit: f64) {
    assert_eq!(
        r.limit, limit,
        "{}: the case's documented limit changed",
        r.name
    );
    assert!(
        r.rel_error <= limit,
        "{}: relative error {:.3} above the limit {:.2} (measured {:.6e}, theory {:.6e})",
        r.name,
        r.rel_error,
        limit,
        r.measured,
        r.theory
    );
}

// The volume is judged as the LUT stores a transition: after the pass and the rest, from the
// median particle density (sph.rs tests that estimator on lattices). During the pass the
// stretched dough does expand (IISPH clamps pressure at zero, nothing resists tension); the case
// reports that transient as `peak_rel_error`. The median density is what IISPH drives to rho0,
// so the volume is also judged from geometry: the colour-field volume, at that estimate's
// resolution (`COLOUR_VOLUME_LIMIT` says why 5 %).
#[test]
fn a_rolling_pin_pass_keeps_the_dough_volume_within_one_percent() {
    let r = case("volume");
    let peak = r.peak_rel_error.expect("the volume case tracks its peak");
    // The peak includes the end state, so it cannot be below the final error.
    assert!(peak >= r.rel_error && peak.is_finite());
    assert_within(&r, VOLUME_LIMIT);
    assert_colour_volume_within(&r);
}

/// The volume case's independent, geometric check.
fn assert_colour_volume_within(r: &CaseResult) {
    let colour = r
        .colour_rel_error
        .expect("the volume case reports the colour volume");
    eprintln!("volume: colour-field change {:+.2} %", 100.0 * colour);
    assert_eq!(r.colour_limit, Some(COLOUR_LIMIT));
    assert!(
        colour.abs() <= COLOUR_LIMIT,
        "colour-field volume changed by {:+.2} % (limit {:.0} %)",
        100.0 * colour,
        100.0 * COLOUR_LIMIT
    );
    assert!(r.passed);
}

// The split solver puts pressure after viscosity, and its projection does not see the viscous
// resistance: the squeeze force comes out 90 % low, which is why the LUT is made with the
// coupled solve. Kept as a check of that diagnosis: if the split solver ever passed, the
// coupling would need a new reason.
#[test]
fn the_split_solver_misses_the_stefan_squeeze_force_by_far_more_than_the_limit() {
    let r = case("stefan_squeeze");
    assert!(
        r.rel_error > 5.0 * FLOW_LIMIT,
        "split Stefan error {:.3}",
        r.rel_error
    );
    assert!(
        r.measured < r.theory,
        "the split squeeze force is too small, not too large"
    );
}

#[test]
fn a_slumping_ball_spreads_as_huppert_predicts_within_ten_percent() {
    assert_within(&case("gravity_slump"), FLOW_LIMIT);
}

#[test]
fn a_calendered_sheet_leaves_the_pin_as_lubrication_theory_says_within_ten_percent() {
    assert_within(&case("calendering_exit"), FLOW_LIMIT);
}

#[test]
fn an_unknown_case_name_is_reported_as_unknown() {
    assert!(run_case("bogus", Level::Coarse).is_none());
}

// The coupled solver passes all four; its figures: coarse volume 0.06 % (largest during the run
// 0.14 %), Stefan 0.5 %, slump 9.3 %, calendering 5.2 %.
#[test]
fn coupled_a_rolling_pin_pass_keeps_the_volume_within_one_percent_even_during_the_pass() {
    let r = coupled("volume");
    assert_within(&r, VOLUME_LIMIT);
    // Tension is carried: the stretched dough no longer opens up under the pin (the split
    // solver's 20 %), so the whole run stays within the limit, not only the rested end.
    let peak = r.peak_rel_error.expect("the volume case tracks its peak");
    assert!(
        peak <= VOLUME_LIMIT,
        "largest volume error during the run {peak}"
    );
    assert_colour_volume_within(&r);
}

#[test]
fn coupled_the_squeeze_force_between_parallel_plates_matches_stefan_within_ten_percent() {
    assert_within(&coupled("stefan_squeeze"), FLOW_LIMIT);
}

#[test]
fn coupled_a_slumping_ball_spreads_as_huppert_predicts_within_ten_percent() {
    assert_within(&coupled("gravity_slump"), FLOW_LIMIT);
}

#[test]
fn coupled_a_calendered_sheet_leaves_the_pin_as_lubrication_theory_says_within_ten_percent() {
    assert_within(&coupled("calendering_exit"), FLOW_LIMIT);
}
