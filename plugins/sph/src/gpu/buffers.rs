//! Every GPU buffer of the solver, apart from the pipelines that read them: the uniform and
//! step state, the fluid's structure of arrays (two sets that the sort ping-pongs between),
//! the grid, the boundary, and the rigid bodies' buffers.

use super::shader::SCAN_WG;
use super::uniforms::{BodyGpu, GpuVelocityInput, Params, StepState};
use crate::boundary::BoundarySet;
use crate::params::SolverKind;
use glam::Vec4;
use noctiluca_engine::wgpu;
use wgpu::util::DeviceExt;

/// At most this many velocity inputs per frame (touched regions of a hand, stirrers).
pub const MAX_INPUTS: usize = 4096;

const USAGE: wgpu::BufferUsages = wgpu::BufferUsages::STORAGE
    .union(wgpu::BufferUsages::COPY_SRC)
    .union(wgpu::BufferUsages::COPY_DST);

/// The largest storage buffer the solver binds for `particles` fluid particles,
/// `boundary` boundary particles and `cells` cells of its largest grid (bytes, in f64 as
/// a bad scene may overflow any integer): the 16-byte-per-particle arrays or a grid's
/// cell starts. Held against the adapter's limits before anything is created.
pub fn largest_binding(particles: f64, boundary: f64, cells: f64) -> f64 {
    (particles.max(boundary) * 16.0).max((cells + 1.0) * 4.0)
}

/// The indirect arguments of a DFSPH iteration (`density_error.wgsl` `SolveArgs`): the
/// workgroups of its per-particle passes (κ, the velocity update) and of its partial sums.
/// Armed, they cover the fluid; once the solve has converged, zero.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, bytemuck::Pod, bytemuck::Zeroable)]
pub struct SolveArgs {
    pub particles: [u32; 3],
    pub partials: [u32; 3],
}

impl SolveArgs {
    /// Byte offsets of the two dispatches' arguments.
    pub const PARTICLES: u64 = std::mem::offset_of!(SolveArgs, particles) as u64;
    pub const PARTIALS: u64 = std::mem::offset_of!(SolveArgs, partials) as u64;

    /// The arguments of iterations that launch nothing until `arm_solve` (density_error.wgsl)
    /// sets their x counts: PBF's guard at the start.
    pub fn disarmed() -> Self {
        SolveArgs {
            particles: [0, 1, 1],
            partials: [0, 1, 1],
        }
    }

    /// The arguments of a solve over `n` fluid particles that has not converged.
    pub fn armed(n: u32) -> Self {
        SolveArgs {
            particles: [n.div_ceil(super::shader::WG).max(1), 1, 1],
            partials: [n.div_ceil(SCAN_WG).max(1), 1, 1],
        }
    }
}

/// A storage buffer holding `bytes`.
fn init(device: &wgpu::Device, label: &str, bytes: &[u8]) -> wgpu::Buffer {
    // Zero-sized bindings are invalid: pad empty sets to one element.
    let bytes: Vec<u8> = if bytes.is_empty() {
        vec![0u8; 16]
    } else {
        bytes.to_vec()
    };
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: &bytes,
        usage: USAGE,
    })
}

/// A zeroed storage buffer of `size` bytes (at least 16).
fn zeroed(device: &wgpu::Device, label: &str, size: u64) -> wgpu::Buffer {
    device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size.max(16),
        usage: USAGE,
        mapped_at_creation: false,
    })
}

fn uniform(device: &wgpu::Device, label: &str, params: &Params) -> wgpu::Buffer {
    device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
        label: Some(label),
        contents: bytemuck::bytes_of(params),
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
    })
}

