//! Rigid bodies (props) as moving boundary particles: the interface the props plugin
//! uses. Buoyancy of a held box (Archimedes), a box pushed through still water, and the
//! GPU backend held to the CPU's forces.

mod common;
use common::*;
use glam::{Quat, Vec3};
use noctiluca_sph::params::{SolverKind, SphParams, Tank};
use noctiluca_sph::setup::lattice_block;
use noctiluca_sph::{BodyMotion, NewBody, SphBackend, new_backend};

const S: f32 = 0.025;
const SOLVER_B: SolverKind = SolverKind::Dfsph;

/// The box tests' water: `solver` at spacing [`S`], ν = 0.01 m²/s.
fn box_params(solver: SolverKind) -> SphParams {
    SphParams {
        solver,
        spacing: S,
        kinematic_viscosity: 0.01,
        ..Default::default()
    }
}

/// A tank with water to `level`, a box of half extents `half` at `center` (the fluid
/// lattice leaves the box and half a spacing around it empty), on `backend`.
fn with_box(
    params: SphParams,
    center: Vec3,
    half: Vec3,
    level: f32,
    motion: BodyMotion,
    backend: Backend,
) -> Box<dyn SphBackend> {
    let (tank, pts, vel, body) = box_scene(&params, center, half, level, motion);
    let ctx = (backend == Backend::Gpu).then(gpu_context);
    new_backend(backend, ctx.as_ref(), params, tank, &pts, &vel, &[body]).unwrap()
}

/// [`with_box`]'s tank, water (positions, velocities) and box.
fn box_scene(
    params: &SphParams,
    center: Vec3,
    half: Vec3,
    level: f32,
    motion: BodyMotion,
) -> (Tank, Vec<Vec3>, Vec<Vec3>, NewBody) {
    let tank = Tank::new(Vec3::ZERO, Vec3::new(0.3, 0.35, 0.3));
    let lo = center - half - Vec3::splat(0.5 * S);
    let hi = center + half + Vec3::splat(0.5 * S);
    let pts: Vec<Vec3> = lattice_block(Vec3::ZERO, Vec3::new(0.3, level, 0.3), S, 0.5 * S)
        .into_iter()
        .filter(|p| !(p.cmpgt(lo).all() && p.cmplt(hi).all()))
        .collect();
    let vel = vec![Vec3::ZERO; pts.len()];
    // The box as "frozen fluid": boundary particles on the fluid lattice filling it, each of
    // the fluid particle mass — the tank walls' model (boundary.rs), so the fluid next to
    // it sees the density of the interior. (A single surface layer with Akinci's ψ, eq. 5,
    // `akinci_psi`, overestimates the pressure force here ×2.8: measured, see the notes.)
    let (surface, psi) = {
        let pts = lattice_block(-half, half, S, 0.5 * S);
        let psi = vec![params.particle_mass(); pts.len()];
        (pts, psi)
    };
    let body = NewBody {
        points: surface,
        psi,
        motion,
    };
    (tank, pts, vel, body)
}

/// One frame, waited for.
fn advance(sim: &mut dyn SphBackend, dt: f32) {
    sim.advance(dt);
    sim.sync();
}

fn force(sim: &mut dyn SphBackend) -> Vec3 {
    sim.body_forces().bodies[0].force
}

fn fluid(sim: &dyn SphBackend) -> (Vec<Vec3>, Vec<Vec3>) {
    let s = sim.snapshot();
    (
        s.positions.iter().map(|x| x.truncate()).collect(),
        s.velocities.iter().map(|x| x.truncate()).collect(),
    )
}

