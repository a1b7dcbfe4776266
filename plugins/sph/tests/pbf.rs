//! Position-based fluids (`cpu/pbf.rs`): what its state reports after a frame, and what its
//! iterations buy.

mod common;
use common::per_id;
use glam::Vec3;
use noctiluca_sph::kernels::KernelConstants;
use noctiluca_sph::params::SolverKind;
use noctiluca_sph::setup::Scenario;
use noctiluca_sph::{CpuSolver, DerivedFields, StepReport};

/// The reference dam break at n = 6 (700 particles), with `iterations` per substep.
fn dam_break(iterations: u32) -> CpuSolver {
    let mut sc = Scenario::dam_break(6, SolverKind::Pbf);
    sc.params.pbf_iterations = iterations;
    CpuSolver::new(sc.params.clone(), sc.tank, &sc.positions, &sc.velocities).unwrap()
}

/// ρ_i by brute force over every fluid and wall particle (Akinci eq. 6 with the cubic spline).
fn density_at(s: &CpuSolver, x: Vec3) -> f32 {
    let kc = KernelConstants::new(s.params().support_radius());
    let fluid: f32 = s
        .positions()
        .iter()
        .map(|p| s.particle_mass() * kc.cubic((x - p.truncate()).length()))
        .sum();
    let b = s.boundary();
    let walls: f32 = b
        .positions()
        .iter()
        .zip(&b.psi)
        .map(|(p, psi)| psi * kc.cubic((x - p.truncate()).length()))
        .sum();
    fluid + walls
}

/// The densities a frame leaves (read by the glow's derived fields, the renderer's density
/// view and the export) are those of the particles in the same slots, at their positions
/// at the end of the frame. PBF's come from its last substep's final sweep, over rows built
/// at the substep's predicted positions: a pair that came within h during the iterations
/// is missing from them, where W is near 0. Measured over 12 frames: none beyond rounding
/// in the first 6, then, as the water hits the far wall, up to a tenth of the particles, by
/// up to 6e-5 (the density error PBF reports and corrects is ~1e-2). All the densities
/// from before its last correction were off, by up to 9e-6.
#[test]
fn densities_after_a_frame_belong_to_the_particles_in_their_slots() {
    for solver in [SolverKind::Pbf, SolverKind::Dfsph] {
        let sc = Scenario::dam_break(6, solver);
        let mut s =
            CpuSolver::new(sc.params.clone(), sc.tank, &sc.positions, &sc.velocities).unwrap();
        s.set_derived(DerivedFields {
            speed: true,
            shear_rate: true,
        });
        for frame in 0..12 {
            s.advance(1.0 / 60.0);
            let off: Vec<f32> = s
                .positions()
                .iter()
                .zip(s.densities())
                .map(|(p, &rho)| (density_at(&s, p.truncate()) - rho).abs() / rho)
                .collect();
            // Rounding (summation order) is ~2e-7.
            let beyond = off.iter().filter(|&&e| e > 2e-6).count();
            let worst = off.iter().copied().fold(0.0f32, f32::max);
            eprintln!(
                "{solver}, frame {frame}: densities within {worst:.1e} of their particles', \
                 {beyond} of {} beyond rounding",
                off.len()
            );
            let (most, all) = match solver {
                SolverKind::Pbf => (off.len() / 5, 2e-4),
                _ => (0, 2e-6),
            };
            assert!(
                beyond <= most && worst < all,
                "{solver}, frame {frame}: {beyond} densities beyond rounding, one {worst} off"
            );
        }
    }
}

