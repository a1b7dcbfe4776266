//! Noctiluca SPH water (effect `water`).
//!
//! Module map (numerical core first, ECS wiring last):
//! - [`kernels`]   smoothing kernels with their sources
//! - [`params`]    solver parameters, tank, solver kinds
//! - [`grid`]      uniform-grid neighbour search (counting sort + prefix sum)
//! - [`boundary`]  boundary particles (Akinci et al. 2012)
//! - [`timestep`]  adaptive time step (CFL, viscous, force conditions)
//! - [`setup`]     initial particle lattices (blocks, the reference dam break)
//! - [`cpu`]       the CPU reference backend (rayon)

pub mod boundary;
pub mod cpu;
pub mod grid;
pub mod kernels;
pub mod params;
pub mod setup;
pub mod timestep;
