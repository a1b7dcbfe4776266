//! Hard cases, each for every solver on both backends: no NaN/inf, every particle in the tank,
//! particle count conserved, bounded density error and speed, and — without input — no energy growth.
mod common;
use common::*;
use glam::Vec3;
use noctiluca_sph::cpu::VelocityInput;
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

/// Runs `frames` frames of 1/60 s on `backend` and checks the limits after every frame.
/// Returns the final state and the peak mean speed over the frames.
///
/// Frame time: the CPU never hits the substep cap; the GPU covers the requested time within
/// one frame and never carries more than a frame ([`FrameClock`]).
fn run(
    name: &str,
    sc: &Scenario,
    backend: Backend,
    frames: PerBackend<u32>,
    inputs: &[VelocityInput],
    lim: &Limits,
) -> (Snapshot, f32) {
    let t_wall = std::time::Instant::now();
    let frame_dt = 1.0 / 60.0;
    let mut peak = 0.0f32;
    let n0 = sc.positions.len();
    let mut s = build_sim(sc, backend);
    s.set_velocity_inputs(inputs);
    let mut snap = s.snapshot();
    let e0 = total_energy(&snap);
    let tag = format!("{name}/{}/{}", sc.params.solver, backend.as_str());
    let mut clock = FrameClock::new(frame_dt);
    let (mut v_peak, mut err_peak, mut e_peak) = (0.0f32, 0.0f32, e0);
    for f in 0..frames.get(backend) {
        let r = s.advance(frame_dt);
        snap = s.snapshot();
        assert_sane(&snap, n0, &tag);
        clock.check(backend, &r, &tag);
        peak = peak.max(mean_speed(&snap));
        let v = max_speed(&snap);
        v_peak = v_peak.max(v);
        err_peak = err_peak.max(r.max_density_error);
        assert!(v <= lim.v_max, "{tag}: frame {f} speed {v} > {}", lim.v_max);
        assert!(
            r.max_density_error <= lim.density_error,
            "{tag}: frame {f} density error {} > {}",
            r.max_density_error,
            lim.density_error
        );
        if let Some(g) = lim.energy_growth {
            let e = total_energy(&snap);
            e_peak = e_peak.max(e);
            assert!(
                e <= e0 * (1.0 + g) + 1e-9,
                "{tag}: frame {f} energy {e} > {e0}·(1+{g})"
            );
        }
    }
    clock.finish(backend, &tag);
    println!(
        "{tag}: {} frames, v_max {v_peak:.3} m/s, peak mean speed {peak:.3}, density error {err_peak:.4}, E_max/E0 {:.4}, max carry {:.2e} s, max lead {:.2e} s ({:.1} s wall)",
        clock.frames,
        e_peak / e0,
        clock.max_carry,
        clock.max_lead,
        t_wall.elapsed().as_secs_f32()
    );
    (snap, peak)
}

/// Each case is a function of the backend; this makes the tests `case::cpu` and `case::gpu`.
macro_rules! on_both_backends {
    ($($case:ident),* $(,)?) => {$(
        mod $case {
            #[test]
            fn cpu() {
                super::$case(super::Backend::Cpu)
            }
            #[test]
            fn gpu() {
                super::$case(super::Backend::Gpu)
            }
        }
    )*};
}

on_both_backends!(
    dam_break_slams_into_wall,
    column_released_into_corner,
    very_stiff_equation_of_state,
    near_zero_viscosity,
    particles_that_start_overlapping,
    fast_stir,
    tiny_counts,
    huge_requested_frame_dt_is_capped,
);

/// pbf runs at its real-time step, two substeps per 60 Hz frame or as many as its limit
/// needs, carried across frames; the others at the default dt cap (1/240 s) under their own
/// conditions, in even substeps.
fn p(solver: SolverKind) -> SphParams {
    let d = SphParams::for_solver(solver);
    SphParams {
        dt_max: d.dt_max,
        cfl_factor: d.cfl_factor,
        frame_substeps: d.frame_substeps,
        ..params(solver, 0.025)
    }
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

fn dam_break_slams_into_wall(backend: Backend) {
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
        run("dam_break", &sc, backend, PerBackend::both(36), &[], &lim);
    }
}

