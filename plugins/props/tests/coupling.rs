//! Props in water with physical meaning: Archimedes (floating and sinking), a paddle
//! stroke, a drop without leaks, and a thin wall that holds water back. Each runs its whole
//! course on the CPU; the GPU follows the CPU through each one's first frames, where the
//! props couple to the water (`common::gpu_follows_cpu`), at the coarser spacing
//! [`S_GPU`].
//!
//! Resolution: spacing s = 2 cm, balls of radius 3 s, so a case is a few thousand
//! particles. At this resolution the water's pressure on a body is too high by a third
//! (the near-wall layer of `noctiluca-sph`, measured on a held box in its `bodies.rs`:
//! 1.33 ρ0 g V), so a ball of 0.5 ρ0 floats higher than half submerged: measured 0.375 of
//! its diameter under the surface at R = 3 s and 0.44 at R = 4 s (s = 1.5 cm), converging
//! on ½ as the resolution grows. The tolerance below, [0.3, 0.6] of the diameter, holds
//! this resolution's error and fails a wrong sign, a missing added-mass term (it shakes),
//! or a force twice too small or large (sunk, or riding on the surface).

mod common;
use common::*;
use glam::{Quat, Vec3};
use noctiluca_engine::scene::Tank;
use noctiluca_props::path::{Interpolation, Keyframe, KeyframePath, Repeat};
use noctiluca_props::prelude::*;
use noctiluca_sph::{Backend, SphParams};

const S: f32 = 0.02;

// The GPU-follows-CPU runs below use `S_GPU` (common): the three took 88, 125 and 19 s at
// 2 cm, 23, 35 and 6 s at 3 cm. At 3 cm the water's first frame throws the half-submerged
// 0.75 ρ0 cube up (68 N on 0.75 kg), which found a GPU-only fault the 2 cm runs never
// reached: the limiter held the cube to the GPU's frame-old report of the water's speed,
// and the backends' cubes parted by 10 cm in 10 frames.

/// How far apart the GPU and the CPU may take the water (the RMS velocity difference by
/// particle over the RMS speed) over a scenario's first frames (`common::gpu_follows_cpu`;
/// the props' bounds are each test's own). Measured at [`S_GPU`] in four runs: 0.020–0.026
/// (paddle), 0.0045–0.0082 (drop); at 2 cm 0.10 and 0.11. The difference starts at 3e-4
/// after one frame and grows by rounding amplified in the flow, not from a first-frame
/// offset; a coupling term missing on one backend (a paddle that does not push, a body that
/// feels no water) gives ~1 and moves the dynamic props by centimetres.
const GPU_WATER_TOLERANCE: f32 = 0.15;

const FLOAT_LEVEL: f32 = 0.2;
const FLOAT_R: f32 = 0.06;
const CUBE_HALF: f32 = 0.05;

/// Two balls and two cubes of 0.25–2 ρ0 let go at the surface of still water.
fn floating_world(backend: Backend, params: SphParams) -> World {
    let tank = Tank::new(Vec3::ZERO, Vec3::new(0.6, 0.4, 0.4));
    let (level, r, h) = (FLOAT_LEVEL, FLOAT_R, CUBE_HALF);
    let props = vec![
        ball("float", r, 0.5 * RHO0, Vec3::new(0.13, level + 0.01, 0.12)),
        ball("sink", r, 2.0 * RHO0, Vec3::new(0.13, level, 0.28)),
        cube("light", h, 0.25 * RHO0, Vec3::new(0.45, level + 0.02, 0.12)),
        cube("heavier", h, 0.75 * RHO0, Vec3::new(0.45, level, 0.28)),
    ];
    World::new(backend, params, tank, level, props)
}

