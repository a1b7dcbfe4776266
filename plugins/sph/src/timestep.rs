//! Adaptive time step and frame substepping.
//!
//! dt = min of
//! - CFL (Monaghan 1992; Becker & Teschner 2007 §5): λ h / (c + v_max), c the sound speed
//!   (0 for the incompressible DFSPH, where the condition is the particle-motion one λ h / v_max);
//! - viscous: factor · C h² / ν with the coefficient C of the solver's viscosity
//!   ([`viscous_dt_coefficient`]; not for `pbf`, whose XSPH smoothing is a blend, not an
//!   explicit diffusion step);
//! - force (Monaghan 1992): factor · √(h / a_max);
//! - approach (`pbf` only, [`SphParams::pbf_approach`]): k · spacing / u, u the fastest
//!   speed at which two fluid neighbours closed in on each other in the last substep. A
//!   position projection resolves in one substep the overlap a collision made in it; when
//!   that overlap is a particle spacing or more, it throws the particles apart faster than
//!   they met (the head-on blobs of the accuracy report gained up to 46 % kinetic energy);
//! - `dt_max`.

use crate::params::{SolverKind, SphParams};

/// Which condition set the step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DtLimit {
    Cfl,
    Viscous,
    Force,
    Approach,
    Max,
}

/// The adaptive step for support radius `h`, sound speed `c` (m/s), the fastest particle
/// speed `v_max`, the largest acceleration `a_max` and the fastest approach of two
/// neighbours `v_approach` (all ≥ 0; non-finite input yields the smallest positive
/// candidate that is finite, never NaN).
pub fn adaptive_dt(
    params: &SphParams,
    h: f32,
    c: f32,
    v_max: f32,
    a_max: f32,
    v_approach: f32,
) -> (f32, DtLimit) {
    let mut best = (params.dt_max, DtLimit::Max);
    let mut consider = |dt: f32, why: DtLimit| {
        if dt.is_finite() && dt > 0.0 && dt < best.0 {
            best = (dt, why);
        }
    };
    let speed = c + v_max;
    if speed > 0.0 {
        consider(params.cfl_factor * h / speed, DtLimit::Cfl);
    }
    let nu = params.kinematic_viscosity.max(params.boundary_viscosity);
    let coefficient = viscous_dt_coefficient(params.solver);
    if nu > 0.0 && coefficient > 0.0 {
        consider(
            params.viscous_dt_factor * coefficient * h * h / nu,
            DtLimit::Viscous,
        );
    }
    if a_max > 0.0 {
        consider(params.force_dt_factor * (h / a_max).sqrt(), DtLimit::Force);
    }
    if params.solver == SolverKind::Pbf && v_approach > 0.0 {
        consider(
            params.pbf_approach * params.spacing / v_approach,
            DtLimit::Approach,
        );
    }
    best
}

/// C of the viscous condition dt ≤ factor · C h²/ν (h the support radius), 0 where the
/// solver has no explicit viscosity (pbf).
///
/// Forward Euler on dv/dt = −ν L v is stable while dt ν λ_max ≤ 2, λ_max the largest
/// eigenvalue of the discrete operator L on the rest lattice (spacing h/2):
/// - mueller2003, the visc-kernel Laplacian (Müller et al. 2003 eq. 22): λ_max h² ≈ 15 ·
///   2, so dt < h²/(15ν) ≈ 0.067 h²/ν; C = 0.125 (Monaghan 1992's rule as written), 0.0625
///   at the default factor ½.
/// - wcsph and dfsph, Monaghan's viscosity 2(d+2)ν Σ_j V_j (v_ij·x_ij)/(r² + 0.01h²)∇W_ij
///   with the cubic spline: the mode that alternates from one lattice plane to the next has
///   λ_max h² = 57.0, so dt < 0.035 h²/ν (`the_monaghan_viscosity_is_stable_at_its_step`).
///   Monaghan's and Morris et al. 1997's 0.125 h_s²/ν is for the smoothing length h_s, half
///   our support radius: 0.03125 h²/ν, which C = 0.0625 gives at the default factor ½. With
///   0.125 h²/ν (the rule applied to the support radius) the step was 1.8× the stable one:
///   where the viscous condition set the step, a head-on collision of two blobs gained 42 %
///   kinetic energy (the accuracy report's drift case, dfsph at level 3).
pub fn viscous_dt_coefficient(solver: SolverKind) -> f32 {
    match solver {
        SolverKind::Mueller2003 => 0.125,
        SolverKind::Wcsph | SolverKind::Dfsph => 0.0625,
        SolverKind::Pbf => 0.0,
    }
}

