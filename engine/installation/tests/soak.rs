//! The soak in two minutes (`bench/soak.sh` runs it for hours): the engine at full speed
//! with its capture killed and restarted, its pattern edited, broken and fixed, and an
//! unreachable OSC target, holds its memory, file descriptors and shared memory flat and
//! keeps running. The driver is `bench/soak.py`; it fails on a crash or a leak itself.

use std::path::Path;
use std::process::Command;

#[test]
fn two_minutes_of_soak_hold_memory_descriptors_and_shared_memory_flat() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let engine = Path::new(env!("CARGO_BIN_EXE_noctiluca"));
    let capture = engine.with_file_name("noctiluca-capture");
    assert!(
        capture.exists(),
        "{} is not built: run the workspace's tests (cargo test --workspace) or cargo build -p noctiluca-stereo",
        capture.display()
    );
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("soak.json");
    let out = Command::new("python3")
        .arg(repo.join("bench/soak.py"))
        .arg("--engine")
        .arg(engine)
        .arg("--capture")
        .arg(&capture)
        .args([
            "--minutes",
            "2",
            "--capture-every",
            "25",
            "--pattern-every",
            "10",
        ])
        .args([
            "--sample-every",
            "5",
            "--warmup",
            "0.4",
            "--max-rss-kb-per-min",
            "1024",
        ])
        .arg("--report")
        .arg(&report)
        .output()
        .unwrap();
    let text = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "{text}");
    let r: serde_json::Value = serde_json::from_slice(&std::fs::read(&report).unwrap()).unwrap();
    let s = &r["summary"];
    assert!(s["engine_died"].is_null(), "{text}");
    assert_eq!(s["exit_code"], 0, "a clean stop on SIGTERM: {text}");
    // Everything the soak does happened.
    assert!(
        s["events"]["capture_restarts"].as_u64().unwrap() >= 3,
        "{text}"
    );
    let breaks = s["events"]["pattern_breaks"].as_u64().unwrap();
    assert!(breaks >= 3, "{text}");
    // Each broken pattern was reported (and the last good one kept: the engine ran on).
    assert!(s["errors"].as_u64().unwrap() >= breaks, "{text}");
    // The restarted capture was picked up again: the camera is seen at the end.
    let samples = r["samples"].as_array().unwrap();
    assert!(samples.len() >= 20, "{text}");
    assert!(
        samples.iter().rev().take(3).any(|x| x["camera"] == true),
        "{text}"
    );
    // Frames flowed in every sample after the first.
    assert!(
        samples[1..]
            .iter()
            .all(|x| x["fps"].as_f64().unwrap() > 1.0),
        "{text}"
    );
    assert!(s["frame_ms_p50"].as_f64().unwrap() > 0.0, "{text}");
}