/// A PBF frame's derived fields come from the rows its last substep built at the predicted
/// positions and its final sweep evaluated at the moved ones, with no sort and build of
/// their own. Against rows built afresh at the final positions (`update_derived`) they
/// miss only the pairs that came within h during the iterations, where ∇W is near 0: the
/// densities to a few 1e-5 (`densities_after_a_frame_belong_to_the_particles_in_their_slots`),
/// most shear rates to rounding, and the rest within a few tenths of a per cent of the
/// largest (measured after 12 frames: 20 of 504 particles, by up to 0.18 %).
#[test]
fn a_pbf_frames_derived_fields_are_those_of_rows_built_afresh_but_for_pairs_at_h() {
    let mut s = dam_break(4);
    s.set_derived(DerivedFields {
        speed: true,
        shear_rate: true,
    });
    let by_id = |s: &CpuSolver, vals: &[f32]| per_id(vals, s.particle_ids());
    for _ in 0..12 {
        s.advance(1.0 / 60.0);
    }
    let (shear, density) = (by_id(&s, s.shear_rate()), by_id(&s, s.densities()));
    s.update_derived();
    let (afresh, density_afresh) = (by_id(&s, s.shear_rate()), by_id(&s, s.densities()));
    let max = afresh.iter().copied().fold(0.0f32, f32::max);
    assert!(max > 1.0, "the falling column shears ({max} 1/s)");
    let off: Vec<f32> = shear
        .iter()
        .zip(&afresh)
        .map(|(a, b)| (a - b).abs())
        .filter(|&d| d > 1e-5 * max)
        .collect();
    let worst = off.iter().copied().fold(0.0f32, f32::max);
    eprintln!(
        "{} of {} shear rates off by more than rounding, by up to {worst:.1e} of {max:.1} 1/s",
        off.len(),
        shear.len()
    );
    assert!(
        off.len() * 10 < shear.len(),
        "{} of {}",
        off.len(),
        shear.len()
    );
    assert!(worst < 5e-3 * max, "a shear rate off by {worst} (of {max})");
    for (a, b) in density.iter().zip(&density_afresh) {
        assert!((a - b).abs() < 2e-4 * b, "density {a} against {b}");
    }
}

/// What PBF's accuracy costs: the same 0.2 s of a dam break with 2 and with 8 iterations per
/// substep; the mean compression left after each substep falls with the iterations.
#[test]
fn more_iterations_leave_the_water_less_compressed() {
    let run = |iterations| {
        let mut s = dam_break(iterations);
        let mut worst = StepReport::default();
        for _ in 0..12 {
            let r = s.advance(1.0 / 60.0);
            worst.max_density_error = worst.max_density_error.max(r.max_density_error);
            worst.iterations += r.iterations;
            worst.substeps += r.substeps;
        }
        worst
    };
    let (two, eight) = (run(2), run(8));
    eprintln!(
        "2 iterations: error {:.4}; 8: {:.4}",
        two.max_density_error, eight.max_density_error
    );
    assert_eq!(two.iterations, 2 * two.substeps);
    assert_eq!(eight.iterations, 8 * eight.substeps);
    assert!(
        eight.max_density_error < 0.5 * two.max_density_error,
        "2 iterations: {}, 8: {}",
        two.max_density_error,
        eight.max_density_error
    );
}

/// The accuracy report's drift case at level 2 (3,456 particles): two blobs meet head-on
/// without gravity at 1 m/s, and the collision may only dissipate kinetic energy. At PBF's
/// real-time step (1/120 s) the blobs close in by a particle spacing in one substep; the
/// projection then throws them apart faster than they met. The approach condition
/// (`pbf_approach`, 0.9 spacings per substep) keeps the energy; without it, and at a whole
/// spacing per substep (each substep takes its whole limit: `FrameSubsteps::Carry`), the
/// collision gains tens of per cent. Returns (energy growth, energy at the end over the
/// start).
fn colliding_blobs(approach: f32) -> (f64, f64) {
    let (mut case, mut drift) = noctiluca_sph::validation::drift(SolverKind::Pbf, 2, 1.0);
    assert_eq!(
        case.scenario.params.frame_substeps,
        noctiluca_sph::FrameSubsteps::Carry
    );
    case.scenario.params.pbf_approach = approach;
    case.observe_on_cpu(&mut drift).unwrap();
    (drift.energy_growth(), drift.energy_end_over_start())
}

