//! Perception accuracy on simulated 1280x960 tilted views against the renderer's exact ground
//! truth (issue 6 targets: centre <= 1 mm, radius RMS <= 1 mm at absolute angles, area <= 2 %,
//! thickness <= 1 mm with depth).
//!
//! Without depth the thickness is specified as the configured dough volume over the perceived
//! area (`PerceptionConfig::dough`): that formula is checked on its own, and, since each truth
//! slab below holds the default 300 cm^3, it meets the same 1 mm. With depth the thickness is
//! measured: it is checked against the slab's own thickness, and on a slab of another volume,
//! where the configured volume over the area would be millimetres off.

mod perception_common;

use hw_config::dough::{DoughShape, ScalarGrid};
use hw_config::plate::DoughConfig;
use perception::{Observation, PerceptionConfig};
use perception_common::*;
use sim_camera::{Dough, Lighting, Occluder};

const MM: f64 = 1e-3;

/// A thin sheet (about 8.6 mm): the rolled dough.
fn thin() -> DoughShape {
    let mut s = DoughShape::ellipse([0.012, -0.008], 0.13, 0.085, 25f64.to_radians(), 36, 0.0);
    s.thickness = DoughConfig::default().volume / s.area();
    s
}

/// A thick, small slab (about 25 mm): the dough after its first pass.
fn thick() -> DoughShape {
    let mut s = DoughShape::ellipse([-0.02, 0.01], 0.068, 0.056, -50f64.to_radians(), 36, 0.0);
    s.thickness = DoughConfig::default().volume / s.area();
    s
}

/// A sheet with no mirror symmetry about its longest ray, seen from its area centroid: a
/// 0.24 x 0.16 m ellipse at 20 degrees whose end on the axis is pushed out (the one longest ray)
/// and which is dented 70 degrees clockwise of the axis, not counter-clockwise. The ellipses
/// above are symmetric about their axis, so a reversed (counter-clockwise) ray order would meet
/// their targets too; this one tells.
fn lopsided() -> DoughShape {
    use hw_config::dough::{wrap_angle, MAX_RADII};
    let axis = 20f64.to_radians();
    let r_of = |u: f64| {
        let dent = wrap_angle(u + 70f64.to_radians());
        let ellipse = 0.12 * 0.08 / ((0.08 * u.cos()).powi(2) + (0.12 * u.sin()).powi(2)).sqrt();
        ellipse
            * (1.0 + 0.08 * (-(u / 0.4).powi(2)).exp())
            * (1.0 - 0.2 * (-(dent / 0.35).powi(2)).exp())
    };
    let dt = 2.0 * std::f64::consts::PI / MAX_RADII as f64;
    let polar = DoughShape {
        center: [0.01, -0.005],
        theta: axis,
        radii: (0..MAX_RADII).map(|k| r_of(-(k as f64) * dt)).collect(),
        thickness: 0.0,
    };
    let mut s = DoughShape::from_polygon(&polar.boundary(), MAX_RADII, 0.0).unwrap();
    s.thickness = DoughConfig::default().volume / s.area();
    s
}

/// Tilted head-camera poses: the nominal mounting, from the side, from a corner, steep and
/// shallow.
const POSES: [[f64; 3]; 5] = [
    [0.0, -0.32, 0.55],
    [0.30, -0.18, 0.50],
    [-0.26, -0.30, 0.45],
    [0.05, -0.08, 0.62],
    [0.10, -0.45, 0.42],
];

/// The dough volume the pipeline of `perceive` assumes when it has no depth, m^3.
fn configured_volume() -> f64 {
    PerceptionConfig::default().dough.volume
}

fn check(truth: &DoughShape, o: &Observation, with_depth: bool, what: &str) {
    let e = errors(o, truth);
    eprintln!(
        "{what}: centre {:.3} mm, radius rms {:.3} mm, area {:.2} %, thickness {:.3} mm",
        e.center / MM,
        e.radius_rms / MM,
        100.0 * e.area_rel,
        e.thickness / MM
    );
    assert!(
        e.center <= 1.0 * MM,
        "{what}: centre error {:.3} mm",
        e.center / MM
    );
    assert!(
        e.radius_rms <= 1.0 * MM,
        "{what}: radius rms {:.3} mm",
        e.radius_rms / MM
    );
    assert!(
        e.area_rel <= 0.02,
        "{what}: area error {:.2} %",
        100.0 * e.area_rel
    );
    assert_eq!(o.quality.thickness_from_depth, with_depth, "{what}");
    if !with_depth {
        // Without depth nothing measures the thickness: it is the configured volume spread over
        // the perceived area, computed here from the observation's own area. Against the truth
        // (below) this adds nothing to the area check, the truth holding the same volume.
        let want = configured_volume() / o.area;
        assert!(
            (o.shape.thickness - want).abs() <= 1e-9 * want,
            "{what}: thickness {} m, configured volume / area {want} m",
            o.shape.thickness
        );
    }
    // Against the slab's true thickness (the renderer draws it): measured with depth, implied by
    // the area without.
    assert!(
        e.thickness <= 1.0 * MM,
        "{what}: thickness error {:.3} mm",
        e.thickness / MM
    );
}

