//! `noctiluca bench realtime`: wall seconds per simulated second on the reference dam break,
//! each simulator with its own adaptive step, beside SPlisHSPlasH run in the same command.
//!
//! A substep is not a unit anyone watches: a solver with cheap substeps that needs many of
//! them, or many iterations each, is slower where it matters. This benchmark runs the first
//! `--sim-time` simulated seconds as the installation does (frames of 1/60 s, each split into
//! the solver's adaptive substeps) and reports wall seconds per simulated second — below 1 is
//! real time — with the substeps and DFSPH iterations that explain it.
//!
//! This machine's speed wanders by up to a half within minutes, more than the differences
//! the table is read for, so `--rounds R` runs every case R times, the cases in turn in
//! each round (ours and the peers alike, so that a slow minute slows all of them), and
//! reports each case's median with the range of its rounds.

use crate::args::{BackendArg, SolverArg, gpu_if};
use crate::report::write_json;
use clap::Args;
use noctiluca_sph::setup::Scenario;
use noctiluca_sph::{Backend, SolverKind};
use serde_json::{Value, json};
use std::path::PathBuf;
use std::process::{Command, ExitCode};
use std::time::Instant;

const FRAME: f32 = 1.0 / 60.0;

#[derive(Args)]
pub(crate) struct RealtimeBench {
    /// Lattice parameter n of the reference dam break (17 → 10,404 particles).
    #[arg(long, default_value_t = 17)]
    n: u32,
    #[arg(long, value_delimiter = ',', value_enum, default_values_t = [BackendArg::Cpu])]
    backend: Vec<BackendArg>,
    #[arg(long, value_delimiter = ',', value_enum, default_values_t = [SolverArg::Wcsph, SolverArg::Dfsph, SolverArg::Pbf])]
    solver: Vec<SolverArg>,
    /// Simulated seconds from the release of the column.
    #[arg(long, default_value_t = 1.0)]
    sim_time: f32,
    /// DFSPH mean density error per solve, one case each (0.001 = 0.1 %).
    #[arg(long, value_delimiter = ',', default_values_t = [0.001])]
    tolerance: Vec<f32>,
    /// DFSPH warm start on, off, or both (one case each).
    #[arg(long, value_delimiter = ',', default_values_t = [true])]
    warm_start: Vec<bool>,
    /// PBF constraint iterations per substep, one case each.
    #[arg(long, value_delimiter = ',', default_values_t = [4])]
    pbf_iterations: Vec<u32>,
    /// PBF's approach condition (`pbf_approach`, spacings per substep; 0: off), one case
    /// each (default: the solver's).
    #[arg(long, value_delimiter = ',')]
    pbf_approach: Vec<f32>,
    /// PBF's relaxation ε (`pbf_relaxation`), one case each (default: the solver's).
    #[arg(long, value_delimiter = ',')]
    pbf_relaxation: Vec<f32>,
    /// PBF's guard (`pbf_guard`, a mean compression: twice the iterations after a substep
    /// that leaves more; 0: off), one case each (default: the solver's).
    #[arg(long, value_delimiter = ',')]
    pbf_guard: Vec<f32>,
    /// DFSPH on the GPU: the iterations each solve records, as a multiple of the estimate
    /// from the last frames (1: the estimate alone; large: all `max_iterations`), one case
    /// each (default: the solver's, 2). Those a converged solve leaves over launch nothing
    /// but cost their dispatches; this weighs that against the solves it lets converge.
    #[arg(long, value_delimiter = ',', value_parser = clap::value_parser!(u32).range(1..))]
    gpu_iteration_reserve: Vec<u32>,
    /// Also run SPlisHSPlasH's DFSPH (bench/peers/splishsplash_bench.py, PyPI
    /// pysplishsplash) with its own adaptive step, and salva3d's DFSPH (bench/peers/salva,
    /// when built there) stepped by the same CFL rule, at each tolerance; `--peers
    /// splishsplash` (or `salva3d`) runs that one alone.
    #[arg(long, value_enum, value_delimiter = ',', num_args = 0.., default_missing_value = "splishsplash,salva3d")]
    peers: Vec<Peer>,
    /// CPU threads of the peer (OMP_NUM_THREADS; default: this process's rayon threads).
    #[arg(long)]
    peer_threads: Option<usize>,
    /// Run every case this many times, the cases in turn in each round, and report each
    /// one's median wall time (with the range of its rounds): this machine's speed wanders
    /// more than one run can tell apart.
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u32).range(1..=20))]
    rounds: u32,
    /// Write the figures as JSON.
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

