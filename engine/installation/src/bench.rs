//! `noctiluca bench ...`: benchmarks. Tables on stdout, the same figures as JSON with
//! `--json FILE` (field names say what and in which unit).

use clap::{Args, Subcommand, ValueEnum};
use noctiluca_engine::gpu::GpuContext;
use noctiluca_sph::params::SolverKind;
use noctiluca_sph::setup::Scenario;
use noctiluca_sph::{CpuSolver, GpuSolver};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub which: Which,
}

#[derive(Subcommand)]
pub enum Which {
    /// SPH throughput: particle-steps per second and time per substep on the reference
    /// dam break (docs/validation.md) for several particle counts, per backend and solver.
    Sph(SphBench),
    /// Render cost per frame: splats + tone map into the offscreen target, for several
    /// particle counts (a still block of water; the GPU is waited for each frame).
    Render(RenderBench),
    /// Glow cost per frame: the declarative model alone, and with a NumPy frame hook
    /// (readback, Python, upload), per backend and particle count.
    Glow(GlowBench),
    /// Stereo ingestion: publish → touched cells ready, and the engine's cost per frame,
    /// for several point counts (over iceoryx2 shared memory).
    Stereo(StereoBench),
    /// Props coupling cost per frame against the number of props and of their boundary
    /// particles: water alone, and water with floating balls (rapier step, force readback,
    /// moving boundary particles), per backend.
    Props(PropsBench),
    /// What accuracy costs in time: validation cases (hydrostatic column, dam break against
    /// experiments, viscous decay, drift) per solver, spacing and time-step factor, written
    /// as a Markdown table, an SVG plot of error against cost and JSON.
    Accuracy(crate::accuracy::AccuracyBench),
}

#[derive(Args)]
pub struct PropsBench {
    /// Numbers of props (0 is the water alone, the baseline of the ratio).
    #[arg(long, value_delimiter = ',', default_values_t = [0, 1, 4, 16])]
    pub props: Vec<usize>,
    /// Ball radii (m): with the 2 cm spacing these set the boundary particles per prop.
    #[arg(long, value_delimiter = ',', default_values_t = [0.04, 0.08])]
    pub radius: Vec<f32>,
    #[arg(long, value_delimiter = ',', value_enum, default_values_t = [BackendArg::Cpu, BackendArg::Gpu])]
    pub backend: Vec<BackendArg>,
    #[arg(long, default_value_t = 30)]
    pub frames: u32,
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

#[derive(Args)]
pub struct StereoBench {
    #[arg(long, value_delimiter = ',', default_values_t = [10_000, 100_000, 300_000])]
    pub points: Vec<usize>,
    #[arg(long, default_value_t = 60)]
    pub frames: u32,
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

#[derive(Args)]
pub struct GlowBench {
    /// Particle counts (approximate: a lattice block is filled).
    #[arg(long, value_delimiter = ',', default_values_t = [10_000, 100_000])]
    pub particles: Vec<u32>,
    #[arg(long, value_delimiter = ',', value_enum, default_values_t = [BackendArg::Cpu, BackendArg::Gpu])]
    pub backend: Vec<BackendArg>,
    #[arg(long, default_value_t = 30)]
    pub frames: u32,
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

#[derive(Args)]
pub struct RenderBench {
    /// Particle counts (approximate: a lattice block is filled).
    #[arg(long, value_delimiter = ',', default_values_t = [10_000, 100_000])]
    pub particles: Vec<u32>,
    #[arg(long, default_value_t = 30)]
    pub frames: u32,
    #[arg(long, default_value_t = 1280)]
    pub width: u32,
    #[arg(long, default_value_t = 720)]
    pub height: u32,
    /// Also read each frame back to the CPU (what `--out` costs).
    #[arg(long)]
    pub readback: bool,
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    Cpu,
    Gpu,
}

impl BackendArg {
    pub(crate) fn name(self) -> &'static str {
        match self {
            BackendArg::Cpu => "cpu",
            BackendArg::Gpu => "gpu",
        }
    }

