//! The argument types the benchmarks share, and the GPU context they open.

use clap::ValueEnum;
use noctiluca_engine::gpu::GpuContext;
use noctiluca_sph::{Backend, SolverKind};
use std::process::ExitCode;

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum BackendArg {
    Cpu,
    Gpu,
}

impl BackendArg {
    pub fn name(self) -> &'static str {
        self.kind().as_str()
    }

    /// The water's backend of this name.
    pub fn kind(self) -> Backend {
        match self {
            BackendArg::Cpu => Backend::Cpu,
            BackendArg::Gpu => Backend::Gpu,
        }
    }
}

#[derive(Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SolverArg {
    Mueller2003,
    Wcsph,
    Dfsph,
    Pbf,
}

impl SolverArg {
    pub fn kind(self) -> SolverKind {
        match self {
            SolverArg::Mueller2003 => SolverKind::Mueller2003,
            SolverArg::Wcsph => SolverKind::Wcsph,
            SolverArg::Dfsph => SolverKind::Dfsph,
            SolverArg::Pbf => SolverKind::Pbf,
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