/// A box held still under water feels the weight of the water it displaces, F_y = ρ0 g V
/// (Archimedes), and no net sideways force. At this resolution (the box is 4 spacings wide)
/// the pressure of the fluid layer next to a wall is too high — the hydrostatic tests
/// measure a 1.1–1.4× slope through the bottom layers (hydrostatic.rs) — and a small box is
/// mostly near-wall layer: measured 1.33 ρ0 g V on both backends. Required: within
/// [0.9, 1.5] ρ0 g V, which a missing face (0 or ≈ 2×) or a wrong sign fails.
fn buoyancy(backend: Backend) {
    let (c, half) = (Vec3::new(0.15, 0.13, 0.15), Vec3::splat(0.05));
    let motion = BodyMotion {
        position: c,
        ..Default::default()
    };
    let mut sim = with_box(box_params(SOLVER_B), c, half, 0.275, motion, backend);
    let mut sum = Vec3::ZERO;
    let frames = 60; // 1 s: the initial settling has died down
    for f in 0..frames {
        advance(sim.as_mut(), 1.0 / 60.0);
        if f >= frames - 20 {
            sum += force(sim.as_mut());
        }
    }
    let f = sum / 20.0;
    let v = (2.0 * half).element_product();
    let archimedes = 1000.0 * 9.81 * v;
    eprintln!("{backend:?}: mean force on the held box {f} N, ρ0 g V = {archimedes} N");
    let ratio = f.y / archimedes;
    assert!(
        (0.9..1.5).contains(&ratio),
        "{backend:?}: buoyancy {} = {ratio} ρ0 g V",
        f.y
    );
    assert!(
        f.x.abs() < 0.1 * archimedes && f.z.abs() < 0.1 * archimedes,
        "{backend:?}: sideways {f}"
    );
}

#[test]
fn held_box_feels_archimedes_buoyancy_cpu() {
    buoyancy(Backend::Cpu);
}

#[test]
fn held_box_feels_archimedes_buoyancy_gpu() {
    buoyancy(Backend::Gpu);
}

/// A box driven through still water at 1 m/s pushes the water ahead of it in the stroke's
/// direction, feels drag against its motion, and no fluid particle gets inside it. (In a
/// closed, full tank the water as a whole moves *against* the stroke: it flows round the box
/// into the space the box leaves, so its momentum is about −ρ0 V_box v; asserted as a bound.)
fn stroke(backend: Backend) {
    let (c, half) = (Vec3::new(0.08, 0.1, 0.15), Vec3::new(0.025, 0.05, 0.05));
    let speed = 1.0;
    let motion = BodyMotion {
        position: c,
        rotation: Quat::IDENTITY,
        linear_velocity: Vec3::new(speed, 0.0, 0.0),
        angular_velocity: Vec3::ZERO,
    };
    let mut sim = with_box(box_params(SolverKind::Wcsph), c, half, 0.2, motion, backend);
    let frames = 8; // 0.13 s: the box travels 0.13 m of the 0.3 m tank
    let mut drag = 0.0;
    for _ in 0..frames {
        advance(sim.as_mut(), 1.0 / 60.0);
        drag += force(sim.as_mut()).x;
    }
    let (pos, vel) = fluid(sim.as_ref());
    // Where the box is now: c + v t.
    let now = c + Vec3::new(speed * frames as f32 / 60.0, 0.0, 0.0);
    let ahead: Vec<f32> = pos
        .iter()
        .zip(&vel)
        .filter(|(p, _)| {
            let d = **p - now;
            d.x > half.x && d.x < half.x + 2.0 * S && d.y.abs() < half.y && d.z.abs() < half.z
        })
        .map(|(_, v)| v.x)
        .collect();
    let ahead_vx = ahead.iter().sum::<f32>() / ahead.len().max(1) as f32;
    let m = 1000.0 * S * S * S;
    let momentum: f32 = vel.iter().map(|v| m * v.x).sum();
    let displaced = 1000.0 * (2.0 * half).element_product() * speed;
    eprintln!(
        "{backend:?}: water ahead of the box v_x {ahead_vx} m/s ({} particles), fluid momentum {momentum} \
         (−ρ0 V v = {}), mean drag {} N",
        ahead.len(),
        -displaced,
        drag / frames as f32
    );
    assert!(ahead.len() >= 4, "{backend:?}: no water ahead of the box");
    assert!(
        ahead_vx > 0.1 * speed,
        "{backend:?}: the water ahead did not follow the stroke ({ahead_vx})"
    );
    assert!(
        drag < 0.0,
        "{backend:?}: the water did not resist the stroke ({drag})"
    );
    assert!(
        momentum.abs() < 3.0 * displaced,
        "{backend:?}: fluid momentum {momentum} out of bounds"
    );
    // No particle deeper than a quarter spacing inside the box.
    let inner = half - Vec3::splat(0.25 * S);
    let inside = pos
        .iter()
        .filter(|p| ((**p - now).abs() - inner).max_element() < 0.0)
        .count();
    assert_eq!(
        inside, 0,
        "{backend:?}: {inside} fluid particles inside the moving box"
    );
    assert!(pos.iter().chain(&vel).all(|x| x.is_finite()));
}

