//! The mean density error (`shaders/sph/density_error.wgsl`): per-workgroup partial sums of
//! the per-particle error, their mean, the DFSPH convergence test and the report's maximum;
//! and the solve-mode bookkeeping around them.

use super::buffers::Buffers;
use super::dispatch;
use super::shader::{self, SCAN_WG};
use noctiluca_engine::gpu::{bind_buffers, compute_storage};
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
        let label = "sph density error";
        let layout = shader::bind_group_layout(
            device,
            label,
            &[
                compute_storage(0, true),  // aux
                compute_storage(1, false), // partials
            ],
        );
        let group = bind_buffers(device, &layout, label, &[&b.aux, &b.partials]);
        let module = shader::module(device, "sph/density_error.wgsl", &source());
        let pl = shader::pipeline_layout(device, label, &[shared, &layout]);
        let shared_only = shader::pipeline_layout(device, "sph solve mode", &[shared]);
        let c = [("SOLVER", solver)];
        DensityErrorPass {
            partial_sums: shader::pipeline(device, &module, &pl, "partial_sums", &c),
            finish_error: shader::pipeline(device, &module, &pl, "finish_error", &c),
            reset_solve: shader::pipeline(device, &module, &shared_only, "reset_solve", &c),
            mode_report: shader::pipeline(device, &module, &shared_only, "mode_report", &c),
            group,
        }
    }

    /// The mean error of `n` particles: partial sums, then their reduction.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, shared: &wgpu::BindGroup, n: u32) {
        let own = Some(&self.group);
        dispatch(pass, &self.partial_sums, shared, own, n.div_ceil(SCAN_WG));
        dispatch(pass, &self.finish_error, shared, own, 1);
    }
}
