//! `bench/gpu.sh` runs end to end (here at its smoke sizes, on whatever adapter there is:
//! lavapipe in CI) and writes one JSON with every part the README's GPU table reads.

use std::process::Command;

#[test]
fn the_gpu_benchmark_script_runs_end_to_end_at_smoke_sizes() {
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("gpu.json");
    let run = Command::new("bash")
        .arg(repo.join("bench/gpu.sh"))
        .args(["--smoke", "--bin", env!("CARGO_BIN_EXE_noctiluca"), "--out"])
        .arg(&out)
        .output()
        .expect("bash");
    assert!(
        run.status.success(),
        "bench/gpu.sh failed:\n{}\n{}",
        String::from_utf8_lossy(&run.stdout),
        String::from_utf8_lossy(&run.stderr)
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(json["smoke"], true);
    assert!(json["gpu_adapter"].is_string(), "{json}");
    let rows = json["sph"]["rows"].as_array().unwrap();
    // Four solvers at two sizes, each stepped on the GPU with its counts.
    assert_eq!(rows.len(), 8, "{rows:?}");
    for r in rows {
        assert_eq!(r["backend"], "gpu");
        let g = &r["gpu"];
        assert!(g["dispatches_per_substep"].as_f64().unwrap() >= 5.0, "{r}");
        assert!(g["upload_bytes_per_substep"].as_f64().unwrap() > 0.0, "{r}");
        assert!(r["particle_steps_per_s"].as_f64().unwrap() > 0.0, "{r}");
    }
    // The real-time benchmark on the GPU: every solver, DFSPH at both tolerances, each with
    // its wall seconds per simulated second.
    let runs = json["realtime"].as_array().unwrap();
    assert_eq!(runs.len(), 1, "{json}");
    let rows = runs[0]["rows"].as_array().unwrap();
    assert_eq!(rows.len(), 4, "{rows:?}");
    for r in rows {
        assert_eq!(r["backend"], "gpu");
        assert_eq!(r["finite"], true, "{r}");
        let wall = r["wall_s_per_sim_s"].as_f64().unwrap();
        assert!(wall > 0.0, "{r}");
        assert!(r["substeps"].as_u64().unwrap() > 0, "{r}");
        // The GPU's own time, where the adapter has timestamps: within the wall time.
        if let Some(g) = r["gpu_s_per_sim_s"].as_f64() {
            assert!(g > 0.0 && g <= wall, "{r}");
        }
    }
    // DFSPH again without the iteration reserve and with every iteration recorded.
    let runs = json["iteration_reserve"].as_array().unwrap();
    assert_eq!(runs.len(), 1, "{json}");
    let rows = runs[0]["rows"].as_array().unwrap();
    let reserves: Vec<_> = rows
        .iter()
        .map(|r| r["gpu_iteration_reserve"].clone())
        .collect();
    assert_eq!(reserves, [1, 100], "{rows:?}");
    for r in rows {
        assert_eq!(r["backend"], "gpu", "{r}");
        assert_eq!(r["solver"], "dfsph", "{r}");
        assert_eq!(r["finite"], true, "{r}");
        assert!(r["wall_s_per_sim_s"].as_f64().unwrap() > 0.0, "{r}");
    }
    for part in ["render", "glow", "stereo"] {
        assert!(json[part].is_object(), "no {part} figures: {json}");
    }
    // The default scene ran on the GPU at 1080p without a blocking wait in its frames.
    let scene = &json["scene"];
    assert!(scene["frames"].as_u64().unwrap() >= 3, "{scene}");
    assert_eq!(
        scene["values"]["gpu.blocking_waits"]["max"].as_f64(),
        Some(0.0),
        "{scene}"
    );
}
