//! The GPU backend held to the CPU reference: same initial state, same substeps.

mod common;
use common::per_id;
use glam::{Vec3, Vec4};
use noctiluca_engine::gpu::GpuContext;
use noctiluca_sph::params::{SolverKind, SphParams, Tank};
use noctiluca_sph::setup::lattice_block;
use noctiluca_sph::{CpuSolver, GpuSolver, StepReport, VelocityInput};

fn gpu() -> GpuContext {
    GpuContext::new().expect("a GPU adapter (lavapipe on CI)")
}

/// A column of water released in a small tank: 6×10×6 = 360 particles, it falls and
/// spreads, so every pass (walls, pressure, viscosity) is exercised.
fn scene(solver: SolverKind) -> (SphParams, Tank, Vec<Vec3>) {
    let params = SphParams {
        solver,
        spacing: 0.02,
        // DFSPH: both backends stop a solve when the mean error falls below the tolerance,
        // but the CPU sums that error in f64 and the GPU in f32 workgroup partials, so near
        // the threshold they can stop one iteration apart (measured: |Δv| 2e-2 m/s after 100
        // steps). A tolerance no solve reaches makes both run exactly `max_iterations`, and
        // then the per-pass arithmetic is what is compared.
        max_iterations: 8,
        density_tolerance: 1e-9,
        // The warm start switches on the sign of each particle's error, which rounding flips
        // for a particle at exactly ρ0: `gpu_warm_start_matches_cpu` holds it apart.
        warm_start: false,
        ..Default::default()
    };
    let tank = Tank::new(Vec3::ZERO, Vec3::new(0.3, 0.3, 0.12));
    let pts = lattice_block(Vec3::ZERO, Vec3::new(0.12, 0.2, 0.12), 0.02, 0.01);
    (params, tank, pts)
}

/// Positions and velocities indexed by particle id.
fn by_id(pos: &[Vec4], vel: &[Vec4], ids: &[u32]) -> (Vec<Vec3>, Vec<Vec3>) {
    let mut p = vec![Vec3::ZERO; pos.len()];
    let mut v = vec![Vec3::ZERO; pos.len()];
    for (slot, &id) in ids.iter().enumerate() {
        p[id as usize] = pos[slot].truncate();
        v[id as usize] = vel[slot].truncate();
    }
    (p, v)
}

fn compare(solver: SolverKind, steps: usize, dt: f32) -> (f32, f32, f32) {
    let (params, tank, pts) = scene(solver);
    compare_with(params, tank, &pts, steps, dt)
}

/// Max |Δx|, max |Δv| between the backends after `steps` substeps of `dt`, and how far the
/// CPU's particles moved.
fn compare_with(
    params: SphParams,
    tank: Tank,
    pts: &[Vec3],
    steps: usize,
    dt: f32,
) -> (f32, f32, f32) {
    let ctx = gpu();
    let vel = vec![Vec3::ZERO; pts.len()];
    let mut cpu = CpuSolver::new(params.clone(), tank, pts, &vel).unwrap();
    let mut gpu = GpuSolver::new(&ctx, params, tank, pts, &vel).unwrap();
    for _ in 0..steps {
        cpu.step(dt);
        gpu.step(dt);
    }
    gpu.sync();
    let (pc, vc) = by_id(cpu.positions(), cpu.velocities(), cpu.particle_ids());
    let (pg, vg) = by_id(
        &gpu.read_positions(),
        &gpu.read_velocities(),
        &gpu.read_ids(),
    );
    let dx = pc
        .iter()
        .zip(&pg)
        .map(|(a, b)| a.distance(*b))
        .fold(0.0f32, f32::max);
    let dv = vc
        .iter()
        .zip(&vg)
        .map(|(a, b)| a.distance(*b))
        .fold(0.0f32, f32::max);
    // Moved at all? (so agreement is not trivial)
    let moved = pts
        .iter()
        .zip(&pc)
        .map(|(a, b)| a.distance(*b))
        .fold(0.0f32, f32::max);
    (dx, dv, moved)
}

// Tolerance: the backends differ only in summation order (the GPU's counting sort puts
// particles within a cell in atomic order) and in fused multiply-adds, ~1e-7 relative per
// operation. Measured after 100 substeps: |Δx| ≤ 4e-7 m and |Δv| ≤ 7e-5 m/s for all three
// solvers. Required: |Δx| < 1e-3 s (2e-5 m) and |Δv| < 1e-3 g t (5e-4 m/s), which leaves
// room for the growth of rounding differences on other drivers, while a single wrong term
// in any pass shows up as 1e-4 m or more (a wrong wall factor gave 0.1 m).
#[test]
fn gpu_matches_cpu_for_every_solver() {
    let (steps, dt) = (100, 5e-4);
    let s = 0.02;
    for solver in [
        SolverKind::Mueller2003,
        SolverKind::Wcsph,
        SolverKind::Dfsph,
    ] {
        let (dx, dv, moved) = compare(solver, steps, dt);
        let g_t = 9.81 * steps as f32 * dt;
        eprintln!(
            "{solver:?}: max |Δx| = {dx:.3e} m, max |Δv| = {dv:.3e} m/s, moved {moved:.3e} m"
        );
        assert!(
            moved > 0.1 * s,
            "{solver:?}: the column did not move ({moved})"
        );
        assert!(dx < 1e-3 * s, "{solver:?}: positions differ by {dx} m");
        assert!(dv < 1e-3 * g_t, "{solver:?}: velocities differ by {dv} m/s");
    }
}

