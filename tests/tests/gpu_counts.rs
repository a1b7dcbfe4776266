//! On the GPU backend a frame never waits for the GPU: the default, stereo and props scenes,
//! switched to `backend = "gpu"` and run headless without writing frames, make zero
//! blocking waits per frame once started; a pattern with a frame hook makes at most one
//! (its batched readback). These are the device's counters (`GpuCounters`): on lavapipe
//! they are counts, not times.

use noctiluca_engine::gpu::{GpuContext, GpuCounts};
use noctiluca_engine::prelude::*;
use noctiluca_tests::*;
use std::path::PathBuf;

/// `scenes/<name>.toml` on the GPU backend, its relative paths made absolute, in `dir`; the
/// pattern replaced by `pattern` if given.
fn on_gpu(dir: &std::path::Path, name: &str, pattern: Option<&str>) -> PathBuf {
    let scenes = repo().join("scenes");
    let text = std::fs::read_to_string(scenes.join(format!("{name}.toml"))).unwrap();
    assert!(
        text.contains("backend = \"cpu\""),
        "{name} names its backend"
    );
    let mut text = text
        .replace("backend = \"cpu\"", "backend = \"gpu\"")
        .replace("mesh = \"", &format!("mesh = \"{}/", scenes.display()));
    let patterns = repo().join("python/patterns");
    let wanted = pattern.unwrap_or("beautiful.py");
    text = text.replace(
        "pattern = \"../python/patterns/beautiful.py\"",
        &format!("pattern = \"{}/{wanted}\"", patterns.display()),
    );
    scene_file(dir, &format!("{name}_gpu.toml"), &text)
}

/// Each frame's counts after `warm` frames of start-up.
fn per_frame(app: &mut App, warm: usize, frames: usize) -> Vec<GpuCounts> {
    for _ in 0..warm {
        app.update();
    }
    let ctx = app.world().resource::<GpuContext>().clone();
    (0..frames)
        .map(|_| {
            // The GPU idles between frames, as it does under a 60 Hz display; uncounted. A
            // frame then shows its own path: on a loaded machine lavapipe can still be busy
            // with the last frame, and then the props' forces wait for it (by design) and a
            // report finds its slots in flight.
            let _ = ctx
                .device
                .poll(noctiluca_engine::wgpu::PollType::wait_indefinitely());
            let before = ctx.counters.counts();
            app.update();
            ctx.counters.counts() - before
        })
        .collect()
}

#[test]
fn gpu_frames_never_wait_on_a_readback_and_a_frame_hook_waits_once() {
    let dir = tempfile::tempdir().unwrap();
    for name in ["default", "stereo", "props"] {
        let mut app = build(&on_gpu(dir.path(), name, None), EngineOptions::default());
        let frames = per_frame(&mut app, 2, 8);
        let waits: Vec<u64> = frames.iter().map(|f| f.blocking_waits).collect();
        eprintln!("{name}: blocking waits per frame {waits:?}, {frames:?}");
        assert!(waits.iter().all(|&w| w == 0), "{name}: {waits:?}");
        // The water did step on the GPU, and its figures came back without waiting.
        assert!(
            frames.iter().all(|f| f.dispatches > 0),
            "{name}: {frames:?}"
        );
        assert!(
            frames
                .iter()
                .all(|f| f.async_readback_bytes > 0 && f.readback_bytes == 0),
            "{name}: {frames:?}"
        );
    }
    // A frame hook reads the particles back in one submission and one wait.
    let mut app = build(
        &on_gpu(dir.path(), "default", Some("mystical.py")),
        EngineOptions::default(),
    );
    let frames = per_frame(&mut app, 2, 5);
    let waits: Vec<u64> = frames.iter().map(|f| f.blocking_waits).collect();
    eprintln!("default with a frame hook: {waits:?}");
    assert!(waits.iter().all(|&w| w <= 1), "{waits:?}");
    assert!(waits.contains(&1), "the hook ran: {waits:?}");
}
