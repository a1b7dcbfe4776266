//! Plugin lifecycle, phase order, effect gating, the clock.

mod common;

use common::*;
use noctiluca_engine::prelude::*;

fn build(text: &str) -> App {
    plan(text)
        .expect("valid scene")
        .build_app(EngineOptions::default())
        .expect("builds")
}

#[test]
fn phases_run_in_order_every_frame() {
    let mut app = build("effects = [\"alpha\", \"beta\"]\n");
    #[derive(Resource, Default)]
    struct Order(Vec<Phase>);
    app.init_resource::<Order>();
    for phase in Phase::ALL {
        // Registered in reverse-looking order on purpose: the sets, not insertion, decide.
        app.add_systems(
            Frame,
            (move |mut o: ResMut<Order>| o.0.push(phase)).in_set(phase),
        );
    }
    for _ in 0..3 {
        app.update();
    }
    let order = &app.world().resource::<Order>().0;
    assert_eq!(order.len(), 15);
    for frame in order.chunks(5) {
        assert_eq!(frame, Phase::ALL);
    }
    // alpha (simulate) always before beta (output)
    let log = &app.world().resource::<Log>().0;
    assert_eq!(log, &["alpha", "beta", "alpha", "beta", "alpha", "beta"]);
}

#[test]
fn only_requested_effects_are_built() {
    let mut none = build("effects = []\n");
    assert!(!none.world().contains_resource::<AlphaState>());
    assert!(!none.world().contains_resource::<BetaState>());
    let names = system_names(&mut none);
    assert!(
        names
            .iter()
            .all(|n| !n.contains("alpha") && !n.contains("beta")),
        "{names:?}"
    );

    let mut only_alpha = build("effects = [\"alpha\"]\n[alpha]\ngain = 3\n");
    assert_eq!(only_alpha.world().resource::<AlphaState>().gain, 3.0);
    assert!(!only_alpha.world().contains_resource::<BetaState>());
    let names = system_names(&mut only_alpha);
    assert!(
        names.iter().any(|n| n.contains("alpha_system")),
        "{names:?}"
    );
    assert!(
        !names.iter().any(|n| n.contains("beta_system")),
        "{names:?}"
    );
    // A scene without GPU effects never opens a GPU device.
    assert!(!only_alpha.world().contains_resource::<GpuContext>());
}

#[test]
fn prerequisites_are_built_first_whatever_the_listed_order() {
    // beta's build asserts that alpha's resource exists.
    let app = build("effects = [\"beta\", \"alpha\"]\n");
    assert!(app.world().contains_resource::<BetaState>());
}

#[test]
fn a_section_for_an_unlisted_effect_is_ignored_not_built() {
    let app = build("effects = []\n[alpha]\ngain = 2\n");
    assert!(!app.world().contains_resource::<AlphaState>());
}

#[test]
fn lockstep_clock_and_diagnostics_count_frames() {
    let mut app = build("[clock]\nfixed_dt = 0.02\n");
    for _ in 0..5 {
        app.update();
    }
    let clock = app.world().resource::<SimClock>();
    assert_eq!(clock.frame, 4);
    assert!((clock.sim_time - 0.08).abs() < 1e-12);
    assert!((clock.frame_dt() - 0.02).abs() < 1e-12);
    let d = app.world().resource::<Diagnostics>();
    assert_eq!(d.frames, 5);
    assert_eq!(d.frame_cpu.count, 5);
    for p in &d.phases {
        assert_eq!(p.count, 5);
        assert!(p.min >= 0.0);
    }
    // phases are parts of the frame
    let phase_sum: f64 = d.phases.iter().map(|p| p.sum).sum();
    assert!(phase_sum <= d.frame_cpu.sum + 1e-9);
    let json = d.to_json();
    assert_eq!(json["frames"], 5);
    assert!(json["phase_cpu_ms"]["simulate"]["count"] == 5);
}

