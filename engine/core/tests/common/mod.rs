#![allow(dead_code)]
// Test effects: small plugins that stand in for real ones, so the engine's own
// mechanisms (gating, prerequisites, phase order) are tested without any plugin crate.

use noctiluca_engine::prelude::*;

#[derive(Resource, Default)]
pub struct Log(pub Vec<&'static str>);

#[derive(Resource)]
pub struct AlphaState {
    pub gain: f32,
}

pub struct Alpha {
    pub gain: f32,
}

impl Effect for Alpha {
    const NAME: &'static str = "alpha";
    const SUMMARY: &'static str = "test effect";
    fn from_scene(_: &SceneCommon, r: &SectionReader) -> Self {
        Alpha {
            gain: r.f32("gain", 1.0, Bounds::between(0.0, 10.0)),
        }
    }
}

impl Plugin for Alpha {
    fn build(&self, app: &mut App) {
        app.init_resource::<Log>()
            .insert_resource(AlphaState { gain: self.gain })
            .add_systems(Frame, alpha_system.in_set(Phase::Simulate));
    }
}

pub fn alpha_system(mut log: ResMut<Log>) {
    log.0.push("alpha");
}

#[derive(Resource)]
pub struct BetaState;

pub struct Beta;

impl Effect for Beta {
    const NAME: &'static str = "beta";
    const SUMMARY: &'static str = "test effect that needs alpha";
    const REQUIRES: &'static [&'static str] = &["alpha"];
    fn from_scene(_: &SceneCommon, r: &SectionReader) -> Self {
        let _ = r.choice("mode", 0, &[("soft", 0), ("hard", 1)]);
        Beta
    }
}

impl Plugin for Beta {
    fn build(&self, app: &mut App) {
        assert!(
            app.world().contains_resource::<AlphaState>(),
            "prerequisites are built first"
        );
        app.insert_resource(BetaState)
            .add_systems(Frame, beta_system.in_set(Phase::Output));
    }
}

pub fn beta_system(mut log: ResMut<Log>) {
    log.0.push("beta");
}

pub fn registry() -> EffectRegistry {
    let mut r = EffectRegistry::new();
    r.register::<Beta>().register::<Alpha>();
    r
}

pub fn plan(text: &str) -> Result<ScenePlan, noctiluca_engine::scene::SceneErrors> {
    ScenePlan::parse(
        noctiluca_engine::scene::SourceFile::new("test.toml", text),
        &registry(),
    )
}

/// The systems of the frame schedule (runs one frame so the schedule is built).
pub fn system_names(app: &mut App) -> Vec<String> {
    app.update();
    let schedules = app.world().resource::<Schedules>();
    schedules
        .get(Frame)
        .expect("frame schedule")
        .systems()
        .expect("initialized")
        .map(|(_, sys)| sys.name().to_string())
        .collect()
}