/// One simulator's run over the simulated time.
struct Row {
    simulator: String,
    backend: String,
    solver: String,
    /// PBF settings given beside the iterations (`--pbf-approach`, `--pbf-relaxation`).
    settings: String,
    tolerance: Option<f32>,
    warm_start: Option<bool>,
    /// GPU DFSPH: the iteration reserve given (`--gpu-iteration-reserve`).
    reserve: Option<u32>,
    particles: usize,
    /// The wall seconds of each round (their median: [`Row::wall_s`]).
    rounds: Vec<f64>,
    sim_s: f64,
    substeps: u64,
    /// DFSPH: mean iterations per substep (both solves; the peer: pressure + divergence).
    iterations: Option<f64>,
    /// DFSPH: the largest density-solve iteration count of one substep.
    max_iterations: Option<u32>,
    /// The fastest particle at the end of the run (m/s), as the peer reports it.
    v_max: f64,
    /// Ours: the mean compression ⟨max(ρ − ρ0, 0)⟩/ρ0 of each frame's worst substep
    /// (`StepReport::max_density_error`), averaged over the frames and at its largest.
    density_error: Option<(f64, f64)>,
    /// GPU backend: the GPU's own seconds for the frames' water, from each frame's report
    /// (None where the adapter has no timestamps, and for the CPU and the peers).
    gpu_s: Option<f64>,
    finite: bool,
}

impl Row {
    fn wall_per_sim(&self) -> f64 {
        self.wall_s() / self.sim_s.max(1e-12)
    }

    fn gpu_per_sim(&self) -> Option<f64> {
        self.gpu_s.map(|g| g / self.sim_s.max(1e-12))
    }

    /// The fastest and the slowest round, per simulated second.
    fn wall_range(&self) -> (f64, f64) {
        let sim = self.sim_s.max(1e-12);
        let (lo, hi) = span(&self.rounds);
        (lo / sim, hi / sim)
    }

    /// The median wall seconds of the rounds.
    fn wall_s(&self) -> f64 {
        let mut w = self.rounds.clone();
        w.sort_by(f64::total_cmp);
        let k = w.len();
        if k % 2 == 1 {
            w[k / 2]
        } else {
            0.5 * (w[k / 2 - 1] + w[k / 2])
        }
    }

    fn particle_steps_per_s(&self) -> f64 {
        self.particles as f64 * self.substeps as f64 / self.wall_s().max(1e-12)
    }

    fn json(&self) -> Value {
        json!({
            "simulator": self.simulator,
            "backend": self.backend,
            "solver": self.solver,
            "settings": self.settings,
            "density_tolerance": self.tolerance,
            "warm_start": self.warm_start,
            "gpu_iteration_reserve": self.reserve,
            "particles": self.particles,
            "wall_s": self.wall_s(),
            "wall_s_rounds": self.rounds,
            "sim_s": self.sim_s,
            "wall_s_per_sim_s": self.wall_per_sim(),
            "gpu_s_per_sim_s": self.gpu_per_sim(),
            "substeps": self.substeps,
            "mean_dt_s": self.sim_s / self.substeps.max(1) as f64,
            "iterations_per_substep": self.iterations,
            "max_density_iterations": self.max_iterations,
            "max_speed_m_per_s": self.v_max,
            "density_error_mean": self.density_error.map(|d| d.0),
            "density_error_max": self.density_error.map(|d| d.1),
            "particle_steps_per_s": self.particle_steps_per_s(),
            "finite": self.finite,
        })
    }
}

