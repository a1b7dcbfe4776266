//! Peer benchmark: salva3d (Dimforge) on the Noctiluca reference dam break.
//!
//! Scene (docs/validation.md): closed tank [0,2]×[0,1.5]×[0,0.5] m, y up, g = 9.81 m/s²;
//! water block [0,0.5]×[0,1.0]×[0,0.5] m at the x = 0 end, ρ₀ = 1000 kg/m³; fluid particles on
//! a cubic lattice of spacing 2r starting 3r inside each block face, nx = nz = n, ny = 2n + 2,
//! r = 0.25/(n + 2), support radius 4r, kinematic viscosity 0.01 m²/s.
//!
//! The tank walls are salva boundary particles (Akinci-style: salva computes each boundary
//! particle's volume as 1/Σ W over its boundary neighbours) on the same 2r lattice, in
//! `--boundary-layers` layers (default 1, as in Akinci et al. 2012) whose first layer is centred
//! r outside each wall face. salva recomputes boundary–boundary contacts (for the boundary
//! volumes) every substep, over all boundary particles, so their count weighs on its cost.
//!
//! Prints one JSON line to stdout; progress goes to stderr.

use std::time::Instant;

use nalgebra::Vector3;
use salva3d::object::interaction_groups::InteractionGroups;
use salva3d::object::{Boundary, Fluid};
use salva3d::solver::{ArtificialViscosity, DFSPHSolver, DfsphParameters, IISPHSolver};
use salva3d::LiquidWorld;

#[derive(Clone, Copy, PartialEq)]
enum Solver {
    Dfsph,
    Iisph,
}

struct Args {
    n: usize,
    steps: usize,
    warmup: usize,
    threads: usize,
    dt: Option<f32>,
    solver: Solver,
    boundary_layers: usize,
    max_density_error: f32,
    max_divergence_error: f32,
    min_iter: usize,
    max_iter: usize,
    viscosity: f32,
    /// Run the first `sim_time` simulated seconds with an adaptive step instead of
    /// `warmup` + `steps` fixed ones.
    sim_time: Option<f64>,
    cfl: f32,
    dt_min: f32,
    dt_max: f32,
}

fn usage() -> ! {
    eprintln!(
        "usage: salva-peer-bench [--n 17] [--steps 100] [--warmup 20] [--threads 2] \
         [--dt SECONDS] [--solver dfsph|iisph] [--boundary-layers 1] \
         [--max-density-error 0.001] [--max-divergence-error 0.1] [--min-iter 2] \
         [--max-iter 100] [--viscosity 0.01] [--sim-time T [--cfl 0.5] [--dt-min 0.0001] \
         [--dt-max 0.005]]"
    );
    std::process::exit(2)
}

fn num<T: std::str::FromStr>(key: &str, val: &str) -> T {
    val.parse().unwrap_or_else(|_| {
        eprintln!("bad value for {key}: {val}");
        usage()
    })
}

fn parse_args() -> Args {
    let mut a = Args {
        n: 17,
        steps: 100,
        warmup: 20,
        threads: std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1),
        dt: None,
        solver: Solver::Dfsph,
        boundary_layers: 1,
        max_density_error: 0.001,
        max_divergence_error: 0.1,
        min_iter: 2,
        max_iter: 100,
        viscosity: 0.01,
        sim_time: None,
        cfl: 0.5,
        dt_min: 1e-4,
        dt_max: 5e-3,
    };
    let argv: Vec<String> = std::env::args().skip(1).collect();
    let mut i = 0;
    while i < argv.len() {
        let key = argv[i].as_str();
        if key == "-h" || key == "--help" {
            usage();
        }
        let val = argv.get(i + 1).cloned().unwrap_or_else(|| usage());
        match key {
            "--n" => a.n = num(key, &val),
            "--steps" => a.steps = num(key, &val),
            "--warmup" => a.warmup = num(key, &val),
            "--threads" => a.threads = num(key, &val),
            "--dt" => a.dt = Some(num(key, &val)),
            "--solver" => {
                a.solver = match val.as_str() {
                    "dfsph" => Solver::Dfsph,
                    "iisph" => Solver::Iisph,
                    _ => usage(),
                }
            }
            "--boundary-layers" => a.boundary_layers = num(key, &val),
            "--max-density-error" => a.max_density_error = num(key, &val),
            "--max-divergence-error" => a.max_divergence_error = num(key, &val),
            "--min-iter" => a.min_iter = num(key, &val),
            "--max-iter" => a.max_iter = num(key, &val),
            "--viscosity" => a.viscosity = num(key, &val),
            "--sim-time" => a.sim_time = Some(num(key, &val)),
            "--cfl" => a.cfl = num(key, &val),
            "--dt-min" => a.dt_min = num(key, &val),
            "--dt-max" => a.dt_max = num(key, &val),
            _ => usage(),
        }
        i += 2;
    }
    if a.n == 0 || a.threads == 0 || a.boundary_layers == 0 {
        usage();
    }
    a
}

