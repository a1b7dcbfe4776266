//! Shared by the props tests: a tank of still water on either backend, a frame loop, and
//! measurements of the water around the props.
#![allow(dead_code)]

use glam::{Quat, Vec3};
use noctiluca_engine::gpu::GpuContext;
use noctiluca_engine::scene::Tank;
use noctiluca_props::prelude::*;
use noctiluca_sph::{Backend, FluidBlock, SolverKind, SphParams, Water, WaterBuilder, WaterConfig};
use std::sync::OnceLock;

pub const FRAME: f32 = 1.0 / 60.0;
pub const RHO0: f32 = 1000.0;

/// The spacing of the [`gpu_follows_cpu`] runs (m): what they compare is the coupling, not
/// the physics the CPU runs check at 2 cm, and on lavapipe their cost goes with the
/// particles (3.4× fewer than at 2 cm).
pub const S_GPU: f32 = 0.03;

pub fn gpu_context() -> GpuContext {
    static CTX: OnceLock<GpuContext> = OnceLock::new();
    CTX.get_or_init(|| GpuContext::new().expect("a GPU adapter (lavapipe on CI)"))
        .clone()
}

pub fn params(spacing: f32) -> SphParams {
    SphParams {
        solver: SolverKind::Dfsph,
        spacing,
        kinematic_viscosity: 0.01,
        ..Default::default()
    }
}

/// Water filling `tank` to `level`, at rest (not yet built: props go in first).
pub fn water(backend: Backend, params: SphParams, tank: Tank, level: f32) -> WaterBuilder {
    water_block(
        backend,
        params,
        tank,
        Vec3::new(tank.max.x, tank.min.y + level, tank.max.z),
    )
}

/// Water at rest from the tank's min corner to `max` (not yet built).
pub fn water_block(backend: Backend, params: SphParams, tank: Tank, max: Vec3) -> WaterBuilder {
    let config = WaterConfig {
        backend,
        params,
        blocks: vec![FluidBlock {
            min: tank.min,
            max,
            velocity: Vec3::ZERO,
        }],
        ..Default::default()
    };
    WaterBuilder::new(config)
}

pub fn config(props: Vec<PropSpec>) -> PropsConfig {
    PropsConfig {
        props,
        ..Default::default()
    }
}

/// Props and water, stepped as the app steps them (props first, then the water).
pub struct World {
    pub props: Props,
    pub water: Water,
    pub tank: Tank,
}

impl World {
    pub fn new(
        backend: Backend,
        params: SphParams,
        tank: Tank,
        level: f32,
        props: Vec<PropSpec>,
    ) -> Self {
        Self::with_water(water(backend, params, tank, level), tank, props)
    }

    pub fn with_water(mut water: WaterBuilder, tank: Tank, props: Vec<PropSpec>) -> Self {
        let props = Props::new(config(props), &tank, &mut water).unwrap();
        let gpu = (water.config().backend == Backend::Gpu).then(gpu_context);
        let (water, _) = water.build(&tank, gpu.as_ref()).unwrap();
        World { props, water, tank }
    }

    pub fn frame(&mut self) {
        self.props.step(&mut self.water, FRAME, &[]);
        self.water.advance(FRAME);
    }

    pub fn run(&mut self, frames: usize) {
        for _ in 0..frames {
            self.frame();
        }
    }

    /// Fluid positions and velocities (host copies).
    pub fn fluid(&mut self) -> (Vec<Vec3>, Vec<Vec3>) {
        let (p, v) = match self.water.gpu() {
            Some(g) => (g.read_positions(), g.read_velocities()),
            None => {
                let c = self.water.cpu().unwrap();
                (c.positions().to_vec(), c.velocities().to_vec())
            }
        };
        (
            p.iter().map(|x| x.truncate()).collect(),
            v.iter().map(|x| x.truncate()).collect(),
        )
    }

    /// Fluid velocities indexed by particle id (host copies).
    pub fn velocities_by_id(&mut self) -> Vec<Vec3> {
        let (v, ids) = match self.water.gpu() {
            Some(g) => (g.read_velocities(), g.read_ids()),
            None => {
                let c = self.water.cpu().unwrap();
                (c.velocities().to_vec(), c.particle_ids().to_vec())
            }
        };
        let mut out = vec![Vec3::ZERO; v.len()];
        for (slot, &id) in ids.iter().enumerate() {
            out[id as usize] = v[slot].truncate();
        }
        out
    }

    pub fn pose(&self, name: &str) -> (Vec3, Quat) {
        self.props.pose(self.props.find(name).unwrap())
    }

