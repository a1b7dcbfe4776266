//! The `props` effect: scene section, set-up and the per-frame system.

use std::time::Instant;

use glam::{EulerRot, Quat};
use noctiluca_engine::key;
use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::schema::{self, Key, KeyDoc};
use noctiluca_signals::{Touch, TrackedHands};
use noctiluca_sph::{Water, WaterBuilder, WaterSet};

use crate::path::{Interpolation, Keyframe, KeyframePath, Repeat};
use crate::shape::{PropShape, load_mesh_points};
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

#[derive(Clone, Copy)]
enum ShapeKind {
    Ball,
    Cuboid,
    Capsule,
    Cylinder,
    Mesh,
}

#[derive(Clone, Copy)]
enum KindName {
    Dynamic,
    Kinematic,
    Hand,
}

/// Euler angles in degrees, applied about x, then y, then z (as the stereo calibration).
fn rotation(r: &SectionReader, key: &'static str) -> Quat {
    let d =
        r.vec3(key, Vec3::ZERO, Bounds::between(-360.0, 360.0)) * (std::f32::consts::PI / 180.0);
    Quat::from_euler(EulerRot::ZYX, d.z, d.y, d.x)
}

fn read_shape(scene: &SceneCommon, r: &SectionReader) -> PropShape {
    let size = Bounds::above_to(0.0, 10.0);
    let kind = r.choice(
        "shape",
        ShapeKind::Ball,
        &[
            ("ball", ShapeKind::Ball),
            ("cuboid", ShapeKind::Cuboid),
            ("capsule", ShapeKind::Capsule),
            ("cylinder", ShapeKind::Cylinder),
            ("mesh", ShapeKind::Mesh),
        ],
    );
    if !r.contains("shape") {
        r.error(
            "shape",
            "missing: one of \"ball\", \"cuboid\", \"capsule\", \"cylinder\", \"mesh\"",
        );
    }
    match kind {
        ShapeKind::Ball => PropShape::Ball {
            radius: r.f32("radius", 0.05, size),
        },
        ShapeKind::Cuboid => PropShape::Cuboid {
            half_extents: r.vec3("half_extents", Vec3::splat(0.05), size),
        },
        ShapeKind::Capsule => PropShape::Capsule {
            half_height: r.f32("half_height", 0.05, size),
            radius: r.f32("radius", 0.02, size),
        },
        ShapeKind::Cylinder => PropShape::Cylinder {
            half_height: r.f32("half_height", 0.05, size),
            radius: r.f32("radius", 0.02, size),
        },
        ShapeKind::Mesh => {
            let file = r.string("mesh", "");
            let scale = r.f32("scale", 1.0, Bounds::above_to(0.0, 1000.0));
            let path = std::path::PathBuf::from(&file);
            let path = if path.is_absolute() {
                path
            } else {
                scene
                    .info
                    .path
                    .parent()
                    .map(|d| d.join(&path))
                    .unwrap_or(path)
            };
            let points = if file.is_empty() {
                r.error(
                    "mesh",
                    "missing: a .obj or ASCII .ply file (relative to the scene file's folder)",
                );
                Vec::new()
            } else {
                match load_mesh_points(&path, scale) {
                    Ok(p) => p,
                    Err(e) => {
                        r.error("mesh", e);
                        Vec::new()
                    }
                }
            };
            let shape = PropShape::Hull { points };
            if r.contains("mesh")
                && !file.is_empty()
                && let Err(e) = shape.to_shared()
                && path.is_file()
            {
                r.error("mesh", e);
            }
            shape
        }
    }
}

