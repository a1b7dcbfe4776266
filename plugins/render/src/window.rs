//! The installation window (winit): the same frames as headless, presented on screen,
//! with an orbit / pan / zoom camera (left drag, right drag, wheel), H for the HUD, V for
//! the debug views, F11 for fullscreen, Esc to quit.

use crate::Renderer;
use noctiluca_engine::app::{Resume, RunLimits, RunOutcome, closed_pause, device_lost};
use noctiluca_engine::bevy_app::App;
use noctiluca_engine::bevy_ecs::prelude::*;
use noctiluca_engine::diagnostics::Diagnostics;
use noctiluca_engine::glam::Vec3;
use noctiluca_engine::gpu::GpuContext;
use noctiluca_engine::scene::{OutputSettings, SceneInfo};
use noctiluca_engine::wgpu;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use winit::application::ApplicationHandler;
use winit::event::{ElementState, MouseButton, MouseScrollDelta, WindowEvent};
use winit::event_loop::{ActiveEventLoop, ControlFlow, EventLoop};
use winit::keyboard::{Key, NamedKey};
use winit::window::{Fullscreen, Window, WindowId};

/// The surface texture of the frame being drawn, for the render system.
#[derive(Resource)]
pub struct PresentTarget {
    pub view: wgpu::TextureView,
    pub format: wgpu::TextureFormat,
}

/// Builds the app anew after its GPU device was lost, going on from `Resume`.
pub type Rebuild<'a> = &'a mut dyn FnMut(Resume) -> Result<App, String>;

struct Runner<'a> {
    app: Option<App>,
    rebuild: Rebuild<'a>,
    limits: RunLimits,
    stop: Arc<AtomicBool>,
    window: Option<Arc<Window>>,
    surface: Option<(wgpu::Surface<'static>, wgpu::SurfaceConfiguration)>,
    error: Option<String>,
    interrupted: bool,
    drag: Option<(MouseButton, (f64, f64))>,
    cursor: (f64, f64),
    awake: Option<crate::awake::KeepAwake>,
    /// Outside the opening hours: the wait between frames.
    closed_pause: Option<std::time::Duration>,
    last_frame: std::time::Instant,
}

/// Runs the app in a window until closed, Esc, the limits, or `stop`. When the GPU device
/// is lost, `rebuild` makes the app anew, and the window goes on drawing it.
pub fn run_windowed(
    app: App,
    limits: RunLimits,
    stop: Arc<AtomicBool>,
    rebuild: Rebuild<'_>,
) -> Result<(App, RunOutcome), String> {
    if !app.world().contains_resource::<Renderer>() {
        return Err(
            "a window needs the \"render\" effect in the scene (or run with --headless)".into(),
        );
    }
    let event_loop = EventLoop::new().map_err(|e| format!("cannot open the display: {e}"))?;
    let mut app = app;
    // The operator's HUD is on in the window (H toggles it); headless frames stay clean.
    app.world_mut().resource_mut::<Renderer>().hud_visible = true;
    let mut runner = Runner {
        app: Some(app),
        rebuild,
        limits,
        stop,
        window: None,
        surface: None,
        error: None,
        interrupted: false,
        drag: None,
        cursor: (0.0, 0.0),
        awake: None,
        closed_pause: None,
        last_frame: std::time::Instant::now(),
    };
    event_loop
        .run_app(&mut runner)
        .map_err(|e| format!("window event loop: {e}"))?;
    if let Some(e) = runner.error {
        return Err(e);
    }
    let app = runner.app.take().expect("app");
    let frames = app.world().resource::<Diagnostics>().frames;
    Ok((
        app,
        RunOutcome {
            frames,
            interrupted: runner.interrupted,
            device_lost: None,
        },
    ))
}

