//! Building an app from a validated scene, and running it headless.

use crate::clock::{ClockMode, SimClock, tick_clock};
use crate::diagnostics::{Diagnostics, begin_frame_mark, end_frame_mark, phase_mark};
use crate::frame::{FrameCapture, FrameImage, write_frame};
use crate::phase::{EngineSet, Frame, Phase, Step, StepTime, Stepping};
use crate::scene::{SceneCommon, ScenePlan};
use bevy_app::{App, Plugin};
use bevy_ecs::change_detection::Tick;
use bevy_ecs::message::MessageRegistry;
use bevy_ecs::prelude::*;
use bevy_ecs::schedule::ScheduleLabel;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};

/// How the installation runs this app.
#[derive(Resource, Clone, Debug)]
pub struct EngineOptions {
    pub clock_mode: ClockMode,
    /// Write PNG frames here (`--out`).
    pub frames_dir: Option<PathBuf>,
    /// Encode the frames into this video file with ffmpeg (`--video`).
    pub video: Option<PathBuf>,
    /// Resolve GPU timestamps each frame (costs a readback; for `--stats` and benches).
    pub gpu_timing: bool,
    /// No window: render offscreen.
    pub headless: bool,
    /// Rewrite the health report here every second (`--health`).
    pub health_file: Option<PathBuf>,
    /// Where this app goes on from when it replaces one whose GPU device was lost.
    pub resume: Option<Resume>,
    /// Fault injection for tests: destroy the GPU device as frame N begins, so that frame
    /// runs on a lost device and the installation must recover.
    pub lose_device_at: Option<u64>,
}

/// What a rebuilt app keeps of the one it replaces (see [`device_lost`]): the scene
/// starts again from its initial state, on the clock where the old app stopped, with its
/// frame numbers, errors and uptime, so limits, frame files and health go on as before.
#[derive(Clone, Debug)]
pub struct Resume {
    /// The first frame of the new app (the frame after the last one run).
    pub frame: u64,
    pub sim_time: f64,
    pub errors: u64,
    pub last_error: Option<String>,
    /// GPU devices lost so far in this run.
    pub device_losses: u64,
    pub started: std::time::Instant,
}

impl Resume {
    /// Where an app that has just finished a frame goes on, after losing its device
    /// (`why`: the reason, reported as an error).
    pub fn after(app: &App, why: &str) -> Resume {
        let world = app.world();
        let clock = world.resource::<SimClock>();
        let diag = world.resource::<Diagnostics>();
        Resume {
            frame: clock.frame + 1,
            sim_time: clock.sim_time + clock.frame_dt(),
            errors: diag.errors + 1,
            last_error: Some(format!(
                "GPU device lost at frame {} ({why}): the scene restarted on a new device",
                clock.frame
            )),
            device_losses: diag.device_losses + 1,
            started: diag.started(),
        }
    }
}

/// Outside the opening hours, how long to wait before the next frame (a frame at
/// `[hours] closed_fps`); `None` while open.
pub fn closed_pause(app: &App) -> Option<std::time::Duration> {
    let opening = app.world().get_resource::<crate::hours::Opening>()?;
    (!opening.open)
        .then(|| std::time::Duration::from_secs_f64(1.0 / opening.hours.closed_fps.max(0.1)))
}

/// Why the app's GPU device was lost, if it has one and it was. A lost device cannot be
/// used again: the installation then builds the app anew (a new device, pipelines and
/// buffers, the scene from its start) with [`Resume::after`] and goes on.
pub fn device_lost(app: &App) -> Option<String> {
    app.world()
        .get_resource::<crate::gpu::GpuContext>()
        .and_then(|ctx| ctx.lost())
}

/// Destroys the GPU device as frame `lose_device_at` begins (fault injection, for tests).
fn inject_device_loss(
    options: Res<EngineOptions>,
    clock: Res<SimClock>,
    ctx: Option<Res<crate::gpu::GpuContext>>,
) {
    if options.lose_device_at == Some(clock.frame)
        && let Some(ctx) = ctx
    {
        tracing::warn!(
            "destroying the GPU device at frame {} (--lose-device-at)",
            clock.frame
        );
        ctx.device.destroy();
    }
}

