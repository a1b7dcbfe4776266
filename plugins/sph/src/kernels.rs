//! Smoothing kernels, all with compact support radius `h` (zero for |r| ≥ h).
//!
//! - Müller, Charypar & Gross 2003, "Particle-based fluid simulation for interactive
//!   applications" (SCA 2003), eqs. (20)–(22); docs/sph.md eqs. (9)–(11) of the seed paper:
//!   `poly6` for density, `spiky` gradient for pressure, `visc` Laplacian for viscosity.
//! - Monaghan 1992, "Smoothed particle hydrodynamics" (ARA&A 30), the cubic B-spline, in the
//!   form with support `h` (not 2h) used by SPlisHSPlasH (`CubicKernel` in SPHKernels.h):
//!   3D normalisation k = 8/(π h³).
//!
//! [`KernelConstants`] precomputes every normalisation so a pair evaluation is a few
//! multiplications (no division by π per pair; the GPU backend uploads the same struct).

use glam::Vec3;
use std::f32::consts::PI;

/// Distances below this fraction of h are treated as r = 0 for gradients (direction undefined).
const R_EPS_REL: f32 = 1.0e-6;

/// Kernel normalisation constants for one support radius `h`.
#[repr(C)]
#[derive(Clone, Copy, Debug, PartialEq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct KernelConstants {
    /// Support radius h (m).
    pub h: f32,
    /// h².
    pub h2: f32,
    /// 1/h.
    pub inv_h: f32,
    /// 315/(64 π h⁹), W_poly6 normalisation.
    pub poly6: f32,
    /// 15/(π h⁶), W_spiky normalisation (∇W_spiky = −3·spiky·(h−r)² r̂).
    pub spiky: f32,
    /// 45/(π h⁶), ∇²W_visc normalisation (and −∇W_spiky normalisation).
    pub visc_lap: f32,
    /// 8/(π h³), cubic spline normalisation k.
    pub cubic_k: f32,
    /// 48/(π h³), cubic spline gradient normalisation l = 6k.
    pub cubic_l: f32,
}

impl KernelConstants {
    /// Precompute the constants for support radius `h` (> 0).
    pub fn new(h: f32) -> Self {
        let h3 = h * h * h;
        let h6 = h3 * h3;
        let h9 = h6 * h3;
        Self {
            h,
            h2: h * h,
            inv_h: 1.0 / h,
            poly6: 315.0 / (64.0 * PI * h9),
            spiky: 15.0 / (PI * h6),
            visc_lap: 45.0 / (PI * h6),
            cubic_k: 8.0 / (PI * h3),
            cubic_l: 48.0 / (PI * h3),
        }
    }

    /// W_poly6(r) = 315/(64π h⁹)(h² − r²)³ — Müller 2003 eq. (20), seed eq. (11).
    /// Takes r² so the density loop needs no square root.
    #[inline]
    pub fn poly6(&self, r2: f32) -> f32 {
        if r2 >= self.h2 {
            return 0.0;
        }
        let d = self.h2 - r2;
        self.poly6 * d * d * d
    }

    /// W_spiky(r) = 15/(π h⁶)(h − r)³ — Müller 2003 eq. (21). Only its gradient is used
    /// by the solvers; the value is here so tests can check the gradient against it.
    #[inline]
    pub fn spiky(&self, r: f32) -> f32 {
        if r >= self.h {
            return 0.0;
        }
        let d = self.h - r;
        self.spiky * d * d * d
    }

    /// ∇W_spiky(r) = −45/(π h⁶)(h − |r|)² r/|r| — Müller 2003, seed eq. (9) corrected.
    /// `r` is x_i − x_j; zero at r = 0 (no direction) and for |r| ≥ h.
    #[inline]
    pub fn spiky_grad(&self, r: Vec3, len: f32) -> Vec3 {
        if len >= self.h || len <= R_EPS_REL * self.h {
            return Vec3::ZERO;
        }
        let d = self.h - len;
        r * (-self.visc_lap * d * d / len)
    }

    /// W_visc(r) = 15/(2π h³)(−r³/(2h³) + r²/h² + h/(2r) − 1) — Müller 2003 eq. (22).
    /// Only its Laplacian is used; the value is for tests.
    #[inline]
    pub fn visc(&self, r: f32) -> f32 {
        if r >= self.h || r <= 0.0 {
            return 0.0;
        }
        let h = self.h;
        let c = 15.0 / (2.0 * PI * h * h * h);
        c * (-r * r * r / (2.0 * h * h * h) + r * r / (h * h) + h / (2.0 * r) - 1.0)
    }

    /// ∇²W_visc(r) = 45/(π h⁶)(h − r) — Müller 2003, seed eq. (10) corrected.
    #[inline]
    pub fn visc_laplacian(&self, r: f32) -> f32 {
        if r >= self.h {
            return 0.0;
        }
        self.visc_lap * (self.h - r)
    }

