//! Hard cases, each for all three solvers: no NaN/inf, every particle in the tank, particle
//! count conserved, bounded density error and speed, and — without input — no energy growth.
mod common;
use common::*;
use glam::Vec3;
use noctiluca_sph::cpu::{CpuSolver, VelocityInput};
use noctiluca_sph::params::{SolverKind, SphParams};
use noctiluca_sph::setup::{Scenario, lattice_block};

/// Limits one case asserts.
struct Limits {
    /// Bound on any particle's speed (m/s).
    v_max: f32,
    /// Bound on the per-substep mean compression (relative).
    density_error: f32,
    /// Allowed growth of mechanical + elastic energy, as a fraction of the initial; `None` where
    /// energy is put in (stirring) or stored in an unphysical start (overlap) — see the case.
    energy_growth: Option<f64>,
}

/// Runs `frames` frames of 1/60 s and checks the limits after every frame. Returns the solver
/// and the peak mean speed over the frames.
fn run(
    name: &str,
    sc: &Scenario,
    frames: u32,
    inputs: &[VelocityInput],
    lim: &Limits,
) -> (CpuSolver, f32) {
    let mut peak = 0.0f32;
    let n0 = sc.positions.len();
    let mut s = build(sc);
    s.set_velocity_inputs(inputs);
    let e0 = total_energy(&s);
    let tag = format!("{name}/{}", sc.params.solver);
    for f in 0..frames {
        let r = s.advance(1.0 / 60.0);
        assert_sane(&s, n0, &tag);
        assert!(
            !r.capped,
            "{tag}: frame {f} hit the substep cap ({} substeps)",
            r.substeps
        );
        peak = peak.max(mean_speed(&s));
        let v = max_speed(&s);
        assert!(v <= lim.v_max, "{tag}: frame {f} speed {v} > {}", lim.v_max);
        assert!(
            r.max_density_error <= lim.density_error,
            "{tag}: frame {f} density error {} > {}",
            r.max_density_error,
            lim.density_error
        );
        if let Some(g) = lim.energy_growth {
            let e = total_energy(&s);
            assert!(
                e <= e0 * (1.0 + g) + 1e-9,
                "{tag}: frame {f} energy {e} > {e0}·(1+{g})"
            );
        }
    }
    (s, peak)
}

fn p(solver: SolverKind) -> SphParams {
    params(solver, 0.025)
}

/// Density error bounds: WCSPH/mueller2003 compress by (v/c)² + gH/c² ≈ 1–3 % in an impact at
/// these Mach numbers; DFSPH is held to its tolerance unless it runs out of iterations.
fn err_bound(solver: SolverKind) -> f32 {
    match solver {
        SolverKind::Dfsph => 0.01,
        _ => 0.05,
    }
}

/// Allowed energy growth. wcsph and dfsph: symplectic Euler oscillates by O(dt) around the
/// true energy; 2 % of the initial (mostly potential energy above the floor) is far below what
/// an instability or a wrong sign produces (tens of percent within a few frames).
/// mueller2003 is not energy-conserving by construction: its density uses poly6 but its
/// pressure force the spiky gradient, so the force is not the gradient of the internal energy,
/// and an impact creates energy (measured: a +17 % peak when the thrown column hits the corner,
/// independent of dt and k, decaying afterwards). 25 % bounds that artefact; the unclamped
/// paper EOS or an instability exceeds it many times over (9× in the same case).
fn energy_growth(solver: SolverKind) -> Option<f64> {
    match solver {
        SolverKind::Mueller2003 => Some(0.25),
        _ => Some(0.02),
    }
}

#[test]
fn dam_break_slams_into_wall() {
    for solver in SolverKind::ALL {
        // 8×12×6 = 576 particles; front reaches the far wall (0.4 m away) after ≈ 0.25 s.
        let sc = Scenario::new(tank(0.6, 0.4, 0.15), p(solver)).block(
            Vec3::ZERO,
            Vec3::new(0.2, 0.3, 0.15),
            Vec3::ZERO,
        );
        // Free-fall speed from 0.3 m is 2.4 m/s; a splash can double it locally.
        let lim = Limits {
            v_max: 5.0,
            density_error: err_bound(solver),
            energy_growth: energy_growth(solver),
        };
        run("dam_break", &sc, 36, &[], &lim);
    }
}