#[test]
fn moving_box_stirs_the_water_cpu() {
    stroke(Backend::Cpu);
}

#[test]
fn moving_box_stirs_the_water_gpu() {
    stroke(Backend::Gpu);
}

/// The GPU backend's moved and re-sorted body particles give the CPU's force, step by step.
#[test]
fn gpu_body_forces_match_cpu() {
    // Half extents a multiple of the spacing: the lattice fills the box exactly.
    let (c, half) = (Vec3::new(0.1, 0.1, 0.15), Vec3::splat(0.05));
    let motion = BodyMotion {
        position: c,
        rotation: Quat::IDENTITY,
        linear_velocity: Vec3::new(0.5, 0.0, 0.0),
        angular_velocity: Vec3::new(0.0, 2.0, 0.0),
    };
    let on = |backend| with_box(box_params(SolverKind::Wcsph), c, half, 0.2, motion, backend);
    let (mut cpu, mut g) = (on(Backend::Cpu), on(Backend::Gpu));
    for _ in 0..100 {
        cpu.step(5e-4);
        g.step(5e-4);
    }
    let (fc, fg) = (force(cpu.as_mut()), force(g.as_mut()));
    eprintln!("body force after 100 steps: CPU {fc} N, GPU {fg} N");
    assert!(
        fc.length() > 0.1,
        "the moving, spinning box feels the water ({fc})"
    );
    assert!(
        (fc - fg).length() < 1e-3 * fc.length().max(1.0),
        "CPU {fc} vs GPU {fg}"
    );
}

/// The box of [`with_box`] pushed through water 27.5 cm deep for 6 frames on `backend`, the
/// walls' forces asked for or not (`compute_boundary_forces`).
fn pushed_box(walls: bool, backend: Backend) -> Box<dyn SphBackend> {
    let c = Vec3::new(0.15, 0.13, 0.15);
    let motion = BodyMotion {
        position: c,
        linear_velocity: Vec3::new(0.3, 0.0, 0.0),
        ..Default::default()
    };
    let params = SphParams {
        compute_boundary_forces: walls,
        ..box_params(SolverKind::Pbf)
    };
    let mut s = with_box(params, c, Vec3::splat(0.05), 0.275, motion, backend);
    for _ in 0..6 {
        s.advance(1.0 / 60.0);
    }
    s.sync();
    s
}

/// With a body in the water the tank's walls' forces are left out unless asked for
/// (`compute_boundary_forces`), and the body's come out the same to the bit either way.
#[test]
fn with_a_body_in_the_water_the_walls_forces_are_left_out_unless_asked_for() {
    let run = |walls: bool| {
        let mut s = pushed_box(walls, Backend::Cpu);
        let b = s.as_cpu().unwrap().boundary();
        let (_, _, body_of) = b.sources();
        // The walls' forces, and the body's particles' total.
        let (mut walls, mut on_body) = (Vec3::ZERO, Vec3::ZERO);
        for (f, &k) in b.forces.iter().zip(&b.slot_source) {
            if body_of[k as usize] == noctiluca_sph::boundary::STATIC {
                walls += f.truncate().abs();
            } else {
                on_body += f.truncate();
            }
        }
        (s.body_forces().bodies[0].force, walls, on_body)
    };
    let (asked, walls_asked, body_asked) = run(true);
    let (left_out, walls_left_out, body_left_out) = run(false);
    assert!(
        walls_asked.y > 1.0,
        "the water weighs on the walls: {walls_asked} N"
    );
    assert_eq!(walls_left_out, Vec3::ZERO, "walls' forces not asked for");
    assert!(
        body_asked.length() > 0.1,
        "the box feels the water: {body_asked} N"
    );
    assert_eq!(body_left_out, body_asked);
    assert_eq!(left_out, asked);
}

