//! The water's surface: one trait, [`SphBackend`], that the CPU reference and the GPU
//! solver both implement, and [`new_backend`], the one place that chooses between them.
//!
//! Everything outside the solvers (the `water` effect, the tests, the benchmarks and the
//! accuracy report) steps, forces and reads the water through this trait, so a behaviour
//! is written once and holds on both backends.

use crate::boundary::{BodyForces, BodyHandle, BodyMotion};
use crate::budget::Accuracy;
use crate::cpu::{CpuSolver, DerivedFields, StepReport, VelocityInput};
use crate::gpu::GpuSolver;
use crate::params::{SphParams, Tank};
use glam::{Vec3, Vec4};
use noctiluca_engine::gpu::GpuContext;
use noctiluca_engine::wgpu;

/// Which backend steps the water.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// rayon on the CPU: the reference the GPU backend is tested against.
    Cpu,
    /// wgpu compute (WGSL in `shaders/`).
    Gpu,
}

impl Backend {
    pub const ALL: [Backend; 2] = [Backend::Cpu, Backend::Gpu];

    pub fn as_str(self) -> &'static str {
        match self {
            Backend::Cpu => "cpu",
            Backend::Gpu => "gpu",
        }
    }
}

/// Particle state for consumers (render, glow), where the backend keeps it.
pub enum ParticleData<'a> {
    Cpu {
        positions: &'a [Vec4],
        velocities: &'a [Vec4],
        /// kg/m³, of the last density pass.
        densities: &'a [f32],
        /// Original particle index of each slot (slots change with every re-sort).
        ids: &'a [u32],
        /// Shear rate γ̇ (1/s) per slot, if requested with [`SphBackend::set_derived`].
        shear_rate: &'a [f32],
    },
    Gpu {
        /// `array<vec4<f32>>`, xyz in metres.
        positions: &'a wgpu::Buffer,
        /// `array<vec4<f32>>`, xyz in m/s.
        velocities: &'a wgpu::Buffer,
        /// `array<vec4<f32>>`: x ρ (kg/m³), y p (Pa), z p/ρ², w α.
        scalars: &'a wgpu::Buffer,
        /// `array<u32>`: original particle index of each slot.
        ids: &'a wgpu::Buffer,
        /// `array<vec4<f32>>`: z speed, w shear rate (1/s), if requested.
        aux: &'a wgpu::Buffer,
    },
}

/// Per-particle state copied out, in slot order (blocking readbacks on the GPU).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Snapshot {
    pub positions: Vec<Vec4>,
    pub velocities: Vec<Vec4>,
    /// kg/m³, of the last density pass.
    pub densities: Vec<f32>,
    /// Pa, of the last pressure evaluation.
    pub pressures: Vec<f32>,
    /// Original particle index of each slot.
    pub ids: Vec<u32>,
}

/// A rigid body for the water: boundary particles in the body frame, their masses ψ
/// (Akinci eq. 4) and the motion over the first frame.
#[derive(Clone, Debug)]
pub struct NewBody {
    pub points: Vec<Vec3>,
    pub psi: Vec<f32>,
    pub motion: BodyMotion,
}

