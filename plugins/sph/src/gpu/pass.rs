//! What every pass's set-up shares, as in wgpu's boids example: one module, one pipeline
//! layout (the shared group 0, then the pass's own group 1), one bind group per buffer set,
//! one pipeline per entry point.
//!
//! A pass lists its group-1 buffers once, in binding order, each marked [`Bind::Read`] or
//! [`Bind::Write`]: the layout's entries, their read-only flags and the bind groups all
//! come from that one list, so a pass's binding numbers and access live in one place (and
//! wgpu checks them against the WGSL when the pipelines are made).

use super::buffers::Buffers;
use super::shader;
use noctiluca_engine::gpu::{bind_buffers, compute_storage};
use noctiluca_engine::wgpu;

/// One buffer of a pass's own group (group 1), and whether the pass writes it.
#[derive(Clone, Copy)]
pub enum Bind<'a> {
    Read(&'a wgpu::Buffer),
    Write(&'a wgpu::Buffer),
}

impl<'a> Bind<'a> {
    fn buffer(self) -> &'a wgpu::Buffer {
        match self {
            Bind::Read(b) | Bind::Write(b) => b,
        }
    }

    fn read_only(self) -> bool {
        matches!(self, Bind::Read(_))
    }
}

/// The group-1 layout of buffers shaped as `binds` (bindings 0, 1, 2, … in order).
pub fn layout(device: &wgpu::Device, label: &str, binds: &[Bind]) -> wgpu::BindGroupLayout {
    let entries: Vec<_> = binds
        .iter()
        .enumerate()
        .map(|(i, b)| compute_storage(i as u32, b.read_only()))
        .collect();
    shader::bind_group_layout(device, label, &entries)
}

/// A group of `layout` binding `binds`.
pub fn group(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    label: &str,
    binds: &[Bind],
) -> wgpu::BindGroup {
    let buffers: Vec<&wgpu::Buffer> = binds.iter().map(|b| b.buffer()).collect();
    bind_buffers(device, layout, label, &buffers)
}

/// A pass's module and pipeline layout; [`PassSetup::pipeline`] makes each entry point's
/// pipeline with the pass's override constants.
pub struct PassSetup<'d> {
    device: &'d wgpu::Device,
    label: &'static str,
    module: wgpu::ShaderModule,
    pipeline_layout: wgpu::PipelineLayout,
    /// Group 1's layout (None: the pass binds the shared group only).
    own: Option<wgpu::BindGroupLayout>,
    constants: Vec<(&'static str, f64)>,
}

impl<'d> PassSetup<'d> {
    /// A pass of shader `file` (its composed `source`) whose own group is shaped as `own`
    /// (empty: the shared group only).
    pub fn new(
        device: &'d wgpu::Device,
        shared: &wgpu::BindGroupLayout,
        label: &'static str,
        file: &str,
        source: &str,
        own: &[Bind],
    ) -> Self {
        let module = shader::module(device, file, source);
        let own = (!own.is_empty()).then(|| layout(device, label, own));
        let groups: Vec<&wgpu::BindGroupLayout> =
            std::iter::once(shared).chain(own.as_ref()).collect();
        PassSetup {
            device,
            label,
            pipeline_layout: shader::pipeline_layout(device, label, &groups),
            module,
            own,
            constants: Vec::new(),
        }
    }

    /// A pass that searches neighbours: group 1 is `neighbours.wgsl`'s bindings 0–3
    /// ([`Buffers::neighbours`], read-only), then `own(set)` from binding 4; one group per
    /// buffer set.
    pub fn with_neighbours<'b>(
        device: &'d wgpu::Device,
        shared: &wgpu::BindGroupLayout,
        b: &'b Buffers,
        label: &'static str,
        file: &str,
        source: &str,
        own: impl Fn(usize) -> Vec<Bind<'b>>,
    ) -> (Self, [wgpu::BindGroup; 2]) {
        let binds = |set: usize| -> Vec<Bind<'b>> {
            b.neighbours()
                .into_iter()
                .map(Bind::Read)
                .chain(own(set))
                .collect()
        };
        let setup = PassSetup::new(device, shared, label, file, source, &binds(0));
        let groups = [0, 1].map(|set| setup.group(&binds(set)));
        (setup, groups)
    }

    /// An override constant of every pipeline made after this (`SOLVER`).
    pub fn constant(mut self, name: &'static str, value: f64) -> Self {
        self.constants.push((name, value));
        self
    }

    /// The pipeline of `entry`.
    pub fn pipeline(&self, entry: &str) -> wgpu::ComputePipeline {
        self.pipeline_with(entry, &[])
    }

    /// The pipeline of `entry`, with `extra` override constants (specialisations).
    pub fn pipeline_with(
        &self,
        entry: &str,
        extra: &[(&'static str, f64)],
    ) -> wgpu::ComputePipeline {
        let constants: Vec<(&str, f64)> = self.constants.iter().chain(extra).copied().collect();
        shader::pipeline(
            self.device,
            &self.module,
            &self.pipeline_layout,
            entry,
            &constants,
        )
    }

    /// The same module with the shared group only (entry points that bind nothing else).
    pub fn shared_only(&self, shared: &wgpu::BindGroupLayout) -> PassSetup<'d> {
        PassSetup {
            device: self.device,
            label: self.label,
            module: self.module.clone(),
            pipeline_layout: shader::pipeline_layout(self.device, self.label, &[shared]),
            own: None,
            constants: self.constants.clone(),
        }
    }

    /// A group 1 binding `binds` (shaped as the pass's).
    pub fn group(&self, binds: &[Bind]) -> wgpu::BindGroup {
        let own = self
            .own
            .as_ref()
            .expect("a pass that binds the shared group only has no group 1");
        group(self.device, own, self.label, binds)
    }

    /// Group 1's layout, for groups made later ([`group`]).
    pub fn own_layout(&self) -> Option<&wgpu::BindGroupLayout> {
        self.own.as_ref()
    }
}
