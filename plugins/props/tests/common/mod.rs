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
