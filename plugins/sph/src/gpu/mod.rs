//! The GPU backend (wgpu compute, `shaders/sph/`): the CPU backend's passes, one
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
//!
//! One module per pass, each owning its pipelines, its group-1 layout and bind groups,
//! and one shader file per pass (`shaders/sph/<pass>.wgsl`, composed with `common.wgsl`
//! by `shader`; `pass` makes a pass's layout, bind groups and pipelines from one list of
//! its buffers): `plan` (`begin_frame`, `plan`), `sort`, `density`, `forces` (explicit
//! forces, non-pressure forces, integrate, advect, boundary forces), `dfsph`, `pbf`,
//! `density_error` (the mean error, DFSPH convergence), `derived`, `bodies`. Buffers are
//! apart from the pipelines (`buffers`); `uniforms` mirrors the WGSL structs; `readback`
//! reads the reports and buffers back.
//!
//! Every pass binds group 0, the shared group (the `Params` uniform and the `StepState`),
//! and group 1, its own. Nothing else is shared in group 0: every other buffer is written
//! by some pass (the sort writes the grid and the particle sets, the body sort the
//! boundary), and a buffer bound read-write in one group cannot be bound read-only in
//! another in the same dispatch.

mod bodies;
mod buffers;
pub use buffers::largest_binding;
mod density;
mod density_error;
mod derived;
mod dfsph;
mod flow;
mod forces;
mod pass;
mod pbf;
mod plan;
mod readback;
mod shader;
mod sort;
mod timing;
mod uniforms;

pub use buffers::MAX_INPUTS;
pub use uniforms::{MirroredMember, MirroredStruct, mirrored_structs};

use crate::cpu::{StepReport, VelocityInput};
use crate::params::{SolverKind, SphParams, Tank};
use bodies::Bodies;
use buffers::{Buffers, SolveArgs};
use density::DensityPass;
use density_error::DensityErrorPass;
use derived::DerivedPass;
use dfsph::DfsphPass;
use flow::FlowPass;
use forces::ForcesPass;
use glam::Vec3;
use noctiluca_engine::gpu::AsyncReadback;
use noctiluca_engine::gpu::{GpuContext, bind_buffers, buffer_entry, compute_storage};
use noctiluca_engine::wgpu;
use pbf::PbfPass;
use plan::PlanPass;
use shader::WG;
use sort::SortPass;
use uniforms::{GpuVelocityInput, Params, StepState};

/// Each pass's composed WGSL module, by pass name (for the layout test and tools).
pub fn shader_sources() -> Vec<(&'static str, String)> {
    vec![
        ("plan", plan::source()),
        ("sort", sort::source()),
        ("density", density::source()),
        ("forces", forces::source()),
        ("dfsph", dfsph::source()),
        ("pbf", pbf::source()),
        ("density_error", density_error::source()),
        ("derived", derived::source()),
        ("bodies", bodies::source()),
        ("flow", flow::source()),
    ]
}

/// The shared group (0) of every pass: the params uniform and the step state.
fn shared_layout(device: &wgpu::Device) -> wgpu::BindGroupLayout {
    shader::bind_group_layout(
        device,
        "sph shared",
        &[
            buffer_entry(
                0,
                wgpu::ShaderStages::COMPUTE,
                wgpu::BufferBindingType::Uniform,
            ),
            compute_storage(1, false),
        ],
    )
}

fn shared_group(
    device: &wgpu::Device,
    layout: &wgpu::BindGroupLayout,
    label: &str,
    params: &wgpu::Buffer,
    step: &wgpu::Buffer,
) -> wgpu::BindGroup {
    bind_buffers(device, layout, label, &[params, step])
}