/// The fluid's and the static boundary's buffers.
pub struct Buffers {
    /// [`Params`] (uniform).
    pub params: wgpu::Buffer,
    /// [`StepState`].
    pub step: wgpu::Buffer,
    /// [`GpuVelocityInput`] × [`MAX_INPUTS`].
    pub inputs: wgpu::Buffer,
    /// Two sets: the sort of each substep reads one and writes the other.
    pub pos: [wgpu::Buffer; 2],
    pub vel: [wgpu::Buffer; 2],
    pub id: [wgpu::Buffer; 2],
    /// Per particle `vec4(ρ, p, p/ρ², α)`.
    pub scal: wgpu::Buffer,
    /// Per particle: xyz acceleration, w κ sum (dfsph).
    pub accel: wgpu::Buffer,
    /// Per particle `vec4(neighbours, error, speed, shear rate)`.
    pub aux: wgpu::Buffer,
    /// By particle id: `vec2(κ·dt, κ·dt²)`, the κ sums of its last divergence and density
    /// solves, for the DFSPH warm start.
    pub warm: wgpu::Buffer,
    /// Per-workgroup sums of the error.
    pub partials: wgpu::Buffer,
    /// The workgroup counts of a DFSPH iteration's dispatches, read as indirect arguments
    /// ([`SolveArgs`]): the convergence test zeroes them, so that the iterations recorded
    /// after a solve has converged launch nothing.
    pub solve_args: wgpu::Buffer,
    /// Per-workgroup flow statistics (flow.rs).
    pub flow_partials: wgpu::Buffer,
    pub cell_of: wgpu::Buffer,
    pub rank: wgpu::Buffer,
    pub cell_count: wgpu::Buffer,
    pub cell_start: wgpu::Buffer,
    pub block_sums: wgpu::Buffer,
    /// Boundary particles: xyz, w ψ.
    pub bpos: wgpu::Buffer,
    pub bvel: wgpu::Buffer,
    pub bcell_start: wgpu::Buffer,
    /// Fluid force on each boundary particle.
    pub bforce: wgpu::Buffer,
}

impl Buffers {
    pub fn new(
        device: &wgpu::Device,
        cpu: &crate::CpuSolver,
        params: &Params,
        initial: &StepState,
    ) -> Self {
        let n = cpu.len() as u32;
        let nb = params.counts.boundary;
        let cells = params.grid.cells;
        let blocks = params.counts.scan_blocks;
        let boundary: &BoundarySet = cpu.boundary();
        let init = |label: &str, bytes: &[u8]| init(device, label, bytes);
        let zeroed = |label: &str, size: u64| zeroed(device, label, size);
        let ids: Vec<u32> = cpu.particle_ids().to_vec();
        let bpos_data: Vec<Vec4> = boundary
            .positions()
            .iter()
            .zip(&boundary.psi)
            .map(|(p, psi)| p.truncate().extend(*psi))
            .collect();
        Buffers {
            pos: [
                init("sph pos 0", bytemuck::cast_slice(cpu.positions())),
                zeroed("sph pos 1", n as u64 * 16),
            ],
            vel: [
                init("sph vel 0", bytemuck::cast_slice(cpu.velocities())),
                zeroed("sph vel 1", n as u64 * 16),
            ],
            id: [
                init("sph id 0", bytemuck::cast_slice(&ids)),
                zeroed("sph id 1", n as u64 * 4),
            ],
            scal: zeroed("sph scalars", n as u64 * 16),
            accel: zeroed("sph accel", n as u64 * 16),
            aux: zeroed("sph aux", n as u64 * 16),
            warm: init(
                "sph dfsph warm start",
                bytemuck::cast_slice(&cpu.warm_start_sums()),
            ),
            partials: zeroed("sph partials", n.div_ceil(SCAN_WG) as u64 * 4),
            solve_args: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("sph dfsph solve args"),
                // PBF's guard arms them only after a substep that calls for it.
                contents: bytemuck::bytes_of(&if cpu.params().solver == SolverKind::Pbf {
                    SolveArgs::disarmed()
                } else {
                    SolveArgs::armed(n)
                }),
                usage: USAGE | wgpu::BufferUsages::INDIRECT,
            }),
            flow_partials: zeroed("sph flow partials", n.div_ceil(SCAN_WG) as u64 * 16),
            cell_of: zeroed("sph cell_of", n as u64 * 4),
            rank: zeroed("sph rank", n as u64 * 4),
            cell_count: zeroed("sph cell_count", cells as u64 * 4),
            cell_start: zeroed("sph cell_start", (cells as u64 + 1) * 4),
            block_sums: zeroed("sph block_sums", blocks as u64 * 4),
            bpos: init("sph boundary pos+psi", bytemuck::cast_slice(&bpos_data)),
            bvel: init(
                "sph boundary vel",
                bytemuck::cast_slice(&boundary.velocities),
            ),
            bcell_start: init(
                "sph boundary cell_start",
                bytemuck::cast_slice(&boundary.grid.cell_start),
            ),
            bforce: zeroed("sph boundary force", nb as u64 * 16),
            inputs: zeroed(
                "sph inputs",
                (MAX_INPUTS * std::mem::size_of::<GpuVelocityInput>()) as u64,
            ),
            params: uniform(device, "sph params", params),
            step: init("sph step", bytemuck::bytes_of(initial)),
        }
    }

    /// The neighbour search's buffers, group 1 bindings 0–3 of the passes that include
    /// `neighbours.wgsl` (in its order).
    pub fn neighbours(&self) -> [&wgpu::Buffer; 4] {
        [&self.cell_start, &self.bpos, &self.bvel, &self.bcell_start]
    }
}

