//! The props' rapier world and the per-frame coupling with the water
//! (scheme and stability: [`crate::coupling`]).

use glam::{Quat, Vec3};
use noctiluca_engine::scene::Tank;
use noctiluca_signals::{PropImpact, SpeedStimulus, Touch, TouchSource};
use noctiluca_sph::{BodyForce, BodyForces, BodyHandle, BodyMotion, NewBody, Water, WaterBuilder};
use parry3d::shape::SharedShape;
use rapier3d::prelude::*;

use crate::coupling;
use crate::path::KeyframePath;
use crate::shape::{self, PropShape};

/// The longest rapier step (s); a longer frame is split into equal steps.
pub const MAX_RAPIER_STEP: f32 = 1.0 / 60.0;

/// How a prop moves.
#[derive(Clone, Debug)]
pub enum PropKind {
    /// Moved by gravity, the water and contacts.
    Dynamic,
    /// Follows a scripted path; pushes the water and dynamic props, is pushed by nothing.
    Kinematic(KeyframePath),
    /// Follows the tracked hand nearest to it (the stereo effect), at most `max_speed`;
    /// stays where it is while no hand is seen.
    Hand { offset: Vec3, max_speed: f32 },
}

impl PropKind {
    pub fn name(&self) -> &'static str {
        match self {
            PropKind::Dynamic => "dynamic",
            PropKind::Kinematic(_) => "kinematic",
            PropKind::Hand { .. } => "hand",
        }
    }
}

/// How heavy a prop is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum MassSpec {
    /// kg/m³.
    Density(f32),
    /// kg.
    Mass(f32),
}

/// One prop as a scene describes it.
#[derive(Clone, Debug)]
pub struct PropSpec {
    pub name: String,
    pub shape: PropShape,
    pub mass: MassSpec,
    pub position: Vec3,
    pub rotation: Quat,
    pub linear_velocity: Vec3,
    pub kind: PropKind,
    pub friction: f32,
    pub restitution: f32,
    /// Rapier's angular damping (1/s): the rotational drag of the water, which the
    /// boundary particles give only through `boundary_viscosity` (0 by default), and which
    /// keeps the torque noise of a lattice-sampled round prop from spinning it up.
    pub angular_damping: f32,
}

/// Default [`PropSpec::angular_damping`].
pub const DEFAULT_ANGULAR_DAMPING: f32 = 2.0;

impl PropSpec {
    /// A dynamic prop at rest at `position`.
    pub fn dynamic(name: &str, shape: PropShape, mass: MassSpec, position: Vec3) -> Self {
        PropSpec {
            name: name.to_string(),
            shape,
            mass,
            position,
            rotation: Quat::IDENTITY,
            linear_velocity: Vec3::ZERO,
            kind: PropKind::Dynamic,
            friction: 0.5,
            restitution: 0.1,
            angular_damping: DEFAULT_ANGULAR_DAMPING,
        }
    }

    pub fn with_kind(mut self, kind: PropKind) -> Self {
        self.kind = kind;
        self
    }
}

/// Settings of the props effect.
#[derive(Clone, Debug)]
pub struct PropsConfig {
    pub props: Vec<PropSpec>,
    /// C in the virtual added mass m_v = C ρ0 V w ([`crate::coupling`]); 0 turns it off.
    pub added_mass: f32,
    /// Stimulus of a prop moving at `speed_for_double` through the water, in multiples of
    /// the glow threshold.
    pub touch_strength: f32,
    pub speed_for_double: f32,
    /// Below this speed (m/s) a prop in the water is no stimulus.
    pub min_touch_speed: f32,
    /// A contact that starts slower than this is no impact (m/s): resting, sliding.
    pub min_impact_speed: f32,
}

impl Default for PropsConfig {
    fn default() -> Self {
        PropsConfig {
            props: Vec::new(),
            added_mass: coupling::ADDED_MASS_COEFFICIENT,
            touch_strength: 2.0,
            speed_for_double: 0.5,
            min_touch_speed: 0.05,
            min_impact_speed: 0.1,
        }
    }
}