fn floating_and_sinking(backend: Backend) {
    let (r, h) = (FLOAT_R, CUBE_HALF);
    let mut w = floating_world(backend, params(S));
    let mut sub = Vec::new();
    let mut y_float = Vec::new();
    for f in 0..150 {
        w.frame();
        if f >= 120 && f % 5 == 0 {
            let (x, _) = w.pose("float");
            let surface = w.surface(x, 2.0 * r);
            sub.push((surface - (x.y - r)) / (2.0 * r));
            y_float.push(x.y);
        }
    }
    let mean = sub.iter().sum::<f32>() / sub.len() as f32;
    eprintln!("{backend:?}: ball of 0.5 ρ0: {mean:.3} of its diameter submerged ({sub:?})");
    assert!(
        (0.3..0.6).contains(&mean),
        "{backend:?}: submerged share {mean}"
    );
    // At rest, not bobbing: over the last half second it moves less than a spacing.
    let spread = y_float.iter().cloned().fold(f32::MIN, f32::max)
        - y_float.iter().cloned().fold(f32::MAX, f32::min);
    assert!(
        spread < S,
        "{backend:?}: floating ball still moves by {spread} m"
    );

    // The 2 ρ0 ball rests on the floor: its bottom within a spacing of it, at rest.
    let i = w.props.find("sink").unwrap();
    let (x, _) = w.props.pose(i);
    let (v, _) = w.props.velocity(i);
    eprintln!("{backend:?}: heavy ball at {x}, {v} m/s");
    assert!(
        x.y - r < S,
        "{backend:?}: heavy ball not on the floor: y = {}",
        x.y
    );
    assert!(v.length() < 0.05, "{backend:?}: heavy ball moving at {v}");

    // Cubes: the lighter floats higher, both float.
    let (light, _) = w.pose("light");
    let (heavier, _) = w.pose("heavier");
    eprintln!(
        "{backend:?}: cube centres: 0.25 ρ0 at {}, 0.75 ρ0 at {}",
        light.y, heavier.y
    );
    assert!(
        light.y > heavier.y + 0.02,
        "{backend:?}: {} vs {}",
        light.y,
        heavier.y
    );
    assert!(
        heavier.y - h > 2.0 * S,
        "{backend:?}: the 0.75 ρ0 cube sank"
    );
    for (name, _) in [("light", 0), ("heavier", 1), ("float", 2)] {
        let inside = w.inside(name, S);
        assert!(
            inside == 0,
            "{backend:?}: {inside} fluid particles deep inside {name}"
        );
    }
}

#[test]
fn floating_and_sinking_cpu() {
    floating_and_sinking(Backend::Cpu);
}

/// The first third of a second, while the props settle into the water, on both backends:
/// the props, whose poses the water's forces decide, must follow. (The water itself is
/// nearly still here, so its per-particle differences, measured against its own small RMS
/// speed, are rounding noise: 0.20 and 0.47 in two runs. The driven water of the paddle and
/// the drop is compared below.)
///
/// The props' poses parted by 0.043–0.071 mm in four runs at [`S_GPU`] (at 2 cm, before
/// the limiter's fix, by 0.13–0.21 mm in three runs and by 1.63 mm in a CI run: the GPU's
/// summation order differs from run to run). The bound is a fifth of a spacing, and, as for
/// the drop below, the test checks that it is small beside what the water did: the velocity
/// it took from the sinking ball (against free fall) would move a ball that felt no water
/// by several times the bound in one frame.
#[test]
fn floating_and_sinking_gpu_follows_cpu() {
    const FRAMES: usize = 20;
    const BOUND: f32 = 0.2 * S_GPU;
    let Lockstep { props: dx, cpu, .. } = gpu_follows_cpu(floating_world, params(S_GPU), FRAMES, 5);
    let (v, _) = cpu.props.velocity(cpu.props.find("sink").unwrap());
    let free_fall = params(S).gravity * (FRAMES as f32 * FRAME);
    let taken = (v - free_fall).length();
    eprintln!(
        "floating: GPU−CPU props {dx:.2e} m; the water took {taken:.3} m/s from the sinking ball"
    );
    assert!(
        taken * FRAME > 3.0 * BOUND,
        "the water barely held the ball ({taken} m/s): the comparison shows nothing"
    );
    assert!(dx < BOUND, "the props part by {dx} m");
}

fn paddle(duration: f32, distance: f32, x0: f32) -> PropSpec {
    let key = |t: f32, x: f32| Keyframe {
        time: t,
        position: Vec3::new(x, 0.1, 0.2),
        rotation: Quat::IDENTITY,
    };
    let path = KeyframePath::new(
        vec![key(0.0, x0), key(duration, x0 + distance)],
        Interpolation::Smooth,
        Repeat::Once,
    )
    .unwrap();
    PropSpec::dynamic(
        "paddle",
        PropShape::Cuboid {
            half_extents: Vec3::new(0.015, 0.06, 0.1),
        },
        MassSpec::Density(RHO0),
        Vec3::new(x0, 0.1, 0.2),
    )
    .with_kind(PropKind::Kinematic(path))
}

