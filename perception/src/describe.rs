//! The state descriptor of eq. 9.1/9.2 measured on the dough mask of the metric top view.
//!
//! Input: the filled mask of the one dough blob (0 outside, non-zero inside) on the top-view grid
//! of [`TopView`]. Output: a `DoughShape` with the area centroid, the angle theta of the longest
//! ray and N radii clockwise from it. Radii have sub-pixel accuracy: each is the outermost point
//! along its ray where the bilinearly interpolated mask falls through one half, the convention of
//! `hw_config::dough::ScalarGrid::outer_crossing`, searched inward from just outside the blob so a
//! ray costs a few samples instead of a march across the plate.

use hw_config::dough::{wrap_angle, DoughError, DoughShape, MAX_RADII};
use std::f64::consts::PI;

/// The metric top view: pixel (i, j) (centre at integer coordinates) looks at the plate point
/// `(x_left + (i + 0.5) res, y_top - (j + 0.5) res)`; rows go toward -y of D.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TopView {
    /// x of D at the left edge, metres.
    pub x_left: f64,
    /// y of D at the top edge, metres.
    pub y_top: f64,
    /// Metres per pixel.
    pub res: f64,
    /// Columns.
    pub nx: usize,
    /// Rows.
    pub ny: usize,
}

impl TopView {
    /// The top view covering a `width x height` plate centred on D's origin and `margin` metres
    /// of table around it.
    pub fn of_plate(width: f64, height: f64, margin: f64, res: f64) -> TopView {
        let m = (margin / res).round() * res;
        TopView {
            x_left: -0.5 * width - m,
            y_top: 0.5 * height + m,
            res,
            nx: ((width + 2.0 * m) / res).round() as usize,
            ny: ((height + 2.0 * m) / res).round() as usize,
        }
    }

    /// Plate point seen by pixel coordinates (u, v).
    pub fn to_plate(&self, u: f64, v: f64) -> [f64; 2] {
        [
            self.x_left + (u + 0.5) * self.res,
            self.y_top - (v + 0.5) * self.res,
        ]
    }

    /// Pixel coordinates of plate point (x, y).
    pub fn to_px(&self, x: f64, y: f64) -> [f64; 2] {
        [
            (x - self.x_left) / self.res - 0.5,
            (self.y_top - y) / self.res - 0.5,
        ]
    }

    /// The 3x3 map from plate coordinates (metres) to pixel coordinates, row-major.
    pub fn plate_to_px(&self) -> [[f64; 3]; 3] {
        let r = self.res;
        [
            [1.0 / r, 0.0, -self.x_left / r - 0.5],
            [0.0, -1.0 / r, self.y_top / r - 0.5],
            [0.0, 0.0, 1.0],
        ]
    }
}

/// A borrowed 8-bit single-channel mask, row-major with `stride` bytes per row.
#[derive(Debug, Clone, Copy)]
pub struct MaskView<'a> {
    /// Pixels.
    pub data: &'a [u8],
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
    /// Bytes per row.
    pub stride: usize,
}

