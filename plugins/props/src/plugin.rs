//! The `props` effect: scene section, set-up and the per-step system (run once per fixed
//! step in the engine's `Step` schedule).

use std::time::Instant;

use glam::{EulerRot, Quat};
use noctiluca_engine::key;
use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::schema::{self, Key, KeyDoc};
use noctiluca_signals::{PropImpact, PropSurfaces, Touch, TrackedHands};
use noctiluca_sph::{Water, WaterBuilder, WaterSet};

use crate::path::{Interpolation, Keyframe, KeyframePath, Repeat};
use crate::shape::{self, PropShape, load_mesh_points};
use crate::world::{HandTarget, MassSpec, PropKind, PropSpec, Props, PropsConfig};

/// System sets of the props plugin.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum PropsSet {
    /// Forces in, rapier step, motion out to the water (before the water steps).
    Step,
}

/// The props effect.
pub struct PropsPlugin {
    pub config: PropsConfig,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum ShapeKind {
    Ball,
    Cuboid,
    Capsule,
    Cylinder,
    Mesh,
}

const SHAPES: &[(&str, ShapeKind)] = &[
    ("ball", ShapeKind::Ball),
    ("cuboid", ShapeKind::Cuboid),
    ("capsule", ShapeKind::Capsule),
    ("cylinder", ShapeKind::Cylinder),
    ("mesh", ShapeKind::Mesh),
];

#[derive(Clone, Copy, Debug, PartialEq)]
enum KindName {
    Dynamic,
    Kinematic,
    Hand,
}

const KINDS: &[(&str, KindName)] = &[
    ("dynamic", KindName::Dynamic),
    ("kinematic", KindName::Kinematic),
    ("hand", KindName::Hand),
];

const INTERPOLATIONS: &[(&str, Interpolation)] = &[
    ("smooth", Interpolation::Smooth),
    ("linear", Interpolation::Linear),
];

const REPEATS: &[(&str, Repeat)] = &[
    ("once", Repeat::Once),
    ("loop", Repeat::Loop),
    ("pingpong", Repeat::PingPong),
];

/// The keys every `[[props.prop]]` has, as the scene writes them; the keys of its shape and
/// kind are in the tables below.
#[derive(Clone, Debug)]
struct PropKeys {
    name: String,
    shape: ShapeKind,
    kind: KindName,
    density: f32,
    mass: f32,
    position: Vec3,
    rotation_deg: Vec3,
    velocity: Vec3,
    friction: f32,
    restitution: f32,
    angular_damping: f32,
}

impl Default for PropKeys {
    fn default() -> Self {
        PropKeys {
            name: String::new(),
            shape: ShapeKind::Ball,
            kind: KindName::Dynamic,
            density: 500.0,
            mass: 1.0,
            position: Vec3::ZERO,
            rotation_deg: Vec3::ZERO,
            velocity: Vec3::ZERO,
            friction: 0.5,
            restitution: 0.1,
            angular_damping: crate::world::DEFAULT_ANGULAR_DAMPING,
        }
    }
}

const PROP_KEYS: &[Key<PropKeys>] = &[
    key!(string "name" => name, "", "the prop's name (HUD, messages)"),
    key!(choice "shape" => shape, SHAPES, "", "its shape; each has its own keys below"),
    key!(choice "kind" => kind, KINDS, "", "dynamic (rapier and the water move it), kinematic (on keyframes), hand (follows a tracked hand)"),
    key!(f32 "density" => density, Bounds::above_to(0.0, 1e5), "kg/m³", "its density (or give `mass`, not both)"),
    key!(f32 "mass" => mass, Bounds::above_to(0.0, 1e5), "kg", "its mass, instead of `density`"),
    key!(vec3 "position" => position, Bounds::between(-100.0, 100.0), "m", "its centre at the start, inside the tank"),
    key!(vec3 "rotation_deg" => rotation_deg, Bounds::between(-360.0, 360.0), "°", "its orientation: about x, then y, then z"),
    key!(vec3 "velocity" => velocity, Bounds::between(-100.0, 100.0), "m/s", "its velocity at the start"),
    key!(f32 "friction" => friction, Bounds::between(0.0, 10.0), "", "friction against the tank and other props"),
    key!(f32 "restitution" => restitution, Bounds::between(0.0, 1.0), "", "bounciness against the tank and other props"),
    key!(f32 "angular_damping" => angular_damping, Bounds::between(0.0, 1000.0), "1/s", "damping of its spin"),
];

struct BallKeys {
    radius: f32,
}
const BALL_KEYS: &[Key<BallKeys>] = &[key!(f32 "radius" => radius, SIZE, "m", "ball: radius")];
const BALL: BallKeys = BallKeys { radius: 0.05 };

struct CuboidKeys {
    half_extents: Vec3,
}
const CUBOID_KEYS: &[Key<CuboidKeys>] =
    &[key!(vec3 "half_extents" => half_extents, SIZE, "m", "cuboid: half its size on each axis")];
const CUBOID: CuboidKeys = CuboidKeys {
    half_extents: Vec3::splat(0.05),
};

/// A capsule's or a cylinder's sizes.
struct RodKeys {
    half_height: f32,
    radius: f32,
}
const ROD_KEYS: &[Key<RodKeys>] = &[
    key!(f32 "half_height" => half_height, SIZE, "m", "capsule, cylinder: half the length of its axis (y before rotation)"),
    key!(f32 "radius" => radius, SIZE, "m", "capsule, cylinder: radius"),
];
const ROD: RodKeys = RodKeys {
    half_height: 0.05,
    radius: 0.02,
};

struct MeshKeys {
    mesh: String,
    scale: f32,
}
const MESH_KEYS: &[Key<MeshKeys>] = &[
    key!(string "mesh" => mesh, "", "mesh: a .obj or ASCII .ply file relative to the scene's folder; the prop is its convex hull"),
    key!(f32 "scale" => scale, Bounds::above_to(0.0, 1000.0), "", "mesh: the file's units to metres"),
];

struct HandKeys {
    hand_offset: Vec3,
    max_speed: f32,
}
const HAND_KEYS: &[Key<HandKeys>] = &[
    key!(vec3 "hand_offset" => hand_offset, Bounds::between(-10.0, 10.0), "m", "hand: where it goes, from the hand's centre"),
    key!(f32 "max_speed" => max_speed, Bounds::above_to(0.0, 100.0), "m/s", "hand: its speed at most"),
];
const HAND: HandKeys = HandKeys {
    hand_offset: Vec3::ZERO,
    max_speed: 3.0,
};

struct PathKeys {
    interpolation: Interpolation,
    repeat: Repeat,
}
const PATH_KEYS: &[Key<PathKeys>] = &[
    key!(choice "interpolation" => interpolation, INTERPOLATIONS, "", "kinematic: smooth (C¹, at rest at the ends) or linear between keys"),
    key!(choice "repeat" => repeat, REPEATS, "", "kinematic: after the last key"),
];
const PATH: PathKeys = PathKeys {
    interpolation: Interpolation::Smooth,
    repeat: Repeat::Loop,
};

/// A `[[props.prop.key]]` keyframe; position and rotation default to the prop's.
struct KeyframeKeys {
    t: f32,
    position: Vec3,
    rotation_deg: Vec3,
}
const KEYFRAME_KEYS: &[Key<KeyframeKeys>] = &[
    key!(f32 "t" => t, Bounds::between(0.0, 1e6), "s", "kinematic: the key's time, increasing"),
    key!(vec3 "position" => position, Bounds::between(-100.0, 100.0), "m", "kinematic: the prop's centre at t"),
    key!(vec3 "rotation_deg" => rotation_deg, Bounds::between(-360.0, 360.0), "°", "kinematic: its orientation at t"),
];

/// A prop's sizes: positive, at most 10 m.
const SIZE: Bounds = Bounds::above_to(0.0, 10.0);

/// Euler angles in degrees, applied about x, then y, then z (as the stereo calibration).
fn rotation(degrees: Vec3) -> Quat {
    let d = degrees * (std::f32::consts::PI / 180.0);
    Quat::from_euler(EulerRot::ZYX, d.z, d.y, d.x)
}

/// `defaults` with the keys of `table` that `r` has.
fn read<C>(r: &SectionReader, table: &[Key<C>], mut defaults: C) -> C {
    r.read_keys(table, &mut defaults);
    defaults
}

fn read_shape(scene: &SceneCommon, r: &SectionReader, shape: ShapeKind) -> PropShape {
    if !r.contains("shape") {
        r.error(
            "shape",
            format!("missing: {}", schema::choice_names(SHAPES)),
        );
    }
    match shape {
        ShapeKind::Ball => PropShape::Ball {
            radius: read(r, BALL_KEYS, BALL).radius,
        },
        ShapeKind::Cuboid => PropShape::Cuboid {
            half_extents: read(r, CUBOID_KEYS, CUBOID).half_extents,
        },
        ShapeKind::Capsule => {
            let k = read(r, ROD_KEYS, ROD);
            PropShape::Capsule {
                half_height: k.half_height,
                radius: k.radius,
            }
        }
        ShapeKind::Cylinder => {
            let k = read(r, ROD_KEYS, ROD);
            PropShape::Cylinder {
                half_height: k.half_height,
                radius: k.radius,
            }
        }
        ShapeKind::Mesh => {
            let k = read(
                r,
                MESH_KEYS,
                MeshKeys {
                    mesh: String::new(),
                    scale: 1.0,
                },
            );
            let path = scene.info.resolve(&k.mesh);
            let points = if k.mesh.is_empty() {
                r.error(
                    "mesh",
                    "missing: a .obj or ASCII .ply file (relative to the scene file's folder)",
                );
                Vec::new()
            } else {
                match load_mesh_points(&path, k.scale) {
                    Ok(p) => p,
                    Err(e) => {
                        r.error("mesh", e);
                        Vec::new()
                    }
                }
            };
            let shape = PropShape::Hull { points };
            if !k.mesh.is_empty()
                && let Err(e) = shape.to_shared()
                && path.is_file()
            {
                r.error("mesh", e);
            }
            shape
        }
    }
}

/// A prop fits in the tank at its start and at every key of its path (a scene error at
/// `check`, not a failure at start). Shapes that could not be built were reported already.
fn inside_the_tank(spec: &PropSpec, tank: &Tank) -> Result<(), String> {
    let Ok(shape) = spec.shape.to_shared() else {
        return Ok(());
    };
    let mut poses = vec![(spec.position, spec.rotation)];
    if let PropKind::Kinematic(path) = &spec.kind {
        poses.extend(path.keys().iter().map(|k| (k.position, k.rotation)));
    }
    for (x, q) in poses {
        let aabb = shape.compute_aabb(&parry3d::math::Pose::from_parts(x, q));
        if !(aabb.mins.cmpge(tank.min - 1e-4).all() && aabb.maxs.cmple(tank.max + 1e-4).all()) {
            return Err(format!(
                "prop `{}`: at {x} it reaches {}…{}, outside the tank {}…{}",
                spec.name, aabb.mins, aabb.maxs, tank.min, tank.max
            ));
        }
    }
    Ok(())
}

fn read_prop(scene: &SceneCommon, r: &SectionReader, index: usize) -> PropSpec {
    let p = read(
        r,
        PROP_KEYS,
        PropKeys {
            name: format!("prop{index}"),
            position: scene.tank.center(),
            ..Default::default()
        },
    );
    let shape = read_shape(scene, r, p.shape);
    let mass = match (r.contains("density"), r.contains("mass")) {
        (true, true) => {
            r.error("mass", "give density or mass, not both");
            MassSpec::Density(p.density)
        }
        (_, true) => MassSpec::Mass(p.mass),
        _ => MassSpec::Density(p.density),
    };
    let mut position = p.position;
    let mut rot = rotation(p.rotation_deg);
    let kind = match p.kind {
        KindName::Dynamic => PropKind::Dynamic,
        KindName::Hand => {
            if !scene.info.effects.iter().any(|e| e == "stereo") {
                r.error(
                    "kind",
                    "a \"hand\" prop follows the camera: add \"stereo\" to `effects`",
                );
            }
            let k = read(r, HAND_KEYS, HAND);
            PropKind::Hand {
                offset: k.hand_offset,
                max_speed: k.max_speed,
            }
        }
        KindName::Kinematic => {
            let path = read(r, PATH_KEYS, PATH);
            let mut keys = Vec::new();
            for t in r.tables("key") {
                let k = read(
                    &t,
                    KEYFRAME_KEYS,
                    KeyframeKeys {
                        t: 0.0,
                        position,
                        rotation_deg: p.rotation_deg,
                    },
                );
                keys.push(Keyframe {
                    time: k.t,
                    position: k.position,
                    rotation: rotation(k.rotation_deg),
                });
                t.finish();
            }
            match KeyframePath::new(keys, path.interpolation, path.repeat) {
                Ok(path) => {
                    let (x, q) = path.pose_at(0.0);
                    position = x;
                    rot = q;
                    PropKind::Kinematic(path)
                }
                Err(e) => {
                    r.error(
                        "key",
                        format!("{e} (keys are [[props.prop.key]] tables with t and position)"),
                    );
                    PropKind::Dynamic
                }
            }
        }
    };
    PropSpec {
        name: p.name,
        shape,
        mass,
        position,
        rotation: rot,
        linear_velocity: p.velocity,
        kind,
        friction: p.friction,
        restitution: p.restitution,
        angular_damping: p.angular_damping,
    }
}

/// The `[props]` section's own keys.
const KEYS: &[Key<PropsConfig>] = &[
    key!(f32 "added_mass" => added_mass, Bounds::between(0.0, 10.0), "", "C in the virtual added mass C ρ0 V w of the coupling (0: off)"),
    key!(f32 "touch_strength" => touch_strength, Bounds::between(0.0, 1e4), "× threshold", "light stimulus of a prop moving at speed_for_double"),
    key!(f32 "speed_for_double" => speed_for_double, Bounds::above_to(0.0, 100.0), "m/s", "prop speed at which the stimulus is touch_strength (0 at rest)"),
    key!(f32 "min_touch_speed" => min_touch_speed, Bounds::between(0.0, 100.0), "m/s", "a slower prop is no stimulus"),
    key!(f32 "min_impact_speed" => min_impact_speed, Bounds::between(0.0, 100.0), "m/s", "a contact that starts slower is no impact (sound's /prop/impact)"),
];

impl Effect for PropsPlugin {
    fn keys() -> Vec<KeyDoc> {
        let mut rows = schema::doc_rows(KEYS, &PropsConfig::default());
        rows.push(KeyDoc::other(
            "prop",
            "`[[props.prop]]` tables, keys below",
            "the props (at least one)",
        ));
        let mut prop = schema::doc_rows_in("prop", PROP_KEYS, &PropKeys::default());
        for row in &mut prop {
            match row.key.as_str() {
                "prop.name" => *row = row.clone().default_in_words("prop<i>"),
                "prop.shape" => *row = row.clone().default_in_words("required"),
                "prop.position" => *row = row.clone().default_in_words("the tank's centre"),
                _ => {}
            }
        }
        rows.extend(prop);
        rows.extend(schema::doc_rows_in("prop", BALL_KEYS, &BALL));
        rows.extend(schema::doc_rows_in("prop", CUBOID_KEYS, &CUBOID));
        rows.extend(schema::doc_rows_in("prop", ROD_KEYS, &ROD));
        let mesh = MeshKeys {
            mesh: String::new(),
            scale: 1.0,
        };
        rows.extend(schema::doc_rows_in("prop", MESH_KEYS, &mesh));
        rows.extend(schema::doc_rows_in("prop", HAND_KEYS, &HAND));
        rows.extend(schema::doc_rows_in("prop", PATH_KEYS, &PATH));
        rows.push(KeyDoc::other(
            "prop.key",
            "`[[props.prop.key]]` tables, keys below",
            "kinematic: the keyframes (at least two)",
        ));
        let keyframe = KeyframeKeys {
            t: 0.0,
            position: Vec3::ZERO,
            rotation_deg: Vec3::ZERO,
        };
        for row in schema::doc_rows_in("prop.key", KEYFRAME_KEYS, &keyframe) {
            rows.push(match row.key.as_str() {
                "prop.key.t" => row,
                _ => row.default_in_words("the prop's"),
            });
        }
        rows
    }

