//! Position-based fluids (Macklin & Müller 2013, "Position Based Fluids", ACM TOG 32(4),
//! Algorithm 1), on the CPU. docs/sph.md gives the derivation in our notation.
//!
//! One substep of length dt:
//! 1. **predict**: v_i += dt g, the velocity inputs; x*_i = x_i + dt v_i (clamped into the tank).
//! 2. **grid + lists** on x*: the neighbour rows (fluid and walls) stay fixed for the
//!    iterations; W_ij and ∇W_ij are evaluated at the moving positions once per iteration
//!    (in the sweep that sums the λ of (a), the first at x* itself), for both of its passes,
//!    and so are the walls' sums Σ_b ψ_b (∇W_ib, W_ib) (`NeighbourLists::walls`). The
//!    fluid rows are half rows (`neighbours.rs`): every pass below is a sum over pairs
//!    whose term for j follows from the one for i (W_ji = W_ij, ∇W_ji = −∇W_ij), so each
//!    pair is evaluated once and adds to both; the self pair adds W(0) to ρ_i and nothing
//!    else.
//! 3. **iterate** `pbf_iterations` times (Jacobi; twice as many after the guard of 7):
//!    (a) ρ_i = Σ_j m W_ij + Σ_b ψ_b W_ib, C_i = max(ρ_i/ρ0 − 1, 0) (eq. 1; only compression
//!    is corrected, as SPlisHSPlasH's `TimeStepPBF`: a free surface's sparse neighbourhood
//!    must not pull particles together),
//!    λ_i = −C_i / (|∇_i C_i|² + Σ_j |∇_j C_i|² + ε) with ∇_i C_i = (Σ_j m∇W_ij + Σ_b ψ_b∇W_ib)/ρ0,
//!    ∇_j C_i = −m∇W_ij/ρ0 (eqs. 8–11; walls do not move, so they add to ∇_i C_i only);
//!    (b) Δx_i = (Σ_j m (λ_i + λ_j + s_corr,ij) ∇W_ij + Σ_b ψ_b λ_i ∇W_ib)/ρ0 (eq. 14 with
//!    the particle masses; a wall particle has no constraint of its own, so only λ_i moves i
//!    from it: [`super::mirror`]), s_corr,ij = −k λ_ref (W_ij/W(Δq))⁴, Δq = 0.2h (eq. 13);
//!    (c) x*_i += Δx_i, v_i += Δx_i/dt (so that v_i = (x*_i − x_i)/dt at the end, line 21
//!    of Algorithm 1, without keeping x_i), clamped into the tank.
//! 4. **the corrected state**: ρ_i and C_i at the final x*. The mean C_i is the substep's
//!    density error: the error of the water the substep leaves, not the higher one its
//!    last iteration set out to correct. These ρ_j are the ones of vorticity.
//! 5. **XSPH**, in the same sweep as 4: v_i += c Σ_j V0 (v_j − v_i) W_ij (eq. 17, with the
//!    rest volume V0 = m/ρ0 as the weight of a neighbour, so that c is a fraction of a full
//!    neighbourhood's Σ_j V0 W_ij ≈ 1; the paper writes unit masses and densities). A
//!    weight m/ρ_j would need the corrected densities before the sweep that sums them: a
//!    sweep more, for a weight within the density error (≤ a few %) of V0. The same sweep
//!    finds the fastest approach of two neighbours, u = max_ij (v_j − v_i)·x̂_ij with x̂_ij
//!    the unit vector from j to i, for the next substep's approach condition
//!    (`timestep.rs`). Skipped when `xsph` and `pbf_approach` are both 0.
//! 6. **vorticity confinement** (`vorticity` > 0): ω_i = Σ_j (m/ρ_j)(v_j − v_i) × (−∇W_ij),
//!    η_i = Σ_j (m/ρ_j)(|ω_j| − |ω_i|)∇W_ij, v_i += dt ε (η_i/|η_i| × ω_i) (eqs. 15–16).
//! 7. **the guard** (`pbf_guard` > 0): where the mean C_i of 4 is above it, the next
//!    substeps iterate twice `pbf_iterations` times, until it falls under half the guard
//!    (`SphParams::pbf_guard`). A fixed count keeps a frame's cost predictable; the guard
//!    spends more only where the water is being lost.
//!
//! The paper writes ρ0 λ with unit masses; with masses m = ρ0·spacing³, ∇_j C_i carries m/ρ0
//! and so does Δx_i. Its ε and k are absolute values in its scene's units; ours are
//! relative to D0 = Σ_j |m∇W_ij/ρ0|² of a particle in a full lattice neighbourhood
//! (ε = `pbf_relaxation`·D0, λ_ref = 1/D0, the λ of a fully compressed particle).
//!
//! The equivalent pressure, for output and for the forces on walls and props, follows from
//! comparing (b) with a pressure step Δx_i = −dt² Σ_j m (p_i/ρ_i² + p_j/ρ_j²)∇W_ij:
//! p_i/ρ_i² = −Σ_iterations λ_i /(ρ0 dt²) (DFSPH's κ).