/// Reference fluid lattice: spacing 2r, first particle 3r inside each block face.
fn fluid_particles(n: usize, r: f64) -> Vec<Vector3<f32>> {
    let (nx, ny, nz) = (n, 2 * n + 2, n);
    let mut out = Vec::with_capacity(nx * ny * nz);
    for i in 0..nx {
        for j in 0..ny {
            for k in 0..nz {
                out.push(Vector3::new(
                    (3.0 * r + 2.0 * r * i as f64) as f32,
                    (3.0 * r + 2.0 * r * j as f64) as f32,
                    (3.0 * r + 2.0 * r * k as f64) as f32,
                ));
            }
        }
    }
    out
}

/// Tank walls as boundary particles: lattice points x = -r + 2r·i that lie outside the open
/// tank interior, `layers` deep on every side (floor, lid and the four walls).
fn tank_particles(n: usize, r: f64, layers: usize) -> Vec<Vector3<f32>> {
    // Number of interior lattice points per axis: extent / 2r (exact for this r).
    let cells = |extent: f64| (extent / (2.0 * r)).round() as i64;
    let (mx, my, mz) = (cells(2.0), cells(1.5), cells(0.5));
    debug_assert_eq!(mz as usize, n + 2);
    let l = layers as i64;
    let mut out = Vec::new();
    for i in (1 - l)..=(mx + l) {
        for j in (1 - l)..=(my + l) {
            for k in (1 - l)..=(mz + l) {
                let inside =
                    (1..=mx).contains(&i) && (1..=my).contains(&j) && (1..=mz).contains(&k);
                if !inside {
                    out.push(Vector3::new(
                        (-r + 2.0 * r * i as f64) as f32,
                        (-r + 2.0 * r * j as f64) as f32,
                        (-r + 2.0 * r * k as f64) as f32,
                    ));
                }
            }
        }
    }
    out
}

