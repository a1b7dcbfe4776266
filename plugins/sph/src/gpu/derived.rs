//! Derived fields for consumers that asked (`shaders/sph/derived.wgsl`; cpu.rs
//! update_derived): speed, and the shear rate.

use super::buffers::Buffers;
use super::shader::{self, NEIGHBOURS};
use super::{neighbour_group, neighbour_layout};
use noctiluca_engine::gpu::compute_storage;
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
        let label = "sph derived";
        let layout = neighbour_layout(
            device,
            label,
            &[
                compute_storage(4, true),  // pos
                compute_storage(5, true),  // vel
                compute_storage(6, true),  // scal
                compute_storage(7, false), // aux
            ],
        );
        let groups = [0usize, 1].map(|s| {
            neighbour_group(
                device,
                &layout,
                label,
                b,
                &[&b.pos[s], &b.vel[s], &b.scal, &b.aux],
            )
        });
        let module = shader::module(device, "sph/derived.wgsl", &source());
        let pl = shader::pipeline_layout(device, label, &[shared, &layout]);
        let make = |shear: f64| {
            shader::pipeline(
                device,
                &module,
                &pl,
                "derived",
                &[("SOLVER", solver), ("DERIVED_SHEAR", shear)],
            )
        };
        DerivedPass {
            speed: make(0.0),
            shear: make(1.0),
            groups,
        }
    }
}
