//! Every perception failure is typed and becomes its status code, never a guessed state (issue 6):
//! no plate, too few markers, no dough, several blobs, dough touching the plate edge, overexposed
//! frame, bad frame. Each is rendered by the simulated camera so that it is what a camera shows
//! (the bad frames: a rendered frame delivered with short buffers, no size or no calibration).

mod perception_common;

use hw_config::dough::DoughShape;
use ipc_schema::{DoughState, PerceptionStatus};
use perception::{ChannelOrder, FrameView, Perception, PerceptionConfig, PerceptionError};
use perception_common::*;
use sim_camera::{Dough, Occluder};

const HEAD: [f64; 3] = [0.0, -0.32, 0.55];

fn sheet(center: [f64; 2], r: f64) -> Dough {
    Dough::Slab(DoughShape::disk(center, r, 36, 0.01))
}

fn status_of(r: Result<perception::Observation, PerceptionError>) -> (PerceptionStatus, String) {
    match r {
        Ok(o) => panic!("expected a failure, got a state {:?}", o.shape),
        Err(e) => (e.status(), e.to_string()),
    }
}

#[test]
fn a_camera_looking_away_from_the_plate_reports_no_plate() {
    let sc = scene(vec![sheet([0.0, 0.0], 0.08)]);
    let r = shoot(&sc, &camera_at([0.6, 0.6, 0.4], [1.2, 1.2, 0.0]), 1);
    let (s, msg) = status_of(perceive(&r, true));
    assert_eq!(s, PerceptionStatus::NoPlate, "{msg}");
}

#[test]
fn two_covered_markers_leave_too_few_for_a_homography() {
    let mut sc = scene(vec![sheet([0.0, 0.0], 0.08)]);
    for (x, y) in [(0.17, 0.12), (0.17, -0.12)] {
        sc.occluders.push(Occluder {
            min: [x - 0.03, y - 0.03, 0.0],
            max: [x + 0.03, y + 0.03, 0.02],
            rgb: [60, 60, 60],
        });
    }
    let r = shoot(&sc, &camera_at(HEAD, [0.0; 3]), 2);
    let (s, msg) = status_of(perceive(&r, false));
    assert_eq!(s, PerceptionStatus::TooFewMarkers, "{msg}");
    assert!(msg.contains("found 2"), "{msg}");
}

#[test]
fn an_empty_plate_reports_no_dough() {
    let r = shoot(&scene(vec![]), &camera_at(HEAD, [0.0; 3]), 3);
    let (s, msg) = status_of(perceive(&r, true));
    assert_eq!(s, PerceptionStatus::NoDough, "{msg}");
}

#[test]
fn a_crumb_smaller_than_a_plausible_dough_is_no_dough() {
    // 1 cm across: 0.8 cm^2, below the 4 cm^2 smallest dough.
    let r = shoot(
        &scene(vec![sheet([0.0, 0.0], 0.005)]),
        &camera_at(HEAD, [0.0; 3]),
        4,
    );
    let (s, _) = status_of(perceive(&r, false));
    assert_eq!(s, PerceptionStatus::NoDough);
}

#[test]
fn two_pieces_of_dough_are_several_blobs() {
    let sc = scene(vec![sheet([-0.07, 0.0], 0.05), sheet([0.08, 0.01], 0.04)]);
    let r = shoot(&sc, &camera_at(HEAD, [0.0; 3]), 5);
    let (s, msg) = status_of(perceive(&r, true));
    assert_eq!(s, PerceptionStatus::SeveralBlobs, "{msg}");
    assert!(msg.contains("2 blobs"), "{msg}");
    // 4 cm beside 5 cm: the smaller is 64 % of the larger, no fragment.
    assert!(msg.contains("together 6"), "{msg}");
}

