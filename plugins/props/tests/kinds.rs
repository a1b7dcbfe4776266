//! The three kinds of prop and the glow stimulus, on the CPU backend (the coupling itself
//! is tested on both in `coupling.rs` and `hard_cases.rs`): a kinematic prop follows its
//! path exactly, a hand prop follows the nearest tracked hand at its speed limit and stays
//! put without one, a dynamic prop out of the water falls freely (the virtual added mass
//! is only where the water is), and only a prop moving through the water lights it.

mod common;
use common::*;
use glam::{Quat, Vec3};
use noctiluca_engine::scene::Tank;
use noctiluca_props::HandTarget;
use noctiluca_props::path::{Interpolation, Keyframe, KeyframePath, Repeat};
use noctiluca_props::prelude::*;
use noctiluca_signals::{Touch, TouchSource};
use noctiluca_sph::Backend;

const S: f32 = 0.025;

fn tank() -> Tank {
    Tank::new(Vec3::ZERO, Vec3::new(0.5, 0.5, 0.3))
}

#[test]
fn kinematic_props_follow_their_path() {
    let key = |t: f32, x: f32, deg: f32| Keyframe {
        time: t,
        position: Vec3::new(x, 0.1, 0.15),
        rotation: Quat::from_rotation_y(deg.to_radians()),
    };
    let path = KeyframePath::new(
        vec![key(0.0, 0.1, 0.0), key(0.5, 0.3, 45.0), key(1.0, 0.2, 90.0)],
        Interpolation::Smooth,
        Repeat::Loop,
    )
    .unwrap();
    let spec = PropSpec::dynamic(
        "stick",
        PropShape::Cylinder {
            half_height: 0.05,
            radius: 0.02,
        },
        MassSpec::Density(RHO0),
        Vec3::new(0.1, 0.1, 0.15),
    )
    .with_kind(PropKind::Kinematic(path.clone()));
    let mut w = World::new(Backend::Cpu, params(S), tank(), 0.15, vec![spec]);
    for f in 1..=50 {
        w.frame();
        let t = f as f32 * FRAME;
        let (x, q) = w.pose("stick");
        let (px, pq) = path.pose_at(t);
        assert!((x - px).length() < 1e-4, "t = {t}: {x} vs {px}");
        assert!(1.0 - q.dot(pq).abs() < 1e-6, "t = {t}: {q} vs {pq}");
    }
}

#[test]
fn hand_props_follow_the_nearest_hand_and_wait_without_one() {
    let start = Vec3::new(0.25, 0.3, 0.15);
    let spec = PropSpec::dynamic(
        "hand",
        PropShape::Ball { radius: 0.03 },
        MassSpec::Density(RHO0),
        start,
    )
    .with_kind(PropKind::Hand {
        offset: Vec3::new(0.0, -0.02, 0.0),
        max_speed: 1.0,
    });
    let mut w = World::new(Backend::Cpu, params(S), tank(), 0.15, vec![spec]);
    let near = HandTarget {
        position: Vec3::new(0.35, 0.3, 0.15),
    };
    let far = HandTarget {
        position: Vec3::new(0.05, 0.05, 0.05),
    };
    // 1 m/s: 1/60 m per frame towards the nearer hand (0.1 m away, plus the offset).
    w.props.step(&mut w.water, FRAME, &[far, near]);
    w.water.advance(FRAME);
    let (x, _) = w.pose("hand");
    let to = near.position + Vec3::new(0.0, -0.02, 0.0) - start;
    let expect = start + to.normalize() * FRAME;
    assert!((x - expect).length() < 1e-4, "{x} vs {expect}");
    for _ in 0..30 {
        w.props.step(&mut w.water, FRAME, &[far, near]);
        w.water.advance(FRAME);
    }
    let (x, _) = w.pose("hand");
    assert!(
        (x - (near.position + Vec3::new(0.0, -0.02, 0.0))).length() < 1e-3,
        "arrived: {x}"
    );
    // No hand: it stays.
    for _ in 0..10 {
        w.props.step(&mut w.water, FRAME, &[]);
        w.water.advance(FRAME);
    }
    let (y, _) = w.pose("hand");
    assert!((y - x).length() < 1e-5, "{x} → {y}");
}

#[test]
fn a_dry_prop_falls_freely() {
    let y0 = 0.45;
    let spec = ball("ball", 0.03, 0.1 * RHO0, Vec3::new(0.25, y0, 0.15));
    let mut w = World::new(Backend::Cpu, params(S), tank(), 0.1, vec![spec]);
    w.run(12);
    let t = 12.0 * FRAME;
    let (x, _) = w.pose("ball");
    let expect = y0 - 0.5 * 9.81 * t * t;
    // Rapier's symplectic Euler drops a little further than the exact parabola.
    assert!((x.y - expect).abs() < 0.01, "{} vs {expect}", x.y);
    assert_eq!(w.props.props()[0].fluid.wetted, 0.0);
}