pub(crate) fn run(a: RealtimeBench) -> ExitCode {
    let gpu = match gpu_if(a.backend.contains(&BackendArg::Gpu)) {
        Ok(g) => g,
        Err(code) => return code,
    };
    if !(a.sim_time > 0.0 && a.sim_time.is_finite()) {
        eprintln!("error: --sim-time must be a positive number of seconds");
        return ExitCode::from(2);
    }
    let threads = rayon::current_num_threads();
    println!(
        "Real-time benchmark: reference dam break (docs/validation.md, n = {}), the first {} s, frames of 1/60 s in each solver's adaptive substeps; CPU {threads} threads{}",
        a.n,
        a.sim_time,
        gpu.as_ref()
            .map(|g| format!(
                ", GPU {} ({:?}; waited for each frame)",
                g.info.name, g.info.device_type
            ))
            .unwrap_or_default()
    );
    let mut cases = Vec::new();
    for &solver in &a.solver {
        let (dfsph, pbf) = (
            solver.kind() == SolverKind::Dfsph,
            solver.kind() == SolverKind::Pbf,
        );
        let mut variants = vec![Variant::default()];
        vary(&mut variants, dfsph, &a.tolerance, |v, &t| {
            v.tolerance = Some(t)
        });
        vary(&mut variants, dfsph, &a.warm_start, |v, &w| {
            v.warm_start = Some(w)
        });
        vary(&mut variants, pbf, &a.pbf_iterations, |v, &i| {
            v.iterations = Some(i)
        });
        vary(&mut variants, pbf, &a.pbf_approach, |v, &k| {
            v.approach = Some(k)
        });
        vary(&mut variants, pbf, &a.pbf_relaxation, |v, &e| {
            v.relaxation = Some(e)
        });
        vary(&mut variants, pbf, &a.pbf_guard, |v, &g| v.guard = Some(g));
        vary(&mut variants, dfsph, &a.gpu_iteration_reserve, |v, &r| {
            v.reserve = Some(r)
        });
        for variant in variants {
            for &backend in &a.backend {
                // The reserve is the GPU's: the CPU runs its case once.
                let cpu = backend.kind() == Backend::Cpu;
                if cpu && variant.reserve != a.gpu_iteration_reserve.first().copied() {
                    continue;
                }
                let variant = Variant {
                    reserve: variant.reserve.filter(|_| !cpu),
                    ..variant
                };
                cases.push(Case::Ours {
                    solver: solver.kind(),
                    backend: backend.kind(),
                    variant,
                });
            }
        }
    }
    let peer_threads = a.peer_threads.unwrap_or(threads);
    // In this order whatever the command's, each once.
    for peer in [Peer::Splishsplash, Peer::Salva3d] {
        if !a.peers.contains(&peer) {
            continue;
        }
        let (name, run): (&str, PeerRun) = match peer {
            Peer::Splishsplash => ("SPlisHSPlasH", splishsplash),
            Peer::Salva3d => ("salva3d", salva),
        };
        for &tolerance in &a.tolerance {
            cases.push(Case::Peer {
                name,
                run,
                tolerance,
                threads: peer_threads,
            });
        }
    }
    // Round after round, every case in turn; a peer that cannot run is dropped after its
    // warning.
    let mut rows: Vec<Option<Row>> = cases.iter().map(|_| None).collect();
    let mut dropped = vec![false; cases.len()];
    for round in 1..=a.rounds {
        for (k, case) in cases.iter().enumerate() {
            if dropped[k] {
                continue;
            }
            let row = match case.run(a.n, a.sim_time, gpu.as_ref()) {
                Ok(row) => row,
                Err(e) => match case {
                    Case::Ours { .. } => {
                        eprintln!("error: {e}");
                        return ExitCode::from(1);
                    }
                    Case::Peer { name, .. } => {
                        eprintln!("warning: {name} not run: {e}");
                        dropped[k] = true;
                        continue;
                    }
                },
            };
            let of = if a.rounds > 1 {
                format!(" (round {round} of {})", a.rounds)
            } else {
                String::new()
            };
            eprintln!(
                "  {}: {:.2} wall s per simulated s{of}",
                case.describe(),
                row.wall_per_sim()
            );
            match &mut rows[k] {
                Some(first) => first.rounds.extend(row.rounds),
                slot => *slot = Some(row),
            }
        }
    }
    let rows: Vec<Row> = rows.into_iter().flatten().collect();
    print_table(&rows);
    if let Some(path) = &a.json {
        let out = json!({
            "benchmark": "realtime",
            "scene": "reference dam break, docs/validation.md",
            "lattice_n": a.n,
            "sim_time_s": a.sim_time,
            "rounds": a.rounds,
            "cpu_threads": threads,
            "gpu_adapter": gpu.as_ref().map(|g| g.info.name.clone()),
            "rows": rows.iter().map(Row::json).collect::<Vec<_>>(),
        });
        return write_json(path, &out);
    }
    ExitCode::SUCCESS
}

