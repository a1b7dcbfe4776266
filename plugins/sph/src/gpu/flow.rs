//! Flow statistics (`shaders/sph/flow.wgsl`; cpu.rs `FlowStats::of`): mean and largest
//! speed and mean kinetic energy of the fluid at the frame's end, for consumers that asked
//! (sound). Reduced on the GPU into the step state, they arrive with the frame's report:
//! no readback of their own.

use super::buffers::Buffers;
use super::dispatch;
use super::pass::{Bind, PassSetup};
use super::shader::{self, SCAN_WG};
use noctiluca_engine::wgpu;

const SOURCE: &str = include_str!("../../../../shaders/sph/flow.wgsl");

pub fn source() -> String {
    shader::compose(&[SOURCE])
}

pub struct FlowPass {
    partial_sums: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
    /// Group 1 by the current buffer set.
    groups: [wgpu::BindGroup; 2],
}

impl FlowPass {
    pub fn new(device: &wgpu::Device, shared: &wgpu::BindGroupLayout, b: &Buffers) -> Self {
        let own = |s: usize| [Bind::Read(&b.vel[s]), Bind::Write(&b.flow_partials)];
        let setup = PassSetup::new(
            device,
            shared,
            "sph flow",
            "sph/flow.wgsl",
            &source(),
            &own(0),
        );
        FlowPass {
            partial_sums: setup.pipeline("flow_partial_sums"),
            finish: setup.pipeline("flow_finish"),
            groups: [0, 1].map(|s| setup.group(&own(s))),
        }
    }

    /// The statistics of the `n` particles of buffer set `set`.
    pub fn record(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        shared: &wgpu::BindGroup,
        set: usize,
        n: u32,
    ) {
        let own = Some(&self.groups[set]);
        dispatch(pass, &self.partial_sums, shared, own, n.div_ceil(SCAN_WG));
        dispatch(pass, &self.finish, shared, own, 1);
    }
}
