//! The CpuSolver API: validation, ids, velocity inputs, derived fields, the reference scene.
mod common;
use common::*;
use glam::Vec3;
use noctiluca_sph::cpu::{CpuSolver, DerivedFields, VelocityInput};
use noctiluca_sph::params::{SolverKind, SphParams};
use noctiluca_sph::setup::{Scenario, lattice_block};

#[test]
fn rejects_invalid_input() {
    let t = tank(1.0, 1.0, 1.0);
    let p = SphParams::default();
    assert!(CpuSolver::new(p.clone(), t, &[Vec3::splat(0.5)], &[]).is_err());
    assert!(CpuSolver::new(p.clone(), t, &[Vec3::splat(1.5)], &[Vec3::ZERO]).is_err());
    assert!(CpuSolver::new(p.clone(), t, &[Vec3::splat(0.5)], &[Vec3::NAN]).is_err());
    let bad = SphParams {
        spacing: -1.0,
        ..p.clone()
    };
    assert!(CpuSolver::new(bad, t, &[Vec3::splat(0.5)], &[Vec3::ZERO]).is_err());
    let empty = CpuSolver::new(p, t, &[], &[]).unwrap();
    assert!(empty.is_empty());
}

#[test]
fn ids_follow_particles_across_reorders() {
    let sc = Scenario::new(tank(0.3, 0.3, 0.1), params(SolverKind::Wcsph, 0.025)).block(
        Vec3::ZERO,
        Vec3::new(0.1, 0.2, 0.1),
        Vec3::ZERO,
    );
    let mut s = build(&sc);
    let by_id = |s: &CpuSolver| {
        let mut v = vec![Vec3::ZERO; s.len()];
        for (k, &id) in s.particle_ids().iter().enumerate() {
            v[id as usize] = s.positions()[k].truncate();
        }
        v
    };
    let before = by_id(&s);
    // Slot 0 initially holds input particle ids[0]; its input position matches.
    assert_eq!(before, sc.positions);
    for _ in 0..5 {
        let dt = s.dt_limit();
        let vmax = max_speed(&s);
        let a = by_id(&s);
        s.step(dt);
        let b = by_id(&s);
        // Each particle moved by at most dt·(v_max + dt·a): a wrong permutation would teleport.
        let bound = dt * (vmax + dt * 1e3) + 1e-6;
        for (x, y) in a.iter().zip(&b) {
            assert!(
                (*x - *y).length() <= bound,
                "moved {} > {bound}",
                (*x - *y).length()
            );
        }
    }
}

#[test]
fn a_velocity_input_at_an_infinite_rate_sets_the_velocity() {
    for solver in [SolverKind::Mueller2003, SolverKind::Wcsph] {
        let sc = Scenario::new(tank(0.3, 0.3, 0.1), params(solver, 0.025)).block(
            Vec3::ZERO,
            Vec3::new(0.3, 0.1, 0.1),
            Vec3::ZERO,
        );
        let mut s = build(&sc);
        let inp = VelocityInput {
            center: Vec3::new(0.15, 0.05, 0.05),
            radius: 0.04,
            velocity: Vec3::new(0.0, 0.0, 0.5),
            rate: f32::INFINITY,
        };
        s.set_velocity_inputs(&[inp]);
        let inside: Vec<bool> = s
            .positions()
            .iter()
            .map(|x| (x.truncate() - inp.center).length() < inp.radius)
            .collect();
        let ids = s.particle_ids().to_vec();
        s.step(1e-4);
        assert!(inside.iter().any(|&b| b));
        for (k, &id) in s.particle_ids().iter().enumerate() {
            let was = inside[ids.iter().position(|&i| i == id).unwrap()];
            let v = s.velocities()[k].truncate();
            if was {
                // Explicit solvers blend after the force update: exactly the target.
                assert!((v - inp.velocity).length() < 1e-6, "{solver}: {v}");
            } else {
                assert!(v.z.abs() < 0.1, "{solver}: outside got {v}");
            }
        }
    }
}

#[test]
fn derived_fields_only_when_asked_and_shear_of_simple_shear() {
    for solver in SolverKind::ALL {
        let prm = params(solver, 0.02);
        // u = (γ̇ y, 0, 0) on a lattice block; measure in the interior (2 h from every face).
        let gamma = 3.0f32;
        let pts = lattice_block(Vec3::ZERO, Vec3::splat(0.3), 0.02, 0.01);
        let vel: Vec<Vec3> = pts
            .iter()
            .map(|p| Vec3::new(gamma * p.y, 0.0, 0.0))
            .collect();
        let mut s = CpuSolver::new(prm, tank(0.3, 0.3, 0.3), &pts, &vel).unwrap();
        assert!(s.speed().is_empty() && s.shear_rate().is_empty());
        s.set_derived(DerivedFields {
            speed: true,
            shear_rate: true,
        });
        s.update_derived();
        let mut n = 0;
        for (k, x) in s.positions().iter().enumerate() {
            let x = x.truncate();
            assert!((s.speed()[k] - s.velocities()[k].truncate().length()).abs() < 1e-6);
            if x.cmpgt(Vec3::splat(0.08)).all() && x.cmplt(Vec3::splat(0.22)).all() {
                // The estimate is exact up to the lattice sum of V (x_j − x_i)_y ∂_yW, ≈ 1.02 for
                // the cubic and ≈ 0.95 for the spiky gradient at h = 2s: 3 % and 7 %.
                let tol = if solver == SolverKind::Mueller2003 {
                    0.07
                } else {
                    0.03
                };
                let g = s.shear_rate()[k];
                assert!((g / gamma - 1.0).abs() < tol, "{solver}: shear {g} at {x}");
                n += 1;
            }
        }
        assert!(n > 100);
    }
}