/// What steps the water: the CPU reference or the GPU solver.
///
/// Timing differs in one way only: the GPU records work and returns without waiting, so
/// [`SphBackend::advance`] reports the last frame whose readback has arrived (a frame late)
/// and [`SphBackend::sync`] waits for everything submitted. On the CPU both are immediate.
pub trait SphBackend: Send + Sync + 'static {
    fn kind(&self) -> Backend;
    /// Fluid particles.
    fn len(&self) -> usize;
    fn is_empty(&self) -> bool {
        self.len() == 0
    }
    fn params(&self) -> &SphParams;
    fn tank(&self) -> &Tank;
    /// Simulated seconds so far (GPU: requested so far).
    fn time(&self) -> f64;

    /// One substep of exactly `dt` seconds (GPU: recorded and submitted, not waited for).
    fn step(&mut self, dt: f32);
    /// Advances by `frame_dt` in adaptive substeps; see the trait's note on timing.
    fn advance(&mut self, frame_dt: f32) -> StepReport;
    /// As [`Self::advance`], for a part of a frame that later calls go on with (the engine
    /// runs the water once per fixed step where props are coupled to it): the derived
    /// fields, which describe a frame's end, are left to the call that ends it (on the CPU
    /// the flow statistics too; the GPU's reports, a frame late, carry them from every
    /// part).
    fn advance_part(&mut self, dt: f32) -> StepReport;
    /// Waits for submitted work; the report of the last frame.
    fn sync(&mut self) -> StepReport;

    /// Forcing for the coming substeps (replaces the previous set; `&[]` clears).
    fn set_velocity_inputs(&mut self, inputs: &[VelocityInput]);
    /// Derived fields to compute at the end of each frame (none unless asked for).
    fn set_derived(&mut self, derived: DerivedFields);
    /// Flow statistics in each frame's report (GPU: reduced on the GPU, no readback).
    fn set_flow_stats(&mut self, on: bool);
    /// The accuracy the frame budget affords (CFL number, PBF iterations, DFSPH tolerance),
    /// from the next frame on (budget.rs).
    fn set_accuracy(&mut self, accuracy: Accuracy);
    /// The forces a running scene may change (gravity, viscosity, XSPH), from the next
    /// substep on; the other fields of `params` are ignored.
    fn set_forces(&mut self, params: &crate::SphParams);
    /// A body's motion over the coming `advance` call (pose now, constant velocities).
    fn set_body_motion(&mut self, body: BodyHandle, motion: BodyMotion);
    /// The fluid's mean force and torque on each body over the last `advance` (or
    /// `advance_part`, or `step`) call, and the fastest particle at its end (GPU: a
    /// readback).
    fn body_forces(&mut self) -> BodyForces;
    /// The fluid's total force on the tank walls and bodies after the last substep (N). The
    /// walls' part needs `SphParams::compute_boundary_forces` (on both backends).
    fn boundary_force(&self) -> Vec3;

    /// Where the particle state lives, for passes that read it in place.
    fn particles(&self) -> ParticleData<'_>;
    /// The particle state copied out (GPU: one submission, one wait).
    fn snapshot(&self) -> Snapshot;

    /// The CPU solver, when this is it (tests and benchmarks that look inside).
    fn as_cpu(&self) -> Option<&CpuSolver> {
        None
    }
    /// The GPU solver, when this is it (its device, its buffers, its timings).
    fn as_gpu(&self) -> Option<&GpuSolver> {
        None
    }
    fn as_gpu_mut(&mut self) -> Option<&mut GpuSolver> {
        None
    }
}

/// A backend of `kind` for fluid particles at `positions` with `velocities`, and `bodies`
/// (handles in order: the first body is `BodyHandle(0)`). The CPU solver is the set-up
/// path of both backends: the GPU solver starts from its state. `gpu` is needed for the GPU
/// backend only.
pub fn new_backend(
    kind: Backend,
    gpu: Option<&GpuContext>,
    params: SphParams,
    tank: Tank,
    positions: &[Vec3],
    velocities: &[Vec3],
    bodies: &[NewBody],
) -> Result<Box<dyn SphBackend>, String> {
    for (i, b) in bodies.iter().enumerate() {
        if b.points.len() != b.psi.len() {
            return Err(format!(
                "body {i}: {} points but {} masses",
                b.points.len(),
                b.psi.len()
            ));
        }
    }
    let mut cpu = CpuSolver::new(params, tank, positions, velocities)?;
    for b in bodies {
        cpu.add_body(&b.points, &b.psi, b.motion);
    }
    Ok(match kind {
        Backend::Cpu => Box::new(cpu),
        Backend::Gpu => {
            let ctx = gpu.ok_or("the GPU backend needs a GPU context")?;
            Box::new(GpuSolver::from_cpu(ctx, &cpu)?)
        }
    })
}

impl SphBackend for CpuSolver {
    fn kind(&self) -> Backend {
        Backend::Cpu
    }
    fn len(&self) -> usize {
        CpuSolver::len(self)
    }
    fn params(&self) -> &SphParams {
        CpuSolver::params(self)
    }
    fn tank(&self) -> &Tank {
        CpuSolver::tank(self)
    }
    fn time(&self) -> f64 {
        CpuSolver::time(self)
    }
    fn step(&mut self, dt: f32) {
        CpuSolver::step(self, dt)
    }
    fn advance(&mut self, frame_dt: f32) -> StepReport {
        CpuSolver::advance(self, frame_dt)
    }
    fn advance_part(&mut self, dt: f32) -> StepReport {
        CpuSolver::advance_part(self, dt)
    }
    fn sync(&mut self) -> StepReport {
        self.last_report()
    }
    fn set_velocity_inputs(&mut self, inputs: &[VelocityInput]) {
        CpuSolver::set_velocity_inputs(self, inputs)
    }
    fn set_derived(&mut self, derived: DerivedFields) {
        CpuSolver::set_derived(self, derived)
    }
    fn set_flow_stats(&mut self, on: bool) {
        CpuSolver::set_flow_stats(self, on)
    }
    fn set_accuracy(&mut self, accuracy: Accuracy) {
        CpuSolver::set_accuracy(self, accuracy)
    }
    fn set_forces(&mut self, params: &crate::SphParams) {
        CpuSolver::set_forces(self, params)
    }
    fn set_body_motion(&mut self, body: BodyHandle, motion: BodyMotion) {
        CpuSolver::set_body_motion(self, body, motion)
    }
    fn body_forces(&mut self) -> BodyForces {
        CpuSolver::body_forces(self)
    }
    fn boundary_force(&self) -> Vec3 {
        self.boundary().total_force()
    }
    fn particles(&self) -> ParticleData<'_> {
        ParticleData::Cpu {
            positions: self.positions(),
            velocities: self.velocities(),
            densities: self.densities(),
            ids: self.particle_ids(),
            shear_rate: self.shear_rate(),
        }
    }
    fn snapshot(&self) -> Snapshot {
        Snapshot {
            positions: self.positions().to_vec(),
            velocities: self.velocities().to_vec(),
            densities: self.densities().to_vec(),
            pressures: self.pressures().to_vec(),
            ids: self.particle_ids().to_vec(),
        }
    }
    fn as_cpu(&self) -> Option<&CpuSolver> {
        Some(self)
    }
}

