//! The `water` effect: scene section, the [`Water`] resource, and the simulate system.
//!
//! Set-up in two stages, as Bevy's `Plugin::build` then `Plugin::finish`: during `build`
//! the [`WaterBuilder`] collects what other plugins put into the water (props' bodies and
//! the water they displace); in `finish` the water is built once, whole. Plugins that size
//! themselves to the water (glow) build theirs in their own `finish`, which runs after.

use crate::backend::{Backend, NewBody, ParticleData, Snapshot, SphBackend, new_backend};
use crate::boundary::{BodyForces, BodyHandle, BodyMotion};
use crate::budget::{Change, FrameBudget};
use crate::cpu::{CpuSolver, DerivedFields, StepReport, VelocityInput};
use crate::gpu::GpuSolver;
use crate::params::{FrameSubsteps, SolverKind, SphParams};
use crate::setup::lattice_block;
use noctiluca_engine::key;
use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::Bounds;
use noctiluca_engine::scene::schema::{self, Key, KeyDoc};
use noctiluca_signals::{LiveKeys, ParameterOutcome, SetParameter};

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
    /// The share of the wall time the water may take in a window or with `--realtime`
    /// before it gives up accuracy within the stable limits (budget.rs); 0 = never.
    pub realtime_share: f32,
}

impl Default for WaterConfig {
    /// The CPU reference backend, default parameters, no blocks.
    fn default() -> Self {
        WaterConfig {
            backend: Backend::Cpu,
            params: SphParams::default(),
            blocks: Vec::new(),
            realtime_share: 0.6,
        }
    }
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
                parts: None,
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
    /// The reports of this frame's parts so far ([`Water::advance_part`]).
    parts: Option<StepReport>,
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

    /// The body's motion over the coming `advance` or `advance_part` (pose now, constant
    /// velocities).
    pub fn set_body_motion(&mut self, body: BodyHandle, motion: BodyMotion) {
        self.backend.set_body_motion(body, motion);
    }

    /// The fluid's mean force and torque on each body over the last `advance` or
    /// `advance_part` (a frame, or a fixed step where props are coupled), and the fastest
    /// particle at its end (GPU: a readback, of the same call as the forces).
    pub fn body_forces(&mut self) -> BodyForces {
        self.backend.body_forces()
    }

    /// Asks for per-particle derived fields (speed, shear rate) for consumers such as the
    /// glow. Nothing is computed for fields nobody asked for.
    pub fn request_derived(&mut self, derived: DerivedFields) {
        self.backend.set_derived(derived);
    }

    /// Asks for flow statistics in every report from now on ([`StepReport::flow`]; on the
    /// GPU they come back with the report, a frame late, or with a part's).
    pub fn request_flow_stats(&mut self) {
        self.backend.set_flow_stats(true);
    }

    /// The accuracy the frame budget affords, from the next frame on (budget.rs).
    pub fn set_accuracy(&mut self, accuracy: crate::budget::Accuracy) {
        self.backend.set_accuracy(accuracy);
    }

    /// A live change of one `[water]` key (gravity, viscosity, XSPH), read with the
    /// scene's rules; from the next substep on. `Err`: why it was refused (nothing changed).
    pub fn set_live(&mut self, key: &str, value: &str) -> Result<(), String> {
        let mut config = self.config.clone();
        schema::set_live("water", KEYS, LIVE, key, value, &mut config)?;
        let pbf = config.params.solver == SolverKind::Pbf;
        match key {
            "kinematic_viscosity" if pbf => {
                return Err("`water.kinematic_viscosity`: the pbf solver has no viscosity term (its viscosity is XSPH: set `water.xsph`)".into());
            }
            "xsph" if !pbf => {
                return Err(format!(
                    "`water.xsph`: only the pbf solver smooths with XSPH (this water is {}: set `water.kinematic_viscosity`)",
                    schema::choice_name(SOLVERS, &config.params.solver)
                ));
            }
            _ => {}
        }
        self.backend.set_forces(&config.params);
        self.config = config;
        Ok(())
    }

