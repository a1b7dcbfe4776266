//! `noctiluca`: the installation binary.
//!
//! Exit codes: 0 success (also after Ctrl-C/SIGTERM, which end a run cleanly),
//! 1 runtime failure (no GPU, an output that cannot be written), 2 bad input
//! (invalid scene, bad arguments).

use clap::{Parser, Subcommand};
use noctiluca::registry;
use noctiluca_engine::app::{EngineOptions, Resume, RunLimits, run_headless};
use noctiluca_engine::clock::ClockMode;
use noctiluca_engine::diagnostics::Diagnostics;
use noctiluca_engine::frame::FrameCapture;
use noctiluca_engine::scene::ScenePlan;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};

#[derive(Parser)]
#[command(
    name = "noctiluca",
    version,
    about = "Glowing water you stir with your hands (Aida & Nagata, Virtual Noctiluca)"
)]
struct Cli {
    /// More log output (-v debug, -vv trace).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    verbose: u8,
    /// Less log output (-q warnings, -qq errors).
    #[arg(short, long, action = clap::ArgAction::Count, global = true)]
    quiet: u8,
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a scene: a window when a display exists, else headless PNG frames.
    Run(RunArgs),
    /// Validate scene files without running them; reports every error of each file.
    Check {
        #[arg(required = true)]
        scenes: Vec<PathBuf>,
    },
    /// List the effects a scene can ask for.
    Effects {
        /// Also every key of each effect's section (Markdown tables, as in the README).
        #[arg(long)]
        keys: bool,
    },
    /// Check a camera calibration: listen to the scene's stereo service for a while and
    /// write an image of the points over the tank (front and top views).
    Calibrate {
        scene: PathBuf,
        /// How long to listen (wall-clock seconds).
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        #[arg(long, default_value = "calibration.png")]
        out: PathBuf,
    },
    /// Benchmarks (see `noctiluca bench --help`).
    Bench(noctiluca_bench::BenchArgs),
}

#[derive(clap::Args)]
struct RunArgs {
    /// The scene file (TOML).
    scene: PathBuf,
    /// Render offscreen even if a display exists (chosen automatically without one).
    #[arg(long)]
    headless: bool,
    /// Stop after N frames.
    #[arg(long)]
    frames: Option<u64>,
    /// Stop after S seconds of simulated time. In a window or with --realtime the clock
    /// runs on wall time, so that is about S wall seconds while the water keeps pace (its
    /// frame budget, `[water] realtime_share`, gives up accuracy to keep it); headless
    /// without --realtime every frame is one fixed step, however long it takes.
    #[arg(long)]
    seconds: Option<f64>,
    /// Write PNG frames to DIR (headless default: out/<scene file stem>, e.g. out/default for
    /// scenes/default.toml).
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Encode the frames into a video FILE (.mp4, .mkv ...) with ffmpeg.
    #[arg(long, value_name = "FILE")]
    video: Option<PathBuf>,
    /// Write diagnostics as JSON to FILE at exit.
    #[arg(long, value_name = "FILE")]
    stats: Option<PathBuf>,
    /// Headless: advance the clock by wall time instead of one fixed step per frame.
    #[arg(long)]
    realtime: bool,
    /// Write the particles (position, velocity, density, light) of each exported frame to
    /// DIR as binary PLY, DIR/particles_000000.ply ..., in particle-id order (ParaView,
    /// Blender, Houdini, meshio read them).
    #[arg(long, value_name = "DIR")]
    export: Option<PathBuf>,
    /// Rewrite a health report (JSON: fps, lag, errors, camera, uptime) to FILE every second.
    #[arg(long, value_name = "FILE")]
    health: Option<PathBuf>,
    /// Export every N-th frame only (with --export).
    #[arg(long, value_name = "N", default_value_t = 1, requires = "export")]
    export_every: u64,
    /// Fault injection for tests: destroy the GPU device as frame N begins (the run must
    /// rebuild on a new device and go on).
    #[arg(long, value_name = "N", hide = true)]
    lose_device_at: Option<u64>,
}

/// Rebuilding the app after lost GPU devices, within bounds: a device lost again and
/// again (a GPU that is gone, a driver that keeps resetting) ends the run with an error,
/// for systemd to restart the service, rather than looping.
#[derive(Default)]
struct Recovery {
    losses: Vec<std::time::Instant>,
}

