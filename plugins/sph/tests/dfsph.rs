//! DFSPH's warm start (docs/sph.md): at the same tolerance it needs fewer iterations, and the
//! water does the same; its collisions only dissipate; a sealed tank's vortex decays at its
//! viscous rate.

use noctiluca_sph::params::SolverKind;
use noctiluca_sph::setup::Scenario;
use noctiluca_sph::validation::{Observer, viscous_decay};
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

/// The kinetic energy after each frame beside a case's own observer.
struct WithEnergy<O> {
    inner: O,
    mass: f32,
    energy: Vec<f64>,
}

impl<O: Observer> Observer for WithEnergy<O> {
    fn frame(&mut self, t: f32, state: &noctiluca_sph::Snapshot) {
        let m = self.mass as f64;
        let e = state
            .velocities
            .iter()
            .map(|v| 0.5 * m * v.truncate().length_squared() as f64)
            .sum();
        self.energy.push(e);
        self.inner.frame(t, state);
    }

    fn error(&self) -> Option<f64> {
        self.inner.error()
    }
}

/// The accuracy report's Taylor–Green cell fills its closed box. As its particles leave
/// their lattice the mean density creeps above ρ0 (0.09 % by 0.08 s at level 2), and no
/// velocity field in a closed box can lower it: a density solve for ρ0 ran to its 100
/// iterations without converging, its pushes took the kinetic energy to 1.5× the start
/// within 20 ms, and the fitted decay rate went from −0.57 to 1.9× the exact one with the
/// step. The solve now drives a fluid without a free surface to its mean density
/// (`CpuSolver::density_target`, docs/sph.md).
#[test]
fn a_vortex_filling_a_sealed_tank_decays_at_its_viscous_rate_whatever_the_step() {
    for (level, dt_factor) in [(1, 0.5), (1, 1.0), (1, 2.0), (2, 1.0)] {
        let (case, decay) = viscous_decay(SolverKind::Dfsph, level, dt_factor);
        let mass = case.scenario.params.particle_mass();
        let mut obs = WithEnergy {
            inner: decay,
            mass,
            energy: Vec::new(),
        };
        case.observe_on_cpu(&mut obs).unwrap();
        let (rate, exact) = (
            obs.inner.decay_rate().unwrap(),
            obs.inner.exact_decay_rate(),
        );
        let e0 = obs.energy[0];
        let peak = obs.energy.iter().cloned().fold(0.0, f64::max);
        eprintln!(
            "level {level}, dt factor {dt_factor}: decay rate {rate:.2}/s (exact {exact:.2}), peak energy {:.4} of the start",
            peak / e0
        );
        assert!(
            peak <= e0 * 1.001,
            "level {level} ×{dt_factor}: {}",
            peak / e0
        );
        assert!(
            (rate / exact - 1.0).abs() < 0.25,
            "level {level} ×{dt_factor}: {rate} against {exact}"
        );
    }
}