#[test]
fn only_a_prop_moving_through_the_water_lights_it() {
    let path = KeyframePath::new(
        vec![
            Keyframe {
                time: 0.0,
                position: Vec3::new(0.1, 0.08, 0.15),
                rotation: Quat::IDENTITY,
            },
            Keyframe {
                time: 1.0,
                position: Vec3::new(0.4, 0.08, 0.15),
                rotation: Quat::IDENTITY,
            },
        ],
        Interpolation::Linear,
        Repeat::Once,
    )
    .unwrap();
    let dry_path = KeyframePath::new(
        path.keys()
            .iter()
            .map(|k| Keyframe {
                position: k.position + Vec3::new(0.0, 0.27, 0.0),
                ..*k
            })
            .collect(),
        Interpolation::Linear,
        Repeat::Once,
    )
    .unwrap();
    let props = vec![
        PropSpec::dynamic(
            "stirrer",
            PropShape::Ball { radius: 0.04 },
            MassSpec::Density(RHO0),
            Vec3::new(0.1, 0.08, 0.15),
        )
        .with_kind(PropKind::Kinematic(path)),
        // Resting on the floor, fully under water, and still (away from the stirrer).
        ball("rock", 0.04, 3.0 * RHO0, Vec3::new(0.4, 0.04, 0.3)),
        // Moving as fast, but in the air.
        PropSpec::dynamic(
            "dry",
            PropShape::Ball { radius: 0.03 },
            MassSpec::Density(RHO0),
            Vec3::new(0.1, 0.35, 0.15),
        )
        .with_kind(PropKind::Kinematic(dry_path)),
    ];
    let tank = Tank::new(Vec3::ZERO, Vec3::new(0.5, 0.5, 0.4));
    let mut w = World::new(Backend::Cpu, params(S), tank, 0.15, props);
    w.run(30);
    let mut t: Vec<Touch> = Vec::new();
    w.props.touches(&mut t);
    assert_eq!(t.len(), 1, "{t:?}");
    let stirrer = w.props.find("stirrer").unwrap();
    let (x, _) = w.props.pose(stirrer);
    assert!((t[0].center - x).length() < 1e-4);
    assert_eq!(t[0].source, TouchSource::Prop);
    // 0.3 m/s through the water: strength 2 · 0.3 / 0.5.
    assert!((t[0].strength - 1.2).abs() < 0.05, "{}", t[0].strength);
}

/// A ball dropped onto the dry floor of the tank makes one impact, at the floor below it,
/// at the speed it fell to (√(2 g h)), reported once; lying there makes none. Its surface
/// points are where the ball is.
#[test]
fn a_dropped_ball_makes_one_impact_at_its_falling_speed() {
    let r = 0.03;
    let start = Vec3::new(0.3, 0.3, 0.15);
    let water = water_block(Backend::Cpu, params(S), tank(), Vec3::splat(0.05));
    let mut w = World::with_water(water, tank(), vec![ball("ball", r, 500.0, start)]);
    let mut impacts = Vec::new();
    let mut replayed = 0;
    for _ in 0..90 {
        w.frame();
        impacts.extend(w.props.impacts().iter().cloned());
        // A step of no time after it (a realtime frame faster than the fixed step) has
        // none of its own.
        w.props.step(&mut w.water, 0.0, &[]);
        replayed += w.props.impacts().len();
    }
    assert_eq!(replayed, 0, "impacts reported again by a step of no time");
    let first = impacts
        .first()
        .unwrap_or_else(|| panic!("no impact; ball at {:?}", w.pose("ball").0));
    assert_eq!(
        (first.prop.as_str(), first.other.as_str()),
        ("ball", "tank")
    );
    let fall = start.y - r;
    let expected = (2.0 * 9.81 * fall).sqrt();
    assert!(
        (first.speed - expected).abs() < 0.15 * expected,
        "impact at {} m/s, expected about {expected}",
        first.speed
    );
    assert!(
        first.position.y.abs() < 0.01 && (first.position.x - start.x).abs() < 0.01,
        "{:?}",
        first.position
    );
    // Bounces are slower each time; once at rest nothing more.
    assert!(
        impacts.iter().skip(1).all(|i| i.speed < first.speed),
        "{impacts:?}"
    );
    for _ in 0..60 {
        w.frame();
        assert!(w.props.impacts().is_empty(), "{:?}", w.props.impacts());
    }
    let mut pts = Vec::new();
    w.props.surface_points(&mut pts);
    let (c, _) = w.pose("ball");
    assert!(pts.len() > 20);
    assert!(
        pts.iter().all(|p| (p.distance(c) - r).abs() < S),
        "surface points on the ball"
    );
}
