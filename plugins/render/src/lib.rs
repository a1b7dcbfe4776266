//! Noctiluca rendering (effect `render`): glowing particles over black, offscreen
//! (PNG frames) or in a window.
//!
//! Particles are drawn as soft additive splats into an HDR target, then tone-mapped.
//! With the GPU water backend the splats read the simulation's buffers directly;
//! with the CPU backend the positions are uploaded once per frame.

pub mod hud;
mod renderer;
pub mod window;

pub use renderer::{Camera, RenderSettings, Renderer, View};

use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::Bounds;
use noctiluca_signals::ParticleLight;
use noctiluca_sph::Water;

/// System sets of this plugin, for ordering against it.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum RenderSet {
    Draw,
}

pub struct RenderPlugin {
    pub settings: RenderSettings,
}

impl Effect for RenderPlugin {
    const NAME: &'static str = "render";
    const SUMMARY: &'static str = "glowing particles over black: a window, or PNG frames headless";
    const REQUIRES: &'static [&'static str] = &["water"];

    fn from_scene(scene: &SceneCommon, r: &SectionReader) -> Self {
        let d = RenderSettings::for_tank(&scene.tank);
        let cam = r.table("camera");
        let camera = Camera {
            eye: cam.vec3("eye", d.camera.eye, Bounds::ANY),
            target: cam.vec3("target", d.camera.target, Bounds::ANY),
            fov_y_deg: cam.f32("fov_y_deg", d.camera.fov_y_deg, Bounds::between(5.0, 150.0)),
        };
        if camera.eye.distance(camera.target) < 1e-4 {
            cam.error("eye", "camera eye and target must differ");
        }
        cam.finish();
        let settings = RenderSettings {
            camera,
            splat_radius: r.f32("splat_radius", d.splat_radius, Bounds::above_to(0.0, 1.0)),
            exposure: r.f32("exposure", d.exposure, Bounds::above_to(0.0, 1000.0)),
            glow_speed: r.f32("glow_speed", d.glow_speed, Bounds::above_to(0.0, 100.0)),
            glow_threshold: r.f32(
                "glow_threshold",
                d.glow_threshold,
                Bounds::between(0.0, 100.0),
            ),
            water_light: r.f32("water_light", d.water_light, Bounds::between(0.0, 1.0)),
            bloom: r.f32("bloom", d.bloom, Bounds::between(0.0, 10.0)),
            bloom_threshold: r.f32(
                "bloom_threshold",
                d.bloom_threshold,
                Bounds::between(0.0, 100.0),
            ),
            view: r.choice(
                "view",
                d.view,
                &[
                    ("glow", View::Glow),
                    ("speed", View::Speed),
                    ("density", View::Density),
                    ("index", View::Index),
                ],
            ),
            fullscreen: r.bool("fullscreen", d.fullscreen),
            vsync: r.bool("vsync", d.vsync),
            ..d
        };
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
        app.insert_resource(renderer)
            .add_systems(Frame, draw.in_set(RenderSet::Draw).in_set(Phase::Render));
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
        diag.last_error.as_deref().unwrap_or("none")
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
        let lines = hud_lines(&info.name, fps, &water, &diag, renderer.settings.view);
        renderer.set_hud(lines);
    }
    renderer.draw(
        &ctx,
        &water,
        &light.emission,
        present.as_ref().map(|p| (&p.view, p.format)),
    );
    if capture.wants_frame() {
        renderer.read_back(&ctx, &mut image, clock.frame);
    }
}