#[test]
fn colliding_blobs_keep_their_energy_when_neighbours_may_close_in_under_a_spacing_per_substep() {
    let (growth, end) = colliding_blobs(noctiluca_sph::params::PBF_APPROACH);
    eprintln!("with the approach condition: growth {growth:.2e}, end {end:.3}");
    assert!(growth < 1e-3, "energy growth {growth}");
    assert!(end < 0.9, "the collision dissipates: {end}");
    for approach in [1.0, 0.0] {
        let (growth, _) = colliding_blobs(approach);
        eprintln!("{approach} spacings per substep (0: no limit): growth {growth:.2e}");
        assert!(
            growth > 0.1,
            "at {approach} the case no longer shows the gain: {growth}"
        );
    }
}

/// The guard (`pbf_guard`) against the failure it is for: the reference dam break at n = 15
/// (7,200 particles, a 1 m column 38 layers deep) with 2 iterations a substep, the first
/// 0.5 s. The iterations cannot hold the column at 1/120 s: its mean compression grows with
/// each substep, springs back and grows further, until the spring-back throws particles out
/// far faster than anything in a dam break moves. With the guard, the substeps that follow a
/// compression above 1.5 % run 4 iterations (until one leaves less than half of it): the
/// fastest particle moves 1.4 times as fast as with 4 iterations in every substep, against
/// 4 times without the guard. Returns (the fastest particle of any frame, the mean
/// iterations per substep).
fn dam_break_at_n15(iterations: u32, guard: f32) -> (f32, f64) {
    let mut sc = Scenario::dam_break(15, SolverKind::Pbf);
    sc.params.pbf_iterations = iterations;
    sc.params.pbf_guard = guard;
    let mut s = CpuSolver::new(sc.params.clone(), sc.tank, &sc.positions, &sc.velocities).unwrap();
    let (mut fastest, mut iterations, mut substeps) = (0.0f32, 0u64, 0u64);
    for _ in 0..30 {
        let r = s.advance(1.0 / 60.0);
        iterations += r.iterations as u64;
        substeps += r.substeps as u64;
        let v = s
            .velocities()
            .iter()
            .map(|v| v.truncate().length())
            .fold(0.0f32, f32::max);
        fastest = fastest.max(v);
    }
    (fastest, iterations as f64 / substeps.max(1) as f64)
}

#[test]
fn the_guard_keeps_a_deep_column_from_blowing_up_with_too_few_iterations() {
    let (guarded, per_substep) = dam_break_at_n15(2, 0.015);
    let (unguarded, _) = dam_break_at_n15(2, 0.0);
    let (four, _) = dam_break_at_n15(4, 0.0);
    eprintln!(
        "2 iterations: fastest {unguarded:.2} m/s; with the guard {guarded:.2} m/s at {per_substep:.2} iterations a substep; 4 iterations: {four:.2} m/s"
    );
    assert!(guarded < 1.75 * four, "with the guard: {guarded} m/s");
    assert!(
        unguarded > 3.0 * four,
        "without the guard the case no longer blows up: {unguarded} m/s"
    );
    // It doubles some substeps, not all.
    assert!(per_substep > 2.0 && per_substep < 4.0, "{per_substep}");
}

/// The frame budget's last PBF rung gives up the guard (`budget.rs`): from the next substep
/// on, none runs doubled, not even one the guard had armed before.
#[test]
fn a_guard_given_up_doubles_no_more_substeps() {
    let mut sc = Scenario::dam_break(8, SolverKind::Pbf);
    sc.params.pbf_iterations = 2;
    // So low that every substep after a compressed one is doubled.
    sc.params.pbf_guard = 1e-5;
    let mut s = CpuSolver::new(sc.params.clone(), sc.tank, &sc.positions, &sc.velocities).unwrap();
    let frame = 1.0 / 60.0;
    // The column falls free at first; once it lands, every substep is doubled.
    let doubled = (0..60).any(|_| {
        let r = s.advance(frame);
        r.iterations == 4 * r.substeps
    });
    assert!(doubled, "no frame of doubled substeps");
    let mut given_up = noctiluca_sph::budget::Accuracy::of(s.params());
    given_up.pbf_guard = 0.0;
    s.set_accuracy(given_up);
    for _ in 0..3 {
        let r = s.advance(frame);
        assert_eq!(r.iterations, 2 * r.substeps, "{r:?}");
    }
}
