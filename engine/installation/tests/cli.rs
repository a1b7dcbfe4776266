//! The installation binary end to end: exit codes, headless frames, stats, signals.

mod common;

use common::{Xvfb, noctiluca, show};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A small, fast scene: few particles, small frames.
const SMALL: &str = r#"
name = "small"
effects = ["water", "render"]
[tank]
min = [0, 0, 0]
max = [0.4, 0.4, 0.2]
[output]
width = 64
height = 48
[water]
spacing = 0.04
[[water.block]]
min = [0, 0, 0]
max = [0.2, 0.2, 0.2]
"#;

fn small_scene(dir: &Path) -> PathBuf {
    let p = dir.join("small.toml");
    std::fs::write(&p, SMALL).unwrap();
    p
}

#[test]
fn headless_run_writes_frames_and_stats() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(dir.path());
    let frames = dir.path().join("frames");
    let stats = dir.path().join("stats.json");
    let out = noctiluca()
        .args(["run", scene.to_str().unwrap(), "--frames", "5", "--out"])
        .arg(&frames)
        .arg("--stats")
        .arg(&stats)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", show(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("no display found"), "{}", show(&out));
    assert!(
        stdout.contains(&format!("5 PNG files in {}", frames.display())),
        "{}",
        show(&out)
    );
    for i in 0..5 {
        let f = frames.join(format!("frame_{i:06}.png"));
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&f).unwrap()));
        let info = dec.read_info().unwrap().info().clone();
        assert_eq!((info.width, info.height), (64, 48));
    }
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert_eq!(json["frames"], 5);
    assert_eq!(json["frames_written"], 5);
    assert_eq!(json["counts"]["particles"], 125);
    let sim = &json["phase_cpu_ms"]["simulate"];
    assert_eq!(sim["count"], 5);
    assert!(sim["mean"].as_f64().unwrap() > 0.0);
    assert!(json["frame_cpu_ms"]["mean"].as_f64().unwrap() >= sim["mean"].as_f64().unwrap());
    // Per-system timing comes from bevy's spans.
    let systems = json["system_cpu_ms"].as_object().unwrap();
    assert!(
        systems.keys().any(|k| k.contains("step_water")),
        "{systems:?}"
    );
    assert!(json["values"]["water.substeps"]["mean"].as_f64().unwrap() >= 1.0);
}

#[test]
fn headless_without_out_writes_to_the_scene_files_stem_as_help_says() {
    let dir = tempfile::tempdir().unwrap();
    // The scene's `name` is "small"; its file's stem is what names the folder.
    let scene = dir.path().join("tank_test.toml");
    std::fs::write(&scene, SMALL).unwrap();
    let out = noctiluca()
        .current_dir(dir.path())
        .args(["run", scene.to_str().unwrap(), "--frames", "2"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", show(&out));
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("2 PNG files in out/tank_test"),
        "{}",
        show(&out)
    );
    assert!(dir.path().join("out/tank_test/frame_000001.png").exists());
    let help = noctiluca().args(["run", "--help"]).output().unwrap();
    let help = String::from_utf8_lossy(&help.stdout);
    assert!(
        help.contains("out/<scene file stem>"),
        "--help must say where headless frames go: {help}"
    );
}

#[test]
fn a_run_without_a_runtime_dir_gets_a_private_one_and_prints_no_false_error() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(dir.path());
    let out = noctiluca()
        .env_remove("XDG_RUNTIME_DIR")
        .env("TMPDIR", dir.path())
        .args(["run", scene.to_str().unwrap(), "--frames", "1", "--out"])
        .arg(dir.path().join("frames"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", show(&out));
    assert!(
        !String::from_utf8_lossy(&out.stderr).contains("XDG_RUNTIME_DIR"),
        "{}",
        show(&out)
    );
    // The private directory: the process's own, mode 0700.
    use std::os::unix::fs::PermissionsExt;
    let private: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with("noctiluca-runtime-")
        })
        .collect();
    assert_eq!(private.len(), 1, "{}", show(&out));
    let mode = private[0].metadata().unwrap().permissions().mode();
    assert_eq!(mode & 0o777, 0o700);
}

