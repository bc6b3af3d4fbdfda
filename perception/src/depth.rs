//! Thickness from the depth image: the plate plane fitted to depth on bare plate pixels, the dough
//! height measured above it on the dough's top face.
//!
//! Both are done in camera coordinates on points back-projected from depth, so the result does not
//! depend on the homography's scale or the camera pose (those only choose which pixels to read).
//! The plane is a total-least-squares fit refitted once without outliers beyond 3 robust sigmas
//! (sensor dropouts, a stray crumb); the height is the interquartile mean over the top face, robust
//! to the few pixels of wall or plate that a slightly-off outline lets in, and (unlike the median
//! of millimetre readings) not stuck on whole millimetre steps.

use nalgebra::{Matrix3, SymmetricEigen, Vector3};

/// Pinhole intrinsics fx, fy, cx, cy in pixels.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pinhole {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
}

impl Pinhole {
    /// From `[fx, fy, cx, cy]`.
    pub fn new(k: [f64; 4]) -> Pinhole {
        Pinhole {
            fx: k[0],
            fy: k[1],
            cx: k[2],
            cy: k[3],
        }
    }

    /// Camera-frame point at pixel (u, v) with depth `z` along the optical axis.
    pub fn backproject(&self, u: f64, v: f64, z: f64) -> Vector3<f64> {
        Vector3::new((u - self.cx) / self.fx * z, (v - self.cy) / self.fy * z, z)
    }
}

/// A depth image in millimetres (0 = no reading), row-major.
#[derive(Debug, Clone, Copy)]
pub struct DepthView<'a> {
    /// Samples.
    pub mm: &'a [u16],
    /// Columns.
    pub width: usize,
    /// Rows.
    pub height: usize,
}

impl DepthView<'_> {
    /// Depth in metres at the pixel nearest to (u, v), `None` outside or without a reading.
    pub fn at(&self, u: f64, v: f64) -> Option<f64> {
        // Rounding to the nearest pixel without a libm call per lookup: past -0.5 the truncation
        // of x + 0.5 is the nearest integer (ties up, as `round` does for non-negative x).
        if !(u > -0.5 && v > -0.5) {
            return None;
        }
        let (i, j) = ((u + 0.5) as usize, (v + 0.5) as usize);
        if i >= self.width || j >= self.height {
            return None;
        }
        match self.mm[j * self.width + i] {
            0 => None,
            d => Some(d as f64 * 1e-3),
        }
    }
}

/// A plane `normal . X = offset` in camera coordinates, the normal pointing toward the camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal.
    pub normal: Vector3<f64>,
    /// Offset.
    pub offset: f64,
}

impl Plane {
    /// Signed distance of `p`, positive on the camera's side.
    pub fn height(&self, p: &Vector3<f64>) -> f64 {
        self.normal.dot(p) - self.offset
    }
}

fn tls_plane(points: &[Vector3<f64>]) -> Option<Plane> {
    if points.len() < 3 {
        return None;
    }
    let n = points.len() as f64;
    let c = points.iter().fold(Vector3::zeros(), |a, p| a + p) / n;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p - c;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov);
    let (imin, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .fold(
            (0, f64::INFINITY),
            |b, (i, &v)| if v < b.1 { (i, v) } else { b },
        );
    let mut normal: Vector3<f64> = eig.eigenvectors.column(imin).into();
    // Toward the camera (the origin): the origin's signed distance must be positive.
    if normal.dot(&c) > 0.0 {
        normal = -normal;
    }
    let offset = normal.dot(&c);
    (normal.norm() > 0.5 && offset.is_finite()).then_some(Plane { normal, offset })
}

/// Median of `v` (reorders it); NaN for an empty slice.
pub fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, |a, b| a.total_cmp(b));
    *m
}

/// Mean of the middle half of `v`, between its quartiles (reorders it); NaN for an empty slice.
///
/// As robust as the median to up to a quarter of outliers on either side (wall or plate pixels
/// let in by a slightly-off outline), but continuous in the data: depth comes in whole
/// millimetres, and the median of such readings jumps by a whole step when a few samples come or
/// go, which kept the thickness / outline fixed point swinging between two states 0.4 mm apart.
pub fn interquartile_mean(v: &mut [f64]) -> f64 {
    let n = v.len();
    if n < 4 {
        return median(v);
    }
    let (lo, hi) = (n / 4, n - n / 4);
    v.select_nth_unstable_by(lo, |a, b| a.total_cmp(b));
    v[lo..].select_nth_unstable_by(hi - lo - 1, |a, b| a.total_cmp(b));
    v[lo..hi].iter().sum::<f64>() / (hi - lo) as f64
}

