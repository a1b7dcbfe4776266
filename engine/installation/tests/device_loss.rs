//! A lost GPU device (a driver reset, a GPU hang) does not end the installation: the run
//! builds the scene again on a new device and goes on, headless and in a window. The loss
//! is injected by destroying the device on lavapipe (`run --lose-device-at N`, hidden).

mod common;

use common::{Xvfb, noctiluca, show};
use std::path::{Path, PathBuf};

/// Water on the GPU backend, drawn: every GPU plugin of a scene without patterns.
fn gpu_scene(dir: &Path) -> PathBuf {
    let p = dir.join("gpu.toml");
    std::fs::write(
        &p,
        "name = \"gpu\"\neffects = [\"water\", \"glow\", \"render\"]\n\
         [tank]\nmin = [0, 0, 0]\nmax = [0.4, 0.4, 0.2]\n\
         [output]\nwidth = 64\nheight = 48\n\
         [water]\nbackend = \"gpu\"\nspacing = 0.04\n\
         [[water.block]]\nmin = [0, 0, 0]\nmax = [0.2, 0.2, 0.2]\n",
    )
    .unwrap();
    p
}

/// Positions of an exported PLY frame (the export's layout: 8 floats with light, then
/// 4 more, then a uint id per vertex).
fn positions(path: &Path) -> Vec<[f32; 3]> {
    let bytes = std::fs::read(path).unwrap();
    let end = b"end_header\n";
    let at = bytes.windows(end.len()).position(|w| w == end).unwrap() + end.len();
    let header = String::from_utf8_lossy(&bytes[..at]);
    let floats = header.matches("property float").count();
    let stride = 4 * (floats + 1);
    bytes[at..]
        .chunks_exact(stride)
        .map(|r| {
            let f = |i: usize| f32::from_le_bytes(r[4 * i..4 * i + 4].try_into().unwrap());
            [f(0), f(1), f(2)]
        })
        .collect()
}

#[test]
fn a_lost_device_restarts_the_scene_on_a_new_device_and_the_run_goes_on() {
    let dir = tempfile::tempdir().unwrap();
    let scene = gpu_scene(dir.path());
    let (frames, export) = (dir.path().join("frames"), dir.path().join("export"));
    let (stats, health) = (
        dir.path().join("stats.json"),
        dir.path().join("health.json"),
    );
    let out = noctiluca()
        .args(["run", scene.to_str().unwrap(), "--frames", "8"])
        .args(["--lose-device-at", "3", "--out"])
        .arg(&frames)
        .arg("--export")
        .arg(&export)
        .arg("--stats")
        .arg(&stats)
        .arg("--health")
        .arg(&health)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("GPU device lost (Destroyed)"),
        "{}",
        show(&out)
    );
    assert!(
        err.contains("the scene runs again on a new device (frame 4)"),
        "{}",
        show(&out)
    );
    assert!(!err.contains("panicked"), "{}", show(&out));

    // The run went on to its limit, counting frames across the restart.
    let stats: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert_eq!(stats["frames"], 8, "{stats}");
    assert_eq!(stats["device_losses"], 1, "{stats}");
    assert!(stats["errors"].as_u64().unwrap() >= 1, "{stats}");
    let health: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&health).unwrap()).unwrap();
    assert_eq!(health["device_losses"], 1, "{health}");
    assert!(
        health["last_error"]
            .as_str()
            .unwrap()
            .contains("GPU device lost at frame 3"),
        "{health}"
    );

    // Frames go on with their numbers; the one drawn on the lost device is not written.
    for i in (0..8).filter(|&i| i != 3) {
        assert!(
            frames.join(format!("frame_{i:06}.png")).exists(),
            "frame {i}"
        );
    }
    assert!(!frames.join("frame_000003.png").exists());

    // The new device starts the water again from the scene: its first frame is the run's
    // first frame, particle by particle; the old device's frames had moved on.
    let first = positions(&export.join("particles_000000.ply"));
    let restarted = positions(&export.join("particles_000004.ply"));
    let before = positions(&export.join("particles_000002.ply"));
    assert_eq!(first.len(), restarted.len());
    let gap = |a: &[[f32; 3]], b: &[[f32; 3]]| {
        a.iter()
            .zip(b)
            .flat_map(|(p, q)| (0..3).map(move |k| (p[k] - q[k]).abs()))
            .fold(0.0f32, f32::max)
    };
    assert!(
        gap(&first, &restarted) < 1e-5,
        "{}",
        gap(&first, &restarted)
    );
    assert!(gap(&first, &before) > 1e-4, "{}", gap(&first, &before));
}

/// In a window (a private Xvfb server) the same: a new device, a new surface on the same
/// window, and frames presented again. Skipped, saying so, without Xvfb.
#[test]
fn a_lost_device_in_a_window_draws_on_in_the_same_window() {
    let Some(x) = Xvfb::start(400) else { return };
    let dir = tempfile::tempdir().unwrap();
    let scene = gpu_scene(dir.path());
    let stats = dir.path().join("stats.json");
    let out = noctiluca()
        .env("DISPLAY", &x.display)
        .args(["run", scene.to_str().unwrap(), "--frames", "8"])
        .args(["--lose-device-at", "3", "--stats"])
        .arg(&stats)
        .output()
        .unwrap();
    drop(x);
    assert!(out.status.success(), "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("the scene runs again on a new device"),
        "{}",
        show(&out)
    );
    // One window, with a surface made twice: before and after the loss.
    assert_eq!(err.matches("window 64×48").count(), 2, "{}", show(&out));
    let stats: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    assert_eq!(stats["frames"], 8, "{stats}");
    assert_eq!(stats["device_losses"], 1, "{stats}");
}