#[test]
fn thin_and_thick_dough_meet_the_targets_from_five_tilted_views_with_and_without_depth() {
    for (name, truth) in [("thin", thin()), ("thick", thick())] {
        let sc = scene(vec![Dough::Slab(truth.clone())]);
        for (i, pos) in POSES.iter().enumerate() {
            let r = shoot(&sc, &camera_at(*pos, [0.0, 0.0, 0.0]), 11 + i as u64);
            for with_depth in [true, false] {
                let o = perceive(&r, with_depth).unwrap_or_else(|e| panic!("{name} pose {i}: {e}"));
                assert_eq!(o.quality.markers_used, 4);
                assert!(o.quality.reprojection_error_px < 1.0, "{:?}", o.quality);
                assert!(o.quality.convexity > 0.97, "{:?}", o.quality);
                check(
                    &truth,
                    &o,
                    with_depth,
                    &format!("{name} pose {i} depth {with_depth}"),
                );
            }
        }
    }
}

#[test]
fn with_depth_the_thickness_is_the_slabs_own_and_without_it_the_configured_volume_over_the_area() {
    // 15 mm over a 7 cm radius: 231 cm^3, not the configured 300, whose thickness over this area
    // would be 19.5 mm. The thin and thick slabs above hold the configured volume, so on them a
    // depth path that fell back to volume / area would pass unnoticed; here it is 4.5 mm off.
    let truth = DoughShape::disk([0.01, -0.005], 0.07, 36, 0.015);
    let spread = configured_volume() / truth.area();
    assert!((spread - truth.thickness).abs() > 4.0 * MM, "{spread}");
    let sc = scene(vec![Dough::Slab(truth.clone())]);
    for (i, pos) in POSES[..3].iter().enumerate() {
        let r = shoot(&sc, &camera_at(*pos, [0.0; 3]), 71 + i as u64);
        let what = format!("231 cm^3 slab pose {i}");
        let o = perceive(&r, true).unwrap_or_else(|e| panic!("{what}: {e}"));
        check(&truth, &o, true, &format!("{what} depth true"));
        // Without depth the pipeline cannot know this dough is lighter: it reports the
        // configured volume over the area it sees. That area is itself off (the outline is
        // corrected for the parallax of the wrong height, 6 % small from the corner pose), so
        // the formula is checked on the observation's area, and the result is only required to
        // be the wrong dough's thickness, clearly above the slab's.
        let o = perceive(&r, false).unwrap_or_else(|e| panic!("{what}: {e}"));
        assert!(!o.quality.thickness_from_depth, "{what}");
        let want = configured_volume() / o.area;
        assert!(
            (o.shape.thickness - want).abs() <= 1e-9 * want,
            "{what} depth false: thickness {} m, configured volume / area {want} m",
            o.shape.thickness
        );
        assert!(
            o.shape.thickness - truth.thickness > 3.0 * MM,
            "{what} depth false: thickness {} m, slab {} m",
            o.shape.thickness,
            truth.thickness
        );
    }
}

#[test]
fn the_longest_ray_is_the_long_axis_of_an_elongated_dough() {
    let truth = thin();
    let r = shoot(
        &scene(vec![Dough::Slab(truth.clone())]),
        &camera_at(POSES[1], [0.0; 3]),
        5,
    );
    let o = perceive(&r, true).unwrap();
    // Either end of the long axis is a longest ray.
    let d = hw_config::dough::wrap_angle(o.shape.theta - truth.theta).abs();
    assert!(
        d.min(std::f64::consts::PI - d) < 2f64.to_radians(),
        "theta {} vs {}",
        o.shape.theta,
        truth.theta
    );
    let longest = o.shape.radii.iter().cloned().fold(0.0, f64::max);
    assert_eq!(o.shape.radii[0], longest);
}