    fn water_backend(self) -> noctiluca_sph::Backend {
        match self {
            BackendArg::Cpu => noctiluca_sph::Backend::Cpu,
            BackendArg::Gpu => noctiluca_sph::Backend::Gpu,
        }
    }
}

/// The GPU context when one is `needed`; an error is printed and becomes the exit code.
pub(crate) fn gpu_if(needed: bool) -> Result<Option<GpuContext>, ExitCode> {
    if !needed {
        return Ok(None);
    }
    GpuContext::new().map(Some).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(1)
    })
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SolverArg {
    Mueller2003,
    Wcsph,
    Dfsph,
}

impl SolverArg {
    pub(crate) fn kind(self) -> SolverKind {
        match self {
            SolverArg::Mueller2003 => SolverKind::Mueller2003,
            SolverArg::Wcsph => SolverKind::Wcsph,
            SolverArg::Dfsph => SolverKind::Dfsph,
        }
    }
}

#[derive(Args)]
pub struct SphBench {
    /// Lattice parameters n of the reference dam break (n²(2n+2) particles):
    /// 17 → 10,404, 30 → 55,800, 46 → 198,904.
    #[arg(long, value_delimiter = ',', default_values_t = [17, 30, 46])]
    pub n: Vec<u32>,
    #[arg(long, value_delimiter = ',', value_enum, default_values_t = [BackendArg::Cpu, BackendArg::Gpu])]
    pub backend: Vec<BackendArg>,
    #[arg(long, value_delimiter = ',', value_enum, default_values_t = [SolverArg::Wcsph])]
    pub solver: Vec<SolverArg>,
    /// Particle-substeps to measure per case (the substep count is this over N, at least 3).
    #[arg(long, default_value_t = 2_000_000)]
    pub work: u64,
    /// Substeps run before timing (first-touch, pipeline warm-up).
    #[arg(long, default_value_t = 2)]
    pub warmup: u32,
    /// Fixed substep dt in seconds (default: the adaptive dt of the initial state), e.g.
    /// 0.0005 to match bench/peers.
    #[arg(long)]
    pub dt: Option<f32>,
    /// Timed substeps per case (default: from --work).
    #[arg(long)]
    pub steps: Option<u32>,
    /// Write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

pub fn run(args: BenchArgs) -> ExitCode {
    match args.which {
        Which::Sph(a) => sph(a),
        Which::Render(a) => render(a),
        Which::Glow(a) => glow(a),
        Which::Props(a) => props(a),
        Which::Accuracy(a) => crate::accuracy::run(a),
        Which::Stereo(a) => stereo(a),
    }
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
}

impl Row {
    fn s_per_substep(&self) -> f64 {
        self.wall_s / self.substeps as f64
    }
    fn particle_steps_per_s(&self) -> f64 {
        self.particles as f64 * self.substeps as f64 / self.wall_s
    }
}

fn sph(a: SphBench) -> ExitCode {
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
                // The CPU solver is the set-up path of both backends (as in the plugin).
                let cpu =
                    match CpuSolver::new(sc.params.clone(), sc.tank, &sc.positions, &sc.velocities)
                    {
                        Ok(s) => s,
                        Err(e) => {
                            eprintln!("error: {e}");
                            return ExitCode::from(1);
                        }
                    };
                let dt = a.dt.unwrap_or(cpu.dt_limit());
                let (name, wall_s, bytes_per_particle) = match backend {
                    BackendArg::Cpu => {
                        let mut s = cpu;
                        let wall = time_substeps(&mut s, dt, a.warmup, substeps);
                        ("cpu", wall, s.bytes_per_particle())
                    }
                    BackendArg::Gpu => {
                        let ctx = gpu.as_ref().expect("gpu context opened above");
                        let mut s = match GpuSolver::from_cpu(ctx, &cpu) {
                            Ok(s) => s,
                            Err(e) => {
                                eprintln!("error: {e}");
                                return ExitCode::from(1);
                            }
                        };
                        let wall = time_substeps(&mut s, dt, a.warmup, substeps);
                        ("gpu", wall, GpuSolver::bytes_per_particle())
                    }
                };
                let row = Row {
                    backend: name,
                    solver: solver.kind(),
                    n_lattice: n,
                    particles,
                    substeps,
                    dt,
                    wall_s,
                    bytes_per_particle,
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
                let k = fit_slope(&pts);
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
            })).collect::<Vec<_>>(),
            "scaling": scaling,
        });
        return write_json(path, &out);
    }
    ExitCode::SUCCESS
}

/// A backend as the benchmark drives it: fixed substeps, and a wait for the device.
trait Substeps {
    fn substep(&mut self, dt: f32);
    fn wait(&mut self) {}
}

