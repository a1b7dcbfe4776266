//! The capture process and the engine as separate processes over iceoryx2: the synthetic
//! stir moves the water and touches it (the signals the light answers); `kill -9`, a restart, a late start, two cameras, bad
//! frames and a Python publisher.
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use glam::Vec3;
use noctiluca_engine::bevy_ecs::message::Messages;
use noctiluca_engine::effect::EffectRegistry;
use noctiluca_engine::prelude::*;
use noctiluca_signals::{Touch, TouchSource, TrackedHands};
use noctiluca_sph::Water;
use noctiluca_stereo::Stereo;

fn registry() -> EffectRegistry {
    let mut r = EffectRegistry::new();
    r.register::<noctiluca_sph::SphPlugin>()
        .register::<noctiluca_stereo::StereoPlugin>();
    r
}

/// A service name of its own per test (tests run in parallel).
fn service(test: &str) -> String {
    format!("noctiluca/test/{}/{test}", std::process::id())
}

/// Water filling the bottom of a 1.2 × 0.4 × 0.4 tank and the stereo effect on `service`.
fn engine(dir: &Path, service: &str) -> App {
    engine_in(dir, service, "")
}

/// As [`engine`], in iceoryx2 `domain`.
fn engine_in(dir: &Path, service: &str, domain: &str) -> App {
    let domain = if domain.is_empty() {
        String::new()
    } else {
        format!("domain = {domain:?}\n")
    };
    engine_with(dir, service, &domain)
}

/// As [`engine`], with `extra` TOML at the end of the `[stereo]` table.
fn engine_with(dir: &Path, service: &str, extra: &str) -> App {
    let text = format!(
        "name = \"stereo\"\neffects = [\"water\", \"stereo\"]\n[tank]\nmax = [1.2, 0.4, 0.4]\n\
         [water]\nspacing = 0.03\n[[water.block]]\nmax = [1.2, 0.24, 0.4]\n\
         [stereo]\nservice = {service:?}\nfade = 0.4\n{extra}"
    );
    // A file of its own per engine (two engines of a test may share a folder).
    static SCENES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
    let n = SCENES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
    let path = dir.join(format!("stereo{n}.toml"));
    std::fs::write(&path, text).unwrap();
    let plan = ScenePlan::load(&path, &registry()).unwrap_or_else(|e| panic!("{e}"));
    plan.build_app(EngineOptions::default())
        .unwrap_or_else(|e| panic!("{e:?}"))
}

struct Capture(Child);

impl Capture {
    fn start(service: &str, args: &[&str]) -> Capture {
        let child = Command::new(env!("CARGO_BIN_EXE_noctiluca-capture"))
            .args(["synthetic", "--service", service, "--seconds", "120"])
            .args(args)
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn noctiluca-capture");
        Capture(child)
    }

    /// `kill -9`, and reap it (a zombie keeps its node alive, docs/pitfalls.md).
    fn kill9(mut self) {
        let _ = Command::new("kill")
            .args(["-9", &self.0.id().to_string()])
            .status();
        let _ = self.0.wait();
    }
}