/// DFSPH's warm start on both backends. Its rule is a switch (a particle starts from half its
/// last κ sum only where its predicted error is positive), and rounding flips it for a
/// particle at ρ0, so the backends part after a few substeps (measured: |Δv| 3e-5 m/s after
/// 2 substeps, 3e-4 after 3). Two substeps store the sums once and start from them once.
/// With two iterations per solve the warm start is a large part of each solve: a warm start
/// left out, or its sums stored at another power of dt, moves velocities by far more.
#[test]
fn gpu_warm_start_matches_cpu() {
    let (params, tank, pts) = scene(SolverKind::Dfsph);
    let params = SphParams {
        max_iterations: 2,
        min_iterations: 2,
        ..params
    };
    let warm = SphParams {
        warm_start: true,
        ..params.clone()
    };
    let (dx, dv, _) = compare_with(warm.clone(), tank, &pts, 2, 5e-4);
    // What the warm start changes, on the CPU alone.
    let vel = vec![Vec3::ZERO; pts.len()];
    let mut with = CpuSolver::new(warm, tank, &pts, &vel).unwrap();
    let mut without = CpuSolver::new(params, tank, &pts, &vel).unwrap();
    for _ in 0..2 {
        with.step(5e-4);
        without.step(5e-4);
    }
    let (_, v1) = by_id(with.positions(), with.velocities(), with.particle_ids());
    let (_, v0) = by_id(
        without.positions(),
        without.velocities(),
        without.particle_ids(),
    );
    let effect = v1
        .iter()
        .zip(&v0)
        .map(|(a, b)| a.distance(*b))
        .fold(0.0f32, f32::max);
    eprintln!(
        "warm start: GPU−CPU |Δx| {dx:.3e} m, |Δv| {dv:.3e} m/s; its effect {effect:.3e} m/s"
    );
    assert!(dv < 1e-4, "velocities differ by {dv} m/s");
    assert!(dx < 1e-6, "positions differ by {dx} m");
    assert!(
        effect > 10.0 * dv,
        "the warm start changes velocities by {effect} m/s only"
    );
}

/// PBF on both backends at its real-time step (1/120 s), through the first 0.1 s of the
/// column's fall and first contact with the floor. The CPU projects over the rows of the
/// predicted positions, the GPU walks the grid at the current positions (shaders/sph/pbf.wgsl),
/// so a pair entering the support during the iterations counts on the GPU only, with a
/// kernel value near zero. Bounds: a hundredth of a spacing and of g t; a missing term
/// (the walls' share of Δx, the s_corr term, XSPH) moves particles by a tenth of a spacing
/// within these substeps.
#[test]
fn gpu_pbf_follows_cpu() {
    let (params, tank, pts) = scene(SolverKind::Pbf);
    let s = params.spacing;
    let (steps, dt) = (12, 1.0 / 120.0);
    let (dx, dv, moved) = compare_with(params.clone(), tank, &pts, steps, dt);
    // What one of the terms does, on the CPU alone: XSPH off.
    let vel = vec![Vec3::ZERO; pts.len()];
    let mut with = CpuSolver::new(params.clone(), tank, &pts, &vel).unwrap();
    let mut without = CpuSolver::new(
        SphParams {
            xsph: 0.0,
            ..params
        },
        tank,
        &pts,
        &vel,
    )
    .unwrap();
    for _ in 0..steps {
        with.step(dt);
        without.step(dt);
    }
    let (p1, _) = by_id(with.positions(), with.velocities(), with.particle_ids());
    let (p0, _) = by_id(
        without.positions(),
        without.velocities(),
        without.particle_ids(),
    );
    let effect = p1
        .iter()
        .zip(&p0)
        .map(|(a, b)| a.distance(*b))
        .fold(0.0f32, f32::max);
    let g_t = 9.81 * steps as f32 * dt;
    eprintln!(
        "pbf: GPU−CPU max |Δx| {dx:.3e} m, |Δv| {dv:.3e} m/s, moved {moved:.3e} m; XSPH moves {effect:.3e} m"
    );
    assert!(moved > s, "the column did not move ({moved})");
    assert!(dx < 1e-2 * s, "positions differ by {dx} m");
    assert!(dv < 1e-2 * g_t, "velocities differ by {dv} m/s");
    assert!(effect > 3.0 * dx, "XSPH moves particles by {effect} m only");
}

