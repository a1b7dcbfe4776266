//! Position-based fluids (Macklin & Müller 2013; `shaders/sph/pbf.wgsl`; cpu/pbf.rs): the
//! prediction before the sort, then per iteration λ, Δx and its application, then the
//! density of the corrected state (the density pass's, the substep's density error), XSPH,
//! vorticity confinement when asked for, and the substep's end (equivalent pressure,
//! fastest particle, iteration count).

use super::buffers::Buffers;
use super::pass::{Bind, PassSetup};
use super::shader::{self, INPUTS, NEIGHBOURS};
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
        use Bind::{Read, Write};
        let (setup, groups) = PassSetup::with_neighbours(
            device,
            shared,
            b,
            "sph pbf",
            "sph/pbf.wgsl",
            &source(),
            |s| {
                vec![
                    Write(&b.pos[s]),
                    Write(&b.vel[s]),
                    Write(&b.scal),
                    Write(&b.accel),
                    Write(&b.aux),
                    Read(&b.inputs),
                ]
            },
        );
        let setup = setup.constant("SOLVER", solver);
        let make = |e: &str| setup.pipeline(e);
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