/// A prop in the world.
pub struct Prop {
    pub name: String,
    pub kind: PropKind,
    pub rigid_body: RigidBodyHandle,
    pub body: BodyHandle,
    pub shape: SharedShape,
    /// Boundary particles sampling it.
    pub particles: usize,
    pub volume: f32,
    pub mass: f32,
    pub bounding_radius: f32,
    /// The fluid's mean force over the last step (torque about the body origin).
    pub fluid: BodyForce,
    /// Force and torque (about the centre of mass) given to rapier last step.
    last_applied: (Vec3, Vec3),
    collider: ColliderHandle,
    /// Points on the surface, in the body frame (for drawing).
    surface: Vec<Vec3>,
}

/// A tracked hand for `hand` props: where it is.
#[derive(Clone, Copy, Debug)]
pub struct HandTarget {
    pub position: Vec3,
}

/// The props: a rapier world holding them and the tank, coupled to the water.
#[derive(bevy_ecs::resource::Resource)]
pub struct Props {
    world: PhysicsWorld,
    props: Vec<Prop>,
    config: PropsConfig,
    rest_density: f32,
    spacing: f32,
    time: f64,
    /// Fluid particles removed at set-up because a prop took their place.
    pub displaced_particles: usize,
    /// Scratch: each prop's pose at the frame's start.
    start: Vec<(Vec3, Quat)>,
    /// Collider pairs (a prop's and another's) in contact after the last rapier step.
    contacts: Vec<(ColliderHandle, ColliderHandle)>,
    contacts_now: Vec<(ColliderHandle, ColliderHandle)>,
    /// Each prop's velocity before the current rapier step.
    pre_step: Vec<Vec3>,
    /// This frame's impacts.
    impacts: Vec<PropImpact>,
}

fn pose(position: Vec3, rotation: Quat) -> Pose {
    Pose::from_parts(position, rotation)
}

