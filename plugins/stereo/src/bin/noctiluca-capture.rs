//! `noctiluca-capture`: the capture process. It owns the camera (or a replay, or a
//! synthetic hand) and publishes point clouds to the engine over iceoryx2; if it crashes,
//! the installation keeps running and picks it up again when it is restarted.
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use clap::{Args, Parser, Subcommand};
use glam::Vec3;
use noctiluca_stereo::capture::{CapturePublisher, Script, Synthetic, ply};
use noctiluca_stereo::contract::{self, FrameHeader, Point};

#[derive(Parser)]
#[command(
    name = "noctiluca-capture",
    about = "Publishes point clouds to the Noctiluca engine"
)]
struct Cli {
    #[command(subcommand)]
    source: Source,
}

#[derive(Args, Clone)]
struct Common {
    /// iceoryx2 service name (the scene's `stereo.service`).
    #[arg(long, default_value = contract::DEFAULT_SERVICE)]
    service: String,
    /// iceoryx2 domain (the scene's `stereo.domain`; default: the machine's default).
    #[arg(long, default_value = "")]
    domain: String,
    /// Sensor id in the frame header (two cameras: two ids).
    #[arg(long, default_value_t = 0)]
    sensor_id: u32,
    /// Stop after this many seconds (default: until Ctrl-C or SIGTERM).
    #[arg(long)]
    seconds: Option<f64>,
}

#[derive(Subcommand)]
enum Source {
    /// Hands and sticks moving on scripted paths.
    Synthetic {
        #[command(flatten)]
        common: Common,
        /// stir, swipe, plunge, two-hands or stick.
        #[arg(long, default_value = "stir")]
        script: String,
        /// Points per hand per frame.
        #[arg(long, default_value_t = 5000)]
        points: usize,
        /// Measurement noise, standard deviation (m).
        #[arg(long, default_value_t = 0.002)]
        noise: f32,
        /// Fraction of points lost per frame.
        #[arg(long, default_value_t = 0.05)]
        dropout: f32,
        #[arg(long, default_value_t = 30.0)]
        fps: f32,
        /// Centre of the motion, tank coordinates with the default calibration (m).
        #[arg(long, value_delimiter = ',', default_values_t = [0.6, 0.15, 0.2])]
        center: Vec<f32>,
        /// Radius of the motion (m).
        #[arg(long, default_value_t = 0.15)]
        radius: f32,
        /// Period of the motion (s).
        #[arg(long, default_value_t = 2.0)]
        period: f32,
        #[arg(long, default_value_t = 1)]
        seed: u64,
    },
    /// A directory of PLY frames (as `record` writes them), at their recorded timing, looping.
    Replay {
        #[command(flatten)]
        common: Common,
        dir: PathBuf,
        /// Frame rate when the files carry no capture times.
        #[arg(long, default_value_t = 30.0)]
        fps: f32,
        /// Play once instead of looping.
        #[arg(long)]
        once: bool,
    },
    /// A depth camera through Video4Linux2 streaming 16-bit depth (Z16), e.g. an Intel
    /// RealSense D4xx's depth node. Needs a build with `--features v4l2`.
    Depth {
        #[command(flatten)]
        common: Common,
        /// The camera's depth node.
        #[arg(long, default_value = "/dev/video0")]
        device: PathBuf,
        /// Requested size WIDTHxHEIGHT (default: the device's).
        #[arg(long)]
        size: Option<String>,
        /// Pinhole intrinsics fx,fy,cx,cy in pixels (from the camera's calibration).
        #[arg(long, value_delimiter = ',', default_values_t = [385.0, 385.0, 320.0, 240.0])]
        intrinsics: Vec<f32>,
        /// Metres per depth count (RealSense: 0.001).
        #[arg(long, default_value_t = 0.001)]
        depth_scale: f32,
        /// Use every STEP-th pixel in both directions.
        #[arg(long, default_value_t = 2)]
        step: usize,
        /// Depths beyond this are dropped (m).
        #[arg(long, default_value_t = 3.0)]
        max_depth: f32,
        #[arg(long, default_value_t = 30.0)]
        fps: f32,
    },
    /// Saves what is published on the service as PLY frames in a directory.
    Record {
        #[command(flatten)]
        common: Common,
        dir: PathBuf,
    },
}

