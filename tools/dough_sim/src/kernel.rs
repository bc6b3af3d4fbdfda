//! SPH kernel and the analytic wall integrals of the boundary handling.
//!
//! The plate, the rolling pin and the squeeze-flow plates are not sampled with boundary
//! particles: each is a wall seen locally as a half-space, and its contribution to a fluid
//! particle's sums is the integral of the kernel over that half-space (the continuous limit of
//! Akinci et al. 2012's boundary particles with `Psi_b = rho0 V_b`). The integrals depend only on
//! the signed distance to the wall, so they are tabulated once per support radius.

use std::f64::consts::PI;

/// The cubic spline kernel (Monaghan 1992) in 3-D with support radius `h` (W = 0 for r >= h).
#[derive(Debug, Clone, Copy)]
pub struct CubicKernel {
    /// Support radius.
    pub h: f64,
    sigma: f64,
}

impl CubicKernel {
    /// Kernel of support radius `h`.
    pub fn new(h: f64) -> Self {
        CubicKernel {
            h,
            sigma: 8.0 / (PI * h * h * h),
        }
    }

    /// W(r).
    #[inline]
    pub fn w(&self, r: f64) -> f64 {
        let q = r / self.h;
        if q >= 1.0 {
            0.0
        } else if q <= 0.5 {
            self.sigma * (6.0 * q * q * q - 6.0 * q * q + 1.0)
        } else {
            let t = 1.0 - q;
            self.sigma * 2.0 * t * t * t
        }
    }

    /// dW/dr (<= 0).
    #[inline]
    pub fn dw(&self, r: f64) -> f64 {
        let q = r / self.h;
        if q >= 1.0 {
            0.0
        } else if q <= 0.5 {
            self.sigma / self.h * (18.0 * q * q - 12.0 * q)
        } else {
            let t = 1.0 - q;
            -self.sigma / self.h * 6.0 * t * t
        }
    }
}

/// Tabulated half-space integrals as functions of the signed distance `d` from the wall
/// (positive on the fluid side), for `d` in `[-h, h]`.
///
/// - `phi(d)`  = integral of W over the wall side: the wall's share of a particle's density
///   divided by rho0;
/// - `grad(d)` = -d phi / d d: the magnitude of the summed kernel gradient toward the wall;
/// - `visc(d)` = integral of `2 (-r W'(r)) / (r^2 + 0.01 h^2)` over the wall side: the wall's
///   coefficient in the Laplacian of Morris et al. 1997 (per unit rho0 V).
#[derive(Debug, Clone)]
pub struct WallTables {
    h: f64,
    phi: Vec<f64>,
    grad: Vec<f64>,
    visc: Vec<f64>,
}

const TABLE_N: usize = 512;

impl WallTables {
    /// Integrates the tables for `kernel` numerically (Simpson on fine 1-D grids).
    pub fn new(kernel: &CubicKernel) -> Self {
        let h = kernel.h;
        let eta2 = 0.01 * h * h;
        // Integral over the plane at distance z from the point: 2 pi int_z^h f(r) r dr.
        let plane = |z: f64, f: &dyn Fn(f64) -> f64| -> f64 {
            let z = z.abs();
            if z >= h {
                return 0.0;
            }
            simpson(|r| f(r) * r, z, h, 200) * 2.0 * PI
        };
        let wf = |r: f64| kernel.w(r);
        let vf = |r: f64| 2.0 * (-r * kernel.dw(r)) / (r * r + eta2);
        let mut phi = Vec::with_capacity(TABLE_N + 1);
        let mut grad = Vec::with_capacity(TABLE_N + 1);
        let mut visc = Vec::with_capacity(TABLE_N + 1);
        for k in 0..=TABLE_N {
            let d = -h + 2.0 * h * k as f64 / TABLE_N as f64;
            // The wall occupies the slab of planes at signed offsets z from -inf to -d relative
            // to the point (distance |z|); only |z| < h contributes.
            let lo = -h;
            let hi = (-d).min(h);
            // Split at z = 0, where the plane integral has a kink.
            let slab = |f: &dyn Fn(f64) -> f64| -> f64 {
                let mut s = 0.0;
                if hi > lo {
                    let mid = hi.min(0.0);
                    s += simpson(|z| plane(z, f), lo, mid, 200);
                    if hi > 0.0 {
                        s += simpson(|z| plane(z, f), 0.0, hi, 200);
                    }
                }
                s
            };
            let (p, v) = (slab(&wf), slab(&vf));
            phi.push(p);
            visc.push(v);
            grad.push(plane(d, &wf));
        }
        WallTables { h, phi, grad, visc }
    }