impl Props {
    /// Puts the props into a rapier world with the tank's walls and into the water (before
    /// it is built) as boundary bodies, removing the water they are spawned into. Errors
    /// name the prop.
    pub fn new(
        config: PropsConfig,
        tank: &Tank,
        water: &mut WaterBuilder,
    ) -> Result<Props, String> {
        let params = water.params().clone();
        let s = params.spacing;
        let layers = shape::boundary_layers(s, params.support_radius());
        let mut world = PhysicsWorld::new();
        world.gravity = params.gravity;
        add_tank_walls(&mut world, tank);
        let mut props = Vec::new();
        let mut bodies = Vec::new();
        for spec in &config.props {
            let name = &spec.name;
            let shape = spec
                .shape
                .to_shared()
                .map_err(|e| format!("prop `{name}`: {e}"))?;
            let aabb = shape.compute_aabb(&pose(spec.position, spec.rotation));
            if !(aabb.mins.cmpge(tank.min - 1e-4).all() && aabb.maxs.cmple(tank.max + 1e-4).all()) {
                return Err(format!(
                    "prop `{name}`: at {} it reaches {}…{}, outside the tank {}…{}",
                    spec.position, aabb.mins, aabb.maxs, tank.min, tank.max
                ));
            }
            let volume = shape::volume(&*shape.0);
            let collider = ColliderBuilder::new(shape.clone())
                .friction(spec.friction)
                .restitution(spec.restitution);
            let collider = match spec.mass {
                MassSpec::Density(d) => collider.density(d),
                MassSpec::Mass(m) => collider.mass(m),
            };
            let builder = match spec.kind {
                PropKind::Dynamic => RigidBodyBuilder::dynamic().ccd_enabled(true),
                _ => RigidBodyBuilder::kinematic_position_based(),
            };
            let rb = builder
                .pose(pose(spec.position, spec.rotation))
                .linvel(spec.linear_velocity)
                .angular_damping(spec.angular_damping)
                // The water's force changes all the time; a sleeping body would miss it.
                .can_sleep(false)
                .build();
            let (handle, collider) = world.insert(rb, collider);
            let body = &mut world.bodies[handle];
            body.recompute_mass_properties_from_colliders(&world.colliders);
            let mass = body.mass();
            let points = shape::sample_boundary(&*shape.0, s, layers);
            let surface = shape::sample_boundary(&*shape.0, 0.5 * s, 1);
            let psi = vec![params.rest_density * s * s * s; points.len()];
            props.push(Prop {
                name: name.clone(),
                kind: spec.kind.clone(),
                rigid_body: handle,
                body: BodyHandle(u32::MAX),
                particles: points.len(),
                volume,
                mass,
                bounding_radius: shape::bounding_radius(&*shape.0),
                shape,
                fluid: BodyForce::default(),
                last_applied: (Vec3::ZERO, Vec3::ZERO),
                collider,
                surface,
            });
            bodies.push(NewBody {
                points,
                psi,
                motion: BodyMotion {
                    position: spec.position,
                    rotation: spec.rotation,
                    linear_velocity: spec.linear_velocity,
                    angular_velocity: Vec3::ZERO,
                },
            });
        }
        let poses: Vec<(Pose, SharedShape)> = config
            .props
            .iter()
            .zip(&props)
            .map(|(spec, p)| (pose(spec.position, spec.rotation), p.shape.clone()))
            .collect();
        // Water within half a spacing of a prop is where the prop's own cells are.
        let displaced = move |x: Vec3| {
            poses
                .iter()
                .any(|(m, sh)| sh.distance_to_point(m, x, true) < 0.5 * s)
        };
        let (handles, removed) = water.add_bodies(bodies, displaced)?;
        for (p, h) in props.iter_mut().zip(handles) {
            p.body = h;
        }
        if removed > 0 {
            tracing::info!("props: {removed} water particles displaced by the props at set-up");
        }
        let start = Vec::with_capacity(props.len());
        let n = props.len();
        Ok(Props {
            world,
            props,
            rest_density: params.rest_density,
            spacing: s,
            time: 0.0,
            displaced_particles: removed,
            start,
            contacts: Vec::new(),
            contacts_now: Vec::new(),
            pre_step: vec![Vec3::ZERO; n],
            impacts: Vec::new(),
            config,
        })
    }

    pub fn props(&self) -> &[Prop] {
        &self.props
    }

    pub fn config(&self) -> &PropsConfig {
        &self.config
    }

    /// Number of boundary particles of all props.
    pub fn boundary_particles(&self) -> usize {
        self.props.iter().map(|p| p.particles).sum()
    }

    /// Pose of prop `i` (body origin, rotation).
    pub fn pose(&self, i: usize) -> (Vec3, Quat) {
        let b = &self.world.bodies[self.props[i].rigid_body];
        (b.translation(), *b.rotation())
    }

    /// Linear and angular velocity of prop `i`.
    pub fn velocity(&self, i: usize) -> (Vec3, Vec3) {
        let b = &self.world.bodies[self.props[i].rigid_body];
        (b.linvel(), b.angvel())
    }

    /// Index of the prop called `name`.
    pub fn find(&self, name: &str) -> Option<usize> {
        self.props.iter().position(|p| p.name == name)
    }

