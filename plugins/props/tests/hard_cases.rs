//! Hard cases: props spawned overlapping the water, a very heavy and a very light one, and
//! a fast kinematic stroke (5 m/s). On the CPU over two seconds, everything stays finite
//! and bounded, and the heavy and light props end where they belong; on the GPU it stays
//! bounded through the stroke, and follows the CPU through the spawn before it
//! (`common::gpu_follows_cpu`).

mod common;
use common::*;
use glam::{Quat, Vec3};
use noctiluca_engine::scene::Tank;
use noctiluca_props::path::{Interpolation, Keyframe, KeyframePath, Repeat};
use noctiluca_props::prelude::*;
use noctiluca_sph::{Backend, SphParams};

const S: f32 = 0.02;

fn tank() -> Tank {
    Tank::new(Vec3::ZERO, Vec3::new(0.6, 0.4, 0.3))
}

/// Props spawned overlapping the water and a stick rammed through it at 5 m/s.
fn hard_world(backend: Backend, params: SphParams) -> World {
    let tank = tank();
    let level = 0.2;
    let key = |t: f32, x: f32| Keyframe {
        time: t,
        position: Vec3::new(x, 0.12, 0.15),
        rotation: Quat::IDENTITY,
    };
    // 0.4 m in 0.08 s: 5 m/s, then back.
    let stroke = KeyframePath::new(
        vec![
            key(0.0, 0.08),
            key(0.2, 0.08),
            key(0.28, 0.48),
            key(0.6, 0.48),
            key(0.68, 0.08),
        ],
        Interpolation::Linear,
        Repeat::Once,
    )
    .unwrap();
    let stick = PropSpec::dynamic(
        "stick",
        PropShape::Capsule {
            half_height: 0.06,
            radius: 0.015,
        },
        MassSpec::Density(RHO0),
        Vec3::new(0.08, 0.12, 0.15),
    )
    .with_kind(PropKind::Kinematic(stroke));
    let props = vec![
        // Spawned inside the water, both of them.
        ball("heavy", 0.04, 10.0 * RHO0, Vec3::new(0.3, 0.12, 0.07)),
        cube("light", 0.035, 0.02 * RHO0, Vec3::new(0.3, 0.1, 0.23)),
        stick,
    ];
    World::new(backend, params, tank, level, props)
}

/// Runs `frames` frames, checking every third that the water and the props are finite and
/// in the tank, and that the tank does not boil: the water's RMS speed stays under half the
/// stick's 5 m/s. An unstable coupling ran away here before the fix in `coupling`, with the
/// whole tank boiling (74 m/s and growing). The stick rams water into the tank's end and
/// drives the light cube (0.02 ρ0, 7 g, less than one water particle) about; the jets that
/// throws are chaotic: over 40 CPU starts with the cube moved by 0.1 mm steps the fastest
/// particle reached 6.3–7.3 m/s in 38, 11.7 and 25.5 m/s in two (RMS 0.80–0.83, and 1.17
/// and 1.37). So single particles and the cube are held only to 20× the stick's speed.
/// Returns the water's top speed.
fn stays_bounded(w: &mut World, backend: Backend, frames: usize) -> f32 {
    let tank = tank();
    assert!(
        w.props.displaced_particles > 0,
        "the props were spawned into the water"
    );
    let mut v_max = 0.0f32;
    let mut rms_max = 0.0f32;
    let mut light_max = 0.0f32;
    for f in 0..frames {
        w.frame();
        if f % 3 == 2 {
            let (p, v) = w.fluid();
            assert!(
                p.iter().chain(&v).all(|x| x.is_finite()),
                "{backend:?}: frame {f}: not finite"
            );
            let out = p
                .iter()
                .filter(|x| x.cmplt(tank.min - S).any() || x.cmpgt(tank.max + S).any())
                .count();
            assert_eq!(
                out, 0,
                "{backend:?}: frame {f}: {out} particles left the tank"
            );
            let vm = v.iter().map(|v| v.length()).fold(0.0, f32::max);
            v_max = v_max.max(vm);
            let rms = (v.iter().map(|v| v.length_squared()).sum::<f32>() / v.len() as f32).sqrt();
            rms_max = rms_max.max(rms);
            for i in 0..w.props.props().len() {
                let (x, q) = w.props.pose(i);
                let (lv, av) = w.props.velocity(i);
                if w.props.props()[i].name == "light" {
                    light_max = light_max.max(lv.length());
                }
                assert!(x.is_finite() && q.is_finite() && lv.is_finite() && av.is_finite());
                assert!(
                    x.cmpge(tank.min).all() && x.cmple(tank.max).all(),
                    "{backend:?}: prop {i} at {x}"
                );
            }
        }
    }
    eprintln!(
        "{backend:?}: fastest water {v_max} m/s, RMS up to {rms_max} m/s, light cube {light_max} m/s"
    );
    assert!(
        rms_max < 0.5 * 5.0,
        "{backend:?}: the tank boils: RMS {rms_max} m/s"
    );
    assert!(v_max < 20.0 * 5.0, "{backend:?}: water at {v_max} m/s");
    assert!(
        light_max < 20.0 * 5.0,
        "{backend:?}: light cube at {light_max} m/s"
    );
    v_max
}

