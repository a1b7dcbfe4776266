//! `noctiluca bench ...`: benchmarks (tables on stdout, `--json FILE` for tools).

use clap::{Args, Subcommand};
use std::process::ExitCode;

#[derive(Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub which: Which,
}

#[derive(Subcommand)]
pub enum Which {}

pub fn run(args: BenchArgs) -> ExitCode {
    match args.which {}
}