impl Default for EngineOptions {
    fn default() -> Self {
        EngineOptions {
            clock_mode: ClockMode::Lockstep,
            frames_dir: None,
            video: None,
            gpu_timing: false,
            headless: true,
            health_file: None,
            resume: None,
            lose_device_at: None,
        }
    }
}

/// Problems plugins met while building (no GPU, a file they could not load).
/// [`ScenePlan::build_app`] turns them into an error instead of a half-built app.
#[derive(Resource, Default, Debug)]
pub struct StartupErrors(pub Vec<String>);

/// Reports a plugin's failure to build; the installation prints it and exits non-zero.
pub fn startup_error(app: &mut App, message: impl Into<String>) {
    app.world_mut()
        .get_resource_or_insert_with(StartupErrors::default)
        .0
        .push(message.into());
}

/// The engine's own plugin: the frame schedule and its phases, the clock, diagnostics
/// and frame output. Always added first.
pub struct EnginePlugin {
    pub common: SceneCommon,
    pub options: EngineOptions,
}

impl Plugin for EnginePlugin {
    fn build(&self, app: &mut App) {
        app.init_schedule(Frame);
        app.init_schedule(Step);
        app.main_mut().update_schedule = Some(Frame.intern());
        app.configure_sets(
            Frame,
            (
                EngineSet::BeginFrame,
                Phase::Input,
                Phase::Simulate,
                Phase::Effects,
                Phase::Output,
                Phase::Render,
                EngineSet::Report,
                EngineSet::EndFrame,
            )
                .chain(),
        );
        app.configure_sets(Frame, EngineSet::Steps.in_set(Phase::Simulate));
        // Outside the opening hours no phase runs: the scene idles dark.
        for phase in Phase::ALL {
            app.configure_sets(Frame, phase.run_if(crate::hours::scene_open));
        }
        let mut diagnostics = Diagnostics::new(self.options.gpu_timing);
        let clock = match &self.options.resume {
            None => SimClock::new(self.common.clock, self.options.clock_mode),
            Some(r) => {
                diagnostics.resume(r);
                SimClock::resumed(
                    self.common.clock,
                    self.options.clock_mode,
                    r.frame,
                    r.sim_time,
                )
            }
        };
        app.insert_resource(clock)
            .insert_resource(self.common.tank)
            .insert_resource(self.common.info.clone())
            .insert_resource(self.common.output.clone())
            .insert_resource(self.options.clone())
            .insert_resource(diagnostics)
            .init_resource::<Stepping>()
            .init_resource::<StepTime>()
            .insert_resource(FrameCapture::new(self.options.frames_dir.clone()))
            .init_resource::<FrameImage>()
            .init_resource::<StartupErrors>()
            .insert_resource(crate::supervise::Supervisor::from_env())
            .insert_resource(crate::health::Health::new(self.options.health_file.clone()))
            .insert_resource(crate::hours::Opening::new(self.common.hours.clone()));
        app.add_systems(
            Frame,
            (
                crate::hours::update_opening,
                tick_clock,
                begin_frame_mark,
                inject_device_loss,
            )
                .chain()
                .in_set(EngineSet::BeginFrame),
        )
        .add_systems(Frame, run_steps.in_set(EngineSet::Steps))
        .add_systems(
            Frame,
            (
                phase_mark::<1>.after(Phase::Input).before(Phase::Simulate),
                phase_mark::<2>
                    .after(Phase::Simulate)
                    .before(Phase::Effects),
                phase_mark::<3>.after(Phase::Effects).before(Phase::Output),
                phase_mark::<4>.after(Phase::Output).before(Phase::Render),
            ),
        )
        .add_systems(
            Frame,
            // Messages between plugins live for one frame after they were written: each
            // reader sees each message once whatever its place in the frame.
            (
                end_frame_mark,
                write_frame,
                crate::supervise::supervise,
                crate::health::update_health,
                update_messages,
            )
                .chain()
                .in_set(EngineSet::EndFrame),
        );
    }
}

/// The frame's runs of the [`Step`] schedule ([`Stepping::runs`]), each with its
/// [`StepTime`].
fn run_steps(world: &mut World) {
    let (steps, fixed_dt) = {
        let clock = world.resource::<SimClock>();
        (clock.steps_this_frame, clock.settings.fixed_dt)
    };
    let (dt, count) = world.resource::<Stepping>().runs(steps, fixed_dt);
    for index in 0..count {
        *world.resource_mut::<StepTime>() = StepTime { dt, index, count };
        world.run_schedule(Step);
    }
}