fn main() -> ExitCode {
    noctiluca_engine::runtime_dir::ensure_runtime_dir();
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env().unwrap_or_else(|_| "info".into()),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let stop = Arc::new(AtomicBool::new(false));
    let s = stop.clone();
    if let Err(e) = ctrlc::set_handler(move || s.store(true, Ordering::SeqCst)) {
        eprintln!("error: cannot install the signal handler: {e}");
        return ExitCode::from(1);
    }
    let result = match cli.source {
        Source::Synthetic {
            common,
            script,
            points,
            noise,
            dropout,
            fps,
            center,
            radius,
            period,
            seed,
        } => synthetic(
            &common, &script, points, noise, dropout, fps, &center, radius, period, seed, &stop,
        ),
        Source::Replay {
            common,
            dir,
            fps,
            once,
        } => replay(&common, &dir, fps, once, &stop),
        Source::Record { common, dir } => record(&common, &dir, &stop),
        Source::Depth {
            common,
            device,
            size,
            intrinsics,
            depth_scale,
            step,
            max_depth,
            fps,
        } => depth(
            &common,
            &device,
            size.as_deref(),
            &intrinsics,
            depth_scale,
            step,
            max_depth,
            fps,
            &stop,
        ),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            ExitCode::from(2)
        }
    }
}

fn check(cond: bool, what: impl FnOnce() -> String) -> Result<(), String> {
    if cond { Ok(()) } else { Err(what()) }
}

/// Sleeps until `next`, returning false when asked to stop.
fn pace(next: Instant, stop: &AtomicBool) -> bool {
    let now = Instant::now();
    if next > now {
        std::thread::sleep(next - now);
    }
    !stop.load(Ordering::SeqCst)
}

#[allow(clippy::too_many_arguments)]
fn synthetic(
    c: &Common,
    script: &str,
    points: usize,
    noise: f32,
    dropout: f32,
    fps: f32,
    center: &[f32],
    radius: f32,
    period: f32,
    seed: u64,
    stop: &AtomicBool,
) -> Result<(), String> {
    let script = Script::parse(script)?;
    check(points > 0 && points <= contract::MAX_POINTS, || {
        format!("--points {points}: must be 1 to {}", contract::MAX_POINTS)
    })?;
    check(noise.is_finite() && noise >= 0.0, || {
        format!("--noise {noise}: must be ≥ 0")
    })?;
    check((0.0..1.0).contains(&dropout), || {
        format!("--dropout {dropout}: must be in [0, 1)")
    })?;
    check(fps > 0.0 && fps <= 1000.0, || {
        format!("--fps {fps}: must be in (0, 1000]")
    })?;
    check(
        center.len() == 3 && center.iter().all(|x| x.is_finite()),
        || format!("--center {center:?}: three numbers x,y,z"),
    )?;
    check(radius > 0.0 && period > 0.0, || {
        "--radius and --period must be > 0".to_string()
    })?;
    let mut src = Synthetic::new(script, points, seed);
    src.noise = noise;
    src.dropout = dropout;
    src.center = Vec3::from_slice(center);
    src.radius = radius;
    src.period = period;
    let mut publisher = CapturePublisher::new(&c.service, &c.domain, c.sensor_id, fps)?;
    tracing::info!(
        "capture: synthetic {script:?}, {points} points per hand at {fps} fps on {:?} (sensor {})",
        c.service,
        c.sensor_id
    );
    let mut buf = Vec::new();
    let start = Instant::now();
    let dt = Duration::from_secs_f64(1.0 / fps as f64);
    let mut next = start;
    loop {
        let t = start.elapsed().as_secs_f64();
        if c.seconds.is_some_and(|s| t >= s) {
            break;
        }
        src.frame(t as f32, &mut buf);
        publisher.publish(&buf, 0, false)?;
        next += dt;
        if !pace(next, stop) {
            break;
        }
    }
    tracing::info!("capture: {} frames sent", publisher.frames());
    Ok(())
}

fn replay(
    c: &Common,
    dir: &std::path::Path,
    fps: f32,
    once: bool,
    stop: &AtomicBool,
) -> Result<(), String> {
    check(fps > 0.0 && fps <= 1000.0, || {
        format!("--fps {fps}: must be in (0, 1000]")
    })?;
    let files = ply::frames(dir)?;
    // Read everything first: a bad file is reported before anything is sent.
    let frames: Vec<(Vec<Point>, Option<u64>)> = files
        .iter()
        .map(|f| ply::read(f))
        .collect::<Result<_, _>>()?;
    let mut publisher = CapturePublisher::new(&c.service, &c.domain, c.sensor_id, fps)?;
    tracing::info!(
        "capture: replaying {} frames from {}",
        frames.len(),
        dir.display()
    );
    let start = Instant::now();
    loop {
        let pass = Instant::now();
        let t0 = frames[0].1;
        for (k, (pts, ns)) in frames.iter().enumerate() {
            // At the recorded timing when the files carry it.
            let offset = match (t0, ns) {
                (Some(a), Some(b)) if *b >= a => Duration::from_nanos(b - a),
                _ => Duration::from_secs_f64(k as f64 / fps as f64),
            };
            if !pace(pass + offset, stop) {
                return Ok(());
            }
            if c.seconds
                .is_some_and(|s| start.elapsed().as_secs_f64() >= s)
            {
                return Ok(());
            }
            publisher.publish(pts, 0, true)?;
        }
        if once {
            return Ok(());
        }
        // The gap after the last frame: one frame time.
        if !pace(
            Instant::now() + Duration::from_secs_f64(1.0 / fps as f64),
            stop,
        ) {
            return Ok(());
        }
    }
}