impl SphBackend for GpuSolver {
    fn kind(&self) -> Backend {
        Backend::Gpu
    }
    fn len(&self) -> usize {
        GpuSolver::len(self)
    }
    fn params(&self) -> &SphParams {
        GpuSolver::params(self)
    }
    fn tank(&self) -> &Tank {
        GpuSolver::tank(self)
    }
    fn time(&self) -> f64 {
        GpuSolver::time(self)
    }
    fn step(&mut self, dt: f32) {
        GpuSolver::step(self, dt)
    }
    fn advance(&mut self, frame_dt: f32) -> StepReport {
        GpuSolver::advance(self, frame_dt)
    }
    fn advance_part(&mut self, dt: f32) -> StepReport {
        GpuSolver::advance_part(self, dt)
    }
    fn sync(&mut self) -> StepReport {
        GpuSolver::sync(self)
    }
    fn set_velocity_inputs(&mut self, inputs: &[VelocityInput]) {
        GpuSolver::set_velocity_inputs(self, inputs)
    }
    fn set_derived(&mut self, derived: DerivedFields) {
        GpuSolver::set_derived(self, derived)
    }
    fn set_flow_stats(&mut self, on: bool) {
        GpuSolver::set_flow_stats(self, on)
    }
    fn set_accuracy(&mut self, accuracy: Accuracy) {
        GpuSolver::set_accuracy(self, accuracy)
    }
    fn set_forces(&mut self, params: &crate::SphParams) {
        GpuSolver::set_forces(self, params)
    }
    fn set_body_motion(&mut self, body: BodyHandle, motion: BodyMotion) {
        GpuSolver::set_body_motion(self, body, motion)
    }
    fn body_forces(&mut self) -> BodyForces {
        GpuSolver::body_forces(self)
    }
    fn boundary_force(&self) -> Vec3 {
        self.read_boundary_forces()
            .iter()
            .map(|f| f.truncate())
            .sum()
    }
    fn particles(&self) -> ParticleData<'_> {
        ParticleData::Gpu {
            positions: self.positions_buffer(),
            velocities: self.velocities_buffer(),
            scalars: self.scalars_buffer(),
            ids: self.ids_buffer(),
            aux: self.aux_buffer(),
        }
    }
    fn snapshot(&self) -> Snapshot {
        let n = self.len() as u64;
        if n == 0 {
            return Snapshot::default();
        }
        let r = self.context().read_buffers(&[
            (self.positions_buffer(), n * 16),
            (self.velocities_buffer(), n * 16),
            (self.scalars_buffer(), n * 16),
            (self.ids_buffer(), n * 4),
        ]);
        // (Byte vectors carry no alignment guarantee: copy, don't cast in place.)
        let scalars: Vec<Vec4> = bytemuck::pod_collect_to_vec(&r[2]);
        Snapshot {
            positions: bytemuck::pod_collect_to_vec(&r[0]),
            velocities: bytemuck::pod_collect_to_vec(&r[1]),
            densities: scalars.iter().map(|s| s.x).collect(),
            pressures: scalars.iter().map(|s| s.y).collect(),
            ids: bytemuck::pod_collect_to_vec(&r[3]),
        }
    }
    fn as_gpu(&self) -> Option<&GpuSolver> {
        Some(self)
    }
    fn as_gpu_mut(&mut self) -> Option<&mut GpuSolver> {
        Some(self)
    }
}