impl Drop for Capture {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Runs frames until `cond` holds or `limit` passes; the longest frame (wall time).
fn run_until(
    app: &mut App,
    limit: Duration,
    mut cond: impl FnMut(&mut App) -> bool,
) -> (bool, Duration) {
    let t0 = Instant::now();
    let mut worst = Duration::ZERO;
    while t0.elapsed() < limit {
        let f = Instant::now();
        app.update();
        worst = worst.max(f.elapsed());
        if cond(app) {
            return (true, worst);
        }
    }
    (false, worst)
}

fn regions(app: &App) -> usize {
    app.world().resource::<Stereo>().grid().regions().len()
}

fn mean_speed(app: &App) -> f32 {
    let w = app.world().resource::<Water>();
    let v = w.cpu().unwrap().velocities();
    v.iter().map(|v| v.truncate().length()).sum::<f32>() / v.len() as f32
}

#[test]
fn the_synthetic_stir_moves_the_water_and_touches_it() {
    let dir = tempfile::tempdir().unwrap();
    let svc = service("stir");
    // The engine first: it creates the service and waits.
    let mut app = engine(dir.path(), &svc);
    for _ in 0..5 {
        app.update();
    }
    assert_eq!(regions(&app), 0);
    let _cap = Capture::start(
        &svc,
        &[
            "--script",
            "stir",
            "--points",
            "3000",
            "--center",
            "0.6,0.15,0.2",
        ],
    );
    let (seen, _) = run_until(&mut app, Duration::from_secs(30), |a| regions(a) > 0);
    assert!(seen, "no touch region from the capture process");
    // Let the hand stir for 90 frames (1.5 s of simulated time).
    for _ in 0..90 {
        app.update();
    }
    let s = app.world().resource::<Stereo>();
    assert_eq!(s.grid().regions().len(), 1, "one hand");
    let r = s.grid().regions()[0];
    assert!(
        (r.centroid - Vec3::new(0.6, 0.15, 0.2)).length() < 0.2,
        "{r:?}"
    );
    // The circling hand moves at ω r ≈ 0.3–0.5 m/s.
    let v = r.velocity.length();
    assert!(v > 0.1 && v < 1.5, "hand speed {v}");
    assert!(
        s.counts.frames > 10 && s.counts.frames_dropped == 0,
        "{:?}",
        s.counts
    );
    // The operator's HUD line.
    let status = &app.world().resource::<Diagnostics>().status["camera"];
    assert!(status.starts_with("1 sensor(s), 1 hand(s)"), "{status}");
    // Against the same water run for as many frames without a hand (the clock is
    // lockstep: one fixed step per frame).
    let frames = app.world().resource::<SimClock>().frame;
    let mut control = engine(dir.path(), &service("stir-control"));
    for _ in 0..=frames {
        control.update();
    }
    let (stirred, still) = (mean_speed(&app), mean_speed(&control));
    assert!(
        stirred > still + 0.01,
        "the hand did not move the water: {still} vs {stirred}"
    );
    // The signals other plugins answer: the hand as a tracked hand, and camera touches
    // where it is (the last frame's messages).
    let hands = app.world().resource::<TrackedHands>();
    assert_eq!(hands.present().len(), 1, "{hands:?}");
    assert!((hands.hands[0].centroid - r.centroid).length() < 1e-6);
    let messages = app.world().resource::<Messages<Touch>>();
    let mut cursor = messages.get_cursor();
    let touches: Vec<&Touch> = cursor.read(messages).collect();
    assert!(!touches.is_empty(), "no touches from the hand");
    for t in touches {
        assert_eq!(t.source, TouchSource::Camera);
        assert!(
            (t.center - r.centroid).length() < 0.3,
            "{t:?} far from {r:?}"
        );
        assert!(t.strength > 0.0);
    }
}

#[test]
fn kill_9_fades_the_hand_and_a_restarted_capture_is_picked_up() {
    let dir = tempfile::tempdir().unwrap();
    let svc = service("kill");
    let mut app = engine(dir.path(), &svc);
    let cap = Capture::start(&svc, &["--script", "swipe", "--points", "2000"]);
    let (seen, normal) = run_until(&mut app, Duration::from_secs(30), |a| regions(a) > 0);
    assert!(seen);
    assert!(app.world().resource::<Water>().cpu().is_some());
    cap.kill9();
    // The hand's influence fades within the 0.4 s fade time; frames keep coming.
    let (gone, worst) = run_until(&mut app, Duration::from_secs(10), |a| {
        a.world().resource::<Stereo>().presence() == 0.0
    });
    assert!(gone, "the hand did not fade");
    app.update();
    // No frame waits for the dead process (a blocking wait would take seconds).
    assert!(
        worst < normal * 4 + Duration::from_secs(1),
        "a frame took {worst:?} (normal {normal:?})"
    );
    assert_eq!(regions(&app), 0);
    let frames = app.world().resource::<Stereo>().counts.frames;
    // Restarted: picked up without restarting the engine.
    let _cap = Capture::start(&svc, &["--script", "swipe", "--points", "2000"]);
    let (back, _) = run_until(&mut app, Duration::from_secs(30), |a| {
        regions(a) > 0 && a.world().resource::<Stereo>().counts.frames > frames
    });
    assert!(back, "the restarted capture was not picked up");
}

#[test]
fn two_cameras_are_merged_into_two_hands() {
    let dir = tempfile::tempdir().unwrap();
    let svc = service("two");
    let mut app = engine(dir.path(), &svc);
    let _a = Capture::start(
        &svc,
        &[
            "--sensor-id",
            "1",
            "--script",
            "stir",
            "--center",
            "0.3,0.15,0.2",
            "--radius",
            "0.05",
        ],
    );
    let _b = Capture::start(
        &svc,
        &[
            "--sensor-id",
            "2",
            "--script",
            "stir",
            "--center",
            "0.9,0.15,0.2",
            "--radius",
            "0.05",
        ],
    );
    let (both, _) = run_until(&mut app, Duration::from_secs(30), |a| {
        a.world().resource::<Stereo>().sensors().len() == 2 && regions(a) == 2
    });
    assert!(
        both,
        "sensors {:?}, regions {}",
        app.world().resource::<Stereo>().sensors(),
        regions(&app)
    );
}

#[test]
fn the_python_publisher_example_reaches_the_engine() {
    let dir = tempfile::tempdir().unwrap();
    let svc = service("python");
    let mut app = engine(dir.path(), &svc);
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../python/examples/publish_points.py");
    let mut child = Command::new(python())
        .arg(&script)
        .args([
            "--service",
            &svc,
            "--frames",
            "600",
            "--points",
            "3000",
            "--bad-every",
            "10",
        ])
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3");
    let (seen, _) = run_until(&mut app, Duration::from_secs(40), |a| {
        let c = a.world().resource::<Stereo>().counts;
        regions(a) > 0 && c.frames > 20 && c.non_finite > 0
    });
    let _ = child.kill();
    let out = child.wait_with_output().unwrap();
    let c = app.world().resource::<Stereo>().counts;
    assert!(
        seen,
        "{c:?}; python said: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    // Its deliberately bad points (NaN every 10th frame) were dropped and counted.
    assert!(c.non_finite > 0 && c.frames_dropped == 0, "{c:?}");
}

/// Two installations on one machine, on the same service name in two iceoryx2 domains:
/// each hears only its own capture process (the Rust capture in one, the Python publisher
/// in the other).
#[test]
fn two_domains_on_one_machine_share_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let svc = service("domains");
    // Fixed names: each domain keeps a 16-byte management file in /dev/shm, so names
    // made per run would pile up (the service name is this run's own all the same).
    let (da, db) = (
        "noctiluca-test-a".to_string(),
        "noctiluca-test-b".to_string(),
    );
    let mut a = engine_in(dir.path(), &svc, &da);
    let mut b = engine_in(dir.path(), &svc, &db);
    let frames = |app: &App| app.world().resource::<Stereo>().counts.frames;
    let _cap = Capture::start(&svc, &["--domain", &da]);
    let (seen, _) = run_until(&mut a, Duration::from_secs(40), |a| frames(a) > 10);
    assert!(seen, "the engine in domain a hears its capture");
    b.update();
    assert_eq!(
        frames(&b),
        0,
        "the engine in domain b hears nothing of domain a"
    );
    let script =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../python/examples/publish_points.py");
    let mut child = Command::new(python())
        .arg(&script)
        .args(["--service", &svc, "--domain", &db, "--frames", "600"])
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3");
    let (seen, _) = run_until(&mut b, Duration::from_secs(40), |b| frames(b) > 5);
    let _ = child.kill();
    let out = child.wait_with_output().unwrap();
    assert!(
        seen,
        "the engine in domain b hears the Python publisher there: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let scene = "effects = [\"water\", \"stereo\"]\n[stereo]\ndomain = \"a b\"\n";
    let e = match ScenePlan::parse(
        noctiluca_engine::scene::SourceFile::new("d.toml", scene),
        &registry(),
    ) {
        Ok(_) => panic!("a domain with a space was accepted"),
        Err(e) => e.to_string(),
    };
    assert!(
        e.contains("`stereo.domain`") && e.contains("letters, digits"),
        "{e}"
    );
}

fn capture_cmd(args: &[&str]) -> (i32, String) {
    let out = Command::new(env!("CARGO_BIN_EXE_noctiluca-capture"))
        .args(args)
        .output()
        .expect("run noctiluca-capture");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

#[test]
fn bad_options_files_and_devices_get_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path().to_str().unwrap();
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (
            vec!["synthetic", "--script", "wave"],
            "unknown script \"wave\"",
        ),
        (vec!["synthetic", "--dropout", "1.5"], "--dropout 1.5"),
        (vec!["synthetic", "--center", "1,2"], "--center"),
        (vec!["replay", d], "no .ply frames"),
        (
            vec![
                "depth",
                "--device",
                "/dev/nonexistent-camera",
                "--seconds",
                "1",
            ],
            "/dev/nonexistent-camera",
        ),
    ];
    for (args, want) in cases {
        let (code, err) = capture_cmd(&args);
        assert_eq!(code, 2, "{args:?}: {err}");
        assert!(err.contains(want), "{args:?}: {err}");
    }
    std::fs::write(
        dir.path().join("frame_000000.ply"),
        "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nend_header\n1\n",
    )
    .unwrap();
    let (code, err) = capture_cmd(&["replay", d]);
    assert_eq!(code, 2);
    assert!(
        err.contains("frame_000000.ply") && err.contains("x, y and z"),
        "{err}"
    );
}

#[test]
fn a_recording_replays_into_the_engine() {
    let dir = tempfile::tempdir().unwrap();
    let svc = service("record");
    let rec_dir = dir.path().join("rec");
    // The recorder runs until SIGTERM, the synthetic stir until it is dropped: no fixed
    // waits for either to start, which a loaded machine can outlast.
    let recorder = Command::new(env!("CARGO_BIN_EXE_noctiluca-capture"))
        .args(["record", "--service", &svc, rec_dir.to_str().unwrap()])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn the recorder");
    let stir = Capture::start(&svc, &["--points", "1000"]);
    let recorded = || std::fs::read_dir(&rec_dir).map_or(0, |d| d.count());
    let deadline = Instant::now() + Duration::from_secs(30);
    while recorded() <= 20 && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(50));
    }
    // SIGTERM: the recorder ends the frame it is writing, and exits cleanly.
    let _ = Command::new("kill")
        .args(["-TERM", &recorder.id().to_string()])
        .status();
    let out = recorder.wait_with_output().unwrap();
    drop(stir);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    let frames = recorded();
    assert!(frames > 20, "{frames} frames recorded: {err}");
    // Replayed on a fresh service into an engine, looping (as installed): the engine sees
    // only the newest frames, so how many of one pass it gets depends on its frame rate.
    let svc3 = service("replay");
    let mut app = engine(dir.path(), &svc3);
    let mut replay = Command::new(env!("CARGO_BIN_EXE_noctiluca-capture"))
        .args(["replay", "--service", &svc3, rec_dir.to_str().unwrap()])
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let (seen, _) = run_until(&mut app, Duration::from_secs(20), |a| {
        a.world().resource::<Stereo>().counts.frames >= 10 && regions(a) > 0
    });
    let _ = replay.kill();
    let _ = replay.wait();
    assert!(seen, "{:?}", app.world().resource::<Stereo>().counts);
}