/// The same on the GPU backend: with a body in the water the walls' forces are 0 unless
/// asked for (the pass tells a body's particle by its velocity's w), so the total boundary
/// force is the body's alone, and the body's forces do not change beyond the GPU's scatter.
#[test]
fn on_the_gpu_too_the_walls_forces_are_left_out_unless_asked_for() {
    let run = |walls: bool| {
        let mut s = pushed_box(walls, Backend::Gpu);
        let weight = s.len() as f32 * s.params().particle_mass() * 9.81;
        (s.body_forces().bodies[0].force, s.boundary_force(), weight)
    };
    let (asked, total_asked, weight) = run(true);
    let (left_out, total_left_out, _) = run(false);
    // The water's weight rests on the floor; the box alone feels a few per cent of it.
    assert!(
        -total_asked.y > 0.5 * weight,
        "walls and box {total_asked} N, the water weighs {weight} N"
    );
    assert!(
        total_left_out.length() < 0.1 * weight && total_left_out.length() > 0.1,
        "the box alone {total_left_out} N, the water weighs {weight} N"
    );
    // Two identical GPU runs differ by a few per cent here (atomics order the sort within
    // a cell, and the splash amplifies it: 2.05 and 2.00 N in x of 5.8 N).
    assert!(
        (left_out - asked).length() <= 0.1 * asked.length(),
        "the box's mean force {left_out} against {asked} N"
    );
}

/// The `water` resource's body interface on both backends (bodies added to the builder, the
/// water built once): the same driven box gets the same mean force from either.
#[test]
fn water_resource_bodies_on_both_backends() {
    use noctiluca_engine::scene::Tank as EngineTank;
    use noctiluca_sph::{Backend as WaterBackend, FluidBlock, NewBody, WaterBuilder, WaterConfig};
    let half = Vec3::splat(0.05);
    let c = Vec3::new(0.15, 0.1, 0.15);
    let config = |backend| WaterConfig {
        backend,
        params: SphParams {
            solver: SolverKind::Wcsph,
            spacing: S,
            ..Default::default()
        },
        blocks: vec![FluidBlock {
            min: Vec3::ZERO,
            max: Vec3::new(0.3, 0.05, 0.3),
            velocity: Vec3::ZERO,
        }],
        ..Default::default()
    };
    let tank = EngineTank {
        min: Vec3::ZERO,
        max: Vec3::new(0.3, 0.35, 0.3),
    };
    let pts = lattice_block(-half, half, S, 0.5 * S);
    let psi = vec![1000.0 * S * S * S; pts.len()];
    let ctx = gpu_context();
    let (mut forces, mut speeds) = (Vec::new(), Vec::new());
    for backend in [WaterBackend::Cpu, WaterBackend::Gpu] {
        let motion = BodyMotion {
            position: c,
            linear_velocity: Vec3::new(0.0, -0.5, 0.0),
            ..Default::default()
        };
        let mut b = WaterBuilder::new(config(backend));
        let body = NewBody {
            points: pts.clone(),
            psi: psi.clone(),
            motion,
        };
        let (h, removed) = b.add_bodies(vec![body], |_| false).unwrap();
        assert_eq!((h[0].0, removed), (0, 0));
        let (mut w, _) = b.build(&tank, Some(&ctx)).unwrap();
        // The box is driven down at 0.5 m/s into a thin layer of water: the water pushes
        // back hardest around frame 4–5 (measured ≈ 47 N), then escapes round it.
        let (mut per_frame, mut v_max) = (Vec::new(), Vec::new());
        for _ in 0..6 {
            w.advance(1.0 / 60.0);
            let got = w.body_forces();
            let f = got.bodies[0].force;
            assert!(f.is_finite());
            per_frame.push(f);
            // The fastest water of the forces' own frame, on either backend (the GPU's
            // report of it may not have come back yet: the props' limiter reads this).
            if backend == WaterBackend::Cpu {
                assert_eq!(got.v_max, w.report.v_max);
            }
            v_max.push(got.v_max);
        }
        forces.push(per_frame);
        speeds.push(v_max);
    }
    eprintln!(
        "fastest water per frame: CPU {:?} GPU {:?}",
        speeds[0], speeds[1]
    );
    for (a, b) in speeds[0].iter().zip(&speeds[1]) {
        assert!(
            *a > 0.0,
            "the driven box moves the water from the first frame on"
        );
        assert!((a - b).abs() < 0.05 * a, "CPU {a} vs GPU {b} m/s");
    }
    eprintln!(
        "box pressing into the water, per frame: CPU {:?} GPU {:?}",
        forces[0], forces[1]
    );
    let peak = forces[0].iter().map(|f| f.y).fold(0.0f32, f32::max);
    assert!(
        peak > 10.0,
        "the water pushes back on the driven box (peak {peak} N)"
    );
    for (a, b) in forces[0].iter().zip(&forces[1]) {
        // The GPU plans its substeps on the device from the previous frame's state and may
        // choose a slightly different dt sequence than the CPU: 5 % of the peak.
        assert!((*a - *b).length() < 0.05 * peak, "CPU {a} vs GPU {b}");
    }
}