#[test]
fn check_reports_every_error_and_exits_2() {
    let dir = tempfile::tempdir().unwrap();
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "effects = [\"water\", \"glitter\"]\n[water]\nspacing = -1\nsolver = \"sph\"\n",
    )
    .unwrap();
    let out = noctiluca().arg("check").arg(&bad).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    let b = bad.display();
    assert!(
        err.contains(&format!(
            "{b}:1:21: `effects[1]`: unknown effect \"glitter\""
        )),
        "{err}"
    );
    assert!(
        err.contains(&format!(
            "{b}:3:11: `water.spacing`: value -1 is out of range"
        )),
        "{err}"
    );
    assert!(
        err.contains(&format!("{b}:4:10: `water.solver`: unknown value \"sph\"")),
        "{err}"
    );
    assert!(err.contains("3 errors in scene"), "{err}");
}

#[test]
fn check_accepts_the_shipped_scenes() {
    let scenes: Vec<_> = std::fs::read_dir(repo().join("scenes"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    let out = noctiluca().arg("check").args(&scenes).output().unwrap();
    assert!(out.status.success(), "{}", show(&out));
}

#[test]
fn bad_input_exit_codes() {
    // Unknown subcommand / bad argument: clap's usage error.
    let out = noctiluca().arg("fly").output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", show(&out));
    let out = noctiluca()
        .args(["run", "x.toml", "--frames", "many"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", show(&out));
    // Missing scene file: a message naming it.
    let out = noctiluca()
        .args(["run", "/nonexistent.toml", "--frames", "1"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", show(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr)
            .contains("/nonexistent.toml: cannot read the scene file")
    );
    // Output directory that cannot be created: runtime failure with the path.
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(dir.path());
    let blocker = dir.path().join("file");
    std::fs::write(&blocker, "").unwrap();
    let out = noctiluca()
        .args(["run", scene.to_str().unwrap(), "--frames", "1", "--out"])
        .arg(blocker.join("sub"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", show(&out));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot create the frames directory"));
}

#[test]
fn sigterm_and_ctrl_c_end_a_run_cleanly_with_stats() {
    for signal in [libc::SIGTERM, libc::SIGINT] {
        let dir = tempfile::tempdir().unwrap();
        let scene = small_scene(dir.path());
        let stats = dir.path().join("stats.json");
        let frames = dir.path().join("frames");
        let child = noctiluca()
            .args(["run", scene.to_str().unwrap(), "--out"])
            .arg(&frames)
            .arg("--stats")
            .arg(&stats)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Wait until it is running frames, then signal it.
        let t0 = std::time::Instant::now();
        while !frames.join("frame_000002.png").exists() {
            assert!(t0.elapsed().as_secs() < 120, "no frames written");
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        unsafe { libc::kill(child.id() as i32, signal) };
        let out = child.wait_with_output().unwrap();
        assert!(out.status.success(), "signal {signal}: {}", show(&out));
        let json: serde_json::Value =
            serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
        assert_eq!(json["interrupted"], true);
        let n = json["frames"].as_u64().unwrap();
        assert!(n >= 3);
        // The last frame was completed and written.
        assert_eq!(json["frames_written"].as_u64().unwrap(), n);
        assert!(frames.join(format!("frame_{:06}.png", n - 1)).exists());
    }
}

#[test]
fn effects_lists_what_scenes_can_ask_for() {
    let out = noctiluca().arg("effects").output().unwrap();
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains("water") && s.contains("render") && s.contains("(needs water)"),
        "{s}"
    );
}

/// With a display (a private Xvfb server), `run` opens a window and presents frames.
/// Skipped, saying so, where Xvfb is not installed (`.ci/setup` installs it).
#[test]
fn run_opens_a_window_when_a_display_exists() {
    let Some(x) = Xvfb::start(0) else { return };
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(dir.path());
    let out = noctiluca()
        .env("DISPLAY", &x.display)
        .args(["run", scene.to_str().unwrap(), "--frames", "3"])
        .output()
        .unwrap();
    drop(x);
    assert!(out.status.success(), "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("window 64×48"), "{}", show(&out));
    assert!(!err.contains("running headless"), "{}", show(&out));
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("3 frames"),
        "{}",
        show(&out)
    );
}

/// `--video` encodes the frames with ffmpeg; without ffmpeg it is a clear error at start.
#[test]
fn video_output_with_ffmpeg() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(dir.path());
    let video = dir.path().join("run.mp4");
    let out = noctiluca()
        .args(["run", scene.to_str().unwrap(), "--frames", "6", "--video"])
        .arg(&video)
        .output()
        .unwrap();
    let has_ffmpeg = Command::new("ffmpeg")
        .arg("-version")
        .stdout(Stdio::null())
        .status()
        .is_ok();
    if !has_ffmpeg {
        assert_eq!(out.status.code(), Some(1), "{}", show(&out));
        assert!(
            String::from_utf8_lossy(&out.stderr).contains("needs ffmpeg on PATH"),
            "{}",
            show(&out)
        );
        return;
    }
    assert!(out.status.success(), "{}", show(&out));
    assert!(String::from_utf8_lossy(&out.stdout).contains(&format!("video: {}", video.display())));
    // ffprobe (shipped with ffmpeg) counts the frames of the file.
    let probe = Command::new("ffprobe")
        .args([
            "-v",
            "error",
            "-count_frames",
            "-select_streams",
            "v:0",
            "-show_entries",
            "stream=nb_read_frames,width,height",
            "-of",
            "csv=p=0",
        ])
        .arg(&video)
        .output()
        .unwrap();
    let info = String::from_utf8_lossy(&probe.stdout);
    assert_eq!(info.trim(), "64,48,6", "ffprobe: {info}");
    // --video alone writes no PNG frames.
    assert!(!dir.path().join("out").exists());
}

/// `calibrate` listens to the scene's stereo service and draws the points over the tank.
#[test]
fn calibrate_draws_the_cameras_points_over_the_tank() {
    use noctiluca_stereo::capture::{CapturePublisher, Script, Synthetic};
    let dir = tempfile::tempdir().unwrap();
    let service = format!("noctiluca/test/{}/calibrate", std::process::id());
    let scene = dir.path().join("cal.toml");
    std::fs::write(
        &scene,
        format!(
            "effects = [\"water\", \"stereo\"]\n[tank]\nmax = [1.2, 0.8, 0.4]\n[water]\nspacing = 0.05\n\
             [stereo]\nservice = {service:?}\ndomain = \"noctiluca-test-calibrate\"\n\
             [stereo.calibration]\ntranslation = [0.1, 0.0, 0.0]\n"
        ),
    )
    .unwrap();
    let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let (s, svc) = (stop.clone(), service.clone());
    let publisher = std::thread::spawn(move || {
        let mut p = CapturePublisher::new(&svc, "noctiluca-test-calibrate", 3, 30.0).unwrap();
        let mut src = Synthetic::new(Script::Stir, 2000, 1);
        let mut buf = Vec::new();
        let t0 = std::time::Instant::now();
        while !s.load(std::sync::atomic::Ordering::SeqCst) {
            src.frame(t0.elapsed().as_secs_f32(), &mut buf);
            p.publish(&buf, 0, false).unwrap();
            std::thread::sleep(std::time::Duration::from_millis(30));
        }
    });
    let png = dir.path().join("cal.png");
    let out = noctiluca()
        .args([
            "calibrate",
            scene.to_str().unwrap(),
            "--seconds",
            "1.5",
            "--out",
            png.to_str().unwrap(),
        ])
        .output()
        .unwrap();
    stop.store(true, std::sync::atomic::Ordering::SeqCst);
    publisher.join().unwrap();
    assert!(out.status.success(), "{}", show(&out));
    let text = String::from_utf8_lossy(&out.stdout);
    let n: usize = text
        .split("calibration: ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or(0);
    assert!(n > 1000, "{}", show(&out));
    assert!(text.contains("1 sensor(s)"), "{text}");
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&png).unwrap()));
    let mut reader = decoder.read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size().unwrap()];
    let info = reader.next_frame(&mut buf).unwrap();
    let cyan = buf[..info.buffer_size()]
        .chunks(4)
        .filter(|p| p[..3] == [40, 220, 255])
        .count();
    assert!(cyan > 100, "{cyan} point pixels");
}

/// `check` runs a scene's pattern file too: its Python errors come with file and line.
#[test]
fn check_reports_a_broken_pattern_file() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("p.py"),
        "import noctiluca as nl\npattern = nl.Pattern(decay=\n",
    )
    .unwrap();
    let scene = dir.path().join("s.toml");
    std::fs::write(
        &scene,
        "effects = [\"water\", \"glow\"]\n[water]\nspacing = 0.05\n[glow]\npattern = \"p.py\"\n",
    )
    .unwrap();
    let out = noctiluca()
        .args(["check", scene.to_str().unwrap()])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("`glow.pattern`") && err.contains("p.py:2: SyntaxError"),
        "{}",
        show(&out)
    );
    std::fs::write(
        dir.path().join("p.py"),
        "import noctiluca as nl\npattern = nl.Pattern(decay=0.2)\n",
    )
    .unwrap();
    let out = noctiluca()
        .args(["check", scene.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", show(&out));
}

#[test]
fn bench_accuracy_writes_a_report_from_real_runs() {
    let dir = tempfile::tempdir().unwrap();
    let out = noctiluca()
        .args([
            "bench",
            "accuracy",
            "--solver",
            "wcsph,dfsph",
            "--levels",
            "1",
            "--dt-factor",
            "1",
            "--out",
        ])
        .arg(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", show(&out));
    let md = std::fs::read_to_string(dir.path().join("accuracy.md")).unwrap();
    for case in [
        "hydrostatic",
        "dam_break",
        "viscous_decay",
        "drift",
        "16 ms frame",
    ] {
        assert!(md.contains(case), "{case} missing from\n{md}");
    }
    let svg = std::fs::read_to_string(dir.path().join("accuracy.svg")).unwrap();
    assert!(
        svg.starts_with("<svg") && svg.contains("<circle"),
        "{}",
        &svg[..200.min(svg.len())]
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("accuracy.json")).unwrap())
            .unwrap();
    let runs = json["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 4 * 2);
    for r in runs {
        // Every run measured something and cost time.
        assert!(r["wall_s_per_simulated_s"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["particle_steps_per_s"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["error"].as_f64().is_some_and(|e| e.is_finite()), "{r}");
    }
    // The dam-break front moves: the simulated surge reaches beyond 3 column widths.
    let front = runs.iter().find(|r| r["case"] == "dam_break").unwrap()["details"]["front"]
        .as_array()
        .unwrap();
    let last = front.last().unwrap()[1].as_f64().unwrap();
    assert!(last > 3.0, "front at z/a = {last}");
}

/// `noctiluca bench realtime --n 4 --sim-time 0.05 ARGS --json FILE`, which must succeed:
/// its output and its JSON.
fn bench_realtime(args: &[&str]) -> (std::process::Output, serde_json::Value) {
    let dir = tempfile::tempdir().unwrap();
    let json = dir.path().join("realtime.json");
    let out = noctiluca()
        .args(["bench", "realtime", "--n", "4", "--sim-time", "0.05"])
        .args(args)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", show(&out));
    let v = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    (out, v)
}

#[test]
fn bench_realtime_reports_wall_seconds_per_simulated_second() {
    let (out, v) = bench_realtime(&["--solver", "wcsph,dfsph,pbf", "--warm-start", "false,true"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("wall/sim"), "{stdout}");
    let rows = v["rows"].as_array().unwrap();
    // wcsph once, dfsph cold and warm, pbf once.
    assert_eq!(rows.len(), 4, "{v}");
    for r in rows {
        // Three frames of 1/60 s, each covered by the solver's own substeps.
        let sim = r["sim_s"].as_f64().unwrap();
        assert!((sim - 0.05).abs() < 1e-3, "{r}");
        assert!(r["wall_s_per_sim_s"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["substeps"].as_u64().unwrap() >= 3, "{r}");
        assert!(r["particle_steps_per_s"].as_f64().unwrap() > 0.0, "{r}");
        // The column starts at rest and falls: after 0.05 s at most a few times g t.
        let v = r["max_speed_m_per_s"].as_f64().unwrap();
        assert!(v > 0.0 && v < 5.0 * 9.81 * 0.05, "{r}");
        assert_eq!(r["finite"], true, "{r}");
        // The GPU's own time is for the GPU backend only.
        assert!(r["gpu_s_per_sim_s"].is_null(), "{r}");
    }
    let dfsph: Vec<_> = rows.iter().filter(|r| r["solver"] == "dfsph").collect();
    assert!(
        dfsph
            .iter()
            .all(|r| r["iterations_per_substep"].as_f64().unwrap() > 0.0),
        "{v}"
    );
    assert_eq!(dfsph[0]["warm_start"], false);
    assert_eq!(dfsph[1]["warm_start"], true);
    // PBF: its fixed iterations, in two substeps a frame.
    let pbf = rows.iter().find(|r| r["solver"] == "pbf").unwrap();
    assert_eq!(
        pbf["iterations_per_substep"].as_f64().unwrap(),
        4.0,
        "{pbf}"
    );
    assert_eq!(pbf["substeps"].as_u64().unwrap(), 6, "{pbf}");
}

#[test]
fn bench_realtime_rounds_run_the_cases_in_turn_and_report_each_at_its_median() {
    let (out, v) = bench_realtime(&["--solver", "dfsph,pbf", "--rounds", "3"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("range"), "{stdout}");
    // The cases in turn, round after round.
    let stderr = String::from_utf8_lossy(&out.stderr);
    let order: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("wall s per simulated s (round"))
        .map(|l| l.trim().split(':').next().unwrap())
        .collect();
    assert_eq!(order.len(), 6, "{stderr}");
    assert_eq!(order[0], order[2], "{stderr}");
    assert_ne!(order[0], order[1], "{stderr}");
    assert_eq!(v["rounds"], 3);
    let rows = v["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 2, "one row per case: {v}");
    for r in rows {
        let mut w: Vec<f64> = r["wall_s_rounds"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(w.len(), 3, "{r}");
        w.sort_by(f64::total_cmp);
        assert_eq!(r["wall_s"].as_f64().unwrap(), w[1], "the median: {r}");
    }
}

#[test]
fn bench_realtime_runs_only_the_peers_named() {
    // salva3d's harness is built on some machines only: either it runs, or it is skipped
    // with a warning; SPlisHSPlasH, not named, does neither.
    let (out, v) = bench_realtime(&["--solver", "pbf", "--peers", "salva3d"]);
    let text = show(&out);
    assert!(!text.contains("SPlisHSPlasH"), "{text}");
    let salva_rows = v["rows"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|r| r["simulator"].as_str().unwrap().starts_with("salva3d"))
        .count();
    let skipped = text.contains("warning: salva3d not run");
    assert!(
        (salva_rows == 1) != skipped,
        "{salva_rows} salva3d rows, skipped: {skipped}\n{text}"
    );
}

/// A frame hook that overruns is reported once, with the line it was interrupted at and
/// its traceback, and the run goes on with the declarative part.
#[test]
fn a_hook_overrun_is_logged_once_with_its_line_and_traceback() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("p.py"),
        "import noctiluca as nl\npattern = nl.Pattern('spin')\n@pattern.on_frame\ndef f(frame):\n    while True:\n        pass\n",
    )
    .unwrap();
    let scene = dir.path().join("s.toml");
    std::fs::write(
        &scene,
        "effects = [\"water\", \"glow\"]\n[water]\nspacing = 0.05\n[glow]\npattern = \"p.py\"\nhook_budget_ms = 50\n",
    )
    .unwrap();
    let out = noctiluca()
        .args(["run", scene.to_str().unwrap(), "--frames", "4"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        err.matches("overran its budget").count(),
        1,
        "{}",
        show(&out)
    );
    assert!(
        err.contains("p.py:5: the frame hook overran its budget of 50 ms")
            || err.contains("p.py:6: the frame hook overran its budget of 50 ms"),
        "{}",
        show(&out)
    );
    assert!(
        err.contains("Traceback") && err.contains("TimeoutError"),
        "{}",
        show(&out)
    );
    assert!(err.contains("without its hooks"), "{}", show(&out));
}

/// `run --export DIR --export-every N` writes every N-th frame's particles as PLY and says
/// where; a folder that cannot be created is an output failure before the run.
#[test]
fn run_exports_particles_every_nth_frame() {
    let dir = tempfile::tempdir().unwrap();
    let scene = small_scene(dir.path());
    let export = dir.path().join("particles");
    let out = noctiluca()
        .args(["run", scene.to_str().unwrap(), "--frames", "5", "--export"])
        .arg(&export)
        .args(["--export-every", "2", "--out"])
        .arg(dir.path().join("frames"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", show(&out));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        stdout.contains("particles: 3 PLY files in"),
        "{}",
        show(&out)
    );
    for f in [0, 2, 4] {
        let p = export.join(format!("particles_{f:06}.ply"));
        let head = std::fs::read(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        assert!(head.starts_with(b"ply\nformat binary_little_endian 1.0\n"));
    }
    assert!(!export.join("particles_000001.ply").exists());
    let blocked = dir.path().join("a-file");
    std::fs::write(&blocked, b"x").unwrap();
    let out = noctiluca()
        .args(["run", scene.to_str().unwrap(), "--frames", "1", "--export"])
        .arg(blocked.join("sub"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1), "{}", show(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("cannot create the export folder"),
        "{}",
        show(&out)
    );
}

/// A lighting desk's view: python-osc plays a running installation over `[control]`. A
/// pattern switch by name and a glow parameter take (the engine says so once applied), a
/// value out of range is refused with its reason, and the run goes on to a clean end.
#[test]
fn python_osc_plays_a_running_installation() {
    use std::io::BufRead;
    let dir = tempfile::tempdir().unwrap();
    for (name, decay) in [("calm", 0.2), ("storm", 1.5)] {
        std::fs::write(
            dir.path().join(format!("{name}.py")),
            format!("import noctiluca as nl\npattern = nl.Pattern('{name}', decay={decay})\n"),
        )
        .unwrap();
    }
    let scene = dir.path().join("s.toml");
    std::fs::write(
        &scene,
        "effects = [\"water\", \"glow\", \"control\"]\n[tank]\nmax = [0.4, 0.3, 0.1]\n\
         [water]\nspacing = 0.04\n[[water.block]]\nmax = [0.2, 0.2, 0.1]\n\
         [glow]\npattern = \"calm.py\"\n[control]\nlisten = \"127.0.0.1:0\"\n",
    )
    .unwrap();
    let stats = dir.path().join("stats.json");
    let mut child = noctiluca()
        .args(["run", scene.to_str().unwrap(), "--realtime", "--stats"])
        .arg(&stats)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let (tx, rx) = std::sync::mpsc::channel::<String>();
    let stderr = child.stderr.take().unwrap();
    std::thread::spawn(move || {
        for line in std::io::BufReader::new(stderr)
            .lines()
            .map_while(Result::ok)
        {
            let _ = tx.send(line);
        }
    });
    let mut seen = Vec::new();
    let wait_for = |what: &str, seen: &mut Vec<String>| -> String {
        let t0 = std::time::Instant::now();
        loop {
            if let Some(l) = seen.iter().find(|l| l.contains(what)) {
                return l.clone();
            }
            let left = std::time::Duration::from_secs(60).saturating_sub(t0.elapsed());
            match rx.recv_timeout(left) {
                Ok(l) => seen.push(l),
                Err(_) => {
                    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
                    panic!("no line with {what:?} in:\n{}", seen.join("\n"));
                }
            }
        }
    };
    let line = wait_for("control: listening on ", &mut seen);
    let addr = line
        .split("listening on ")
        .nth(1)
        .and_then(|r| r.split_whitespace().next())
        .unwrap()
        .to_string();
    let (host, port) = addr.rsplit_once(':').unwrap();
    let py = std::env::var("PYO3_PYTHON").unwrap_or_else(|_| "python3".into());
    let send = |script: &str| {
        let out = Command::new(&py)
            .args([
                "-c",
                &format!(
                    "from pythonosc.udp_client import SimpleUDPClient\nc = SimpleUDPClient({host:?}, {port})\n{script}"
                ),
            ])
            .output()
            .unwrap();
        assert!(out.status.success(), "python-osc: {}", show(&out));
    };
    send("c.send_message('/noctiluca/pattern', 'storm')");
    wait_for("pattern \"storm\" active", &mut seen);
    send(
        "c.send_message('/noctiluca/set/glow/decay', 0.75)\nc.send_message('/noctiluca/set/glow/decay', -1.0)",
    );
    wait_for("control: glow.decay = 0.75", &mut seen);
    let refused = wait_for("control: refused glow.decay = -1", &mut seen);
    assert!(refused.contains("must be ≥"), "{refused}");
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let status = child.wait().unwrap();
    assert!(status.success(), "{status:?}\n{}", seen.join("\n"));
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert!(
        json["values"]["control.applied"]["last"].as_f64() >= Some(2.0),
        "{}",
        json["values"]
    );
}

/// `run --health FILE` rewrites a JSON health report every second, and the sound sends the
/// same as `/noctiluca/health`: frames flow, the camera (no capture process) is missing.
#[test]
fn health_is_reported_every_second_to_a_file_and_over_osc() {
    let dir = tempfile::tempdir().unwrap();
    let rx = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    rx.set_read_timeout(Some(std::time::Duration::from_millis(100)))
        .unwrap();
    let scene = dir.path().join("h.toml");
    std::fs::write(
        &scene,
        format!(
            "effects = [\"water\", \"stereo\", \"sound\"]\n[tank]\nmax = [0.4, 0.4, 0.2]\n\
             [water]\nspacing = 0.04\n[stereo]\ndomain = \"noctiluca-test-health\"\n\
             service = \"noctiluca/test/{}/health\"\n\
             [sound]\ntargets = [\"{}\"]\n",
            std::process::id(),
            rx.local_addr().unwrap()
        ),
    )
    .unwrap();
    let health = dir.path().join("health.json");
    let out = noctiluca()
        .args([
            "run",
            scene.to_str().unwrap(),
            "--realtime",
            "--seconds",
            "2.5",
            "--health",
        ])
        .arg(&health)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", show(&out));
    let json: serde_json::Value = serde_json::from_slice(&std::fs::read(&health).unwrap()).unwrap();
    assert!(json["fps"].as_f64().unwrap() > 1.0, "{json}");
    assert!(json["uptime_s"].as_f64().unwrap() >= 1.0, "{json}");
    assert_eq!(json["camera"], false, "{json}");
    assert!(json["frame"].as_u64().unwrap() > 10, "{json}");
    let mut buf = [0u8; 65536];
    let mut seen = Vec::new();
    while let Ok(n) = rx.recv(&mut buf) {
        if let Ok((_, rosc::OscPacket::Bundle(b))) = rosc::decoder::decode_udp(&buf[..n]) {
            for c in b.content {
                if let rosc::OscPacket::Message(m) = c
                    && m.addr == "/noctiluca/health"
                {
                    seen.push(m.args);
                }
            }
        }
    }
    assert!(seen.len() >= 2, "{} health messages", seen.len());
    let last = seen.last().unwrap();
    assert!(
        matches!(last.as_slice(), [rosc::OscType::Float(fps), rosc::OscType::Float(_), rosc::OscType::Int(_), rosc::OscType::Int(0), rosc::OscType::Float(up), rosc::OscType::Int(0), rosc::OscType::Int(1)] if *fps > 1.0 && *up >= 1.0),
        "{last:?}"
    );
}

/// The files of iceoryx2's default domain in /dev/shm (`iox2_` and a hash), but for the
/// domain's node counter (`….global_mgmt`, 16 bytes), which the first node ever in the
/// domain creates and iceoryx2 keeps, by design: on a machine new to the domain it
/// appears with the engine and stays.
fn default_domain_files() -> std::collections::BTreeSet<String> {
    std::fs::read_dir("/dev/shm")
        .unwrap()
        .filter_map(Result::ok)
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| {
            n.strip_prefix("iox2_")
                .is_some_and(|r| r.len() > 40 && r.as_bytes()[40] == b'_')
                && !n.ends_with(".global_mgmt")
        })
        .collect()
}

/// An engine killed with -9 leaves its iceoryx2 node and service in /dev/shm; the next
/// start removes them, even of a scene without the stereo effect. (The only test of this
/// file in iceoryx2's default domain: the others have domains of their own.)
#[test]
fn a_start_removes_the_shared_memory_a_killed_engine_left() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("stereo.toml");
    let service = format!("noctiluca/test/{}/killed", std::process::id());
    std::fs::write(
        &scene,
        format!(
            "effects = [\"water\", \"stereo\"]\n[tank]\nmax = [0.4, 0.4, 0.2]\n\
             [water]\nspacing = 0.04\n[stereo]\nservice = {service:?}\n"
        ),
    )
    .unwrap();
    let before = default_domain_files();
    let mut engine = noctiluca()
        .args(["run", scene.to_str().unwrap(), "--out"])
        .arg(dir.path().join("frames"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let t0 = std::time::Instant::now();
    let left = loop {
        let new: Vec<String> = default_domain_files()
            .difference(&before)
            .cloned()
            .collect();
        if !new.is_empty() {
            break new;
        }
        if t0.elapsed().as_secs() >= 60 {
            engine.kill().ok();
            panic!("the engine made no iceoryx2 files");
        }
        std::thread::sleep(std::time::Duration::from_millis(100));
    };
    std::thread::sleep(std::time::Duration::from_millis(500));
    engine.kill().unwrap(); // SIGKILL
    engine.wait().unwrap();
    assert!(left.iter().all(|f| Path::new("/dev/shm").join(f).exists()));

    let water = small_scene(dir.path());
    let out = noctiluca()
        .args(["run", water.to_str().unwrap(), "--frames", "1", "--out"])
        .arg(dir.path().join("frames2"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("removed the shared memory of 1 dead iceoryx2 node(s)"),
        "{}",
        show(&out)
    );
    let still: Vec<_> = left
        .iter()
        .filter(|f| Path::new("/dev/shm").join(f).exists())
        .collect();
    assert!(still.is_empty(), "left behind: {still:?}");
}