impl Substeps for CpuSolver {
    fn substep(&mut self, dt: f32) {
        self.step(dt);
    }
}

impl Substeps for GpuSolver {
    fn substep(&mut self, dt: f32) {
        self.step(dt);
    }
    fn wait(&mut self) {
        self.sync();
    }
}

/// Wall seconds of `substeps` substeps of `dt` after `warmup` untimed ones, the device
/// waited for before the clock starts and before it stops.
fn time_substeps(s: &mut impl Substeps, dt: f32, warmup: u32, substeps: u32) -> f64 {
    for _ in 0..warmup {
        s.substep(dt);
    }
    s.wait();
    let t0 = Instant::now();
    for _ in 0..substeps {
        s.substep(dt);
    }
    s.wait();
    t0.elapsed().as_secs_f64()
}

/// Writes a benchmark's figures as JSON (`--json FILE`).
fn write_json(path: &std::path::Path, value: &serde_json::Value) -> ExitCode {
    match std::fs::write(
        path,
        serde_json::to_string_pretty(value).unwrap_or_default(),
    ) {
        Ok(()) => {
            println!("json: {}", path.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: cannot write {}: {e}", path.display());
            ExitCode::from(1)
        }
    }
}

fn fit_slope(pts: &[(f64, f64)]) -> f64 {
    let n = pts.len() as f64;
    let (sx, sy) = pts.iter().fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (mx, my) = (sx / n, sy / n);
    let (num, den) = pts.iter().fold((0.0, 0.0), |a, p| {
        (a.0 + (p.0 - mx) * (p.1 - my), a.1 + (p.0 - mx).powi(2))
    });
    if den > 0.0 { num / den } else { 0.0 }
}

fn render(a: RenderBench) -> ExitCode {
    use noctiluca_engine::frame::FrameImage;
    use noctiluca_engine::glam::Vec3;
    use noctiluca_engine::scene::Tank;
    use noctiluca_render::{RenderSettings, Renderer};
    use noctiluca_sph::{Backend, FluidBlock, SphParams, Water, WaterConfig};
    let ctx = match GpuContext::new() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    println!(
        "render benchmark: {}×{}, GPU {} ({:?}){}",
        a.width,
        a.height,
        ctx.info.name,
        ctx.info.device_type,
        if a.readback { ", with readback" } else { "" }
    );
    let tank = Tank::new(Vec3::ZERO, Vec3::new(2.0, 1.5, 0.5));
    let mut rows = Vec::new();
    for &n in &a.particles {
        // A block 2 × 0.5 × 0.5 m of the spacing that gives about n particles.
        let spacing = (2.0f32 * 0.5 * 0.5 / n.max(1) as f32).cbrt();
        let config = WaterConfig {
            backend: Backend::Cpu,
            params: SphParams {
                spacing,
                ..Default::default()
            },
            blocks: vec![FluidBlock {
                min: Vec3::ZERO,
                max: Vec3::new(2.0, 0.5, 0.5),
                velocity: Vec3::new(0.5, 0.0, 0.0),
            }],
        };
        let water = match Water::new(config, &tank, None) {
            Ok(w) => w,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(1);
            }
        };
        let mut settings = RenderSettings::for_tank(&tank);
        settings.splat_radius = spacing;
        let mut renderer = match Renderer::new(&ctx, settings, tank, a.width, a.height) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(1);
            }
        };
        let mut image = FrameImage::default();
        let mut frame = || {
            renderer.draw(&ctx, &water, &noctiluca_signals::Emission::None, None);
            if a.readback {
                renderer.read_back(&ctx, &mut image, 0);
            } else {
                let _ = ctx
                    .device
                    .poll(noctiluca_engine::wgpu::PollType::wait_indefinitely());
            }
        };
        frame();
        let t0 = Instant::now();
        for _ in 0..a.frames {
            frame();
        }
        let ms = t0.elapsed().as_secs_f64() * 1e3 / a.frames as f64;
        println!("{:>10} particles: {:>9.3} ms/frame", water.len(), ms);
        rows.push(json!({"particles": water.len(), "ms_per_frame": ms, "frames": a.frames}));
    }
    if let Some(path) = &a.json {
        let out = json!({
            "benchmark": "render",
            "width": a.width,
            "height": a.height,
            "readback": a.readback,
            "gpu_adapter": ctx.info.name,
            "gpu_device_type": format!("{:?}", ctx.info.device_type),
            "rows": rows,
        });
        return write_json(path, &out);
    }
    ExitCode::SUCCESS
}

