//! Noctiluca rendering (effect `render`): glowing particles over black, offscreen
//! (PNG frames) or in a window.
//!
//! Particles are drawn as soft additive splats into an HDR target, then tone-mapped.
//! With the GPU water backend the splats read the simulation's buffers directly;
//! with the CPU backend the positions are uploaded once per frame.

mod awake;
pub mod hud;
mod renderer;
pub mod window;

pub use renderer::{Camera, RenderSettings, Renderer, View};

use noctiluca_engine::key;
use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::Bounds;
use noctiluca_engine::scene::schema::{self, Key, KeyDoc};
use noctiluca_signals::{LiveKeys, ParameterOutcome, ParticleLight, PropSurfaces, SetParameter};
use noctiluca_sph::Water;

/// System sets of this plugin, for ordering against it.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RenderSet {
    Draw,
}

pub struct RenderPlugin {
    pub settings: RenderSettings,
}

const VIEWS: &[(&str, View)] = &[
    ("glow", View::Glow),
    ("speed", View::Speed),
    ("density", View::Density),
    ("index", View::Index),
];

/// The `[render]` section's keys.
const KEYS: &[Key<RenderSettings>] = &[
    key!(f32 "splat_radius" => splat_radius, Bounds::above_to(0.0, 1.0), "m", "radius of a particle's splat"),
    key!(f32 "exposure" => exposure, Bounds::above_to(0.0, 1000.0), "", "overall brightness"),
    key!(f32 "glow_speed" => glow_speed, Bounds::above_to(0.0, 100.0), "m/s", "without the glow effect: flow speed of full light"),
    key!(f32 "glow_threshold" => glow_threshold, Bounds::between(0.0, 100.0), "m/s", "without the glow effect: flow speed below which nothing lights"),
    key!(f32 "water_light" => water_light, Bounds::between(0.0, 1.0), "", "brightness of still water (0: darkness)"),
    key!(f32 "prop_light" => prop_light, Bounds::between(0.0, 10.0), "", "brightness of the props' surfaces (0: not drawn)"),
    key!(f32 "bloom" => bloom, Bounds::between(0.0, 10.0), "", "glare around bright light (0: none)"),
    key!(f32 "bloom_threshold" => bloom_threshold, Bounds::between(0.0, 100.0), "", "HDR level above which light glares"),
    key!(choice "view" => view, VIEWS, "", "what the colour shows (V cycles in the window)"),
    key!(bool "fullscreen" => fullscreen, "", "start the window fullscreen"),
    key!(bool "vsync" => vsync, "", "wait for the display's refresh"),
];

/// The `[render.camera]` table's keys.
const CAMERA_KEYS: &[Key<Camera>] = &[
    key!(vec3 "eye" => eye, Bounds::ANY, "m", "camera position (default: in front of the tank and a little above, its front face filling 75 % of the frame)"),
    key!(vec3 "target" => target, Bounds::ANY, "m", "point looked at (default: the tank's centre)"),
    key!(f32 "fov_y_deg" => fov_y_deg, Bounds::between(5.0, 150.0), "°", "vertical field of view"),
];

impl Effect for RenderPlugin {
    const NAME: &'static str = "render";
    const SUMMARY: &'static str = "glowing particles over black: a window, or PNG frames headless";
    const REQUIRES: &'static [&'static str] = &["water"];

    fn keys() -> Vec<KeyDoc> {
        // Defaults of the reference tank and frame; the camera's follow the scene's.
        let out = noctiluca_engine::scene::OutputSettings::default();
        let d = RenderSettings::for_tank(&Tank::default(), out.width as f32 / out.height as f32);
        let mut rows = schema::doc_rows(KEYS, &d);
        rows.extend(schema::doc_rows_in("camera", CAMERA_KEYS, &d.camera));
        rows
    }

    fn from_scene(scene: &SceneCommon, r: &SectionReader) -> Self {
        let aspect = scene.output.width as f32 / scene.output.height as f32;
        let mut settings = RenderSettings::for_tank(&scene.tank, aspect);
        let cam = r.table("camera");
        cam.read_keys(CAMERA_KEYS, &mut settings.camera);
        if settings.camera.eye.distance(settings.camera.target) < 1e-4 {
            cam.error("eye", "camera eye and target must differ");
        }
        cam.finish();
        r.read_keys(KEYS, &mut settings);
        if settings.glow_threshold >= settings.glow_speed {
            r.error(
                "glow_threshold",
                format!(
                    "glow_threshold {} m/s must be below glow_speed {} m/s",
                    settings.glow_threshold, settings.glow_speed
                ),
            );
        }
        RenderPlugin { settings }
    }
}