impl Recovery {
    /// More losses than this within [`Recovery::WINDOW`] give up.
    const MAX_LOSSES: usize = 3;
    const WINDOW: std::time::Duration = std::time::Duration::from_secs(60);
    /// Attempts to open a new device per loss, this far apart.
    const ATTEMPTS: u32 = 5;
    const RETRY: std::time::Duration = std::time::Duration::from_secs(2);

    fn rebuild(
        &mut self,
        resume: Resume,
        build: &mut impl FnMut(Resume) -> Result<noctiluca_engine::bevy_app::App, Vec<String>>,
    ) -> Result<noctiluca_engine::bevy_app::App, String> {
        let now = std::time::Instant::now();
        self.losses
            .retain(|t| now.duration_since(*t) < Self::WINDOW);
        self.losses.push(now);
        if self.losses.len() > Self::MAX_LOSSES {
            return Err(format!(
                "the GPU device was lost {} times within {} s; giving up",
                self.losses.len(),
                Self::WINDOW.as_secs()
            ));
        }
        tracing::warn!(
            "GPU device lost at frame {}: building the scene again on a new device",
            resume.frame.saturating_sub(1)
        );
        let mut last = Vec::new();
        for attempt in 1..=Self::ATTEMPTS {
            match build(resume.clone()) {
                Ok(app) => {
                    tracing::info!(
                        "the scene runs again on a new device (frame {})",
                        resume.frame
                    );
                    return Ok(app);
                }
                Err(errors) => {
                    tracing::error!(
                        "rebuild {attempt} of {} failed: {}",
                        Self::ATTEMPTS,
                        errors.join("; ")
                    );
                    last = errors;
                    if attempt < Self::ATTEMPTS {
                        std::thread::sleep(Self::RETRY);
                    }
                }
            }
        }
        Err(format!(
            "cannot rebuild after the lost GPU device: {}",
            last.join("; ")
        ))
    }
}

fn main() -> ExitCode {
    noctiluca_engine::runtime_dir::ensure_runtime_dir();
    let cli = Cli::parse();
    noctiluca_engine::logging::init(cli.verbose as i8 - cli.quiet as i8);
    match cli.command {
        Command::Run(args) => run(args),
        Command::Check { scenes } => check(&scenes),
        Command::Effects { keys: true } => {
            print!("{}", noctiluca::key_tables());
            ExitCode::SUCCESS
        }
        Command::Effects { keys: false } => {
            for spec in registry().specs() {
                let req = if spec.requires.is_empty() {
                    String::new()
                } else {
                    format!(" (needs {})", spec.requires.join(", "))
                };
                println!("{:<10} {}{req}", spec.name, spec.summary);
            }
            ExitCode::SUCCESS
        }
        Command::Bench(args) => noctiluca_bench::run(args),
        Command::Calibrate {
            scene,
            seconds,
            out,
        } => calibrate(&scene, seconds, &out),
    }
}

fn calibrate(scene: &std::path::Path, seconds: f64, out: &std::path::Path) -> ExitCode {
    use noctiluca_stereo::Stereo;
    let plan = match ScenePlan::load(scene, &registry()) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("{e}");
            return ExitCode::from(2);
        }
    };
    if !plan.effects().any(|e| e == "stereo") {
        eprintln!(
            "error: {}: the scene has no stereo effect to calibrate",
            scene.display()
        );
        return ExitCode::from(2);
    }
    let tank = plan.common.tank;
    // The scene's own stereo set-up (service, calibration, limits), without running frames.
    let options = noctiluca_engine::app::EngineOptions {
        headless: true,
        ..Default::default()
    };
    let mut app = match plan.build_app(options) {
        Ok(a) => a,
        Err(errors) => {
            for e in errors {
                eprintln!("error: {e}");
            }
            return ExitCode::from(1);
        }
    };
    let Some(mut stereo) = app.world_mut().remove_resource::<Stereo>() else {
        eprintln!("error: the stereo effect did not start");
        return ExitCode::from(1);
    };
    let t0 = std::time::Instant::now();
    while t0.elapsed().as_secs_f64() < seconds {
        stereo.receive();
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    let pts = stereo.points().to_vec();
    let centroids: Vec<_> = stereo.grid().regions().iter().map(|r| r.centroid).collect();
    let (w, h) = (1280, 480);
    let img = noctiluca_stereo::check::calibration_image(&tank, &pts, &centroids, w, h);
    if let Err(e) = noctiluca_engine::frame::write_png(out, w, h, &img) {
        eprintln!("error: cannot write {}: {e}", out.display());
        return ExitCode::from(1);
    }
    let c = stereo.counts;
    println!(
        "calibration: {} points in the tank from {} sensor(s) ({} frames; dropped: {} outside the tank, {} not finite or out of range); image: {}",
        pts.len(),
        stereo.sensors().len(),
        c.frames,
        c.outside_tank,
        c.non_finite + c.out_of_range,
        out.display()
    );
    if c.frames == 0 {
        eprintln!(
            "warning: no frame arrived on {:?} (is the capture process running?)",
            stereo.config().service
        );
    }
    ExitCode::SUCCESS
}