/// The PBF column of [`scene`] at rest, at 1 iteration a substep with a guard of 0.2 %:
/// the iterations cannot hold it as it lands, so the guard doubles some substeps.
fn guarded_column() -> (SphParams, Tank, Vec<Vec3>, Vec<Vec3>) {
    let (params, tank, pts) = scene(SolverKind::Pbf);
    let params = SphParams {
        pbf_iterations: 1,
        pbf_guard: 2e-3,
        ..params
    };
    let vel = vec![Vec3::ZERO; pts.len()];
    (params, tank, pts, vel)
}

/// The frame budget's last PBF rung gives up the guard (`budget.rs`, `set_accuracy`): on
/// the GPU as on the CPU, no substep runs doubled from then on, not even one the guard had
/// armed in the substep before; and when the budget climbs back, the guard starts unarmed
/// on both. A guard so low that every substep of the landed column arms the next.
#[test]
fn gpu_pbf_guard_given_up_doubles_no_more_substeps_like_the_cpu() {
    let ctx = gpu();
    let (params, tank, pts, vel) = guarded_column();
    let params = SphParams {
        pbf_guard: 1e-5,
        ..params
    };
    let mut cpu = CpuSolver::new(params.clone(), tank, &pts, &vel).unwrap();
    let mut gpu = GpuSolver::new(&ctx, params.clone(), tank, &pts, &vel).unwrap();
    // Frames of one substep (1/240 s) until one the guard doubled.
    let doubled = (0..40).any(|_| {
        cpu.advance(1.0 / 240.0);
        gpu.advance(1.0 / 240.0);
        let (c, g) = (cpu.last_report(), gpu.sync());
        assert_eq!(c.iterations, g.iterations);
        c.iterations == 2
    });
    assert!(doubled, "no substep doubled");
    let mut given_up = noctiluca_sph::budget::Accuracy::of(&params);
    given_up.pbf_guard = 0.0;
    cpu.set_accuracy(given_up);
    gpu.set_accuracy(given_up);
    // One frame of one substep on both: their iterations.
    let frame = |cpu: &mut CpuSolver, gpu: &mut GpuSolver| {
        cpu.advance(1.0 / 240.0);
        gpu.advance(1.0 / 240.0);
        (cpu.last_report().iterations, gpu.sync().iterations)
    };
    for f in 0..3 {
        let it = frame(&mut cpu, &mut gpu);
        assert_eq!(it, (1, 1), "frame {f} after giving the guard up");
    }
    cpu.set_accuracy(noctiluca_sph::budget::Accuracy::of(&params));
    gpu.set_accuracy(noctiluca_sph::budget::Accuracy::of(&params));
    let it = frame(&mut cpu, &mut gpu);
    assert_eq!(it, (1, 1), "the first substep with the guard back");
    assert_eq!(frame(&mut cpu, &mut gpu), (2, 2), "then armed again");
}

/// PBF's guard (`pbf_guard`) on the GPU: after a substep that leaves the column more
/// compressed than the guard allows, the next runs twice the iterations, dispatched from the
/// density error pass's verdict, and so on until one leaves less than half of it, as on the
/// CPU. One iteration a substep cannot hold the column as it lands, so the guard doubles
/// some substeps and not others; the last frame's error lies between half the guard and
/// the guard, so it tells the margin's rule apart (without it the GPU ran 1 iteration).
#[test]
fn gpu_pbf_guard_doubles_the_iterations_of_the_substeps_the_cpu_doubles() {
    let ctx = gpu();
    let (params, tank, pts, vel) = guarded_column();
    let mut cpu = CpuSolver::new(params.clone(), tank, &pts, &vel).unwrap();
    let mut gpu = GpuSolver::new(&ctx, params.clone(), tank, &pts, &vel).unwrap();
    let mut off = CpuSolver::new(
        SphParams {
            pbf_guard: 0.0,
            ..params.clone()
        },
        tank,
        &pts,
        &vel,
    )
    .unwrap();
    // Frames of one substep each (1/240 s, the default dt_max), so that each frame's report
    // gives that substep's iterations.
    const FRAMES: usize = 12;
    let (mut doubled, mut single) = (0, 0);
    for frame in 0..FRAMES {
        cpu.advance(1.0 / 240.0);
        gpu.advance(1.0 / 240.0);
        off.advance(1.0 / 240.0);
        let (c, g) = (cpu.last_report(), gpu.sync());
        assert_eq!((c.substeps, g.substeps), (1, 1), "frame {frame}");
        assert_eq!(
            (c.iterations, c.max_iterations_in_substep),
            (g.iterations, g.max_iterations_in_substep),
            "frame {frame}: the CPU and GPU iterations"
        );
        match c.iterations {
            1 => single += 1,
            2 => doubled += 1,
            n => panic!("frame {frame}: {n} iterations"),
        }
    }
    assert!(
        doubled > 0 && single > 0,
        "doubled {doubled}, single {single}"
    );
    let s = params.spacing;
    let pos = |p: &[Vec4], ids: &[u32]| by_id(p, p, ids).0;
    let (pc, pg, p0) = (
        pos(cpu.positions(), cpu.particle_ids()),
        pos(&gpu.read_positions(), &gpu.read_ids()),
        pos(off.positions(), off.particle_ids()),
    );
    let max_dist = |a: &[Vec3], b: &[Vec3]| {
        a.iter()
            .zip(b)
            .map(|(x, y)| x.distance(*y))
            .fold(0.0f32, f32::max)
    };
    let (dx, effect) = (max_dist(&pc, &pg), max_dist(&pc, &p0));
    eprintln!(
        "guard: doubled {doubled} of {FRAMES}, GPU−CPU |Δx| {dx:.3e} m, the guard moves {effect:.3e} m"
    );
    assert!(dx < 1e-2 * s, "positions differ by {dx} m");
    assert!(
        effect > 3.0 * dx,
        "the guard moves particles by {effect} m only"
    );
}