impl MaskView<'_> {
    fn inside(&self, i: i64, j: i64) -> f64 {
        if i < 0 || j < 0 || i >= self.width as i64 || j >= self.height as i64 {
            return 0.0;
        }
        if self.data[j as usize * self.stride + i as usize] != 0 {
            1.0
        } else {
            0.0
        }
    }

    /// Bilinear interpolation of the 0/1 mask between pixel centres.
    pub fn sample(&self, u: f64, v: f64) -> f64 {
        let (i0, j0) = (u.floor(), v.floor());
        let (tx, ty) = (u - i0, v - j0);
        let (i, j) = (i0 as i64, j0 as i64);
        let a = self.inside(i, j) * (1.0 - tx) + self.inside(i + 1, j) * tx;
        let b = self.inside(i, j + 1) * (1.0 - tx) + self.inside(i + 1, j + 1) * tx;
        a * (1.0 - ty) + b * ty
    }

    /// Pixels set, and the sums of their coordinates (for the centroid).
    pub fn moments(&self) -> (f64, f64, f64) {
        let (m, su, sv, _) = self.moments_and_box();
        (m, su, sv)
    }

    /// [`MaskView::moments`] and the bounding box of the set pixels, `[i0, j0, i1, j1]`
    /// inclusive (`None` for an empty mask).
    ///
    /// Counted branch-free over column chunks short enough for 32-bit index sums, which the
    /// compiler vectorises: the sums are the same integers as a plain loop's, about twice as
    /// fast on the 0.2 Mpx box of a dough (0.15 -> 0.08 ms in the pipeline).
    fn moments_and_box(&self) -> (f64, f64, f64, Option<[usize; 4]>) {
        // A chunk's local index sum is below CHUNK^2 / 2 < 2^32.
        const CHUNK: usize = 4096;
        let (mut m, mut su, mut sv) = (0.0, 0.0, 0.0);
        let mut bbox: Option<[usize; 4]> = None;
        for j in 0..self.height {
            let row = &self.data[j * self.stride..j * self.stride + self.width];
            let (mut cnt, mut s) = (0u64, 0u64);
            for (k, chunk) in row.chunks(CHUNK).enumerate() {
                let (mut n, mut local) = (0u32, 0u32);
                for (i, &p) in (0u32..).zip(chunk) {
                    let set = (p != 0) as u32;
                    n += set;
                    local += set * i;
                }
                cnt += n as u64;
                s += local as u64 + n as u64 * (k * CHUNK) as u64;
            }
            if cnt == 0 {
                continue;
            }
            let first = row.iter().position(|&p| p != 0).unwrap_or(0);
            let last = row.iter().rposition(|&p| p != 0).unwrap_or(0);
            bbox = Some(match bbox {
                None => [first, j, last, j],
                Some(b) => [b[0].min(first), b[1], b[2].max(last), j],
            });
            m += cnt as f64;
            su += s as f64;
            sv += (cnt * j as u64) as f64;
        }
        (m, su, sv, bbox)
    }
}

/// Outermost half crossing from `c` (pixels) along direction `d` (unit, pixels), searched inward
/// from `start` pixels; returns the distance in pixels (0 when the ray never enters the blob).
///
/// `bbox` (the set pixels' box, as from [`MaskView::moments_and_box`]) lets the search skip the
/// steps where the ray is still more than a pixel outside the box: the mask samples 0 there, so
/// no crossing can be found, and the steps it starts from are the ones the full search would
/// have reached (`start` minus whole steps, exact in floating point), so the result is the same.
fn outer_crossing(
    mask: &MaskView,
    c: [f64; 2],
    d: [f64; 2],
    start: f64,
    bbox: Option<[usize; 4]>,
) -> f64 {
    const STEP: f64 = 0.25;
    let at = |t: f64| mask.sample(c[0] + t * d[0], c[1] + t * d[1]);
    let mut t = start;
    if let Some(far) = bbox.and_then(|b| exit_distance(c, d, b)) {
        // One step of margin for the rounding of `far`.
        let skip = ((start - far) / STEP).floor() - 1.0;
        if skip >= 1.0 {
            t = start - skip * STEP;
        }
    }
    let mut prev = at(t);
    while t > 0.0 {
        let tn = (t - STEP).max(0.0);
        let v = at(tn);
        if v >= 0.5 && prev < 0.5 {
            return tn + STEP.min(t - tn) * (v - 0.5) / (v - prev);
        }
        prev = v;
        t = tn;
    }
    0.0
}

/// Largest distance along the ray `c + t d` (t >= 0) at which the bilinear sample of a mask whose
/// set pixels lie in `bbox` can be non-zero: where the ray leaves the box grown by one pixel.
/// `None` when `c` is not inside that box (no skipping then).
fn exit_distance(c: [f64; 2], d: [f64; 2], bbox: [usize; 4]) -> Option<f64> {
    let lo = [bbox[0] as f64 - 1.0, bbox[1] as f64 - 1.0];
    let hi = [bbox[2] as f64 + 1.0, bbox[3] as f64 + 1.0];
    let mut far = f64::INFINITY;
    for k in 0..2 {
        if !(c[k] >= lo[k] && c[k] <= hi[k]) {
            return None;
        }
        if d[k] > 0.0 {
            far = far.min((hi[k] - c[k]) / d[k]);
        } else if d[k] < 0.0 {
            far = far.min((lo[k] - c[k]) / d[k]);
        }
    }
    far.is_finite().then_some(far)
}

