//! DFSPH (Bender & Koschier 2015/2017; `shaders/sph/dfsph.wgsl`; cpu.rs dfsph_solve): the
//! divergence and density solves, each a dispatched number of iterations of (a) κ and the
//! per-particle error, the mean error and convergence test (density_error.rs), (b) the
//! velocity update; iterations after convergence do no work. With the warm start, each
//! solve begins with a warm pass (κ from the particle's last solve) and its velocity update,
//! and ends by storing the solve's κ sum by particle id.

use super::buffers::Buffers;
use super::pass::{Bind, PassSetup};
use super::shader::{self, NEIGHBOURS};
use noctiluca_engine::wgpu;

const SOURCE: &str = include_str!("../../../../shaders/sph/dfsph.wgsl");

pub fn source() -> String {
    shader::compose(&[NEIGHBOURS, SOURCE])
}

pub struct DfsphPass {
    /// κ sums restart each substep.
    pub begin_substep: wgpu::ComputePipeline,
    pub kappa_divergence: wgpu::ComputePipeline,
    pub kappa_density: wgpu::ComputePipeline,
    pub update_velocity: wgpu::ComputePipeline,
    /// The warm start's κ, for the divergence and the density solve.
    pub warm_divergence: wgpu::ComputePipeline,
    pub warm_density: wgpu::ComputePipeline,
    /// A solve's κ sum, kept by particle id for the next warm start.
    pub store_divergence: wgpu::ComputePipeline,
    pub store_density: wgpu::ComputePipeline,
    /// The equivalent pressure κ·ρ² for output and boundary forces.
    pub pressure: wgpu::ComputePipeline,
    /// Group 1 by the current buffer set.
    pub groups: [wgpu::BindGroup; 2],
}

impl DfsphPass {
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
            "sph dfsph",
            "sph/dfsph.wgsl",
            &source(),
            |s| {
                vec![
                    Read(&b.pos[s]),
                    Write(&b.vel[s]),
                    Write(&b.scal),
                    Write(&b.accel),
                    Write(&b.aux),
                    Read(&b.id[s]),
                    Write(&b.warm),
                ]
            },
        );
        let setup = setup.constant("SOLVER", solver);
        let make = |e: &str| setup.pipeline(e);
        DfsphPass {
            begin_substep: make("dfsph_begin_substep"),
            kappa_divergence: make("dfsph_kappa_divergence"),
            kappa_density: make("dfsph_kappa_density"),
            update_velocity: make("dfsph_update_velocity"),
            warm_divergence: make("dfsph_warm_divergence"),
            warm_density: make("dfsph_warm_density"),
            store_divergence: make("dfsph_store_divergence"),
            store_density: make("dfsph_store_density"),
            pressure: make("dfsph_pressure"),
            groups,
        }
    }
}