#[test]
fn gpu_densities_agree_with_cpu() {
    let ctx = gpu();
    let (params, tank, pts) = scene(SolverKind::Wcsph);
    let vel = vec![Vec3::ZERO; pts.len()];
    let mut cpu = CpuSolver::new(params.clone(), tank, &pts, &vel).unwrap();
    let mut gpu = GpuSolver::new(&ctx, params, tank, &pts, &vel).unwrap();
    for _ in 0..20 {
        cpu.step(5e-4);
        gpu.step(5e-4);
    }
    gpu.sync();
    let mean = |d: &[f32]| d.iter().map(|&x| x as f64).sum::<f64>() / d.len() as f64;
    let (dc, dg) = (cpu.densities().to_vec(), gpu.read_densities());
    let (mc, mg) = (mean(&dc), mean(&dg));
    let (maxc, maxg) = (
        dc.iter().cloned().fold(0.0f32, f32::max),
        dg.iter().cloned().fold(0.0f32, f32::max),
    );
    assert!((mc - mg).abs() < 1e-3 * mc, "mean density {mc} vs {mg}");
    assert!(
        (maxc - maxg).abs() < 2e-3 * maxc,
        "max density {maxc} vs {maxg}"
    );
}

#[test]
fn gpu_adaptive_frames_cover_the_frame_time_and_conserve_particles() {
    let ctx = gpu();
    let (params, tank, pts) = scene(SolverKind::Wcsph);
    let vel = vec![Vec3::ZERO; pts.len()];
    let mut gpu = GpuSolver::new(&ctx, params, tank, &pts, &vel).unwrap();
    let frame = 1.0 / 60.0;
    for _ in 0..5 {
        gpu.advance(frame);
    }
    let rep = gpu.sync();
    assert!(rep.substeps >= 1);
    // Time not covered in one frame is carried, never lost: requested = frame + carry.
    assert!(rep.requested_time >= frame * 0.999, "{rep:?}");
    assert!(rep.dt_max > 0.0 && rep.dt_min <= rep.dt_max);
    let p = gpu.read_positions();
    assert_eq!(p.len(), pts.len());
    let mut ids = gpu.read_ids();
    ids.sort_unstable();
    assert!(
        ids.iter().enumerate().all(|(i, &id)| id == i as u32),
        "every particle once"
    );
    assert!(
        p.iter()
            .all(|x| x.is_finite() && tank.contains(x.truncate()))
    );
}

/// Each frame's report carries the GPU's own time for the frame's water (the frame budget's
/// cost on this backend), where the adapter has timestamps: within the frame's wall time
/// from submission to the wait, and longer for a frame of more substeps.
#[test]
fn gpu_reports_the_gpu_time_of_each_frame_within_its_wall_time() {
    let ctx = gpu();
    let (params, tank, pts) = scene(SolverKind::Wcsph);
    let vel = vec![Vec3::ZERO; pts.len()];
    let mut gpu = GpuSolver::new(&ctx, params, tank, &pts, &vel).unwrap();
    let has_timestamps = ctx
        .device
        .features()
        .contains(noctiluca_engine::wgpu::Features::TIMESTAMP_QUERY);
    // One fixed substep a frame, then frames of many substeps.
    let mut timed = |frame: &mut dyn FnMut(&mut GpuSolver)| {
        let t0 = std::time::Instant::now();
        frame(&mut gpu);
        let rep = gpu.sync();
        (rep, t0.elapsed().as_secs_f32())
    };
    let mut one = Vec::new();
    let mut many = Vec::new();
    for _ in 0..3 {
        one.push(timed(&mut |g| g.step(1e-4)));
        many.push(timed(&mut |g| {
            g.advance(1.0 / 15.0);
        }));
    }
    for (rep, wall) in one.iter().chain(&many) {
        match rep.gpu_seconds {
            Some(g) => assert!(g > 0.0 && g <= *wall, "GPU {g} s in a frame of {wall} s"),
            None => assert!(!has_timestamps, "no GPU time with timestamps: {rep:?}"),
        }
    }
    if has_timestamps {
        let median = |v: &[(noctiluca_sph::StepReport, f32)]| {
            let mut g: Vec<f32> = v.iter().map(|(r, _)| r.gpu_seconds.unwrap()).collect();
            g.sort_by(f32::total_cmp);
            g[g.len() / 2]
        };
        let substeps = many[2].0.substeps;
        assert!(substeps >= 4, "{:?}", many[2].0);
        assert!(
            median(&many) > 1.5 * median(&one),
            "{substeps} substeps: {} s, one: {} s",
            median(&many),
            median(&one)
        );
    }
}