/// The hook the glow benchmark times: a typical artist's NumPy pass over every particle.
const BENCH_HOOK: &str = r#"import numpy as np
import noctiluca as nl
pattern = nl.Pattern("bench")

@pattern.on_frame
def shimmer(frame):
    wave = 0.6 + 0.4 * np.sin(30.0 * frame.position[:, 1] + 2.0 * frame.time)
    frame.color *= wave[:, None].astype(np.float32)
"#;

fn glow(a: GlowBench) -> ExitCode {
    use noctiluca_engine::glam::Vec3;
    use noctiluca_engine::scene::Tank;
    use noctiluca_glow::{Glow, GlowConfig};
    use noctiluca_python::{GlowParams, HostConfig};
    use noctiluca_signals::{Touch, TouchSource};
    use noctiluca_sph::{DerivedFields, FluidBlock, SphParams, Water, WaterConfig};
    let gpu = match gpu_if(a.backend.contains(&BackendArg::Gpu)) {
        Ok(g) => g,
        Err(code) => return code,
    };
    let dir = std::env::temp_dir().join(format!("noctiluca-bench-glow-{}", std::process::id()));
    let hook = dir.join("bench_hook.py");
    if let Err(e) = std::fs::create_dir_all(&dir).and_then(|_| std::fs::write(&hook, BENCH_HOOK)) {
        eprintln!("error: cannot write {}: {e}", hook.display());
        return ExitCode::from(1);
    }
    println!(
        "glow benchmark: ms per frame, {} frames each{}",
        a.frames,
        gpu.as_ref()
            .map(|c| format!(", GPU {} ({:?})", c.info.name, c.info.device_type))
            .unwrap_or_default()
    );
    println!(
        "{:>8} {:>10} {:>14} {:>14} {:>8}",
        "backend", "particles", "declarative", "numpy hook", "ratio"
    );
    let tank = Tank::new(Vec3::ZERO, Vec3::new(2.0, 1.5, 0.5));
    let mut rows = Vec::new();
    for &backend in &a.backend {
        for &n in &a.particles {
            let spacing = (2.0f32 * 0.5 * 0.5 / n.max(1) as f32).cbrt();
            let config = WaterConfig {
                backend: backend.water_backend(),
                params: SphParams {
                    spacing,
                    ..Default::default()
                },
                blocks: vec![FluidBlock {
                    min: Vec3::ZERO,
                    max: Vec3::new(2.0, 0.5, 0.5),
                    velocity: Vec3::new(0.5, 0.0, 0.0),
                }],
            };
            let mut water = match Water::new(config, &tank, gpu.as_ref()) {
                Ok(w) => w,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(1);
                }
            };
            // One short step so the shear rate the model reads exists.
            water.request_derived(DerivedFields {
                speed: false,
                shear_rate: true,
            });
            water.advance(1e-5);
            let touches = [Touch {
                center: Vec3::new(1.0, 0.25, 0.25),
                radius: 0.2,
                strength: 5.0,
                source: TouchSource::Camera,
            }];
            let time_mode = |pattern: Option<PathBuf>| -> Result<f64, String> {
                let host = HostConfig {
                    hook_budget: std::time::Duration::from_secs(30),
                    ..HostConfig::default()
                };
                let mut g = Glow::new(
                    &GlowConfig {
                        params: GlowParams::default(),
                        pattern,
                        host,
                    },
                    &water,
                )?;
                if let Some(e) = g.last_fault() {
                    return Err(e.to_string());
                }
                let dt = 1.0 / 60.0;
                let mut frame = |k: u32| {
                    g.update(&water, &touches, k as f64 * dt as f64, dt);
                    if let Some(c) = &gpu {
                        let _ = c
                            .device
                            .poll(noctiluca_engine::wgpu::PollType::wait_indefinitely());
                    }
                };
                frame(0);
                let t0 = Instant::now();
                for k in 1..=a.frames {
                    frame(k);
                }
                let ms = t0.elapsed().as_secs_f64() * 1e3 / a.frames as f64;
                match g.last_fault() {
                    Some(e) => Err(e.to_string()),
                    None => Ok(ms),
                }
            };
            let (decl, numpy) = match (time_mode(None), time_mode(Some(hook.clone()))) {
                (Ok(d), Ok(h)) => (d, h),
                (Err(e), _) | (_, Err(e)) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(1);
                }
            };
            let name = backend.name();
            println!(
                "{:>8} {:>10} {:>11.3} ms {:>11.3} ms {:>7.1}×",
                name,
                water.len(),
                decl,
                numpy,
                numpy / decl
            );
            rows.push(json!({
                "backend": name,
                "particles": water.len(),
                "declarative_ms_per_frame": decl,
                "numpy_hook_ms_per_frame": numpy,
                "hook_over_declarative": numpy / decl,
                "frames": a.frames,
            }));
        }
    }
    std::fs::remove_dir_all(&dir).ok();
    if let Some(path) = &a.json {
        let out = json!({
            "benchmark": "glow",
            "gpu_adapter": gpu.as_ref().map(|c| c.info.name.clone()),
            "hook": BENCH_HOOK,
            "rows": rows,
        });
        return write_json(path, &out);
    }
    ExitCode::SUCCESS
}

