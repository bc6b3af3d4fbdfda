//! Start and target states from the command line (DESIGN.md section 9): `ball`, `circle:D`,
//! `ellipse:LxW@DEG` or a STATE.json file (the `rodyman perceive` output: center, theta, radii,
//! thickness; other keys such as `area` are ignored).

use std::path::Path;

use hw_config::dough::DoughShape;

use crate::state::canonicalize;

/// Why a state specification was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TargetError {
    /// Not one of the forms.
    #[error("unknown state `{0}`: expected ball, circle:D, ellipse:LxW@DEG or a STATE.json file")]
    UnknownSyntax(String),
    /// A form with bad numbers.
    #[error("bad {form} `{spec}`: {why}")]
    BadNumbers {
        /// Which form.
        form: &'static str,
        /// The text.
        spec: String,
        /// What is wrong.
        why: String,
    },
    /// The file could not be read or parsed.
    #[error("state file {path}: {why}")]
    File {
        /// File.
        path: String,
        /// What went wrong.
        why: String,
    },
    /// The state has another radius count than required.
    #[error("state {what} has {got} radii, the LUT has {expected}")]
    RadiusCount {
        /// Which state.
        what: String,
        /// Radii in the state.
        got: usize,
        /// Radii required.
        expected: usize,
    },
}

fn num(form: &'static str, spec: &str, s: &str) -> Result<f64, TargetError> {
    let v: f64 = s.trim().parse().map_err(|_| TargetError::BadNumbers {
        form,
        spec: spec.into(),
        why: format!("`{s}` is not a number"),
    })?;
    if !v.is_finite() {
        return Err(TargetError::BadNumbers {
            form,
            spec: spec.into(),
            why: format!("`{s}` is not finite"),
        });
    }
    Ok(v)
}

/// Parses a target or start: `ball` (the default dough of `ball_volume`), `circle:D` (diameter
/// D m), `ellipse:LxW@DEG` (full length and width in m, L >= W, long axis DEG degrees from +x), all
/// centred on the plate, or a STATE.json path. `n` radii; targets get `thickness`.
pub fn parse_state(
    spec: &str,
    n: usize,
    ball_volume: f64,
    thickness: f64,
) -> Result<DoughShape, TargetError> {
    if spec == "ball" {
        return Ok(DoughShape::ball(ball_volume, n));
    }
    if let Some(d) = spec.strip_prefix("circle:") {
        let d = num("circle", spec, d)?;
        if d <= 0.0 {
            return Err(TargetError::BadNumbers {
                form: "circle",
                spec: spec.into(),
                why: "the diameter must be > 0".into(),
            });
        }
        return Ok(DoughShape::disk([0.0, 0.0], 0.5 * d, n, thickness));
    }
    if let Some(e) = spec.strip_prefix("ellipse:") {
        let bad = |why: &str| TargetError::BadNumbers {
            form: "ellipse",
            spec: spec.into(),
            why: why.into(),
        };
        let (lw, deg) = e.split_once('@').ok_or_else(|| bad("expected LxW@DEG"))?;
        let (l, w) = lw
            .split_once(['x', 'X'])
            .ok_or_else(|| bad("expected LxW@DEG"))?;
        let (l, w, deg) = (
            num("ellipse", spec, l)?,
            num("ellipse", spec, w)?,
            num("ellipse", spec, deg)?,
        );
        if l <= 0.0 || w <= 0.0 {
            return Err(bad("length and width must be > 0"));
        }
        // L is the long axis, the one at DEG (DESIGN.md section 9); a shorter L would put the
        // long axis 90 degrees away from what the target says.
        if l < w {
            return Err(bad(&format!(
                "the length {l} m is shorter than the width {w} m: L lies along the long axis, \
                 at DEG (the same ellipse is ellipse:{w}x{l}@{})",
                deg + 90.0
            )));
        }
        return Ok(DoughShape::ellipse(
            [0.0, 0.0],
            0.5 * l,
            0.5 * w,
            deg.to_radians(),
            n,
            thickness,
        ));
    }
    if spec.ends_with(".json") || Path::new(spec).is_file() {
        return load_state(Path::new(spec));
    }
    Err(TargetError::UnknownSyntax(spec.into()))
}