#[test]
fn a_strip_torn_off_the_dough_is_a_fragment_and_the_dough_is_described_alone() {
    // A 7 cm dough and a 2 cm piece beside it (8 % of its area): what a pass that tears a strip
    // off a coarse SPH dough leaves on the plate.
    let alone = shoot(
        &scene(vec![sheet([-0.02, 0.0], 0.07)]),
        &camera_at(HEAD, [0.0; 3]),
        12,
    );
    let torn = shoot(
        &scene(vec![sheet([-0.02, 0.0], 0.07), sheet([0.09, 0.06], 0.02)]),
        &camera_at(HEAD, [0.0; 3]),
        12,
    );
    let a = perceive(&alone, true).expect("one dough");
    let t = perceive(&torn, true).expect("the dough, with a fragment beside it");
    assert_eq!((a.quality.fragments, t.quality.fragments), (0, 1));
    let piece = std::f64::consts::PI * 0.02 * 0.02;
    assert!(
        (t.quality.fragment_area - piece).abs() < 0.2 * piece,
        "fragment area {} m^2, drawn {piece}",
        t.quality.fragment_area
    );
    // The description is the dough's alone: the same as without the piece, to a pixel.
    let worst = a
        .shape
        .radii
        .iter()
        .zip(&t.shape.radii)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max);
    assert!(worst < 1.5e-3, "radii moved {worst} m by the fragment");
    assert!(
        (a.area - t.area).abs() < 0.01 * a.area,
        "{} vs {}",
        a.area,
        t.area
    );
    // And the DoughState carries it.
    let mut st = zeroed_state();
    perception::fill_dough_state(&mut st, &Ok(t), 1, 2);
    assert_eq!((st.status, st.fragments), (PerceptionStatus::Ok.code(), 1));
    assert!((st.fragment_area - piece).abs() < 0.2 * piece);
}

#[test]
fn dough_over_the_plate_edge_or_a_marker_touches_the_edge() {
    // Over the +x edge.
    let r = shoot(
        &scene(vec![sheet([0.15, 0.0], 0.06)]),
        &camera_at(HEAD, [0.0; 3]),
        6,
    );
    assert_eq!(
        status_of(perceive(&r, true)).0,
        PerceptionStatus::TouchesEdge
    );
    // Up against marker 3's square (-0.17, -0.12): 1.9 mm from its corner, within the 3 mm margin.
    // With depth: without it the thickness is the configured 300 cm^3 over the area, and this
    // 85 cm^3 sheet is not that dough.
    let r = shoot(
        &scene(vec![sheet([-0.10, -0.08], 0.052)]),
        &camera_at(HEAD, [0.0; 3]),
        7,
    );
    assert_eq!(
        status_of(perceive(&r, true)).0,
        PerceptionStatus::TouchesEdge
    );
}

#[test]
fn dough_clear_of_the_edge_by_a_few_mm_is_not_touching_even_when_thick() {
    // 6 mm from the +y edge, 25 mm thick: its top face projects beyond the edge in the raw
    // silhouette; the parallax-corrected outline does not.
    let mut s = DoughShape::disk([0.0, 0.15 - 0.006 - 0.05], 0.05, 36, 0.025);
    s.thickness = 0.025;
    let r = shoot(&scene(vec![Dough::Slab(s)]), &camera_at(HEAD, [0.0; 3]), 8);
    let o = perceive(&r, true).unwrap();
    assert!((o.shape.thickness - 0.025).abs() < 1e-3);
}

#[test]
fn a_washed_out_frame_is_overexposed() {
    let mut sc = scene(vec![sheet([0.0, 0.0], 0.08)]);
    sc.lighting.exposure = 2.2;
    let r = shoot(&sc, &camera_at(HEAD, [0.0; 3]), 9);
    let (s, msg) = status_of(perceive(&r, true));
    assert_eq!(s, PerceptionStatus::Overexposed, "{msg}");
}