/// Speed and shear rate, computed only on request, agree with the CPU's.
/// `sync` returns the last submitted frame's report even when that frame found both report
/// slots in flight (a GPU frames behind its submissions, as on a loaded CI machine) and so
/// was not read back with the others.
#[test]
fn sync_returns_the_last_frames_report_even_when_that_frame_was_not_read_back() {
    let ctx = gpu();
    let (params, _, _) = scene(SolverKind::Wcsph);
    // 3,000 particles: enough work that the GPU falls behind frames submitted in a loop.
    let tank = Tank::new(Vec3::ZERO, Vec3::new(0.5, 0.4, 0.3));
    let pts = lattice_block(Vec3::ZERO, Vec3::new(0.4, 0.3, 0.2), 0.02, 0.01);
    let vel = vec![Vec3::ZERO; pts.len()];
    let mut gpu = GpuSolver::new(&ctx, params, tank, &pts, &vel).unwrap();
    // Substeps of distinct lengths, so that a report names its frame by its simulated time.
    let dt = |k: u32| 1e-4 * (1.0 + k as f32 / 64.0);
    // `step` takes no report that has come back, so the third frame finds both slots in
    // flight on any device; the search names the frame rather than assume it.
    let async_bytes = || ctx.counters.counts().async_readback_bytes;
    let skipped = (0..256).find(|&k| {
        let before = async_bytes();
        gpu.step(dt(k));
        async_bytes() == before
    });
    let k = skipped.expect("a frame that found both report slots in flight");
    let report = gpu.sync();
    assert_eq!(
        (report.substeps, report.simulated_time),
        (1, dt(k)),
        "frame {k} of {}",
        k + 1
    );
}

/// PBF's density error is that of the state its iterations leave, on both backends: the
/// GPU's reported error is the mean compression of its own densities at the frame's end, and
/// follows the CPU's.
#[test]
fn gpu_pbf_reports_the_density_error_of_the_corrected_state_like_the_cpu() {
    let ctx = gpu();
    let (params, tank, pts) = scene(SolverKind::Pbf);
    let rho0 = params.rest_density;
    let vel = vec![Vec3::ZERO; pts.len()];
    let mut cpu = CpuSolver::new(params.clone(), tank, &pts, &vel).unwrap();
    let mut gpu = GpuSolver::new(&ctx, params, tank, &pts, &vel).unwrap();
    // One substep a frame (the default `dt_max`, 1/240 s), through the column's first
    // contact with the floor: a frame's error is then that of its one substep.
    for _ in 0..24 {
        cpu.advance(1.0 / 240.0);
        gpu.advance(1.0 / 240.0);
    }
    let g = gpu.sync();
    let c = cpu.last_report();
    assert_eq!((c.substeps, g.substeps), (1, 1));
    let compression = |d: &[f32]| {
        d.iter()
            .map(|&r| ((r - rho0).max(0.0) / rho0) as f64)
            .sum::<f64>()
            / d.len() as f64
    };
    let own = compression(&gpu.read_densities()) as f32;
    assert!(own > 1e-4, "the column is compressed at the floor: {own}");
    assert!(
        (g.max_density_error - own).abs() < 1e-3 * own,
        "the GPU reports {} for densities of {own}",
        g.max_density_error
    );
    let cpu_own = compression(cpu.densities()) as f32;
    assert!((c.max_density_error - cpu_own).abs() < 1e-6, "CPU");
    assert!(
        (g.max_density_error - c.max_density_error).abs() < 0.05 * c.max_density_error,
        "GPU {} vs CPU {}",
        g.max_density_error,
        c.max_density_error
    );
}