/// The files of iceoryx2 `domain` in /dev/shm, with their sizes, but for the domain's
/// node counter (`….global_mgmt`, 16 bytes), which the first node ever in the domain
/// creates and iceoryx2 keeps, by design, for every later one: on a machine where the
/// domain is new it appears with the capture and stays.
fn shm_files(domain: &str) -> std::collections::BTreeMap<String, u64> {
    let prefix = format!("iox2_{domain}_");
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(Result::ok)
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let size = e.metadata().ok()?.len();
            let ours = name.starts_with(&prefix) && !name.ends_with(".global_mgmt");
            ours.then_some((name, size))
        })
        .collect()
}

/// A capture killed with -9 leaves its node and its service's segments (tens of MB) in
/// /dev/shm; `remove_stale_nodes`, which the installation runs at start, removes them.
#[test]
fn shared_memory_left_by_a_killed_capture_is_removed() {
    let domain = "noctiluca-test-stale";
    // Whatever an earlier, interrupted run of this test left.
    noctiluca_stereo::contract::remove_stale_nodes(domain).unwrap();
    let before = shm_files(domain);
    let capture = Capture::start(&service("stale"), &["--domain", domain]);
    let t0 = Instant::now();
    while shm_files(domain).values().sum::<u64>() < 1 << 20 {
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "no segment appeared"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    std::thread::sleep(Duration::from_millis(300));
    let running = shm_files(domain);
    capture.kill9();
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(shm_files(domain), running, "nothing goes by itself");
    let removed = noctiluca_stereo::contract::remove_stale_nodes(domain).unwrap();
    assert_eq!(removed, 1);
    assert_eq!(shm_files(domain), before);
}

/// The stereo camera program (`python/capture/noctiluca-stereo`: OpenCV's semi-global
/// matcher on a rendered camera pair, a ball circling 1 m in front of a textured wall)
/// reaches the engine. Once it has learned the wall as background it sends the ball alone,
/// and the engine finds one hand in the water, where the calibration (the camera 1.16 m
/// over the tank's floor, looking down) puts the ball.
#[test]
fn the_stereo_camera_program_reaches_the_engine() {
    let dir = tempfile::tempdir().unwrap();
    let svc = service("stereo-camera");
    let calibration =
        "[stereo.calibration]\nrotation_deg = [90.0, 0.0, 0.0]\ntranslation = [0.6, 1.16, 0.2]\n";
    let mut app = engine_with(dir.path(), &svc, calibration);
    let program =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../python/capture/noctiluca-stereo");
    let mut child = Command::new(python())
        .arg(&program)
        .args(["stereo", "--synthetic", "--size", "320x240", "--step", "2"])
        .args([
            "--learn-frames",
            "4",
            "--synthetic-frames",
            "8",
            "--fps",
            "20",
        ])
        .args(["--service", &svc, "--seconds", "90"])
        .stderr(Stdio::piped())
        .spawn()
        .expect("python3");
    let (seen, _) = run_until(&mut app, Duration::from_secs(60), |a| {
        regions(a) > 0 && a.world().resource::<Stereo>().counts.frames > 10
    });
    let _ = child.kill();
    let out = child.wait_with_output().unwrap();
    let said = String::from_utf8_lossy(&out.stderr);
    let s = app.world().resource::<Stereo>();
    assert!(seen, "{:?}; the capture said: {said}", s.counts);
    assert!(
        said.contains("learning the background over 4 frames"),
        "{said}"
    );
    let c = s.counts;
    assert_eq!(c.frames_dropped, 0, "{c:?}");
    // Foreground only: the wall 2 m away would land a metre under the tank's floor.
    assert!(c.outside_tank * 20 < c.points, "{c:?}");
    // One ball: the largest region holds nearly all the points (a stray cell of matcher
    // noise may make a second, small one).
    let all = s.grid().regions();
    let r = *all.iter().max_by_key(|r| r.points).expect("a region");
    let total: u32 = all.iter().map(|r| r.points).sum();
    assert!(r.points * 10 > total * 9, "{all:?}");
    // The ball's centre orbits (0.6 ± 0.15, 0.16 ± 0.15, 0.25 ± 0.05) in the tank; the
    // camera sees its upper half.
    assert!(
        (r.centroid - Vec3::new(0.6, 0.2, 0.25)).length() < 0.25,
        "{r:?}"
    );
}

/// The rotation the alignment writes (`noctiluca_capture.align.rotation_xyz`, about x, then
/// y, then z) is the one the engine reads (`Calibration::from_degrees`).
#[test]
fn the_python_alignment_and_the_engine_turn_points_alike() {
    use noctiluca_stereo::ingest::Calibration;
    let cases = [
        ([90.0, 0.0, 0.0], [0.6, 1.2, 0.2], 1.0),
        ([-119.0, -4.2, -179.0], [0.58, 1.29, 0.91], 1.0),
        ([12.0, 34.0, 56.0], [0.0, 0.0, 0.0], 0.001),
    ];
    let points = [[0.0, 0.0, 1.0], [0.3, -0.2, 0.8], [1.0, 2.0, 3.0]];
    let script = format!(
        "import sys; sys.path.insert(0, {:?})\n\
         from noctiluca_capture.align import TankCalibration\n\
         for r, t, s in {cases:?}:\n    \
         for p in TankCalibration(r, t, s).apply({points:?}):\n        print(*p)",
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../python/capture")
            .display()
    );
    let out = Command::new(python())
        .args(["-c", &script])
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "{script}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    let mut lines = text.lines();
    for (r, t, s) in cases {
        let cal = Calibration::from_degrees(Vec3::from(r), Vec3::from(t), s);
        for p in points {
            let py: Vec<f32> = lines
                .next()
                .expect("a line per point")
                .split(' ')
                .map(|x| x.parse().unwrap())
                .collect();
            let rust = cal.apply(Vec3::from(p));
            assert!(
                (rust - Vec3::new(py[0], py[1], py[2])).length() < 1e-5,
                "{r:?} {t:?} {s}: {p:?} → Rust {rust}, Python {py:?}"
            );
        }
    }
}

fn python() -> String {
    std::env::var("PYO3_PYTHON").unwrap_or_else(|_| "python3".into())
}