    /// Advances by `dt` simulated seconds in adaptive substeps, to the end of a frame:
    /// [`Water::report`] is then the frame's, over this call and the
    /// [`Water::advance_part`] calls before it (on the GPU, whose reports come a frame
    /// late, the last one that arrived: in frames of several parts, one part's).
    pub fn advance(&mut self, dt: f32) -> StepReport {
        let last = self.backend.advance(dt);
        self.report = match self.parts.take() {
            Some(parts) if self.backend() == Backend::Cpu => parts.then(&last),
            _ => last,
        };
        self.report
    }

    /// Advances by `dt` of a frame that a later call goes on with (the engine's `Step`
    /// schedule, run once per fixed step where props are coupled to the water): the
    /// bodies' forces are those of this part, but the derived fields (and on the CPU the
    /// flow statistics), which describe a frame's end, are left to [`Water::advance`].
    pub fn advance_part(&mut self, dt: f32) {
        let r = self.backend.advance_part(dt);
        self.parts = Some(match self.parts {
            Some(parts) => parts.then(&r),
            None => r,
        });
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
    /// Advances the fluid, in the engine's [`Step`] schedule (once per frame, or once per
    /// fixed step where props are coupled to it).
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
    ("pbf", SolverKind::Pbf),
];

const BACKENDS: &[(&str, Backend)] = &[("cpu", Backend::Cpu), ("gpu", Backend::Gpu)];

const FRAME_SUBSTEPS: &[(&str, FrameSubsteps)] = &[
    ("even", FrameSubsteps::Even),
    ("carry", FrameSubsteps::Carry),
];

/// Water, wall and prop particles together, at most (the scene's budget).
pub use noctiluca_engine::scene::MAX_PARTICLES;

/// Beyond this many particle-substeps a frame a scene is warned at load, with its cost:
/// on a 2-core CPU (about 10 M a second) half a second a frame.
pub const MAX_CPU_PARTICLE_STEPS_PER_FRAME: f64 = 5e6;
/// The same on the GPU backend (about 1 G a second on a large GPU).
pub const MAX_GPU_PARTICLE_STEPS_PER_FRAME: f64 = 2e8;

/// Neighbour-grid cells at most (the fluid's grid over the tank and the walls' over the
/// padded tank, one cell per support radius; 8 bytes a cell each). With
/// [`MAX_PARTICLES`] it keeps every GPU buffer of the solver within the 128 MiB that
/// every adapter binds (WebGPU's minimum), so a scene `check` passes fits any GPU; the
/// GPU backend still holds its buffers against the adapter's own limits at start.
pub const MAX_GRID_CELLS: u64 = 32_000_000;

/// The wall particles [`crate::boundary::BoundarySet::tank`] will place and the cells of
/// both neighbour grids (the fluid's over the tank, the walls' over the padded tank), in
/// f64 (a bad scene may overflow any integer).
pub fn wall_particles_and_cells(tank: &Tank, params: &SphParams) -> (f64, f64) {
    let (s, h) = (params.spacing as f64, params.support_radius() as f64);
    let (lo, hi) = (tank.min.as_dvec3(), tank.max.as_dvec3());
    let (walls, pad) = crate::boundary::tank_wall_count(hi - lo, s, h);
    let cells = |lo, hi| {
        let d = crate::grid::UniformGrid::dims_for(lo, hi, h);
        d.x * d.y * d.z
    };
    (walls, cells(lo, hi) + cells(lo - pad, hi + pad))
}

/// The `[water]` keys a control surface may change while the scene runs.
const LIVE: &[&str] = &["gravity", "kinematic_viscosity", "xsph"];

/// The `[water]` section's keys (the blocks, `[[water.block]]`, are read in code).
const KEYS: &[Key<WaterConfig>] = &[
    key!(choice "backend" => backend, BACKENDS, "", "where the water is simulated"),
    key!(choice "solver" => params.solver, SOLVERS, "", "the SPH method (docs/sph.md)"),
    key!(f32 "spacing" => params.spacing, Bounds::above_to(0.0, 1.0), "m", "particle spacing 2r; the support radius is 2 spacings"),
    key!(f32 "rest_density" => params.rest_density, Bounds::between(1.0, 1e5), "kg/m³", "rest density ρ0"),
    key!(f32 "kinematic_viscosity" => params.kinematic_viscosity, Bounds::between(0.0, 10.0), "m²/s", "kinematic viscosity ν"),
    key!(f32 "boundary_viscosity" => params.boundary_viscosity, Bounds::between(0.0, 10.0), "m²/s", "viscosity against the walls (0: free slip)"),
    key!(vec3 "gravity" => params.gravity, Bounds::between(-1000.0, 1000.0), "m/s²", "gravity"),
    key!(f32 "stiffness" => params.stiffness, Bounds::above_to(0.0, 1e9), "m²/s²", "mueller2003: gas constant k in p = k(ρ − ρ0)"),
    key!(f32 "tait_gamma" => params.tait_gamma, Bounds::between(1.0, 10.0), "", "wcsph: Tait exponent γ"),
    key!(f32 "speed_of_sound" => params.speed_of_sound, Bounds::between(0.0, 1e5), "m/s", "wcsph: speed of sound c0 (0: 10·√(2gH) from the fluid height)"),
    key!(f32 "cfl" => params.cfl_factor, Bounds::above_to(0.0, 1.0), "", "CFL number λ: dt ≤ λ h / (c + v_max) (pbf: 1 unless given)"),
    key!(f32 "viscous_dt_factor" => params.viscous_dt_factor, Bounds::above_to(0.0, 1.0), "", "viscous condition dt ≤ factor · C h²/ν (C: 0.125 mueller2003, 0.0625 wcsph and dfsph)"),
    key!(f32 "force_dt_factor" => params.force_dt_factor, Bounds::above_to(0.0, 1.0), "", "force condition dt ≤ factor · √(h / a_max)"),
    key!(f32 "dt_max" => params.dt_max, Bounds::above_to(0.0, 1.0), "s", "largest substep (pbf: 1/120 s unless given)"),
    key!(choice "substeps" => params.frame_substeps, FRAME_SUBSTEPS, "", "how a frame is cut into substeps: even (equal ones that end on the frame) or carry (each as long as the step limit allows; the water's clock may lead the frame's by less than one; pbf's unless given)"),
    key!(u32 "max_substeps" => params.max_substeps_per_frame, 1..=100_000, "", "substeps per frame at most, per fixed step where props are coupled (beyond: it simulates less time)"),
    key!(f32 "density_tolerance" => params.density_tolerance, Bounds::above_to(0.0, 0.5), "", "dfsph: mean relative density error per solve"),
    key!(u32 "max_iterations" => params.max_iterations, 1..=10_000, "", "dfsph: iterations per solve at most"),
    key!(u32 "min_iterations" => params.min_iterations, 0..=10_000, "", "dfsph: iterations of the density solve at least"),
    key!(bool "warm_start" => params.warm_start, "", "dfsph: start each solve from half the previous substep's stiffness"),
    key!(f32 "realtime_share" => realtime_share, Bounds::between(0.0, 1.0), "", "share of wall time the water may take in a window or with --realtime before it gives up accuracy within the stable limits (0: never)"),
    key!(u32 "pbf_iterations" => params.pbf_iterations, 1..=100, "", "pbf: constraint iterations per substep"),
    key!(f32 "pbf_relaxation" => params.pbf_relaxation, Bounds::between(0.0, 10.0), "", "pbf: constraint softening ε, a fraction of a full neighbourhood's Σ|∇C|²"),
    key!(f32 "pbf_tensile" => params.pbf_tensile, Bounds::between(0.0, 0.1), "", "pbf: artificial pressure k of s_corr, in the λ of full compression"),
    key!(f32 "pbf_approach" => params.pbf_approach, Bounds::between(0.0, 100.0), "spacings", "pbf: how far two neighbours may close in on each other per substep (0: no limit); collisions that close in faster gain energy"),
    key!(f32 "pbf_guard" => params.pbf_guard, Bounds::between(0.0, 1.0), "", "pbf: mean compression after a substep above which the next ones run twice the iterations, until under half of it (0: off)"),
    key!(f32 "xsph" => params.xsph, Bounds::between(0.0, 1.0), "", "pbf: XSPH velocity smoothing c per substep"),
    key!(f32 "vorticity" => params.vorticity, Bounds::between(0.0, 100.0), "m/s", "pbf: vorticity confinement ε (0: off)"),
];

/// The keys of each `[[water.block]]` (inside the tank: checked in code).
const BLOCK_KEYS: &[Key<FluidBlock>] = &[
    key!(vec3 "min" => min, Bounds::ANY, "m", "the block's lower corner, inside the tank"),
    key!(vec3 "max" => max, Bounds::ANY, "m", "its upper corner, inside the tank"),
    key!(vec3 "velocity" => velocity, Bounds::between(-100.0, 100.0), "m/s", "the block's water's velocity at the start"),
];

impl Effect for SphPlugin {
    const NAME: &'static str = "water";
    const SUMMARY: &'static str = "SPH water in the tank (GPU or CPU backend)";

