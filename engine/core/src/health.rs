//! The installation's health, once a second: frame rate, how far simulated time is behind
//! the clock, errors so far, whether the camera is seen, uptime. Written to
//! `run --health FILE` as JSON (replaced atomically, so a monitor never reads half a file),
//! sent by the sound effect as `/noctiluca/health`, shown in the HUD.
use std::path::PathBuf;
use std::time::{Duration, Instant};

use bevy_ecs::prelude::*;
use serde::Serialize;

use crate::clock::SimClock;
use crate::diagnostics::Diagnostics;

/// How often the report is renewed.
pub const PERIOD: Duration = Duration::from_secs(1);

/// One health report.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct HealthReport {
    /// Frames per second over the last period (wall clock).
    pub fps: f64,
    pub frame: u64,
    /// Simulated seconds.
    pub sim_time: f64,
    /// Simulated time behind the wall clock (s; 0 in lockstep).
    pub lag_s: f64,
    /// Errors reported so far, and the latest (first line).
    pub errors: u64,
    pub last_error: Option<String>,
    /// The camera: `None` without the stereo effect, else whether its points arrive.
    pub camera: Option<bool>,
    pub uptime_s: f64,
    /// GPU devices lost (and replaced) so far.
    pub device_losses: u64,
    /// Within the opening hours (`[hours]`); closed, the scene idles dark.
    pub open: bool,
    /// CPU time per frame over the last period (ms): median, 99th percentile, longest.
    pub frame_ms_p50: f64,
    pub frame_ms_p99: f64,
    pub frame_ms_max: f64,
}

/// The latest report, and where it goes.
#[derive(Resource, Debug)]
pub struct Health {
    file: Option<PathBuf>,
    last: Option<(Instant, u64)>,
    /// Set by the stereo effect each frame.
    pub camera: Option<bool>,
    pub latest: HealthReport,
    /// Bumped with each new report (consumers send once per report).
    pub serial: u64,
    write_failed: bool,
    /// Frame times (s) since the last report.
    period: Vec<f32>,
}

/// Frame times kept per period at most (a period is a second: far above any frame rate).
const MAX_PERIOD_FRAMES: usize = 100_000;

impl Health {
    pub fn new(file: Option<PathBuf>) -> Self {
        Health {
            file,
            last: None,
            camera: None,
            latest: HealthReport::default(),
            serial: 0,
            write_failed: false,
            period: Vec::new(),
        }
    }

    /// Renews the report when a period has passed (`now`); writes the file.
    pub fn update(&mut self, clock: &SimClock, diag: &Diagnostics, open: bool, now: Instant) {
        let (t0, f0) = *self.last.get_or_insert((diag.started(), 0));
        if diag.frames > 0 && self.period.len() < MAX_PERIOD_FRAMES {
            self.period.push(diag.last_frame_s as f32);
        }
        let span = now.duration_since(t0);
        if span < PERIOD && self.serial > 0 {
            return;
        }
        self.period.sort_by(f32::total_cmp);
        let at = |q: f64| {
            let n = self.period.len();
            (n > 0).then(|| self.period[((n - 1) as f64 * q).round() as usize] as f64 * 1e3)
        };
        let (p50, p99, max) = (
            at(0.5).unwrap_or(0.0),
            at(0.99).unwrap_or(0.0),
            at(1.0).unwrap_or(0.0),
        );
        self.period.clear();
        self.latest = HealthReport {
            fps: (clock.frame - f0) as f64 / span.as_secs_f64().max(1e-9),
            frame: clock.frame,
            sim_time: clock.sim_time,
            lag_s: clock.lag(),
            errors: diag.errors,
            last_error: diag
                .last_error
                .as_deref()
                .and_then(|e| e.lines().next())
                .map(str::to_string),
            camera: self.camera,
            uptime_s: now.duration_since(diag.started()).as_secs_f64(),
            device_losses: diag.device_losses,
            open,
            frame_ms_p50: p50,
            frame_ms_p99: p99,
            frame_ms_max: max,
        };
        self.last = Some((now, clock.frame));
        self.serial += 1;
        if let Some(path) = &self.file {
            let tmp = path.with_extension("json.tmp");
            let text = serde_json::to_string_pretty(&self.latest).unwrap_or_default();
            match std::fs::write(&tmp, text).and_then(|_| std::fs::rename(&tmp, path)) {
                Ok(()) => self.write_failed = false,
                Err(e) if !self.write_failed => {
                    self.write_failed = true;
                    tracing::error!("health: cannot write {}: {e}", path.display());
                }
                Err(_) => {}
            }
        }
    }

    /// One line for the HUD.
    pub fn line(&self) -> String {
        let h = &self.latest;
        let up = h.uptime_s as u64;
        let mut line = format!(
            "up {}h{:02}m{:02}s   lag {:.1} s   errors {}   camera {}",
            up / 3600,
            up / 60 % 60,
            up % 60,
            h.lag_s,
            h.errors,
            match h.camera {
                None => "none",
                Some(true) => "seen",
                Some(false) => "MISSING",
            }
        );
        if h.device_losses > 0 {
            line += &format!("   GPU lost {}", h.device_losses);
        }
        if !h.open {
            line += "   CLOSED";
        }
        line
    }
}

pub(crate) fn update_health(
    mut health: ResMut<Health>,
    clock: Res<SimClock>,
    diag: Res<Diagnostics>,
    opening: Res<crate::hours::Opening>,
) {
    health.update(&clock, &diag, opening.open, Instant::now());
}