fn max_speed(w: &mut World) -> f32 {
    let (_, v) = w.fluid();
    v.iter().map(|v| v.length()).fold(0.0, f32::max)
}

/// A paddle moved 0.2 m in +x over 0.5 s through still water pushes it along; after it
/// stops, the water comes back to rest. (In a closed tank the mean velocity would be
/// zero for a body filling a cross-section; this paddle fills a third of it and sits in
/// the lower half, so the water ahead of it moves with it and the mean flow follows.)
fn paddle_world(backend: Backend, params: SphParams) -> World {
    let tank = Tank::new(Vec3::ZERO, Vec3::new(0.6, 0.3, 0.4));
    World::new(backend, params, tank, 0.24, vec![paddle(0.5, 0.2, 0.15)])
}

fn paddle_stroke(backend: Backend) {
    let mut w = paddle_world(backend, params(S));
    w.run(15);
    // Half-way through: the water in front of the paddle moves in +x.
    let (x, _) = w.pose("paddle");
    let (p, v) = w.fluid();
    let ahead: Vec<Vec3> = p
        .iter()
        .zip(&v)
        .filter(|(p, _)| {
            p.x > x.x + 0.02 && p.x < x.x + 0.1 && (p.z - 0.2).abs() < 0.08 && p.y < 0.16
        })
        .map(|(_, v)| *v)
        .collect();
    let ahead_v = ahead.iter().sum::<Vec3>() / ahead.len().max(1) as f32;
    eprintln!(
        "{backend:?}: paddle at {x}; {} particles ahead move at {ahead_v}",
        ahead.len()
    );
    assert!(ahead.len() > 20);
    // The paddle moves at ~0.6 m/s mid-stroke (smooth start and stop).
    assert!(
        ahead_v.x > 0.1,
        "{backend:?}: water ahead of the paddle {ahead_v}"
    );
    assert!(
        ahead_v.x > 3.0 * ahead_v.y.abs().max(ahead_v.z.abs()),
        "{backend:?}: {ahead_v}"
    );
    let peak = max_speed(&mut w);
    w.run(15 + 150);
    let rest = max_speed(&mut w);
    eprintln!("{backend:?}: max speed mid-stroke {peak}, 2.5 s after the stroke {rest}");
    assert!(
        rest < 0.25 * peak,
        "{backend:?}: water still moving at {rest} m/s"
    );
}

#[test]
fn paddle_stroke_cpu() {
    paddle_stroke(Backend::Cpu);
}

/// The stroke's first 0.4 s on both backends: the paddle is kinematic, so the water it
/// pushes is what must follow.
#[test]
fn paddle_stroke_gpu_follows_cpu() {
    let Lockstep {
        props: dx,
        water: dv,
        ..
    } = gpu_follows_cpu(paddle_world, params(S_GPU), 24, 6);
    eprintln!("paddle: GPU−CPU props {dx:.2e} m, water {dv:.2e} of its RMS speed");
    assert!(dx < 1e-5, "the kinematic paddle parts by {dx} m");
    assert!(
        dv < GPU_WATER_TOLERANCE,
        "the water parts by {dv} of its RMS speed"
    );
}

/// A ball of 2 ρ0 dropped from 0.2 m above the surface splashes (water rises well above
/// the surface) and no fluid particle ends up inside it; a thin wall (one spacing thick)
/// swinging back and forth keeps the water on its side.
const LEAK_LEVEL: f32 = 0.16;