impl Runner<'_> {
    fn app(&mut self) -> &mut App {
        self.app.as_mut().expect("app")
    }

    fn configure(&mut self, width: u32, height: u32) {
        let ctx = self.app().world().resource::<GpuContext>().clone();
        if let Some((surface, config)) = &mut self.surface {
            config.width = width.max(1);
            config.height = height.max(1);
            surface.configure(&ctx.device, config);
        }
        self.app()
            .world_mut()
            .resource_mut::<Renderer>()
            .resize(&ctx, width, height);
    }

    fn frame(&mut self, event_loop: &ActiveEventLoop) {
        let ctx = self.app().world().resource::<GpuContext>().clone();
        let Some((surface, config)) = &self.surface else {
            return;
        };
        let texture = match surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(t)
            | wgpu::CurrentSurfaceTexture::Suboptimal(t) => t,
            wgpu::CurrentSurfaceTexture::Outdated | wgpu::CurrentSurfaceTexture::Lost => {
                surface.configure(&ctx.device, config);
                return;
            }
            other => {
                tracing::warn!("surface not ready: {other:?}");
                return;
            }
        };
        let format = config.format;
        let view = texture.texture.create_view(&Default::default());
        let app = self.app();
        app.world_mut()
            .insert_resource(PresentTarget { view, format });
        app.update();
        let target = app.world_mut().remove_resource::<PresentTarget>();
        let ctx = self.app().world().resource::<GpuContext>().clone();
        // Outside the opening hours nothing draws: the screen is black, a frame at
        // `closed_fps`.
        self.closed_pause = closed_pause(self.app());
        if self.closed_pause.is_some()
            && let Some(target) = target
        {
            let mut enc = ctx.device.create_command_encoder(&Default::default());
            enc.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("closed: black"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view: &target.view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color::BLACK),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                ..Default::default()
            });
            ctx.queue.submit([enc.finish()]);
        }
        self.last_frame = std::time::Instant::now();
        ctx.queue.present(texture);
        drop(ctx);
        if let Some(why) = device_lost(self.app()) {
            self.recover(event_loop, &why);
            return;
        }
        if self.stop.load(Ordering::SeqCst) {
            self.interrupted = true;
            event_loop.exit();
        } else if self.limits.reached(self.app.as_ref().expect("app")) {
            event_loop.exit();
        }
    }

    fn camera_input(&mut self, dx: f32, dy: f32, zoom: f32, button: Option<MouseButton>) {
        let mut r = self.app().world_mut().resource_mut::<Renderer>();
        let cam = &mut r.settings.camera;
        let offset = cam.eye - cam.target;
        let dist = offset.length();
        match button {
            Some(MouseButton::Left) => {
                // Orbit about the target: yaw around y, pitch within ±85°.
                let yaw = -dx * 0.005;
                let mut pitch = (offset.y / dist).asin() + dy * 0.005;
                pitch = pitch.clamp(-1.48, 1.48);
                let horiz = Vec3::new(offset.x, 0.0, offset.z);
                let ang = horiz.z.atan2(horiz.x) + yaw;
                cam.eye = cam.target
                    + Vec3::new(
                        ang.cos() * pitch.cos(),
                        pitch.sin(),
                        ang.sin() * pitch.cos(),
                    ) * dist;
            }
            Some(MouseButton::Right) => {
                let fwd = -offset / dist;
                let right = fwd.cross(Vec3::Y).normalize_or_zero();
                let up = right.cross(fwd);
                let shift = (-right * dx + up * dy) * dist * 0.0015;
                cam.eye += shift;
                cam.target += shift;
            }
            _ => {}
        }
        if zoom != 0.0 {
            cam.eye = cam.target + offset * (1.0 - zoom * 0.1).clamp(0.2, 5.0);
        }
    }

    /// Draws into `window` with the app's device: a surface, configured to its size.
    fn attach(&mut self, window: &Arc<Window>) -> Result<(), String> {
        let vsync = self.app().world().resource::<Renderer>().settings.vsync;
        let ctx = self.app().world().resource::<GpuContext>().clone();
        let surface = ctx
            .instance
            .create_surface(window.clone())
            .map_err(|e| format!("cannot draw into the window: {e}"))?;
        let caps = surface.get_capabilities(&ctx.adapter);
        let Some(format) = caps
            .formats
            .iter()
            .copied()
            .find(|f| f.is_srgb())
            .or(caps.formats.first().copied())
        else {
            return Err(format!(
                "the GPU `{}` cannot present to this window",
                ctx.info.name
            ));
        };
        let size = window.inner_size();
        let config = wgpu::SurfaceConfiguration {
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            format,
            width: size.width.max(1),
            height: size.height.max(1),
            present_mode: if vsync {
                wgpu::PresentMode::AutoVsync
            } else {
                wgpu::PresentMode::AutoNoVsync
            },
            desired_maximum_frame_latency: 2,
            alpha_mode: caps.alpha_modes[0],
            view_formats: vec![],
            color_space: wgpu::SurfaceColorSpace::Auto,
        };
        surface.configure(&ctx.device, &config);
        tracing::info!("window {}×{} ({format:?})", config.width, config.height);
        self.surface = Some((surface, config));
        self.configure(size.width, size.height);
        Ok(())
    }

    /// The device was lost: the same scene on a new device, in the same window.
    fn recover(&mut self, event_loop: &ActiveEventLoop, why: &str) {
        let resume = Resume::after(self.app(), why);
        let hud = self.app().world().resource::<Renderer>().hud_visible;
        // The surface belongs to the old device's instance; both go before the new app.
        self.surface = None;
        self.app = None;
        match (self.rebuild)(resume) {
            Ok(mut app) => {
                app.world_mut().resource_mut::<Renderer>().hud_visible = hud;
                self.app = Some(app);
            }
            Err(e) => {
                self.error = Some(e);
                event_loop.exit();
                return;
            }
        }
        if let Some(window) = self.window.clone()
            && let Err(e) = self.attach(&window)
        {
            self.error = Some(e);
            event_loop.exit();
        }
    }
}

