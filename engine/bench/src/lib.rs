//! `noctiluca bench ...`: benchmarks. Tables on stdout, the same figures as JSON with
//! `--json FILE` (field names say what and in which unit).
//!
//! The installation binary's `bench` subcommand is [`BenchArgs`], run by [`run`]. Modules:
//! - `cli`       the subcommands ([`BenchArgs`])
//! - `args`      the argument types the benchmarks share (backend, solver), the GPU context
//! - `report`    JSON output
//! - `sph`, `render`, `glow`, `stereo`, `props`: one benchmark each
//! - `accuracy`  what accuracy costs in time: the validation cases of
//!   `noctiluca_sph::validation` swept over solvers, resolutions and time steps

mod accuracy;
mod args;
mod cli;
mod glow;
mod props;
mod realtime;
mod render;
mod report;
mod sph;
mod stereo;

use cli::Which;
use std::process::ExitCode;

pub use cli::BenchArgs;

/// Runs the benchmark `args` asks for; the exit code of `noctiluca bench`.
pub fn run(args: BenchArgs) -> ExitCode {
    match args.which {
        Which::Sph(a) => sph::run(a),
        Which::Realtime(a) => realtime::run(a),
        Which::Render(a) => render::run(a),
        Which::Glow(a) => glow::run(a),
        Which::Props(a) => props::run(a),
        Which::Accuracy(a) => accuracy::run(a),
        Which::Stereo(a) => stereo::run(a),
    }
}