#[test]
fn a_failure_publishes_only_its_status_with_the_shape_zeroed() {
    let r = shoot(&scene(vec![]), &camera_at(HEAD, [0.0; 3]), 10);
    let res = perceive(&r, false);
    let mut st: DoughState = zeroed_state();
    st.radii[3] = 9.0; // stale content of a reused loan
    st.thickness = 1.0;
    perception::fill_dough_state(&mut st, &res, 7, 1234);
    assert_eq!(
        PerceptionStatus::try_from(st.status).unwrap(),
        PerceptionStatus::NoDough
    );
    assert_eq!((st.seq, st.frame_timestamp_ns, st.n_radii), (7, 1234, 0));
    assert!(st.radii.iter().all(|&r| r == 0.0) && st.thickness == 0.0);
    // And a success fills the state and its quality.
    let sc = scene(vec![sheet([0.01, 0.0], 0.07)]);
    let res = perceive(&shoot(&sc, &camera_at(HEAD, [0.0; 3]), 11), true);
    perception::fill_dough_state(&mut st, &res, 8, 99);
    assert_eq!(st.status, PerceptionStatus::Ok.code());
    assert_eq!((st.n_radii, st.markers_used), (36, 4));
    assert!((st.radii[0] - 0.07).abs() < 1e-3 && st.convexity > 0.97 && st.area > 0.0);
}

#[test]
fn a_frame_with_short_buffers_no_size_or_no_calibration_is_a_bad_frame_and_the_next_is_read() {
    let sc = scene(vec![sheet([0.01, 0.0], 0.07)]);
    let r = shoot(&sc, &camera_at(HEAD, [0.0; 3]), 13);
    let (w, h) = (r.camera.width, r.camera.height);
    let whole = FrameView {
        width: w,
        height: h,
        color: &r.rgb,
        order: ChannelOrder::Rgb,
        depth_mm: Some(&r.depth),
        intrinsics: Some(r.camera.intrinsics),
    };
    let mut k = r.camera.intrinsics;
    k[0] = 0.0;
    // One pipeline for all, as the process has: a refused frame must not leave it unable to read
    // the next.
    let mut p = Perception::new(PerceptionConfig::default()).unwrap();
    for (what, f, says) in [
        (
            "colour one row short",
            FrameView {
                color: &r.rgb[..(w * h - w) * 3],
                ..whole
            },
            "colour buffer has",
        ),
        (
            "depth one sample short",
            FrameView {
                depth_mm: Some(&r.depth[..w * h - 1]),
                ..whole
            },
            "depth buffer has",
        ),
        (
            "no size",
            FrameView {
                width: 0,
                height: 0,
                ..whole
            },
            "image size 0x0",
        ),
        (
            "zero focal length",
            FrameView {
                intrinsics: Some(k),
                ..whole
            },
            "intrinsics",
        ),
    ] {
        let (s, msg) = status_of(p.process(&f));
        assert_eq!(s, PerceptionStatus::BadFrame, "{what}: {msg}");
        assert!(
            msg.starts_with("bad frame: ") && msg.contains(says),
            "{what}: {msg}"
        );
        // Published as the BadFrame status with the shape zeroed, like every failure.
        let mut st = zeroed_state();
        st.radii[0] = 9.0;
        perception::fill_dough_state(&mut st, &p.process(&f), 1, 2);
        assert_eq!(st.status, PerceptionStatus::BadFrame.code(), "{what}");
        assert_eq!((st.n_radii, st.radii[0]), (0, 0.0), "{what}");
    }
    // The same frame whole is a dough, to the pipeline that refused its broken copies.
    let o = p.process(&whole).expect("the whole frame is a dough");
    assert!((o.shape.radii[0] - 0.07).abs() < 1e-3, "{:?}", o.shape);
}

/// A DoughState with every field zero, built field by field (the payload has no Default).
fn zeroed_state() -> DoughState {
    DoughState {
        version: 0,
        status: 0,
        seq: 0,
        frame_timestamp_ns: 0,
        timestamp_ns: 0,
        n_radii: 0,
        markers_used: 0,
        radii: [0.0; ipc_schema::MAX_RADII],
        center: [0.0; 2],
        theta: 0.0,
        thickness: 0.0,
        area: 0.0,
        reprojection_error_px: 0.0,
        mask_area_px: 0.0,
        convexity: 0.0,
        fragment_area: 0.0,
        fragments: 0,
    }
}