fn check(scenes: &[PathBuf]) -> ExitCode {
    let reg = registry();
    let mut bad = 0;
    for path in scenes {
        match ScenePlan::load(path, &reg) {
            Ok(plan) => {
                // What the file alone cannot tell: a pattern file that fails to run.
                let problems = plan.preflight();
                if problems.is_empty() {
                    // Warnings were logged when the scene was read; count them here.
                    let warned = match plan.warnings.len() {
                        0 => String::new(),
                        n => format!(", {n} warning(s) above"),
                    };
                    println!(
                        "{}: ok (effects: {}){warned}",
                        path.display(),
                        plan.effects().collect::<Vec<_>>().join(", ")
                    );
                } else {
                    bad += 1;
                    for (_, m) in &problems {
                        eprintln!("error: {}: {m}", path.display());
                    }
                }
            }
            Err(errors) => {
                bad += 1;
                eprintln!("{errors}");
            }
        }
    }
    if bad == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(2)
    }
}

fn has_display() -> bool {
    ["DISPLAY", "WAYLAND_DISPLAY"]
        .iter()
        .any(|v| std::env::var_os(v).is_some_and(|s| !s.is_empty()))
}

fn run(args: RunArgs) -> ExitCode {
    let reg = registry();
    // The scene as read at start: a rebuild after a lost GPU device builds this same scene.
    let plan = match ScenePlan::read(&args.scene).and_then(|s| {
        let plan = ScenePlan::parse(s.clone(), &reg)?;
        Ok((s, plan))
    }) {
        Ok(p) => p,
        Err(errors) => {
            eprintln!("{errors}");
            return ExitCode::from(2);
        }
    };
    let (source, plan) = plan;
    // An engine or capture killed with -9 leaves its shared memory behind until some
    // iceoryx2 node removes it: this one does, whether or not the scene uses a camera.
    match noctiluca_stereo::contract::remove_stale_nodes("") {
        Ok(0) => {}
        Ok(n) => tracing::info!("removed the shared memory of {n} dead iceoryx2 node(s)"),
        Err(e) => tracing::debug!("no iceoryx2 clean-up: {e}"),
    }
    let headless = args.headless || !has_display();
    if !args.headless && headless {
        tracing::info!("no display found (DISPLAY and WAYLAND_DISPLAY unset): running headless");
    }
    // Headless without --out or --video: PNG frames under out/<scene>, so they go somewhere.
    let frames_dir = args.out.clone().or_else(|| {
        (headless && args.video.is_none()).then(|| Path::new("out").join(scene_stem(&args.scene)))
    });
    let options = EngineOptions {
        clock_mode: if headless && !args.realtime {
            ClockMode::Lockstep
        } else {
            ClockMode::Realtime
        },
        frames_dir: frames_dir.clone(),
        video: args.video.clone(),
        gpu_timing: args.stats.is_some(),
        headless,
        health_file: args.health.clone(),
        resume: None,
        lose_device_at: args.lose_device_at,
    };
    let limits = RunLimits {
        frames: args.frames,
        seconds: args.seconds,
    };
    let export = match &args.export {
        Some(dir) => match noctiluca_export::ExportPlugin::new(dir, args.export_every) {
            Ok(p) => Some(p),
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(1);
            }
        },
        None => None,
    };
    let build_with = |plan: ScenePlan, options: EngineOptions| {
        let export = export.clone();
        plan.build_app_with(options, move |app| {
            if let Some(p) = export {
                app.add_plugins(p);
            }
        })
    };
    // After a lost device: the same scene on a new device, going on from `resume`.
    let mut rebuild = |resume: Resume| {
        let plan = ScenePlan::parse(source.clone(), &reg).map_err(|e| vec![e.to_string()])?;
        let options = EngineOptions {
            resume: Some(resume),
            // A fault injected once, not again on the new device.
            lose_device_at: None,
            ..options.clone()
        };
        build_with(plan, options)
    };
    let mut app = match build_with(plan, options.clone()) {
        Ok(app) => app,
        Err(errors) => {
            for e in errors {
                eprintln!("error: {e}");
            }
            return ExitCode::from(1);
        }
    };
    if limits.frames.is_none() && limits.seconds.is_none() {
        tracing::info!("running until Ctrl-C (bound the run with --frames or --seconds)");
    }

    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        if let Err(e) = ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst)) {
            tracing::warn!("cannot install the Ctrl-C/SIGTERM handler: {e}");
        }
    }
    let outcome = if headless {
        let mut recovery = Recovery::default();
        loop {
            let outcome = run_headless(&mut app, limits, &stop);
            let Some(why) = outcome.device_lost else {
                break outcome;
            };
            let resume = Resume::after(&app, &why);
            // The old app goes first: its sockets, shared memory and device are freed.
            drop(app);
            app = match recovery.rebuild(resume, &mut rebuild) {
                Ok(app) => app,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(1);
                }
            };
        }
    } else {
        let mut recovery = Recovery::default();
        let mut recover = |resume: Resume| recovery.rebuild(resume, &mut rebuild);
        match noctiluca_render::window::run_windowed(app, limits, stop.clone(), &mut recover) {
            Ok((a, o)) => {
                app = a;
                o
            }
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(1);
            }
        }
    };
    if outcome.interrupted {
        tracing::info!("interrupted: stopping after frame {}", outcome.frames);
    }
    noctiluca_engine::supervise::stopping();

    let mut code = ExitCode::SUCCESS;
    match app
        .world_mut()
        .resource_mut::<FrameCapture>()
        .finish_video()
    {
        Some(Ok(path)) => println!("video: {}", path.display()),
        Some(Err(e)) => {
            eprintln!("error: {e}");
            code = ExitCode::from(1);
        }
        None => {}
    }
    let world = app.world();
    let diag = world.resource::<Diagnostics>();
    println!("{}", diag.summary_table());
    let capture = world.resource::<FrameCapture>();
    match (&capture.dir, &capture.last_path) {
        (Some(dir), Some(last)) => println!(
            "frames: {} PNG files in {} (last: {})",
            capture.written,
            dir.display(),
            last.display()
        ),
        (Some(dir), None) => println!(
            "frames: none written to {} (the scene has no \"render\" effect)",
            dir.display()
        ),
        _ => {}
    }
    if let Some(log) = world.get_resource::<noctiluca_export::ExportLog>() {
        match &log.last_path {
            Some(last) => println!(
                "particles: {} PLY files in {} (last: {})",
                log.written,
                log.dir.display(),
                last.display()
            ),
            None => println!(
                "particles: none written to {} (the scene has no water)",
                log.dir.display()
            ),
        }
        if log.errors > 0 {
            eprintln!("error: {} particle frames could not be written", log.errors);
            code = ExitCode::from(1);
        }
    }
    if let Some(path) = &args.stats {
        let mut json = diag.to_json();
        json["scene"] = serde_json::json!(args.scene.display().to_string());
        json["interrupted"] = serde_json::json!(outcome.interrupted);
        json["frames_written"] = serde_json::json!(capture.written);
        match std::fs::write(
            path,
            serde_json::to_string_pretty(&json).unwrap_or_default(),
        ) {
            Ok(()) => println!("stats: {}", path.display()),
            Err(e) => {
                eprintln!("error: cannot write stats to {}: {e}", path.display());
                code = ExitCode::from(1);
            }
        }
    }
    if capture.errors > 0 {
        eprintln!("error: {} frames could not be written", capture.errors);
        code = ExitCode::from(1);
    }
    code
}

fn scene_stem(path: &Path) -> String {
    path.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "scene".into())
}