/// Ages every registered message queue by one frame (Bevy's `message_update_system`, which
/// runs in the `First` schedule this engine does not have): a message lives through the
/// frame it was written in and the next, so each reader sees it once.
fn update_messages(world: &mut World, mut last_change_tick: Local<Tick>) {
    world.try_resource_scope(|world, mut registry: Mut<MessageRegistry>| {
        registry.run_updates(world, *last_change_tick);
    });
    *last_change_tick = world.change_tick();
}

impl ScenePlan {
    /// Builds the app: the engine, then the plugins of the scene's effects only.
    pub fn build_app(self, options: EngineOptions) -> Result<App, Vec<String>> {
        self.build_app_with(options, |_| {})
    }

    /// As [`build_app`](Self::build_app), with plugins the scene does not name (what the
    /// command line asks for, such as a particle export) added by `extra` after the
    /// scene's, before the app is finished.
    pub fn build_app_with(
        self,
        options: EngineOptions,
        extra: impl FnOnce(&mut App),
    ) -> Result<App, Vec<String>> {
        let mut app = App::empty();
        if let Some(dir) = &options.frames_dir
            && let Err(e) = std::fs::create_dir_all(dir)
        {
            return Err(vec![format!(
                "cannot create the frames directory {}: {e}",
                dir.display()
            )]);
        }
        let video = match &options.video {
            Some(path) => Some(
                crate::frame::VideoOut::new(path.clone(), 1.0 / self.common.clock.fixed_dt)
                    .map_err(|e| vec![e])?,
            ),
            None => None,
        };
        app.add_plugins(EnginePlugin {
            common: self.common,
            options,
        });
        for (_, effect) in self.plugins {
            effect.add_to(&mut app);
        }
        extra(&mut app);
        app.world_mut().resource_mut::<FrameCapture>().video = video;
        app.finish();
        app.cleanup();
        let errors = std::mem::take(&mut app.world_mut().resource_mut::<StartupErrors>().0);
        // GPU pass timing is switched on once a plugin has created the context.
        if let Some(ctx) = app.world().get_resource::<crate::gpu::GpuContext>()
            && app.world().resource::<EngineOptions>().gpu_timing
        {
            ctx.profiler.lock().expect("profiler").set_enabled(true);
        }
        if errors.is_empty() {
            Ok(app)
        } else {
            Err(errors)
        }
    }
}

/// When a run stops.
#[derive(Clone, Copy, Debug, Default)]
pub struct RunLimits {
    pub frames: Option<u64>,
    /// Simulated seconds.
    pub seconds: Option<f64>,
}

impl RunLimits {
    pub fn reached(&self, app: &App) -> bool {
        let clock = app.world().resource::<SimClock>();
        let frames_done = app.world().resource::<Diagnostics>().frames;
        self.frames.is_some_and(|n| frames_done >= n)
            || self
                .seconds
                .is_some_and(|s| clock.sim_time + clock.frame_dt() >= s - 1e-9)
    }
}

#[derive(Debug)]
pub struct RunOutcome {
    pub frames: u64,
    pub interrupted: bool,
    /// The run stopped because the GPU device was lost (why): build the app anew and go
    /// on ([`Resume::after`]).
    pub device_lost: Option<String>,
}

/// Runs frames until the limits are reached or `stop` is set (Ctrl-C, SIGTERM). The
/// frame in flight always completes, so its image and the stats are still written.
/// A lost GPU device also ends it, with [`RunOutcome::device_lost`] set.
pub fn run_headless(app: &mut App, limits: RunLimits, stop: &AtomicBool) -> RunOutcome {
    let mut interrupted = false;
    let mut lost = None;
    loop {
        if stop.load(Ordering::SeqCst) {
            interrupted = true;
            break;
        }
        app.update();
        if limits.reached(app) {
            break;
        }
        lost = device_lost(app);
        if lost.is_some() {
            break;
        }
        if let Some(pause) = closed_pause(app) {
            std::thread::sleep(pause);
        }
    }
    RunOutcome {
        frames: app.world().resource::<Diagnostics>().frames,
        interrupted,
        device_lost: lost,
    }
}
