//! Simulate only the effects a scene calls for, with the real plugins.

use noctiluca_engine::bevy_ecs::schedule::ScheduleLabel;
use noctiluca_engine::prelude::*;
use noctiluca_tests::*;

/// The systems a frame runs: the `Frame` schedule's and the `Step` schedule's it runs.
fn names(app: &mut App) -> Vec<String> {
    app.update();
    let schedules = app.world().resource::<Schedules>();
    [Frame.intern(), Step.intern()]
        .into_iter()
        .flat_map(|label| schedules.get(label).unwrap().systems().unwrap())
        .map(|(_, s)| s.name().to_string())
        .collect()
}

#[test]
fn water_alone_builds_no_renderer_and_no_gpu() {
    let dir = std::env::temp_dir().join(format!("noctiluca-gating-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = scene_file(
        &dir,
        "water.toml",
        "effects = [\"water\"]\n[tank]\nmax = [0.2, 0.2, 0.2]\n[water]\nspacing = 0.04\n",
    );
    let mut app = build(&scene, EngineOptions::default());
    assert!(app.world().contains_resource::<noctiluca_sph::Water>());
    assert!(
        !app.world()
            .contains_resource::<noctiluca_render::Renderer>()
    );
    // CPU water and no renderer: no GPU device is opened at all.
    assert!(!app.world().contains_resource::<GpuContext>());
    let n = names(&mut app);
    assert!(n.iter().any(|s| s.contains("step_water")), "{n:?}");
    assert!(!n.iter().any(|s| s.contains("render")), "{n:?}");
    assert!(!n.iter().any(|s| s.contains("glow")), "{n:?}");
    assert!(!app.world().contains_resource::<noctiluca_glow::Glow>());
    assert!(!app.world().contains_resource::<noctiluca_sound::Sound>());
    assert!(!app.world().contains_resource::<noctiluca_stereo::Stereo>());
    assert!(
        !n.iter()
            .any(|s| s.contains("sound") || s.contains("stereo")),
        "{n:?}"
    );
    // The solver computes no derived field nobody asked for (the glow's shear rate).
    let w = app.world().resource::<noctiluca_sph::Water>();
    assert!(w.cpu().unwrap().shear_rate().is_empty());
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn an_empty_scene_runs_only_the_engine() {
    let dir = std::env::temp_dir().join(format!("noctiluca-gating-empty-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = scene_file(&dir, "empty.toml", "effects = []\n");
    let mut app = build(&scene, EngineOptions::default());
    assert!(!app.world().contains_resource::<noctiluca_sph::Water>());
    let n = names(&mut app);
    assert!(
        n.iter().all(|s| s.starts_with("noctiluca_engine::")),
        "{n:?}"
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn render_without_water_is_refused_with_the_reason() {
    let dir = std::env::temp_dir().join(format!("noctiluca-gating-req-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = scene_file(&dir, "r.toml", "effects = [\"render\"]\n");
    let err = ScenePlan::load(&scene, &noctiluca::registry())
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("effect \"render\" needs effect \"water\""),
        "{err}"
    );
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn glow_without_a_pattern_starts_no_python() {
    let dir = std::env::temp_dir().join(format!("noctiluca-gating-glow-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let scene = scene_file(
        &dir,
        "g.toml",
        "effects = [\"water\", \"glow\"]\n[tank]\nmax = [0.2, 0.2, 0.2]\n[water]\nspacing = 0.04\n[glow]\ndecay = 0.3\n",
    );
    let mut app = build(&scene, EngineOptions::default());
    let n = names(&mut app);
    assert!(n.iter().any(|s| s.contains("update_glow")), "{n:?}");
    let g = app.world().resource::<noctiluca_glow::Glow>();
    assert_eq!(g.params().decay, 0.3);
    assert!(g.pattern().is_none());
    // Declarative parameters only: the interpreter is never started (no other test in
    // this binary loads a pattern).
    assert!(!noctiluca_python::host::python_started());
    std::fs::remove_dir_all(dir).ok();
}