/// Describes the blob of `mask` (the top view `view`) with `n` radii; `contour` is its outer
/// contour in pixel coordinates (used to bound the search and seed the longest ray).
pub fn describe(
    mask: &MaskView,
    view: &TopView,
    contour: &[[f64; 2]],
    n: usize,
    thickness: f64,
) -> Result<DoughShape, DoughError> {
    if !(3..=MAX_RADII).contains(&n) {
        return Err(DoughError::BadRadiusCount {
            got: n,
            max: MAX_RADII,
        });
    }
    let (m, su, sv, bbox) = mask.moments_and_box();
    if m <= 0.0 || contour.len() < 3 {
        return Err(DoughError::EmptyGrid);
    }
    let c = [su / m, sv / m];
    // Farthest contour point: the seed of the longest ray, and the search bound of every ray.
    let (mut far, mut seed) = (0.0f64, [1.0, 0.0]);
    for p in contour {
        let d = (p[0] - c[0]).hypot(p[1] - c[1]);
        if d > far {
            far = d;
            seed = [p[0] - c[0], p[1] - c[1]];
        }
    }
    let start = far + 2.0;
    // Plate angle a looks along pixel direction (cos a, -sin a): rows run toward -y.
    let ray = |a: f64| outer_crossing(mask, c, [a.cos(), -a.sin()], start, bbox);
    let a0 = (-seed[1]).atan2(seed[0]);
    // Refine the longest ray on a fine fan around the seed, then a parabola through the best
    // three (the outline is smooth at its extreme, the pixel contour is not).
    const FAN: i32 = 40;
    let da = 0.1f64.to_radians();
    let fan: Vec<f64> = (-FAN..=FAN).map(|j| ray(a0 + j as f64 * da)).collect();
    let (ib, _) = fan
        .iter()
        .enumerate()
        .fold((0, -1.0), |b, (i, &r)| if r > b.1 { (i, r) } else { b });
    let shift = if ib > 0 && ib + 1 < fan.len() {
        let (rm, r0, rp) = (fan[ib - 1], fan[ib], fan[ib + 1]);
        let den = rm - 2.0 * r0 + rp;
        if den < 0.0 {
            (0.5 * (rm - rp) / den).clamp(-0.5, 0.5)
        } else {
            0.0
        }
    } else {
        0.0
    };
    let theta = wrap_angle(a0 + (ib as f64 - FAN as f64 + shift) * da);
    let dt = 2.0 * PI / n as f64;
    let mut radii: Vec<f64> = (0..n)
        .map(|k| ray(theta - k as f64 * dt) * view.res)
        .collect();
    // radii[0] is the longest by convention; sampling noise may leave a neighbour a hair longer.
    let longest = radii.iter().cloned().fold(0.0, f64::max);
    radii[0] = longest;
    Ok(DoughShape {
        center: view.to_plate(c[0], c[1]),
        theta,
        radii,
        thickness,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Rasterises `s` onto the top view as a 0/255 mask (pixel centre inside).
    fn raster(s: &DoughShape, v: &TopView) -> Vec<u8> {
        raster_where(v, |p| s.contains(p))
    }

    /// The mask of the top-view pixels whose centre (in D) is `inside`.
    fn raster_where(v: &TopView, inside: impl Fn([f64; 2]) -> bool) -> Vec<u8> {
        let mut out = vec![0u8; v.nx * v.ny];
        for j in 0..v.ny {
            for i in 0..v.nx {
                if inside(v.to_plate(i as f64, j as f64)) {
                    out[j * v.nx + i] = 255;
                }
            }
        }
        out
    }

    fn contour_of(data: &[u8], v: &TopView) -> Vec<[f64; 2]> {
        let mut pts = Vec::new();
        for j in 1..v.ny - 1 {
            for i in 1..v.nx - 1 {
                let k = j * v.nx + i;
                if data[k] != 0
                    && (data[k - 1] == 0
                        || data[k + 1] == 0
                        || data[k - v.nx] == 0
                        || data[k + v.nx] == 0)
                {
                    pts.push([i as f64, j as f64]);
                }
            }
        }
        pts
    }

    /// The plain loops `moments_and_box` and the bounded search replace.
    fn reference(mask: &MaskView) -> (f64, f64, f64) {
        let (mut m, mut su, mut sv) = (0.0, 0.0, 0.0);
        for j in 0..mask.height {
            for i in 0..mask.width {
                if mask.data[j * mask.stride + i] != 0 {
                    m += 1.0;
                    su += i as f64;
                    sv += j as f64;
                }
            }
        }
        (m, su, sv)
    }

    #[test]
    fn moments_box_and_bounded_rays_match_the_plain_computation() {
        // An off-centre ellipse with a notch and a detached speck, in a strided buffer.
        let (w, h, stride) = (300usize, 200usize, 320usize);
        let mut data = vec![0u8; stride * h];
        for j in 0..h {
            for i in 0..w {
                let (x, y) = ((i as f64 - 170.0) / 90.0, (j as f64 - 95.0) / 60.0);
                if x * x + y * y < 1.0 && !(i > 200 && j.abs_diff(95) < 6) {
                    data[j * stride + i] = 255;
                }
            }
        }
        data[20 * stride + 40] = 1;
        let mask = MaskView {
            data: &data,
            width: w,
            height: h,
            stride,
        };
        let (m, su, sv, bbox) = mask.moments_and_box();
        assert_eq!((m, su, sv), reference(&mask));
        assert_eq!(bbox, Some([40, 20, 259, 154]));
        let c = [su / m, sv / m];
        for k in 0..360 {
            let a = (k as f64).to_radians();
            let d = [a.cos(), -a.sin()];
            for start in [150.0, 163.7, 211.3] {
                assert_eq!(
                    outer_crossing(&mask, c, d, start, bbox),
                    outer_crossing(&mask, c, d, start, None),
                    "ray {k} from {start}"
                );
            }
        }
        let empty = vec![0u8; stride * h];
        let none = MaskView {
            data: &empty,
            ..mask
        };
        assert_eq!(none.moments_and_box(), (0.0, 0.0, 0.0, None));
    }

    #[test]
    fn top_view_maps_are_inverse_and_match_the_matrix() {
        let v = TopView::of_plate(0.40, 0.30, 0.0, 0.0005);
        assert_eq!((v.nx, v.ny), (800, 600));
        let p = v.to_plate(12.25, 500.5);
        let q = v.to_px(p[0], p[1]);
        assert!((q[0] - 12.25).abs() < 1e-9 && (q[1] - 500.5).abs() < 1e-9);
        let m = v.plate_to_px();
        let u = m[0][0] * p[0] + m[0][1] * p[1] + m[0][2];
        let w = m[1][0] * p[0] + m[1][1] * p[1] + m[1][2];
        assert!((u - 12.25).abs() < 1e-9 && (w - 500.5).abs() < 1e-9);
    }

    #[test]
    fn a_rasterised_ellipse_is_described_with_sub_pixel_radii() {
        let v = TopView::of_plate(0.40, 0.30, 0.0, 0.0005);
        let e = DoughShape::ellipse([0.013, -0.021], 0.10, 0.07, -1.1, 36, 0.01);
        let data = raster(&e, &v);
        let mask = MaskView {
            data: &data,
            width: v.nx,
            height: v.ny,
            stride: v.nx,
        };
        let s = describe(&mask, &v, &contour_of(&data, &v), 36, 0.01).unwrap();
        assert!((s.center[0] - 0.013).abs() < 5e-5, "{:?}", s.center);
        assert!((s.center[1] + 0.021).abs() < 5e-5, "{:?}", s.center);
        let rms = ((0..36)
            .map(|k| (s.radii[k] - e.radius_at(s.ray_angle(k))).powi(2))
            .sum::<f64>()
            / 36.0)
            .sqrt();
        // A quarter of a 0.5 mm pixel.
        assert!(rms < 1.25e-4, "radius rms {rms}");
        let dth = wrap_angle(s.theta + 1.1).abs();
        assert!(dth.min(PI - dth) < 0.02, "theta {}", s.theta);
    }

    #[test]
    fn the_rays_of_a_lopsided_blob_go_clockwise_from_its_longest() {
        // Eq. 9.1: ray k points theta - k 2pi/N. The ellipses above are mirror-symmetric about
        // their long axis, so a counter-clockwise ray order would describe them just as well;
        // this blob, dented on one side of its axis only, is not.
        let v = TopView::of_plate(0.40, 0.30, 0.0, 0.0005);
        let (p0, axis) = ([0.012, -0.018], 0.7f64);
        // Radius around p0 by absolute angle: a 0.10 x 0.07 m ellipse whose end at `axis` is
        // pushed out (so that it is the one longest ray seen from the centroid, which a
        // first-harmonic egg would not be: that is a shifted circle), dented 70 degrees
        // clockwise of the axis and not counter-clockwise.
        let r_of = |psi: f64| {
            let u = wrap_angle(psi - axis);
            let dent = wrap_angle(u + 70f64.to_radians());
            let ellipse = 0.1 * 0.07 / ((0.07 * u.cos()).powi(2) + (0.1 * u.sin()).powi(2)).sqrt();
            ellipse
                * (1.0 + 0.08 * (-(u / 0.4).powi(2)).exp())
                * (1.0 - 0.2 * (-(dent / 0.35).powi(2)).exp())
        };
        let inside = |p: [f64; 2]| {
            let d = [p[0] - p0[0], p[1] - p0[1]];
            d[0].hypot(d[1]) <= r_of(d[1].atan2(d[0]))
        };
        let data = raster_where(&v, inside);
        let mask = MaskView {
            data: &data,
            width: v.nx,
            height: v.ny,
            stride: v.nx,
        };
        let s = describe(&mask, &v, &contour_of(&data, &v), 36, 0.01).unwrap();
        // The true boundary seen from the measured centroid (the centroid itself is checked by
        // the ellipse test): the outermost point inside along each direction, to a micrometre.
        let truth = |a: f64| {
            let (c, d) = (s.center, [a.cos(), a.sin()]);
            let at = |t: f64| inside([c[0] + t * d[0], c[1] + t * d[1]]);
            let mut t = 0.2;
            while !at(t) {
                t -= 1e-4;
            }
            let (mut lo, mut hi) = (t, t + 1e-4);
            while hi - lo > 1e-7 {
                let m = 0.5 * (lo + hi);
                if at(m) {
                    lo = m;
                } else {
                    hi = m;
                }
            }
            lo
        };
        let dt = 2.0 * PI / 36.0;
        let (mut worst, mut sq, mut mirror_worst) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..36 {
            let clockwise = truth(s.theta - k as f64 * dt);
            let mirrored = truth(s.theta + k as f64 * dt);
            worst = worst.max((s.radii[k] - clockwise).abs());
            sq += (s.radii[k] - clockwise).powi(2);
            mirror_worst = mirror_worst.max((s.radii[k] - mirrored).abs());
        }
        let rms = (sq / 36.0).sqrt();
        eprintln!(
            "lopsided blob: rms {rms:.2e} m, worst ray {worst:.2e} m, mirrored {mirror_worst:.2e} m"
        );
        // Sub-pixel (0.5 mm pixels): under half a pixel rms (the dent's flanks are steeper than
        // an ellipse's, so a little above the ellipse's quarter), a pixel on every ray; the
        // mirrored reading is centimetres off (the dent is about 15 mm deep).
        assert!(rms < 2.5e-4, "radius rms {rms}");
        assert!(worst < 5e-4, "worst ray error {worst}");
        assert!(
            mirror_worst > 0.005,
            "mirrored reading within {mirror_worst}"
        );
        // The longest ray is on the pushed-out end (the dent moves the centroid a little).
        assert!(wrap_angle(s.theta - axis).abs() < 0.05, "theta {}", s.theta);
    }

    #[test]
    fn an_empty_mask_is_an_error_not_a_state() {
        let v = TopView::of_plate(0.04, 0.03, 0.0, 0.001);
        let data = vec![0u8; v.nx * v.ny];
        let mask = MaskView {
            data: &data,
            width: v.nx,
            height: v.ny,
            stride: v.nx,
        };
        assert!(describe(&mask, &v, &[], 36, 0.0).is_err());
        assert!(describe(&mask, &v, &[[0.0, 0.0]; 3], 2, 0.0).is_err());
    }
}
