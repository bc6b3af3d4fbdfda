//! Plate, marker, colour, camera and default-dough geometry (DESIGN.md section 6).
//!
//! Perception, the renderer of the simulated camera, the planner's occupancy grid and the SPH
//! simulator all read these values; the defaults below are the DESIGN.md contract and another
//! plate is one TOML file away ([`PlateConfig::from_toml_str`]).

use serde::{Deserialize, Serialize};

/// One ArUco marker on the plate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Marker {
    /// ArUco id in the dictionary.
    pub id: u32,
    /// Centre in the plate frame D, metres.
    pub center: [f64; 2],
}

/// An HSV range in OpenCV's 8-bit convention (H in 0..180, S and V in 0..256).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HsvRange {
    /// Lower bound (inclusive).
    pub low: [u8; 3],
    /// Upper bound (inclusive).
    pub high: [u8; 3],
}

/// The plate, its markers and the colours on it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PlateConfig {
    /// Side along x of D, metres.
    pub width: f64,
    /// Side along y of D, metres.
    pub height: f64,
    /// ArUco dictionary name (OpenCV's predefined dictionaries).
    pub marker_dictionary: String,
    /// Marker side, metres. Markers are axis-aligned with D, top edge toward +y.
    pub marker_size: f64,
    /// The corner markers.
    pub markers: Vec<Marker>,
    /// Plate colour, 8-bit RGB (for the renderer).
    pub plate_rgb: [u8; 3],
    /// Dough colour, 8-bit RGB (for the renderer).
    pub dough_rgb: [u8; 3],
    /// Dough segmentation range (perception).
    pub dough_hsv: HsvRange,
    /// Top-view resolution used by perception, metres per pixel.
    pub top_view_resolution: f64,
    /// Margin around the marker squares treated as "plate edge" by perception, metres.
    pub edge_margin: f64,
}

impl Default for PlateConfig {
    fn default() -> Self {
        PlateConfig {
            width: 0.40,
            height: 0.30,
            marker_dictionary: "DICT_4X4_50".into(),
            marker_size: 0.04,
            markers: vec![
                Marker {
                    id: 0,
                    center: [-0.17, 0.12],
                },
                Marker {
                    id: 1,
                    center: [0.17, 0.12],
                },
                Marker {
                    id: 2,
                    center: [0.17, -0.12],
                },
                Marker {
                    id: 3,
                    center: [-0.17, -0.12],
                },
            ],
            plate_rgb: [245, 245, 240],
            dough_rgb: [40, 80, 200],
            dough_hsv: HsvRange {
                low: [95, 80, 40],
                high: [135, 255, 255],
            },
            top_view_resolution: 0.0005,
            edge_margin: 0.003,
        }
    }
}

impl PlateConfig {
    /// Parses a plate file; unknown keys are refused so that a typo is not silently a default.
    pub fn from_toml_str(s: &str) -> Result<Self, toml::de::Error> {
        toml::from_str(s)
    }

    /// What is wrong with the plate, as (table, key, message) with the table `plate` or
    /// `plate.dough_hsv`: sizes that are not positive lengths, markers off the plate or sharing
    /// an id, a segmentation range that selects nothing. Perception and the renderer trust these
    /// values; a negative marker size, say, gives a state off by millimetres instead of an error.
    /// The hardware map's validation and [`PlateConfig::load`] both report them.
    pub fn problems(&self) -> Vec<(&'static str, &'static str, String)> {
        let mut out = Vec::new();
        let positive = |v: f64| v.is_finite() && v > 0.0;
        for (key, v) in [
            ("width", self.width),
            ("height", self.height),
            ("marker_size", self.marker_size),
            ("top_view_resolution", self.top_view_resolution),
        ] {
            if !positive(v) {
                out.push((
                    "plate",
                    key,
                    format!("must be positive and finite, not {v}"),
                ));
            }
        }
        if !(self.edge_margin.is_finite() && self.edge_margin >= 0.0) {
            out.push((
                "plate",
                "edge_margin",
                format!("must be a finite length >= 0 m, not {}", self.edge_margin),
            ));
        }
        if self.markers.is_empty() {
            out.push(("plate", "markers", "lists no marker".to_string()));
        }
        for (i, m) in self.markers.iter().enumerate() {
            if self.markers[..i].iter().any(|o| o.id == m.id) {
                out.push((
                    "plate",
                    "markers",
                    format!(
                        "marker id {} appears twice: the plate corners would be ambiguous",
                        m.id
                    ),
                ));
            }
        }
        if positive(self.width) && positive(self.height) && positive(self.marker_size) {
            let (hx, hy, h) = (0.5 * self.width, 0.5 * self.height, 0.5 * self.marker_size);
            for m in &self.markers {
                let [x, y] = m.center;
                let inside = x.is_finite()
                    && y.is_finite()
                    && x.abs() + h <= hx + 1e-12
                    && y.abs() + h <= hy + 1e-12;
                if !inside {
                    out.push((
                        "plate",
                        "markers",
                        format!(
                            "marker {} at {:?} (side {} m) is not on the {} x {} m plate",
                            m.id, m.center, self.marker_size, self.width, self.height
                        ),
                    ));
                }
            }
        }
        let hsv = &self.dough_hsv;
        if (0..3).any(|c| hsv.low[c] > hsv.high[c]) || hsv.high[0] > 180 {
            out.push((
                "plate.dough_hsv",
                "low",
                format!(
                    "needs low <= high in every channel and H <= 180 (OpenCV), not low {:?} \
                     high {:?}",
                    hsv.low, hsv.high
                ),
            ));
        }
        out
    }