#[test]
fn column_released_into_corner() {
    for solver in SolverKind::ALL {
        // A column off the floor thrown at 1 m/s towards the x = 0, z = 0 edge.
        let sc = Scenario::new(tank(0.3, 0.5, 0.3), p(solver)).block(
            Vec3::new(0.1, 0.1, 0.1),
            Vec3::new(0.2, 0.4, 0.2),
            Vec3::new(-1.0, 0.0, -1.0),
        );
        // √(1.4² + 2·9.81·0.4) ≈ 3.1 m/s is the most it can gain falling; splash margin.
        let lim = Limits {
            v_max: 6.0,
            density_error: err_bound(solver),
            energy_growth: energy_growth(solver),
        };
        run("corner", &sc, 30, &[], &lim);
    }
}

#[test]
fn very_stiff_equation_of_state() {
    for solver in SolverKind::ALL {
        // Ten times the default stiffness: c0 = 100·√(2gH) for WCSPH, k = 100× for mueller2003
        // (√k = 316 m/s), a 10× tighter tolerance and more iterations for DFSPH.
        let mut prm = p(solver);
        prm.speed_of_sound = 10.0 * prm.sound_speed_for_height(0.15);
        prm.stiffness *= 100.0;
        prm.density_tolerance = 1e-4;
        prm.max_iterations = 200;
        prm.max_substeps_per_frame = 2000;
        let sc = Scenario::new(tank(0.3, 0.3, 0.1), prm).block(
            Vec3::ZERO,
            Vec3::new(0.1, 0.15, 0.1),
            Vec3::ZERO,
        );
        // Stiffer means less compression: the default bounds hold with room.
        let lim = Limits {
            v_max: 4.0,
            density_error: err_bound(solver),
            energy_growth: energy_growth(solver),
        };
        run("stiff", &sc, 6, &[], &lim);
    }
}

#[test]
fn near_zero_viscosity() {
    for solver in SolverKind::ALL {
        let prm = SphParams {
            kinematic_viscosity: 1e-6,
            ..p(solver)
        };
        let sc = Scenario::new(tank(0.4, 0.3, 0.1), prm).block(
            Vec3::ZERO,
            Vec3::new(0.15, 0.25, 0.1),
            Vec3::ZERO,
        );
        // No damping: only the solver's own dissipation keeps it bounded; energy still may not
        // grow — except for mueller2003, whose kernel mix (see `energy_growth`) pumps energy
        // when nothing dissipates it (measured: ×2 within 0.22 s here, ×2.6 by 0.5 s). That is
        // a known open issue of the paper's method here (viscosity is what keeps it usable);
        // for it this case checks only the state and speed bounds.
        // wcsph/dfsph: 15 % instead of 2 %: nothing dissipates the O(dt) oscillation, and
        // dfsph's mirrored wall pressure (`cpu::mirror`) is not derived from an energy.
        let growth = match solver {
            SolverKind::Mueller2003 => None,
            _ => Some(0.15),
        };
        // Free fall from 0.25 m is 2.2 m/s; splashes double it; the energy gains above let
        // mueller2003 and wcsph reach 5.2 m/s here, so they get 8.
        let v_max = if solver == SolverKind::Dfsph {
            5.0
        } else {
            8.0
        };
        let lim = Limits {
            v_max,
            density_error: err_bound(solver),
            energy_growth: growth,
        };
        run("inviscid", &sc, 30, &[], &lim);
    }
}

