//! A column of water at rest in a closed tank must stay at rest (docs/validation.md: p = ρ g h):
//! the hydrostatic case of `noctiluca_sph::validation`, with the test's own frames.
mod common;
use common::*;
use noctiluca_sph::params::{SolverKind, SphParams};
use noctiluca_sph::validation::{Observer, hydrostatic_column};

/// 10×10×10 particles (s = 2 cm) filling a 0.2 m cube at the bottom of a 0.2×0.3×0.2 tank,
/// 1 s simulated (about 5 acoustic crossings for WCSPH, so waves from the start have decayed).
/// Pressures are fitted 5 cm from the side walls and the surface.
fn settle(solver: SolverKind, backend: Backend) {
    settle_with(solver, backend, |_| {});
}

fn settle_with(solver: SolverKind, backend: Backend, adjust: impl Fn(&mut SphParams)) {
    let (case, mut column) = hydrostatic_column(solver, 0.2, 0.2, 0.02, 0.05, 1.0);
    let mut sc = case.scenario;
    // The walls' force is measured below.
    sc.params.compute_boundary_forces = true;
    adjust(&mut sc.params);
    let n0 = sc.positions.len();
    let mut s = build_sim(&sc, backend);
    let mut snap = s.snapshot();
    let e0 = total_energy(&snap);
    let weight = n0 as f64 * s.particle_mass() as f64 * 9.81;
    let (mut force, mut max_err) = (0.0f64, 0.0f64);
    let mut e_max = e0;
    let name = format!("{solver}/{}", backend.as_str());
    let frame_dt = 1.0 / 60.0;
    let mut clock = FrameClock::new(frame_dt);
    // First half: frames of adaptive substeps, as the installation runs.
    let mut dt = frame_dt;
    for _ in 0..30 {
        let r = s.advance(frame_dt);
        if backend == Backend::Cpu {
            assert!(!r.capped && (r.simulated_time - frame_dt).abs() < 1e-6);
        }
        // GPU: carried time instead of the cap (see `FrameClock`).
        clock.check(backend, &r, &name);
        dt = dt.min(r.dt_min);
        max_err = max_err.max(r.max_density_error as f64);
        snap = s.snapshot();
        assert_sane(&snap, n0, &name);
        e_max = e_max.max(total_energy(&snap));
    }
    // Second half: 0.5 s of fixed substeps (the smallest adaptive one), the wall force
    // summed over every substep. A sample per frame is not enough: the force of one
    // substep scatters by ±5 % (DFSPH's solver residual, sound waves), and the GPU's
    // summation order makes each run a different sample.
    let substeps = (frame_dt / dt).ceil() as u32;
    let dt = frame_dt / substeps as f32;
    let mut steps = 0u32;
    for k in 1..=30u32 {
        for _ in 0..substeps {
            s.step(dt);
            force += s.boundary_force().y as f64;
            steps += 1;
        }
        snap = s.snapshot();
        assert_sane(&snap, n0, &name);
        e_max = e_max.max(total_energy(&snap));
        // The case's measures: mean compression (ρ − ρ0)⁺ / ρ0 (the solvers' own measure), and
        // pressure against height in the interior column (away from walls and surface).
        column.frame((30 + k) as f32 * frame_dt, &snap.state());
    }
    max_err = column.compression().iter().fold(max_err, |a, &c| a.max(c));
    clock.finish(backend, &name);
    // Mean compression: WCSPH with c0 = 10 √(2gH) compresses by gH/c0² = 0.5 % at the bottom
    // (0.25 % on average); DFSPH is held to its 0.1 % tolerance. 1 % (the target) is a bound
    // both must meet with room; mueller2003 (√k = 31.6 m/s) compresses similarly.
    // PBF projects its constraint a fixed number of times: with 2 substeps of 4 iterations a
    // frame, this 10-particle column stays 2.9 % compressed (8 iterations: 1.2 %; 4 substeps
    // of 4: 0.8 %); tests/pbf.rs checks that the iterations buy that.
    let bound = if solver == SolverKind::Pbf {
        0.04
    } else {
        0.01
    };
    assert!(max_err < bound, "{name}: mean density error {max_err}");
    // Momentum balance: the walls carry the weight. The time average over 0.5 s of a fluid
    // at rest must match within 2 % (measured 0.2–0.7 %: residual sloshing).
    let ratio = -force / steps as f64 / weight;
    assert!(
        (ratio - 1.0).abs() < 0.02,
        "{name}: wall force / weight = {ratio}"
    );
    // dp/dy = −ρ0 g. The pressure of one particle is noisy (acoustic waves, Jacobi residuals),
    // the fit over ~30 frames × 200 particles is not: 15 % (a wrong mirror factor, kernel or
    // mass gives 50–100 %). Fitting the slope ignores mueller2003's constant offset from the
    // poly6 lattice sum (1.0098 ρ0, i.e. k·10 Pa).
    let g = column.pressure_gradient().unwrap_or(f64::NAN);
    // Müller's symmetrisation estimates ½∇p, so its EOS pressure settles at twice the
    // physical one: the expected gradient is −2ρ0 g there (`Hydrostatic::expected_gradient`).
    let expect = column.expected_gradient();
    // mueller2003 gets 20 %: its poly6 density and spiky force do not match (measured 1.06–1.18
    // depending on the fit window).
    let tol = if solver == SolverKind::Mueller2003 {
        0.2
    } else {
        0.15
    };
    assert!(
        (g / expect - 1.0).abs() < tol,
        "{name}: dp/dy = {g}, expected {expect}"
    );
    // At rest: the mean speed decays to residual waves, far below free fall (√(2gH) ≈ 2 m/s).
    let v = mean_speed(&snap);
    assert!(v < 0.05, "{name}: mean speed {v}");
    // No energy growth: mechanical + stored elastic energy never exceeds the start by more
    // than 1 % (symplectic Euler's bounded energy oscillation).
    assert!(e_max <= e0 * 1.01, "{name}: energy {e_max} > {e0}");
    println!(
        "{name}: err {max_err:.4} F/W {ratio:.4} dp/dy {g:.0} v {v:.4} Emax/E0 {:.4}",
        e_max / e0
    );
}