#[test]
fn reference_dam_break_builds_and_steps() {
    // docs/validation.md, n = 17: 10,404 particles. On the lattice the interior density is ρ0 to the
    // kernel's lattice sum (cubic: 1 ± 1e-3), which checks mass, spacing and support together.
    let mut sc = Scenario::dam_break(17, SolverKind::Wcsph);
    sc.params.compute_boundary_forces = true;
    let mut s = build(&sc);
    assert_eq!(s.len(), 10_404);
    let r = 0.25 / 19.0;
    let mut interior = 0;
    for (x, d) in s.positions().iter().zip(s.densities()) {
        let x = x.truncate();
        if x.cmpgt(Vec3::splat(0.1)).all() && x.cmplt(Vec3::new(0.4, 0.9, 0.4)).all() {
            assert!((d / 1000.0 - 1.0).abs() < 2e-3, "density {d} at {x}");
            interior += 1;
        }
    }
    assert!(interior > 1000);
    assert!((s.params().support_radius() - 4.0 * r).abs() < 1e-7);
    let rep = s.advance(1.0 / 240.0);
    assert!(rep.substeps >= 1 && (rep.simulated_time - 1.0 / 240.0).abs() < 1e-7);
    assert_sane(&s, 10_404, "dam break");
    // Walls carry at most the weight (the block starts at rest, 3r off the floor).
    let w = 10_404.0 * s.particle_mass() * 9.81;
    let fy = s.boundary().total_force().y;
    assert!(fy.abs() < 2.0 * w, "wall force {fy} N, weight {w} N");
}

/// The walls' forces are a pass nothing in a running scene reads: off unless asked for.
#[test]
fn boundary_forces_are_skipped_by_default() {
    let prm = params(SolverKind::Wcsph, 0.025);
    assert!(!prm.compute_boundary_forces);
    let sc = Scenario::new(tank(0.2, 0.2, 0.1), prm).block(
        Vec3::ZERO,
        Vec3::new(0.1, 0.1, 0.1),
        Vec3::ZERO,
    );
    let mut s = build(&sc);
    s.advance(1.0 / 60.0);
    assert_eq!(s.boundary().total_force(), Vec3::ZERO);
}

/// Gravity changed live (`Water::set_live`, as a control surface does) takes on both
/// backends and for each solver's own viscosity: water under an upward gravity rises,
/// and a key of another solver, a bad value or a key that cannot change is refused with
/// nothing changed.
#[test]
fn live_gravity_and_viscosity_take_on_both_backends() {
    use noctiluca_engine::scene::Tank as EngineTank;
    use noctiluca_sph::{Backend, FluidBlock, Water, WaterConfig};
    let tank = EngineTank {
        min: Vec3::ZERO,
        max: Vec3::new(0.2, 0.4, 0.1),
    };
    let ctx = gpu_context();
    for backend in [Backend::Cpu, Backend::Gpu] {
        for solver in [SolverKind::Wcsph, SolverKind::Pbf] {
            let config = WaterConfig {
                backend,
                params: SphParams {
                    solver,
                    spacing: 0.025,
                    ..Default::default()
                },
                blocks: vec![FluidBlock {
                    min: Vec3::ZERO,
                    max: Vec3::new(0.2, 0.1, 0.1),
                    velocity: Vec3::ZERO,
                }],
                ..Default::default()
            };
            let mut w = Water::new(config, &tank, Some(&ctx)).unwrap();
            let (viscosity, other) = match solver {
                SolverKind::Pbf => ("xsph", "kinematic_viscosity"),
                _ => ("kinematic_viscosity", "xsph"),
            };
            w.set_live("gravity", "[0.0, 9.81, 0.0]").unwrap();
            w.set_live(viscosity, "0.01").unwrap();
            let e = w.set_live(other, "0.01").unwrap_err();
            assert!(e.contains(&format!("`water.{other}`")), "{e}");
            let e = w.set_live("gravity", "[0.0, 1e9, 0.0]").unwrap_err();
            assert!(e.contains("out of range"), "{e}");
            let e = w.set_live("spacing", "0.01").unwrap_err();
            assert!(e.contains("cannot be set live"), "{e}");
            assert_eq!(w.config.params.gravity, Vec3::new(0.0, 9.81, 0.0));
            for _ in 0..6 {
                w.advance(1.0 / 60.0);
            }
            let s = w.snapshot();
            let vy = s.velocities.iter().map(|v| v.y).sum::<f32>() / s.velocities.len() as f32;
            assert!(
                vy > 0.3,
                "{backend:?} {solver:?}: mean vy {vy} under upward gravity"
            );
        }
    }
}
