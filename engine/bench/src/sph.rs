//! `noctiluca bench sph`: SPH throughput on the reference dam break.

use crate::args::{BackendArg, SolverArg, gpu_if};
use crate::report::write_json;
use clap::Args;
use noctiluca_sph::setup::Scenario;
use noctiluca_sph::validation::fit_slope;
use noctiluca_sph::{Backend, CpuSolver, GpuSolver, SolverKind, SphBackend};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Args)]
pub(crate) struct SphBench {
    /// Lattice parameters n of the reference dam break (n²(2n+2) particles):
    /// 17 → 10,404, 30 → 55,800, 46 → 198,904.
    #[arg(long, value_delimiter = ',', default_values_t = [17, 30, 46])]
    n: Vec<u32>,
    #[arg(long, value_delimiter = ',', value_enum, default_values_t = [BackendArg::Cpu, BackendArg::Gpu])]
    backend: Vec<BackendArg>,
    #[arg(long, value_delimiter = ',', value_enum, default_values_t = [SolverArg::Wcsph])]
    solver: Vec<SolverArg>,
    /// Particle-substeps to measure per case (the substep count is this over N, at least 3).
    #[arg(long, default_value_t = 2_000_000)]
    work: u64,
    /// Substeps run before timing (first-touch, pipeline warm-up).
    #[arg(long, default_value_t = 2)]
    warmup: u32,
    /// Fixed substep dt in seconds (default: the adaptive dt of the initial state), e.g.
    /// 0.0005 to match bench/peers.
    #[arg(long)]
    dt: Option<f32>,
    /// Timed substeps per case (default: from --work).
    #[arg(long)]
    steps: Option<u32>,
    /// Write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

struct Row {
    backend: &'static str,
    solver: SolverKind,
    n_lattice: u32,
    particles: usize,
    substeps: u32,
    dt: f32,
    wall_s: f64,
    bytes_per_particle: usize,
    /// GPU only: the timed run's counts, and the GPU's own time per substep (timestamps).
    gpu: Option<GpuFigures>,
}

/// What the GPU did in the timed substeps, per substep, and its timestamped time.
struct GpuFigures {
    dispatches: f64,
    upload_bytes: f64,
    blocking_waits: u64,
    readback_bytes: u64,
    /// ms per substep by pass, from timestamps (None: the adapter has none inside passes).
    passes: Option<Vec<(String, f64)>>,
}

impl GpuFigures {
    fn gpu_ms(&self) -> Option<f64> {
        self.passes
            .as_ref()
            .map(|p| p.iter().map(|(_, ms)| ms).sum())
    }
}

impl GpuFigures {
    fn json(&self) -> serde_json::Value {
        json!({
            "dispatches_per_substep": self.dispatches,
            "upload_bytes_per_substep": self.upload_bytes,
            "blocking_waits": self.blocking_waits,
            "readback_bytes": self.readback_bytes,
            "gpu_ms_per_substep": self.gpu_ms(),
            "gpu_ms_per_substep_by_pass": self.passes.as_ref().map(|p| {
                p.iter().map(|(k, v)| (k.clone(), json!(v))).collect::<serde_json::Map<_, _>>()
            }),
        })
    }
}

impl Row {
    fn s_per_substep(&self) -> f64 {
        self.wall_s / self.substeps as f64
    }
    fn particle_steps_per_s(&self) -> f64 {
        self.particles as f64 * self.substeps as f64 / self.wall_s
    }
}

pub(crate) fn run(a: SphBench) -> ExitCode {
    let gpu = match gpu_if(a.backend.contains(&BackendArg::Gpu)) {
        Ok(g) => g,
        Err(code) => return code,
    };
    let threads = rayon::current_num_threads();
    println!(
        "SPH benchmark: reference dam break (docs/validation.md), fixed dt = the adaptive dt of the initial state; CPU {threads} threads{}",
        gpu.as_ref()
            .map(|g| format!(", GPU {} ({:?})", g.info.name, g.info.device_type))
            .unwrap_or_default()
    );
    if gpu
        .as_ref()
        .is_some_and(|g| g.info.device_type == noctiluca_engine::wgpu::DeviceType::Cpu)
    {
        println!(
            "note: the GPU adapter is a software renderer; its timings say nothing about a real GPU"
        );
    }
    let mut rows = Vec::new();
    for &solver in &a.solver {
        for &n in &a.n {
            for &backend in &a.backend {
                let sc = Scenario::dam_break(n, solver.kind());
                let particles = sc.positions.len();
                let substeps = a
                    .steps
                    .unwrap_or((a.work / particles.max(1) as u64).max(3) as u32);
                let water = |kind: Backend| sc.backend(kind, gpu.as_ref());
                let mut s = match water(backend.kind()) {
                    Ok(s) => s,
                    Err(e) => {
                        eprintln!("error: {e}");
                        return ExitCode::from(1);
                    }
                };
                // The adaptive dt of the initial state: the CPU solver's, the set-up path of
                // both backends (the GPU solver starts from its state).
                let dt = match (a.dt, s.as_cpu()) {
                    (Some(dt), _) => dt,
                    (None, Some(cpu)) => cpu.dt_limit(),
                    (None, None) => match water(Backend::Cpu) {
                        Ok(cpu) => cpu.as_cpu().expect("a CPU backend").dt_limit(),
                        Err(e) => {
                            eprintln!("error: {e}");
                            return ExitCode::from(1);
                        }
                    },
                };
                let before = gpu.as_ref().map(|g| g.counters.counts());
                let wall_s = time_substeps(s.as_mut(), dt, a.warmup, substeps);
                let figures = gpu
                    .as_ref()
                    .zip(before)
                    .filter(|_| s.as_gpu().is_some())
                    .map(|(g, before)| {
                        let c = g.counters.counts() - before;
                        let k = (substeps + a.warmup) as f64;
                        GpuFigures {
                            dispatches: c.dispatches as f64 / k,
                            upload_bytes: c.upload_bytes as f64 / k,
                            blocking_waits: c.blocking_waits,
                            readback_bytes: c.readback_bytes,
                            passes: gpu_pass_times(s.as_mut(), dt, substeps.min(20)),
                        }
                    });
                // Memory per particle is a figure of each backend's own layout.
                let bytes_per_particle = s
                    .as_cpu()
                    .map_or_else(GpuSolver::bytes_per_particle, CpuSolver::bytes_per_particle);
                let row = Row {
                    backend: backend.name(),
                    solver: solver.kind(),
                    n_lattice: n,
                    particles,
                    substeps,
                    dt,
                    wall_s,
                    bytes_per_particle,
                    gpu: figures,
                };
                eprintln!(
                    "  {} {} n={} ({} particles): {:.3} ms/substep",
                    row.backend,
                    row.solver,
                    n,
                    particles,
                    row.s_per_substep() * 1e3
                );
                rows.push(row);
            }
        }
    }
    println!(
        "{:<8} {:<12} {:>10} {:>9} {:>14} {:>18} {:>10}",
        "backend",
        "solver",
        "particles",
        "substeps",
        "ms/substep",
        "particle-steps/s",
        "B/particle"
    );
    for r in &rows {
        println!(
            "{:<8} {:<12} {:>10} {:>9} {:>14.3} {:>18.3e} {:>10}",
            r.backend,
            r.solver.as_str(),
            r.particles,
            r.substeps,
            r.s_per_substep() * 1e3,
            r.particle_steps_per_s(),
            r.bytes_per_particle
        );
    }
    for r in rows.iter().filter_map(|r| r.gpu.as_ref().map(|g| (r, g))) {
        let (r, g) = r;
        println!(
            "{} {} {} particles: {:.1} dispatches and {:.0} B uploaded per substep, {} blocking waits ({} B back) in the run, GPU time {}",
            r.backend,
            r.solver.as_str(),
            r.particles,
            g.dispatches,
            g.upload_bytes,
            g.blocking_waits,
            g.readback_bytes,
            match &g.passes {
                Some(p) => format!(
                    "{:.3} ms/substep (timestamps: {})",
                    g.gpu_ms().unwrap_or(0.0),
                    p.iter()
                        .map(|(k, ms)| format!("{k} {ms:.3}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
                None => "not timestamped by this adapter".into(),
            }
        );
    }
    // How time per substep grows with N: the exponent of a power-law fit per backend/solver.
    let mut scaling = Vec::new();
    for backend in ["cpu", "gpu"] {
        for &solver in &a.solver {
            let pts: Vec<(f64, f64)> = rows
                .iter()
                .filter(|r| r.backend == backend && r.solver == solver.kind())
                .map(|r| ((r.particles as f64).ln(), r.s_per_substep().ln()))
                .collect();
            if pts.len() >= 2 {
                let k = fit_slope(&pts).unwrap_or(0.0);
                println!(
                    "{backend} {}: time per substep grows as N^{k:.2} over {}–{} particles",
                    solver.kind().as_str(),
                    rows.iter()
                        .filter(|r| r.backend == backend)
                        .map(|r| r.particles)
                        .min()
                        .unwrap_or(0),
                    rows.iter()
                        .filter(|r| r.backend == backend)
                        .map(|r| r.particles)
                        .max()
                        .unwrap_or(0)
                );
                scaling.push(json!({"backend": backend, "solver": solver.kind().as_str(), "time_exponent": k}));
            }
        }
    }
    if let Some(path) = &a.json {
        let out = json!({
            "benchmark": "sph",
            "scene": "reference dam break, docs/validation.md",
            "cpu_threads": threads,
            "gpu_adapter": gpu.as_ref().map(|g| g.info.name.clone()),
            "gpu_device_type": gpu.as_ref().map(|g| format!("{:?}", g.info.device_type)),
            "rows": rows.iter().map(|r| json!({
                "backend": r.backend,
                "solver": r.solver.as_str(),
                "lattice_n": r.n_lattice,
                "particles": r.particles,
                "substeps": r.substeps,
                "dt_s": r.dt,
                "wall_s": r.wall_s,
                "s_per_substep": r.s_per_substep(),
                "particle_steps_per_s": r.particle_steps_per_s(),
                "bytes_per_particle": r.bytes_per_particle,
                "gpu": r.gpu.as_ref().map(GpuFigures::json),
            })).collect::<Vec<_>>(),
            "scaling": scaling,
        });
        return write_json(path, &out);
    }
    ExitCode::SUCCESS
}

/// Wall seconds of `substeps` substeps of `dt` after `warmup` untimed ones, the device
/// waited for before the clock starts and before it stops.
/// The GPU's own time per substep and pass (timestamps after every dispatch, each timed
/// substep read back: run apart from the wall-time run), over `substeps` more substeps;
/// None where the adapter has no timestamps inside passes.
fn gpu_pass_times(s: &mut dyn SphBackend, dt: f32, substeps: u32) -> Option<Vec<(String, f64)>> {
    let g = s.as_gpu_mut()?;
    if !g.time_passes(true) {
        return None;
    }
    for _ in 0..substeps.max(1) {
        g.step(dt);
    }
    let (frames, times) = g.pass_times();
    g.time_passes(false);
    let k = frames.max(1) as f64;
    Some(
        times
            .into_iter()
            .map(|(pass, secs)| (pass.to_string(), secs / k * 1e3))
            .collect(),
    )
}

fn time_substeps(s: &mut dyn SphBackend, dt: f32, warmup: u32, substeps: u32) -> f64 {
    for _ in 0..warmup {
        s.step(dt);
    }
    s.sync();
    let t0 = Instant::now();
    for _ in 0..substeps {
        s.step(dt);
    }
    s.sync();
    t0.elapsed().as_secs_f64()
}