/// A ball above water kept left of a swinging thin wall.
fn leak_world(backend: Backend, params: SphParams) -> World {
    let tank = Tank::new(Vec3::ZERO, Vec3::new(0.5, 0.5, 0.3));
    let level = LEAK_LEVEL;
    let r = 0.05;
    let key = |t: f32, x: f32| Keyframe {
        time: t,
        position: Vec3::new(x, 0.25, 0.15),
        rotation: Quat::IDENTITY,
    };
    let wall_path = KeyframePath::new(
        vec![key(0.0, 0.3), key(0.4, 0.26), key(0.8, 0.32)],
        Interpolation::Smooth,
        Repeat::PingPong,
    )
    .unwrap();
    let wall = PropSpec::dynamic(
        "wall",
        PropShape::Cuboid {
            half_extents: Vec3::new(0.5 * params.spacing, 0.25, 0.15),
        },
        MassSpec::Density(RHO0),
        Vec3::new(0.3, 0.25, 0.15),
    )
    .with_kind(PropKind::Kinematic(wall_path));
    // Water only left of the wall.
    let water = water_block(backend, params, tank, Vec3::new(0.28, level, tank.max.z));
    let drop = ball(
        "drop",
        r,
        2.0 * RHO0,
        Vec3::new(0.13, level + 0.2 + r, 0.15),
    );
    World::with_water(water, tank, vec![drop, wall])
}

fn no_leaks(backend: Backend) {
    let level = LEAK_LEVEL;
    let mut w = leak_world(backend, params(S));
    let mut splash = 0.0f32;
    let mut deepest_inside = 0;
    let mut leaked = 0;
    for f in 0..90 {
        w.frame();
        if f % 3 == 0 {
            let (p, _) = w.fluid();
            let (wx, _) = w.pose("wall");
            let (bx, _) = w.pose("drop");
            let top = p
                .iter()
                .filter(|x| (x.x - bx.x).abs() < 0.15)
                .map(|x| x.y)
                .fold(0.0, f32::max);
            splash = splash.max(top - level);
            leaked = leaked.max(p.iter().filter(|x| x.x > wx.x + 0.5 * S).count());
            deepest_inside = deepest_inside.max(w.inside("drop", 0.5 * S));
        }
    }
    eprintln!(
        "{backend:?}: splash {splash} m above the surface, {deepest_inside} inside, {leaked} past the wall"
    );
    // Well above the ripples of the swinging wall (< 1 spacing, measured without the drop).
    assert!(splash > 2.0 * S, "{backend:?}: no splash ({splash} m)");
    assert_eq!(
        deepest_inside, 0,
        "{backend:?}: fluid inside the dropped ball"
    );
    assert_eq!(leaked, 0, "{backend:?}: water got past the wall");
}

#[test]
fn no_leaks_cpu() {
    no_leaks(Backend::Cpu);
}

/// The fall and the entry into the water (after ~0.2 s) on both backends. (Not the impact
/// on the floor at ~0.28 s: with the solves capped at `lockstep`'s iterations it throws a
/// jet whose details no two summation orders share.)
///
/// The ball enters at 2 m/s (33 mm a frame) into water the two backends part in, so its
/// poses can part more than the floating props': 0.015–0.016 mm in four runs at [`S_GPU`]
/// (at 2 cm 1.5e-6 to 1.012 mm in four runs). The bound is
/// a tenth of a spacing, and the test checks that it is small beside what the water did to
/// the ball: the velocity the water took from it on the CPU (against free fall, which
/// rapier's symplectic Euler integrates exactly in velocity) would move a ball that felt no
/// water by several times the bound in one frame.
#[test]
fn no_leaks_gpu_follows_cpu() {
    const FRAMES: usize = 15;
    const BOUND: f32 = 0.1 * S_GPU;
    let Lockstep {
        props: dx,
        water: dv,
        cpu,
    } = gpu_follows_cpu(leak_world, params(S_GPU), FRAMES, 5);
    let (v, _) = cpu.props.velocity(cpu.props.find("drop").unwrap());
    let free_fall = params(S).gravity * (FRAMES as f32 * FRAME);
    let taken = (v - free_fall).length();
    eprintln!(
        "drop: GPU−CPU props {dx:.2e} m, water {dv:.2e} of its RMS speed; \
         the water took {taken:.3} m/s from the ball"
    );
    assert!(
        taken * FRAME > 3.0 * BOUND,
        "the water barely touched the ball ({taken} m/s): the comparison shows nothing"
    );
    assert!(dx < BOUND, "the props part by {dx} m");
    assert!(
        dv < GPU_WATER_TOLERANCE,
        "the water parts by {dv} of its RMS speed"
    );
}