fn column_released_into_corner(backend: Backend) {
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
        run("corner", &sc, backend, PerBackend::both(30), &[], &lim);
    }
}

fn very_stiff_equation_of_state(backend: Backend) {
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
        run("stiff", &sc, backend, PerBackend::both(6), &[], &lim);
    }
}

fn near_zero_viscosity(backend: Backend) {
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
        // dfsph on the GPU gets 8 too: without viscosity the splash is chaotic, and the peak
        // is one droplet. The GPU follows the CPU to ~1e-4 m/s for 10 frames, then a solve
        // stops one iteration apart near the tolerance (f32 vs f64 error sums, see
        // gpu_backend.rs) and the trajectories part: measured peak 5.59 m/s at frame 17, with
        // the energy within 1 % of the CPU's. The CPU itself, with its start moved by 0.1 mm
        // (10 patterns), peaks at 3.6–5.06 m/s, so 5 m/s is a tail of the CPU's own spread
        // rather than a margin. A blow-up still fails 8 (it reaches 1e3 m/s within frames).
        let v_max = match (solver, backend) {
            (SolverKind::Dfsph, Backend::Cpu) => 5.0,
            _ => 8.0,
        };
        let lim = Limits {
            v_max,
            density_error: err_bound(solver),
            energy_growth: growth,
        };
        run("inviscid", &sc, backend, PerBackend::both(30), &[], &lim);
    }
}

fn particles_that_start_overlapping(backend: Backend) {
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
        let (s, peak) = run("overlap", &sc, backend, PerBackend::both(30), &[], &lim);
        // After 0.5 s the burst is dissipating: the mean speed is below half its peak.
        let v = mean_speed(&s);
        assert!(
            v < 0.5 * peak,
            "overlap/{solver}/{}: mean speed {v} after 0.5 s, peak {peak}",
            backend.as_str()
        );
    }
}

fn fast_stir(backend: Backend) {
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
            rate: 150.0,
        };
        let lim = Limits {
            v_max: 8.0,
            density_error: 2.0 * err_bound(solver),
            energy_growth: None,
        };
        let (s, _) = run("stir", &sc, backend, PerBackend::both(20), &[stir], &lim);
        // The stir did something: the water moves.
        assert!(
            mean_speed(&s) > 0.1,
            "stir/{solver}/{}: water did not move",
            backend.as_str()
        );
    }
}

fn tiny_counts(backend: Backend) {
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
            let (s, _) = run(
                &format!("tiny{n}"),
                &sc,
                backend,
                PerBackend::both(20),
                &[],
                &lim,
            );
            // They ended up on the floor, not stuck mid-air.
            assert!(
                s.positions.iter().all(|x| x.y < 0.1),
                "tiny{n}/{solver}/{}",
                backend.as_str()
            );
        }
    }
}

fn huge_requested_frame_dt_is_capped(backend: Backend) {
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
        let tag = format!("huge dt/{solver}/{}", backend.as_str());
        let mut s = build_sim(&sc, backend);
        let r = s.advance(10.0);
        // CPU: the cap binds and the rest of the 10 s is dropped. GPU: the frame dispatches at
        // most the cap, and what it could not cover is carried (requested = 10 s).
        assert!(r.capped, "{tag}");
        assert_eq!(r.substeps, 40, "{tag}");
        assert!(
            r.simulated_time < 10.0 && r.simulated_time > 0.0,
            "{tag}: {r:?}"
        );
        assert!(r.dt_max <= s.params().dt_max * (1.0 + 1e-6), "{tag}: {r:?}");
        match s.backend() {
            Backend::Cpu => {
                let t = s.solver().time() as f32;
                assert!((t - r.simulated_time).abs() < 1e-5, "{tag}");
            }
            Backend::Gpu => {
                // f32 sum of 40 substeps: 1e-5 s as for the CPU's clock.
                assert!((r.requested_time - 10.0).abs() < 1e-5, "{tag}: {r:?}");
            }
        }
        assert_sane(&s, sc.positions.len(), &tag);
        println!(
            "{tag}: {} substeps, simulated {:.4} s of {} s",
            r.substeps, r.simulated_time, r.requested_time
        );
    }
}