    /// One step of `dt` before the water advances as far (in an app, one fixed step: the
    /// plugin runs in the engine's `Step` schedule, once per fixed step): the water's forces
    /// of the last step go to rapier, rapier steps, and the props' motion over this step
    /// goes to the water.
    pub fn step(&mut self, water: &mut Water, dt: f32, hands: &[HandTarget]) {
        // A step that takes no time (a realtime frame faster than the fixed step) has no
        // impacts of its own: the last step's are not reported twice.
        self.impacts.clear();
        if dt <= 0.0 || self.props.is_empty() {
            return;
        }
        // The limiter's water speed is the one at the end of the forces' frame: on the GPU
        // the frame's report (`water.report`) may be a frame older, and a prop pushed by
        // the first frame's water would be held to none.
        let BodyForces {
            bodies: forces,
            v_max: water_speed,
        } = water.body_forces();
        let t0 = self.time as f32;
        let mut start = std::mem::take(&mut self.start);
        start.clear();
        for p in self.props.iter_mut() {
            if let Some(f) = forces.get(p.body.0 as usize) {
                if f.force.is_finite() && f.torque.is_finite() {
                    p.fluid = *f;
                } else {
                    tracing::warn!(
                        "props: `{}`: non-finite fluid force {:?} ignored",
                        p.name,
                        f
                    );
                }
            }
            let rb = &mut self.world.bodies[p.rigid_body];
            start.push((rb.translation(), *rb.rotation()));
            if let PropKind::Dynamic = p.kind {
                rb.reset_forces(true);
                rb.reset_torques(true);
                let k = coupling::virtual_mass_ratio(
                    self.config.added_mass,
                    self.rest_density,
                    p.volume,
                    p.mass,
                    p.fluid.wetted,
                );
                // The water's torque is about the body origin; rapier's about the centre of
                // mass: τ_c = τ_o + (o − c) × F.
                let torque_com =
                    p.fluid.torque + (rb.translation() - rb.center_of_mass()).cross(p.fluid.force);
                let mut f = coupling::applied(k, p.fluid.force, p.last_applied.0);
                let t = coupling::applied(k, torque_com, p.last_applied.1);
                // A prop pushed by the water does not outrun the water: the lagged impulse of
                // a splash on a prop lighter than a few particles could otherwise throw it
                // faster than anything in the tank (see `coupling`).
                let v = rb.linvel();
                let dv = f / p.mass.max(f32::MIN_POSITIVE) * dt;
                let cap = (water_speed + coupling::OVERTAKE_MARGIN).max(v.length());
                if (v + dv).length() > cap && dv.length() > 0.0 {
                    let room = (cap - v.length()).max(0.0);
                    f *= (room / dv.length()).min(1.0);
                }
                p.last_applied = (f, t);
                rb.add_force(f, true);
                rb.add_torque(t, true);
            }
        }
        let n = (dt / MAX_RAPIER_STEP).ceil().max(1.0) as u32;
        let h = dt / n as f32;
        self.world.integration_parameters.dt = h;
        for j in 1..=n {
            let t = t0 + h * j as f32;
            for (p, &(x0, _)) in self.props.iter().zip(start.iter()) {
                let rb = &mut self.world.bodies[p.rigid_body];
                match &p.kind {
                    PropKind::Dynamic => {}
                    PropKind::Kinematic(path) => {
                        let (x, q) = path.pose_at(t);
                        rb.set_next_kinematic_position(pose(x, q));
                    }
                    PropKind::Hand { offset, max_speed } => {
                        let here = rb.translation();
                        let nearest = hands.iter().min_by(|a, b| {
                            a.position
                                .distance_squared(x0)
                                .total_cmp(&b.position.distance_squared(x0))
                        });
                        if let Some(hand) = nearest {
                            let to = hand.position + *offset - here;
                            let step = to.clamp_length_max(max_speed * h);
                            rb.set_next_kinematic_position(pose(here + step, *rb.rotation()));
                        } else {
                            rb.set_next_kinematic_position(*rb.position());
                        }
                    }
                }
            }
            for (v, p) in self.pre_step.iter_mut().zip(&self.props) {
                *v = self.world.bodies[p.rigid_body].linvel();
            }
            self.world.step();
            self.find_impacts();
        }
        for (p, &(x0, q0)) in self.props.iter_mut().zip(start.iter()) {
            let rb = &self.world.bodies[p.rigid_body];
            let (x1, q1) = (rb.translation(), *rb.rotation());
            let mut dq = q1 * q0.inverse();
            if dq.w < 0.0 {
                dq = -dq;
            }
            water.set_body_motion(
                p.body,
                BodyMotion {
                    position: x0,
                    rotation: q0,
                    linear_velocity: (x1 - x0) / dt,
                    angular_velocity: dq.to_scaled_axis() / dt,
                },
            );
        }
        self.time += dt as f64;
        self.start = start;
    }

