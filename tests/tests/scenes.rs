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

#[test]
fn the_props_scene_stirs_the_water_with_its_paddle() {
    let mut app = build(&repo().join("scenes/props.toml"), EngineOptions::default());
    let start = {
        let props = app.world().resource::<noctiluca_props::Props>();
        props.pose(props.find("paddle").unwrap()).0
    };
    for _ in 0..40 {
        app.update();
    }
    let props = app.world().resource::<noctiluca_props::Props>();
    let paddle = props.pose(props.find("paddle").unwrap()).0;
    assert!(paddle.x > start.x + 0.05, "paddle {start} → {paddle}");
    let float = props.pose(props.find("float").unwrap()).0;
    assert!(float.y > 0.18 && float.y < 0.35, "the ball floats: {float}");
    let water = app.world().resource::<noctiluca_sph::Water>();
    assert!(water.report.v_max > 0.1, "still water: {:?}", water.report);
    // The pebble (a mesh hull, 2.6 ρ0) stays on the floor.
    let pebble = props.pose(props.find("pebble").unwrap()).0;
    assert!(pebble.y < 0.06, "pebble {pebble}");
    let diag = app.world().resource::<Diagnostics>();
    assert!(
        diag.status
            .get("props")
            .is_some_and(|s| s.starts_with("4 props")),
        "{:?}",
        diag.status
    );
}

/// In a window or with `--realtime` a frame on this machine is often several fixed steps.
/// The props are coupled to the water once per fixed step (they ask the engine for
/// `Stepping::per_fixed_step`), so the floats bob as they do at one step a frame (the ball
/// 0.20–0.30 m over 15 s). Coupled once a frame of four steps, the force a prop was given
/// was a frame old: in these 3 s the ball went from 0.11 to 0.34 m, thrown out of the water
/// and pushed down; over 15 s it touched the floor and the cork was tossed 24 cm up.
#[test]
fn the_props_bob_on_the_water_when_each_frame_is_four_fixed_steps() {
    let mut app = build(&repo().join("scenes/props.toml"), EngineOptions::default());
    app.add_systems(
        Frame,
        (|mut c: ResMut<SimClock>| c.steps_this_frame = 4).in_set(Phase::Input),
    );
    // The heights the float (a ball of radius 6 cm) and the cork (4 cm half-height) span;
    // the water stands 25 cm deep.
    let mut span = [(f32::INFINITY, f32::NEG_INFINITY); 2];
    for _ in 0..45 {
        app.update();
        let props = app.world().resource::<noctiluca_props::Props>();
        for (s, name) in span.iter_mut().zip(["float", "cork"]) {
            let y = props.pose(props.find(name).unwrap()).0.y;
            *s = (s.0.min(y), s.1.max(y));
        }
    }
    let clock = app.world().resource::<SimClock>();
    assert!((clock.sim_time - 44.0 * 4.0 * clock.settings.fixed_dt).abs() < 1e-6);
    let [(float_lo, float_hi), (cork_lo, cork_hi)] = span;
    assert!(
        float_lo > 0.17 && float_hi < 0.33,
        "the ball between {float_lo} and {float_hi} m"
    );
    assert!(
        cork_lo > 0.2 && cork_hi < 0.33,
        "the cork between {cork_lo} and {cork_hi} m"
    );
}

#[test]
fn props_scene_errors_name_file_line_and_field() {
    use noctiluca_engine::scene::SourceFile;
    let text = r#"
effects = ["water", "props"]
[water]
[[water.block]]
min = [0.0, 0.0, 0.0]
max = [0.5, 0.2, 0.5]
[[props.prop]]
name = "hand"
shape = "ball"
kind = "hand"
[[props.prop]]
name = "rock"
shape = "mesh"
mesh = "no/such/rock.obj"
[[props.prop]]
name = "paddle"
shape = "cuboid"
half_extents = [0.01, 0.1, 0.1]
kind = "kinematic"
[[props.prop.key]]
t = 1.0
[[props.prop.key]]
t = 0.5
"#;
    let e = ScenePlan::parse(SourceFile::new("bad.toml", text), &noctiluca::registry())
        .unwrap_err()
        .to_string();
    assert!(e.contains("bad.toml:10") && e.contains("stereo"), "{e}");
    assert!(e.contains("bad.toml:14") && e.contains("rock.obj"), "{e}");
    assert!(e.contains("key 1") && e.contains("not after"), "{e}");
}