#[test]
fn hydrostatic_mueller2003_cpu() {
    settle(SolverKind::Mueller2003, Backend::Cpu);
}

#[test]
fn hydrostatic_wcsph_cpu() {
    settle(SolverKind::Wcsph, Backend::Cpu);
}

#[test]
fn hydrostatic_dfsph_cpu() {
    settle(SolverKind::Dfsph, Backend::Cpu);
}

/// DFSPH's warm start settles to the hydrostatic pressure when its solves converge tightly.
/// (At the default 0.1 % it does not: the resting column's dp/dy comes out 26 % too steep,
/// the cold start's 9 %; docs/sph.md.)
#[test]
fn hydrostatic_dfsph_warm_start_at_a_tight_tolerance_cpu() {
    settle_with(SolverKind::Dfsph, Backend::Cpu, |p| {
        p.warm_start = true;
        p.density_tolerance = 1e-4;
    });
}

/// PBF at its real-time step: two substeps per 60 Hz frame, four iterations each.
#[test]
fn hydrostatic_pbf_cpu() {
    settle_with(SolverKind::Pbf, Backend::Cpu, |p| p.dt_max = 1.0 / 120.0);
}

/// PBF with 3 iterations and the guard (`pbf_guard` 1.5 %): this column sits near the guard
/// (4 iterations leave it 2.7 % compressed), which must not shake it. Without the guard's
/// margin (off again only under half of it) it switched every substep or two and the
/// column's mean speed was 0.075 m/s; 3 iterations alone gave 0.073, 4 gave 0.033.
#[test]
fn hydrostatic_pbf_guarded_cpu() {
    settle_with(SolverKind::Pbf, Backend::Cpu, |p| {
        p.dt_max = 1.0 / 120.0;
        p.pbf_iterations = 3;
        p.pbf_guard = 0.015;
    });
}

#[test]
fn hydrostatic_mueller2003_gpu() {
    settle(SolverKind::Mueller2003, Backend::Gpu);
}

#[test]
fn hydrostatic_wcsph_gpu() {
    settle(SolverKind::Wcsph, Backend::Gpu);
}

#[test]
fn hydrostatic_dfsph_gpu() {
    settle(SolverKind::Dfsph, Backend::Gpu);
}

#[test]
fn hydrostatic_pbf_gpu() {
    settle_with(SolverKind::Pbf, Backend::Gpu, |p| p.dt_max = 1.0 / 120.0);
}
