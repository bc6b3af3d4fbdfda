//! PNG figures of a transition (like the chapter's Fig. 9.15 and 9.17): top and side views of
//! the particles before and after a pass, the pin's path and the described state's boundary.
//!
//! One image, four panels: top view before | top view after (over) side view before | side view
//! after. Top views colour particles by height; side views look along the pin's axis so the
//! sheet's thickness and the pin at its lowest height are visible.

use std::io::BufWriter;
use std::path::Path;

use hw_config::dough::DoughShape;
use nalgebra::Vector3;

use crate::transition::TransitionOutcome;

type V3 = Vector3<f64>;

/// Errors writing a figure.
#[derive(Debug, thiserror::Error)]
pub enum FigureError {
    /// File error.
    #[error("figure {path}: {source}")]
    Io {
        /// File.
        path: String,
        /// Cause.
        source: std::io::Error,
    },
    /// PNG encoder error.
    #[error("figure {path}: {message}")]
    Png {
        /// File.
        path: String,
        /// Cause.
        message: String,
    },
}

struct Canvas {
    w: usize,
    h: usize,
    rgb: Vec<u8>,
}

impl Canvas {
    fn new(w: usize, h: usize) -> Self {
        Canvas {
            w,
            h,
            rgb: vec![255; w * h * 3],
        }
    }
    fn put(&mut self, x: i64, y: i64, c: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as usize) < self.w && (y as usize) < self.h {
            let i = (y as usize * self.w + x as usize) * 3;
            self.rgb[i..i + 3].copy_from_slice(&c);
        }
    }
    fn disk(&mut self, x: f64, y: f64, r: f64, c: [u8; 3]) {
        let ri = r.ceil() as i64;
        for dy in -ri..=ri {
            for dx in -ri..=ri {
                if ((dx * dx + dy * dy) as f64) <= r * r {
                    self.put(x as i64 + dx, y as i64 + dy, c);
                }
            }
        }
    }
    fn line(&mut self, a: [f64; 2], b: [f64; 2], c: [u8; 3]) {
        let n = ((b[0] - a[0]).abs().max((b[1] - a[1]).abs()).ceil() as usize).max(1);
        for k in 0..=n {
            let t = k as f64 / n as f64;
            self.put(
                (a[0] + t * (b[0] - a[0])) as i64,
                (a[1] + t * (b[1] - a[1])) as i64,
                c,
            );
        }
    }
}

/// Blue ramp by height (the dough is blue on the plate, DESIGN.md section 6): dark low, light high.
fn height_colour(z: f64, zmax: f64) -> [u8; 3] {
    let t = (z / zmax.max(1e-9)).clamp(0.0, 1.0);
    [
        (20.0 + 140.0 * t) as u8,
        (40.0 + 150.0 * t) as u8,
        (140.0 + 115.0 * t) as u8,
    ]
}

