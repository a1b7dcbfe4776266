//! The GPU passes' shader modules, one per pass, composed from `shaders/sph/`.
//!
//! WGSL has no `#include`: a pass's module is the workgroup-size constants (defined here
//! once, prepended as WGSL `const` lines), `common.wgsl` (shared structs, the shared bind
//! group 0, kernels, grid helpers), `neighbours.wgsl` for the passes that search neighbours,
//! and the pass's own file.

use noctiluca_engine::wgpu;

/// Workgroup size of the particle passes.
pub const WG: u32 = 64;
/// Workgroup size of the scan and reductions.
pub const SCAN_WG: u32 = 256;
/// Cells per scan block: `scan_blocks` scans 4 per thread.
pub const SCAN_BLOCK: u32 = 1024;
// The scan and the reductions halve and double SCAN_WG; scan_blocks takes 4 cells a thread.
const _: () = assert!(SCAN_WG.is_power_of_two() && SCAN_BLOCK == 4 * SCAN_WG);

const COMMON: &str = include_str!("../../../../shaders/sph/common.wgsl");
/// Group 1 bindings 0–3 and the neighbour-row helpers of the passes that search neighbours.
pub const NEIGHBOURS: &str = include_str!("../../../../shaders/sph/neighbours.wgsl");
/// The velocity inputs' struct and their application, for the passes that apply them.
pub const INPUTS: &str = include_str!("../../../../shaders/sph/inputs.wgsl");

/// A pass's module source: the workgroup sizes, `common.wgsl`, then `parts` in order.
pub fn compose(parts: &[&str]) -> String {
    let mut s = format!(
        "// Composed by plugins/sph/src/gpu/shader.rs.\n\
         const WG: u32 = {WG}u;\n\
         const SCAN_WG: u32 = {SCAN_WG}u;\n\
         const SCAN_BLOCK: u32 = {SCAN_BLOCK}u;\n\n"
    );
    s.push_str(COMMON);
    for p in parts {
        s.push('\n');
        s.push_str(p);
    }
    s
}

pub fn module(device: &wgpu::Device, label: &str, source: &str) -> wgpu::ShaderModule {
    device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    })
}

/// A pipeline layout of the shared group (0) and, for passes with their own bindings, theirs (1).
pub fn pipeline_layout(
    device: &wgpu::Device,
    label: &str,
    groups: &[&wgpu::BindGroupLayout],
) -> wgpu::PipelineLayout {
    let groups: Vec<Option<&wgpu::BindGroupLayout>> = groups.iter().copied().map(Some).collect();
    device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
        label: Some(label),
        bind_group_layouts: &groups,
        immediate_size: 0,
    })
}

pub fn bind_group_layout(
    device: &wgpu::Device,
    label: &str,
    entries: &[wgpu::BindGroupLayoutEntry],
) -> wgpu::BindGroupLayout {
    device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some(label),
        entries,
    })
}

/// The compute pipeline of `entry`, with override `constants` (SOLVER, DERIVED_SHEAR).
pub fn pipeline(
    device: &wgpu::Device,
    module: &wgpu::ShaderModule,
    layout: &wgpu::PipelineLayout,
    entry: &str,
    constants: &[(&str, f64)],
) -> wgpu::ComputePipeline {
    device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some(entry),
        layout: Some(layout),
        module,
        entry_point: Some(entry),
        compilation_options: wgpu::PipelineCompilationOptions {
            constants,
            ..Default::default()
        },
        cache: None,
    })
}