/// A box pushed through the water by a motion set at each frame's start (as the props
/// plugin does), under PBF whose substeps are carried across frames (`dt_max` 1/100 s
/// against 60 Hz frames, so the water's clock leads the frames' by up to a substep).
/// Returns each frame's (body force, the water's lead after it), and the body clock after
/// each frame on the CPU.
fn pushed_box_with_carried_substeps(backend: Backend) -> (Vec<(Vec3, f32)>, Vec<f32>) {
    let (c, half) = (Vec3::new(0.1, 0.1, 0.15), Vec3::splat(0.05));
    let v = Vec3::new(0.5, 0.0, 0.0);
    let at = |t: f32| BodyMotion {
        position: c + v * t,
        rotation: Quat::IDENTITY,
        linear_velocity: v,
        angular_velocity: Vec3::ZERO,
    };
    let params = SphParams {
        spacing: S,
        dt_max: 0.01,
        // The guard off: its doubled substeps are compared with the CPU's in
        // `gpu_backend.rs`; here the clocks are.
        pbf_guard: 0.0,
        ..SphParams::for_solver(SolverKind::Pbf)
    };
    let mut sim = with_box(params, c, half, 0.2, at(0.0), backend);
    let frame = 1.0 / 60.0;
    let (mut out, mut clocks) = (Vec::new(), Vec::new());
    for f in 0..5 {
        sim.set_body_motion(noctiluca_sph::BodyHandle(0), at(f as f32 * frame));
        sim.advance(frame);
        let r = sim.sync();
        if let Some(cpu) = sim.as_cpu() {
            clocks.push(
                cpu.boundary()
                    .body_motion(noctiluca_sph::BodyHandle(0))
                    .unwrap()
                    .1,
            );
        }
        out.push((force(sim.as_mut()), r.simulated_time - r.requested_time));
    }
    (out, clocks)
}

/// The body's clock starts at the water's lead: after each frame it reads the water's time
/// since the frame's start (the frame plus the new lead), so the box is where its motion
/// puts it at the water's time.
#[test]
fn a_body_set_at_each_frame_start_moves_on_the_waters_clock() {
    let (frames, clocks) = pushed_box_with_carried_substeps(Backend::Cpu);
    let frame = 1.0 / 60.0;
    for (f, ((_, lead), t)) in frames.iter().zip(&clocks).enumerate() {
        assert!(
            (t - (frame + lead)).abs() < 1e-6,
            "frame {f}: body clock {t} s, the water {} s past the frame's start",
            frame + lead
        );
    }
    assert!(
        frames.iter().filter(|(_, lead)| *lead > 1e-3).count() >= 3,
        "the water led the frames: {frames:?}"
    );
}

/// The GPU adds the same lead to its body clocks (`step.lead`, bodies.wgsl): the forces on
/// the pushed box follow the CPU's frame by frame.
#[test]
fn gpu_body_forces_follow_cpu_with_carried_substeps() {
    let (cpu, _) = pushed_box_with_carried_substeps(Backend::Cpu);
    let (gpu, _) = pushed_box_with_carried_substeps(Backend::Gpu);
    for (f, ((fc, lc), (fg, lg))) in cpu.iter().zip(&gpu).enumerate() {
        eprintln!("frame {f}: CPU {fc} N (lead {lc:.4}), GPU {fg} N (lead {lg:.4})");
        assert!((lc - lg).abs() < 1e-6, "frame {f}: leads {lc} vs {lg}");
        assert!(
            (*fc - *fg).length() < 2e-2 * fc.length().max(1.0),
            "frame {f}: CPU {fc} vs GPU {fg}"
        );
    }
}
