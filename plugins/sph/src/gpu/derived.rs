//! Derived fields for consumers that asked (`shaders/sph/derived.wgsl`; cpu.rs
//! update_derived): speed, and the shear rate.

use super::buffers::Buffers;
use super::pass::{Bind, PassSetup};
use super::shader::{self, NEIGHBOURS};
use noctiluca_engine::wgpu;

const SOURCE: &str = include_str!("../../../../shaders/sph/derived.wgsl");

pub fn source() -> String {
    shader::compose(&[NEIGHBOURS, SOURCE])
}

pub struct DerivedPass {
    /// Speed only, and speed + shear rate: specialised, not branched per particle.
    pub speed: wgpu::ComputePipeline,
    pub shear: wgpu::ComputePipeline,
    /// Group 1 by the current buffer set.
    pub groups: [wgpu::BindGroup; 2],
}

impl DerivedPass {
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
            "sph derived",
            "sph/derived.wgsl",
            &source(),
            |s| {
                vec![
                    Read(&b.pos[s]),
                    Read(&b.vel[s]),
                    Read(&b.scal),
                    Write(&b.aux),
                ]
            },
        );
        let setup = setup.constant("SOLVER", solver);
        DerivedPass {
            speed: setup.pipeline_with("derived", &[("DERIVED_SHEAR", 0.0)]),
            shear: setup.pipeline_with("derived", &[("DERIVED_SHEAR", 1.0)]),
            groups,
        }
    }
}
