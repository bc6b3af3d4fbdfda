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

// Known failure, reported on issue 4: the colour-field volume after a pass over a 2 mm-particle
// disk reads 2.4 % HIGH (6.1 % with the Uzawa coupling). Diagnosed 2026-12-15: the body
// expands. The estimator is within 0.1 % on the undeformed lattice and within 1.4 % under a
// random jitter of 0.2 spacings, but during the pass the median particle density falls to
// 0.84-0.89 rho0 (0.75-0.77 with Uzawa) and the mean of the denser half to 0.97 (0.90): IISPH
// clamps pressure at zero, so nothing pulls apart particles back together where the pin
// stretches the sheet. A fix (bounded tension away from the free surface, or particle
// shifting) changes every transition, so it comes with a regenerated LUT. Tried in session 6
// and not kept: IISPH two-sided (tension) for particles whose colour gradient is under a
// threshold, Monaghan's artificial pressure against pairing, the free surface kept clamped. Every
// layer of the rolled sheet then reads 1.000 rho0 (0.69-0.93 before), yet the colour volume still
// reads +2.4 to +4.3 % (the rolled surface is rough at the particle scale), and with tension the
// sheet follows the no-slip pin up: calendering exit 0.5-31 % off and step-size collapse,
// depending on a threshold between 0.25 and 1 of the flat-surface value. Run it with
// `cargo test --release -p dough_sim --test validation -- --ignored`.
#[test]
#[ignore = "known failure: the body expands 2.4 % (colour field) over a pass (limit 1 %), issue 4"]
fn a_rolling_pin_pass_keeps_the_dough_volume_within_one_percent() {
    assert_within(&case("volume"));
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
