//! The water in an app: its velocity inputs are engine messages, drained every frame from
//! every producer, and its bodies go in through the builder before it is built once.
use glam::Vec3;
use noctiluca_engine::effect::EffectRegistry;
use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::SourceFile;
use noctiluca_signals::VelocityInput;
use noctiluca_sph::{SphPlugin, Water};

fn app() -> App {
    let mut r = EffectRegistry::new();
    r.register::<SphPlugin>();
    let text = "effects = [\"water\"]\n[tank]\nmax = [0.6, 0.3, 0.2]\n\
                [water]\nspacing = 0.025\n[[water.block]]\nmax = [0.6, 0.1, 0.2]\n";
    let plan = ScenePlan::parse(SourceFile::new("inputs.toml", text), &r).unwrap();
    plan.build_app(EngineOptions::default()).unwrap()
}

/// Mean speed of the particles within `r` of `c`, by the CPU backend's state.
fn speed_near(app: &App, c: Vec3, r: f32) -> f32 {
    let s = app.world().resource::<Water>().snapshot();
    let near: Vec<f32> = s
        .positions
        .iter()
        .zip(&s.velocities)
        .filter(|(p, _)| (p.truncate() - c).length() < r)
        .map(|(_, v)| v.truncate().length())
        .collect();
    assert!(!near.is_empty(), "no water near {c}");
    near.iter().sum::<f32>() / near.len() as f32
}

#[test]
fn two_producers_inputs_both_stir_the_water_and_end_with_the_frame() {
    let mut app = app();
    let (left, right) = (Vec3::new(0.12, 0.05, 0.1), Vec3::new(0.48, 0.05, 0.1));
    let input = |center| VelocityInput {
        center,
        radius: 0.06,
        velocity: Vec3::new(0.0, 0.0, 1.0),
        rate: 150.0,
    };
    for _ in 0..5 {
        // Two producers in one frame, as stereo and a second camera or a script would.
        app.world_mut().write_message(input(left));
        app.world_mut().write_message(input(right));
        app.update();
    }
    let calm = speed_near(&app, Vec3::new(0.3, 0.05, 0.1), 0.05);
    let (l, r) = (speed_near(&app, left, 0.05), speed_near(&app, right, 0.05));
    assert!(
        l > 0.2 && r > 0.2,
        "both regions stirred: left {l}, right {r}"
    );
    assert!(calm < 0.5 * l.min(r), "the middle stays calmer: {calm}");
    // No producer writes any more: the inputs are gone after their frame, the stirred
    // water slows down.
    for _ in 0..30 {
        app.update();
    }
    let later = speed_near(&app, left, 0.05);
    assert!(
        later < l,
        "the forcing ended with its frames: {l} → {later}"
    );
}

#[test]
fn the_water_is_built_once_after_every_plugin_has_set_up() {
    let app = app();
    assert!(
        app.world()
            .get_resource::<noctiluca_sph::WaterBuilder>()
            .is_none()
    );
    let w = app.world().resource::<Water>();
    assert!(w.len() > 100);
    assert!(w.cpu().is_some());
}