#[test]
fn particles_that_start_overlapping() {
    for solver in SolverKind::ALL {
        let prm = p(solver);
        let s = prm.spacing;
        // A block packed at 0.9 spacing (density ≈ 1.37 ρ0) with a deterministic jitter of
        // ±0.15 s, plus two particles at exactly the same point.
        let mut pts = lattice_block(Vec3::ZERO, Vec3::new(0.12, 0.12, 0.1), 0.9 * s, 0.5 * s);
        for (k, x) in pts.iter_mut().enumerate() {
            let h = (k as f32 * 12.9898).sin() * 43758.547;
            let j = Vec3::new(h.fract(), (h * 1.7).fract(), (h * 2.3).fract()) - 0.5;
            *x += j * 0.3 * s;
        }
        pts.push(Vec3::new(0.2, 0.05, 0.05));
        pts.push(Vec3::new(0.2, 0.05, 0.05));
        let sc = Scenario::new(tank(0.4, 0.3, 0.1), prm).particles(&pts, Vec3::ZERO);
        // Energy is stored in the overlap (for DFSPH, which has no equation of state, it is not
        // even defined), and releasing it is the right thing: check bounds instead. The Tait
        // energy of a 1.37× compression, e = (B/ρ0)[(x⁶ − 1)/6 + 1/x − 1] ≈ 28 J/kg, is
        // √(2e) ≈ 7.4 m/s if all released; 20 m/s is far below a blow-up (which reaches 1e3
        // within frames).
        let lim = Limits {
            v_max: 20.0,
            density_error: 1.5,
            energy_growth: None,
        };
        let (s, peak) = run("overlap", &sc, 30, &[], &lim);
        // After 0.5 s the burst is dissipating: the mean speed is below half its peak.
        let v = mean_speed(&s);
        assert!(
            v < 0.5 * peak,
            "overlap/{solver}: mean speed {v} after 0.5 s, peak {peak}"
        );
    }
}

#[test]
fn fast_stir() {
    for solver in SolverKind::ALL {
        let sc = Scenario::new(tank(0.3, 0.2, 0.2), p(solver)).block(
            Vec3::ZERO,
            Vec3::new(0.3, 0.1, 0.2),
            Vec3::ZERO,
        );
        // A 3 m/s forced velocity in a 5 cm sphere in the water: energy goes in, so bound the
        // speed (the forced 3 m/s, plus splashes) and the compression instead.
        let stir = VelocityInput {
            center: Vec3::new(0.15, 0.05, 0.1),
            radius: 0.05,
            velocity: Vec3::new(3.0, 0.0, 0.0),
            strength: 0.5,
        };
        let lim = Limits {
            v_max: 8.0,
            density_error: 2.0 * err_bound(solver),
            energy_growth: None,
        };
        let (s, _) = run("stir", &sc, 20, &[stir], &lim);
        // The stir did something: the water moves.
        assert!(mean_speed(&s) > 0.1, "stir/{solver}: water did not move");
    }
}

#[test]
fn tiny_counts() {
    for solver in SolverKind::ALL {
        for n in [1usize, 2, 8] {
            // Particles dropped from 0.2 m (a 2×2×2 cube for 8, side by side for 2).
            let pts: Vec<Vec3> = (0..n)
                .map(|k| {
                    Vec3::new(0.1, 0.2, 0.1)
                        + Vec3::new((k & 1) as f32, ((k >> 2) & 1) as f32, ((k >> 1) & 1) as f32)
                            * 0.025
                })
                .collect();
            let sc = Scenario::new(tank(0.2, 0.3, 0.2), p(solver)).particles(&pts, Vec3::ZERO);
            // Free fall from ≤ 0.225 m reaches 2.1 m/s; the safety net and walls only take
            // energy out.
            let lim = Limits {
                v_max: 2.5,
                density_error: 0.5,
                energy_growth: energy_growth(solver),
            };
            let (s, _) = run(&format!("tiny{n}"), &sc, 20, &[], &lim);
            // They ended up on the floor, not stuck mid-air.
            assert!(s.positions().iter().all(|x| x.y < 0.1), "tiny{n}/{solver}");
        }
    }
}

#[test]
fn huge_requested_frame_dt_is_capped() {
    for solver in SolverKind::ALL {
        let prm = SphParams {
            max_substeps_per_frame: 40,
            ..p(solver)
        };
        let sc = Scenario::new(tank(0.3, 0.3, 0.1), prm).block(
            Vec3::ZERO,
            Vec3::new(0.1, 0.2, 0.1),
            Vec3::ZERO,
        );
        let mut s = build(&sc);
        let t0 = s.time();
        let r = s.advance(10.0);
        assert!(r.capped, "{solver}");
        assert_eq!(r.substeps, 40);
        assert!(r.simulated_time < 10.0 && r.simulated_time > 0.0);
        assert!(r.dt_max <= s.params().dt_max * (1.0 + 1e-6));
        assert!(((s.time() - t0) as f32 - r.simulated_time).abs() < 1e-5);
        assert_sane(&s, sc.positions.len(), "huge dt");
    }
}