    #[inline]
    fn lookup(&self, t: &[f64], d: f64) -> f64 {
        if d >= self.h {
            return 0.0;
        }
        let x = ((d + self.h) / (2.0 * self.h) * TABLE_N as f64).max(0.0);
        let i = (x.floor() as usize).min(TABLE_N - 1);
        let f = (x - i as f64).min(1.0);
        t[i] * (1.0 - f) + t[i + 1] * f
    }

    /// Wall density share over rho0 at signed distance `d`.
    #[inline]
    pub fn phi(&self, d: f64) -> f64 {
        self.lookup(&self.phi, d)
    }

    /// Magnitude of the summed kernel gradient (it points into the wall).
    #[inline]
    pub fn grad(&self, d: f64) -> f64 {
        self.lookup(&self.grad, d)
    }

    /// Wall coefficient of the Morris Laplacian (per rho0 V).
    #[inline]
    pub fn visc(&self, d: f64) -> f64 {
        self.lookup(&self.visc, d)
    }
}

fn simpson(f: impl Fn(f64) -> f64, a: f64, b: f64, n: usize) -> f64 {
    let n = n + n % 2;
    let dx = (b - a) / n as f64;
    let mut s = f(a) + f(b);
    for i in 1..n {
        let x = a + i as f64 * dx;
        s += if i % 2 == 1 { 4.0 } else { 2.0 } * f(x);
    }
    s * dx / 3.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_integrates_to_one_over_its_support() {
        let k = CubicKernel::new(0.01);
        let total = simpson(|r| 4.0 * PI * r * r * k.w(r), 0.0, 0.01, 2000);
        assert!((total - 1.0).abs() < 1e-6, "{total}");
    }

    #[test]
    fn kernel_derivative_matches_finite_differences() {
        let k = CubicKernel::new(0.01);
        for i in 1..40 {
            let r = 0.01 * i as f64 / 40.0;
            let e = 1e-8;
            let fd = (k.w(r + e) - k.w(r - e)) / (2.0 * e);
            assert!(
                (fd - k.dw(r)).abs() < 1e-3 * k.dw(0.25 * 0.01).abs(),
                "r {r}"
            );
        }
    }

    #[test]
    fn wall_share_is_half_on_the_wall_and_whole_deep_inside_it() {
        let k = CubicKernel::new(0.01);
        let t = WallTables::new(&k);
        assert!((t.phi(0.0) - 0.5).abs() < 1e-4, "{}", t.phi(0.0));
        assert!((t.phi(-0.01) - 1.0).abs() < 1e-4);
        assert!(t.phi(0.01).abs() < 1e-12);
        // grad is the derivative of phi.
        for d in [-0.006, -0.002, 0.001, 0.004, 0.007] {
            let e = 2e-4;
            let fd = -(t.phi(d + e) - t.phi(d - e)) / (2.0 * e);
            assert!(
                (fd - t.grad(d)).abs() < 5e-3 * t.grad(0.0),
                "d {d}: fd {fd} grad {} phi {}",
                t.grad(d),
                t.phi(d)
            );
        }
        assert!(t.visc(0.002) > t.visc(0.006) && t.visc(0.006) > 0.0);
    }
}