fn main() {
    let args = parse_args();

    rayon::ThreadPoolBuilder::new()
        .num_threads(args.threads)
        .build_global()
        .expect("rayon global pool");
    let parallel = cfg!(feature = "parallel");
    if !parallel && args.threads > 1 {
        eprintln!("warning: built without the `parallel` feature: salva runs on one thread");
    }

    let n = args.n;
    let r64 = 0.25 / (n as f64 + 2.0);
    let r = r64 as f32;
    // Support radius h = 4r: salva's h = particle_radius * smoothing_factor * 2.
    let smoothing_factor = 2.0f32;
    let h = 4.0 * r;
    // Default fixed substep: 0.5 ms at n = 17, scaled with r (same rule as the
    // SPlisHSPlasH script), so that all peers run the same dt at a given n.
    let dt = args.dt.unwrap_or((0.5e-3 * 19.0 / (n as f64 + 2.0)) as f32);
    let gravity = Vector3::new(0.0f32, -9.81, 0.0);

    let fluid_pos = fluid_particles(n, r64);
    let boundary_pos = tank_particles(n, r64, args.boundary_layers);
    let nfluid = fluid_pos.len();
    let nboundary = boundary_pos.len();

    let (solver_name, mut world) = match args.solver {
        Solver::Dfsph => {
            let params = DfsphParameters {
                min_pressure_iter: args.min_iter,
                max_pressure_iter: args.max_iter,
                max_density_error: args.max_density_error,
                min_divergence_iter: args.min_iter,
                max_divergence_iter: args.max_iter,
                max_divergence_error: args.max_divergence_error,
            };
            let s: DFSPHSolver = DFSPHSolver::with_parameters(params);
            ("DFSPH", LiquidWorld::new(s, r, smoothing_factor, 1.0))
        }
        Solver::Iisph => {
            let mut s: IISPHSolver = IISPHSolver::new();
            s.min_pressure_iter = args.min_iter;
            s.max_pressure_iter = args.max_iter;
            s.max_density_error = args.max_density_error;
            ("IISPH", LiquidWorld::new(s, r, smoothing_factor, 1.0))
        }
    };

    let mut fluid = Fluid::new(fluid_pos, r, 1000.0, InteractionGroups::default());
    // Viscosity: salva has no physical-unit (m²/s) viscosity model; its ArtificialViscosity is
    // Monaghan's Π_ij with μ_ij = h v·r/(r² + 0.01h²) and coefficient α_eff·c.  Monaghan's
    // equivalence ν = α c h / (2(d + 2)) (d = 3) with c = 10 m/s, α = 1 gives
    // coefficient = 10 ν / (c h) so that the fluid–fluid part matches ν = 0.01 m²/s.
    // Fluid–boundary viscosity is off (as SPlisHSPlasH's default viscosityBoundary = 0).
    let visc = ArtificialViscosity::new(0.0, 0.0);
    let visc_coeff = 10.0 * args.viscosity / (visc.speed_of_sound * visc.alpha * h);
    let visc = ArtificialViscosity::new(visc_coeff, 0.0);
    fluid.nonpressure_forces.push(Box::new(visc));
    let _ = world.add_fluid(fluid);
    let _ = world.add_boundary(Boundary::new(boundary_pos, InteractionGroups::default()));

    let steps = match args.sim_time {
        Some(t) => format!("adaptive dt over {t} s"),
        None => format!("dt={dt:.6} warmup={} steps={}", args.warmup, args.steps),
    };
    eprintln!(
        "salva3d 0.11.0 {solver_name}: n={n} fluid={nfluid} boundary={nboundary} r={r:.6} h={h:.6} \
         threads={} parallel={parallel} {steps}",
        args.threads
    );

    if let Some(t_end) = args.sim_time {
        adaptive(
            &mut world,
            &args,
            t_end,
            r,
            gravity,
            nfluid,
            nboundary,
            solver_name,
        );
        return;
    }

    // Each LiquidWorld::step(dt) is exactly one substep in salva 0.11 (its TimestepManager
    // returns the whole step; adaptive CFL substepping is disabled in the crate).
    let t0 = Instant::now();
    for _ in 0..args.warmup {
        world.step(dt, &gravity);
    }
    let warm_s = t0.elapsed().as_secs_f64();

    let mut substeps = 0usize;
    let t1 = Instant::now();
    for _ in 0..args.steps {
        world.step(dt, &gravity);
        substeps += world.counters.nsubsteps;
    }
    let wall_s = t1.elapsed().as_secs_f64();

    // Sanity: the state must stay finite and inside (or near) the tank.
    let f = world.fluids().iter().next().unwrap().1;
    let mut vmax = 0.0f32;
    let mut vsum = 0.0f64;
    let mut finite = true;
    let mut outside = 0usize;
    for (p, v) in f.positions.iter().zip(f.velocities.iter()) {
        finite &= p.iter().all(|x| x.is_finite()) && v.iter().all(|x| x.is_finite());
        vmax = vmax.max(v.norm());
        vsum += v.norm() as f64;
        if p.x < -r || p.x > 2.0 + r || p.y < -r || p.y > 1.5 + r || p.z < -r || p.z > 0.5 + r {
            outside += 1;
        }
    }
    let sim_time = dt as f64 * (args.warmup + args.steps) as f64;
    eprintln!(
        "warm-up {:.3} s; timed {:.3} s; t_sim={sim_time:.4} s; max|v|={vmax:.3} m/s; finite={finite}; outside_tank={outside}",
        warm_s, wall_s
    );

    let pps = nfluid as f64 * substeps as f64 / wall_s;
    println!(
        "{{\"peer\":\"salva3d\",\"version\":\"0.11.0\",\"solver\":\"{solver_name}\",\"n\":{n},\"particles\":{nfluid},\
         \"boundary_particles\":{nboundary},\"substeps\":{substeps},\"dt\":{dt},\"threads\":{},\"parallel\":{parallel},\
         \"precision\":\"f32\",\"wall_s\":{wall_s:.6},\"particle_steps_per_s\":{pps:.1},\"s_per_substep\":{:.6},\
         \"sim_time_end_s\":{sim_time:.5},\"max_speed\":{vmax:.4},\"mean_speed\":{:.4},\"finite\":{finite},\"outside_tank\":{outside}}}",
        args.threads,
        wall_s / substeps as f64,
        vsum / nfluid as f64
    );
}

