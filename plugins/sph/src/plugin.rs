//! The `water` effect: scene section, the [`Water`] resource, and the simulate system.
//!
//! Set-up in two stages, as Bevy's `Plugin::build` then `Plugin::finish`: during `build`
//! the [`WaterBuilder`] collects what other plugins put into the water (props' bodies and
//! the water they displace); in `finish` the water is built once, whole. Plugins that size
//! themselves to the water (glow) build theirs in their own `finish`, which runs after.

use crate::backend::{Backend, NewBody, ParticleData, Snapshot, SphBackend, new_backend};
use crate::boundary::{BodyForce, BodyHandle, BodyMotion};
use crate::cpu::{CpuSolver, DerivedFields, StepReport, VelocityInput};
use crate::gpu::GpuSolver;
use crate::params::{SolverKind, SphParams};
use crate::setup::lattice_block;
use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::Bounds;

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

type Displaced = Box<dyn Fn(Vec3) -> bool + Send + Sync>;

/// The water before it exists: its configuration, and the bodies other plugins add to it
/// during set-up. [`WaterBuilder::build`] makes the [`Water`] once, whole.
#[derive(Resource)]
pub struct WaterBuilder {
    config: WaterConfig,
    bodies: Vec<NewBody>,
    displaced: Vec<Displaced>,
}

impl WaterBuilder {
    pub fn new(config: WaterConfig) -> Self {
        WaterBuilder {
            config,
            bodies: Vec::new(),
            displaced: Vec::new(),
        }
    }

    pub fn config(&self) -> &WaterConfig {
        &self.config
    }

    pub fn params(&self) -> &SphParams {
        &self.config.params
    }

    /// Adds rigid bodies (props) sampled by boundary particles, and removes the fluid
    /// particles for which `displaced` is true: the water a prop is spawned into, which the
    /// boundary would otherwise expel in a single substep. They move with
    /// [`Water::set_body_motion`] and feel [`Water::body_forces`]. Returns their handles
    /// and how many of the initial particles `displaced` removes.
    pub fn add_bodies(
        &mut self,
        bodies: Vec<NewBody>,
        displaced: impl Fn(Vec3) -> bool + Send + Sync + 'static,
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
        let first = self.bodies.len() as u32;
        let handles = (first..first + bodies.len() as u32)
            .map(BodyHandle)
            .collect();
        let removed = self
            .config
            .particles()
            .0
            .into_iter()
            .filter(|p| displaced(*p))
            .count();
        self.bodies.extend(bodies);
        self.displaced.push(Box::new(displaced));
        Ok((handles, removed))
    }

    /// The water, and how many particles the bodies displaced. `gpu` is needed for the GPU
    /// backend only.
    pub fn build(self, tank: &Tank, gpu: Option<&GpuContext>) -> Result<(Water, usize), String> {
        let (pos, vel) = self.config.particles();
        let total = pos.len();
        let (pos, vel): (Vec<Vec3>, Vec<Vec3>) = pos
            .into_iter()
            .zip(vel)
            .filter(|(p, _)| !self.displaced.iter().any(|d| d(*p)))
            .unzip();
        let removed = total - pos.len();
        let backend = new_backend(
            self.config.backend,
            gpu,
            self.config.params.clone(),
            *tank,
            &pos,
            &vel,
            &self.bodies,
        )?;
        Ok((
            Water {
                backend,
                config: self.config,
                report: StepReport::default(),
            },
            removed,
        ))
    }
}

/// The water: its backend and what the last frame did.
#[derive(Resource)]
pub struct Water {
    backend: Box<dyn SphBackend>,
    pub config: WaterConfig,
    /// The last frame's step report.
    pub report: StepReport,
}

impl Water {
    /// Water of `config` without bodies (see [`WaterBuilder`] for those). `gpu` is needed
    /// for the GPU backend only.
    pub fn new(config: WaterConfig, tank: &Tank, gpu: Option<&GpuContext>) -> Result<Self, String> {
        Ok(WaterBuilder::new(config).build(tank, gpu)?.0)
    }

