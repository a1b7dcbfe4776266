//! `noctiluca bench glow`: glow cost per frame, declarative and with a NumPy hook.

use crate::args::{BackendArg, gpu_if};
use crate::report::write_json;
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Args)]
pub(crate) struct GlowBench {
    /// Particle counts (approximate: a lattice block is filled).
    #[arg(long, value_delimiter = ',', default_values_t = [10_000, 100_000])]
    particles: Vec<u32>,
    #[arg(long, value_delimiter = ',', value_enum, default_values_t = [BackendArg::Cpu, BackendArg::Gpu])]
    backend: Vec<BackendArg>,
    #[arg(long, default_value_t = 30)]
    frames: u32,
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

/// The hook the glow benchmark times: a typical artist's NumPy pass over every particle.
const BENCH_HOOK: &str = r#"import numpy as np
import noctiluca as nl
pattern = nl.Pattern("bench")

@pattern.on_frame
def shimmer(frame):
    wave = 0.6 + 0.4 * np.sin(30.0 * frame.position[:, 1] + 2.0 * frame.time)
    frame.color *= wave[:, None].astype(np.float32)
"#;

pub(crate) fn run(a: GlowBench) -> ExitCode {
    use noctiluca_engine::glam::Vec3;
    use noctiluca_engine::scene::Tank;
    use noctiluca_glow::{Glow, GlowConfig};
    use noctiluca_python::{GlowParams, HostConfig};
    use noctiluca_signals::{Touch, TouchSource};
    use noctiluca_sph::{DerivedFields, FluidBlock, SphParams, Water, WaterConfig};
    let gpu = match gpu_if(a.backend.contains(&BackendArg::Gpu)) {
        Ok(g) => g,
        Err(code) => return code,
    };
    let dir = std::env::temp_dir().join(format!("noctiluca-bench-glow-{}", std::process::id()));
    let hook = dir.join("bench_hook.py");
    if let Err(e) = std::fs::create_dir_all(&dir).and_then(|_| std::fs::write(&hook, BENCH_HOOK)) {
        eprintln!("error: cannot write {}: {e}", hook.display());
        return ExitCode::from(1);
    }
    println!(
        "glow benchmark: ms per frame, {} frames each{}",
        a.frames,
        gpu.as_ref()
            .map(|c| format!(", GPU {} ({:?})", c.info.name, c.info.device_type))
            .unwrap_or_default()
    );
    println!(
        "{:>8} {:>10} {:>14} {:>14} {:>8}",
        "backend", "particles", "declarative", "numpy hook", "ratio"
    );
    let tank = Tank::new(Vec3::ZERO, Vec3::new(2.0, 1.5, 0.5));
    let mut rows = Vec::new();
    for &backend in &a.backend {
        for &n in &a.particles {
            let spacing = (2.0f32 * 0.5 * 0.5 / n.max(1) as f32).cbrt();
            let config = WaterConfig {
                backend: backend.kind(),
                params: SphParams {
                    spacing,
                    ..Default::default()
                },
                blocks: vec![FluidBlock {
                    min: Vec3::ZERO,
                    max: Vec3::new(2.0, 0.5, 0.5),
                    velocity: Vec3::new(0.5, 0.0, 0.0),
                }],
                ..Default::default()
            };
            let mut water = match Water::new(config, &tank, gpu.as_ref()) {
                Ok(w) => w,
                Err(e) => {
                    eprintln!("error: {e}");
                    return ExitCode::from(1);
                }
            };
            // One short step so the shear rate the model reads exists.
            water.request_derived(DerivedFields {
                speed: false,
                shear_rate: true,
            });
            water.advance(1e-5);
            let touches = [Touch {
                center: Vec3::new(1.0, 0.25, 0.25),
                radius: 0.2,
                strength: 5.0,
                source: TouchSource::Camera,
            }];
            // ms per frame and the glow's own blocking waits per frame (the bench's wait for
            // the GPU to finish each frame is not one of them).
            let time_mode = |pattern: Option<PathBuf>| -> Result<(f64, f64), String> {
                let host = HostConfig {
                    hook_budget: std::time::Duration::from_secs(30),
                    ..HostConfig::default()
                };
                let mut g = Glow::new(
                    &GlowConfig {
                        params: GlowParams::default(),
                        pattern,
                        host,
                    },
                    &water,
                )?;
                if let Some(e) = g.last_fault() {
                    return Err(e.to_string());
                }
                let dt = 1.0 / 60.0;
                let mut frame = |k: u32| {
                    g.update(&water, &touches, k as f64 * dt as f64, dt);
                    if let Some(c) = &gpu {
                        let _ = c
                            .device
                            .poll(noctiluca_engine::wgpu::PollType::wait_indefinitely());
                    }
                };
                frame(0);
                let waits0 = gpu.as_ref().map(|c| c.counters.counts().blocking_waits);
                let t0 = Instant::now();
                for k in 1..=a.frames {
                    frame(k);
                }
                let ms = t0.elapsed().as_secs_f64() * 1e3 / a.frames as f64;
                let waits = match (&gpu, waits0) {
                    (Some(c), Some(w0)) if backend.kind() == noctiluca_sph::Backend::Gpu => {
                        (c.counters.counts().blocking_waits - w0) as f64 / a.frames as f64
                    }
                    _ => 0.0,
                };
                match g.last_fault() {
                    Some(e) => Err(e.to_string()),
                    None => Ok((ms, waits)),
                }
            };
            let ((decl, decl_waits), (numpy, numpy_waits)) =
                match (time_mode(None), time_mode(Some(hook.clone()))) {
                    (Ok(d), Ok(h)) => (d, h),
                    (Err(e), _) | (_, Err(e)) => {
                        eprintln!("error: {e}");
                        return ExitCode::from(1);
                    }
                };
            let name = backend.name();
            println!(
                "{:>8} {:>10} {:>11.3} ms {:>11.3} ms {:>7.1}×   blocking waits per frame: {decl_waits} declarative, {numpy_waits} with the hook",
                name,
                water.len(),
                decl,
                numpy,
                numpy / decl
            );
            rows.push(json!({
                "backend": name,
                "particles": water.len(),
                "declarative_ms_per_frame": decl,
                "numpy_hook_ms_per_frame": numpy,
                "hook_over_declarative": numpy / decl,
                "blocking_waits_per_frame_declarative": decl_waits,
                "blocking_waits_per_frame_numpy_hook": numpy_waits,
                "frames": a.frames,
            }));
        }
    }
    std::fs::remove_dir_all(&dir).ok();
    if let Some(path) = &a.json {
        let out = json!({
            "benchmark": "glow",
            "gpu_adapter": gpu.as_ref().map(|c| c.info.name.clone()),
            "hook": BENCH_HOOK,
            "rows": rows,
        });
        return write_json(path, &out);
    }
    ExitCode::SUCCESS
}