/// The first `t_end` simulated seconds with an adaptive step chosen here, since salva's own
/// is disabled: SPlisHSPlasH's CFL rule, dt = cfl · 0.4 · 2r / v_max (its `cflMethod` 1,
/// the diameter 2r), clamped to [dt_min, dt_max], with v_max the fastest fluid particle
/// after the previous step (dt_max at rest). The step never passes `t_end`.
#[allow(clippy::too_many_arguments)]
fn adaptive(
    world: &mut LiquidWorld,
    args: &Args,
    t_end: f64,
    r: f32,
    gravity: Vector3<f32>,
    nfluid: usize,
    nboundary: usize,
    solver_name: &str,
) {
    let fastest = |w: &LiquidWorld| {
        let f = w.fluids().iter().next().unwrap().1;
        f.velocities.iter().map(|v| v.norm()).fold(0.0f32, f32::max)
    };
    let (mut t, mut substeps, mut dt_sum) = (0.0f64, 0usize, 0.0f64);
    let t0 = Instant::now();
    while t < t_end - 1e-9 {
        let v = fastest(world);
        let cfl_dt = if v > 0.0 {
            args.cfl * 0.4 * 2.0 * r / v
        } else {
            args.dt_max
        };
        let dt = cfl_dt
            .clamp(args.dt_min, args.dt_max)
            .min((t_end - t) as f32);
        world.step(dt, &gravity);
        substeps += world.counters.nsubsteps.max(1);
        t += dt as f64;
        dt_sum += dt as f64;
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let f = world.fluids().iter().next().unwrap().1;
    let finite = f
        .positions
        .iter()
        .zip(f.velocities.iter())
        .all(|(p, v)| p.iter().all(|x| x.is_finite()) && v.iter().all(|x| x.is_finite()));
    let vmax = fastest(world);
    eprintln!(
        "salva3d 0.11.0 {solver_name} adaptive: {substeps} substeps over {t:.4} s in {wall_s:.3} s wall; max|v|={vmax:.3} m/s; finite={finite}"
    );
    println!(
        "{{\"peer\":\"salva3d\",\"version\":\"0.11.0\",\"solver\":\"{solver_name}\",\"particles\":{nfluid},\
         \"boundary_particles\":{nboundary},\"substeps\":{substeps},\"mean_dt\":{:.6},\"threads\":{},\
         \"precision\":\"f32\",\"wall_s\":{wall_s:.6},\"sim_time_s\":{t:.6},\"max_speed\":{vmax:.4},\"finite\":{finite}}}",
        dt_sum / substeps.max(1) as f64,
        args.threads
    );
}