    pub fn len(&self) -> usize {
        self.backend.len()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    pub fn backend(&self) -> Backend {
        self.config.backend
    }

    /// The backend, for what the water's own API does not cover (benchmarks, tests).
    pub fn solver(&self) -> &dyn SphBackend {
        self.backend.as_ref()
    }

    pub fn solver_mut(&mut self) -> &mut dyn SphBackend {
        self.backend.as_mut()
    }

    pub fn particles(&self) -> ParticleData<'_> {
        self.backend.particles()
    }

    /// The particle state copied out (GPU: one blocking readback).
    pub fn snapshot(&self) -> Snapshot {
        self.backend.snapshot()
    }

    /// Forcing for the next frame (the hand, a stirrer); replaces the previous set. In an
    /// app the water system sets it each frame from every [`VelocityInput`] message.
    pub fn set_velocity_inputs(&mut self, inputs: &[VelocityInput]) {
        self.backend.set_velocity_inputs(inputs);
    }

    /// The body's motion over the coming frame (pose now, constant velocities).
    pub fn set_body_motion(&mut self, body: BodyHandle, motion: BodyMotion) {
        self.backend.set_body_motion(body, motion);
    }

    /// The fluid's mean force and torque on each body over the last frame (GPU: a readback).
    pub fn body_forces(&mut self) -> Vec<BodyForce> {
        self.backend.body_forces()
    }

    /// Asks for per-particle derived fields (speed, shear rate) for consumers such as the
    /// glow. Nothing is computed for fields nobody asked for.
    pub fn request_derived(&mut self, derived: DerivedFields) {
        self.backend.set_derived(derived);
    }

    /// Advances by `frame_dt` simulated seconds in adaptive substeps.
    pub fn advance(&mut self, frame_dt: f32) -> StepReport {
        let report = self.backend.advance(frame_dt);
        self.report = report;
        report
    }

    /// The CPU solver, when that is the backend (tests, benchmarks).
    pub fn cpu(&self) -> Option<&CpuSolver> {
        self.backend.as_cpu()
    }

    /// The GPU solver, when that is the backend.
    pub fn gpu(&self) -> Option<&GpuSolver> {
        self.backend.as_gpu()
    }

    pub fn gpu_mut(&mut self) -> Option<&mut GpuSolver> {
        self.backend.as_gpu_mut()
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
        noctiluca_signals::register(app);
        if self.config.backend == Backend::Gpu
            && let Err(e) = GpuContext::require(app)
        {
            return startup_error(app, format!("water: {e}"));
        }
        app.insert_resource(WaterBuilder::new(self.config.clone()))
            .add_systems(
                Frame,
                step_water.in_set(WaterSet::Step).in_set(Phase::Simulate),
            );
    }

    /// Builds the water once, with every body the other plugins added during `build`.
    fn finish(&self, app: &mut App) {
        let Some(builder) = app.world_mut().remove_resource::<WaterBuilder>() else {
            return; // the build failed and said so
        };
        let tank = *app.world().resource::<Tank>();
        let gpu = app.world().get_resource::<GpuContext>().cloned();
        match builder.build(&tank, gpu.as_ref()) {
            Ok((water, removed)) => {
                if removed > 0 {
                    tracing::info!("water: {removed} particles displaced by bodies at set-up");
                }
                app.insert_resource(water);
            }
            Err(e) => startup_error(app, format!("water: {e}")),
        }
    }
}

fn step_water(
    mut water: ResMut<Water>,
    mut inputs: MessageReader<VelocityInput>,
    mut scratch: Local<Vec<VelocityInput>>,
    clock: Res<SimClock>,
    mut diag: ResMut<Diagnostics>,
) {
    // Every producer's inputs of this frame, drained whether or not the clock moves.
    scratch.clear();
    scratch.extend(inputs.read().copied());
    water.set_velocity_inputs(&scratch);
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