/// One case of a solver: the settings given on the command line (`None`: the solver's).
#[derive(Clone, Copy, Default)]
struct Variant {
    tolerance: Option<f32>,
    warm_start: Option<bool>,
    iterations: Option<u32>,
    approach: Option<f32>,
    relaxation: Option<f32>,
    guard: Option<f32>,
    /// GPU DFSPH's iteration reserve (a setting of the GPU solver, not of `SphParams`).
    reserve: Option<u32>,
}

impl Variant {
    fn apply(&self, p: &mut noctiluca_sph::SphParams) {
        p.density_tolerance = self.tolerance.unwrap_or(p.density_tolerance);
        p.warm_start = self.warm_start.unwrap_or(p.warm_start);
        p.pbf_iterations = self.iterations.unwrap_or(p.pbf_iterations);
        p.pbf_approach = self.approach.unwrap_or(p.pbf_approach);
        p.pbf_relaxation = self.relaxation.unwrap_or(p.pbf_relaxation);
        p.pbf_guard = self.guard.unwrap_or(p.pbf_guard);
    }

    /// The PBF settings given beside the iterations, for the solver column (and the
    /// iterations, where another setting is given, to tell the ratios apart).
    fn pbf_label(&self) -> String {
        let mut s = String::new();
        if let (Some(i), true) = (
            self.iterations,
            self.approach.is_some() || self.relaxation.is_some() || self.guard.is_some(),
        ) {
            s += &format!(" {i} it");
        }
        if let Some(k) = self.approach {
            s += &format!(", approach {k}");
        }
        if let Some(e) = self.relaxation {
            s += &format!(", ε {e}");
        }
        if let Some(g) = self.guard {
            s += &format!(", guard {g}");
        }
        s
    }
}

/// The peers `--peers` runs.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
enum Peer {
    /// SPlisHSPlasH's DFSPH (PyPI pysplishsplash).
    Splishsplash,
    /// salva3d's DFSPH (bench/peers/salva).
    Salva3d,
}

/// One row of the table: one of our cases, or a peer at a tolerance.
enum Case {
    Ours {
        solver: SolverKind,
        backend: Backend,
        variant: Variant,
    },
    Peer {
        name: &'static str,
        run: PeerRun,
        tolerance: f32,
        threads: usize,
    },
}

impl Case {
    /// One run of the first `sim_time` simulated seconds of the dam break at lattice `n`.
    fn run(
        &self,
        n: u32,
        sim_time: f32,
        gpu: Option<&noctiluca_engine::gpu::GpuContext>,
    ) -> Result<Row, String> {
        match *self {
            Case::Ours {
                solver,
                backend,
                variant,
            } => {
                let mut sc = Scenario::dam_break(n, solver);
                variant.apply(&mut sc.params);
                let mut row = run_case(&sc, backend, gpu, sim_time, variant.reserve)?;
                row.tolerance = variant.tolerance;
                row.warm_start = variant.warm_start;
                row.reserve = variant.reserve;
                row.settings = variant.pbf_label();
                if let Some(r) = variant.reserve {
                    row.settings += &format!(" reserve ×{r}");
                }
                Ok(row)
            }
            Case::Peer {
                run,
                tolerance,
                threads,
                ..
            } => run(n, sim_time, tolerance, threads),
        }
    }