use super::{CpuSolver, SubstepStats, mirror};
use crate::kernels::KernelConstants;
use crate::neighbours::{Acc, HalfSums};
use crate::params::SolverKind;
use glam::{Mat3, Vec3, Vec4};
use rayon::prelude::*;

/// The sums of λ_i (3(a)): (Σ_j ∇W_ij, Σ_j W_ij), and Σ_j |∇W_ij|² lane by lane (xyz; w
/// unused), so that a pair's terms stay in vector registers.
#[derive(Clone, Copy)]
pub(crate) struct LambdaSum {
    grad_w: Vec4,
    sq: Vec4,
}

impl Acc for LambdaSum {
    const ZERO: Self = Self {
        grad_w: Vec4::ZERO,
        sq: Vec4::ZERO,
    };
    #[inline]
    fn add(&mut self, o: Self) {
        self.grad_w += o.grad_w;
        self.sq += o.sq;
    }
}

/// XSPH's sum Σ_j (v_j − v_i) W_ij (xyz) and the largest squared approach speed of the
/// particle's pairs (w).
#[derive(Clone, Copy)]
pub(crate) struct XsphSum(Vec4);

impl Acc for XsphSum {
    const ZERO: Self = Self(Vec4::ZERO);
    #[inline]
    fn add(&mut self, o: Self) {
        let w_lane = glam::BVec4A::new(false, false, false, true);
        self.0 = Vec4::select(w_lane, self.0.max(o.0), self.0 + o.0);
    }
}

/// The sums of the state a substep leaves (steps 4–5): (Σ_j W_ij, the neighbour count) in
/// `density` (x, y), and XSPH's.
#[derive(Clone, Copy)]
pub(crate) struct StateSum {
    density: Vec4,
    xsph: XsphSum,
}

impl Acc for StateSum {
    const ZERO: Self = Self {
        density: Vec4::ZERO,
        xsph: XsphSum::ZERO,
    };
    #[inline]
    fn add(&mut self, o: Self) {
        self.density += o.density;
        self.xsph.add(o.xsph);
    }
}

/// (−1, −1, −1, 1): (∇W_ij, W_ij) times it is (∇W_ji, W_ji).
const REVERSE: Vec4 = Vec4::new(-1.0, -1.0, -1.0, 1.0);

/// The scratch of PBF's sweeps over half rows, one per value type.
#[derive(Default)]
pub(crate) struct PbfSums {
    v4: HalfSums<Vec4>,
    lambda: HalfSums<LambdaSum>,
    state: HalfSums<StateSum>,
    mat: HalfSums<Mat3>,
}

impl PbfSums {
    pub(crate) fn bytes(&self) -> usize {
        self.v4.bytes() + self.lambda.bytes() + self.state.bytes() + self.mat.bytes()
    }

    /// The fluid's part of ∇v of the last [`CpuSolver::pbf_velocity_gradient`].
    pub(crate) fn velocity_gradient(&self) -> crate::neighbours::Sums<'_, Mat3> {
        self.mat.sums()
    }
}

