//! Explicit forces, integration and advection (`shaders/sph/forces.wgsl`; cpu.rs
//! explicit_forces, nonpressure_accel, integrate_velocity, advect), and the fluid's force on
//! each boundary particle (Akinci 2012 eq. 11).

use super::buffers::Buffers;
use super::pass::{Bind, PassSetup};
use super::shader::{self, INPUTS, NEIGHBOURS};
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
        use Bind::{Read, Write};
        let (setup, groups) = PassSetup::with_neighbours(
            device,
            shared,
            b,
            "sph forces",
            "sph/forces.wgsl",
            &source(),
            |s| {
                vec![
                    Write(&b.pos[s]),
                    Write(&b.vel[s]),
                    Read(&b.scal),
                    Write(&b.accel),
                    Read(&b.inputs),
                    Write(&b.bforce),
                ]
            },
        );
        let setup = setup.constant("SOLVER", solver);
        let make = |e: &str| setup.pipeline(e);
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