#[test]
fn nested_tables_are_read_by_their_schemas_and_keys_of_another_shape_or_sensor_are_errors() {
    use noctiluca_engine::scene::SourceFile;
    let text = r#"
effects = ["water", "stereo", "props"]
[water]
[[water.block]]
min = [0.0, 0.0, 0.0]
max = [0.5, 0.2, 0.5]
velocity = [0.0, 200.0, 0.0]
[stereo.calibration]
scale = 0.0
[[stereo.sensor]]
id = 3
[[stereo.sensor]]
id = 3
[[props.prop]]
shape = "ball"
half_extents = [0.1, 0.1, 0.1]
[[props.prop]]
shape = "capsule"
radius = 11.0
"#;
    let e = ScenePlan::parse(SourceFile::new("nested.toml", text), &noctiluca::registry())
        .unwrap_err()
        .to_string();
    let line = |n: usize, what: &str| {
        assert!(
            e.lines()
                .any(|l| l.contains(&format!("nested.toml:{n}:")) && l.contains(what)),
            "no error at line {n} about {what:?}:\n{e}"
        )
    };
    line(7, "velocity");
    line(9, "scale");
    line(13, "a second sensor with id 3");
    line(16, "half_extents");
    line(19, "(0, 10]");
    let errors = e.lines().filter(|l| l.starts_with("error:")).count();
    assert_eq!(errors, 5, "{e}");
}

#[test]
fn a_scene_asking_for_an_unstable_setting_loads_with_a_warning_that_says_why() {
    use noctiluca_engine::scene::SourceFile;
    let text = "effects = [\"water\"]\n[water]\nsolver = \"wcsph\"\ncfl = 0.9\n";
    let plan =
        ScenePlan::parse(SourceFile::new("fast.toml", text), &noctiluca::registry()).unwrap();
    assert_eq!(plan.warnings.len(), 1, "{:?}", plan.warnings);
    let w = plan.warnings[0].to_string();
    assert!(
        w.starts_with("fast.toml:4:") && w.contains("water.cfl") && w.contains("stable"),
        "{w}"
    );
    let fast_osc = "effects = [\"water\", \"sound\"]\n[sound]\nrate = 120\n";
    let plan = ScenePlan::parse(
        SourceFile::new("osc.toml", fast_osc),
        &noctiluca::registry(),
    )
    .unwrap();
    let w: Vec<String> = plan.warnings.iter().map(|w| w.to_string()).collect();
    assert!(
        w.len() == 1 && w[0].starts_with("osc.toml:3:") && w[0].contains("sound.rate"),
        "{w:?}"
    );
    let calm = "effects = [\"water\"]\n[water]\nsolver = \"wcsph\"\n";
    let plan =
        ScenePlan::parse(SourceFile::new("calm.toml", calm), &noctiluca::registry()).unwrap();
    assert!(plan.warnings.is_empty(), "{:?}", plan.warnings);
}

/// `[water] substeps`: PBF carries its substeps across frames unless the scene asks for
/// even ones; the other solvers cut frames evenly unless asked to carry; anything else is
/// refused with the key, the value and the choices.
#[test]
fn a_pbf_scene_carries_its_substeps_unless_it_asks_for_even_ones() {
    use noctiluca_sph::{FrameSubsteps, SolverKind};
    let dir = std::env::temp_dir().join(format!("noctiluca-substeps-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = |solver: &str, substeps: &str| {
        format!(
            "effects = [\"water\"]\n[tank]\nmax = [0.2, 0.2, 0.2]\n[water]\nspacing = 0.04\nsolver = \"{solver}\"\n{substeps}"
        )
    };
    for (solver, key, want) in [
        ("pbf", "", FrameSubsteps::Carry),
        ("pbf", "substeps = \"even\"\n", FrameSubsteps::Even),
        ("wcsph", "", FrameSubsteps::Even),
        ("wcsph", "substeps = \"carry\"\n", FrameSubsteps::Carry),
    ] {
        let scene = scene_file(&dir, "water.toml", &text(solver, key));
        let app = build(&scene, EngineOptions::default());
        let params = app
            .world()
            .resource::<noctiluca_sph::Water>()
            .solver()
            .params()
            .clone();
        assert_eq!(params.solver, SolverKind::parse(solver).unwrap());
        assert_eq!(params.frame_substeps, want, "{solver} {key:?}");
    }
    let scene = scene_file(&dir, "bad.toml", &text("pbf", "substeps = \"ahead\"\n"));
    let err = ScenePlan::load(&scene, &noctiluca::registry())
        .unwrap_err()
        .to_string();
    for part in ["bad.toml", "substeps", "ahead", "even", "carry"] {
        assert!(err.contains(part), "{part} missing from: {err}");
    }
    std::fs::remove_dir_all(dir).ok();
}
