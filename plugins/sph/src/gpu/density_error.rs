//! The mean density error (`shaders/sph/density_error.wgsl`): per-workgroup partial sums of
//! the per-particle error, their mean, the DFSPH convergence test and the report's maximum;
//! and the solve-mode bookkeeping around them.

use super::buffers::Buffers;
use super::dispatch;
use super::pass::{Bind, PassSetup};
use super::shader::{self, SCAN_WG};
use noctiluca_engine::wgpu;

const SOURCE: &str = include_str!("../../../../shaders/sph/density_error.wgsl");

pub fn source() -> String {
    shader::compose(&[SOURCE])
}

pub struct DensityErrorPass {
    partial_sums: wgpu::ComputePipeline,
    finish_error: wgpu::ComputePipeline,
    /// Between the divergence and the density solve (shared group only).
    pub reset_solve: wgpu::ComputePipeline,
    /// The explicit solvers' report mode (shared group only).
    pub mode_report: wgpu::ComputePipeline,
    group: wgpu::BindGroup,
}

impl DensityErrorPass {
    pub fn new(
        device: &wgpu::Device,
        shared: &wgpu::BindGroupLayout,
        b: &Buffers,
        solver: f64,
    ) -> Self {
        let own = [Bind::Read(&b.aux), Bind::Write(&b.partials)];
        let setup = PassSetup::new(
            device,
            shared,
            "sph density error",
            "sph/density_error.wgsl",
            &source(),
            &own,
        )
        .constant("SOLVER", solver);
        let shared_only = setup.shared_only(shared);
        DensityErrorPass {
            partial_sums: setup.pipeline("partial_sums"),
            finish_error: setup.pipeline("finish_error"),
            reset_solve: shared_only.pipeline("reset_solve"),
            mode_report: shared_only.pipeline("mode_report"),
            group: setup.group(&own),
        }
    }

    /// The mean error of `n` particles: partial sums, then their reduction.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, shared: &wgpu::BindGroup, n: u32) {
        let own = Some(&self.group);
        dispatch(pass, &self.partial_sums, shared, own, n.div_ceil(SCAN_WG));
        dispatch(pass, &self.finish_error, shared, own, 1);
    }
}
