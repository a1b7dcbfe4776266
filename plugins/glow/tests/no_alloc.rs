//! Once warm, a CPU glow frame allocates nothing: the stimulus, the flash states, the
//! emission handed to the renderer and the level statistics a consumer asked for all reuse their
//! buffers (a counting global allocator; one test in this binary).
use glam::Vec3;
use noctiluca_engine::scene::Tank;
use noctiluca_engine::testing::CountingAllocator;
use noctiluca_glow::{Glow, GlowConfig};
use noctiluca_python::{GlowParams, HostConfig};
use noctiluca_signals::{ParticleLight, Touch, TouchSource};
use noctiluca_sph::{Backend, FluidBlock, SolverKind, SphParams, Water, WaterConfig};

#[global_allocator]
static ALLOCS: CountingAllocator = CountingAllocator::new();

#[test]
fn a_warm_cpu_glow_frame_with_levels_does_not_allocate() {
    let tank = Tank::new(Vec3::ZERO, Vec3::new(0.4, 0.3, 0.1));
    let config = WaterConfig {
        backend: Backend::Cpu,
        params: SphParams {
            solver: SolverKind::Wcsph,
            spacing: 0.02,
            ..SphParams::default()
        },
        blocks: vec![FluidBlock {
            min: Vec3::ZERO,
            max: Vec3::new(0.4, 0.15, 0.1),
            velocity: Vec3::ZERO,
        }],
        ..Default::default()
    };
    let mut water = Water::new(config, &tank, None).expect("water");
    let glow_config = GlowConfig {
        params: GlowParams::default(),
        pattern: None,
        host: HostConfig::default(),
    };
    let mut glow = Glow::new(&glow_config, &water).expect("glow");
    let mut light = ParticleLight::default();
    let touches = [Touch {
        center: Vec3::new(0.2, 0.1, 0.05),
        radius: 0.05,
        strength: 20.0,
        source: TouchSource::Camera,
    }];
    let dt = 1.0 / 60.0;
    let mut glow_allocs = 0;
    let mut lit = 0;
    for f in 0..30 {
        let t = f as f64 * dt as f64;
        glow.prepare(&mut water, t);
        water.advance(dt);
        let before = ALLOCS.allocations();
        light.begin_frame();
        light.want_stats(0.1);
        glow.want_stats(light.stats_wanted());
        glow.update(&water, &touches, t, dt);
        glow.publish(&mut light);
        let stats = light.stats().expect("the statistics asked for");
        let after = ALLOCS.allocations();
        lit = stats.count;
        // The first frames size the buffers.
        if f >= 5 {
            glow_allocs += after - before;
        }
    }
    assert!(lit > 0, "the touch lit nothing");
    assert_eq!(
        glow_allocs, 0,
        "{glow_allocs} allocations in 25 warm frames"
    );
}
