//! Explicit forces, integration and advection (`shaders/sph/forces.wgsl`; cpu.rs
//! explicit_forces, nonpressure_accel, integrate_velocity, advect), and the fluid's force on
//! each boundary particle (Akinci 2012 eq. 11).

use super::buffers::Buffers;
use super::shader::{self, INPUTS, NEIGHBOURS};
use super::{neighbour_group, neighbour_layout};
use noctiluca_engine::gpu::compute_storage;
use noctiluca_engine::wgpu;

const SOURCE: &str = include_str!("../../../../shaders/sph/forces.wgsl");

pub fn source() -> String {
    shader::compose(&[NEIGHBOURS, INPUTS, SOURCE])
}

pub struct ForcesPass {
    /// mueller2003 and wcsph: pressure, viscosity, walls, gravity.
    pub explicit_forces: wgpu::ComputePipeline,
    /// dfsph: gravity and viscosity.
    pub nonpressure_accel: wgpu::ComputePipeline,
    /// v += dt a, then the velocity inputs.
    pub integrate: wgpu::ComputePipeline,
    /// x += dt v, clamped into the tank.
    pub advect: wgpu::ComputePipeline,
    pub boundary_forces: wgpu::ComputePipeline,
    /// Group 1 by the current buffer set.
    pub groups: [wgpu::BindGroup; 2],
}

impl ForcesPass {
    pub fn new(
        device: &wgpu::Device,
        shared: &wgpu::BindGroupLayout,
        b: &Buffers,
        solver: f64,
    ) -> Self {
        let label = "sph forces";
        let layout = neighbour_layout(
            device,
            label,
            &[
                compute_storage(4, false), // pos
                compute_storage(5, false), // vel
                compute_storage(6, true),  // scal
                compute_storage(7, false), // accel
                compute_storage(8, true),  // inputs
                compute_storage(9, false), // bforce
            ],
        );
        let groups = [0usize, 1].map(|s| {
            neighbour_group(
                device,
                &layout,
                label,
                b,
                &[
                    &b.pos[s], &b.vel[s], &b.scal, &b.accel, &b.inputs, &b.bforce,
                ],
            )
        });
        let module = shader::module(device, "sph/forces.wgsl", &source());
        let pl = shader::pipeline_layout(device, label, &[shared, &layout]);
        let make = |e: &str| shader::pipeline(device, &module, &pl, e, &[("SOLVER", solver)]);
        ForcesPass {
            explicit_forces: make("explicit_forces"),
            nonpressure_accel: make("nonpressure_accel"),
            integrate: make("integrate"),
            advect: make("advect"),
            boundary_forces: make("boundary_forces"),
            groups,
        }
    }
}