    /// Reads and validates a plate file (the `[plate]` table of a hardware map on its own, e.g.
    /// `hw_config/config/plate.toml`). Every error is one line naming the file, the line and the
    /// key.
    pub fn load(path: &std::path::Path) -> Result<Self, crate::error::ConfigError> {
        use crate::error::{toml_error, ConfigError};
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let origin = path.display().to_string();
        let plate: PlateConfig =
            toml::from_str(&text).map_err(|e: toml::de::Error| toml_error(&origin, &text, &e))?;
        let problems = plate.problems();
        if let Some((table, key, message)) = problems.first() {
            // The first line that sets the key, else none (a key left out cannot be: every field
            // is required).
            let line = text
                .lines()
                .position(|l| l.split('=').next().map(str::trim) == Some(*key))
                .map(|i| i + 1);
            return Err(ConfigError::Invalid {
                origin,
                line,
                entry: format!("{table}.{key}"),
                message: message.clone(),
                others: problems.len() - 1,
            });
        }
        Ok(plate)
    }

    /// The four corners (D) of marker `m`, in ArUco order: top-left, top-right, bottom-right,
    /// bottom-left with "top" toward +y.
    pub fn marker_corners(&self, m: &Marker) -> [[f64; 2]; 4] {
        let h = 0.5 * self.marker_size;
        let [x, y] = m.center;
        [
            [x - h, y + h],
            [x + h, y + h],
            [x + h, y - h],
            [x - h, y - h],
        ]
    }
}

/// The head camera: pinhole intrinsics and its pose over the plate.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraConfig {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// fx, fy, cx, cy in pixels.
    pub intrinsics: [f64; 4],
    /// Camera position in D, metres (simulation and the nominal mounting).
    pub position_in_plate: [f64; 3],
    /// Point in D the optical axis goes through.
    pub look_at_in_plate: [f64; 3],
    /// Depth noise, standard deviation in metres (renderer).
    pub depth_noise: f64,
    /// Frames per second.
    pub fps: f64,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            width: 1280,
            height: 960,
            // About 62 degrees horizontal field of view.
            intrinsics: [1060.0, 1060.0, 640.0, 480.0],
            // The head camera sits behind and above the plate looking down at it, tilted.
            position_in_plate: [0.0, -0.32, 0.55],
            look_at_in_plate: [0.0, 0.0, 0.0],
            depth_noise: 0.0005,
            fps: 15.0,
        }
    }
}

/// The default dough (DESIGN.md section 6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DoughConfig {
    /// Volume, m^3 (300 cm^3).
    pub volume: f64,
    /// Density, kg/m^3.
    pub density: f64,
    /// Number of radii N of a state.
    pub n_radii: usize,
    /// Lowest rolling-pin height, metres.
    pub min_pin_height: f64,
}

impl Default for DoughConfig {
    fn default() -> Self {
        DoughConfig {
            volume: 300e-6,
            density: 1276.0,
            n_radii: crate::dough::DEFAULT_RADII,
            min_pin_height: 0.008,
        }
    }
}

