//! Noctiluca SPH water (effect `water`).
//!
//! Module map (numerical core first, ECS wiring last):
//! - [`kernels`]   smoothing kernels with their sources
//! - [`params`]    solver parameters, tank, solver kinds
//! - [`grid`]      uniform-grid neighbour search (counting sort + prefix sum)
//! - [`boundary`]  boundary particles (Akinci et al. 2012)
//! - [`timestep`]  adaptive time step (CFL, viscous, force conditions)
//! - [`setup`]     initial particle lattices (blocks, the reference dam break)
//! - [`backend`]   the [`SphBackend`] trait both backends implement, and [`new_backend`]
//! - [`cpu`]       the CPU reference backend (rayon); `neighbours`: its neighbour rows for
//!   DFSPH and PBF, `pairs`: their per-pair loops eight (AVX) or four (SSE2) at a time
//! - [`gpu`]       the GPU backend (wgpu compute, one pass per `shaders/sph/*.wgsl`)
//! - [`validation`] cases with known answers and their error measures (accuracy report, tests)
//! - [`plugin`]    the `water` effect: scene section, [`Water`] resource, systems

pub mod backend;
pub mod boundary;
pub mod budget;
pub mod cpu;
pub mod gpu;
pub mod grid;
mod isa;
pub mod kernels;
mod neighbours;
mod pairs;
pub mod params;
pub mod plugin;
pub mod setup;
pub mod timestep;
pub mod validation;

pub use backend::{Backend, NewBody, ParticleData, Snapshot, SphBackend, new_backend};
pub use boundary::{BodyForce, BodyForces, BodyHandle, BodyMotion};
pub use cpu::{CpuSolver, DerivedFields, FlowStats, StepReport, VelocityInput};
pub use gpu::GpuSolver;
pub use params::{FrameSubsteps, SolverKind, SphParams};
pub use plugin::{FluidBlock, SphPlugin, Water, WaterBuilder, WaterConfig, WaterSet};

pub mod prelude {
    pub use crate::{Backend, SolverKind, SphBackend, SphPlugin, VelocityInput, Water, WaterSet};
}