/// PBF's approach condition (`timestep.rs`) on the GPU: the XSPH pass finds the fastest
/// approach of two neighbours and `plan` shortens the next substeps by it, as the CPU's
/// does. The accuracy report's head-on blobs at level 1 (1,024 particles) meet at 1 m/s
/// after 0.1 s; with 0.3 spacings per substep the condition sets the step from the contact
/// on.
/// The XSPH pass finds the approach speed too, so it runs while either needs it, and only
/// then: without XSPH and the approach condition a PBF substep records two dispatches less.
#[test]
fn gpu_pbf_records_its_xsph_pass_only_while_xsph_or_the_approach_condition_needs_it() {
    let ctx = gpu();
    let (params, tank, pts) = scene(SolverKind::Pbf);
    let per_substep = |xsph: f32, pbf_approach: f32| {
        let p = SphParams {
            xsph,
            pbf_approach,
            ..params.clone()
        };
        let mut g = GpuSolver::new(&ctx, p, tank, &pts, &vec![Vec3::ZERO; pts.len()]).unwrap();
        g.step(1.0 / 120.0);
        g.sync();
        g.dispatches_per_substep()
    };
    let (both, approach_only, xsph_only, neither) = (
        per_substep(0.01, 1.0),
        per_substep(0.0, 1.0),
        per_substep(0.01, 0.0),
        per_substep(0.0, 0.0),
    );
    assert_eq!(both, approach_only);
    assert_eq!(both, xsph_only);
    assert_eq!(neither, both - 2.0, "{neither} against {both}");
}

#[test]
fn gpu_pbf_shortens_its_substeps_when_neighbours_close_in_like_the_cpu() {
    let ctx = gpu();
    let (case, _) = noctiluca_sph::validation::drift(SolverKind::Pbf, 1, 1.0);
    let sc = case.scenario;
    let mut params = sc.params.clone();
    params.pbf_approach = 0.3;
    let mut cpu = CpuSolver::new(params.clone(), sc.tank, &sc.positions, &sc.velocities).unwrap();
    let mut gpu =
        GpuSolver::new(&ctx, params.clone(), sc.tank, &sc.positions, &sc.velocities).unwrap();
    let cap = params.dt_max;
    let mut bound = 0;
    for frame in 0..12 {
        let c = cpu.advance(case.frame);
        gpu.advance(case.frame);
        let g = gpu.sync();
        eprintln!(
            "frame {frame}: CPU {} substeps, dt {:.2e}; GPU {}, {:.2e}",
            c.substeps, c.dt_min, g.substeps, g.dt_min
        );
        if frame < 4 {
            // Apart: nothing closes in, both take the cap.
            assert!(
                c.dt_min > 0.99 * cap && g.dt_min > 0.99 * cap,
                "frame {frame}"
            );
        }
        if c.dt_min < 0.9 * cap {
            bound += 1;
            assert!(
                (g.dt_min - c.dt_min).abs() < 0.1 * c.dt_min,
                "frame {frame}: GPU dt {} vs CPU {}",
                g.dt_min,
                c.dt_min
            );
        }
    }
    assert!(bound >= 3, "the condition set the step in {bound} frames");
}

#[test]
fn gpu_flow_statistics_are_reduced_on_the_gpu_and_follow_the_cpu() {
    use noctiluca_sph::FlowStats;
    let ctx = gpu();
    let (params, tank, pts) = scene(SolverKind::Wcsph);
    let vel = vec![Vec3::ZERO; pts.len()];
    let mut cpu = CpuSolver::new(params.clone(), tank, &pts, &vel).unwrap();
    let mut gpu = GpuSolver::new(&ctx, params.clone(), tank, &pts, &vel).unwrap();
    let mut unasked = GpuSolver::new(&ctx, params, tank, &pts, &vel).unwrap();
    cpu.set_flow_stats(true);
    gpu.set_flow_stats(true);
    for _ in 0..12 {
        cpu.advance(1.0 / 120.0);
        gpu.advance(1.0 / 120.0);
        unasked.advance(1.0 / 120.0);
        // Each frame's report back before the next is planned: a GPU frames behind (a
        // loaded machine) plans from an older one and can owe time, which the CPU does not.
        gpu.sync();
    }
    let g = gpu
        .sync()
        .flow
        .expect("flow statistics in the GPU's report");
    // Exactly the statistics of the GPU's own velocities at the frame's end.
    let exact = FlowStats::of(&gpu.read_velocities());
    assert!(exact.max_speed > 0.1, "the column falls: {exact:?}");
    assert!((g.mean_speed - exact.mean_speed).abs() < 1e-4 * exact.mean_speed);
    assert!(
        (g.mean_kinetic_energy - exact.mean_kinetic_energy).abs()
            < 1e-4 * exact.mean_kinetic_energy
    );
    assert_eq!(g.max_speed, exact.max_speed);
    // And close to the CPU's (their adaptive steps differ a little).
    let c = cpu
        .last_report()
        .flow
        .expect("flow statistics in the CPU's report");
    assert!(
        (c.mean_speed - g.mean_speed).abs() < 0.05 * c.mean_speed,
        "CPU {c:?}, GPU {g:?}"
    );
    // Nothing is computed for a solver nobody asked.
    assert!(unasked.sync().flow.is_none());
}