fn props(a: PropsBench) -> ExitCode {
    use noctiluca_engine::glam::Vec3;
    use noctiluca_engine::scene::Tank;
    use noctiluca_props::prelude::*;
    use noctiluca_sph::{FluidBlock, SphParams, Water, WaterBuilder, WaterConfig};
    let gpu = match gpu_if(a.backend.contains(&BackendArg::Gpu)) {
        Ok(g) => g,
        Err(code) => return code,
    };
    println!(
        "props benchmark: ms per frame (1/60 s simulated), {} frames each after 10 to settle{}",
        a.frames,
        gpu.as_ref()
            .map(|c| format!(", GPU {} ({:?})", c.info.name, c.info.device_type))
            .unwrap_or_default()
    );
    println!(
        "{:>8} {:>6} {:>7} {:>9} {:>10} {:>12} {:>12} {:>9}",
        "backend", "props", "radius", "boundary", "particles", "frame", "props.step", "vs water"
    );
    let tank = Tank::new(Vec3::ZERO, Vec3::new(1.0, 0.5, 0.5));
    let level = 0.25;
    let mut rows = Vec::new();
    for &backend in &a.backend {
        let mut baseline = None;
        for &radius in &a.radius {
            for &count in &a.props {
                if count == 0 && baseline.is_some() {
                    continue;
                }
                let config = WaterConfig {
                    backend: backend.water_backend(),
                    params: SphParams {
                        spacing: 0.02,
                        ..Default::default()
                    },
                    blocks: vec![FluidBlock {
                        min: Vec3::ZERO,
                        max: Vec3::new(1.0, level, 0.5),
                        velocity: Vec3::ZERO,
                    }],
                };
                let mut builder = WaterBuilder::new(config);
                // Floating balls on a grid over the surface.
                let per_row = (count as f32).sqrt().ceil().max(1.0) as usize;
                let specs: Vec<PropSpec> = (0..count)
                    .map(|i| {
                        let (ix, iz) = (i % per_row, i / per_row);
                        let at = Vec3::new(
                            (ix as f32 + 0.5) / per_row as f32,
                            level,
                            (iz as f32 + 0.5) / per_row as f32 * 0.5,
                        );
                        PropSpec::dynamic(
                            &format!("ball{i}"),
                            PropShape::Ball { radius },
                            MassSpec::Density(500.0),
                            at,
                        )
                    })
                    .collect();
                let fits = 2.0 * radius * per_row as f32 <= 0.5;
                if !fits {
                    continue;
                }
                let mut props = match Props::new(
                    PropsConfig {
                        props: specs,
                        ..Default::default()
                    },
                    &tank,
                    &mut builder,
                ) {
                    Ok(p) => p,
                    Err(e) => {
                        eprintln!("error: {e}");
                        return ExitCode::from(1);
                    }
                };
                let mut water = match builder.build(&tank, gpu.as_ref()) {
                    Ok((w, _)) => w,
                    Err(e) => {
                        eprintln!("error: {e}");
                        return ExitCode::from(1);
                    }
                };
                let dt = 1.0 / 60.0;
                let frame = |props: &mut Props, water: &mut Water| -> f64 {
                    let t = Instant::now();
                    props.step(water, dt, &[]);
                    let step = t.elapsed().as_secs_f64();
                    water.advance(dt);
                    if let Some(g) = water.gpu_mut() {
                        g.sync();
                    }
                    step
                };
                for _ in 0..10 {
                    frame(&mut props, &mut water);
                }
                let t0 = Instant::now();
                let mut step_s = 0.0;
                for _ in 0..a.frames {
                    step_s += frame(&mut props, &mut water);
                }
                let ms = t0.elapsed().as_secs_f64() * 1e3 / a.frames as f64;
                let step_ms = step_s * 1e3 / a.frames as f64;
                let base = *baseline.get_or_insert(ms);
                let name = backend.name();
                let shown_radius = if count == 0 { 0.0 } else { radius };
                println!(
                    "{:>8} {:>6} {:>7.2} {:>9} {:>10} {:>9.2} ms {:>9.3} ms {:>8.2}×",
                    name,
                    count,
                    shown_radius,
                    props.boundary_particles(),
                    water.len(),
                    ms,
                    step_ms,
                    ms / base
                );
                rows.push(json!({
                    "backend": name,
                    "props": count,
                    "radius_m": shown_radius,
                    "boundary_particles": props.boundary_particles(),
                    "fluid_particles": water.len(),
                    "ms_per_frame": ms,
                    "props_step_ms": step_ms,
                    "over_water_alone": ms / base,
                    "frames": a.frames,
                }));
            }
        }
    }
    if let Some(path) = &a.json {
        let out = json!({
            "benchmark": "props",
            "gpu_adapter": gpu.as_ref().map(|c| c.info.name.clone()),
            "rows": rows,
        });
        return write_json(path, &out);
    }
    ExitCode::SUCCESS
}