/// Δq of the artificial pressure, as a fraction of the support radius (Macklin & Müller 2013
/// §4: 0.1–0.3 h).
const TENSILE_DQ: f32 = 0.2;

/// D0 = Σ_j |m∇W_ij/ρ0|² = spacing⁶ Σ_j |∇W_ij|² over a cubic lattice of `spacing` in the
/// support h = 2·spacing: Σ_k |∇_k C_i|² of a particle in a full neighbourhood.
pub(crate) fn full_neighbourhood_gradient_sum(kc: &KernelConstants, spacing: f32) -> f32 {
    let mut sum = 0.0f64;
    for i in -2i32..=2 {
        for j in -2i32..=2 {
            for k in -2i32..=2 {
                let x = Vec3::new(i as f32, j as f32, k as f32) * spacing;
                let r = x.length();
                if r > 0.0 && r < kc.h {
                    sum += (kc.cubic_grad(x, r) * spacing.powi(3)).length_squared() as f64;
                }
            }
        }
    }
    sum as f32
}

/// The absolute constants of a PBF solve.
#[derive(Clone, Copy, Debug)]
pub(crate) struct PbfConstants {
    /// ε of λ (1/m², the units of Σ|∇C|²).
    pub eps: f32,
    /// k·λ_ref of s_corr.
    pub tensile: f32,
    /// 1/W(Δq).
    pub inv_w_dq: f32,
}

impl PbfConstants {
    pub(crate) fn new(kc: &KernelConstants, spacing: f32, relaxation: f32, k: f32) -> Self {
        let d0 = full_neighbourhood_gradient_sum(kc, spacing);
        Self {
            eps: relaxation * d0,
            tensile: k / d0,
            inv_w_dq: 1.0 / kc.cubic(TENSILE_DQ * kc.h),
        }
    }
}

impl CpuSolver {
    /// One PBF substep (module docs). Bodies are already placed.
    pub(super) fn pbf_substep(&mut self, dt: f32) -> SubstepStats {
        // 1. Predict: the gravity (the only external force) and the velocity inputs, then
        // x* = x + dt v, in one pass.
        let mut clamped = self.pbf_predict(dt);
        // 2. Neighbours of the predicted positions. No density pass: the first λ pass sums
        // the densities it needs, and step 4 those of the state the substep leaves.
        self.sort();
        self.lists
            .build(&self.pos, &self.grid, &self.boundary, &self.kc, true);
        self.kappa_sum.fill(0.0);
        // The guard (`SphParams::pbf_guard`): twice the iterations after a substep that left
        // the water more compressed than it allows, while it is on (the frame budget may
        // give it up with the substep before armed; the GPU then records no doubled ones).
        let doubled = self.pbf_guarded && self.params.pbf_guard > 0.0;
        let iterations = self.params.pbf_iterations * if doubled { 2 } else { 1 };
        for _ in 0..iterations {
            // The rows' kernel at x* in the first iteration, at the moved positions in every
            // later one.
            self.pbf_lambda();
            clamped += self.pbf_correct(dt);
        }
        // The state the iterations leave: its densities are the substep's density error
        // (and the ρ_j of vorticity), its kernel values theirs; XSPH in the same sweep, which
        // also finds the fastest approach of two neighbours (the approach condition).
        let xsph = self.params.xsph > 0.0 || self.params.pbf_approach > 0.0;
        let err = self.pbf_density(xsph);
        // The guard (7): on above it, off again only under half of it.
        let guard = self.params.pbf_guard;
        let limit = if doubled { 0.5 * guard } else { guard };
        self.pbf_guarded = guard > 0.0 && err > limit;
        if !xsph {
            self.v_approach = 0.0;
        }
        if self.params.vorticity > 0.0 {
            self.vorticity_confinement(dt);
        }
        // The equivalent pressure (module docs): κ = −Σλ/(ρ0 dt²); and the fastest particle.
        let scale = -1.0 / (self.params.rest_density * dt * dt);
        let (ks, vel) = (&self.kappa_sum, &self.vel);
        self.v_max = self
            .pressure
            .par_iter_mut()
            .zip(self.p_rho2.par_iter_mut())
            .zip(self.density.par_iter())
            .enumerate()
            .map(|(i, ((p, prr), rho))| {
                *prr = ks[i] * scale;
                *p = *prr * rho * rho;
                vel[i].truncate().length()
            })
            .reduce(|| 0.0, f32::max);
        SubstepStats {
            density_error: err,
            iterations,
            density_iterations: iterations,
            clamped,
        }
    }