    fn keys() -> Vec<KeyDoc> {
        let mut rows = schema::doc_rows(KEYS, &WaterConfig::default());
        rows.push(KeyDoc::other(
            "block",
            "`[[water.block]]` tables, keys below",
            "boxes of water at the start (default: the bottom 40 % of the tank)",
        ));
        let b = FluidBlock {
            min: Vec3::ZERO,
            max: Vec3::ZERO,
            velocity: Vec3::ZERO,
        };
        let mut block = schema::doc_rows_in("block", BLOCK_KEYS, &b);
        block[0] = block[0].clone().default_in_words("the tank's min");
        block[1] = block[1].clone().default_in_words("the tank's max");
        rows.extend(block);
        rows
    }

    fn from_scene(scene: &SceneCommon, r: &SectionReader) -> Self {
        let mut config = WaterConfig::default();
        r.read_keys(KEYS, &mut config);
        // The solver's own step defaults (`SphParams::for_solver`: PBF's) where the scene
        // gives none.
        let own = SphParams::for_solver(config.params.solver);
        let p = &mut config.params;
        if !r.contains("dt_max") {
            p.dt_max = own.dt_max;
        }
        if !r.contains("cfl") {
            p.cfl_factor = own.cfl_factor;
        }
        if !r.contains("substeps") {
            p.frame_substeps = own.frame_substeps;
        }
        let tank = scene.tank;
        let mut blocks = Vec::new();
        for b in r.tables("block") {
            let mut block = FluidBlock {
                min: tank.min,
                max: tank.max,
                velocity: Vec3::ZERO,
            };
            b.read_keys(BLOCK_KEYS, &mut block);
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
        config.blocks = blocks;
        let estimate: f64 = config
            .blocks
            .iter()
            .map(|b| {
                let n = ((b.max - b.min) / config.params.spacing).max(Vec3::ZERO);
                (n.x as f64 + 1.0) * (n.y as f64 + 1.0) * (n.z as f64 + 1.0)
            })
            .sum();
        // Overlapping blocks would pack water at twice its density (and blow up).
        let blocks = r.tables("block");
        'overlap: for (i, a) in config.blocks.iter().enumerate() {
            for (j, b) in config.blocks.iter().enumerate().take(i) {
                let lo = a.min.max(b.min);
                let hi = a.max.min(b.max);
                if (hi - lo)
                    .cmpgt(Vec3::splat(0.5 * config.params.spacing))
                    .all()
                {
                    if let Some(t) = blocks.get(i) {
                        t.error(
                            "min",
                            format!(
                                "block {i} [{}, {}] overlaps block {j} [{}, {}]: water there would be packed twice as densely",
                                a.min, a.max, b.min, b.max
                            ),
                        );
                    }
                    break 'overlap;
                }
            }
        }
        let (walls, cells) = wall_particles_and_cells(&tank, &config.params);
        let claimed = {
            let mut budget = r.sink().particles();
            budget.water_sampling = Some((config.params.spacing, config.params.support_radius()));
            budget.claim_all([
                ("water".to_string(), estimate),
                ("in the tank's walls".to_string(), walls),
            ])
        };
        if let Err(e) = claimed {
            r.error(
                "spacing",
                format!(
                    "spacing {} m gives {e} (use a larger spacing or a smaller tank)",
                    config.params.spacing
                ),
            );
        } else if cells > MAX_GRID_CELLS as f64 {
            r.error(
                "spacing",
                format!(
                    "spacing {} m over the {} m tank makes {cells:.3e} neighbour-grid cells; at most {MAX_GRID_CELLS} (use a larger spacing or a smaller tank)",
                    config.params.spacing,
                    tank.size()
                ),
            );
        }
        // Legal values whose cost per frame would stall the installation: said, with the cost.
        let frame_dt = scene.clock.fixed_dt;
        let p = &config.params;
        // The step the CFL condition allows in water falling its height (and, for the
        // weakly compressible solvers, carrying sound): dt ≤ λ h / (c + v).
        let height = config
            .blocks
            .iter()
            .map(|b| b.max.y - tank.min.y)
            .fold(0.0, f32::max);
        let v = (2.0 * p.gravity.length() * height).sqrt() as f64;
        let c = match p.solver {
            SolverKind::Wcsph | SolverKind::Mueller2003 => p.effective_sound_speed(height) as f64,
            _ => 0.0,
        };
        let dt_cfl = p.cfl_factor as f64 * p.support_radius() as f64 / (c + v).max(1e-9);
        let dt = (p.dt_max as f64).min(dt_cfl);
        let substeps = (frame_dt / dt).ceil().min(p.max_substeps_per_frame as f64);
        let particles = estimate + walls;
        let work = particles * substeps;
        let (budget, rate) = match config.backend {
            Backend::Cpu => (MAX_CPU_PARTICLE_STEPS_PER_FRAME, 1e7),
            Backend::Gpu => (MAX_GPU_PARTICLE_STEPS_PER_FRAME, 1e9),
        };
        if work > budget {
            r.warn(
                // What sets the step: dt_max, or the CFL condition at this spacing.
                if (p.dt_max as f64) < dt_cfl { "dt_max" } else { "spacing" },
                format!(
                    "{particles:.0} particles (water and walls) in {substeps:.0} substeps a frame at least (dt_max {} s, max_substeps {}): about {work:.2e} particle-substeps a frame, {:.2} s a frame on this backend (about {rate:.0e} a second); frames will lag far behind the clock",
                    p.dt_max,
                    p.max_substeps_per_frame,
                    work / rate
                ),
            );
        }
        if p.solver == SolverKind::Dfsph && p.min_iterations > 100 {
            r.warn(
                "min_iterations",
                format!(
                    "{} pressure iterations at least in every substep: about {:.2e} particle-iterations a substep (DFSPH converges in 2–20)",
                    p.min_iterations,
                    particles * p.min_iterations as f64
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
        app.world_mut()
            .resource_mut::<LiveKeys>()
            .add("water", LIVE.iter().copied());
        app.insert_resource(WaterBuilder::new(self.config.clone()))
            .add_systems(
                Frame,
                set_live.in_set(Phase::Simulate).before(EngineSet::Steps),
            )
            .add_systems(Step, step_water.in_set(WaterSet::Step));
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
                let budget = FrameBudget::new(water.solver().params(), water.config.realtime_share);
                app.insert_resource(WaterBudget(if water.gpu().is_some() {
                    budget.on_the_gpu()
                } else {
                    budget
                }));
                app.insert_resource(water);
            }
            Err(e) => startup_error(app, format!("water: {e}")),
        }
    }
}

/// The water's frame budget (budget.rs), beside the water.
#[derive(Resource)]
pub struct WaterBudget(pub FrameBudget);

/// Live changes of the `[water]` section.
fn set_live(
    mut changes: MessageReader<SetParameter>,
    mut outcomes: MessageWriter<ParameterOutcome>,
    water: Option<ResMut<Water>>,
) {
    let Some(mut water) = water else {
        return;
    };
    for c in changes.read().filter(|c| c.section == "water") {
        let r = water.set_live(&c.key, &c.value);
        outcomes.write(c.outcome(r));
    }
}

/// The wall seconds the frame budget charges the water for this frame: its step's wall
/// time, and on the GPU backend, where the adapter has timestamps, the GPU's own time for
/// the last frame it reported, scaled to this frame's length, if more (the step there only
/// records and submits, so its wall time sees almost none of the GPU's work).
fn water_seconds(wall: f32, frame_dt: f32, r: &StepReport) -> f32 {
    match r.gpu_seconds {
        Some(g) if r.simulated_time > 0.0 => wall.max(g * frame_dt / r.simulated_time),
        _ => wall,
    }
}

/// The wall and simulated seconds of the frame's runs of the `Step` schedule so far.
#[derive(Default)]
struct FrameSoFar {
    wall: f32,
    dt: f32,
}

/// One run of the engine's `Step` schedule: the whole frame, or one fixed step of it (then
/// the frame's figures are its steps', reported at its last).
fn step_water(
    mut water: ResMut<Water>,
    mut budget: ResMut<WaterBudget>,
    mut inputs: MessageReader<VelocityInput>,
    mut scratch: Local<Vec<VelocityInput>>,
    mut so_far: Local<FrameSoFar>,
    step: Res<StepTime>,
    clock: Res<SimClock>,
    mut diag: ResMut<Diagnostics>,
) {
    if step.is_first() {
        // Every producer's inputs of this frame, drained whether or not the clock moves;
        // they hold for all its steps.
        scratch.clear();
        scratch.extend(inputs.read().copied());
        water.set_velocity_inputs(&scratch);
        *so_far = FrameSoFar::default();
    }
    let dt = step.dt as f32;
    if dt <= 0.0 {
        return;
    }
    let t0 = std::time::Instant::now();
    if !step.is_last() {
        water.advance_part(dt);
        so_far.wall += t0.elapsed().as_secs_f32();
        so_far.dt += dt;
        return;
    }
    let r = water.advance(dt);
    let wall = so_far.wall + t0.elapsed().as_secs_f32();
    let frame_dt = so_far.dt + dt;
    if clock.mode == ClockMode::Realtime && water.config.realtime_share > 0.0 {
        let b = &mut budget.0;
        match b.observe(water_seconds(wall, frame_dt, &r), frame_dt) {
            Some(Change::Rung(a)) => {
                water.set_accuracy(a);
                tracing::info!("water: frame budget: {}", b.describe());
            }
            Some(Change::CannotKeepUp(why)) => tracing::warn!("water: {why}"),
            None => {}
        }
        diag.record("water.budget_rung", b.rung() as f64);
        diag.record("water.cost_s_per_sim_s", b.cost() as f64);
        diag.set_status(
            "water budget",
            format!(
                "{} ({:.2} s per simulated s, share {:.2})",
                b.describe(),
                b.cost(),
                water.config.realtime_share
            ),
        );
    }
    diag.record("water.substeps", r.substeps as f64);
    if let Some(g) = water.gpu() {
        diag.record(
            "water.gpu_dispatches_per_substep",
            g.dispatches_per_substep(),
        );
    }
    if let Some(g) = r.gpu_seconds {
        // The GPU's time for the last frame it reported (a frame late).
        diag.record("water.gpu_ms", g as f64 * 1e3);
    }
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
