//! The GPU backend (wgpu compute, `shaders/sph.wgsl`): the CPU backend's passes, one
//! dispatch each, over the same structure-of-arrays layout.
//!
//! Per frame the CPU records `begin_frame`, then K substeps (`plan`, the counting sort,
//! the solver's passes, `advect`), and submits once. `plan` chooses each substep's dt on
//! the GPU from the previous substep's maximum speed and acceleration, so nothing waits
//! for a readback; K comes from the last frame's report (read back asynchronously, a
//! frame late), with a margin, and substeps planned after the frame's time is covered
//! do nothing. Time the K substeps could not cover is carried into the next frame.
//! DFSPH solves likewise run a dispatched number of iterations that stop doing work once
//! the GPU has seen the error fall below the tolerance.
//!
//! Buffers ping-pong between two sets (`pos`, `vel`, `id`): the sort of each substep
//! reads one set and writes the other, which the physics passes then use.

use crate::boundary::BoundarySet;
use crate::cpu::{StepReport, VelocityInput};
use crate::kernels::KernelConstants;
use crate::params::{SolverKind, SphParams, Tank};
use bytemuck::{Pod, Zeroable};
use glam::{Vec3, Vec4};
use noctiluca_engine::gpu::{GpuContext, bind_buffers, compute_storage};
use noctiluca_engine::wgpu;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

const WG: u32 = 64;
const SCAN_WG: u32 = 256;
const SCAN_BLOCK: u32 = 1024;

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default)]
struct Params {
    grid_origin: [f32; 4],
    grid_dims: [u32; 4],
    bgrid_origin: [f32; 4],
    bgrid_dims: [u32; 4],
    tank_lo: [f32; 4],
    tank_hi: [f32; 4],
    gravity: [f32; 4],
    kern0: [f32; 4],
    kern1: [f32; 4],
    fluid: [f32; 4],
    visc: [f32; 4],
    dt_cond: [f32; 4],
    solve: [f32; 4],
    counts: [u32; 4],
    iters: [u32; 4],
}

/// Mirrors `struct Step` in sph.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default, Debug)]
struct StepState {
    frame_dt: f32,
    remaining: f32,
    dt: f32,
    simulated: f32,
    dt_min: f32,
    dt_max: f32,
    max_density_error: f32,
    last_error: f32,
    substeps: u32,
    iterations: u32,
    max_it_substep: u32,
    it: u32,
    converged: u32,
    solve_mode: u32,
    v_max_bits: u32,
    a_max_bits: u32,
    clamped: u32,
    grid_clamped: u32,
    v_max_prev: f32,
    a_max_prev: f32,
    fixed_dt: f32,
    rho_max_bits: u32,
}

#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable)]
struct GpuInput {
    center_radius: [f32; 4],
    velocity_strength: [f32; 4],
}

/// At most this many velocity inputs per frame (touched regions of a hand, stirrers).
pub const MAX_INPUTS: usize = 4096;

struct Pipelines {
    begin_frame: wgpu::ComputePipeline,
    plan: wgpu::ComputePipeline,
    clear_counts: wgpu::ComputePipeline,
    grid_count: wgpu::ComputePipeline,
    scan_blocks: wgpu::ComputePipeline,
    scan_block_sums: wgpu::ComputePipeline,
    scan_add: wgpu::ComputePipeline,
    reorder: wgpu::ComputePipeline,
    reorder_always: wgpu::ComputePipeline,
    density: wgpu::ComputePipeline,
    density_for_derived: wgpu::ComputePipeline,
    explicit_forces: wgpu::ComputePipeline,
    nonpressure_accel: wgpu::ComputePipeline,
    integrate: wgpu::ComputePipeline,
    advect: wgpu::ComputePipeline,
    dfsph_begin_substep: wgpu::ComputePipeline,
    dfsph_kappa_divergence: wgpu::ComputePipeline,
    dfsph_kappa_density: wgpu::ComputePipeline,
    dfsph_update_velocity: wgpu::ComputePipeline,
    dfsph_pressure: wgpu::ComputePipeline,
    partial_sums: wgpu::ComputePipeline,
    finish_error: wgpu::ComputePipeline,
    reset_solve: wgpu::ComputePipeline,
    mode_report: wgpu::ComputePipeline,
    boundary_forces: wgpu::ComputePipeline,
    /// Speed only, and speed + shear rate: specialised, not branched per particle.
    derived_speed: wgpu::ComputePipeline,
    derived_shear: wgpu::ComputePipeline,
}

/// Which pipeline layout a pipeline has: (common, sort) or (common, empty, physics).
#[derive(Clone, Copy)]
enum Group {
    Sort,
    Physics,
}

/// `struct BodyGpu` in sph.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Pod, Zeroable, Default)]
struct BodyGpu {
    position: [f32; 4],
    rotation: [f32; 4],
    linear: [f32; 4],
    angular: [f32; 4],
}

/// Rigid bodies (props): their boundary particles are moved and re-sorted on the GPU every
/// substep, with the same counting-sort pipelines as the fluid and a params copy whose grid
/// and count are the boundary's.
struct Bodies {
    /// CPU bookkeeping (sources, motions, per-body sums), as in the CPU backend.
    boundary: BoundarySet,
    motions: Vec<BodyGpu>,
    bodies_buf: wgpu::Buffer,
    common_bg: wgpu::BindGroup,
    sort_bg: wgpu::BindGroup,
    move_bg: wgpu::BindGroup,
    move_bodies: wgpu::ComputePipeline,
    accumulate: wgpu::ComputePipeline,
    /// Per source particle: ∫ F dt and ∫ (x − c) × F dt over the last frame.
    bimpulse: wgpu::Buffer,
    bangular: wgpu::Buffer,
    cells: u32,
}

