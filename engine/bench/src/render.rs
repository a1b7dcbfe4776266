//! `noctiluca bench render`: render cost per frame.

use crate::report::write_json;
use clap::Args;
use noctiluca_engine::gpu::GpuContext;
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Args)]
pub(crate) struct RenderBench {
    /// Particle counts (approximate: a lattice block is filled).
    #[arg(long, value_delimiter = ',', default_values_t = [10_000, 100_000])]
    particles: Vec<u32>,
    #[arg(long, default_value_t = 30)]
    frames: u32,
    #[arg(long, default_value_t = 1280)]
    width: u32,
    #[arg(long, default_value_t = 720)]
    height: u32,
    /// Also read each frame back to the CPU (what `--out` costs).
    #[arg(long)]
    readback: bool,
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

pub(crate) fn run(a: RenderBench) -> ExitCode {
    use noctiluca_engine::frame::FrameImage;
    use noctiluca_engine::glam::Vec3;
    use noctiluca_engine::scene::Tank;
    use noctiluca_render::{RenderSettings, Renderer};
    use noctiluca_sph::{Backend, FluidBlock, SphParams, Water, WaterConfig};
    let ctx = match GpuContext::new() {
        Ok(c) => c,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    println!(
        "render benchmark: {}×{}, GPU {} ({:?}){}",
        a.width,
        a.height,
        ctx.info.name,
        ctx.info.device_type,
        if a.readback { ", with readback" } else { "" }
    );
    let tank = Tank::new(Vec3::ZERO, Vec3::new(2.0, 1.5, 0.5));
    let mut rows = Vec::new();
    for &n in &a.particles {
        // A block 2 × 0.5 × 0.5 m of the spacing that gives about n particles.
        let spacing = (2.0f32 * 0.5 * 0.5 / n.max(1) as f32).cbrt();
        let config = WaterConfig {
            backend: Backend::Cpu,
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
        let water = match Water::new(config, &tank, None) {
            Ok(w) => w,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(1);
            }
        };
        let mut settings = RenderSettings::for_tank(&tank, a.width as f32 / a.height as f32);
        settings.splat_radius = spacing;
        let mut renderer = match Renderer::new(&ctx, settings, tank, a.width, a.height) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(1);
            }
        };
        let mut image = FrameImage::default();
        let mut frame = || {
            renderer.draw(&ctx, &water, &noctiluca_signals::Emission::None, &[], None);
            if a.readback {
                renderer.read_back(&ctx, &mut image, 0);
            } else {
                let _ = ctx
                    .device
                    .poll(noctiluca_engine::wgpu::PollType::wait_indefinitely());
            }
        };
        frame();
        let t0 = Instant::now();
        for _ in 0..a.frames {
            frame();
        }
        let ms = t0.elapsed().as_secs_f64() * 1e3 / a.frames as f64;
        println!("{:>10} particles: {:>9.3} ms/frame", water.len(), ms);
        rows.push(json!({"particles": water.len(), "ms_per_frame": ms, "frames": a.frames}));
    }
    if let Some(path) = &a.json {
        let out = json!({
            "benchmark": "render",
            "width": a.width,
            "height": a.height,
            "readback": a.readback,
            "gpu_adapter": ctx.info.name,
            "gpu_device_type": format!("{:?}", ctx.info.device_type),
            "rows": rows,
        });
        return write_json(path, &out);
    }
    ExitCode::SUCCESS
}
