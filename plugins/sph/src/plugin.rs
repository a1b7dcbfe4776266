//! The `water` effect: scene section, the [`Water`] resource, and the simulate system.

use crate::boundary::{BodyForce, BodyHandle, BodyMotion};
use crate::cpu::{CpuSolver, DerivedFields, StepReport, VelocityInput};
use crate::gpu::GpuSolver;
use crate::params::{SolverKind, SphParams};
use crate::setup::lattice_block;
use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::Bounds;
use noctiluca_engine::wgpu;

/// Which backend steps the water.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Backend {
    /// rayon on the CPU: the reference the GPU backend is tested against.
    Cpu,
    /// wgpu compute (WGSL in `shaders/`).
    Gpu,
}

/// A box of water at the start, filled on the particle lattice.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FluidBlock {
    pub min: Vec3,
    pub max: Vec3,
    pub velocity: Vec3,
}

#[derive(Clone, Debug, PartialEq)]
pub struct WaterConfig {
    pub backend: Backend,
    pub params: SphParams,
    pub blocks: Vec<FluidBlock>,
}

impl WaterConfig {
    /// Initial particle positions and velocities of all blocks.
    pub fn particles(&self) -> (Vec<Vec3>, Vec<Vec3>) {
        let s = self.params.spacing;
        let mut pos = Vec::new();
        let mut vel = Vec::new();
        for b in &self.blocks {
            let pts = lattice_block(b.min, b.max, s, 0.5 * s);
            vel.extend(std::iter::repeat_n(b.velocity, pts.len()));
            pos.extend(pts);
        }
        (pos, vel)
    }
}