struct Readback {
    buffer: wgpu::Buffer,
    ready: Arc<AtomicBool>,
    pending: bool,
}

/// The GPU SPH solver. Same API shape as [`crate::CpuSolver`].
pub struct GpuSolver {
    ctx: GpuContext,
    params: SphParams,
    tank: Tank,
    n: u32,
    nb: u32,
    cells: u32,
    pipelines: Pipelines,
    common_bg: wgpu::BindGroup,
    empty_bg: wgpu::BindGroup,
    sort_bg: [wgpu::BindGroup; 2],
    phys_bg: [wgpu::BindGroup; 2],
    param_buf: wgpu::Buffer,
    param_data: Params,
    step_buf: wgpu::Buffer,
    input_buf: wgpu::Buffer,
    pos: [wgpu::Buffer; 2],
    vel: [wgpu::Buffer; 2],
    id: [wgpu::Buffer; 2],
    scal: wgpu::Buffer,
    aux: wgpu::Buffer,
    bforce: wgpu::Buffer,
    /// Which set holds the latest state.
    current: usize,
    readbacks: [Readback; 2],
    next_readback: usize,
    report: StepReport,
    dt_estimate: f32,
    iterations_estimate: u32,
    inputs: Vec<GpuInput>,
    derived_shear: bool,
    derived_speed: bool,
    time: f64,
    bodies: Option<Bodies>,
}

fn body_gpu(m: crate::BodyMotion, t: f32) -> BodyGpu {
    BodyGpu {
        position: m.position.extend(0.0).to_array(),
        rotation: m.rotation.to_array(),
        linear: m.linear_velocity.extend(0.0).to_array(),
        angular: m.angular_velocity.extend(t).to_array(),
    }
}

impl GpuSolver {
    pub fn new(
        ctx: &GpuContext,
        params: SphParams,
        tank: Tank,
        positions: &[Vec3],
        velocities: &[Vec3],
    ) -> Result<Self, String> {
        // The same validation and initial state as the CPU backend.
        let cpu = crate::CpuSolver::new(params, tank, positions, velocities)?;
        Self::from_cpu(ctx, &cpu)
    }

    /// A GPU solver that starts from a freshly built CPU solver's state, its rigid bodies
    /// ([`crate::CpuSolver::add_body`]) included: the CPU backend is the set-up path.
    pub fn from_cpu(ctx: &GpuContext, cpu: &crate::CpuSolver) -> Result<Self, String> {
        ctx.validated("GPU water solver", || Self::build(ctx, cpu))?
    }