fn record(c: &Common, dir: &std::path::Path, stop: &AtomicBool) -> Result<(), String> {
    std::fs::create_dir_all(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
    let node = contract::node(
        &format!("noctiluca-record-{}", std::process::id()),
        &c.domain,
    )?;
    let svc = contract::open_service(&node, &c.service)?;
    let sub = svc
        .subscriber_builder()
        .buffer_size(contract::SUBSCRIBER_BUFFER)
        .create()
        .map_err(|e| format!("cannot subscribe: {e:?}"))?;
    tracing::info!("capture: recording {:?} into {}", c.service, dir.display());
    let start = Instant::now();
    let mut n = 0u64;
    while !stop.load(Ordering::SeqCst)
        && !c
            .seconds
            .is_some_and(|s| start.elapsed().as_secs_f64() >= s)
    {
        match sub.receive() {
            Ok(Some(sample)) => {
                let h: FrameHeader = *sample.user_header();
                let path = dir.join(format!("frame_{n:06}.ply"));
                ply::write(&path, sample.payload(), h.capture_ns)?;
                n += 1;
            }
            Ok(None) => std::thread::sleep(Duration::from_millis(2)),
            Err(e) => return Err(format!("receive failed: {e:?}")),
        }
    }
    tracing::info!("capture: {n} frames recorded");
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn depth(
    c: &Common,
    device: &std::path::Path,
    size: Option<&str>,
    intrinsics: &[f32],
    depth_scale: f32,
    step: usize,
    max_depth: f32,
    fps: f32,
    stop: &AtomicBool,
) -> Result<(), String> {
    let size = match size {
        None => None,
        Some(s) => {
            let (w, h) = s
                .split_once('x')
                .and_then(|(w, h)| Some((w.parse::<u32>().ok()?, h.parse::<u32>().ok()?)))
                .ok_or_else(|| format!("--size {s:?}: expected WIDTHxHEIGHT, e.g. 640x480"))?;
            Some((w, h))
        }
    };
    check(
        intrinsics.len() == 4
            && intrinsics.iter().all(|x| x.is_finite())
            && intrinsics[0] > 0.0
            && intrinsics[1] > 0.0,
        || format!("--intrinsics {intrinsics:?}: expected fx,fy,cx,cy with fx, fy > 0"),
    )?;
    check(depth_scale > 0.0 && depth_scale.is_finite(), || {
        format!("--depth-scale {depth_scale}: must be > 0")
    })?;
    check(step >= 1, || "--step must be ≥ 1".to_string())?;
    check(max_depth > 0.0, || {
        format!("--max-depth {max_depth}: must be > 0")
    })?;
    let k = noctiluca_stereo::capture::Intrinsics {
        fx: intrinsics[0],
        fy: intrinsics[1],
        cx: intrinsics[2],
        cy: intrinsics[3],
        depth_scale,
    };
    run_depth(c, device, size, step, &k, max_depth, fps, stop)
}

#[cfg(feature = "v4l2")]
#[allow(clippy::too_many_arguments)]
fn run_depth(
    c: &Common,
    device: &std::path::Path,
    size: Option<(u32, u32)>,
    step: usize,
    k: &noctiluca_stereo::capture::Intrinsics,
    max_depth: f32,
    fps: f32,
    stop: &AtomicBool,
) -> Result<(), String> {
    if !device.exists() {
        return Err(format!(
            "no depth camera at {} (is it plugged in? `v4l2-ctl --list-devices` lists the nodes)",
            device.display()
        ));
    }
    let mut publisher = CapturePublisher::new(&c.service, &c.domain, c.sensor_id, fps)?;
    let start = Instant::now();
    noctiluca_stereo::capture::run_v4l2(device, size, step, k, max_depth, |pts| {
        publisher.publish(pts, 0, false)?;
        Ok(!stop.load(Ordering::SeqCst)
            && !c
                .seconds
                .is_some_and(|s| start.elapsed().as_secs_f64() >= s))
    })
}

#[cfg(not(feature = "v4l2"))]
#[allow(clippy::too_many_arguments)]
fn run_depth(
    _c: &Common,
    device: &std::path::Path,
    _size: Option<(u32, u32)>,
    _step: usize,
    _k: &noctiluca_stereo::capture::Intrinsics,
    _max_depth: f32,
    _fps: f32,
    _stop: &AtomicBool,
) -> Result<(), String> {
    Err(format!(
        "the depth camera source ({}) needs a build with the v4l2 feature: cargo build --release -p noctiluca-stereo --features v4l2 (needs libclang-dev)",
        device.display()
    ))
}