/// Particle state for consumers (render, glow): where it lives depends on the backend.
pub enum ParticleData<'a> {
    Cpu {
        positions: &'a [Vec4],
        velocities: &'a [Vec4],
        /// kg/m³, of the last density pass.
        densities: &'a [f32],
        /// Original particle index of each slot (slots change with every re-sort).
        ids: &'a [u32],
        /// Shear rate γ̇ (1/s) per slot, if requested with [`Water::request_derived`].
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

enum Solver {
    Cpu(Box<CpuSolver>),
    Gpu(Box<GpuSolver>),
}

/// The water: its solver and what the last frame did.
#[derive(Resource)]
pub struct Water {
    solver: Solver,
    pub config: WaterConfig,
    /// The last frame's step report.
    pub report: StepReport,
    inputs: Vec<VelocityInput>,
    /// Every body added so far (to rebuild the solver when more are added).
    bodies: Vec<NewBody>,
    /// Derived fields last requested (kept across rebuilds).
    derived: DerivedFields,
}

/// A rigid body for [`Water::add_bodies`]: boundary particles in the body frame, their
/// masses ψ (Akinci eq. 4) and the motion over the first frame.
#[derive(Clone, Debug)]
pub struct NewBody {
    pub points: Vec<Vec3>,
    pub psi: Vec<f32>,
    pub motion: BodyMotion,
}

impl Water {
    /// `gpu` is needed for the GPU backend only.
    pub fn new(config: WaterConfig, tank: &Tank, gpu: Option<&GpuContext>) -> Result<Self, String> {
        let (pos, vel) = config.particles();
        let solver = match config.backend {
            Backend::Cpu => Solver::Cpu(Box::new(CpuSolver::new(
                config.params.clone(),
                *tank,
                &pos,
                &vel,
            )?)),
            Backend::Gpu => {
                let ctx = gpu.ok_or("the GPU backend needs a GPU context")?;
                Solver::Gpu(Box::new(GpuSolver::new(
                    ctx,
                    config.params.clone(),
                    *tank,
                    &pos,
                    &vel,
                )?))
            }
        };
        Ok(Water {
            solver,
            config,
            report: StepReport::default(),
            inputs: Vec::new(),
            bodies: Vec::new(),
            derived: DerivedFields::default(),
        })
    }

    pub fn len(&self) -> usize {
        match &self.solver {
            Solver::Cpu(s) => s.len(),
            Solver::Gpu(s) => s.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn backend(&self) -> Backend {
        self.config.backend
    }

    pub fn particles(&self) -> ParticleData<'_> {
        match &self.solver {
            Solver::Cpu(s) => ParticleData::Cpu {
                positions: s.positions(),
                velocities: s.velocities(),
                densities: s.densities(),
                ids: s.particle_ids(),
                shear_rate: s.shear_rate(),
            },
            Solver::Gpu(s) => ParticleData::Gpu {
                positions: s.positions_buffer(),
                velocities: s.velocities_buffer(),
                scalars: s.scalars_buffer(),
                ids: s.ids_buffer(),
                aux: s.aux_buffer(),
            },
        }
    }

    /// Forcing for the next frame (the hand, a stirrer); replaces the previous set.
    pub fn set_velocity_inputs(&mut self, inputs: &[VelocityInput]) {
        self.inputs.clear();
        self.inputs.extend_from_slice(inputs);
    }

    /// Adds a rigid body (a prop) whose surface or volume is sampled by boundary particles at
    /// `local_points` (body frame) with masses `psi`; it moves with [`Water::set_body_motion`]
    /// every substep and the fluid's force on it is [`Water::body_forces`]. Set-up time only
    /// (see [`Water::add_bodies`]).
    pub fn add_body(
        &mut self,
        local_points: &[Vec3],
        psi: &[f32],
        motion: BodyMotion,
    ) -> Result<BodyHandle, String> {
        let body = NewBody {
            points: local_points.to_vec(),
            psi: psi.to_vec(),
            motion,
        };
        let (handles, _) = self.add_bodies(vec![body], |_| false)?;
        Ok(handles[0])
    }

    /// Adds rigid bodies, first removing the fluid particles for which `displaced` is true:
    /// the water a prop is spawned into, which the boundary would otherwise expel in a
    /// single substep. Returns the bodies' handles and how many particles were removed.
    /// Set-up time only: the solver is rebuilt from the current state (particle slots and
    /// ids start afresh, so consumers sized by [`Water::len`] must follow it).
    pub fn add_bodies(
        &mut self,
        bodies: Vec<NewBody>,
        displaced: impl Fn(Vec3) -> bool,
    ) -> Result<(Vec<BodyHandle>, usize), String> {
        for (i, b) in bodies.iter().enumerate() {
            if b.points.len() != b.psi.len() {
                return Err(format!(
                    "body {i}: {} points but {} masses",
                    b.points.len(),
                    b.psi.len()
                ));
            }
        }
        let p3 = |v: &[Vec4]| v.iter().map(|x| x.truncate()).collect::<Vec<_>>();
        let (pos, vel, tank) = match &self.solver {
            Solver::Cpu(s) => (p3(s.positions()), p3(s.velocities()), *s.tank()),
            Solver::Gpu(g) => (p3(&g.read_positions()), p3(&g.read_velocities()), *g.tank()),
        };
        let (pos, vel): (Vec<Vec3>, Vec<Vec3>) = pos
            .into_iter()
            .zip(vel)
            .filter(|(p, _)| !displaced(*p))
            .unzip();
        let removed = self.len() - pos.len();
        let mut cpu = CpuSolver::new(self.config.params.clone(), tank, &pos, &vel)?;
        for b in &self.bodies {
            cpu.add_body(&b.points, &b.psi, b.motion);
        }
        let handles: Vec<BodyHandle> = bodies
            .iter()
            .map(|b| cpu.add_body(&b.points, &b.psi, b.motion))
            .collect();
        cpu.set_derived(self.derived);
        self.solver = match &self.solver {
            Solver::Cpu(_) => Solver::Cpu(Box::new(cpu)),
            Solver::Gpu(g) => {
                let ctx = g.context().clone();
                let mut gpu = GpuSolver::from_cpu(&ctx, &cpu)?;
                gpu.set_derived(self.derived);
                Solver::Gpu(Box::new(gpu))
            }
        };
        self.bodies.extend(bodies);
        Ok((handles, removed))
    }

    /// The body's motion over the coming frame (pose now, constant velocities).
    pub fn set_body_motion(&mut self, body: BodyHandle, motion: BodyMotion) {
        if let Some(b) = self.bodies.get_mut(body.0 as usize) {
            b.motion = motion;
        }
        match &mut self.solver {
            Solver::Cpu(s) => s.set_body_motion(body, motion),
            Solver::Gpu(s) => s.set_body_motion(body, motion),
        }
    }

    /// The fluid's mean force and torque on each body over the last frame (GPU: a readback).
    pub fn body_forces(&mut self) -> Vec<BodyForce> {
        match &mut self.solver {
            Solver::Cpu(s) => s.body_forces(),
            Solver::Gpu(s) => s.body_forces(),
        }
    }

    /// Asks for per-particle derived fields (speed, shear rate) for consumers such as the
    /// glow. Nothing is computed for fields nobody asked for.
    pub fn request_derived(&mut self, derived: DerivedFields) {
        self.derived = derived;
        match &mut self.solver {
            Solver::Cpu(s) => s.set_derived(derived),
            Solver::Gpu(s) => s.set_derived(derived),
        }
    }

    /// Advances by `frame_dt` simulated seconds in adaptive substeps.
    pub fn advance(&mut self, frame_dt: f32) -> StepReport {
        let report = match &mut self.solver {
            Solver::Cpu(s) => {
                s.set_velocity_inputs(&self.inputs);
                s.advance(frame_dt)
            }
            Solver::Gpu(s) => {
                s.set_velocity_inputs(&self.inputs);
                s.advance(frame_dt)
            }
        };
        self.report = report;
        report
    }

    /// The CPU solver, when that is the backend (tests, benchmarks).
    pub fn cpu(&self) -> Option<&CpuSolver> {
        match &self.solver {
            Solver::Cpu(s) => Some(s),
            Solver::Gpu(_) => None,
        }
    }

    /// The GPU solver, when that is the backend.
    pub fn gpu(&self) -> Option<&GpuSolver> {
        match &self.solver {
            Solver::Gpu(s) => Some(s),
            Solver::Cpu(_) => None,
        }
    }

    pub fn gpu_mut(&mut self) -> Option<&mut GpuSolver> {
        match &mut self.solver {
            Solver::Gpu(s) => Some(s),
            Solver::Cpu(_) => None,
        }
    }
}

/// System sets of the water plugin.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum WaterSet {
    /// Advances the fluid by the frame's simulated time.
    Step,
}

/// The `water` effect.
pub struct SphPlugin {
    pub config: WaterConfig,
}

const SOLVERS: &[(&str, SolverKind)] = &[
    ("mueller2003", SolverKind::Mueller2003),
    ("wcsph", SolverKind::Wcsph),
    ("dfsph", SolverKind::Dfsph),
];

/// Beyond this a scene is almost surely a typo (a spacing in mm for a tank in m).
pub const MAX_PARTICLES: u64 = 4_000_000;

impl Effect for SphPlugin {
    const NAME: &'static str = "water";
    const SUMMARY: &'static str = "SPH water in the tank (GPU or CPU backend)";

    fn from_scene(scene: &SceneCommon, r: &SectionReader) -> Self {
        let d = SphParams::default();
        let backend = r.choice(
            "backend",
            Backend::Cpu,
            &[("cpu", Backend::Cpu), ("gpu", Backend::Gpu)],
        );
        let solver = r.choice("solver", d.solver, SOLVERS);
        let params = SphParams {
            solver,
            spacing: r.f32("spacing", d.spacing, Bounds::above_to(0.0, 1.0)),
            rest_density: r.f32("rest_density", d.rest_density, Bounds::between(1.0, 1e5)),
            kinematic_viscosity: r.f32(
                "kinematic_viscosity",
                d.kinematic_viscosity,
                Bounds::between(0.0, 10.0),
            ),
            boundary_viscosity: r.f32(
                "boundary_viscosity",
                d.boundary_viscosity,
                Bounds::between(0.0, 10.0),
            ),
            gravity: r.vec3("gravity", d.gravity, Bounds::between(-1000.0, 1000.0)),
            stiffness: r.f32("stiffness", d.stiffness, Bounds::above_to(0.0, 1e9)),
            tait_gamma: r.f32("tait_gamma", d.tait_gamma, Bounds::between(1.0, 10.0)),
            speed_of_sound: r.f32(
                "speed_of_sound",
                d.speed_of_sound,
                Bounds::between(0.0, 1e5),
            ),
            cfl_factor: r.f32("cfl", d.cfl_factor, Bounds::above_to(0.0, 1.0)),
            viscous_dt_factor: r.f32(
                "viscous_dt_factor",
                d.viscous_dt_factor,
                Bounds::above_to(0.0, 1.0),
            ),
            force_dt_factor: r.f32(
                "force_dt_factor",
                d.force_dt_factor,
                Bounds::above_to(0.0, 1.0),
            ),
            dt_max: r.f32("dt_max", d.dt_max, Bounds::above_to(0.0, 1.0)),
            max_substeps_per_frame: r.u32("max_substeps", d.max_substeps_per_frame, 1, 100_000),
            density_tolerance: r.f32(
                "density_tolerance",
                d.density_tolerance,
                Bounds::above_to(0.0, 0.5),
            ),
            max_iterations: r.u32("max_iterations", d.max_iterations, 1, 10_000),
            min_iterations: r.u32("min_iterations", d.min_iterations, 0, 10_000),
            ..d
        };
        let tank = scene.tank;
        let mut blocks = Vec::new();
        for b in r.tables("block") {
            let block = FluidBlock {
                min: b.vec3("min", tank.min, Bounds::ANY),
                max: b.vec3("max", tank.max, Bounds::ANY),
                velocity: b.vec3("velocity", Vec3::ZERO, Bounds::between(-100.0, 100.0)),
            };
            if !tank.contains(block.min) || !tank.contains(block.max) {
                b.error(
                    "max",
                    format!(
                        "block [{}, {}] is not inside the tank [{}, {}]",
                        block.min, block.max, tank.min, tank.max
                    ),
                );
            } else if !block.max.cmpgt(block.min).all() {
                b.error(
                    "max",
                    format!(
                        "block max {} must exceed min {} on every axis",
                        block.max, block.min
                    ),
                );
            }
            b.finish();
            blocks.push(block);
        }
        if !r.contains("block") {
            // Default: water fills the bottom 40 % of the tank.
            let mut max = tank.max;
            max.y = tank.min.y + 0.4 * tank.size().y;
            blocks.push(FluidBlock {
                min: tank.min,
                max,
                velocity: Vec3::ZERO,
            });
        }
        let config = WaterConfig {
            backend,
            params,
            blocks,
        };
        let estimate: f64 = config
            .blocks
            .iter()
            .map(|b| {
                let n = ((b.max - b.min) / config.params.spacing).max(Vec3::ZERO);
                (n.x as f64 + 1.0) * (n.y as f64 + 1.0) * (n.z as f64 + 1.0)
            })
            .sum();
        if estimate > MAX_PARTICLES as f64 {
            r.error(
                "spacing",
                format!(
                    "spacing {} m gives about {:.0} particles; at most {MAX_PARTICLES} are allowed (use a larger spacing)",
                    config.params.spacing, estimate
                ),
            );
        }
        if let Err(e) = config.params.validate() {
            r.error("solver", e);
        } else {
            let height = config
                .blocks
                .iter()
                .map(|b| b.max.y - tank.min.y)
                .fold(0.0, f32::max);
            for (field, why) in config.params.stability_warnings(height) {
                r.warn(field, why);
            }
        }
        SphPlugin { config }
    }
}

impl Plugin for SphPlugin {
    fn build(&self, app: &mut App) {
        let tank = *app.world().resource::<Tank>();
        let gpu = match self.config.backend {
            Backend::Cpu => None,
            Backend::Gpu => match GpuContext::require(app) {
                Ok(ctx) => Some(ctx),
                Err(e) => return startup_error(app, format!("water: {e}")),
            },
        };
        match Water::new(self.config.clone(), &tank, gpu.as_ref()) {
            Ok(water) => {
                app.insert_resource(water).add_systems(
                    Frame,
                    step_water.in_set(WaterSet::Step).in_set(Phase::Simulate),
                );
            }
            Err(e) => startup_error(app, format!("water: {e}")),
        }
    }
}

fn step_water(mut water: ResMut<Water>, clock: Res<SimClock>, mut diag: ResMut<Diagnostics>) {
    let frame_dt = clock.frame_dt() as f32;
    if frame_dt <= 0.0 {
        return;
    }
    let r = water.advance(frame_dt);
    diag.record("water.substeps", r.substeps as f64);
    diag.record("water.dt_min_s", r.dt_min as f64);
    diag.record("water.dt_max_s", r.dt_max as f64);
    diag.record("water.density_error", r.max_density_error as f64);
    diag.record("water.v_max_m_per_s", r.v_max as f64);
    if r.iterations > 0 {
        diag.record("water.solver_iterations", r.iterations as f64);
    }
    if r.capped {
        diag.record("water.capped_frames", 1.0);
    }
    diag.set_count("particles", water.len() as u64);
}