/// Fits the plate plane to `points`, refitting once without points beyond 3 robust sigmas.
pub fn fit_plane(points: &[Vector3<f64>]) -> Option<Plane> {
    let first = tls_plane(points)?;
    let mut res: Vec<f64> = points.iter().map(|p| first.height(p).abs()).collect();
    let sigma = 1.4826 * median(&mut res);
    let limit = (3.0 * sigma).max(1e-4);
    let kept: Vec<Vector3<f64>> = points
        .iter()
        .filter(|p| first.height(p).abs() <= limit)
        .copied()
        .collect();
    tls_plane(&kept).or(Some(first))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn a_tilted_plane_with_noise_and_outliers_is_recovered() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let n = Vector3::new(0.1, -0.5, -1.0).normalize();
        let offset = n.dot(&Vector3::new(0.0, 0.0, 0.6));
        let mut pts = Vec::new();
        for _ in 0..2000 {
            let (x, y) = (rng.random_range(-0.2..0.2), rng.random_range(-0.15..0.15));
            // Solve n . (x, y, z) = offset for z, add 0.5 mm noise.
            let z = (offset - n.x * x - n.y * y) / n.z + 0.0005 * (rng.random::<f64>() - 0.5);
            pts.push(Vector3::new(x, y, z));
        }
        for p in pts.iter_mut().take(50) {
            p.z -= 0.05; // dropouts reading 5 cm short
        }
        let pl = fit_plane(&pts).unwrap();
        // Normal toward the camera is -n (n points away: its z is negative... flip as needed).
        let cosang = pl.normal.dot(&n).abs();
        assert!(cosang > 0.99999, "normal {:?}", pl.normal);
        let above = Vector3::new(0.0, 0.0, 0.6) - pl.normal * 0.01;
        assert!((pl.height(&above) - 0.01).abs() < 2e-4 || (pl.height(&above) + 0.01).abs() < 2e-4);
        // The camera (origin) is on the positive side.
        assert!(pl.height(&Vector3::zeros()) > 0.0);
    }

    #[test]
    fn too_few_points_give_no_plane_and_median_is_the_middle() {
        assert!(fit_plane(&[Vector3::zeros(); 2]).is_none());
        let mut v = [5.0, 1.0, 3.0];
        assert_eq!(median(&mut v), 3.0);
        assert!(median(&mut []).is_nan());
        assert!(interquartile_mean(&mut []).is_nan());
        assert_eq!(interquartile_mean(&mut [2.0, 9.0]), 9.0);
        // Quartiles of 8 values: the middle four, whatever the outliers.
        let mut w = [1e9, 4.0, -1e9, 5.0, 3.0, 6.0, 1e9, -7.0];
        assert_eq!(interquartile_mean(&mut w), 4.5);
        // Readings in whole steps: the median sits on a step, the central mean between them.
        let mut q: Vec<f64> = (0..100).map(|i| if i < 45 { 9.0 } else { 10.0 }).collect();
        assert_eq!(median(&mut q.clone()), 10.0);
        let m = interquartile_mean(&mut q);
        assert!(m > 9.0 && m < 10.0, "{m}");
    }

    #[test]
    fn depth_lookup_refuses_outside_pixels_and_dropouts() {
        let mm = [0u16, 600, 610, 620];
        let d = DepthView {
            mm: &mm,
            width: 2,
            height: 2,
        };
        assert_eq!(d.at(0.0, 0.0), None);
        assert_eq!(d.at(1.2, 0.1), Some(0.6));
        assert_eq!(d.at(-0.7, 0.0), None);
        assert_eq!(d.at(0.0, 2.0), None);
        assert_eq!(d.at(-0.49, 1.49), Some(0.61));
        assert_eq!(d.at(1.5, -0.5), None);
        assert_eq!(d.at(f64::NAN, 0.0), None);
        assert_eq!(d.at(1e300, 0.0), None);
        let k = Pinhole::new([500.0, 500.0, 1.0, 1.0]);
        let p = k.backproject(501.0, 1.0, 2.0);
        assert!((p.x - 2.0).abs() < 1e-12 && p.y == 0.0 && p.z == 2.0);
    }
}