    fn build(ctx: &GpuContext, cpu: &crate::CpuSolver) -> Result<Self, String> {
        let params = cpu.params().clone();
        let tank = *cpu.tank();
        let device = &ctx.device;
        let n = cpu.len() as u32;
        let h = params.support_radius();
        let kc = KernelConstants::new(h);
        let sound_speed = cpu.sound_speed();
        let grid = crate::grid::UniformGrid::new(tank.min, tank.max, h, 0);
        let boundary: &BoundarySet = cpu.boundary();
        let nb = boundary.len() as u32;
        let cells = grid.dims.x * grid.dims.y * grid.dims.z;
        let blocks = cells.div_ceil(SCAN_BLOCK);
        let limits = device.limits();
        let biggest = (n.max(nb) as u64) * 16;
        if biggest > limits.max_storage_buffer_binding_size as u64 {
            return Err(format!(
                "{n} particles need {biggest} bytes per buffer; the GPU allows {}",
                limits.max_storage_buffer_binding_size
            ));
        }
        let margin = 1e-3 * params.spacing;
        let gamma = params.tait_gamma;
        let rho0 = params.rest_density;
        let p = Params {
            grid_origin: grid.origin.extend(grid.inv_cell_size).to_array(),
            grid_dims: [grid.dims.x, grid.dims.y, grid.dims.z, cells],
            bgrid_origin: boundary
                .grid
                .origin
                .extend(boundary.grid.inv_cell_size)
                .to_array(),
            bgrid_dims: [
                boundary.grid.dims.x,
                boundary.grid.dims.y,
                boundary.grid.dims.z,
                boundary.grid.cell_count_total() as u32,
            ],
            tank_lo: (tank.min + Vec3::splat(margin)).extend(0.0).to_array(),
            tank_hi: (tank.max - Vec3::splat(margin)).extend(0.0).to_array(),
            gravity: params.gravity.extend(params.particle_mass()).to_array(),
            kern0: [kc.h, kc.h2, kc.inv_h, kc.poly6],
            kern1: [kc.spiky, kc.visc_lap, kc.cubic_k, kc.cubic_l],
            fluid: [
                rho0,
                params.stiffness,
                rho0 * sound_speed * sound_speed / gamma,
                gamma,
            ],
            visc: [
                params.kinematic_viscosity,
                params.boundary_viscosity,
                sound_speed,
                // cpu.rs density_pass: below this α = 0.
                1e-6 * (params.particle_mass() * kc.cubic_l * kc.inv_h).powi(2),
            ],
            dt_cond: [
                params.cfl_factor,
                params.viscous_dt_factor,
                params.force_dt_factor,
                params.dt_max,
            ],
            solve: [
                params.density_tolerance,
                0.0,
                params.clamp_negative_pressure as u32 as f32,
                crate::cpu::mirror(params.solver),
            ],
            counts: [n, nb, 0, blocks],
            iters: [
                params.min_iterations,
                params.max_iterations,
                params.max_substeps_per_frame,
                params.compute_boundary_forces as u32,
            ],
        };

        use wgpu::util::DeviceExt;
        let usage = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_SRC
            | wgpu::BufferUsages::COPY_DST;
        let init = |label: &str, bytes: &[u8]| {
            // Zero-sized bindings are invalid: pad empty sets to one element.
            let bytes: Vec<u8> = if bytes.is_empty() {
                vec![0u8; 16]
            } else {
                bytes.to_vec()
            };
            device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some(label),
                contents: &bytes,
                usage,
            })
        };
        let zeroed = |label: &str, size: u64| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: size.max(16),
                usage,
                mapped_at_creation: false,
            })
        };
        let ids: Vec<u32> = cpu.particle_ids().to_vec();
        let pos = [
            init("sph pos 0", bytemuck::cast_slice(cpu.positions())),
            zeroed("sph pos 1", n as u64 * 16),
        ];
        let vel = [
            init("sph vel 0", bytemuck::cast_slice(cpu.velocities())),
            zeroed("sph vel 1", n as u64 * 16),
        ];
        let id = [
            init("sph id 0", bytemuck::cast_slice(&ids)),
            zeroed("sph id 1", n as u64 * 4),
        ];
        let scal = zeroed("sph scalars", n as u64 * 16);
        let accel = zeroed("sph accel", n as u64 * 16);
        let aux = zeroed("sph aux", n as u64 * 16);
        let partials = zeroed("sph partials", n.div_ceil(SCAN_WG) as u64 * 4);
        let cell_of = zeroed("sph cell_of", n as u64 * 4);
        let rank = zeroed("sph rank", n as u64 * 4);
        let cell_count = zeroed("sph cell_count", cells as u64 * 4);
        let cell_start = zeroed("sph cell_start", (cells as u64 + 1) * 4);
        let block_sums = zeroed("sph block_sums", blocks as u64 * 4);
        let bpos_data: Vec<Vec4> = boundary
            .positions
            .iter()
            .zip(&boundary.psi)
            .map(|(p, psi)| p.truncate().extend(*psi))
            .collect();
        let bpos = init("sph boundary pos+psi", bytemuck::cast_slice(&bpos_data));
        let bvel = init(
            "sph boundary vel",
            bytemuck::cast_slice(&boundary.velocities),
        );
        let bcell_start = init(
            "sph boundary cell_start",
            bytemuck::cast_slice(&boundary.grid.cell_start),
        );
        let bforce = zeroed("sph boundary force", nb as u64 * 16);
        let input_buf = zeroed(
            "sph inputs",
            (MAX_INPUTS * std::mem::size_of::<GpuInput>()) as u64,
        );
        let param_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("sph params"),
            contents: bytemuck::bytes_of(&p),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        });
        let v_max = cpu
            .velocities()
            .iter()
            .map(|v| v.truncate().length())
            .fold(0.0f32, f32::max);
        // The first substep's dt as the CPU's (`CpuSolver::dt_limit` after `new`): its force
        // condition uses the initial accelerations (huge for overlapping starts), its Tait sound
        // speed the initial ρ_max. The CPU's a_max is private; the acceleration for which the
        // force condition equals the CPU's limit gives `plan` the same first dt (every other
        // condition is at least that limit).
        let dt0 = cpu.dt_limit();
        let a0 = h * (params.force_dt_factor / dt0).powi(2);
        let a0 = if a0.is_finite() && a0 > 0.0 {
            a0
        } else {
            params.gravity.length()
        };
        let rho_max0 = cpu.densities().iter().copied().fold(0.0f32, f32::max);
        let initial = StepState {
            v_max_bits: v_max.to_bits(),
            a_max_bits: a0.to_bits(),
            rho_max_bits: rho_max0.to_bits(),
            ..Default::default()
        };
        let step_buf = init("sph step", bytemuck::bytes_of(&initial));

        // Layouts: common (params, step), sort, physics.
        let common_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("sph common"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
                compute_storage(1, false),
            ],
        });
        let sort_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("sph sort"),
            entries: &[
                compute_storage(0, true),
                compute_storage(1, true),
                compute_storage(2, true),
                compute_storage(3, false),
                compute_storage(4, false),
                compute_storage(5, false),
                compute_storage(6, false),
                compute_storage(7, false),
                compute_storage(8, false),
                compute_storage(9, false),
                compute_storage(10, false),
            ],
        });
        let phys_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("sph physics"),
            entries: &[
                compute_storage(0, false),
                compute_storage(1, false),
                compute_storage(2, false),
                compute_storage(3, false),
                compute_storage(4, false),
                compute_storage(5, false),
                compute_storage(6, true),
                compute_storage(7, true),
                compute_storage(8, true),
                compute_storage(9, true),
                compute_storage(10, false),
                compute_storage(11, true),
            ],
        });
        let empty_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("sph empty"),
            entries: &[],
        });
        let bind = |layout: &wgpu::BindGroupLayout, label: &str, bufs: &[&wgpu::Buffer]| {
            bind_buffers(device, layout, label, bufs)
        };
        let common_bg = bind(&common_layout, "sph common", &[&param_buf, &step_buf]);
        let empty_bg = bind(&empty_layout, "sph empty", &[]);
        let sort_bg = [0usize, 1].map(|s| {
            let d = 1 - s;
            bind(
                &sort_layout,
                "sph sort",
                &[
                    &pos[s],
                    &vel[s],
                    &id[s],
                    &pos[d],
                    &vel[d],
                    &id[d],
                    &cell_of,
                    &rank,
                    &cell_count,
                    &cell_start,
                    &block_sums,
                ],
            )
        });
        let phys_bg = [0usize, 1].map(|s| {
            bind(
                &phys_layout,
                "sph physics",
                &[
                    &pos[s],
                    &vel[s],
                    &scal,
                    &accel,
                    &aux,
                    &partials,
                    &cell_start,
                    &bpos,
                    &bvel,
                    &bcell_start,
                    &bforce,
                    &input_buf,
                ],
            )
        });

        let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("sph.wgsl"),
            source: wgpu::ShaderSource::Wgsl(include_str!("../../../shaders/sph.wgsl").into()),
        });
        let sort_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("sph sort"),
            bind_group_layouts: &[Some(&common_layout), Some(&sort_layout)],
            immediate_size: 0,
        });
        let phys_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("sph physics"),
            bind_group_layouts: &[
                Some(&common_layout),
                Some(&empty_layout),
                Some(&phys_layout),
            ],
            immediate_size: 0,
        });
        let solver_id = match params.solver {
            SolverKind::Mueller2003 => 0.0,
            SolverKind::Wcsph => 1.0,
            SolverKind::Dfsph => 2.0,
        };
        let make = |entry: &str, layout: &wgpu::PipelineLayout, constants: &[(&str, f64)]| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(layout),
                module: &module,
                entry_point: Some(entry),
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants,
                    ..Default::default()
                },
                cache: None,
            })
        };
        let solver_c = [("SOLVER", solver_id)];
        let sort = |e: &str| make(e, &sort_pl, &[]);
        let phys = |e: &str| make(e, &phys_pl, &solver_c);
        let pipelines = Pipelines {
            begin_frame: make("begin_frame", &phys_pl, &[]),
            plan: make("plan", &phys_pl, &solver_c),
            clear_counts: sort("clear_counts"),
            grid_count: sort("grid_count"),
            scan_blocks: sort("scan_blocks"),
            scan_block_sums: sort("scan_block_sums"),
            scan_add: sort("scan_add"),
            reorder: sort("reorder"),
            reorder_always: sort("reorder_always"),
            density: phys("density"),
            density_for_derived: phys("density_for_derived"),
            explicit_forces: phys("explicit_forces"),
            nonpressure_accel: phys("nonpressure_accel"),
            integrate: phys("integrate"),
            advect: phys("advect"),
            dfsph_begin_substep: phys("dfsph_begin_substep"),
            dfsph_kappa_divergence: phys("dfsph_kappa_divergence"),
            dfsph_kappa_density: phys("dfsph_kappa_density"),
            dfsph_update_velocity: phys("dfsph_update_velocity"),
            dfsph_pressure: phys("dfsph_pressure"),
            partial_sums: phys("partial_sums"),
            finish_error: phys("finish_error"),
            reset_solve: phys("reset_solve"),
            mode_report: phys("mode_report"),
            boundary_forces: phys("boundary_forces"),
            derived_speed: make(
                "derived",
                &phys_pl,
                &[("SOLVER", solver_id), ("DERIVED_SHEAR", 0.0)],
            ),
            derived_shear: make(
                "derived",
                &phys_pl,
                &[("SOLVER", solver_id), ("DERIVED_SHEAR", 1.0)],
            ),
        };
        let bodies = if boundary.is_dynamic() {
            let bcells = boundary.grid.cell_count_total() as u32;
            let mut pb = p;
            pb.grid_origin = p.bgrid_origin;
            pb.grid_dims = p.bgrid_dims;
            pb.counts = [nb, nb, 0, bcells.div_ceil(SCAN_BLOCK)];
            let params_b = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                label: Some("sph boundary sort params"),
                contents: bytemuck::bytes_of(&pb),
                usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            });
            let (src_pts, src_psi, src_body) = boundary.sources();
            let src: Vec<Vec4> = src_pts
                .iter()
                .zip(src_psi)
                .map(|(x, psi)| x.extend(*psi))
                .collect();
            let bsrc = init("sph body sources", bytemuck::cast_slice(&src));
            let bsrc_body = init("sph body of source", bytemuck::cast_slice(src_body));
            let motions: Vec<BodyGpu> = boundary.motions().map(|(m, t)| body_gpu(m, t)).collect();
            let bodies_buf = init("sph bodies", bytemuck::cast_slice(&motions));
            let world = zeroed("sph boundary world", nb as u64 * 16);
            let world_vel = zeroed("sph boundary world vel", nb as u64 * 16);
            let ids: Vec<u32> = (0..nb).collect();
            let src_id = init("sph boundary source ids", bytemuck::cast_slice(&ids));
            let slot_source = init(
                "sph boundary slot source",
                bytemuck::cast_slice(&boundary.slot_source),
            );
            let b_cell_of = zeroed("sph boundary cell_of", nb as u64 * 4);
            let b_rank = zeroed("sph boundary rank", nb as u64 * 4);
            let b_count = zeroed("sph boundary cell_count", bcells as u64 * 4);
            let b_blocks = zeroed(
                "sph boundary block sums",
                bcells.div_ceil(SCAN_BLOCK) as u64 * 4,
            );
            let move_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
                label: Some("sph bodies"),
                entries: &[
                    compute_storage(0, true),
                    compute_storage(1, true),
                    compute_storage(2, true),
                    compute_storage(3, false),
                    compute_storage(4, false),
                    compute_storage(5, true),
                    compute_storage(6, true),
                    compute_storage(7, false),
                    compute_storage(8, false),
                ],
            });
            let bimpulse = zeroed("sph body impulse", nb as u64 * 16);
            let bangular = zeroed("sph body angular impulse", nb as u64 * 16);
            let move_layout_pl = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
                label: Some("sph bodies"),
                bind_group_layouts: &[
                    Some(&common_layout),
                    Some(&empty_layout),
                    Some(&empty_layout),
                    Some(&move_layout),
                ],
                immediate_size: 0,
            });
            let move_bodies = make("move_bodies", &move_layout_pl, &[]);
            Some(Bodies {
                common_bg: bind(
                    &common_layout,
                    "sph boundary sort common",
                    &[&params_b, &step_buf],
                ),
                sort_bg: bind(
                    &sort_layout,
                    "sph boundary sort",
                    &[
                        &world,
                        &world_vel,
                        &src_id,
                        &bpos,
                        &bvel,
                        &slot_source,
                        &b_cell_of,
                        &b_rank,
                        &b_count,
                        &bcell_start,
                        &b_blocks,
                    ],
                ),
                move_bg: bind(
                    &move_layout,
                    "sph bodies",
                    &[
                        &bsrc,
                        &bsrc_body,
                        &bodies_buf,
                        &world,
                        &world_vel,
                        &bforce,
                        &slot_source,
                        &bimpulse,
                        &bangular,
                    ],
                ),
                accumulate: make("accumulate_impulses", &move_layout_pl, &[]),
                bimpulse,
                bangular,
                move_bodies,
                boundary: boundary.clone(),
                motions,
                bodies_buf,
                cells: bcells,
            })
        } else {
            None
        };
        let readback = || Readback {
            buffer: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("sph step readback"),
                size: std::mem::size_of::<StepState>() as u64,
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            ready: Arc::new(AtomicBool::new(false)),
            pending: false,
        };
        let dt_estimate = dt0;
        Ok(GpuSolver {
            ctx: ctx.clone(),
            tank,
            iterations_estimate: params.max_iterations.min(10).max(params.min_iterations + 1),
            params,
            n,
            nb,
            cells,
            pipelines,
            common_bg,
            empty_bg,
            sort_bg,
            phys_bg,
            param_buf,
            param_data: p,
            step_buf,
            input_buf,
            pos,
            vel,
            id,
            scal,
            aux,
            bforce,
            current: 0,
            readbacks: [readback(), readback()],
            next_readback: 0,
            report: StepReport::default(),
            dt_estimate,
            inputs: Vec::with_capacity(16),
            derived_shear: false,
            derived_speed: false,
            time: 0.0,
            bodies,
        })
    }

    pub fn len(&self) -> usize {
        self.n as usize
    }

    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    pub fn tank(&self) -> &Tank {
        &self.tank
    }

    pub fn is_empty(&self) -> bool {
        self.n == 0
    }

    pub fn params(&self) -> &SphParams {
        &self.params
    }

    /// The buffer (`array<vec4<f32>>`) holding the latest positions.
    pub fn positions_buffer(&self) -> &wgpu::Buffer {
        &self.pos[self.current]
    }

    /// `array<u32>`: the original particle index of each slot, current arrangement.
    pub fn ids_buffer(&self) -> &wgpu::Buffer {
        &self.id[self.current]
    }

    pub fn velocities_buffer(&self) -> &wgpu::Buffer {
        &self.vel[self.current]
    }

    /// Per-particle `vec4(ρ, p, p/ρ², α)`.
    pub fn scalars_buffer(&self) -> &wgpu::Buffer {
        &self.scal
    }

    /// Per-particle `vec4(neighbours, error, speed, shear rate)`; speed and shear rate are
    /// filled only when requested with [`GpuSolver::set_derived`].
    pub fn aux_buffer(&self) -> &wgpu::Buffer {
        &self.aux
    }

    /// Replace the velocity inputs (applied every substep until replaced).
    pub fn set_velocity_inputs(&mut self, inputs: &[VelocityInput]) {
        self.inputs.clear();
        self.inputs
            .extend(inputs.iter().take(MAX_INPUTS).map(|i| GpuInput {
                center_radius: i.center.extend(i.radius).to_array(),
                velocity_strength: i.velocity.extend(i.strength).to_array(),
            }));
        if inputs.len() > MAX_INPUTS {
            tracing::warn!(
                "{} velocity inputs; the GPU backend takes the first {MAX_INPUTS}",
                inputs.len()
            );
        }
    }

    /// Derived fields for consumers (speed, shear rate), computed at the end of each frame.
    pub fn set_derived(&mut self, derived: crate::DerivedFields) {
        self.derived_speed = derived.speed;
        self.derived_shear = derived.shear_rate;
    }

    /// One substep of exactly `dt` (as [`crate::CpuSolver::step`]).
    pub fn step(&mut self, dt: f32) {
        self.record_frame(dt, 1, Some(dt));
        self.advance_body_clocks(dt);
    }

    /// The bodies' clocks at the next frame start (the GPU reads them from `angular.w`).
    fn advance_body_clocks(&mut self, dt: f32) {
        let Some(b) = &mut self.bodies else { return };
        b.boundary.advance_clocks(dt);
        for m in &mut b.motions {
            m.angular[3] += dt;
        }
        self.ctx
            .queue
            .write_buffer(&b.bodies_buf, 0, bytemuck::cast_slice(&b.motions));
    }

    /// Advances by `frame_dt` in adaptive substeps. Returns the report of the last frame
    /// whose readback has arrived (usually the previous one); [`GpuSolver::sync`] waits.
    pub fn advance(&mut self, frame_dt: f32) -> StepReport {
        self.poll_reports();
        let owed = frame_dt + self.report_remaining();
        let k = ((owed / self.dt_estimate.max(1e-7)) * 1.1).ceil() as u32 + 1;
        let k = k.clamp(1, self.params.max_substeps_per_frame.max(1));
        self.record_frame(frame_dt, k, None);
        self.advance_body_clocks(frame_dt);
        self.time += frame_dt as f64;
        self.report
    }

    fn report_remaining(&self) -> f32 {
        (self.report.requested_time - self.report.simulated_time).max(0.0)
    }

    /// Waits for the GPU and returns the report of the last submitted frame.
    pub fn sync(&mut self) -> StepReport {
        // The map callback of the last readback may run in a later poll than the one that
        // saw the submission finish (seen on a loaded CI machine: a frame-0 report of
        // zeros); poll until no readback is pending, boundedly.
        for _ in 0..1000 {
            let _ = self.ctx.device.poll(wgpu::PollType::wait_indefinitely());
            self.poll_reports();
            if !self.readbacks.iter().any(|r| r.pending) {
                break;
            }
            std::thread::yield_now();
        }
        self.report
    }

    fn poll_reports(&mut self) {
        let _ = self.ctx.device.poll(wgpu::PollType::Poll);
        // Oldest first: the readback submitted earlier was recorded into the other slot.
        for k in [self.next_readback, 1 - self.next_readback] {
            let rb = &mut self.readbacks[k];
            if rb.pending && rb.ready.load(Ordering::Acquire) {
                let state: StepState = {
                    let view = rb.buffer.slice(..).get_mapped_range().expect("mapped");
                    *bytemuck::from_bytes(&view[..std::mem::size_of::<StepState>()])
                };
                rb.buffer.unmap();
                rb.pending = false;
                rb.ready.store(false, Ordering::Release);
                self.apply_state(&state);
            }
        }
    }

    fn apply_state(&mut self, s: &StepState) {
        let rep = StepReport {
            substeps: s.substeps,
            dt_min: if s.substeps > 0 { s.dt_min } else { 0.0 },
            dt_max: s.dt_max,
            simulated_time: s.simulated,
            requested_time: s.simulated + s.remaining,
            capped: s.remaining > 0.0,
            max_density_error: s.max_density_error,
            iterations: s.iterations,
            max_iterations_in_substep: s.max_it_substep,
            clamped: s.clamped,
            v_max: f32::from_bits(s.v_max_bits),
        };
        if rep.substeps > 0 {
            self.dt_estimate = rep.dt_min;
        }
        if self.params.solver == SolverKind::Dfsph {
            // Dispatch a little more than the hardest solve needed; double when it ran out.
            let want = if rep.max_iterations_in_substep + 1 >= self.iterations_estimate {
                self.iterations_estimate * 2
            } else {
                rep.max_iterations_in_substep + 2
            };
            self.iterations_estimate =
                want.clamp(self.params.min_iterations + 1, self.params.max_iterations);
        }
        self.report = rep;
    }

    fn dispatch(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        p: &wgpu::ComputePipeline,
        group: Group,
        x: u32,
    ) {
        pass.set_pipeline(p);
        pass.set_bind_group(0, &self.common_bg, &[]);
        match group {
            Group::Sort => pass.set_bind_group(1, &self.sort_bg[self.current], &[]),
            Group::Physics => {
                pass.set_bind_group(1, &self.empty_bg, &[]);
                pass.set_bind_group(2, &self.phys_bg[self.current], &[]);
            }
        }
        pass.dispatch_workgroups(x.max(1), 1, 1);
    }

    /// The counting sort; `always` sorts even after a plan with no time left.
    fn record_sort(&mut self, pass: &mut wgpu::ComputePass<'_>, always: bool) {
        let pl = &self.pipelines;
        let (n, cells) = (self.n.div_ceil(WG), self.cells);
        self.dispatch(pass, &pl.clear_counts, Group::Sort, cells.div_ceil(SCAN_WG));
        self.dispatch(pass, &pl.grid_count, Group::Sort, n);
        self.dispatch(
            pass,
            &pl.scan_blocks,
            Group::Sort,
            cells.div_ceil(SCAN_BLOCK),
        );
        self.dispatch(pass, &pl.scan_block_sums, Group::Sort, 1);
        self.dispatch(
            pass,
            &pl.scan_add,
            Group::Sort,
            (cells + 1).div_ceil(SCAN_WG),
        );
        let reorder = if always {
            &pl.reorder_always
        } else {
            &pl.reorder
        };
        self.dispatch(pass, reorder, Group::Sort, n);
        self.current = 1 - self.current;
    }

    /// Moves the bodies' boundary particles to the time reached and re-sorts them.
    fn record_bodies(&self, pass: &mut wgpu::ComputePass<'_>) {
        let Some(b) = &self.bodies else { return };
        let nbw = self.nb.div_ceil(WG);
        pass.set_pipeline(&b.move_bodies);
        pass.set_bind_group(0, &self.common_bg, &[]);
        pass.set_bind_group(1, &self.empty_bg, &[]);
        pass.set_bind_group(2, &self.empty_bg, &[]);
        pass.set_bind_group(3, &b.move_bg, &[]);
        pass.dispatch_workgroups(nbw.max(1), 1, 1);
        let pl = &self.pipelines;
        let sort = |pass: &mut wgpu::ComputePass<'_>, p: &wgpu::ComputePipeline, x: u32| {
            pass.set_pipeline(p);
            pass.set_bind_group(0, &b.common_bg, &[]);
            pass.set_bind_group(1, &b.sort_bg, &[]);
            pass.dispatch_workgroups(x.max(1), 1, 1);
        };
        sort(pass, &pl.clear_counts, b.cells.div_ceil(SCAN_WG));
        sort(pass, &pl.grid_count, nbw);
        sort(pass, &pl.scan_blocks, b.cells.div_ceil(SCAN_BLOCK));
        sort(pass, &pl.scan_block_sums, 1);
        sort(pass, &pl.scan_add, (b.cells + 1).div_ceil(SCAN_WG));
        sort(pass, &pl.reorder_always, nbw);
    }

    /// Sets a body's motion for the coming frame (see [`crate::BodyMotion`]).
    pub fn set_body_motion(&mut self, body: crate::BodyHandle, motion: crate::BodyMotion) {
        let Some(b) = &mut self.bodies else { return };
        let i = body.0 as usize;
        if i >= b.motions.len() {
            return;
        }
        b.boundary.set_body_motion(body, motion);
        b.motions[i] = body_gpu(motion, 0.0);
        self.ctx.queue.write_buffer(
            &b.bodies_buf,
            (i * std::mem::size_of::<BodyGpu>()) as u64,
            bytemuck::bytes_of(&b.motions[i]),
        );
    }

    /// The fluid's mean force and torque on each body over the last `advance` or `step`
    /// (as [`crate::CpuSolver::body_forces`]). Waits for the GPU and reads the impulses back:
    /// a consumer that asks pays for it.
    pub fn body_forces(&mut self) -> Vec<crate::BodyForce> {
        let rep = self.sync();
        let Some(b) = &self.bodies else {
            return Vec::new();
        };
        let impulse: Vec<Vec4> = self.read(&b.bimpulse, self.nb as usize);
        let angular: Vec<Vec4> = self.read(&b.bangular, self.nb as usize);
        let (_, _, src_body) = b.boundary.sources();
        let mut out = vec![crate::BodyForce::default(); b.boundary.body_count()];
        for ((i, a), &body) in impulse.iter().zip(&angular).zip(src_body) {
            if let Some(o) = out.get_mut(body as usize) {
                o.force += i.truncate();
                o.torque += a.truncate();
                o.wetted += i.w;
            }
        }
        let d = rep.simulated_time.max(f32::MIN_POSITIVE);
        for (o, n) in out.iter_mut().zip(b.boundary.body_particle_counts()) {
            o.force /= d;
            o.torque /= d;
            o.wetted /= d * n.max(1) as f32;
        }
        out
    }

    fn record_error(&self, pass: &mut wgpu::ComputePass<'_>) {
        let pl = &self.pipelines;
        self.dispatch(
            pass,
            &pl.partial_sums,
            Group::Physics,
            self.n.div_ceil(SCAN_WG),
        );
        self.dispatch(pass, &pl.finish_error, Group::Physics, 1);
    }

    fn record_solve(&self, pass: &mut wgpu::ComputePass<'_>, kappa: &wgpu::ComputePipeline) {
        let n = self.n.div_ceil(WG);
        for _ in 0..=self.iterations_estimate {
            self.dispatch(pass, kappa, Group::Physics, n);
            self.record_error(pass);
            self.dispatch(
                pass,
                &self.pipelines.dfsph_update_velocity,
                Group::Physics,
                n,
            );
        }
        self.dispatch(pass, &self.pipelines.reset_solve, Group::Physics, 1);
    }

    /// Records and submits one frame of `substeps` planned substeps.
    fn record_frame(&mut self, frame_dt: f32, substeps: u32, fixed_dt: Option<f32>) {
        if self.n == 0 {
            return;
        }
        let queue = &self.ctx.queue;
        // Step fields the CPU owns: frame_dt (offset 0) and fixed_dt.
        queue.write_buffer(&self.step_buf, 0, bytemuck::bytes_of(&frame_dt));
        let fixed_off = std::mem::offset_of!(StepState, fixed_dt) as u64;
        queue.write_buffer(
            &self.step_buf,
            fixed_off,
            bytemuck::bytes_of(&fixed_dt.unwrap_or(0.0)),
        );
        if self.param_data.counts[2] != self.inputs.len() as u32 || !self.inputs.is_empty() {
            self.param_data.counts[2] = self.inputs.len() as u32;
            queue.write_buffer(&self.param_buf, 0, bytemuck::bytes_of(&self.param_data));
            if !self.inputs.is_empty() {
                queue.write_buffer(&self.input_buf, 0, bytemuck::cast_slice(&self.inputs));
            }
        }
        let ctx = self.ctx.clone();
        let mut profiler = ctx.profiler.lock().expect("profiler");
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("sph frame"),
            });
        if let Some(b) = &self.bodies {
            // Impulses cover one frame (or one `step`): body_forces() is their mean.
            enc.clear_buffer(&b.bimpulse, 0, None);
            enc.clear_buffer(&b.bangular, 0, None);
        }
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("sph"),
                timestamp_writes: profiler.compute_pass("water.sph"),
            });
            let n = self.n.div_ceil(WG);
            let nb = self.nb.div_ceil(WG);
            self.dispatch(&mut pass, &self.pipelines.begin_frame, Group::Physics, 1);
            for _ in 0..substeps {
                self.dispatch(&mut pass, &self.pipelines.plan, Group::Physics, 1);
                self.record_bodies(&mut pass);
                self.record_sort(&mut pass, false);
                let pl = &self.pipelines;
                self.dispatch(&mut pass, &pl.density, Group::Physics, n);
                match self.params.solver {
                    SolverKind::Mueller2003 | SolverKind::Wcsph => {
                        self.dispatch(&mut pass, &pl.mode_report, Group::Physics, 1);
                        self.record_error(&mut pass);
                        self.dispatch(&mut pass, &pl.explicit_forces, Group::Physics, n);
                        self.dispatch(&mut pass, &pl.integrate, Group::Physics, n);
                    }
                    SolverKind::Dfsph => {
                        self.dispatch(&mut pass, &pl.dfsph_begin_substep, Group::Physics, n);
                        self.record_solve(&mut pass, &pl.dfsph_kappa_divergence);
                        self.dispatch(&mut pass, &pl.nonpressure_accel, Group::Physics, n);
                        self.dispatch(&mut pass, &pl.integrate, Group::Physics, n);
                        self.record_solve(&mut pass, &pl.dfsph_kappa_density);
                        self.dispatch(&mut pass, &pl.dfsph_pressure, Group::Physics, n);
                    }
                }
                self.dispatch(&mut pass, &pl.advect, Group::Physics, n);
                if (self.params.compute_boundary_forces || self.bodies.is_some()) && self.nb > 0 {
                    self.dispatch(&mut pass, &pl.boundary_forces, Group::Physics, nb);
                }
                if let Some(b) = &self.bodies {
                    pass.set_pipeline(&b.accumulate);
                    pass.set_bind_group(0, &self.common_bg, &[]);
                    pass.set_bind_group(1, &self.empty_bg, &[]);
                    pass.set_bind_group(2, &self.empty_bg, &[]);
                    pass.set_bind_group(3, &b.move_bg, &[]);
                    pass.dispatch_workgroups(nb.max(1), 1, 1);
                }
            }
            if self.derived_speed || self.derived_shear {
                self.record_sort(&mut pass, true);
                self.dispatch(
                    &mut pass,
                    &self.pipelines.density_for_derived,
                    Group::Physics,
                    n,
                );
                let derived = if self.derived_shear {
                    &self.pipelines.derived_shear
                } else {
                    &self.pipelines.derived_speed
                };
                self.dispatch(&mut pass, derived, Group::Physics, n);
            }
        }
        // Report: copy the step state, map it when the GPU gets there; read next frame.
        let k = self.next_readback;
        self.next_readback = 1 - k;
        let rb = &mut self.readbacks[k];
        let size = std::mem::size_of::<StepState>() as u64;
        if !rb.pending {
            enc.copy_buffer_to_buffer(&self.step_buf, 0, &rb.buffer, 0, size);
        }
        drop(profiler);
        ctx.queue.submit([enc.finish()]);
        if !rb.pending {
            rb.pending = true;
            let ready = rb.ready.clone();
            rb.buffer
                .slice(..)
                .map_async(wgpu::MapMode::Read, move |r| {
                    if r.is_ok() {
                        ready.store(true, Ordering::Release);
                    }
                });
        }
    }

    // ---------------------------------------------------------------- readback (tests, tools)

    fn read<T: Pod>(&self, buffer: &wgpu::Buffer, count: usize) -> Vec<T> {
        let size = (count * std::mem::size_of::<T>()) as u64;
        if size == 0 {
            return Vec::new();
        }
        let bytes = self.ctx.read_buffer(buffer, 0, size);
        bytemuck::cast_slice(&bytes).to_vec()
    }

    /// Positions in slot order (blocking readback).
    pub fn read_positions(&self) -> Vec<Vec4> {
        self.read(&self.pos[self.current], self.len())
    }

    pub fn read_velocities(&self) -> Vec<Vec4> {
        self.read(&self.vel[self.current], self.len())
    }

    /// Original particle index of each slot.
    pub fn read_ids(&self) -> Vec<u32> {
        self.read(&self.id[self.current], self.len())
    }

    /// Densities of the last density pass, slot order.
    pub fn read_densities(&self) -> Vec<f32> {
        self.read::<Vec4>(&self.scal, self.len())
            .iter()
            .map(|s| s.x)
            .collect()
    }

    /// Speed and shear rate per slot (after a frame with them requested).
    pub fn read_derived(&self) -> (Vec<f32>, Vec<f32>) {
        let aux: Vec<Vec4> = self.read(&self.aux, self.len());
        (
            aux.iter().map(|a| a.z).collect(),
            aux.iter().map(|a| a.w).collect(),
        )
    }

    /// Fluid force on each boundary particle (boundary order of the CPU backend).
    pub fn read_boundary_forces(&self) -> Vec<Vec4> {
        self.read(&self.bforce, self.nb as usize)
    }

    /// Simulated seconds requested so far.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Bytes of GPU memory per fluid particle (fluid buffers only; the grid and the
    /// boundary are reported separately by [`GpuSolver::memory_bytes`]).
    pub fn bytes_per_particle() -> usize {
        // pos×2, vel×2, scal, accel, aux (vec4) + id×2, cell_of, rank (u32) + partials share
        7 * 16 + 4 * 4
    }

    /// Total bytes of GPU buffers.
    pub fn memory_bytes(&self) -> u64 {
        let n = self.n as u64;
        let nb = self.nb as u64;
        let cells = self.cells as u64;
        n * Self::bytes_per_particle() as u64 + nb * 16 * 3 + cells * 4 * 3
    }
}