/// The planner's 23 evaluation targets: circles of 0.14-0.20 m and ellipses of 0.18x0.12 to
/// 0.24x0.16 m at 0, 45, 90 and 135 degrees, every disk and ellipse size the default dough covers
/// on the plate (a 0.21 m circle is infeasible by volume; 0.13 m needs a pass above the grid's
/// 20 mm). The open-loop (`examples/fewest_actions.rs`) and closed-loop
/// (`tools/examples/closed_loop.rs`) figures of the planner issue are over these.
pub fn evaluation_targets() -> Vec<String> {
    let mut t: Vec<String> = [0.14, 0.15, 0.16, 0.17, 0.18, 0.19, 0.20]
        .iter()
        .map(|d| format!("circle:{d:.2}"))
        .collect();
    for e in ["0.18x0.12", "0.20x0.14", "0.22x0.15", "0.24x0.16"] {
        t.extend([0, 45, 90, 135].iter().map(|a| format!("ellipse:{e}@{a}")));
    }
    t
}

/// Reads a STATE.json, refuses non-finite or negative values, and returns the state in the
/// canonical layout of C_Y (longest ray first, theta in (-pi, pi]): the search's local frame
/// (eq. 9.10) and its comparison with the LUT's states assume it, and a file written by hand or
/// by another tool may start its rays elsewhere and still describe the same dough.
pub fn load_state(path: &Path) -> Result<DoughShape, TargetError> {
    let file = |why: String| TargetError::File {
        path: path.display().to_string(),
        why,
    };
    let text = std::fs::read_to_string(path).map_err(|e| file(e.to_string()))?;
    let s: DoughShape = serde_json::from_str(&text).map_err(|e| file(e.to_string()))?;
    s.validate().map_err(|e| file(e.to_string()))?;
    Ok(canonicalize(s))
}