/// How far a substep may exceed its limit rather than add a substep: the limits are
/// stability bounds with factors of order one, not to 1e-4. Without it a clock of 0.0166667 s
/// against `dt_max` = 1/240 s (4 × 1/240 = 0.01666667) took 5 substeps a frame, not 4: a
/// quarter more work for 8e-7 s.
pub const LIMIT_SLACK: f32 = 1e-4;

/// A substep of [`crate::FrameSubsteps::Carry`] with `remaining` s of the frame owed: the
/// whole limit, which may run past the frame, or `remaining` itself where it is within
/// [`LIMIT_SLACK`] of the limit (so that a frame of whole limits ends on the frame).
pub fn carried_substep(remaining: f32, dt_limit: f32) -> f32 {
    if (remaining - dt_limit).abs() <= LIMIT_SLACK * dt_limit {
        remaining
    } else {
        dt_limit
    }
}

/// Split `frame_dt` into `n` equal substeps no longer than `dt_limit` (to [`LIMIT_SLACK`]),
/// with n ≤ `max_substeps`. Returns (n, dt) with n·dt = frame_dt, unless the cap binds: then
/// (max_substeps, dt_limit), and the frame simulates only n·dt_limit < frame_dt ("a huge
/// requested frame dt: substepping caps it"). `frame_dt` ≤ 0 gives (0, 0).
pub fn substeps_for_frame(frame_dt: f32, dt_limit: f32, max_substeps: u32) -> (u32, f32) {
    if !(frame_dt > 0.0) || !(dt_limit > 0.0) || max_substeps == 0 {
        return (0, 0.0);
    }
    let n = (frame_dt / dt_limit * (1.0 - LIMIT_SLACK)).ceil();
    // Guard against n·dt drifting above the limit through rounding of the division.
    let n = if n.is_finite() { n.max(1.0) } else { f32::MAX };
    if n > max_substeps as f32 {
        (max_substeps, dt_limit)
    } else {
        let n = n as u32;
        (n, frame_dt / n as f32)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pbf_limits_how_far_neighbours_close_in_per_substep() {
        let p = SphParams::for_solver(SolverKind::Pbf);
        let h = p.support_radius();
        // Nothing approaching: the cap.
        assert_eq!(adaptive_dt(&p, h, 0.0, 1.0, 0.0, 0.0).1, DtLimit::Max);
        // Neighbours closing in at 4 m/s: a spacing in spacing/4 s.
        let (dt, why) = adaptive_dt(&p, h, 0.0, 4.0, 0.0, 4.0);
        assert_eq!(why, DtLimit::Approach);
        assert!((dt - p.pbf_approach * p.spacing / 4.0).abs() < 1e-9);
        // Off at 0, and only for pbf.
        let off = SphParams {
            pbf_approach: 0.0,
            ..p.clone()
        };
        assert_ne!(
            adaptive_dt(&off, h, 0.0, 4.0, 0.0, 4.0).1,
            DtLimit::Approach
        );
        let dfsph = SphParams::for_solver(SolverKind::Dfsph);
        let h = dfsph.support_radius();
        assert_ne!(
            adaptive_dt(&dfsph, h, 0.0, 4.0, 0.0, 40.0).1,
            DtLimit::Approach
        );
    }

    #[test]
    fn conditions_pick_the_smallest() {
        let p = SphParams {
            kinematic_viscosity: 0.0,
            ..Default::default()
        };
        let h = 0.05;
        // Fluid at rest, no force: dt_max.
        assert_eq!(
            adaptive_dt(&p, h, 0.0, 0.0, 0.0, 0.0),
            (p.dt_max, DtLimit::Max)
        );
        // Sound speed 40 m/s: CFL 0.4·0.05/40 = 5e-4.
        let (dt, why) = adaptive_dt(&p, h, 40.0, 0.0, 0.0, 0.0);
        assert_eq!(why, DtLimit::Cfl);
        assert!((dt - 5e-4).abs() < 1e-8);
        // Viscous (wcsph): 0.5·0.0625·0.0025/1 = 7.8125e-5.
        let pv = SphParams {
            kinematic_viscosity: 1.0,
            ..p.clone()
        };
        let (dt, why) = adaptive_dt(&pv, h, 40.0, 0.0, 0.0, 0.0);
        assert_eq!(why, DtLimit::Viscous);
        assert!((dt - 7.8125e-5).abs() < 1e-9);
        // Force: 0.25·√(0.05/1e4) = 5.59e-4 vs CFL with v = 10: 0.02/50 = 4e-4 → CFL.
        let (dt, why) = adaptive_dt(&p, h, 40.0, 10.0, 1e4, 0.0);
        assert_eq!(why, DtLimit::Cfl);
        assert!((dt - 4e-4).abs() < 1e-8);
        let (dt, why) = adaptive_dt(&p, h, 0.0, 0.0, 1e6, 0.0);
        assert_eq!(why, DtLimit::Force);
        assert!((dt - 0.25 * (0.05f32 / 1e6).sqrt()).abs() < 1e-9);
        // Non-finite input never produces NaN.
        let (dt, _) = adaptive_dt(&p, h, 0.0, f32::INFINITY, f32::NAN, 0.0);
        assert!(dt.is_finite() && dt > 0.0);
    }

    #[test]
    fn substeps_cover_the_frame_exactly() {
        for (frame, lim) in [
            (1.0 / 60.0, 4e-4),
            (1.0 / 60.0, 1.0),
            (0.01, 0.01),
            (0.02, 0.003),
            (0.0166667, 1.0 / 240.0),
        ] {
            let (n, dt) = substeps_for_frame(frame, lim, 1000);
            assert!(
                n >= 1 && dt <= lim * (1.0 + LIMIT_SLACK),
                "{frame} {lim}: {n} {dt}"
            );
            assert!((n as f32 * dt - frame).abs() < 1e-6 * frame);
            // Not more substeps than needed.
            assert!(n == 1 || frame / (n - 1) as f32 > lim);
        }
        assert_eq!(substeps_for_frame(0.0, 1e-3, 10), (0, 0.0));
        // A frame a hair longer than four limits takes four substeps.
        assert_eq!(substeps_for_frame(0.0166667, 1.0 / 240.0, 1000).0, 4);
    }

    #[test]
    fn a_carried_substep_takes_its_whole_limit_unless_the_frame_ends_within_the_slack() {
        let lim = 1.0 / 120.0;
        // Whatever the frame owes, the whole limit: 1.5 limits take two, running past.
        assert_eq!(carried_substep(1.5 * lim, lim), lim);
        assert_eq!(carried_substep(0.5 * lim, lim), lim);
        assert_eq!(carried_substep(3.0 * lim, lim), lim);
        // A frame of whole limits ends on the frame, not a rounding residue past it.
        for r in [
            lim * (1.0 + 0.5 * LIMIT_SLACK),
            lim * (1.0 - 0.5 * LIMIT_SLACK),
        ] {
            assert_eq!(carried_substep(r, lim), r);
        }
        assert_eq!(carried_substep(lim * (1.0 + 2.0 * LIMIT_SLACK), lim), lim);
    }

    #[test]
    fn a_huge_requested_frame_dt_is_capped() {
        let (n, dt) = substeps_for_frame(10.0, 1e-3, 200);
        assert_eq!((n, dt), (200, 1e-3));
        assert!(n as f32 * dt < 10.0);
    }
}
