//! `noctiluca bench stereo`: stereo ingestion latency and cost.

use crate::report::write_json;
use clap::Args;
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

#[derive(Args)]
pub(crate) struct StereoBench {
    #[arg(long, value_delimiter = ',', default_values_t = [10_000, 100_000, 300_000])]
    points: Vec<usize>,
    #[arg(long, default_value_t = 60)]
    frames: u32,
    #[arg(long, value_name = "FILE")]
    json: Option<PathBuf>,
}

pub(crate) fn run(a: StereoBench) -> ExitCode {
    use noctiluca_engine::glam::Vec3;
    use noctiluca_engine::scene::Tank;
    use noctiluca_stereo::capture::{CapturePublisher, Script, Synthetic};
    use noctiluca_stereo::{Stereo, StereoConfig};
    let tank = Tank::new(Vec3::ZERO, Vec3::new(1.2, 0.8, 0.4));
    let service = format!("noctiluca/bench/{}", std::process::id());
    let mut config = StereoConfig {
        service: service.clone(),
        ..StereoConfig::default()
    };
    config.limits.max_points = a.points.iter().copied().max().unwrap_or(1);
    let mut stereo = match Stereo::new(config, tank) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    let mut publisher = match CapturePublisher::new(&service, "", 0, 30.0) {
        Ok(p) => p,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(1);
        }
    };
    println!(
        "stereo benchmark: {} frames each, one process publishing and ingesting in turn",
        a.frames
    );
    println!(
        "{:>9} {:>12} {:>14} {:>14} {:>12}",
        "points", "publish ms", "latency p50", "latency p95", "ingest ms"
    );
    let mut rows = Vec::new();
    let mut buf = Vec::new();
    for &n in &a.points {
        let mut src = Synthetic::new(Script::Stir, n, 1);
        let (mut publish, mut latency, mut ingest) = (Vec::new(), Vec::new(), Vec::new());
        for k in 0..a.frames + 5 {
            src.frame(k as f32 / 30.0, &mut buf);
            let t0 = Instant::now();
            if let Err(e) = publisher.publish(&buf, 0, false) {
                eprintln!("error: {e}");
                return ExitCode::from(1);
            }
            let t_pub = t0.elapsed().as_secs_f64() * 1e3;
            let mut spins = 0u64;
            while !stereo.receive() {
                spins += 1;
                if spins > 10_000_000 {
                    eprintln!("error: the frame never arrived");
                    return ExitCode::from(1);
                }
                std::hint::spin_loop();
            }
            if k >= 5 {
                publish.push(t_pub);
                latency.push(stereo.latency_ms);
                ingest.push(stereo.ingest_ms);
            }
        }
        latency.sort_by(f64::total_cmp);
        let p = |q: f64| latency[((latency.len() - 1) as f64 * q).round() as usize];
        let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
        println!(
            "{:>9} {:>12.3} {:>11.3} ms {:>11.3} ms {:>12.3}",
            n,
            mean(&publish),
            p(0.5),
            p(0.95),
            mean(&ingest)
        );
        rows.push(json!({
            "points": n,
            "publish_ms_mean": mean(&publish),
            "latency_ms_p50": p(0.5),
            "latency_ms_p95": p(0.95),
            "ingest_ms_mean": mean(&ingest),
            "regions": stereo.grid().regions().len(),
            "frames": a.frames,
        }));
    }
    if let Some(path) = &a.json {
        return write_json(path, &json!({"benchmark": "stereo", "rows": rows}));
    }
    ExitCode::SUCCESS
}