    /// What the progress lines call it.
    fn describe(&self) -> String {
        match self {
            Case::Ours {
                solver,
                backend,
                variant,
            } => format!(
                "{} {}{}{}",
                backend.as_str(),
                solver.as_str(),
                variant.pbf_label(),
                describe(variant.tolerance, variant.warm_start)
            ),
            Case::Peer {
                name, tolerance, ..
            } => format!("{name} dfsph{}", describe(Some(*tolerance), None)),
        }
    }
}

/// Every variant once for each of `values`, set by `set`, when `applies` (else unchanged).
fn vary<T>(
    variants: &mut Vec<Variant>,
    applies: bool,
    values: &[T],
    set: impl Fn(&mut Variant, &T),
) {
    if !applies || values.is_empty() {
        return;
    }
    *variants = variants
        .iter()
        .flat_map(|v| {
            values.iter().map(|x| {
                let mut v = *v;
                set(&mut v, x);
                v
            })
        })
        .collect();
}

fn describe(tolerance: Option<f32>, warm_start: Option<bool>) -> String {
    let mut s = String::new();
    if let Some(t) = tolerance {
        s += &format!(" tol {}%", t * 100.0);
    }
    match warm_start {
        Some(true) => s += " warm",
        Some(false) => s += " cold",
        None => {}
    }
    s
}

/// Frames of 1/60 s until `sim_time`; the GPU is waited for after each, so that every
/// frame's report is counted and the wall time covers the work. `reserve`: GPU DFSPH's
/// iteration reserve, where given.
fn run_case(
    sc: &Scenario,
    backend: Backend,
    gpu: Option<&noctiluca_engine::gpu::GpuContext>,
    sim_time: f32,
    reserve: Option<u32>,
) -> Result<Row, String> {
    let mut s = sc.backend(backend, gpu)?;
    if let (Some(r), Some(g)) = (reserve, s.as_gpu_mut()) {
        g.set_iteration_reserve(r);
    }
    s.sync();
    let frames = (sim_time / FRAME).round().max(1.0) as u32;
    let (mut substeps, mut iterations, mut max_it, mut sim) = (0u64, 0u64, 0u32, 0.0f64);
    let (mut err_sum, mut err_max) = (0.0f64, 0.0f64);
    let mut gpu_s = Some(0.0f64);
    let t0 = Instant::now();
    for _ in 0..frames {
        s.advance(FRAME);
        let rep = s.sync();
        gpu_s = gpu_s.zip(rep.gpu_seconds).map(|(a, g)| a + g as f64);
        substeps += rep.substeps as u64;
        iterations += rep.iterations as u64;
        max_it = max_it.max(rep.max_iterations_in_substep);
        sim += rep.simulated_time as f64;
        err_sum += rep.max_density_error as f64;
        err_max = err_max.max(rep.max_density_error as f64);
    }
    let wall_s = t0.elapsed().as_secs_f64();
    let end = s.snapshot().velocities;
    let finite = end.iter().all(|v| v.is_finite());
    let v_max = end
        .iter()
        .map(|v| v.truncate().length() as f64)
        .fold(0.0, f64::max);
    let iterative = matches!(sc.params.solver, SolverKind::Dfsph | SolverKind::Pbf);
    Ok(Row {
        simulator: "noctiluca".into(),
        backend: backend.as_str().into(),
        solver: sc.params.solver.as_str().into(),
        settings: String::new(),
        tolerance: None,
        warm_start: None,
        reserve: None,
        particles: sc.positions.len(),
        rounds: vec![wall_s],
        sim_s: sim,
        substeps,
        iterations: iterative.then(|| iterations as f64 / substeps.max(1) as f64),
        max_iterations: iterative.then_some(max_it),
        v_max,
        density_error: Some((err_sum / frames as f64, err_max)),
        gpu_s,
        finite,
    })
}

/// A peer's DFSPH over the first simulated seconds: (lattice n, simulated s, tolerance,
/// threads) → its row.
type PeerRun = fn(u32, f32, f32, usize) -> Result<Row, String>;