/// Refuses a state whose radius count differs from `n`.
pub fn expect_radii(what: &str, s: &DoughShape, n: usize) -> Result<(), TargetError> {
    if s.radii.len() != n {
        return Err(TargetError::RadiusCount {
            what: what.into(),
            got: s.radii.len(),
            expected: n,
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_evaluation_targets_are_23_distinct_shapes_the_default_dough_covers() {
        let t = evaluation_targets();
        assert_eq!(t.len(), 23);
        let shapes: Vec<DoughShape> = t
            .iter()
            .map(|s| parse_state(s, 36, 300e-6, 0.01).unwrap())
            .collect();
        for (i, a) in shapes.iter().enumerate() {
            // Covered by 300 cm^3 no thinner than the grid's lowest pass (8 mm).
            assert!(a.area() * 0.008 < 300e-6, "{}: {} m^2", t[i], a.area());
            for b in &shapes[..i] {
                assert_ne!(a, b, "{}", t[i]);
            }
        }
    }

    #[test]
    fn the_three_forms_give_the_described_shapes() {
        let c = parse_state("circle:0.2", 36, 300e-6, 0.01).unwrap();
        assert!(c.radii.iter().all(|r| (r - 0.1).abs() < 1e-12));
        let e = parse_state("ellipse:0.24x0.16@30", 36, 300e-6, 0.01).unwrap();
        assert!((e.radii[0] - 0.12).abs() < 1e-12 && (e.radii[9] - 0.08).abs() < 1e-12);
        assert!((e.theta - 30f64.to_radians()).abs() < 1e-12);
        let b = parse_state("ball", 36, 300e-6, 0.01).unwrap();
        assert!((b.radii[0] - 0.0415).abs() < 2e-4);
    }

    #[test]
    fn unknown_or_malformed_specifications_are_refused_with_the_form_named() {
        assert!(matches!(
            parse_state("square:0.2", 36, 3e-4, 0.01),
            Err(TargetError::UnknownSyntax(_))
        ));
        let e = parse_state("circle:abc", 36, 3e-4, 0.01).unwrap_err();
        assert!(e.to_string().contains("circle"), "{e}");
        assert!(parse_state("circle:-1", 36, 3e-4, 0.01).is_err());
        assert!(parse_state("ellipse:0.2x0.1", 36, 3e-4, 0.01).is_err());
        assert!(parse_state("ellipse:0.2@10", 36, 3e-4, 0.01).is_err());
        assert!(matches!(
            parse_state("/nonexistent/state.json", 36, 3e-4, 0.01),
            Err(TargetError::File { .. })
        ));
    }

    #[test]
    fn an_ellipse_shorter_than_it_is_wide_is_refused_and_a_round_one_is_not() {
        // Its long axis would lie at 90 degrees, not at the DEG it names.
        let e = parse_state("ellipse:0.14x0.2@0", 36, 3e-4, 0.01).unwrap_err();
        assert!(
            matches!(
                &e,
                TargetError::BadNumbers {
                    form: "ellipse",
                    ..
                }
            ),
            "{e}"
        );
        let e = e.to_string();
        assert!(e.contains("`ellipse:0.14x0.2@0`"), "{e}");
        assert!(e.contains("shorter than the width"), "{e}");
        assert!(e.contains("ellipse:0.2x0.14@90"), "{e}");
        // The shape it suggests is the one it would have been, with the long axis at its DEG.
        let turned = parse_state("ellipse:0.2x0.14@90", 36, 3e-4, 0.01).unwrap();
        assert!((turned.theta - 90f64.to_radians()).abs() < 1e-12);
        assert!((turned.radii[0] - 0.1).abs() < 1e-12);
        // Length equal to width is a disk: any axis is the long one.
        let round = parse_state("ellipse:0.2x0.2@30", 36, 3e-4, 0.01).unwrap();
        assert!(round.radii.iter().all(|r| (r - 0.1).abs() < 1e-12));
    }

    #[test]
    fn a_state_file_in_another_ray_layout_is_loaded_in_the_canonical_one_and_nan_is_refused() {
        use std::f64::consts::PI;
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("rotated.json");
        // Lopsided, so that one ray is the longest.
        let mut canonical = DoughShape::ellipse([0.01, 0.02], 0.1, 0.07, -0.6, 36, 0.01);
        canonical.radii[0] *= 1.04;
        canonical.radii[11] *= 0.85;
        let mut rotated = canonical.clone();
        rotated.radii.rotate_right(8);
        rotated.theta += 8.0 * 2.0 * PI / 36.0 - 6.0 * PI;
        std::fs::write(&p, serde_json::to_string(&rotated).unwrap()).unwrap();
        let back = load_state(&p).unwrap();
        // serde_json's float parsing is exact to the last bit or two.
        assert_eq!(back.radii.len(), 36);
        for (k, (a, b)) in back.radii.iter().zip(&canonical.radii).enumerate() {
            assert!((a - b).abs() < 1e-15, "ray {k}: {a} vs {b}");
        }
        assert!(
            (back.theta - canonical.theta).abs() < 1e-9,
            "{}",
            back.theta
        );
        assert!((back.center[0] - 0.01).abs() < 1e-15 && (back.center[1] - 0.02).abs() < 1e-15);
        // Values no dough has are refused, not canonicalised: a negative radius by its field,
        // and a number beyond f64 (JSON's only way to an infinity) by the parser.
        let mut negative = canonical.clone();
        negative.radii[5] = -0.01;
        std::fs::write(&p, serde_json::to_string(&negative).unwrap()).unwrap();
        let e = load_state(&p).unwrap_err();
        assert!(matches!(e, TargetError::File { .. }), "{e}");
        assert!(e.to_string().contains("radii"), "{e}");
        let text = serde_json::to_string(&canonical).unwrap();
        let theta = format!(
            "\"theta\":{}",
            serde_json::to_string(&canonical.theta).unwrap()
        );
        assert!(text.contains(&theta), "{text}");
        std::fs::write(&p, text.replace(&theta, "\"theta\":1e999")).unwrap();
        let e = load_state(&p).unwrap_err();
        assert!(matches!(e, TargetError::File { .. }), "{e}");
        assert!(e.to_string().contains("out of range"), "{e}");
    }

    #[test]
    fn a_state_file_round_trips_and_a_wrong_radius_count_is_named() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.json");
        let s = DoughShape::ellipse([0.01, 0.0], 0.1, 0.07, 0.2, 24, 0.01);
        std::fs::write(&p, serde_json::to_string(&s).unwrap()).unwrap();
        let back = parse_state(p.to_str().unwrap(), 36, 3e-4, 0.01).unwrap();
        // serde_json's float parsing is exact to the last bit or two.
        assert_eq!(back.radii.len(), 24);
        assert!(back
            .radii
            .iter()
            .zip(&s.radii)
            .all(|(a, b)| (a - b).abs() < 1e-15));
        assert_eq!(back.center, s.center);
        let e = expect_radii("start", &back, 36).unwrap_err();
        assert_eq!(e.to_string(), "state start has 24 radii, the LUT has 36");
        std::fs::write(&p, "{\"center\": [0, 0]}").unwrap();
        assert!(matches!(
            parse_state(p.to_str().unwrap(), 36, 3e-4, 0.01),
            Err(TargetError::File { .. })
        ));
    }
}