    /// 1: v_i += dt g and the velocity inputs, x*_i = x_i + dt v_i clamped into the tank (the
    /// passes "integrate" and "advect" of the other solvers, in one). Returns how many
    /// particles were clamped.
    fn pbf_predict(&mut self, dt: f32) -> u32 {
        let g = self.params.gravity;
        self.a_max = g.length();
        let (lo, hi) = self.tank_interior();
        let inputs = &self.inputs;
        self.pos
            .par_iter_mut()
            .zip(self.vel.par_iter_mut())
            .map(|(x, v)| {
                let xi = x.truncate();
                let mut vi = v.truncate() + g * dt;
                for inp in inputs {
                    if (xi - inp.center).length_squared() < inp.radius * inp.radius {
                        vi += (inp.velocity - vi) * inp.blend(dt);
                    }
                }
                let to = xi + vi * dt;
                let hit = super::clamp_into(lo, hi, x, &mut vi, to);
                *v = vi.extend(0.0);
                hit as u32
            })
            .sum()
    }

    /// ρ_i = Σ_j m W_ij + Σ_b ψ_b W_ib, m/ρ_i and the neighbour count over the rows, their
    /// kernel evaluated at the current positions first. With `xsph`, in
    /// the same sweep, XSPH (5; Jacobi: the blended velocities into `accel`, then swapped
    /// in) and the fastest approach of two neighbours at the velocities before it. Returns
    /// the mean compression, Σ max(ρ_i/ρ0 − 1, 0)/n.
    pub(super) fn pbf_density(&mut self, xsph: bool) -> f32 {
        let (m, w0) = (self.mass, self.kc.cubic(0.0));
        let b = &self.boundary;
        // Slices, moved into the pair's closure: what it reads stays in registers.
        let (pos, vel) = (&self.pos[..], &self.vel[..]);
        assert!(pos.len() == self.lists.len() && vel.len() == pos.len());
        let sums = self.lists.sweep(
            Some((&self.pos[..], b, &self.kc)),
            &mut self.half.state,
            move |i, j, g| {
                let density = Vec4::new(g.w, 1.0, 0.0, 0.0);
                // Positions and velocities have w = 0, so their differences are vectors as
                // they are.
                let (a, b) = if xsph {
                    // SAFETY: the sweep passes i < j < `lists.len()` = `vel.len()` =
                    // `pos.len()` (asserted above).
                    let (vi, vj, xi, xj) = unsafe {
                        (
                            *vel.get_unchecked(i),
                            *vel.get_unchecked(j),
                            *pos.get_unchecked(i),
                            *pos.get_unchecked(j),
                        )
                    };
                    let vji = vj - vi;
                    // The approach speed u = t/r, t = (v_j − v_i)·(x_i − x_j) > 0 where the two
                    // come closer; the same for both. u² as t|t|/r², negative where they part
                    // (below the sums' 0, so never the maximum): no branch on the sign, which
                    // is a coin toss.
                    let d = xi - xj;
                    let t = vji.dot(d);
                    let u2 = t * t.abs() / d.length_squared().max(f32::MIN_POSITIVE);
                    let a = vji * g.w;
                    (a.with_w(u2), (-a).with_w(u2))
                } else {
                    (Vec4::ZERO, Vec4::ZERO)
                };
                (
                    StateSum {
                        density,
                        xsph: XsphSum(a),
                    },
                    StateSum {
                        density,
                        xsph: XsphSum(b),
                    },
                )
            },
        );
        let (lists, rho0) = (&self.lists, self.params.rest_density);
        // XSPH's c V0.
        let blend = self.params.xsph * (m / rho0);
        let n = self.density.len().max(1);
        let (compression, u2): (f64, f32) = self
            .density
            .par_iter_mut()
            .zip(self.neighbours.par_iter_mut())
            .zip(self.volume.par_iter_mut())
            .zip(self.accel.par_iter_mut())
            .enumerate()
            .map(|(i, (((rho, nb), vol), out))| {
                let StateSum {
                    density: s,
                    xsph: XsphSum(x),
                } = sums.get(i);
                *rho = (w0 + s.x) * m + lists.walls(i).w;
                *nb = 1 + s.y as u32 + lists.boundary.row(i).0.len() as u32;
                *vol = m / *rho;
                if xsph {
                    *out = (vel[i].truncate() + x.truncate() * blend).extend(0.0);
                }
                (((*rho - rho0).max(0.0) / rho0) as f64, x.w)
            })
            .reduce(|| (0.0, 0.0), |a, b| (a.0 + b.0, a.1.max(b.1)));
        if xsph {
            self.v_approach = u2.sqrt();
            std::mem::swap(&mut self.vel, &mut self.accel);
        }
        (compression / n as f64) as f32
    }