    /// Cubic spline (Monaghan 1992; SPlisHSPlasH `CubicKernel`), q = r/h:
    /// W = k(6q³ − 6q² + 1) for q ≤ ½, W = 2k(1 − q)³ for ½ < q ≤ 1, k = 8/(π h³)
    /// ([`Self::cubic_pair`]'s value).
    #[inline]
    pub fn cubic(&self, r: f32) -> f32 {
        self.cubic_pair(Vec3::ZERO, r).0
    }

    /// ∇W_cubic(r) = l·q(3q − 2)·r̂/h for q ≤ ½, −l(1 − q)²·r̂/h for ½ < q ≤ 1,
    /// l = 48/(π h³) (derivative of [`Self::cubic`]; [`Self::cubic_pair`]'s gradient). `r` is
    /// x_i − x_j, `len` = |r|; zero at r = 0 and for |r| ≥ h.
    #[inline]
    pub fn cubic_grad(&self, r: Vec3, len: f32) -> Vec3 {
        self.cubic_pair(r, len).1
    }

    /// W_cubic and ∇W_cubic of one pair at once, without branches (the neighbour rows
    /// evaluate it for every pair, eight or four at a time in `pairs.rs`; a branch on q ≤ ½
    /// mispredicts often). `d` = x_i − x_j, `r` = |d|. For q ≤ ½ the gradient
    /// l·q(3q − 2)·d/(r h) is l(3q − 2)·d/h², which needs no 1/r and is 0 at r = 0; for
    /// ½ < q < 1 it is −l(1 − q)²·d/(r h); both vanish for q ≥ 1.
    #[inline]
    pub fn cubic_pair(&self, d: Vec3, r: f32) -> (f32, Vec3) {
        let q = r * self.inv_h;
        let f = (1.0 - q).max(0.0);
        let q2 = q * q;
        let inner = q <= 0.5;
        let w = self.cubic_k
            * if inner {
                6.0 * q2 * q - 6.0 * q2 + 1.0
            } else {
                2.0 * f * f * f
            };
        let g = self.cubic_l
            * if inner {
                (3.0 * q - 2.0) * self.inv_h * self.inv_h
            } else {
                -f * f * self.inv_h / r.max(f32::MIN_POSITIVE)
            };
        (w, d * g)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// ∫ W dV over the ball by the radial rule 4π ∫₀ʰ W(r) r² dr (midpoint, n intervals).
    fn radial_integral(h: f32, n: usize, w: impl Fn(f32) -> f32) -> f64 {
        let dr = h as f64 / n as f64;
        let mut s = 0.0f64;
        for k in 0..n {
            let r = (k as f64 + 0.5) * dr;
            s += w(r as f32) as f64 * r * r * dr;
        }
        4.0 * std::f64::consts::PI * s
    }

    #[test]
    fn kernels_integrate_to_one() {
        for &h in &[0.05f32, 0.1, 1.0] {
            let k = KernelConstants::new(h);
            // Midpoint rule error for these smooth radial integrands is O(dr²) ≈ 1e-6;
            // f32 evaluation adds ~1e-6. 1e-3 leaves room and still catches a wrong constant.
            for (name, i) in [
                ("poly6", radial_integral(h, 20_000, |r| k.poly6(r * r))),
                ("spiky", radial_integral(h, 20_000, |r| k.spiky(r))),
                ("visc", radial_integral(h, 20_000, |r| k.visc(r))),
                ("cubic", radial_integral(h, 20_000, |r| k.cubic(r))),
            ] {
                assert!((i - 1.0).abs() < 1e-3, "{name} h={h}: integral {i}");
            }
        }
    }

    #[test]
    fn the_branch_free_pair_equals_the_piecewise_spline() {
        // The definitions as Monaghan 1992 writes them (support h), in f64.
        let k = KernelConstants::new(0.05);
        let (h, ck, cl) = (k.h as f64, k.cubic_k as f64, k.cubic_l as f64);
        let w_ref = |q: f64| match q {
            q if q <= 0.5 => ck * (6.0 * q * q * q - 6.0 * q * q + 1.0),
            q if q < 1.0 => 2.0 * ck * (1.0 - q).powi(3),
            _ => 0.0,
        };
        let dw_ref = |q: f64| match q {
            q if q <= 0.5 => cl * q * (3.0 * q - 2.0) / h,
            q if q < 1.0 => -cl * (1.0 - q).powi(2) / h,
            _ => 0.0,
        };
        let dir = Vec3::new(0.6, -0.48, 0.64);
        for step in 0..=120 {
            let r = step as f32 / 100.0 * k.h;
            let q = r as f64 / h;
            let (w, g) = k.cubic_pair(dir * r, r);
            assert!((w as f64 - w_ref(q)).abs() <= 1e-6 * ck, "W at q={q}: {w}");
            let g_ref = dir.as_dvec3() * dw_ref(q);
            assert!(
                (g.as_dvec3() - g_ref).length() <= 1e-6 * cl / h,
                "∇W at q={q}: {g:?} vs {g_ref:?}"
            );
        }
        assert_eq!(k.cubic_pair(Vec3::ZERO, 0.0), (k.cubic_k, Vec3::ZERO));
    }

    #[test]
    fn gradients_match_finite_differences() {
        let h = 0.1f32;
        let k = KernelConstants::new(h);
        let dir = Vec3::new(0.3, -0.5, 0.8).normalize();
        // Avoid the points where the cubic's second derivative jumps (q = ½) and the ends.
        for q in [0.1f32, 0.27, 0.45, 0.55, 0.7, 0.93] {
            let r = q * h;
            let e = 1e-4 * h;
            let x = dir * r;
            let g_sp = k.spiky_grad(x, r);
            let g_cu = k.cubic_grad(x, r);
            // Central difference of the radial profile, times the direction.
            let fd_sp = dir * ((k.spiky(r + e) - k.spiky(r - e)) / (2.0 * e));
            let fd_cu = dir * ((k.cubic(r + e) - k.cubic(r - e)) / (2.0 * e));
            // Relative tolerance 1e-2: FD truncation O(e²) is negligible, f32 cancellation
            // in W(r+e)−W(r−e) gives ~1e-3 relative.
            for (a, b, n) in [(g_sp, fd_sp, "spiky"), (g_cu, fd_cu, "cubic")] {
                let err = (a - b).length() / b.length().max(1e-12);
                assert!(err < 1e-2, "{n} q={q}: {a:?} vs {b:?}");
            }
            // Gradient along a Cartesian axis via the 3D field, not just the profile.
            let fx = |p: Vec3| k.cubic(p.length());
            let ex = Vec3::X * e;
            let fdx = (fx(x + ex) - fx(x - ex)) / (2.0 * e);
            assert!((fdx - g_cu.x).abs() < 1e-2 * g_cu.length());
        }
        assert_eq!(k.spiky_grad(Vec3::ZERO, 0.0), Vec3::ZERO);
        assert_eq!(k.cubic_grad(Vec3::ZERO, 0.0), Vec3::ZERO);
    }

    #[test]
    fn visc_laplacian_matches_fd_of_visc_kernel() {
        // Radial Laplacian in 3D: ∇²W = W'' + (2/r) W'. Computed in f64 from the f32 kernel
        // would lose digits, so evaluate the closed form W_visc in f64 here.
        let h = 0.1f64;
        let c = 15.0 / (2.0 * std::f64::consts::PI * h.powi(3));
        let w =
            |r: f64| c * (-r.powi(3) / (2.0 * h.powi(3)) + r * r / (h * h) + h / (2.0 * r) - 1.0);
        let k = KernelConstants::new(h as f32);
        for q in [0.2f64, 0.4, 0.6, 0.8, 0.95] {
            let r = q * h;
            let e = 1e-4 * h;
            let d1 = (w(r + e) - w(r - e)) / (2.0 * e);
            let d2 = (w(r + e) - 2.0 * w(r) + w(r - e)) / (e * e);
            let lap_fd = d2 + 2.0 / r * d1;
            let lap = k.visc_laplacian(r as f32) as f64;
            assert!(
                (lap - lap_fd).abs() < 1e-3 * lap.abs(),
                "q={q}: {lap} vs {lap_fd}"
            );
            // The f32 W_visc agrees with the f64 reference (guards the value function). W_visc
            // → 0 at q → 1 by cancellation of O(c) terms, so compare against the scale c.
            assert!(((k.visc(r as f32) as f64) - w(r)).abs() < 1e-5 * c);
        }
    }

    #[test]
    fn compact_support() {
        let h = 0.2f32;
        let k = KernelConstants::new(h);
        for r in [h, h * 1.0001, 2.0 * h, 10.0] {
            let v = Vec3::X * r;
            assert_eq!(k.poly6(r * r), 0.0);
            assert_eq!(k.spiky(r), 0.0);
            assert_eq!(k.visc(r), 0.0);
            assert_eq!(k.visc_laplacian(r), 0.0);
            assert_eq!(k.cubic(r), 0.0);
            assert_eq!(k.spiky_grad(v, r), Vec3::ZERO);
            assert_eq!(k.cubic_grad(v, r), Vec3::ZERO);
        }
        // ... and positive just inside.
        let r = 0.999 * h;
        assert!(k.poly6(r * r) > 0.0 && k.cubic(r) > 0.0 && k.visc_laplacian(r) > 0.0);
    }

    #[test]
    fn lattice_sums_are_near_one_at_support_two_spacings() {
        // docs/validation.md: support 4r = 2 spacings. On a cubic lattice of spacing s the discrete
        // sum s³ Σ W(x_j) is then ≈ 1, so m = ρ0 s³ gives ρ ≈ ρ0 in a full neighbourhood.
        let s = 0.05f32;
        let k = KernelConstants::new(2.0 * s);
        let (mut sc, mut sp) = (0.0f32, 0.0f32);
        for i in -2i32..=2 {
            for j in -2i32..=2 {
                for l in -2i32..=2 {
                    let r = Vec3::new(i as f32, j as f32, l as f32) * s;
                    sc += k.cubic(r.length());
                    sp += k.poly6(r.length_squared());
                }
            }
        }
        let v = s * s * s;
        assert!((sc * v - 1.0).abs() < 1e-3, "cubic lattice sum {}", sc * v);
        assert!((sp * v - 1.0).abs() < 0.02, "poly6 lattice sum {}", sp * v);
    }
}