thread_local! {
    /// Dispatches recorded on this thread (frames are recorded on one thread).
    static RECORDED: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

fn recorded_dispatches() -> u64 {
    RECORDED.with(|c| c.get())
}

/// One dispatch of `x` workgroups (at least one) with the shared group and the pass's own.
fn dispatch(
    pass: &mut wgpu::ComputePass<'_>,
    pipeline: &wgpu::ComputePipeline,
    shared: &wgpu::BindGroup,
    own: Option<&wgpu::BindGroup>,
    x: u32,
) {
    launch(pass, pipeline, shared, own, |p| {
        p.dispatch_workgroups(x.max(1), 1, 1)
    });
}

/// One dispatch whose workgroup counts the GPU reads from `args` at `offset` (zero: it
/// launches nothing).
fn dispatch_indirect(
    pass: &mut wgpu::ComputePass<'_>,
    pipeline: &wgpu::ComputePipeline,
    shared: &wgpu::BindGroup,
    own: Option<&wgpu::BindGroup>,
    args: &wgpu::Buffer,
    offset: u64,
) {
    launch(pass, pipeline, shared, own, |p| {
        p.dispatch_workgroups_indirect(args, offset)
    });
}

/// Counts a dispatch, binds its pipeline and groups, dispatches it by `go`, and times it.
fn launch(
    pass: &mut wgpu::ComputePass<'_>,
    pipeline: &wgpu::ComputePipeline,
    shared: &wgpu::BindGroup,
    own: Option<&wgpu::BindGroup>,
    go: impl FnOnce(&mut wgpu::ComputePass<'_>),
) {
    RECORDED.with(|c| c.set(c.get() + 1));
    pass.set_pipeline(pipeline);
    pass.set_bind_group(0, shared, &[]);
    if let Some(own) = own {
        pass.set_bind_group(1, own, &[]);
    }
    go(pass);
    timing::after_dispatch(pass);
}

/// The GPU SPH solver. Same API shape as [`crate::CpuSolver`].
pub struct GpuSolver {
    ctx: GpuContext,
    params: SphParams,
    tank: Tank,
    n: u32,
    nb: u32,
    cells: u32,
    buffers: Buffers,
    /// The fluid's shared group (0).
    shared: wgpu::BindGroup,
    plan: PlanPass,
    sort: SortPass,
    density: DensityPass,
    forces: ForcesPass,
    dfsph: DfsphPass,
    /// Built for the pbf solver only.
    pbf: Option<PbfPass>,
    density_error: DensityErrorPass,
    derived: DerivedPass,
    flow: FlowPass,
    /// Flow statistics wanted in the report (`set_flow_stats`).
    flow_stats: bool,
    param_data: Params,
    /// `param_data` changed since the last upload.
    params_dirty: bool,
    /// Which set holds the latest state.
    current: usize,
    /// Each frame's step state, for the report a frame late.
    readbacks: AsyncReadback,
    /// The last submitted frame's step state went into a report slot. A frame that finds
    /// every slot in flight is not read back then; [`GpuSolver::sync`] reads it.
    last_reported: bool,
    /// The GPU's time for each frame, read back with its report (where the adapter can).
    frame_timer: Option<readback::FrameTimer>,
    report: StepReport,
    dt_estimate: f32,
    iterations_estimate: u32,
    /// DFSPH: the iterations each solve records, a multiple of the estimate (plan.rs).
    iteration_reserve: u32,
    inputs: Vec<GpuVelocityInput>,
    derived_shear: bool,
    derived_speed: bool,
    time: f64,
    bodies: Option<Bodies>,
    /// The last frame's recorded dispatches and substeps.
    recorded: (u64, u32),
    /// Per-pass timestamps of every frame, when a benchmark asks (`time_passes`).
    timer: Option<timing::PassTimer>,
}

/// Whether the solver's buffers for `n` water and `nb` boundary particles in grids of up
/// to `cells` cells fit the `adapter`'s `limits`; else what they need and what it allows.
fn fits_buffers(
    limits: &wgpu::Limits,
    adapter: &str,
    n: u32,
    nb: u32,
    cells: u32,
) -> Result<(), String> {
    let biggest = buffers::largest_binding(n as f64, nb as f64, cells as f64);
    let allowed = limits
        .max_storage_buffer_binding_size
        .min(limits.max_buffer_size);
    if biggest <= allowed as f64 {
        return Ok(());
    }
    Err(format!(
        "{n} water and {nb} boundary particles in grids of up to {cells} cells need \
         {:.1} MiB in one buffer; the GPU `{adapter}` allows {:.1} MiB (use a larger \
         `water.spacing`, a smaller tank, or `water.backend = \"cpu\"`)",
        biggest / 1048576.0,
        allowed as f64 / 1048576.0
    ))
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
        let device = &ctx.device;
        let n = cpu.len() as u32;
        let boundary = cpu.boundary();
        let nb = boundary.len() as u32;
        let p = Params::new(cpu);
        let cells = p.grid.cells.max(boundary.grid.cell_start.len() as u32);
        fits_buffers(&device.limits(), &ctx.info.name, n, nb, cells)?;
        let (initial, dt0) = plan::initial_state(cpu);
        let buffers = Buffers::new(device, cpu, &p, &initial);
        let shared_layout = shared_layout(device);
        let shared = shared_group(
            device,
            &shared_layout,
            "sph shared",
            &buffers.params,
            &buffers.step,
        );
        let solver = match params.solver {
            SolverKind::Mueller2003 => 0.0,
            SolverKind::Wcsph => 1.0,
            SolverKind::Dfsph => 2.0,
            SolverKind::Pbf => 3.0,
        };
        let sort = SortPass::new(device, &shared_layout, &buffers);
        let bodies = boundary
            .is_dynamic()
            .then(|| Bodies::new(ctx, &shared_layout, &buffers, &sort, boundary, &p));
        Ok(GpuSolver {
            plan: PlanPass::new(device, &shared_layout, solver),
            density: DensityPass::new(device, &shared_layout, &buffers, solver),
            forces: ForcesPass::new(device, &shared_layout, &buffers, solver),
            dfsph: DfsphPass::new(device, &shared_layout, &buffers, solver),
            pbf: (params.solver == SolverKind::Pbf)
                .then(|| PbfPass::new(device, &shared_layout, &buffers, solver)),
            density_error: DensityErrorPass::new(device, &shared_layout, &buffers, solver),
            derived: DerivedPass::new(device, &shared_layout, &buffers, solver),
            flow: FlowPass::new(device, &shared_layout, &buffers),
            flow_stats: false,
            sort,
            bodies,
            ctx: ctx.clone(),
            tank: *cpu.tank(),
            iterations_estimate: plan::initial_iterations(&params),
            iteration_reserve: plan::ITERATION_RESERVE,
            params,
            n,
            nb,
            cells: p.grid.cells,
            buffers,
            shared,
            param_data: p,
            params_dirty: false,
            current: 0,
            readbacks: readback::report_readback(ctx),
            last_reported: true,
            frame_timer: readback::FrameTimer::new(ctx),
            report: StepReport::default(),
            recorded: (0, 0),
            timer: None,
            dt_estimate: dt0,
            inputs: Vec::with_capacity(16),
            derived_shear: false,
            derived_speed: false,
            time: 0.0,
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
        &self.buffers.pos[self.current]
    }

    /// `array<u32>`: the original particle index of each slot, current arrangement.
    pub fn ids_buffer(&self) -> &wgpu::Buffer {
        &self.buffers.id[self.current]
    }

    pub fn velocities_buffer(&self) -> &wgpu::Buffer {
        &self.buffers.vel[self.current]
    }

    /// Per-particle `vec4(ρ, p, p/ρ², α)`.
    pub fn scalars_buffer(&self) -> &wgpu::Buffer {
        &self.buffers.scal
    }

    /// Per-particle `vec4(neighbours, error, speed, shear rate)`; speed and shear rate are
    /// filled only when requested with [`GpuSolver::set_derived`].
    pub fn aux_buffer(&self) -> &wgpu::Buffer {
        &self.buffers.aux
    }

    /// Replace the velocity inputs (applied every substep until replaced).
    pub fn set_velocity_inputs(&mut self, inputs: &[VelocityInput]) {
        self.inputs.clear();
        self.inputs
            .extend(inputs.iter().take(MAX_INPUTS).map(GpuVelocityInput::new));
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

    /// Flow statistics in the reports from the next frame on (reduced on the GPU, they come
    /// back with the report).
    pub fn set_flow_stats(&mut self, on: bool) {
        self.flow_stats = on;
    }

    /// The accuracy the frame budget affords (`budget.rs`), uploaded with the next frame.
    pub fn set_accuracy(&mut self, accuracy: crate::budget::Accuracy) {
        accuracy.apply(&mut self.params);
        self.param_data.dt_conditions.cfl = accuracy.cfl;
        self.param_data.solve.density_tolerance = accuracy.density_tolerance;
        self.param_data.pbf.iterations = accuracy.pbf_iterations;
        self.param_data.pbf.guard = accuracy.pbf_guard;
        self.params_dirty = true;
    }

    /// DFSPH: the iterations each solve records, as a multiple of the estimate from the
    /// last frames' reports (1: the estimate alone; default 2, `gpu/plan.rs`),
    /// for benchmarks that weigh what the reserve costs against the solves it lets
    /// converge (`bench realtime --gpu-iteration-reserve`). From the next frame on.
    pub fn set_iteration_reserve(&mut self, factor: u32) {
        self.iteration_reserve = factor.max(1);
    }

    /// Gravity, kinematic viscosity and XSPH (as [`crate::CpuSolver::set_forces`]),
    /// uploaded with the next frame.
    pub fn set_forces(&mut self, params: &SphParams) {
        self.params.gravity = params.gravity;
        self.params.kinematic_viscosity = params.kinematic_viscosity;
        self.params.xsph = params.xsph;
        self.param_data.fluid.gravity = params.gravity;
        if self.params.solver != SolverKind::Pbf {
            self.param_data.viscosity.kinematic = params.kinematic_viscosity;
        }
        self.param_data.pbf.xsph = params.xsph;
        self.params_dirty = true;
    }

    /// One substep of exactly `dt` (as [`crate::CpuSolver::step`]).
    pub fn step(&mut self, dt: f32) {
        self.record_frame(dt, 1, Some(dt));
        self.advance_body_clocks(dt);
    }

    /// Advances by `frame_dt` in adaptive substeps. Returns the report of the last frame
    /// whose readback has arrived (usually the previous one); [`GpuSolver::sync`] waits.
    pub fn advance(&mut self, frame_dt: f32) -> StepReport {
        self.poll_reports();
        let owed = frame_dt + self.report_owed();
        let k = plan::substeps_for(owed, self.dt_estimate, &self.params);
        self.record_frame(frame_dt, k, None);
        self.advance_body_clocks(frame_dt);
        self.time += frame_dt as f64;
        self.report
    }

    /// [`Self::advance`] over a part of a frame that later calls go on with: the derived
    /// fields, which describe the frame's end, are not recorded. The flow statistics are
    /// (one small reduction): the reports come back a frame late, and in a run of frames of
    /// several parts the newest one to arrive is a part's.
    pub fn advance_part(&mut self, dt: f32) -> StepReport {
        let (speed, shear) = (self.derived_speed, self.derived_shear);
        (self.derived_speed, self.derived_shear) = (false, false);
        let report = self.advance(dt);
        (self.derived_speed, self.derived_shear) = (speed, shear);
        report
    }

    /// What the last report's frame left owing (s): < 0 when its last substep ran past it
    /// ([`crate::FrameSubsteps::Carry`]).
    fn report_owed(&self) -> f32 {
        self.report.requested_time - self.report.simulated_time
    }

    /// Waits for the GPU and returns the report of the last submitted frame.
    pub fn sync(&mut self) -> StepReport {
        // The map callback of the last readback may run in a later poll than the one that
        // saw the submission finish (seen on a loaded CI machine: a frame-0 report of
        // zeros); poll until no readback is pending, boundedly.
        for _ in 0..1000 {
            self.ctx.wait();
            self.poll_reports();
            if !self.readbacks.any_pending() {
                if self.last_reported {
                    break;
                }
                // The last frame found both slots in flight (the GPU frames behind, as on a
                // loaded CI machine) and was not read back: nothing has been submitted
                // since, so the step buffer still holds its state. Read it now.
                self.report_last_frame();
            }
            std::thread::yield_now();
        }
        self.report
    }

    /// Records and submits one frame of `substeps` planned substeps.
    fn record_frame(&mut self, frame_dt: f32, substeps: u32, fixed_dt: Option<f32>) {
        if self.n == 0 {
            return;
        }
        let ctx = self.ctx.clone();
        let b = &self.buffers;
        // Step fields the CPU owns: frame_dt (offset 0) and fixed_dt.
        ctx.write(&b.step, 0, bytemuck::bytes_of(&frame_dt));
        let fixed_off = std::mem::offset_of!(StepState, fixed_dt) as u64;
        ctx.write(
            &b.step,
            fixed_off,
            bytemuck::bytes_of(&fixed_dt.unwrap_or(0.0)),
        );
        if self.param_data.counts.inputs != self.inputs.len() as u32
            || !self.inputs.is_empty()
            || self.params_dirty
        {
            self.params_dirty = false;
            self.param_data.counts.inputs = self.inputs.len() as u32;
            ctx.write(&b.params, 0, bytemuck::bytes_of(&self.param_data));
            if !self.inputs.is_empty() {
                ctx.write(&b.inputs, 0, bytemuck::cast_slice(&self.inputs));
            }
        }
        let mut profiler = ctx.profiler.lock().expect("profiler");
        let mut enc = ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("sph frame"),
            });
        if let Some(b) = &self.bodies {
            // Impulses cover one frame (or one `step`): body_forces() is their mean.
            enc.clear_buffer(&b.buffers.impulse, 0, None);
            enc.clear_buffer(&b.buffers.angular, 0, None);
        }
        if let Some(t) = &self.frame_timer {
            t.mark(&mut enc, false);
        }
        {
            let mut pass = enc.begin_compute_pass(&wgpu::ComputePassDescriptor {
                label: Some("sph"),
                timestamp_writes: profiler.compute_pass("water.sph"),
            });
            if let Some(t) = &self.timer {
                t.begin(&mut pass);
            }
            let before = recorded_dispatches();
            self.current = self.record_passes(&mut pass, substeps);
            if self.flow_stats {
                timing::segment("flow");
                self.flow
                    .record(&mut pass, &self.shared, self.current, self.n);
            }
            if let Some(b) = &self.bodies {
                timing::segment("bodies");
                b.record_reduce(&mut pass, &self.shared);
            }
            let n = recorded_dispatches() - before;
            ctx.counters.dispatched(n);
            self.recorded = (n, substeps);
        }
        // Report: copy the step state, map it when the GPU gets there; read next frame.
        if let Some(t) = &mut self.timer {
            t.end(&mut enc);
        }
        if let Some(t) = &self.frame_timer {
            t.mark(&mut enc, true);
        }
        let copied = self.record_report(&mut enc);
        self.last_reported = copied.is_some();
        let forces = self
            .bodies
            .as_mut()
            .and_then(|b| b.record_readback(&ctx, &mut enc, &self.buffers.step));
        drop(profiler);
        ctx.queue.submit([enc.finish()]);
        if let Some(k) = copied {
            self.readbacks.map(k);
        }
        if let (Some(k), Some(b)) = (forces, &mut self.bodies) {
            b.map_readback(k);
        }
        if let Some(t) = &mut self.timer {
            t.read(&ctx);
        }
    }

    /// Records the frame's dispatches; returns the set that then holds the latest state.
    fn record_passes(&self, pass: &mut wgpu::ComputePass<'_>, substeps: u32) -> usize {
        let sh = &self.shared;
        let n = self.n.div_ceil(WG);
        let nb = self.nb.div_ceil(WG);
        let mut c = self.current;
        timing::segment("plan");
        dispatch(pass, &self.plan.begin_frame, sh, None, 1);
        for _ in 0..substeps {
            timing::segment("plan");
            dispatch(pass, &self.plan.plan, sh, None, 1);
            if let Some(b) = &self.bodies {
                timing::segment("bodies");
                b.record_move(pass, sh, &self.sort);
            }
            if let Some(p) = &self.pbf {
                c = self.record_pbf(pass, p, c);
            } else {
                c = self.record_sort(pass, c, false);
                self.record_sph(pass, c);
            }
            let forces = Some(&self.forces.groups[c]);
            timing::segment("forces");
            if (self.params.compute_boundary_forces || self.bodies.is_some()) && self.nb > 0 {
                dispatch(pass, &self.forces.boundary_forces, sh, forces, nb);
            }
            if let Some(b) = &self.bodies {
                timing::segment("bodies");
                b.record_accumulate(pass, sh);
            }
        }
        if self.derived_speed || self.derived_shear {
            c = self.record_sort(pass, c, true);
            timing::segment("derived");
            let density = Some(&self.density.groups[c]);
            dispatch(pass, &self.density.density_for_derived, sh, density, n);
            let derived = if self.derived_shear {
                &self.derived.shear
            } else {
                &self.derived.speed
            };
            dispatch(pass, derived, sh, Some(&self.derived.groups[c]), n);
        }
        c
    }

    /// The substep of the SPH solvers on set `c` (just sorted), up to the boundary forces.
    fn record_sph(&self, pass: &mut wgpu::ComputePass<'_>, c: usize) {
        let sh = &self.shared;
        let n = self.n.div_ceil(WG);
        let density = Some(&self.density.groups[c]);
        let forces = Some(&self.forces.groups[c]);
        let dfsph = Some(&self.dfsph.groups[c]);
        timing::segment("density");
        dispatch(pass, &self.density.density, sh, density, n);
        match self.params.solver {
            SolverKind::Mueller2003 | SolverKind::Wcsph => {
                dispatch(pass, &self.density_error.mode_report, sh, None, 1);
                self.density_error.record(pass, sh, self.n);
                timing::segment("forces");
                dispatch(pass, &self.forces.explicit_forces, sh, forces, n);
                dispatch(pass, &self.forces.integrate, sh, forces, n);
            }
            SolverKind::Dfsph => {
                timing::segment("dfsph");
                dispatch(pass, &self.dfsph.begin_substep, sh, dfsph, n);
                let d = &self.dfsph;
                let divergence = [&d.warm_divergence, &d.kappa_divergence, &d.store_divergence];
                self.record_solve(pass, c, divergence);
                timing::segment("forces");
                dispatch(pass, &self.forces.nonpressure_accel, sh, forces, n);
                dispatch(pass, &self.forces.integrate, sh, forces, n);
                timing::segment("dfsph");
                self.record_solve(
                    pass,
                    c,
                    [&d.warm_density, &d.kappa_density, &d.store_density],
                );
                dispatch(pass, &self.dfsph.pressure, sh, dfsph, n);
            }
            SolverKind::Pbf => unreachable!("pbf records its own substep"),
        }
        timing::segment("forces");
        dispatch(pass, &self.forces.advect, sh, forces, n);
    }

    /// A PBF substep from set `c` (cpu/pbf.rs): predict, sort, the iterations, XSPH,
    /// vorticity confinement, the end. Returns the set it leaves the state in.
    fn record_pbf(&self, pass: &mut wgpu::ComputePass<'_>, p: &PbfPass, c: usize) -> usize {
        let sh = &self.shared;
        let n = self.n.div_ceil(WG);
        timing::segment("pbf");
        dispatch(pass, &p.predict, sh, Some(&p.groups[c]), n);
        let c = self.record_sort(pass, c, false);
        timing::segment("pbf");
        let g = Some(&p.groups[c]);
        let iterations = self.params.pbf_iterations;
        for _ in 0..iterations {
            dispatch(pass, &p.lambda, sh, g, n);
            dispatch(pass, &p.delta, sh, g, n);
            dispatch(pass, &p.apply, sh, g, n);
        }
        // The guard's as many again, armed by the last substep's density error (the
        // density error pass's `pbf_guard`): they launch nothing unless it asked for them.
        if self.params.pbf_guard > 0.0 {
            let (args, at) = (&self.buffers.solve_args, SolveArgs::PARTICLES);
            for _ in 0..iterations {
                dispatch_indirect(pass, &p.lambda, sh, g, args, at);
                dispatch_indirect(pass, &p.delta, sh, g, args, at);
                dispatch_indirect(pass, &p.apply, sh, g, args, at);
            }
        }
        // The report's density error: the mean C_i of the state the iterations leave, from
        // the density pass of the other solvers (ρ, the neighbour count, C_i).
        dispatch(
            pass,
            &self.density.density,
            sh,
            Some(&self.density.groups[c]),
            n,
        );
        dispatch(pass, &self.density_error.mode_report, sh, None, 1);
        self.density_error.record(pass, sh, self.n);
        // XSPH also finds the fastest approach of two neighbours for the next plan (the
        // approach condition; `commit_dt` zeroes it when the pass does not run).
        if self.params.xsph > 0.0 || self.params.pbf_approach > 0.0 {
            dispatch(pass, &p.xsph, sh, g, n);
            dispatch(pass, &p.take_velocity, sh, g, n);
        }
        if self.params.vorticity > 0.0 {
            dispatch(pass, &p.vorticity, sh, g, n);
            dispatch(pass, &p.confine, sh, g, n);
        }
        dispatch(pass, &p.finish, sh, g, n);
        c
    }

    /// The fluid's counting sort from set `c`; `always` sorts even after a plan with no time
    /// left. Returns the set it wrote.
    fn record_sort(&self, pass: &mut wgpu::ComputePass<'_>, c: usize, always: bool) -> usize {
        timing::segment("sort");
        let group = &self.sort.fluid[c];
        self.sort
            .record(pass, &self.shared, group, self.n, self.cells, always);
        1 - c
    }

    /// A DFSPH solve (divergence or density) with its `[warm, kappa, store]` pipelines: the
    /// warm start, the recorded iterations (the estimate and a reserve, dispatched indirectly:
    /// those after convergence launch nothing), the κ sum kept for the next warm start, then
    /// a fresh convergence flag and the next solve armed.
    fn record_solve(
        &self,
        pass: &mut wgpu::ComputePass<'_>,
        c: usize,
        [warm, kappa, store]: [&wgpu::ComputePipeline; 3],
    ) {
        let sh = &self.shared;
        let n = self.n.div_ceil(WG);
        let dfsph = Some(&self.dfsph.groups[c]);
        let warm_start = self.params.warm_start;
        if warm_start {
            dispatch(pass, warm, sh, dfsph, n);
            dispatch(pass, &self.dfsph.update_velocity, sh, dfsph, n);
        }
        let args = &self.buffers.solve_args;
        let particles = SolveArgs::PARTICLES;
        let estimate = self.iterations_estimate;
        for _ in 0..plan::iterations_to_record(estimate, self.iteration_reserve, &self.params) {
            dispatch_indirect(pass, kappa, sh, dfsph, args, particles);
            self.density_error.record_iteration(pass, sh, args);
            let update = &self.dfsph.update_velocity;
            dispatch_indirect(pass, update, sh, dfsph, args, particles);
        }
        if warm_start {
            dispatch(pass, store, sh, dfsph, n);
        }
        self.density_error.record_reset(pass, sh);
    }

    /// Times every following frame's passes on the GPU (timestamps after each dispatch, read
    /// back with a wait per frame: for benchmarks). False where the adapter cannot.
    pub fn time_passes(&mut self, on: bool) -> bool {
        self.timer = if on {
            timing::PassTimer::new(&self.ctx)
        } else {
            None
        };
        self.timer.is_some() || !on
    }

    /// GPU seconds per pass summed over the timed frames, and how many frames.
    pub fn pass_times(&self) -> (u32, Vec<(&'static str, f64)>) {
        self.timer.as_ref().map_or((0, Vec::new()), |t| {
            (t.frames, t.times.iter().map(|(k, v)| (*k, *v)).collect())
        })
    }

    /// The last frame's dispatches per recorded substep (the frame's bookkeeping spread
    /// over its substeps).
    pub fn dispatches_per_substep(&self) -> f64 {
        let (n, k) = self.recorded;
        n as f64 / k.max(1) as f64
    }

    /// Simulated seconds requested so far.
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Bytes of GPU memory per fluid particle (fluid buffers only; the grid and the
    /// boundary are reported separately by [`GpuSolver::memory_bytes`]).
    pub fn bytes_per_particle() -> usize {
        // pos×2, vel×2, scal, accel, aux (vec4) + warm (vec2) + id×2, cell_of, rank (u32)
        // + partials share
        7 * 16 + 8 + 4 * 4
    }

    /// Total bytes of GPU buffers.
    pub fn memory_bytes(&self) -> u64 {
        let n = self.n as u64;
        let nb = self.nb as u64;
        let cells = self.cells as u64;
        n * Self::bytes_per_particle() as u64 + nb * 16 * 3 + cells * 4 * 3
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_beyond_the_adapters_limits_are_refused_with_what_they_need() {
        let small = wgpu::Limits {
            max_storage_buffer_binding_size: 1 << 20,
            ..wgpu::Limits::default()
        };
        assert!(fits_buffers(&small, "tiny", 65_536, 1_000, 1_000).is_ok());
        let e = fits_buffers(&small, "tiny", 65_537, 1_000, 1_000).unwrap_err();
        assert!(
            e.contains("1.0 MiB in one buffer") && e.contains("`tiny` allows 1.0 MiB"),
            "{e}"
        );
        // The grid's cell starts, 4 bytes a cell.
        assert!(fits_buffers(&small, "tiny", 10, 10, 300_000).is_err());
        // The smaller of the binding and the buffer size limits.
        let short = wgpu::Limits {
            max_buffer_size: 1 << 16,
            ..wgpu::Limits::default()
        };
        assert!(fits_buffers(&short, "short", 8_192, 0, 0).is_err());
    }
}
