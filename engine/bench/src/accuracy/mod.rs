//! `noctiluca bench accuracy`: what accuracy costs in time.
//!
//! Runs the validation cases of `noctiluca_sph::validation` (hydrostatic column, dam break
//! against experiments, viscous decay, drift; their set-ups, error measures and sources are
//! documented there) for every solver, particle spacing and time-step factor asked for, and
//! writes `accuracy.md` (a table), `accuracy.svg` (error against cost, one panel per case)
//! and `accuracy.json` (every figure) into the output folder.
//!
//! Cost is wall-clock seconds per simulated second and particle-steps per second, of
//! the solver's `advance` only (readbacks for the measurements excluded).
//!
//! - `cases`   one run of one case on a backend, and its figures
//! - `report`  the Markdown table and the SVG plot

mod cases;
mod report;

use crate::args::{BackendArg, SolverArg, gpu_if};
use cases::{CASES, run_case};
use clap::Args;
use report::{markdown, plot};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Args)]
pub(crate) struct AccuracyBench {
    #[arg(long, value_delimiter = ',', value_enum, default_values_t = [SolverArg::Mueller2003, SolverArg::Wcsph, SolverArg::Dfsph, SolverArg::Pbf])]
    solver: Vec<SolverArg>,
    /// Resolution levels: 1 is coarse (about 10 particles across the case's length), each
    /// level one and a half times finer.
    #[arg(long, value_delimiter = ',', default_values_t = [1, 2, 3])]
    levels: Vec<u32>,
    /// Multipliers of the solver's default CFL number (0.4) and dt cap (1/240 s).
    #[arg(long, value_delimiter = ',', default_values_t = [0.5, 1.0, 2.0])]
    dt_factor: Vec<f32>,
    #[arg(long, value_enum, default_value_t = BackendArg::Cpu)]
    backend: BackendArg,
    /// Folder for accuracy.md, accuracy.svg and accuracy.json.
    #[arg(long, default_value = "docs/accuracy")]
    out: PathBuf,
}

pub(crate) fn run(a: AccuracyBench) -> ExitCode {
    let gpu = match gpu_if(a.backend == BackendArg::Gpu) {
        Ok(g) => g,
        Err(code) => return code,
    };
    let backend_name = match a.backend {
        BackendArg::Cpu => format!("cpu ({} threads)", rayon::current_num_threads()),
        BackendArg::Gpu => format!(
            "gpu ({})",
            gpu.as_ref()
                .map(|c| c.info.name.clone())
                .unwrap_or_default()
        ),
    };
    println!(
        "accuracy benchmark on {backend_name}: {} cases × {} solvers × {} levels × {} dt factors",
        CASES.len(),
        a.solver.len(),
        a.levels.len(),
        a.dt_factor.len()
    );
    println!(
        "{:>14} {:>12} {:>5} {:>6} {:>9} {:>12} {:>14} {:>14}",
        "case", "solver", "level", "dt×", "particles", "error", "s per sim s", "p-steps/s"
    );
    let mut runs = Vec::new();
    for case in CASES {
        for s in &a.solver {
            let solver = s.kind();
            for &level in &a.levels {
                for &f in &a.dt_factor {
                    match run_case(case, solver, level, f, a.backend.kind(), gpu.as_ref()) {
                        Ok(r) => {
                            println!(
                                "{:>14} {:>12} {:>5} {:>6.2} {:>9} {:>12} {:>14.3} {:>14.3e}",
                                r.case,
                                r.solver.as_str(),
                                r.level,
                                r.dt_factor,
                                r.particles,
                                r.error
                                    .map(|e| format!("{e:.3e}"))
                                    .unwrap_or_else(|| "unstable".into()),
                                r.wall_per_sim_s,
                                r.particle_steps_per_s
                            );
                            runs.push(r);
                        }
                        Err(e) => {
                            eprintln!("error: {case} {}: {e}", solver.as_str());
                            return ExitCode::from(1);
                        }
                    }
                }
            }
        }
    }
    if let Err(e) = std::fs::create_dir_all(&a.out) {
        eprintln!("error: cannot create {}: {e}", a.out.display());
        return ExitCode::from(1);
    }
    let md = a.out.join("accuracy.md");
    let svg = a.out.join("accuracy.svg");
    let js = a.out.join("accuracy.json");
    let rows: Vec<serde_json::Value> = runs
        .iter()
        .map(|r| {
            json!({
                "case": r.case, "solver": r.solver.as_str(), "level": r.level, "spacing_m": r.spacing,
                "dt_factor": r.dt_factor, "cfl": 0.4 * r.dt_factor, "dt_max_s": r.dt_factor / 240.0, "particles": r.particles, "error": r.error,
                "wall_s_per_simulated_s": r.wall_per_sim_s, "particle_steps_per_s": r.particle_steps_per_s,
                "substeps_per_simulated_s": r.substeps_per_sim_s, "details": r.extra,
            })
        })
        .collect();
    let doc = json!({ "benchmark": "accuracy", "backend": backend_name, "runs": rows });
    let written = std::fs::write(&js, serde_json::to_string_pretty(&doc).unwrap_or_default())
        .and_then(|_| std::fs::write(&md, markdown(&runs, &backend_name)))
        .map_err(|e| e.to_string())
        .and_then(|_| plot(&runs, &svg, &backend_name));
    match written {
        Ok(()) => {
            println!(
                "report: {}, {}, {}",
                md.display(),
                svg.display(),
                js.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!(
                "error: cannot write the report into {}: {e}",
                a.out.display()
            );
            ExitCode::from(1)
        }
    }
}