/// Writes the four-panel figure of `out` to `path` (PNG), `px_per_m` pixels per metre.
pub fn write_transition_figure(
    out: &TransitionOutcome,
    path: &Path,
    px_per_m: f64,
) -> Result<(), FigureError> {
    let all = out.before.iter().chain(&out.after);
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    let mut zmax: f64 = 0.0;
    for p in all {
        lo = [lo[0].min(p.x), lo[1].min(p.y)];
        hi = [hi[0].max(p.x), hi[1].max(p.y)];
        zmax = zmax.max(p.z);
    }
    for q in out.pin_path {
        lo = [lo[0].min(q[0]), lo[1].min(q[1])];
        hi = [hi[0].max(q[0]), hi[1].max(q[1])];
    }
    let pad = 0.02;
    let (wx, wy) = (hi[0] - lo[0] + 2.0 * pad, hi[1] - lo[1] + 2.0 * pad);
    let zspan = (out.pin[1] + out.pin[0]).max(zmax) + pad;
    let pw = (wx * px_per_m).ceil() as usize;
    let ph = (wy * px_per_m).ceil() as usize;
    let sh = (zspan * px_per_m).ceil() as usize;
    let gap = 8;
    let mut c = Canvas::new(2 * pw + gap, ph + sh + gap);
    let dot = (0.5 * out_spacing(out) * px_per_m).max(1.0);
    let dir = {
        let d = [
            out.pin_path[1][0] - out.pin_path[0][0],
            out.pin_path[1][1] - out.pin_path[0][1],
        ];
        let n = d[0].hypot(d[1]).max(1e-12);
        [d[0] / n, d[1] / n]
    };
    for (panel, (pts, state)) in [(&out.before, &out.start), (&out.after, &out.result)]
        .into_iter()
        .enumerate()
    {
        let ox = (panel * (pw + gap)) as f64;
        let to_px = |x: f64, y: f64| {
            [
                ox + (x - lo[0] + pad) * px_per_m,
                (hi[1] + pad - y) * px_per_m,
            ]
        };
        let mut sorted: Vec<&V3> = pts.iter().collect();
        sorted.sort_by(|a, b| a.z.total_cmp(&b.z));
        for p in &sorted {
            let q = to_px(p.x, p.y);
            c.disk(q[0], q[1], dot, height_colour(p.z, zmax));
        }
        draw_state(&mut c, state, &to_px, [220, 30, 30]);
        let a = to_px(out.pin_path[0][0], out.pin_path[0][1]);
        let b = to_px(out.pin_path[1][0], out.pin_path[1][1]);
        c.line(a, b, [120, 120, 120]);
        // Side view along the pin axis: horizontal is the travel coordinate from the centroid.
        let oy = (ph + gap) as f64;
        let span = wx.max(wy);
        let side = |t: f64, z: f64| {
            [
                ox + (t / span + 0.5) * pw as f64,
                oy + (zspan - z) * px_per_m,
            ]
        };
        let c0 = out.start.center;
        let proj = |p: &V3| (p.x - c0[0]) * dir[0] + (p.y - c0[1]) * dir[1];
        let depth = |p: &V3| -(p.x - c0[0]) * dir[1] + (p.y - c0[1]) * dir[0];
        let mut by_depth: Vec<&V3> = pts.iter().collect();
        by_depth.sort_by(|a, b| depth(a).total_cmp(&depth(b)));
        for p in by_depth {
            let q = side(proj(p), p.z);
            c.disk(q[0], q[1], dot, height_colour(p.z, zmax));
        }
        // The plate line and the pin at the start (before) or the end (after) of the pass.
        c.line(side(-0.5 * span, 0.0), side(0.5 * span, 0.0), [0, 0, 0]);
        let end = out.pin_path[panel.min(1)];
        let pt = proj(&V3::new(end[0], end[1], 0.0));
        let pc = side(pt, out.pin[1]);
        let pr = out.pin[0] * px_per_m;
        for k in 0..360 {
            let a = (k as f64).to_radians();
            c.put(
                (pc[0] + pr * a.cos()) as i64,
                (pc[1] + pr * a.sin()) as i64,
                [90, 90, 90],
            );
        }
    }
    write_png(&c, path)
}

fn out_spacing(out: &TransitionOutcome) -> f64 {
    // Typical particle spacing: the cube root of the volume per particle.
    let v = out.start.area() * out.start.thickness / out.particles.max(1) as f64;
    v.cbrt()
}

fn draw_state(c: &mut Canvas, s: &DoughShape, to_px: &dyn Fn(f64, f64) -> [f64; 2], col: [u8; 3]) {
    let b = s.boundary();
    for k in 0..b.len() {
        let p = to_px(b[k][0], b[k][1]);
        let q = to_px(b[(k + 1) % b.len()][0], b[(k + 1) % b.len()][1]);
        c.line(p, q, col);
    }
    let o = to_px(s.center[0], s.center[1]);
    let t = s.ray_tip(0);
    c.line(o, to_px(t[0], t[1]), col);
}

fn write_png(c: &Canvas, path: &Path) -> Result<(), FigureError> {
    let ps = path.display().to_string();
    let f = std::fs::File::create(path).map_err(|source| FigureError::Io {
        path: ps.clone(),
        source,
    })?;
    let mut enc = png::Encoder::new(BufWriter::new(f), c.w as u32, c.h as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(|e| FigureError::Png {
        path: ps.clone(),
        message: e.to_string(),
    })?;
    w.write_image_data(&c.rgb).map_err(|e| FigureError::Png {
        path: ps,
        message: e.to_string(),
    })
}