#[test]
fn gpu_passes_are_timed_one_by_one_without_changing_the_water() {
    let ctx = gpu();
    let (params, tank, pts) = scene(SolverKind::Wcsph);
    let vel = vec![Vec3::ZERO; pts.len()];
    let mut timed = GpuSolver::new(&ctx, params.clone(), tank, &pts, &vel).unwrap();
    let mut plain = GpuSolver::new(&ctx, params, tank, &pts, &vel).unwrap();
    if !timed.time_passes(true) {
        eprintln!("this adapter has no timestamps inside passes: nothing to time");
        return;
    }
    for _ in 0..3 {
        timed.step(5e-4);
        plain.step(5e-4);
    }
    let (frames, times) = timed.pass_times();
    assert_eq!(frames, 3);
    let names: Vec<&str> = times.iter().map(|(k, _)| *k).collect();
    for pass in ["plan", "sort", "density", "forces"] {
        assert!(names.contains(&pass), "{pass} not timed: {times:?}");
    }
    assert!(times.iter().any(|(_, s)| *s > 0.0), "{times:?}");
    // The same water, particle by particle. Not to the bit: the sort ranks a cell's
    // particles by atomic increments, so their order, and with it the order of the sums,
    // can follow how the driver's threads interleave. A pass the timer broke would move
    // particles by far more than rounding.
    let state = |s: &GpuSolver| by_id(&s.read_positions(), &s.read_velocities(), &s.read_ids());
    let ((pt, vt), (pp, vp)) = (state(&timed), state(&plain));
    for i in 0..pt.len() {
        assert!(
            (pt[i] - pp[i]).length() < 1e-6,
            "particle {i}: {} vs {}",
            pt[i],
            pp[i]
        );
        assert!(
            (vt[i] - vp[i]).length() < 1e-4,
            "particle {i}: {} vs {}",
            vt[i],
            vp[i]
        );
    }
}

#[test]
fn gpu_derived_fields_match_cpu() {
    use noctiluca_sph::DerivedFields;
    let ctx = gpu();
    let (params, tank, pts) = scene(SolverKind::Wcsph);
    let vel = vec![Vec3::ZERO; pts.len()];
    let mut cpu = CpuSolver::new(params.clone(), tank, &pts, &vel).unwrap();
    let mut gpu = GpuSolver::new(&ctx, params, tank, &pts, &vel).unwrap();
    let both = DerivedFields {
        speed: true,
        shear_rate: true,
    };
    cpu.set_derived(both);
    gpu.set_derived(both);
    for _ in 0..30 {
        cpu.step(5e-4);
        gpu.step(5e-4);
    }
    cpu.update_derived();
    gpu.sync();
    let (gs, gh) = gpu.read_derived();
    let gids = gpu.read_ids();
    let (cs, ch) = (
        per_id(cpu.speed(), cpu.particle_ids()),
        per_id(cpu.shear_rate(), cpu.particle_ids()),
    );
    let (gs, gh) = (per_id(&gs, &gids), per_id(&gh, &gids));
    let max_shear = ch.iter().cloned().fold(0.0f32, f32::max);
    assert!(
        max_shear > 1.0,
        "the falling column shears ({max_shear} 1/s)"
    );
    for i in 0..cs.len() {
        assert!(
            (cs[i] - gs[i]).abs() < 1e-3 * cs[i].max(0.1),
            "speed {i}: {} vs {}",
            cs[i],
            gs[i]
        );
        assert!(
            (ch[i] - gh[i]).abs() < 1e-3 * max_shear,
            "shear {i}: {} vs {}",
            ch[i],
            gh[i]
        );
    }
}

/// After an adaptive frame (whose last planned substeps may find no time left) every
/// particle's density is its own: the CPU density recomputed at the GPU's positions.
#[test]
fn gpu_densities_belong_to_their_particles_after_advance() {
    let ctx = gpu();
    let (params, tank, pts) = scene(SolverKind::Wcsph);
    let vel = vec![Vec3::ZERO; pts.len()];
    let mut gpu = GpuSolver::new(&ctx, params.clone(), tank, &pts, &vel).unwrap();
    for _ in 0..6 {
        gpu.advance(1.0 / 60.0);
    }
    gpu.sync();
    // The GPU's positions and densities, slot by slot, against a CPU density pass over the
    // positions of the GPU's last density pass: the last real substep moved the particles
    // by dt·v after it, so compare with a tolerance of that motion's effect.
    let pos = gpu.read_positions();
    let dens = gpu.read_densities();
    let p3: Vec<Vec3> = pos.iter().map(|p| p.truncate()).collect();
    let cpu = CpuSolver::new(params, tank, &p3, &vec![Vec3::ZERO; p3.len()]).unwrap();
    let mut by_pos = vec![0.0f32; p3.len()];
    // CpuSolver::new sorts; map its densities back to the GPU's slots by id (= GPU slot).
    for (slot, &id) in cpu.particle_ids().iter().enumerate() {
        by_pos[id as usize] = cpu.densities()[slot];
    }
    let worst = dens
        .iter()
        .zip(&by_pos)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0f32, f32::max);
    assert!(
        worst < 20.0,
        "a density belongs to another particle: off by {worst} kg/m³"
    );
}