    const NAME: &'static str = "props";
    const SUMMARY: &'static str = "rigid props (rapier3d): balls, paddles, sticks and meshes that float, sink and stir the water, coupled both ways";
    const REQUIRES: &'static [&'static str] = &["water"];

    fn from_scene(scene: &SceneCommon, r: &SectionReader) -> Self {
        let d = PropsConfig::default();
        let mut props = Vec::new();
        for (i, p) in r.tables("prop").iter().enumerate() {
            let spec = read_prop(scene, p, i);
            if let Err(e) = inside_the_tank(&spec, &scene.tank) {
                p.error("position", e);
            }
            // Sampled at the water's spacing (read first: props require water).
            let sampling = p.sink().particles().water_sampling;
            if let Some((s, h)) = sampling {
                let layers = shape::boundary_layers(s, h);
                let (cells, particles) = shape::boundary_estimate(&spec.shape, s, layers);
                let claimed = p
                    .sink()
                    .particles()
                    .claim(format!("in prop `{}`", spec.name), particles);
                if cells > shape::MAX_PROP_LATTICE_CELLS {
                    p.error(
                        "shape",
                        format!(
                            "prop `{}` spans {cells:.3e} cells of the water's {s} m spacing; at most {:.0e} (a smaller prop or a larger spacing)",
                            spec.name,
                            shape::MAX_PROP_LATTICE_CELLS
                        ),
                    );
                } else if let Err(e) = claimed {
                    p.error("shape", format!("prop `{}`: the scene has {e}", spec.name));
                }
            }
            if props.iter().any(|q: &PropSpec| q.name == spec.name) {
                p.error("name", format!("a second prop called {:?}", spec.name));
            }
            props.push(spec);
            p.finish();
        }
        if props.is_empty() {
            r.error(
                "prop",
                "no props: add [[props.prop]] tables (or drop \"props\" from `effects`)",
            );
        }
        let mut config = PropsConfig { props, ..d };
        r.read_keys(KEYS, &mut config);
        PropsPlugin { config }
    }
}