fn read_prop(scene: &SceneCommon, r: &SectionReader, index: usize) -> PropSpec {
    let name = r.string("name", &format!("prop{index}"));
    let shape = read_shape(scene, r);
    let mass = match (r.contains("density"), r.contains("mass")) {
        (true, true) => {
            r.error("mass", "give density or mass, not both");
            MassSpec::Density(500.0)
        }
        (_, true) => MassSpec::Mass(r.f32("mass", 1.0, Bounds::above_to(0.0, 1e5))),
        _ => MassSpec::Density(r.f32("density", 500.0, Bounds::above_to(0.0, 1e5))),
    };
    let kind_name = r.choice(
        "kind",
        KindName::Dynamic,
        &[
            ("dynamic", KindName::Dynamic),
            ("kinematic", KindName::Kinematic),
            ("hand", KindName::Hand),
        ],
    );
    let mut position = r.vec3(
        "position",
        scene.tank.center(),
        Bounds::between(-100.0, 100.0),
    );
    let mut rot = rotation(r, "rotation_deg");
    let kind = match kind_name {
        KindName::Dynamic => PropKind::Dynamic,
        KindName::Hand => {
            if !scene.info.effects.iter().any(|e| e == "stereo") {
                r.error(
                    "kind",
                    "a \"hand\" prop follows the camera: add \"stereo\" to `effects`",
                );
            }
            PropKind::Hand {
                offset: r.vec3("hand_offset", Vec3::ZERO, Bounds::between(-10.0, 10.0)),
                max_speed: r.f32("max_speed", 3.0, Bounds::above_to(0.0, 100.0)),
            }
        }
        KindName::Kinematic => {
            let interpolation = r.choice(
                "interpolation",
                Interpolation::Smooth,
                &[
                    ("smooth", Interpolation::Smooth),
                    ("linear", Interpolation::Linear),
                ],
            );
            let repeat = r.choice(
                "repeat",
                Repeat::Loop,
                &[
                    ("once", Repeat::Once),
                    ("loop", Repeat::Loop),
                    ("pingpong", Repeat::PingPong),
                ],
            );
            let mut keys = Vec::new();
            for k in r.tables("key") {
                keys.push(Keyframe {
                    time: k.f32("t", 0.0, Bounds::between(0.0, 1e6)),
                    position: k.vec3("position", position, Bounds::between(-100.0, 100.0)),
                    rotation: if k.contains("rotation_deg") {
                        rotation(&k, "rotation_deg")
                    } else {
                        rot
                    },
                });
                k.finish();
            }
            match KeyframePath::new(keys, interpolation, repeat) {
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
        name,
        shape,
        mass,
        position,
        rotation: rot,
        linear_velocity: r.vec3("velocity", Vec3::ZERO, Bounds::between(-100.0, 100.0)),
        kind,
        friction: r.f32("friction", 0.5, Bounds::between(0.0, 10.0)),
        restitution: r.f32("restitution", 0.1, Bounds::between(0.0, 1.0)),
        angular_damping: r.f32(
            "angular_damping",
            crate::world::DEFAULT_ANGULAR_DAMPING,
            Bounds::between(0.0, 1000.0),
        ),
    }
}

/// The `[props]` section's own keys (each `[[props.prop]]` table is read in code: its keys
/// depend on its shape and kind).
const KEYS: &[Key<PropsConfig>] = &[
    key!(f32 "added_mass" => added_mass, Bounds::between(0.0, 10.0), "", "C in the virtual added mass C ρ0 V w of the coupling (0: off)"),
    key!(f32 "touch_strength" => touch_strength, Bounds::between(0.0, 1e4), "× threshold", "light stimulus of a prop moving at speed_for_double"),
    key!(f32 "speed_for_double" => speed_for_double, Bounds::above_to(0.0, 100.0), "m/s", "prop speed at which the stimulus is touch_strength (0 at rest)"),
    key!(f32 "min_touch_speed" => min_touch_speed, Bounds::between(0.0, 100.0), "m/s", "a slower prop is no stimulus"),
];

impl Effect for PropsPlugin {
    fn keys() -> Vec<KeyDoc> {
        let mut rows = schema::doc_rows(KEYS, &PropsConfig::default());
        rows.push(KeyDoc::other(
            "prop",
            "tables: `name`, `shape` (ball, cuboid, capsule, cylinder, mesh) and its sizes, `density` or `mass`, `kind` (dynamic, kinematic with `[[props.prop.key]]`, hand), `position`, `rotation_deg`, `velocity`, `friction`, `restitution`, `angular_damping`",
            "the props (at least one)",
        ));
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
                app.insert_resource(props).add_systems(
                    Frame,
                    step_props
                        .in_set(PropsSet::Step)
                        .in_set(Phase::Simulate)
                        .before(WaterSet::Step),
                );
            }
            Err(e) => startup_error(app, format!("props: {e}")),
        }
    }
}

fn step_props(
    mut props: ResMut<Props>,
    mut water: ResMut<Water>,
    clock: Res<SimClock>,
    tracked: Res<TrackedHands>,
    mut touches: MessageWriter<Touch>,
    mut diag: ResMut<Diagnostics>,
    mut hands: Local<Vec<HandTarget>>,
    mut scratch: Local<Vec<Touch>>,
) {
    let dt = clock.frame_dt() as f32;
    let t0 = Instant::now();
    hands.clear();
    hands.extend(tracked.present().iter().map(|h| HandTarget {
        position: h.centroid,
    }));
    props.step(&mut water, dt, &hands);
    scratch.clear();
    props.touches(&mut scratch);
    touches.write_batch(scratch.drain(..));
    diag.record("props.step_ms", t0.elapsed().as_secs_f64() * 1e3);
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