/// What `check` lets through (water and walls within `MAX_PARTICLES`, grids within
/// `MAX_GRID_CELLS`) fits in the storage buffers of any GPU: WebGPU's minimum binding size,
/// which every adapter offers.
#[test]
fn every_scene_check_passes_fits_the_smallest_gpu() {
    use noctiluca_sph::plugin::{MAX_GRID_CELLS, MAX_PARTICLES};
    let most = noctiluca_sph::gpu::largest_binding(
        MAX_PARTICLES as f64,
        MAX_PARTICLES as f64,
        MAX_GRID_CELLS as f64,
    );
    let minimum = noctiluca_engine::wgpu::Limits::default().max_storage_buffer_binding_size as f64;
    assert!(most <= minimum, "{most} > {minimum}");
}

/// Each DFSPH solve iterates to its tolerance in a frame far harder than the ones before,
/// like the CPU's: water at rest, then a 3 m/s jet (a hand's speed) driven into it. The GPU
/// records each solve's iterations before the frame's report says how many it needs: those
/// the last frames needed and as many again in reserve (gpu/plan.rs
/// `iterations_to_record`); the ones a converged solve leaves over launch nothing
/// (gpu/density_error.rs). A solve that runs out reports the error it stopped at, above the
/// tolerance, as the GPU's do here without the reserve.
#[test]
fn gpu_dfsph_solves_converge_in_a_frame_far_harder_than_the_last() {
    let ctx = gpu();
    let params = SphParams {
        solver: SolverKind::Dfsph,
        spacing: 0.02,
        ..Default::default()
    };
    let tolerance = params.density_tolerance;
    let tank = Tank::new(Vec3::ZERO, Vec3::new(0.3, 0.3, 0.12));
    let pts = lattice_block(Vec3::ZERO, Vec3::new(0.3, 0.1, 0.12), 0.02, 0.01);
    let vel = vec![Vec3::ZERO; pts.len()];
    let jet = [VelocityInput {
        center: Vec3::new(0.15, 0.08, 0.06),
        radius: 0.08,
        velocity: Vec3::new(3.0, -3.0, 0.0),
        rate: 200.0,
    }];
    let frame = 1.0 / 60.0;
    // The calm frames' hardest solve, then each of the jet's first frames' reports.
    let run = |advance: &mut dyn FnMut(Option<&[VelocityInput]>) -> StepReport| {
        let calm = (0..6)
            .map(|_| advance(None).max_iterations_in_substep)
            .max()
            .unwrap();
        let struck: Vec<StepReport> = (0..4)
            .map(|f| advance((f == 0).then_some(&jet[..])))
            .collect();
        (calm, struck)
    };
    let mut cpu = CpuSolver::new(params.clone(), tank, &pts, &vel).unwrap();
    let (calm, on_cpu) = run(&mut |inputs| {
        if let Some(i) = inputs {
            cpu.set_velocity_inputs(i);
        }
        cpu.advance(frame)
    });
    let on_gpu = |reserve: Option<u32>| {
        let mut gpu = GpuSolver::new(&ctx, params.clone(), tank, &pts, &vel).unwrap();
        if let Some(r) = reserve {
            gpu.set_iteration_reserve(r);
        }
        run(&mut |inputs| {
            if let Some(i) = inputs {
                gpu.set_velocity_inputs(i);
            }
            gpu.advance(frame);
            gpu.sync()
        })
    };
    let (calm_gpu, with_reserve) = on_gpu(None);
    let (_, without) = on_gpu(Some(1));
    for (f, ((c, g), g1)) in on_cpu.iter().zip(&with_reserve).zip(&without).enumerate() {
        eprintln!(
            "frame {f}: CPU {} iterations at most, error {:.2e}; GPU {}, {:.2e}; without the reserve {}, {:.2e}",
            c.max_iterations_in_substep,
            c.max_density_error,
            g.max_iterations_in_substep,
            g.max_density_error,
            g1.max_iterations_in_substep,
            g1.max_density_error
        );
        assert!(c.max_density_error <= tolerance, "frame {f}: CPU {c:?}");
        assert!(
            g.max_density_error <= tolerance,
            "frame {f}: a GPU solve stopped at {} ({g:?})",
            g.max_density_error
        );
    }
    // The jet's first frame needed more iterations than the calm frames' estimate (their
    // hardest solve and a margin of 2), which was all a solve could run without the
    // reserve (measured: calm 6, jet 13 on both; without the reserve the GPU stopped at 8
    // iterations with a 0.5 % error).
    let (c, g) = (&on_cpu[0], &with_reserve[0]);
    assert!(
        c.max_iterations_in_substep > calm + 2 && g.max_iterations_in_substep > calm_gpu + 2,
        "calm {calm} (GPU {calm_gpu}), jet: CPU {c:?}, GPU {g:?}"
    );
    assert!(
        without[0].max_density_error > tolerance,
        "without the reserve: {:?}",
        without[0]
    );
}