    /// Contacts that began in the last rapier step, closing faster than
    /// `min_impact_speed`: impacts (the closing speed is the velocities' difference before
    /// the step, along the contact normal).
    fn find_impacts(&mut self) {
        let now = &mut self.contacts_now;
        now.clear();
        for (i, p) in self.props.iter().enumerate() {
            for pair in self.world.contact_pairs_with(p.collider) {
                if !pair.has_any_active_contact() {
                    continue;
                }
                let key = if pair.collider1.into_raw_parts() < pair.collider2.into_raw_parts() {
                    (pair.collider1, pair.collider2)
                } else {
                    (pair.collider2, pair.collider1)
                };
                if now.contains(&key) {
                    continue; // the other prop's side of the same pair
                }
                now.push(key);
                if self.contacts.contains(&key) {
                    continue;
                }
                let other = if pair.collider1 == p.collider {
                    pair.collider2
                } else {
                    pair.collider1
                };
                let j = self.props.iter().position(|q| q.collider == other);
                let v_other = j.map(|j| self.pre_step[j]).unwrap_or(Vec3::ZERO);
                let Some((manifold, contact)) = pair.find_deepest_contact() else {
                    continue;
                };
                let speed = (self.pre_step[i] - v_other).dot(manifold.data.normal).abs();
                if speed < self.config.min_impact_speed {
                    continue;
                }
                let position = self.world.colliders[pair.collider1]
                    .position()
                    .transform_point(contact.local_p1);
                self.impacts.push(PropImpact {
                    prop: p.name.clone(),
                    other: j
                        .map(|j| self.props[j].name.clone())
                        .unwrap_or_else(|| "tank".into()),
                    speed,
                    position,
                });
            }
        }
        std::mem::swap(&mut self.contacts, &mut self.contacts_now);
    }

    /// The impacts of the last step (contacts that began, closing faster than
    /// `min_impact_speed`).
    pub fn impacts(&self) -> &[PropImpact] {
        &self.impacts
    }

    /// Points on every prop's surface now, about half a water spacing apart (m).
    pub fn surface_points(&self, out: &mut Vec<Vec3>) {
        out.clear();
        for p in &self.props {
            let b = &self.world.bodies[p.rigid_body];
            let m = b.position();
            out.extend(p.surface.iter().map(|&x| m.transform_point(x)));
        }
    }

    /// Stimuli for the light: every prop in the water moving faster than
    /// `min_touch_speed` touches the water around it, more the faster it goes
    /// ([`SpeedStimulus::proportional`]: `touch_strength` at `speed_for_double`).
    pub fn touches(&self, out: &mut Vec<Touch>) {
        let rule =
            SpeedStimulus::proportional(self.config.touch_strength, self.config.speed_for_double);
        for (i, p) in self.props.iter().enumerate() {
            if p.fluid.wetted <= 0.0 {
                continue;
            }
            let (v, w) = self.velocity(i);
            let speed = v.length() + w.length() * p.bounding_radius;
            if speed < self.config.min_touch_speed {
                continue;
            }
            let b = &self.world.bodies[p.rigid_body];
            out.push(Touch {
                center: b.center_of_mass(),
                radius: p.bounding_radius + self.spacing,
                strength: rule.at(speed),
                source: TouchSource::Prop,
            });
        }
    }
}

/// The tank's six walls as fixed cuboids outside it (half a metre thick, so nothing
/// tunnels through them).
fn add_tank_walls(world: &mut PhysicsWorld, tank: &Tank) {
    let t = 0.5;
    let (c, half) = (tank.center(), 0.5 * tank.size());
    for axis in 0..3 {
        for side in [-1.0f32, 1.0] {
            let mut he = half + Vec3::splat(t);
            he[axis] = 0.5 * t;
            let mut centre = c;
            centre[axis] += side * (half[axis] + 0.5 * t);
            world.insert_collider(
                ColliderBuilder::cuboid(he.x, he.y, he.z)
                    .translation(centre)
                    .friction(0.5)
                    .build(),
                None,
            );
        }
    }
}
