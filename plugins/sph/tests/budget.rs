//! The frame budget in an app (budget.rs): with the clock on wall time, water that costs
//! more than its share gives up accuracy, never beyond the stable limits, says so in the
//! HUD's status and the diagnostics, and stays sound; with the clock in lockstep it keeps
//! the scene's settings.
use noctiluca_engine::diagnostics::Diagnostics;
use noctiluca_engine::effect::EffectRegistry;
use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::SourceFile;
use noctiluca_sph::params::SolverKind;
use noctiluca_sph::{SphParams, SphPlugin, Water};

/// A shallow tank of water thrown at the far wall, with `solver` (PBF at 6 iterations, so
/// that it has iterations to give up), and a share so small that any water is over it.
fn app(solver: &str, mode: ClockMode) -> App {
    app_on("cpu", solver, 0.001, "[0.3, 0.15, 0.2]", mode)
}

/// The same on `backend`, with the water's share of the frame `share` and its block's far
/// corner at `block`.
fn app_on(backend: &str, solver: &str, share: f32, block: &str, mode: ClockMode) -> App {
    let mut r = EffectRegistry::new();
    r.register::<SphPlugin>();
    let iterations = if solver == "pbf" {
        "pbf_iterations = 6\n"
    } else {
        ""
    };
    let text = format!(
        "effects = [\"water\"]\n[tank]\nmax = [0.6, 0.3, 0.2]\n\
         [water]\nbackend = \"{backend}\"\nsolver = \"{solver}\"\nspacing = 0.025\n\
         realtime_share = {share}\n{iterations}\
         [[water.block]]\nmax = {block}\nvelocity = [1.0, 0.0, 0.0]\n"
    );
    let plan = ScenePlan::parse(SourceFile::new("budget.toml", &text), &r).unwrap();
    plan.build_app(EngineOptions {
        clock_mode: mode,
        ..Default::default()
    })
    .unwrap()
}

fn params(app: &App) -> SphParams {
    app.world().resource::<Water>().solver().params().clone()
}

#[test]
fn water_over_its_share_gives_up_accuracy_within_the_stable_limits() {
    for (solver, kind) in [("pbf", SolverKind::Pbf), ("dfsph", SolverKind::Dfsph)] {
        let mut app = app(solver, ClockMode::Realtime);
        let asked = params(&app);
        let mut stepped = 0;
        for _ in 0..2000 {
            // Wall time for the clock to hand out (a frame without water work takes µs).
            std::thread::sleep(std::time::Duration::from_millis(2));
            app.update();
            let p = params(&app);
            assert!(
                p.cfl_factor <= SphParams::max_stable_cfl(kind),
                "{solver}: {p:?}"
            );
            assert!(p.pbf_iterations >= 4 && p.density_tolerance <= 0.01);
            // Thrown at 1 m/s from 0.15 m (free fall 1.7 m/s): bounded at the cheap rungs.
            let v = app.world().resource::<Water>().report.v_max;
            assert!(v < 5.0, "{solver}: {v} m/s");
            assert_eq!(p.dt_max, asked.dt_max, "{solver}: the dt cap is not traded");
            if app.world().resource::<SimClock>().steps_this_frame > 0 {
                stepped += 1;
            }
            if stepped >= 40 {
                break;
            }
        }
        assert!(
            stepped >= 40,
            "{solver}: the clock stepped {stepped} frames"
        );
        let p = params(&app);
        match kind {
            SolverKind::Pbf => {
                assert_eq!(p.pbf_iterations, 4, "{solver}");
                assert_eq!(p.pbf_guard, 0.0, "{solver}: the guard given up");
            }
            _ => {
                assert_eq!(p.cfl_factor, SphParams::max_stable_cfl(kind));
                assert_eq!(p.density_tolerance, 0.01, "{solver}");
            }
        }
        let diag = app.world().resource::<Diagnostics>();
        let status = &diag.status["water budget"];
        assert!(status.contains("asked"), "{solver}: {status}");
        let json = diag.to_json();
        assert!(
            json["values"]["water.budget_rung"]["max"].as_f64().unwrap() > 0.0,
            "{solver}: {json}"
        );
        // Sound throughout.
        let s = app.world().resource::<Water>().snapshot();
        assert!(
            s.positions
                .iter()
                .chain(&s.velocities)
                .all(|v| v.is_finite())
        );
    }
}

/// On the GPU backend the step only records and submits: the budget reads the GPU's own
/// time for the water from the frames' reports. Frames 16 ms apart, as in a window, leave
/// the GPU (lavapipe here) time to finish each one, so no submission waits for it: the
/// recording's wall time is then about 0.07 s per simulated second and the GPU's about 0.5
/// for these 144 particles, and a share of 0.2 lies between them. The water gives up its
/// iterations only when the GPU's time is counted.
#[test]
fn on_the_gpu_the_budget_counts_the_gpus_time_for_the_water() {
    let mut app = app_on("gpu", "pbf", 0.2, "[0.15, 0.1, 0.15]", ClockMode::Realtime);
    assert!(app.world().resource::<Water>().gpu().is_some());
    let mut stepped = 0;
    for _ in 0..2000 {
        std::thread::sleep(std::time::Duration::from_millis(16));
        app.update();
        if app.world().resource::<SimClock>().steps_this_frame > 0 {
            stepped += 1;
        }
        if stepped >= 60 {
            break;
        }
    }
    let water = app.world().resource::<Water>();
    if water.report.gpu_seconds.is_none() {
        // An adapter without timestamp queries: the budget sees the recording only.
        eprintln!("no GPU timestamps on this adapter");
        return;
    }
    let p = water.solver().params().clone();
    let diag = app.world().resource::<Diagnostics>();
    let json = diag.to_json();
    let cost = &json["values"]["water.cost_s_per_sim_s"];
    assert!(cost["mean"].as_f64().unwrap() > 0.2, "{cost}");
    assert!(
        json["values"]["water.gpu_ms"]["max"].as_f64().unwrap() > 0.0,
        "{json}"
    );
    assert_eq!(p.pbf_iterations, 4, "gave up its iterations: {p:?}");
    // What it can give up, the guard, it gave up.
    assert_eq!(p.pbf_guard, 0.0, "{p:?}");
    assert!(diag.status["water budget"].contains("guard off"));
}

#[test]
fn in_lockstep_the_water_keeps_the_scene_settings() {
    let mut app = app("pbf", ClockMode::Lockstep);
    let asked = params(&app);
    for _ in 0..20 {
        app.update();
    }
    assert_eq!(params(&app), asked);
    assert!(
        !app.world()
            .resource::<Diagnostics>()
            .status
            .contains_key("water budget")
    );
}