impl Plugin for RenderPlugin {
    fn build(&self, app: &mut App) {
        noctiluca_signals::register(app);
        if let Err(e) = GpuContext::require(app) {
            startup_error(app, format!("render: {e}"));
        }
    }

    /// After the water is built (its `finish` runs first): the renderer reads its rest
    /// density.
    fn finish(&self, app: &mut App) {
        let Some(ctx) = app.world().get_resource::<GpuContext>().cloned() else {
            return; // no GPU, said in build
        };
        let output = app
            .world()
            .resource::<noctiluca_engine::scene::OutputSettings>()
            .clone();
        let tank = *app.world().resource::<Tank>();
        let mut settings = self.settings.clone();
        // The density view is relative to the water's rest density.
        if let Some(w) = app.world().get_resource::<Water>() {
            settings.rest_density = w.config.params.rest_density;
        }
        let renderer = match Renderer::new(&ctx, settings, tank, output.width, output.height) {
            Ok(r) => r,
            Err(e) => return startup_error(app, format!("render: {e}")),
        };
        app.world_mut()
            .resource_mut::<LiveKeys>()
            .add("render", LIVE.iter().copied());
        app.insert_resource(renderer).add_systems(
            Frame,
            (
                set_live.in_set(Phase::Render).before(RenderSet::Draw),
                draw.in_set(RenderSet::Draw).in_set(Phase::Render),
            ),
        );
    }
}

/// The `[render]` keys a control surface may change while the scene runs.
const LIVE: &[&str] = &[
    "exposure",
    "bloom",
    "bloom_threshold",
    "water_light",
    "prop_light",
];

/// Live changes of the `[render]` section, with the scene's own rules.
fn set_live(
    mut changes: MessageReader<SetParameter>,
    mut outcomes: MessageWriter<ParameterOutcome>,
    mut renderer: ResMut<Renderer>,
) {
    for c in changes.read().filter(|c| c.section == "render") {
        let r = schema::set_live(
            "render",
            KEYS,
            LIVE,
            &c.key,
            &c.value,
            &mut renderer.settings,
        );
        outcomes.write(c.outcome(r));
    }
}

fn hud_lines(scene: &str, fps: f64, water: &Water, diag: &Diagnostics, view: View) -> Vec<String> {
    let ms = |p: Phase| diag.phase_mean(p) * 1e3;
    let r = &water.report;
    vec![
        format!("{scene}   {fps:.1} fps   view {view:?}   [H] HUD  [V] view"),
        format!(
            "particles {}   substeps {}   dt {:.2} ms   density error {:.2} %",
            water.len(),
            r.substeps,
            r.dt_min * 1e3,
            r.max_density_error * 100.0
        ),
        format!(
            "input {:.1}  simulate {:.1}  effects {:.1}  output {:.1}  render {:.1} ms",
            ms(Phase::Input),
            ms(Phase::Simulate),
            ms(Phase::Effects),
            ms(Phase::Output),
            ms(Phase::Render)
        ),
    ]
    .into_iter()
    .chain(diag.status.iter().map(|(k, v)| format!("{k}: {v}")))
    .chain(std::iter::once(format!(
        "last error: {}",
        // The first line: a pattern's error carries its traceback below.
        diag.last_error
            .as_deref()
            .and_then(|e| e.lines().next())
            .unwrap_or("none")
    )))
    .collect()
}

fn draw(
    mut renderer: ResMut<Renderer>,
    ctx: Res<GpuContext>,
    water: Res<Water>,
    capture: Res<FrameCapture>,
    clock: Res<SimClock>,
    diag: Res<Diagnostics>,
    info: Res<noctiluca_engine::scene::SceneInfo>,
    mut image: ResMut<FrameImage>,
    present: Option<Res<window::PresentTarget>>,
    light: Res<ParticleLight>,
    props: Res<PropSurfaces>,
    health: Res<noctiluca_engine::health::Health>,
    mut last: Local<Option<(std::time::Instant, f64)>>,
) {
    // Frames per second of the display (wall clock), smoothed.
    let now = std::time::Instant::now();
    let fps = match *last {
        Some((t, f)) => {
            let inst = 1.0 / (now - t).as_secs_f64().max(1e-6);
            0.9 * f + 0.1 * inst
        }
        None => 0.0,
    };
    *last = Some((now, fps));
    if renderer.hud_visible {
        let mut lines = hud_lines(&info.name, fps, &water, &diag, renderer.settings.view);
        lines.insert(1, health.line());
        renderer.set_hud(lines);
    }
    renderer.draw(
        &ctx,
        &water,
        &light.emission,
        &props.points,
        present.as_ref().map(|p| (&p.view, p.format)),
    );
    if capture.wants_frame() {
        renderer.read_back(&ctx, &mut image, clock.frame);
    }
}