    /// Height of the free surface away from `around` (horizontally beyond `clear`): the
    /// top particle layer's centre plus half a spacing.
    pub fn surface(&mut self, around: Vec3, clear: f32) -> f32 {
        let s = self.water.config.params.spacing;
        let (p, _) = self.fluid();
        let far: Vec<f32> = p
            .iter()
            .filter(|x| Vec3::new(x.x - around.x, 0.0, x.z - around.z).length() > clear)
            .map(|x| x.y)
            .collect();
        // The mean of the highest 5 %: robust to a few splashed particles.
        let mut far = far;
        far.sort_by(f32::total_cmp);
        let top = &far[far.len() - (far.len() / 20).max(1)..];
        top.iter().sum::<f32>() / top.len() as f32 + 0.5 * s
    }

    /// Fluid particles inside the prop `name` deeper than `depth` below its surface.
    pub fn inside(&mut self, name: &str, depth: f32) -> usize {
        let i = self.props.find(name).unwrap();
        let (x, q) = self.props.pose(i);
        let shape = self.props.props()[i].shape.clone();
        let m = parry3d::math::Pose::from_parts(x, q);
        let (p, _) = self.fluid();
        p.iter()
            .filter(|y| {
                let proj = shape.project_point(&m, **y, false);
                proj.is_inside && (proj.point - **y).length() > depth
            })
            .count()
    }
}

/// Parameters under which the two backends do the same arithmetic, to rounding: every DFSPH
/// solve runs exactly `max_iterations` (a tolerance none reaches), and the warm start, a
/// switch on the sign of each particle's error, is off. At a reachable tolerance the
/// backends stop a solve one iteration apart now and then (the CPU sums the error in f64,
/// the GPU in f32 partials), and the water they compute parts within a few frames.
pub fn lockstep(p: SphParams) -> SphParams {
    SphParams {
        density_tolerance: 1e-9,
        max_iterations: 10,
        min_iterations: 0,
        warm_start: false,
        ..p
    }
}

/// The GPU backend held to the CPU on one scenario (built by `make` with `params` made
/// [`lockstep`]): both run `frames` frames side by side from the same start, compared at
/// every `every`-th frame ([`Lockstep`]).
///
/// The physical meaning of each scenario is tested on the CPU over its whole course; on
/// lavapipe a GPU frame costs 10–50 CPU frames, so the GPU runs the scenario's first frames,
/// which are what couples the props to the water (body motion into the boundary sort,
/// impulses back), and must follow the CPU there. The backends differ by summation order
/// only, so they part slowly; a wrong or missing coupling term parts them at once.
pub fn gpu_follows_cpu(
    make: impl Fn(Backend, SphParams) -> World,
    params: SphParams,
    frames: usize,
    every: usize,
) -> Lockstep {
    let mut cpu = make(Backend::Cpu, lockstep(params.clone()));
    let mut gpu = make(Backend::Gpu, lockstep(params));
    let (mut dx, mut dv) = (0.0f32, 0.0f32);
    for f in 0..frames {
        cpu.frame();
        gpu.frame();
        if f % every == every - 1 || f + 1 == frames {
            for i in 0..cpu.props.props().len() {
                let (a, _) = cpu.props.pose(i);
                let (b, _) = gpu.props.pose(i);
                dx = dx.max(a.distance(b));
            }
            let (vc, vg) = (cpu.velocities_by_id(), gpu.velocities_by_id());
            let n = vc.len().max(1) as f32;
            let diff = vc
                .iter()
                .zip(&vg)
                .map(|(a, b)| a.distance_squared(*b))
                .sum::<f32>();
            let speed = vc.iter().map(|a| a.length_squared()).sum::<f32>();
            let rel = (diff / n).sqrt() / (speed / n).sqrt().max(1e-6);
            eprintln!(
                "frame {}: props {dx:.2e} m, water {rel:.2e} of its RMS speed",
                f + 1
            );
            dv = dv.max(rel);
        }
    }
    Lockstep {
        props: dx,
        water: dv,
        cpu,
    }
}

/// What [`gpu_follows_cpu`] found.
pub struct Lockstep {
    /// The largest distance between a prop's positions on the two backends (m).
    pub props: f32,
    /// The largest RMS difference between each particle's velocities on the two backends,
    /// relative to the RMS speed of the water.
    pub water: f32,
    /// The CPU's world at the end.
    pub cpu: World,
}

pub fn ball(name: &str, radius: f32, density: f32, at: Vec3) -> PropSpec {
    PropSpec::dynamic(
        name,
        PropShape::Ball { radius },
        MassSpec::Density(density),
        at,
    )
}

pub fn cube(name: &str, half: f32, density: f32, at: Vec3) -> PropSpec {
    PropSpec::dynamic(
        name,
        PropShape::Cuboid {
            half_extents: Vec3::splat(half),
        },
        MassSpec::Density(density),
        at,
    )
}