/// SPlisHSPlasH's DFSPH over the same simulated time, with its own adaptive step (CFL 0.5,
/// 0.1–5 ms), through the peer script.
fn splishsplash(n: u32, sim_time: f32, tolerance: f32, threads: usize) -> Result<Row, String> {
    let script = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../bench/peers/splishsplash_bench.py"
    );
    let python = std::env::var("PYO3_PYTHON").unwrap_or_else(|_| "python3".into());
    let mut cmd = Command::new(&python);
    cmd.arg(script)
        .args(["--n", &n.to_string(), "--solver", "dfsph"])
        .args(["--threads", &threads.to_string()])
        .args(["--sim-time", &sim_time.to_string()])
        .args(["--max-error", &(tolerance * 100.0).to_string()])
        .args(["--max-error-v", &(tolerance * 100.0).to_string()]);
    let v = peer_result(cmd, script)?;
    let num = |k: &str| v.get(k).and_then(Value::as_f64);
    let iterations = match (
        num("mean_pressure_iterations"),
        num("mean_divergence_iterations"),
    ) {
        (Some(p), Some(d)) => Some(p + d),
        _ => None,
    };
    Ok(Row {
        warm_start: Some(true),
        iterations,
        ..peer_row(&v, "SPlisHSPlasH", threads, tolerance)
    })
}

/// A peer's row from its JSON result: what both peers report alike.
fn peer_row(v: &Value, name: &str, threads: usize, tolerance: f32) -> Row {
    let num = |k: &str| v.get(k).and_then(Value::as_f64);
    Row {
        simulator: format!(
            "{name} {}",
            v.get("version").and_then(Value::as_str).unwrap_or("?")
        ),
        backend: format!("cpu ×{threads}"),
        solver: "dfsph".into(),
        settings: String::new(),
        tolerance: Some(tolerance),
        warm_start: None,
        reserve: None,
        particles: num("particles").unwrap_or(0.0) as usize,
        rounds: vec![num("wall_s").unwrap_or(f64::NAN)],
        sim_s: num("sim_time_s").unwrap_or(f64::NAN),
        substeps: num("substeps").unwrap_or(0.0) as u64,
        iterations: None,
        max_iterations: None,
        v_max: num("max_speed").unwrap_or(f64::NAN),
        density_error: None,
        gpu_s: None,
        finite: v.get("finite").and_then(Value::as_bool).unwrap_or(false),
    }
}

/// The JSON line a peer prints last on stdout.
fn peer_result(mut cmd: Command, what: &str) -> Result<Value, String> {
    let out = cmd
        .output()
        .map_err(|e| format!("cannot run {what}: {e}"))?;
    let stdout = String::from_utf8_lossy(&out.stdout);
    let line = stdout
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .ok_or_else(|| {
            let err = String::from_utf8_lossy(&out.stderr);
            let tail: String = err.lines().rev().take(3).collect::<Vec<_>>().join(" | ");
            format!("{what} printed no result ({tail})")
        })?;
    serde_json::from_str(line).map_err(|e| format!("{what}: unreadable result: {e}"))
}

/// salva3d's DFSPH over the same simulated time (bench/peers/salva, built there). Its own
/// adaptive step is disabled in the crate, so the peer steps it by SPlisHSPlasH's CFL rule
/// (0.5 · 0.4 · 2r / v_max, 0.1–5 ms); its divergence tolerance is 10 % as in the
/// fixed-step comparison (bench/peers/README.md).
fn salva(n: u32, sim_time: f32, tolerance: f32, threads: usize) -> Result<Row, String> {
    let bin = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../bench/peers/salva/target/release/salva-peer-bench"
    );
    if !std::path::Path::new(bin).exists() {
        return Err("not built: cd bench/peers/salva && cargo build --release".into());
    }
    let mut cmd = Command::new(bin);
    cmd.args(["--n", &n.to_string(), "--solver", "dfsph"])
        .args(["--threads", &threads.to_string()])
        .args(["--sim-time", &sim_time.to_string()])
        .args(["--max-density-error", &tolerance.to_string()]);
    let v = peer_result(cmd, bin)?;
    Ok(peer_row(&v, "salva3d", threads, tolerance))
}