/// The stability suite's long runs: 5 s of a dam break at the largest CFL number each solver is said to run stably at
/// (`SphParams::max_stable_cfl`, beyond which a scene gets a warning), with a large dt
/// cap so the CFL condition is what limits the step. Finite, bounded, no energy growth.
fn long_run_at_the_largest_stable_cfl(backend: Backend) {
    for solver in SolverKind::ALL {
        let params = SphParams {
            cfl_factor: SphParams::max_stable_cfl(solver),
            dt_max: 0.01,
            ..p(solver)
        };
        let sc = Scenario::new(tank(0.5, 0.4, 0.1), params).block(
            Vec3::ZERO,
            Vec3::new(0.15, 0.3, 0.1),
            Vec3::ZERO,
        );
        let lim = Limits {
            v_max: 5.0,
            density_error: err_bound(solver),
            energy_growth: energy_growth(solver),
        };
        run("long_run", &sc, backend, PerBackend::both(300), &[], &lim);
    }
}

on_both_backends!(long_run_at_the_largest_stable_cfl);

#[test]
fn unstable_settings_are_warned_with_the_reason() {
    let quiet = SphParams::default();
    assert!(
        quiet.stability_warnings(0.5).is_empty(),
        "{:?}",
        quiet.stability_warnings(0.5)
    );
    let loud = SphParams {
        cfl_factor: 0.9,
        viscous_dt_factor: 1.0,
        speed_of_sound: 3.0,
        ..Default::default()
    };
    let w = loud.stability_warnings(0.5);
    let fields: Vec<&str> = w.iter().map(|(f, _)| *f).collect();
    assert_eq!(
        fields,
        ["cfl", "viscous_dt_factor", "speed_of_sound"],
        "{w:?}"
    );
    assert!(w[2].1.contains("31.3 m/s"), "{}", w[2].1);
    let paper = SphParams {
        solver: SolverKind::Mueller2003,
        stiffness: 10.0,
        clamp_negative_pressure: false,
        ..Default::default()
    };
    assert_eq!(
        warned(&paper, 0.5),
        ["stiffness", "clamp_negative_pressure"]
    );
}

/// The scene keys `p` is warned of for water `height` metres deep.
fn warned(p: &SphParams, height: f32) -> Vec<&'static str> {
    p.stability_warnings(height)
        .iter()
        .map(|(f, _)| *f)
        .collect()
}

#[test]
fn pbf_settings_that_make_water_gain_energy_are_warned_with_the_reason() {
    let pbf = SphParams::for_solver(SolverKind::Pbf);
    assert!(
        warned(&pbf, 0.5).is_empty(),
        "{:?}",
        pbf.stability_warnings(0.5)
    );
    let few = SphParams {
        pbf_iterations: 3,
        pbf_approach: 1.5,
        spacing: 0.025,
        pbf_guard: 0.0,
        ..pbf
    };
    assert_eq!(warned(&few, 1.0), ["pbf_iterations", "pbf_approach"]);
    let why = &few.stability_warnings(1.0)[0].1;
    assert!(
        why.contains("blows up") && why.contains("40 layers deep"),
        "{why}"
    );
    // The guard holds the deep water, not the collisions: the warning says only those.
    let guarded = SphParams {
        pbf_guard: 0.015,
        ..few
    };
    let w = guarded.stability_warnings(1.0);
    assert_eq!(w[0].0, "pbf_iterations");
    assert!(!w[0].1.contains("blows up"), "{}", w[0].1);
    let unlimited = SphParams {
        pbf_approach: 0.0,
        ..pbf
    };
    assert_eq!(warned(&unlimited, 0.5), ["pbf_approach"]);
}
