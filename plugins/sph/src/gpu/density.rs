//! Density, the equation of state and (DFSPH) α (`shaders/sph/density.wgsl`; cpu.rs
//! density_pass).

use super::buffers::Buffers;
use super::pass::{Bind, PassSetup};
use super::shader::{self, NEIGHBOURS};
use noctiluca_engine::wgpu;

const SOURCE: &str = include_str!("../../../../shaders/sph/density.wgsl");

pub fn source() -> String {
    shader::compose(&[NEIGHBOURS, SOURCE])
}

pub struct DensityPass {
    /// A substep's density (also the report's compression and ρ_max for `plan`).
    pub density: wgpu::ComputePipeline,
    /// The density for the derived fields after the frame, whatever dt was.
    pub density_for_derived: wgpu::ComputePipeline,
    /// Group 1 by the current buffer set.
    pub groups: [wgpu::BindGroup; 2],
}

impl DensityPass {
    pub fn new(
        device: &wgpu::Device,
        shared: &wgpu::BindGroupLayout,
        b: &Buffers,
        solver: f64,
    ) -> Self {
        use Bind::{Read, Write};
        let (setup, groups) = PassSetup::with_neighbours(
            device,
            shared,
            b,
            "sph density",
            "sph/density.wgsl",
            &source(),
            |s| vec![Read(&b.pos[s]), Write(&b.scal), Write(&b.aux)],
        );
        let setup = setup.constant("SOLVER", solver);
        DensityPass {
            density: setup.pipeline("density"),
            density_for_derived: setup.pipeline("density_for_derived"),
            groups,
        }
    }
}
