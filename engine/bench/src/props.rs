//! `noctiluca bench props`: props coupling cost per frame.

use crate::args::{BackendArg, gpu_if};
use crate::report::write_json;
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Args)]
pub(crate) struct PropsBench {
    /// Numbers of props (0 is the water alone, the baseline of the ratio).
    #[arg(long, value_delimiter = ',', default_values_t = [0, 1, 4, 16])]
    props: Vec<usize>,
    /// Ball radii (m): with the 2 cm spacing these set the boundary particles per prop.
    #[arg(long, value_delimiter = ',', default_values_t = [0.04, 0.08])]
    radius: Vec<f32>,
    #[arg(long, value_delimiter = ',', value_enum, default_values_t = [BackendArg::Cpu, BackendArg::Gpu])]
    backend: Vec<BackendArg>,
    #[arg(long, default_value_t = 30)]
    frames: u32,
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

pub(crate) fn run(a: PropsBench) -> ExitCode {
    use noctiluca_engine::glam::Vec3;
    use noctiluca_engine::scene::Tank;
    use noctiluca_props::prelude::*;
    use noctiluca_sph::{FluidBlock, SphParams, Water, WaterBuilder, WaterConfig};
    let gpu = match gpu_if(a.backend.contains(&BackendArg::Gpu)) {
        Ok(g) => g,
        Err(code) => return code,
    };
    println!(
        "props benchmark: ms per frame (1/60 s simulated), {} frames each after 10 to settle{}",
        a.frames,
        gpu.as_ref()
            .map(|c| format!(", GPU {} ({:?})", c.info.name, c.info.device_type))
            .unwrap_or_default()
    );
    println!(
        "{:>8} {:>6} {:>7} {:>9} {:>10} {:>12} {:>12} {:>9}",
        "backend", "props", "radius", "boundary", "particles", "frame", "props.step", "vs water"
    );
    let tank = Tank::new(Vec3::ZERO, Vec3::new(1.0, 0.5, 0.5));
    let level = 0.25;
    let mut rows = Vec::new();
    for &backend in &a.backend {
        let mut baseline = None;
        for &radius in &a.radius {
            for &count in &a.props {
                if count == 0 && baseline.is_some() {
                    continue;
                }
                let config = WaterConfig {
                    backend: backend.kind(),
                    params: SphParams {
                        spacing: 0.02,
                        ..Default::default()
                    },
                    blocks: vec![FluidBlock {
                        min: Vec3::ZERO,
                        max: Vec3::new(1.0, level, 0.5),
                        velocity: Vec3::ZERO,
                    }],
                    ..Default::default()
                };
                let mut builder = WaterBuilder::new(config);
                // Floating balls on a grid over the surface.
                let per_row = (count as f32).sqrt().ceil().max(1.0) as usize;
                let specs: Vec<PropSpec> = (0..count)
                    .map(|i| {
                        let (ix, iz) = (i % per_row, i / per_row);
                        let at = Vec3::new(
                            (ix as f32 + 0.5) / per_row as f32,
                            level,
                            (iz as f32 + 0.5) / per_row as f32 * 0.5,
                        );
                        PropSpec::dynamic(
                            &format!("ball{i}"),
                            PropShape::Ball { radius },
                            MassSpec::Density(500.0),
                            at,
                        )
                    })
                    .collect();
                let fits = 2.0 * radius * per_row as f32 <= 0.5;
                if !fits {
                    continue;
                }
                let mut props = match Props::new(
                    PropsConfig {
                        props: specs,
                        ..Default::default()
                    },
                    &tank,
                    &mut builder,
                ) {
                    Ok(p) => p,
                    Err(e) => {
                        eprintln!("error: {e}");
                        return ExitCode::from(1);
                    }
                };
                let mut water = match builder.build(&tank, gpu.as_ref()) {
                    Ok((w, _)) => w,
                    Err(e) => {
                        eprintln!("error: {e}");
                        return ExitCode::from(1);
                    }
                };
                let dt = 1.0 / 60.0;
                let frame = |props: &mut Props, water: &mut Water| -> f64 {
                    let t = Instant::now();
                    props.step(water, dt, &[]);
                    let step = t.elapsed().as_secs_f64();
                    water.advance(dt);
                    // Waits for the device (the GPU backend; the CPU has nothing in flight).
                    water.solver_mut().sync();
                    step
                };
                for _ in 0..10 {
                    frame(&mut props, &mut water);
                }
                let t0 = Instant::now();
                let mut step_s = 0.0;
                for _ in 0..a.frames {
                    step_s += frame(&mut props, &mut water);
                }
                let ms = t0.elapsed().as_secs_f64() * 1e3 / a.frames as f64;
                let step_ms = step_s * 1e3 / a.frames as f64;
                let base = *baseline.get_or_insert(ms);
                let name = backend.name();
                let shown_radius = if count == 0 { 0.0 } else { radius };
                println!(
                    "{:>8} {:>6} {:>7.2} {:>9} {:>10} {:>9.2} ms {:>9.3} ms {:>8.2}×",
                    name,
                    count,
                    shown_radius,
                    props.boundary_particles(),
                    water.len(),
                    ms,
                    step_ms,
                    ms / base
                );
                rows.push(json!({
                    "backend": name,
                    "props": count,
                    "radius_m": shown_radius,
                    "boundary_particles": props.boundary_particles(),
                    "fluid_particles": water.len(),
                    "ms_per_frame": ms,
                    "props_step_ms": step_ms,
                    "over_water_alone": ms / base,
                    "frames": a.frames,
                }));
            }
        }
    }
    if let Some(path) = &a.json {
        let out = json!({
            "benchmark": "props",
            "gpu_adapter": gpu.as_ref().map(|c| c.info.name.clone()),
            "rows": rows,
        });
        return write_json(path, &out);
    }
    ExitCode::SUCCESS
}