/// The buffers of the rigid bodies (props): their boundary particles are moved and re-sorted
/// on the GPU every substep, with a params copy whose grid and count are the boundary's.
pub struct BodyBuffers {
    /// [`Params::for_boundary_sort`] (uniform).
    pub params: wgpu::Buffer,
    /// Per source particle: body-frame xyz, w ψ.
    pub sources: wgpu::Buffer,
    /// Per source particle: its body, or static.
    pub source_body: wgpu::Buffer,
    /// [`BodyGpu`] per body.
    pub bodies: wgpu::Buffer,
    /// Per source particle: world position (w ψ) and velocity, the sort's input.
    pub world: wgpu::Buffer,
    pub world_vel: wgpu::Buffer,
    /// The identity: the sort's input ids.
    pub source_ids: wgpu::Buffer,
    /// Slot → source particle, the sort's output ids.
    pub slot_source: wgpu::Buffer,
    pub cell_of: wgpu::Buffer,
    pub rank: wgpu::Buffer,
    pub cell_count: wgpu::Buffer,
    pub block_sums: wgpu::Buffer,
    /// Per source particle: ∫ F dt and ∫ (x − c) × F dt over the last frame.
    pub impulse: wgpu::Buffer,
    pub angular: wgpu::Buffer,
    /// Per body: the first and one past the last of its source particles.
    pub body_range: wgpu::Buffer,
    /// Per body: Σ impulse (w: wetted time) and Σ angular impulse of its sources.
    pub body_sums: wgpu::Buffer,
}

impl BodyBuffers {
    pub fn new(
        device: &wgpu::Device,
        boundary: &BoundarySet,
        params: &Params,
        motions: &[BodyGpu],
    ) -> Self {
        let nb = params.counts.fluid;
        let cells = params.grid.cells;
        let init = |label: &str, bytes: &[u8]| init(device, label, bytes);
        let zeroed = |label: &str, size: u64| zeroed(device, label, size);
        let (src_pts, src_psi, src_body) = boundary.sources();
        let src: Vec<Vec4> = src_pts
            .iter()
            .zip(src_psi)
            .map(|(x, psi)| x.extend(*psi))
            .collect();
        let ids: Vec<u32> = (0..nb).collect();
        BodyBuffers {
            params: uniform(device, "sph boundary sort params", params),
            sources: init("sph body sources", bytemuck::cast_slice(&src)),
            source_body: init("sph body of source", bytemuck::cast_slice(src_body)),
            bodies: init("sph bodies", bytemuck::cast_slice(motions)),
            world: zeroed("sph boundary world", nb as u64 * 16),
            world_vel: zeroed("sph boundary world vel", nb as u64 * 16),
            source_ids: init("sph boundary source ids", bytemuck::cast_slice(&ids)),
            slot_source: init(
                "sph boundary slot source",
                bytemuck::cast_slice(&boundary.slot_source),
            ),
            cell_of: zeroed("sph boundary cell_of", nb as u64 * 4),
            rank: zeroed("sph boundary rank", nb as u64 * 4),
            cell_count: zeroed("sph boundary cell_count", cells as u64 * 4),
            block_sums: zeroed(
                "sph boundary block sums",
                params.counts.scan_blocks as u64 * 4,
            ),
            impulse: zeroed("sph body impulse", nb as u64 * 16),
            angular: zeroed("sph body angular impulse", nb as u64 * 16),
            body_range: init(
                "sph body ranges",
                bytemuck::cast_slice(&body_ranges(src_body, boundary.body_count())),
            ),
            body_sums: zeroed("sph body sums", boundary.body_count() as u64 * 32),
        }
    }
}

/// Per body, the first and one past the last of its source particles (`bodies.wgsl`
/// reduce_bodies sums the sources in between that belong to it).
fn body_ranges(src_body: &[u32], bodies: usize) -> Vec<[u32; 2]> {
    let mut r = vec![[u32::MAX, 0u32]; bodies];
    for (k, &b) in src_body.iter().enumerate() {
        if let Some(r) = r.get_mut(b as usize) {
            r[0] = r[0].min(k as u32);
            r[1] = r[1].max(k as u32 + 1);
        }
    }
    for x in &mut r {
        if x[0] > x[1] {
            *x = [0, 0];
        }
    }
    r
}