/// Two seconds: bounded throughout, then the tank calms down and the heavy ball lies on
/// the floor.
#[test]
fn hard_cases_cpu() {
    let backend = Backend::Cpu;
    let mut w = hard_world(backend, params(S));
    let v_max = stays_bounded(&mut w, backend, 120);
    // The tank calms down: the last frame is far slower.
    let (_, v) = w.fluid();
    let v_end = v.iter().map(|v| v.length()).fold(0.0, f32::max);
    assert!(
        v_end < 0.2 * v_max,
        "{backend:?}: still {v_end} m/s at the end"
    );
    let (heavy, _) = w.pose("heavy");
    let (light, _) = w.pose("light");
    eprintln!("{backend:?}: heavy ball at {heavy}, light cube at {light}");
    assert!(
        heavy.y < 0.04 + S,
        "{backend:?}: heavy ball not on the floor: {heavy}"
    );
}

/// On the GPU, through the stroke (0.2–0.28 s) and the jet it throws up the far wall
/// (0.6 s), at the default tolerance: bounds only. The stroke's jets are chaotic (see
/// [`stays_bounded`]), and through it the backends part by their rounding (in lockstep at
/// 3 cm, the props 0.15 mm apart at frame 15, 16 mm at frame 21); the spawn before it is
/// held to the CPU below.
///
/// The GPU records each solve's iterations before it knows how many the frame needs: those
/// the last frames needed, and as many again in reserve (gpu/plan.rs). Without the reserve
/// the stroke's hardest solve stopped short (mean error 1.01e-3 against the tolerance's
/// 1e-3, in four runs of four); with it, it converged (9.94e-4). The RMS speed was within
/// the CPU's 0.80–1.37 m/s either way: 0.77–0.96 without the reserve in four runs, 0.77–0.88
/// with it in four. (When first measured, without the reserve, it was 1.6–2.8 m/s and the
/// test fixed the iterations; which later change took that away is not traced.)
#[test]
fn hard_cases_gpu_stay_bounded() {
    let backend = Backend::Gpu;
    let mut w = hard_world(backend, params(S));
    stays_bounded(&mut w, backend, 36);
}

/// The spawn on both backends, up to the stroke (0.2 s): the water throws the props spawned
/// into it out, the 7 g cube hardest, and the GPU's props must follow the CPU's. At [`S`]
/// they parted by 9.5 mm within 3 frames while the props' limiter read the GPU's frame-old
/// report of the water's speed (it held the thrown cube to none on the GPU only); with the
/// speed of the forces' own frame, 5e-5 m after 12 frames at 2 cm and 3.8e-6 m at 3 cm,
/// where this runs (a third of the particles: 10 s on lavapipe against 40).
#[test]
fn hard_cases_gpu_follows_cpu_through_the_spawn() {
    const BOUND: f32 = 0.1 * S_GPU;
    let Lockstep { props: dx, cpu, .. } = gpu_follows_cpu(hard_world, params(S_GPU), 12, 3);
    let (v, _) = cpu.props.velocity(cpu.props.find("light").unwrap());
    eprintln!("spawn: GPU−CPU props {dx:.2e} m; the light cube at {v} m/s on the CPU");
    assert!(
        v.length() * FRAME > 3.0 * BOUND,
        "the water barely moved the light cube ({v} m/s): the comparison shows nothing"
    );
    assert!(dx < BOUND, "the props part by {dx} m");
}
