//! The mean density error (`shaders/sph/density_error.wgsl`): per-workgroup partial sums of
//! the per-particle error, their mean, the DFSPH convergence test and the report's maximum;
//! and the solve-mode bookkeeping around them.
//!
//! A DFSPH iteration's passes are dispatched indirectly from [`SolveArgs`]: the convergence
//! test zeroes their workgroup counts once the solve has converged (or has nothing to do),
//! and `reset_solve` arms them again after it. So the iterations recorded beyond what a
//! solve needs launch no workgroups, and each solve can be given a reserve of them.

use super::buffers::{Buffers, SolveArgs};
use super::pass::{Bind, PassSetup};
use super::shader::{self, SCAN_WG};
use super::{dispatch, dispatch_indirect};
use noctiluca_engine::wgpu;

const SOURCE: &str = include_str!("../../../../shaders/sph/density_error.wgsl");

pub fn source() -> String {
    shader::compose(&[SOURCE])
}

pub struct DensityErrorPass {
    partial_sums: wgpu::ComputePipeline,
    /// With the solve's arguments bound ([`Self::test_group`]).
    finish_error: wgpu::ComputePipeline,
    /// After each DFSPH solve: a fresh convergence flag, the next solve armed.
    reset_solve: wgpu::ComputePipeline,
    /// The explicit solvers' report mode (shared group only).
    pub mode_report: wgpu::ComputePipeline,
    /// The error and its partial sums.
    group: wgpu::BindGroup,
    /// The same, and the solve's arguments, which the dispatches that read them as
    /// arguments must not bind.
    test_group: wgpu::BindGroup,
}

impl DensityErrorPass {
    pub fn new(
        device: &wgpu::Device,
        shared: &wgpu::BindGroupLayout,
        b: &Buffers,
        solver: f64,
    ) -> Self {
        let own = [Bind::Read(&b.aux), Bind::Write(&b.partials)];
        let with_args = [own[0], own[1], Bind::Write(&b.solve_args)];
        let source = source();
        let new = |binds: &[Bind]| {
            PassSetup::new(
                device,
                shared,
                "sph density error",
                "sph/density_error.wgsl",
                &source,
                binds,
            )
            .constant("SOLVER", solver)
        };
        let (setup, test) = (new(&own), new(&with_args));
        DensityErrorPass {
            partial_sums: setup.pipeline("partial_sums"),
            finish_error: test.pipeline("finish_error"),
            reset_solve: test.pipeline("reset_solve"),
            mode_report: setup.shared_only(shared).pipeline("mode_report"),
            group: setup.group(&own),
            test_group: test.group(&with_args),
        }
    }

    /// The mean error of `n` particles: partial sums, then their reduction.
    pub fn record(&self, pass: &mut wgpu::ComputePass<'_>, shared: &wgpu::BindGroup, n: u32) {
        dispatch(
            pass,
            &self.partial_sums,
            shared,
            Some(&self.group),
            n.div_ceil(SCAN_WG),
        );
        self.record_test(pass, shared);
    }

    /// A DFSPH iteration's mean error and convergence test: the partial sums launch
    /// nothing once the solve has converged.
    pub fn record_iteration(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        shared: &wgpu::BindGroup,
        args: &wgpu::Buffer,
    ) {
        let own = Some(&self.group);
        dispatch_indirect(
            pass,
            &self.partial_sums,
            shared,
            own,
            args,
            SolveArgs::PARTIALS,
        );
        self.record_test(pass, shared);
    }

    fn record_test(&self, pass: &mut wgpu::ComputePass<'_>, shared: &wgpu::BindGroup) {
        dispatch(pass, &self.finish_error, shared, Some(&self.test_group), 1);
    }

    /// After a DFSPH solve: counts what ran out, arms the next solve.
    pub fn record_reset(&self, pass: &mut wgpu::ComputePass<'_>, shared: &wgpu::BindGroup) {
        dispatch(pass, &self.reset_solve, shared, Some(&self.test_group), 1);
    }
}
