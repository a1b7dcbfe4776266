//! The shipped scenes are valid and run.

use noctiluca_engine::prelude::*;
use noctiluca_tests::*;

#[test]
fn every_shipped_scene_validates() {
    let files = scene_files();
    assert!(
        files.iter().any(|p| p.ends_with("default.toml")),
        "{files:?}"
    );
    for f in files {
        if let Err(e) = ScenePlan::load(&f, &noctiluca::registry()) {
            panic!("{e}");
        }
    }
}

#[test]
fn the_default_scene_renders_water_in_the_tank() {
    let mut app = build(
        &repo().join("scenes/default.toml"),
        EngineOptions::default(),
    );
    // Ask for the image without writing files: a capture dir is what makes the renderer read back.
    let dir = std::env::temp_dir().join(format!("noctiluca-scenes-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    app.world_mut().resource_mut::<FrameCapture>().dir = Some(dir.clone());
    for _ in 0..3 {
        app.update();
    }
    let img = app.world().resource::<FrameImage>();
    assert_eq!(img.frame, Some(2));
    let out = app
        .world()
        .resource::<noctiluca_engine::scene::OutputSettings>();
    assert_eq!((img.width, img.height), (out.width, out.height));
    let lit = img
        .rgba
        .chunks(4)
        .filter(|p| p[0] as u32 + p[1] as u32 + p[2] as u32 > 60)
        .count();
    let frac = lit as f64 / (img.width * img.height) as f64;
    // Water fills a visible part of the frame, but not all of it: the dark stays dark.
    assert!(frac > 0.02 && frac < 0.8, "lit fraction {frac}");
    assert_eq!(app.world().resource::<FrameCapture>().written, 3);
    std::fs::remove_dir_all(dir).ok();
}