#[test]
fn a_lopsided_dough_is_described_clockwise_from_its_longest_ray_and_meets_the_targets() {
    let truth = lopsided();
    let sc = scene(vec![Dough::Slab(truth.clone())]);
    for (i, pos) in POSES[..2].iter().enumerate() {
        let r = shoot(&sc, &camera_at(*pos, [0.0, 0.0, 0.0]), 61 + i as u64);
        let o = perceive(&r, true).unwrap_or_else(|e| panic!("pose {i}: {e}"));
        let what = format!("lopsided pose {i}");
        // `errors` compares each ray with the truth along the same absolute angle, ray k at
        // theta - k 2pi/N (eq. 9.1, clockwise).
        check(&truth, &o, true, &what);
        let s = &o.shape;
        let dt = 2.0 * std::f64::consts::PI / s.n() as f64;
        let d = hw_config::dough::wrap_angle(s.theta - truth.theta).abs();
        assert!(
            d < 2f64.to_radians(),
            "{what}: theta {} vs {}",
            s.theta,
            truth.theta
        );
        // The same radii read counter-clockwise are centimetres off the truth.
        let mirrored = ((0..s.n())
            .map(|k| (s.radii[k] - truth.radius_at(s.theta + k as f64 * dt)).powi(2))
            .sum::<f64>()
            / s.n() as f64)
            .sqrt();
        eprintln!("{what}: mirrored reading rms {:.1} mm", mirrored / MM);
        assert!(
            mirrored > 3.0 * MM,
            "{what}: mirrored rms {:.3} mm",
            mirrored / MM
        );
    }
}

#[test]
fn a_partly_occluded_marker_leaves_three_and_the_targets_hold() {
    let truth = thin();
    let mut sc = scene(vec![Dough::Slab(truth.clone())]);
    // A hand over most of marker 1 (+0.17, +0.12), held 5 cm above the plate.
    sc.occluders.push(Occluder {
        min: [0.155, 0.095, 0.05],
        max: [0.26, 0.2, 0.08],
        rgb: [200, 160, 130],
    });
    let r = shoot(&sc, &camera_at(POSES[0], [0.0; 3]), 21);
    let o = perceive(&r, true).unwrap();
    assert_eq!(o.quality.marker_ids, vec![0, 2, 3]);
    check(&truth, &o, true, "occluded marker 1");
}

#[test]
fn uneven_light_dim_exposure_and_vignetting_keep_the_targets() {
    let truth = thick();
    let mut sc = scene(vec![Dough::Slab(truth.clone())]);
    sc.lighting = Lighting {
        exposure: 0.75,
        ambient: 0.35,
        light_dir: [-0.5, 0.4, 1.0],
        gradient: [0.8, -0.6],
        vignetting: 0.25,
        noise: 3.0,
    };
    let r = shoot(&sc, &camera_at(POSES[2], [0.02, 0.01, 0.0]), 31);
    let o = perceive(&r, true).unwrap();
    check(&truth, &o, true, "uneven light");
}

#[test]
fn an_sph_height_field_dough_is_outlined_where_its_height_crosses_the_threshold() {
    // A dome of heights (the SPH plant's surface): h = h0 (1 - (r/R)^4), R = 0.1 m.
    let mut g = ScalarGrid::centered(0.40, 0.30, 0.002);
    for j in 0..g.ny {
        for i in 0..g.nx {
            let [x, y] = g.cell_center(i, j);
            let rr = ((x - 0.01) / 0.1).powi(2) + ((y + 0.01) / 0.08).powi(2);
            g.set(
                i,
                j,
                if rr < 1.0 {
                    (0.012 * (1.0 - rr * rr)) as f32
                } else {
                    0.0
                },
            );
        }
    }
    let d = Dough::HeightField {
        heights: g,
        min_height: 0.001,
    };
    let truth = d.ground_truth(36).unwrap();
    let r = shoot(&scene(vec![d]), &camera_at(POSES[3], [0.0; 3]), 41);
    let o = perceive(&r, true).unwrap();
    let e = errors(&o, &truth);
    eprintln!(
        "height field: {e:?}, thickness {} vs mean {}",
        o.shape.thickness, truth.thickness
    );
    // The outline of a dome sloping to the plate is what the camera sees of its rim.
    assert!(
        e.center <= 1.0 * MM && e.radius_rms <= 1.5 * MM && e.area_rel <= 0.03,
        "{e:?}"
    );
}

/// Known limit, measured here: the outline correction models the dough as a slab (the state's own
/// model), so the initial ball from the tilted head camera comes out with a radius RMS error of
/// about 12 mm and 50 % too much area (the far side's silhouette is the sphere's top, the near
/// side's hides the contact). What holds is its centre, which is what the first action needs.
#[test]
fn the_initial_ball_is_found_and_centred_within_two_mm() {
    let r0 = DoughConfig::default().ball_radius();
    let d = Dough::Ball {
        center: [0.0, 0.01],
        radius: r0,
    };
    let truth = d.ground_truth(36).unwrap();
    let r = shoot(&scene(vec![d]), &camera_at(POSES[0], [0.0; 3]), 51);
    let o = perceive(&r, true).unwrap();
    let e = errors(&o, &truth);
    eprintln!("ball: {e:?}, thickness {:.4}", o.shape.thickness);
    assert!(e.center <= 2.0 * MM, "{e:?}");
}