    /// 3(a): C_i and λ_i (into `p_rho2`) at the current positions, the rows' kernel
    /// evaluated there first.
    fn pbf_lambda(&mut self) {
        let (m, w0) = (self.mass, self.kc.cubic(0.0));
        let rho0 = self.params.rest_density;
        let eps = self.pbf.eps;
        let b = &self.boundary;
        // Σ_j (∇W_ij, W_ij) and Σ_j |∇W_ij|²; ∇W_ji = −∇W_ij. The mass after the sums.
        let sums = self.lists.sweep(
            Some((&self.pos[..], b, &self.kc)),
            &mut self.half.lambda,
            |_, _, g| {
                let (sq, back) = (g * g, g * REVERSE);
                (LambdaSum { grad_w: g, sq }, LambdaSum { grad_w: back, sq })
            },
        );
        let lists = &self.lists;
        self.p_rho2.par_iter_mut().enumerate().for_each(|(i, lam)| {
            let LambdaSum { grad_w, sq } = sums.get(i);
            let sum = (grad_w + Vec4::new(0.0, 0.0, 0.0, w0)) * m + lists.walls(i);
            let (d, grad_i, g2) = (sum.w, sum.truncate(), (sq.x + sq.y + sq.z) * m * m);
            let c = (d / rho0 - 1.0).max(0.0);
            let denom = (grad_i.length_squared() + g2) / (rho0 * rho0) + eps;
            *lam = if denom > 0.0 { -c / denom } else { 0.0 };
        });
    }

    /// 3(b)–(c): Δx_i from the λ of the particle and its neighbours, applied to x* and v
    /// after the sweep (Δx_i reads only λ and the rows' kernel, never a position); λ_i added
    /// to `kappa_sum`. Returns how many particles were clamped back into the tank.
    fn pbf_correct(&mut self, dt: f32) -> u32 {
        let m = self.mass;
        let inv_rho0 = 1.0 / self.params.rest_density;
        let (tensile, inv_w_dq) = (self.pbf.tensile, self.pbf.inv_w_dq);
        let mir = mirror(SolverKind::Pbf);
        let (lo, hi) = self.tank_interior();
        let inv_dt = 1.0 / dt;
        let lam = &self.p_rho2[..];
        assert_eq!(lam.len(), self.lists.len());
        // The pair's term (λ_i + λ_j + s_corr) ∇W_ij for i, its opposite for j. The
        // constants and the slice are moved into the closure, so that they stay in registers.
        let sums = self.lists.sweep(None, &mut self.half.v4, move |i, j, g| {
            let w = g.w * inv_w_dq;
            let s_corr = -tensile * (w * w) * (w * w);
            // SAFETY: the sweep passes i < j < `lists.len()` = `lam.len()` (asserted above).
            // The bounds tests were 2.6 % of a PBF substep's instructions.
            let (li, lj) = unsafe { (*lam.get_unchecked(i), *lam.get_unchecked(j)) };
            let f = g * (li + lj + s_corr);
            (f, -f)
        });
        let lists = &self.lists;
        self.pos
            .par_iter_mut()
            .zip(self.vel.par_iter_mut())
            .zip(self.kappa_sum.par_iter_mut())
            .enumerate()
            .map(|(i, ((x, v), lsum))| {
                let li = lam[i];
                *lsum += li;
                let mut dx = sums.get(i) * m;
                if li != 0.0 {
                    dx += lists.walls(i) * (mir * li);
                }
                let dx = dx.truncate() * inv_rho0;
                let mut vi = v.truncate() + dx * inv_dt;
                let to = x.truncate() + dx;
                let hit = super::clamp_into(lo, hi, x, &mut vi, to);
                *v = vi.extend(0.0);
                hit as u32
            })
            .sum()
    }