/// The smallest and the largest of `xs`.
fn span(xs: &[f64]) -> (f64, f64) {
    let lo = xs.iter().copied().fold(f64::INFINITY, f64::min);
    let hi = xs.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    (lo, hi)
}

fn print_table(rows: &[Row]) {
    let label = |r: &Row| format!("{}{}", r.solver, r.settings);
    // With rounds, wall/sim is the median and the range follows it.
    let rounds = rows.iter().any(|r| r.rounds.len() > 1);
    let range = |r: &Row| {
        if !rounds {
            return String::new();
        }
        let (lo, hi) = r.wall_range();
        format!(" {:>11}", format!("{lo:.2}–{hi:.2}"))
    };
    let w = rows
        .iter()
        .map(|r| label(r).chars().count())
        .fold(7, usize::max);
    println!(
        "{:<20} {:<8} {:<w$} {:>6} {:>5} {:>9} {:>8} {:>10} {:>9} {:>8} {:>9} {:>13} {:>12} {:>8}{} {:>8}",
        "simulator",
        "backend",
        "solver",
        "tol %",
        "warm",
        "particles",
        "substeps",
        "mean dt ms",
        "it/step",
        "max it",
        "v_max end",
        "err % mean/max",
        "p-steps/s",
        "wall/sim",
        if rounds {
            format!(" {:>11}", "range")
        } else {
            String::new()
        },
        "gpu/sim"
    );
    for r in rows {
        let opt = |v: Option<String>| v.unwrap_or_else(|| "—".into());
        println!(
            "{:<20} {:<8} {:<w$} {:>6} {:>5} {:>9} {:>8} {:>10.3} {:>9} {:>8} {:>9.2} {:>13} {:>12.3e} {:>8.2}{} {:>8}",
            r.simulator,
            r.backend,
            label(r),
            opt(r.tolerance.map(|t| format!("{}", t * 100.0))),
            opt(r
                .warm_start
                .map(|w| if w { "on" } else { "off" }.to_string())),
            r.particles,
            r.substeps,
            1e3 * r.sim_s / r.substeps.max(1) as f64,
            opt(r.iterations.map(|i| format!("{i:.1}"))),
            opt(r.max_iterations.map(|i| i.to_string())),
            r.v_max,
            opt(r
                .density_error
                .map(|(m, x)| format!("{:.2}/{:.2}", 100.0 * m, 100.0 * x))),
            r.particle_steps_per_s(),
            r.wall_per_sim(),
            range(r),
            opt(r.gpu_per_sim().map(|g| format!("{g:.2}")))
        );
    }
    // Each of ours beside the peer at its tolerance (DFSPH), or the peer's first run.
    let peers: Vec<&Row> = rows
        .iter()
        .filter(|r| r.simulator.starts_with("SPlisHSPlasH"))
        .collect();
    for r in rows.iter().filter(|r| r.simulator == "noctiluca") {
        let peer = peers
            .iter()
            .find(|p| r.tolerance.is_some() && p.tolerance == r.tolerance)
            .or(peers.first());
        if let Some(peer) = peer {
            // Round by round as well: the two ran within minutes of each other.
            let per_round: Vec<f64> = r
                .rounds
                .iter()
                .zip(&peer.rounds)
                .map(|(w, p)| (w / r.sim_s) / (p / peer.sim_s))
                .collect();
            let spread = if per_round.len() > 1 {
                let (lo, hi) = span(&per_round);
                format!(" (medians; round by round {lo:.2}–{hi:.2}×)")
            } else {
                String::new()
            };
            println!(
                "{} {}{}: {:.2}× SPlisHSPlasH's DFSPH{} per simulated second{spread}",
                r.backend,
                label(r),
                describe(r.tolerance, r.warm_start),
                r.wall_per_sim() / peer.wall_per_sim(),
                describe(peer.tolerance, None)
            );
        }
    }
    if rows.iter().any(|r| !r.finite) {
        println!("warning: a run ended with non-finite velocities");
    }
}
