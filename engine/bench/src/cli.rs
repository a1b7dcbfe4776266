//! The `noctiluca bench` command line: one subcommand per benchmark.

use crate::accuracy::AccuracyBench;
use crate::glow::GlowBench;
use crate::props::PropsBench;
use crate::realtime::RealtimeBench;
use crate::render::RenderBench;
use crate::sph::SphBench;
use crate::stereo::StereoBench;
use clap::{Args, Subcommand};

// `noctiluca bench ...`: the benchmark to run and its options. (No doc comment: clap would
// take it for the subcommand's help, which the installation's `Bench` variant gives.)
#[derive(Args)]
pub struct BenchArgs {
    #[command(subcommand)]
    pub(crate) which: Which,
}

#[derive(Subcommand)]
pub(crate) enum Which {
    /// SPH throughput: particle-steps per second and time per substep on the reference
    /// dam break (docs/validation.md) for several particle counts, per backend and solver.
    Sph(SphBench),
    /// Wall seconds per simulated second on the reference dam break, each solver with its
    /// own adaptive step (frames of 1/60 s), beside SPlisHSPlasH's DFSPH with `--peers`.
    Realtime(RealtimeBench),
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
    Accuracy(AccuracyBench),
}