    /// 6: vorticity confinement (module docs); ω into `tmp4`, the new velocities into `accel`.
    fn vorticity_confinement(&mut self, dt: f32) {
        let eps = self.params.vorticity;
        let (vel, vol) = (&self.vel[..], &self.volume[..]);
        // ω_i's term (m/ρ_j)(v_j − v_i) × (−∇W_ij); ω_j's is (m/ρ_i) times the same product.
        let omega = self.lists.sweep(None, &mut self.half.v4, move |i, j, g| {
            let w = (vel[j].truncate() - vel[i].truncate()).cross(-g.truncate());
            ((w * vol[j]).extend(0.0), (w * vol[i]).extend(0.0))
        });
        self.tmp4
            .par_iter_mut()
            .enumerate()
            .for_each(|(i, o)| *o = omega.get(i));
        let omega = &self.tmp4[..];
        // η_i's term (m/ρ_j)(|ω_j| − |ω_i|)∇W_ij; η_j's is (m/ρ_i) times the same vector.
        let eta = self.lists.sweep(None, &mut self.half.v4, move |i, j, g| {
            let d = omega[j].truncate().length() - omega[i].truncate().length();
            let e = g.truncate() * d;
            ((e * vol[j]).extend(0.0), (e * vol[i]).extend(0.0))
        });
        self.accel.par_iter_mut().enumerate().for_each(|(i, out)| {
            let n = eta.get(i).truncate().normalize_or_zero();
            *out = (vel[i].truncate() + n.cross(omega[i].truncate()) * (eps * dt)).extend(0.0);
        });
        std::mem::swap(&mut self.vel, &mut self.accel);
    }

    /// The fluid's part of ∇v_i ≈ Σ_j V_j (v_j − v_i) ⊗ ∇W_ij over the half rows
    /// (`update_derived`), into [`PbfSums::velocity_gradient`]: the term for j is
    /// V_i (v_j − v_i) ⊗ ∇W_ij, the same outer product.
    pub(super) fn pbf_velocity_gradient(&mut self) {
        let (vel, vol) = (&self.vel[..], &self.volume[..]);
        self.lists.sweep(None, &mut self.half.mat, move |i, j, g| {
            let (dv, g) = (vel[j].truncate() - vel[i].truncate(), g.truncate());
            let l = Mat3::from_cols(dv * g.x, dv * g.y, dv * g.z);
            (l * vol[j], l * vol[i])
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_full_neighbourhood_sum_scales_as_one_over_spacing_squared() {
        let a = full_neighbourhood_gradient_sum(&KernelConstants::new(0.05), 0.025);
        let b = full_neighbourhood_gradient_sum(&KernelConstants::new(0.1), 0.05);
        assert!(a > 0.0 && b > 0.0);
        assert!((a / b - 4.0).abs() < 1e-3, "{a} {b}");
    }

    #[test]
    fn the_artificial_pressure_is_k_at_dq() {
        let kc = KernelConstants::new(0.05);
        let pc = PbfConstants::new(&kc, 0.025, 0.01, 0.001);
        let w = kc.cubic(TENSILE_DQ * kc.h) * pc.inv_w_dq;
        assert!((w - 1.0).abs() < 1e-6);
        let d0 = full_neighbourhood_gradient_sum(&kc, 0.025);
        assert!((pc.tensile * d0 - 0.001).abs() < 1e-9);
        assert!((pc.eps / d0 - 0.01).abs() < 1e-6);
    }
}