#[test]
fn run_limits_stop_on_frames_or_simulated_seconds() {
    use noctiluca_engine::app::run_headless;
    use std::sync::atomic::AtomicBool;
    let stop = AtomicBool::new(false);
    let mut app = build("[clock]\nfixed_dt = 0.1\n");
    let out = run_headless(
        &mut app,
        RunLimits {
            frames: Some(7),
            seconds: None,
        },
        &stop,
    );
    assert_eq!(out.frames, 7);
    let mut app = build("[clock]\nfixed_dt = 0.1\n");
    let out = run_headless(
        &mut app,
        RunLimits {
            frames: None,
            seconds: Some(1.0),
        },
        &stop,
    );
    assert_eq!(out.frames, 10);
    let stop = AtomicBool::new(true);
    let mut app = build("");
    let out = run_headless(&mut app, RunLimits::default(), &stop);
    assert!(out.interrupted);
    assert_eq!(out.frames, 0);
}

#[test]
fn startup_errors_fail_the_build_with_the_message() {
    struct Broken;
    impl Effect for Broken {
        const NAME: &'static str = "broken";
        const SUMMARY: &'static str = "fails to build";
        fn from_scene(_: &SceneCommon, _: &SectionReader) -> Self {
            Broken
        }
    }
    impl Plugin for Broken {
        fn build(&self, app: &mut App) {
            startup_error(app, "broken: the device is missing");
        }
    }
    let mut reg = EffectRegistry::new();
    reg.register::<Broken>();
    let plan = ScenePlan::parse(
        noctiluca_engine::scene::SourceFile::new("b.toml", "effects = [\"broken\"]"),
        &reg,
    )
    .unwrap();
    let err = plan
        .build_app(EngineOptions::default())
        .expect_err("must fail");
    assert_eq!(err, vec!["broken: the device is missing".to_string()]);
}

/// The `Step` schedule runs inside the simulate phase, after the systems that prepare it:
/// once a frame over the frame's time, or, once a plugin asks for it
/// (`Stepping::per_fixed_step`), once per fixed step in order; in a frame that takes no
/// step, once with no time.
#[test]
fn the_step_schedule_runs_once_a_frame_or_once_per_fixed_step() {
    #[derive(Resource, Default)]
    struct Runs(Vec<(&'static str, f64, u32, u32)>);
    for per_fixed_step in [false, true] {
        let mut app = build("[clock]\nfixed_dt = 0.02\n");
        if per_fixed_step {
            app.world_mut().resource_mut::<Stepping>().per_fixed_step();
        }
        app.init_resource::<Runs>()
            .init_resource::<StepsWanted>()
            .add_systems(
                Frame,
                (
                    (|mut c: ResMut<SimClock>, w: Res<StepsWanted>| {
                        c.steps_this_frame = w.0;
                    })
                    .in_set(Phase::Input),
                    (|mut r: ResMut<Runs>| r.0.push(("prepare", 0.0, 0, 0)))
                        .in_set(Phase::Simulate)
                        .before(EngineSet::Steps),
                    (|mut r: ResMut<Runs>| r.0.push(("effects", 0.0, 0, 0))).in_set(Phase::Effects),
                ),
            )
            .add_systems(Step, |mut r: ResMut<Runs>, s: Res<StepTime>| {
                r.0.push(("step", s.dt, s.index, s.count))
            });
        let mut seen = Vec::new();
        for steps in [3, 0, 1] {
            app.world_mut().resource_mut::<StepsWanted>().0 = steps;
            app.update();
            seen.push(std::mem::take(
                &mut app.world_mut().resource_mut::<Runs>().0,
            ));
        }
        let step = |dt: f64, i, n| ("step", dt, i, n);
        let (p, e) = (("prepare", 0.0, 0, 0), ("effects", 0.0, 0, 0));
        let three = if per_fixed_step {
            vec![p, step(0.02, 0, 3), step(0.02, 1, 3), step(0.02, 2, 3), e]
        } else {
            vec![p, step(0.06, 0, 1), e]
        };
        let expected = vec![
            three,
            vec![p, step(0.0, 0, 1), e],
            vec![p, step(0.02, 0, 1), e],
        ];
        for (got, want) in seen.iter().zip(&expected) {
            assert_eq!(
                got.len(),
                want.len(),
                "per fixed step {per_fixed_step}: {got:?}"
            );
            for (g, w) in got.iter().zip(want) {
                assert!(
                    g.0 == w.0 && (g.1 - w.1).abs() < 1e-12 && (g.2, g.3) == (w.2, w.3),
                    "per fixed step {per_fixed_step}: {got:?}, expected {want:?}"
                );
            }
        }
    }
}

/// The fixed steps a test frame takes (set in its input phase, after the clock's tick).
#[derive(Resource, Default)]
struct StepsWanted(u32);