impl Plugin for PropsPlugin {
    fn build(&self, app: &mut App) {
        let tank = *app.world().resource::<Tank>();
        noctiluca_signals::register(app);
        let Some(mut water) = app.world_mut().get_resource_mut::<WaterBuilder>() else {
            return startup_error(app, "props: the water did not start");
        };
        let props = Props::new(self.config.clone(), &tank, &mut water);
        match props {
            Ok(props) => {
                tracing::info!(
                    "props: {} props, {} boundary particles",
                    props.props().len(),
                    props.boundary_particles()
                );
                // Staggered coupling meets the water at the ends of each props step: stepped
                // once per frame, a frame of several fixed steps (a window or `--realtime`
                // catching up) would hand the bodies a force a whole frame old. At 1/15 s a
                // float bobbing in `scenes/props.toml` was thrown out of the water and
                // pushed to the floor; at 1/60 s it bobs (`coupling`).
                app.world_mut().resource_mut::<Stepping>().per_fixed_step();
                app.insert_resource(props).add_systems(
                    Step,
                    step_props.in_set(PropsSet::Step).before(WaterSet::Step),
                );
            }
            Err(e) => startup_error(app, format!("props: {e}")),
        }
    }
}

/// One run of the engine's `Step` schedule (one fixed step: the props plugin asks the
/// engine for [`Stepping::per_fixed_step`]). The frame's stimuli and surface points are made
/// at its last step, its impacts at each.
fn step_props(
    mut props: ResMut<Props>,
    mut water: ResMut<Water>,
    step: Res<StepTime>,
    tracked: Res<TrackedHands>,
    mut touches: MessageWriter<Touch>,
    mut impacts: MessageWriter<PropImpact>,
    mut surfaces: ResMut<PropSurfaces>,
    mut diag: ResMut<Diagnostics>,
    mut hands: Local<Vec<HandTarget>>,
    mut scratch: Local<Vec<Touch>>,
    mut frame_ms: Local<f64>,
) {
    let t0 = Instant::now();
    if step.is_first() {
        hands.clear();
        hands.extend(tracked.present().iter().map(|h| HandTarget {
            position: h.centroid,
        }));
        *frame_ms = 0.0;
    }
    props.step(&mut water, step.dt as f32, &hands);
    impacts.write_batch(props.impacts().iter().cloned());
    if !step.is_last() {
        *frame_ms += t0.elapsed().as_secs_f64() * 1e3;
        return;
    }
    scratch.clear();
    props.touches(&mut scratch);
    touches.write_batch(scratch.drain(..));
    props.surface_points(&mut surfaces.points);
    diag.record(
        "props.step_ms",
        *frame_ms + t0.elapsed().as_secs_f64() * 1e3,
    );
    let wet = props
        .props()
        .iter()
        .filter(|p| p.fluid.wetted > 0.0)
        .count();
    let fastest = (0..props.props().len())
        .map(|i| props.velocity(i).0.length())
        .fold(0.0f32, f32::max);
    diag.set_status(
        "props",
        format!(
            "{} props, {wet} in the water, fastest {fastest:.2} m/s",
            props.props().len()
        ),
    );
}
