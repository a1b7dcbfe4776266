//! Position-based fluids (Macklin & Müller 2013; `shaders/sph/pbf.wgsl`; cpu/pbf.rs): the
//! prediction before the sort, then per iteration λ, Δx and its application, then XSPH,
//! vorticity confinement when asked for, and the substep's end (equivalent pressure,
//! fastest particle, iteration count).

use super::buffers::Buffers;
use super::shader::{self, INPUTS, NEIGHBOURS};
use super::{neighbour_group, neighbour_layout};
use noctiluca_engine::gpu::compute_storage;
use noctiluca_engine::wgpu;

const SOURCE: &str = include_str!("../../../../shaders/sph/pbf.wgsl");

pub fn source() -> String {
    shader::compose(&[NEIGHBOURS, INPUTS, SOURCE])
}

pub struct PbfPass {
    /// v += dt g, the velocity inputs, x* = x + dt v.
    pub predict: wgpu::ComputePipeline,
    pub lambda: wgpu::ComputePipeline,
    pub delta: wgpu::ComputePipeline,
    pub apply: wgpu::ComputePipeline,
    pub xsph: wgpu::ComputePipeline,
    /// The velocity the XSPH pass left in `accel` becomes the particle's.
    pub take_velocity: wgpu::ComputePipeline,
    pub vorticity: wgpu::ComputePipeline,
    pub confine: wgpu::ComputePipeline,
    pub finish: wgpu::ComputePipeline,
    /// Group 1 by the current buffer set.
    pub groups: [wgpu::BindGroup; 2],
}

impl PbfPass {
    pub fn new(
        device: &wgpu::Device,
        shared: &wgpu::BindGroupLayout,
        b: &Buffers,
        solver: f64,
    ) -> Self {
        let label = "sph pbf";
        let layout = neighbour_layout(
            device,
            label,
            &[
                compute_storage(4, false), // pos
                compute_storage(5, false), // vel
                compute_storage(6, false), // scal
                compute_storage(7, false), // accel
                compute_storage(8, false), // aux
                compute_storage(9, true),  // inputs
            ],
        );
        let groups = [0usize, 1].map(|s| {
            neighbour_group(
                device,
                &layout,
                label,
                b,
                &[&b.pos[s], &b.vel[s], &b.scal, &b.accel, &b.aux, &b.inputs],
            )
        });
        let module = shader::module(device, "sph/pbf.wgsl", &source());
        let pl = shader::pipeline_layout(device, label, &[shared, &layout]);
        let make = |e: &str| shader::pipeline(device, &module, &pl, e, &[("SOLVER", solver)]);
        PbfPass {
            predict: make("pbf_predict"),
            lambda: make("pbf_lambda"),
            delta: make("pbf_delta"),
            apply: make("pbf_apply"),
            xsph: make("pbf_xsph"),
            take_velocity: make("pbf_take_velocity"),
            vorticity: make("pbf_vorticity"),
            confine: make("pbf_confine"),
            finish: make("pbf_finish"),
            groups,
        }
    }
}