fn stereo(a: StereoBench) -> ExitCode {
    use noctiluca_engine::glam::Vec3;
    use noctiluca_engine::scene::Tank;
    use noctiluca_stereo::capture::{CapturePublisher, Script, Synthetic};
    use noctiluca_stereo::{Stereo, StereoConfig};
    let tank = Tank::new(Vec3::ZERO, Vec3::new(1.2, 0.8, 0.4));
    let service = format!("noctiluca/bench/{}", std::process::id());
    let mut config = StereoConfig {
        service: service.clone(),
        ..StereoConfig::default()
    };
    config.limits.max_points = a.points.iter().copied().max().unwrap_or(1);
    let mut stereo = match Stereo::new(config, tank) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let mut publisher = match CapturePublisher::new(&service, 0, 30.0) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    println!(
        "stereo benchmark: {} frames each, one process publishing and ingesting in turn",
        a.frames
    );
    println!(
        "{:>9} {:>12} {:>14} {:>14} {:>12}",
        "points", "publish ms", "latency p50", "latency p95", "ingest ms"
    );
    let mut rows = Vec::new();
    let mut buf = Vec::new();
    for &n in &a.points {
        let mut src = Synthetic::new(Script::Stir, n, 1);
        let (mut publish, mut latency, mut ingest) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..a.frames + 5 {
            src.frame(k as f32 / 30.0, &mut buf);
            let t0 = Instant::now();
            if let Err(e) = publisher.publish(&buf, 0, false) {
                eprintln!("error: {e}");
                return ExitCode::from(1);
            }
            let t_pub = t0.elapsed().as_secs_f64() * 1e3;
            let mut spins = 0u64;
            while !stereo.receive() {
                spins += 1;
                if spins > 10_000_000 {
                    eprintln!("error: the frame never arrived");
                    return ExitCode::from(1);
                }
                std::hint::spin_loop();
            }
            if k >= 5 {
                publish.push(t_pub);
                latency.push(stereo.latency_ms);
                ingest.push(stereo.ingest_ms);
            }
        }
        latency.sort_by(f64::total_cmp);
        let p = |q: f64| latency[((latency.len() - 1) as f64 * q).round() as usize];
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "{:>9} {:>12.3} {:>11.3} ms {:>11.3} ms {:>12.3}",
            n,
            mean(&publish),
            p(0.5),
            p(0.95),
            mean(&ingest)
        );
        rows.push(json!({
            "points": n,
            "publish_ms_mean": mean(&publish),
            "latency_ms_p50": p(0.5),
            "latency_ms_p95": p(0.95),
            "ingest_ms_mean": mean(&ingest),
            "regions": stereo.grid().regions().len(),
            "frames": a.frames,
        }));
    }
    if let Some(path) = &a.json {
        return write_json(path, &json!({"benchmark": "stereo", "rows": rows}));
    }
    ExitCode::SUCCESS
}