impl DoughConfig {
    /// Radius of the default ball.
    pub fn ball_radius(&self) -> f64 {
        (3.0 * self.volume / (4.0 * std::f64::consts::PI)).cbrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_design_contract() {
        let p = PlateConfig::default();
        assert_eq!(p.markers.len(), 4);
        assert_eq!(p.markers[2].center, [0.17, -0.12]);
        let c = p.marker_corners(&p.markers[0]);
        assert!((c[0][0] + 0.19).abs() < 1e-12 && (c[0][1] - 0.14).abs() < 1e-12);
        let d = DoughConfig::default();
        assert!((d.ball_radius() - 0.0415).abs() < 2e-4);
    }

    fn load_text(text: &str) -> Result<PlateConfig, crate::error::ConfigError> {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("plate.toml");
        std::fs::write(&p, text).unwrap();
        PlateConfig::load(&p)
    }

    #[test]
    fn the_shipped_plate_file_is_the_default_plate() {
        let p = PlateConfig::load(
            &std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("config/plate.toml"),
        )
        .unwrap();
        assert_eq!(p, PlateConfig::default());
    }

    #[test]
    fn a_plate_file_with_a_bad_value_is_refused_on_one_line_naming_its_key_and_line() {
        let good = toml::to_string(&PlateConfig::default()).unwrap();
        let line_of = |key: &str| {
            good.lines()
                .position(|l| l.split('=').next().map(str::trim) == Some(key))
                .unwrap()
                + 1
        };
        for (key, from, to, says) in [
            (
                "marker_size",
                "marker_size = 0.04",
                "marker_size = -0.04",
                "positive",
            ),
            (
                "marker_size",
                "marker_size = 0.04",
                "marker_size = 0.0",
                "positive",
            ),
            (
                "marker_size",
                "marker_size = 0.04",
                "marker_size = nan",
                "positive",
            ),
            ("width", "width = 0.4", "width = inf", "positive"),
            (
                "edge_margin",
                "edge_margin = 0.003",
                "edge_margin = -1.0",
                ">= 0",
            ),
            (
                "top_view_resolution",
                "top_view_resolution = 0.0005",
                "top_view_resolution = 0.0",
                "positive",
            ),
        ] {
            assert!(good.contains(from), "{from} not in\n{good}");
            let text = good.replace(from, to);
            let e = load_text(&text).unwrap_err().to_string();
            let want = format!(":{}: plate.{key}: ", line_of(key));
            assert!(e.contains(&want) && e.contains(says), "{to}: {e}");
            assert_eq!(e.lines().count(), 1, "{e}");
        }
        // Markers: off the plate, twice the same id.
        let off = good.replacen("center = [0.17, 0.12]", "center = [0.19, 0.12]", 1);
        assert_ne!(off, good);
        let e = load_text(&off).unwrap_err().to_string();
        assert!(
            e.contains("plate.markers") && e.contains("is not on the"),
            "{e}"
        );
        let twice = good.replacen("id = 1", "id = 0", 1);
        assert_ne!(twice, good);
        let e = load_text(&twice).unwrap_err().to_string();
        assert!(e.contains("appears twice"), "{e}");
        // A segmentation range that selects nothing.
        let mut p = PlateConfig::default();
        p.dough_hsv.low[1] = 255;
        p.dough_hsv.high[1] = 10;
        let e = load_text(&toml::to_string(&p).unwrap())
            .unwrap_err()
            .to_string();
        assert!(e.contains("plate.dough_hsv.low"), "{e}");
        // Malformed TOML: one line with the line number, not the parser's caret drawing.
        let e = load_text("width = 0.4\nheight = = 3\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("plate.toml:2: "), "{e}");
        assert_eq!(e.lines().count(), 1, "{e}");
        let e = PlateConfig::load(std::path::Path::new("/nonexistent/plate.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("cannot read /nonexistent/plate.toml"), "{e}");
        assert!(load_text(&good).is_ok());
    }

    #[test]
    fn a_plate_file_with_a_typo_is_refused() {
        let mut s = toml::to_string(&PlateConfig::default()).unwrap();
        assert!(PlateConfig::from_toml_str(&s).is_ok());
        s = s.replace("marker_size", "marker_sise");
        let e = PlateConfig::from_toml_str(&s).unwrap_err().to_string();
        assert!(e.contains("marker_sise"), "{e}");
    }
}
