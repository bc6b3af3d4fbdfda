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

    #[test]
    fn a_plate_file_with_a_typo_is_refused() {
        let mut s = toml::to_string(&PlateConfig::default()).unwrap();
        assert!(PlateConfig::from_toml_str(&s).is_ok());
        s = s.replace("marker_size", "marker_sise");
        let e = PlateConfig::from_toml_str(&s).unwrap_err().to_string();
        assert!(e.contains("marker_sise"), "{e}");
    }
}
