//! Density, the equation of state and (DFSPH) α (`shaders/sph/density.wgsl`; cpu.rs
//! density_pass).

use super::buffers::Buffers;
use super::shader::{self, NEIGHBOURS};
use super::{neighbour_group, neighbour_layout};
use noctiluca_engine::gpu::compute_storage;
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
        let label = "sph density";
        let layout = neighbour_layout(
            device,
            label,
            &[
                compute_storage(4, true),  // pos
                compute_storage(5, false), // scal
                compute_storage(6, false), // aux
            ],
        );
        let groups = [0usize, 1]
            .map(|s| neighbour_group(device, &layout, label, b, &[&b.pos[s], &b.scal, &b.aux]));
        let module = shader::module(device, "sph/density.wgsl", &source());
        let pl = shader::pipeline_layout(device, label, &[shared, &layout]);
        let c = [("SOLVER", solver)];
        DensityPass {
            density: shader::pipeline(device, &module, &pl, "density", &c),
            density_for_derived: shader::pipeline(device, &module, &pl, "density_for_derived", &c),
            groups,
        }
    }
}
