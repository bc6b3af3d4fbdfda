//! The `perception` binary's command line: a bad value is refused with one line naming the
//! option or file and exit code 1 (not a panic), before the source is opened (the image here does
//! not exist, so a value that is accepted gets as far as the image's error instead). Checked: a
//! `--rate` without a usable frame period (zero, negative, NaN, infinite, or so small that
//! 1/rate overflows), `--intrinsics` that are not four finite numbers with fx, fy > 0, a
//! `--plate` file that is missing, unreadable or not a usable plate, and a `--bins` count that no
//! state holds.

use opencv::prelude::*;
use std::path::{Path, PathBuf};
use std::process::Command;

const NO_IMAGE: &str = "/nonexistent/perception_cli_test.png";

/// Runs `perception` on the missing image with `extra` options; returns its exit code and stderr.
fn run(extra: &[&str]) -> (Option<i32>, String) {
    let prefix = format!("test/perception_cli/{}/", std::process::id());
    let mut args = vec![
        "--source".to_string(),
        format!("file:{NO_IMAGE}"),
        "--max-frames".into(),
        "1".into(),
        "--prefix".into(),
        prefix,
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let out = Command::new(env!("CARGO_BIN_EXE_perception"))
        .args(&args)
        .output()
        .unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// Runs `perception` with `extra` and checks that it was refused the way a bad value must be:
/// exit code 1 (101 would be a panic), one line, no panic message. Returns that line.
fn refused(extra: &[&str]) -> String {
    let (code, stderr) = run(extra);
    assert_eq!(code, Some(1), "{extra:?}: {stderr}");
    assert_eq!(stderr.lines().count(), 1, "{extra:?}: {stderr}");
    assert!(!stderr.contains("panicked"), "{extra:?}: {stderr}");
    stderr.trim_end().to_owned()
}

/// A fresh directory for this test's files (removed first: a previous run's are stale).
fn scratch(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("perception_cli_{name}_{}", std::process::id()));
    std::fs::remove_dir_all(&d).ok();
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn path_str(p: &Path) -> &str {
    p.to_str().unwrap()
}

/// The default plate of `hw_config` written out as a plate file, then changed by `edit`.
fn plate_toml(edit: impl Fn(&str) -> String) -> String {
    edit(
        r#"width = 0.40
height = 0.30
marker_dictionary = "DICT_4X4_50"
marker_size = 0.04
plate_rgb = [245, 245, 240]
dough_rgb = [40, 80, 200]
top_view_resolution = 0.0005
edge_margin = 0.003
markers = [
    { id = 0, center = [-0.17, 0.12] },
    { id = 1, center = [0.17, 0.12] },
    { id = 2, center = [0.17, -0.12] },
    { id = 3, center = [-0.17, -0.12] },
]

[dough_hsv]
low = [95, 80, 40]
high = [135, 255, 255]
"#,
    )
}

#[test]
fn a_rate_without_a_usable_period_is_refused_in_one_line() {
    for bad in ["0", "-5", "nan", "inf", "5e-324", "1e-300"] {
        let line = refused(&[&format!("--rate={bad}")]);
        assert!(
            line.starts_with("perception: --rate must be a finite frame rate"),
            "--rate={bad}: {line}"
        );
    }
}

#[test]
fn intrinsics_that_are_not_four_finite_numbers_with_fx_fy_above_zero_are_refused_in_one_line() {
    for (bad, why) in [
        ("", "is not four numbers fx,fy,cx,cy"),
        ("1060,1060,640,x", "is not four numbers fx,fy,cx,cy"),
        ("1060 1060 640 480", "is not four numbers fx,fy,cx,cy"),
        (
            "1060,1060,640",
            "must be four finite numbers fx,fy,cx,cy with fx, fy > 0",
        ),
        (
            "1060,1060,640,480,0",
            "must be four finite numbers fx,fy,cx,cy with fx, fy > 0",
        ),
        (
            "nan,1060,640,480",
            "must be four finite numbers fx,fy,cx,cy with fx, fy > 0",
        ),
        (
            "1060,1060,640,inf",
            "must be four finite numbers fx,fy,cx,cy with fx, fy > 0",
        ),
        (
            "0,1060,640,480",
            "must be four finite numbers fx,fy,cx,cy with fx, fy > 0",
        ),
        (
            "1060,-1060,640,480",
            "must be four finite numbers fx,fy,cx,cy with fx, fy > 0",
        ),
    ] {
        let line = refused(&[&format!("--intrinsics={bad}")]);
        assert_eq!(line, format!("perception: --intrinsics `{bad}` {why}"));
    }
    // Sound intrinsics pass: the run gets as far as the missing image, which is what it names.
    let line = refused(&["--intrinsics=1060,1060,640,480"]);
    assert!(!line.contains("--intrinsics"), "{line}");
    assert!(line.contains(NO_IMAGE), "{line}");
}

#[test]
fn a_plate_file_that_is_missing_unreadable_or_not_a_usable_plate_is_refused_in_one_line() {
    let d = scratch("plate");
    let file = |name: &str, text: String| {
        let p = d.join(name);
        std::fs::write(&p, text).unwrap();
        p
    };
    let good = file("good.toml", plate_toml(str::to_owned));
    // The file written here is a plate: it gets as far as the missing image.
    let line = refused(&["--plate", path_str(&good)]);
    assert!(!line.contains("plate") && line.contains(NO_IMAGE), "{line}");

    let missing = d.join("missing.toml");
    let line = refused(&["--plate", path_str(&missing)]);
    assert!(
        line.starts_with(&format!("perception: cannot read {}: ", missing.display())),
        "{line}"
    );
    // A directory exists but cannot be read as a file.
    let line = refused(&["--plate", path_str(&d)]);
    assert!(
        line.starts_with(&format!("perception: cannot read {}: ", d.display())),
        "{line}"
    );

    // Not TOML, a misspelt key (refused, not silently the default), a wrong type, a value no
    // plate has: each named by the file, its line and what was found there (the parser's own
    // message spans several lines).
    let line_of = |text: &str, key: &str| {
        text.lines()
            .position(|l| l.split('=').next().map(str::trim) == Some(key))
            .unwrap()
            + 1
    };
    let typo = plate_toml(|s| s.replace("height = 0.30", "hieght = 0.30"));
    let wide = plate_toml(|s| s.replace("width = 0.40", "width = \"wide\""));
    let zero = plate_toml(|s| s.replace("top_view_resolution = 0.0005", "top_view_resolution = 0"));
    let negative = plate_toml(|s| s.replace("marker_size = 0.04", "marker_size = -0.04"));
    for (name, line, text, found) in [
        ("syntax.toml", 1, "width = = 0.4\n".to_owned(), "extra `=`"),
        (
            "typo.toml",
            line_of(&typo, "hieght"),
            typo.clone(),
            "unknown field `hieght`",
        ),
        (
            "type.toml",
            line_of(&wide, "width"),
            wide.clone(),
            "invalid type: string \"wide\", expected f64",
        ),
        (
            "resolution.toml",
            line_of(&zero, "top_view_resolution"),
            zero.clone(),
            "plate.top_view_resolution: must be positive",
        ),
        (
            "marker.toml",
            line_of(&negative, "marker_size"),
            negative.clone(),
            "plate.marker_size: must be positive",
        ),
    ] {
        let p = file(name, text);
        let got = refused(&["--plate", path_str(&p)]);
        assert!(
            got.starts_with(&format!("perception: {}:{line}: ", p.display())),
            "{name}: {got}"
        );
        assert!(got.contains(found), "{name}: {got}");
    }

    // A plate the pipeline cannot use: an unknown dictionary.
    let p = file(
        "dictionary.toml",
        plate_toml(|s| s.replace("DICT_4X4_50", "DICT_NOPE")),
    );
    let line = refused(&["--plate", path_str(&p)]);
    assert!(line.contains("`DICT_NOPE` is not supported"), "{line}");
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_map_that_is_missing_or_invalid_is_refused_in_one_line_naming_it() {
    let d = scratch("map");
    let missing = d.join("missing.toml");
    let line = refused(&["--map", path_str(&missing)]);
    assert!(
        line.contains(&format!("cannot read {}", missing.display())),
        "{line}"
    );
    let bad = d.join("bad.toml");
    std::fs::write(
        &bad,
        hw_config::map::HardwareMap::default_map()
            .to_toml_string()
            .replacen("marker_size = 0.04", "marker_size = -0.04", 1),
    )
    .unwrap();
    let line = refused(&["--map", path_str(&bad)]);
    assert!(
        line.contains(&format!("{}:", bad.display())) && line.contains("plate.marker_size"),
        "{line}"
    );
    std::fs::remove_dir_all(&d).ok();
}

#[test]
fn a_bins_count_that_no_state_holds_is_refused_in_one_line() {
    let max = hw_config::dough::MAX_RADII;
    for bad in [0, 2, max + 1] {
        let line = refused(&["--bins", &bad.to_string()]);
        assert!(
            line.contains(&format!("{bad} radii requested, a state has 3 to {max}")),
            "--bins {bad}: {line}"
        );
    }
    // The bounds themselves are states: the run gets as far as the missing image.
    for good in [3, max] {
        let line = refused(&["--bins", &good.to_string()]);
        assert!(line.contains(NO_IMAGE), "--bins {good}: {line}");
    }
}

#[test]
fn a_malformed_command_line_is_one_line_with_exit_code_2() {
    let (code, stderr) = run(&["--frame-rate", "5"]);
    assert_eq!(code, Some(2), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.starts_with("perception: ") && stderr.contains("--frame-rate"),
        "{stderr}"
    );
}

#[test]
fn a_truncated_png_is_one_line_naming_the_file_without_libpngs_own() {
    let d = scratch("truncated");
    // A whole PNG as OpenCV writes it, then cut inside its IDAT chunk (IEND is the last 12
    // bytes).
    let m = opencv::core::Mat::new_rows_cols_with_default(
        30,
        40,
        opencv::core::CV_8UC3,
        opencv::core::Scalar::new(40.0, 80.0, 200.0, 0.0),
    )
    .unwrap();
    let mut png = opencv::core::Vector::<u8>::new();
    assert!(
        opencv::imgcodecs::imencode(".png", &m, &mut png, &opencv::core::Vector::new()).unwrap()
    );
    let png = png.to_vec();
    let img = d.join("cut.png");
    std::fs::write(&img, &png[..png.len() - 20]).unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_perception"))
        .args(["--source", &format!("file:{}", path_str(&img))])
        .args(["--max-frames", "1", "--prefix"])
        .arg(format!("test/perception_cli_cut/{}/", std::process::id()))
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert_eq!(stderr.lines().count(), 1, "{stderr}");
    assert!(
        stderr.contains(path_str(&img)) && stderr.contains("truncated PNG: chunk IDAT"),
        "{stderr}"
    );
    assert!(!stderr.contains("libpng"), "{stderr}");
    std::fs::remove_dir_all(&d).ok();
}