impl ApplicationHandler for Runner<'_> {
    fn resumed(&mut self, event_loop: &ActiveEventLoop) {
        if self.window.is_some() {
            return;
        }
        let (title, settings, (w, h)) = {
            let world = self.app().world();
            let r = world.resource::<Renderer>();
            (
                format!("Noctiluca — {}", world.resource::<SceneInfo>().name),
                r.settings.clone(),
                r.size(),
            )
        };
        let output = self.app().world().resource::<OutputSettings>().clone();
        let mut attrs = Window::default_attributes()
            .with_title(title)
            .with_inner_size(winit::dpi::PhysicalSize::new(w, h));
        if !output.monitor.is_empty() {
            attrs = attrs.with_fullscreen(Some(Fullscreen::Borderless(named_monitor(
                event_loop,
                &output.monitor,
            ))));
        } else if settings.fullscreen {
            attrs = attrs.with_fullscreen(Some(Fullscreen::Borderless(None)));
        }
        let window = match event_loop.create_window(attrs) {
            Ok(w) => Arc::new(w),
            Err(e) => {
                self.error = Some(format!("cannot create a window: {e}"));
                event_loop.exit();
                return;
            }
        };
        if output.hide_cursor {
            window.set_cursor_visible(false);
        }
        if output.keep_awake {
            self.awake = crate::awake::KeepAwake::start();
        }
        self.window = Some(window.clone());
        if let Err(e) = self.attach(&window) {
            self.error = Some(e);
            event_loop.exit();
        }
    }

    fn window_event(&mut self, event_loop: &ActiveEventLoop, _id: WindowId, event: WindowEvent) {
        match event {
            WindowEvent::CloseRequested => event_loop.exit(),
            WindowEvent::Resized(size) => self.configure(size.width, size.height),
            WindowEvent::KeyboardInput { event, .. } if event.state == ElementState::Pressed => {
                match event.logical_key {
                    Key::Named(NamedKey::Escape) => event_loop.exit(),
                    Key::Character(ref c) if c.eq_ignore_ascii_case("h") => {
                        let mut r = self.app().world_mut().resource_mut::<Renderer>();
                        r.hud_visible = !r.hud_visible;
                    }
                    Key::Character(ref c) if c.eq_ignore_ascii_case("v") => {
                        use crate::View;
                        let mut r = self.app().world_mut().resource_mut::<Renderer>();
                        r.settings.view = match r.settings.view {
                            View::Glow => View::Speed,
                            View::Speed => View::Density,
                            View::Density => View::Index,
                            View::Index => View::Glow,
                        };
                    }
                    Key::Named(NamedKey::F11) => {
                        if let Some(w) = &self.window {
                            let full = w.fullscreen().is_some();
                            w.set_fullscreen((!full).then_some(Fullscreen::Borderless(None)));
                        }
                    }
                    _ => {}
                }
            }
            WindowEvent::MouseInput { state, button, .. } => {
                self.drag = (state == ElementState::Pressed).then_some((button, self.cursor));
            }
            WindowEvent::CursorMoved { position, .. } => {
                let prev = self.cursor;
                self.cursor = (position.x, position.y);
                if let Some((button, _)) = self.drag {
                    let (dx, dy) = ((position.x - prev.0) as f32, (position.y - prev.1) as f32);
                    self.camera_input(dx, dy, 0.0, Some(button));
                }
            }
            WindowEvent::MouseWheel { delta, .. } => {
                let z = match delta {
                    MouseScrollDelta::LineDelta(_, y) => y,
                    MouseScrollDelta::PixelDelta(p) => p.y as f32 / 50.0,
                };
                self.camera_input(0.0, 0.0, z, None);
            }
            WindowEvent::RedrawRequested => self.frame(event_loop),
            _ => {}
        }
    }

    fn about_to_wait(&mut self, event_loop: &ActiveEventLoop) {
        if let Some(awake) = &mut self.awake {
            awake.tick(std::time::Instant::now());
        }
        if self.stop.load(Ordering::SeqCst) {
            self.interrupted = true;
            event_loop.exit();
            return;
        }
        if let Some(pause) = self.closed_pause {
            let due = self.last_frame + pause;
            if std::time::Instant::now() < due {
                event_loop.set_control_flow(ControlFlow::WaitUntil(due));
                return;
            }
        }
        event_loop.set_control_flow(ControlFlow::Poll);
        if let Some(w) = &self.window {
            w.request_redraw();
        }
    }
}

/// The monitor called `name`, listing the monitors in the log; an unknown name is warned
/// with the names there are, and the window goes on the primary monitor instead (`None`:
/// the current one).
fn named_monitor(
    event_loop: &ActiveEventLoop,
    name: &str,
) -> Option<winit::monitor::MonitorHandle> {
    let monitors: Vec<_> = event_loop.available_monitors().collect();
    let describe = |m: &winit::monitor::MonitorHandle| {
        let size = m.size();
        format!(
            "{} {}×{}",
            m.name().unwrap_or_else(|| "(unnamed)".into()),
            size.width,
            size.height
        )
    };
    let list = monitors.iter().map(describe).collect::<Vec<_>>().join(", ");
    tracing::info!("monitors: {list}");
    match monitors.iter().find(|m| m.name().as_deref() == Some(name)) {
        Some(m) => {
            tracing::info!("fullscreen on monitor {}", describe(m));
            Some(m.clone())
        }
        None => {
            let fallback = event_loop
                .primary_monitor()
                .or_else(|| monitors.first().cloned());
            tracing::warn!(
                "[output] monitor {name:?} is not connected (monitors: {list}); fullscreen on {}",
                fallback.as_ref().map_or("the current one".into(), describe)
            );
            fallback
        }
    }
}
