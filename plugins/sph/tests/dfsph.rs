//! DFSPH's warm start (docs/sph.md): at the same tolerance it needs fewer iterations, and the
//! water does the same.

use noctiluca_sph::params::SolverKind;
use noctiluca_sph::setup::Scenario;
use noctiluca_sph::{CpuSolver, StepReport};

/// The reference dam break at n = 8 (1,152 particles) for `frames` frames of 1/60 s.
/// Returns the summed reports, the largest density error and the front's position (m).
fn dam_break(warm_start: bool, frames: usize) -> (StepReport, f32, f32) {
    let mut sc = Scenario::dam_break(8, SolverKind::Dfsph);
    sc.params.warm_start = warm_start;
    let mut s = CpuSolver::new(sc.params.clone(), sc.tank, &sc.positions, &sc.velocities).unwrap();
    let mut total = StepReport::default();
    let mut worst = 0.0f32;
    for _ in 0..frames {
        let r = s.advance(1.0 / 60.0);
        total.substeps += r.substeps;
        total.iterations += r.iterations;
        total.simulated_time += r.simulated_time;
        worst = worst.max(r.max_density_error);
    }
    let front = s.positions().iter().map(|p| p.x).fold(0.0, f32::max);
    (total, worst, front)
}

#[test]
fn the_warm_start_needs_fewer_iterations_for_the_same_water() {
    // 0.4 s: the column falls, spreads and reaches the far half of the floor.
    let frames = 24;
    let (cold, cold_err, cold_front) = dam_break(false, frames);
    let (warm, warm_err, warm_front) = dam_break(true, frames);
    let per = |r: &StepReport| r.iterations as f32 / r.substeps.max(1) as f32;
    eprintln!(
        "cold: {} substeps, {:.2} iterations each, error ≤ {cold_err:.2e}, front at {cold_front:.3} m",
        cold.substeps,
        per(&cold)
    );
    eprintln!(
        "warm: {} substeps, {:.2} iterations each, error ≤ {warm_err:.2e}, front at {warm_front:.3} m",
        warm.substeps,
        per(&warm)
    );
    assert!(
        (warm.simulated_time - cold.simulated_time).abs() < 1e-4,
        "both cover the same time"
    );
    assert!(
        per(&warm) < 0.85 * per(&cold),
        "warm {} vs cold {} iterations per substep",
        per(&warm),
        per(&cold)
    );
    // The same tolerance holds (the error of a converged solve is below it; a capped one
    // would show here).
    let tol = Scenario::dam_break(8, SolverKind::Dfsph)
        .params
        .density_tolerance;
    assert!(warm_err <= 1.5 * tol, "warm: density error {warm_err}");
    // And the water is where it was without the warm start, to a particle spacing.
    let spacing = Scenario::dam_break(8, SolverKind::Dfsph).params.spacing;
    assert!(
        (warm_front - cold_front).abs() < spacing,
        "front at {warm_front} m warm, {cold_front} m cold"
    );
}

/// The accuracy report's drift case at its finest level (11,664 particles): two blobs meet
/// head-on without gravity, and the collision may only dissipate kinetic energy. Its ν =
/// 0.01 m²/s makes the viscous condition set DFSPH's step; with that step at 0.125 h²/ν ×
/// ½ (1.8× the stable one for Monaghan's viscosity, `timestep::viscous_dt_coefficient`)
/// the collision gained 42 % kinetic energy.
#[test]
fn colliding_blobs_lose_kinetic_energy_at_the_finest_level() {
    let (case, mut drift) = noctiluca_sph::validation::drift(SolverKind::Dfsph, 3, 1.0);
    case.observe_on_cpu(&mut drift).unwrap();
    eprintln!(
        "energy growth {:.2e}, end {:.3} of the start, momentum drift {:.2e}",
        drift.energy_growth(),
        drift.energy_end_over_start(),
        drift.momentum_drift()
    );
    assert!(drift.energy_growth() < 1e-3, "{}", drift.energy_growth());
    assert!(drift.energy_end_over_start() < 0.9);
}
