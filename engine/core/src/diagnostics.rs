//! Diagnostics: CPU time per system and per phase, GPU time per pass, frame time,
//! entity and particle counts. A summary table at exit, JSON with `--stats FILE`.
//!
//! Per-system times come from the `system` spans that bevy_ecs opens around every
//! system (its `trace` feature): [`SystemTimingLayer`] sums them, so every plugin's
//! systems are timed without wrapping them.

use crate::gpu::{GpuContext, GpuCounts};
use crate::phase::Phase;
use bevy_ecs::prelude::*;
use serde_json::json;
use std::collections::BTreeMap;
use std::sync::{Mutex, OnceLock};
use std::time::Instant;
use tracing::span;
use tracing_subscriber::layer::Context;
use tracing_subscriber::registry::LookupSpan;

/// Running statistics of one measured quantity.
#[derive(Clone, Debug, Default)]
pub struct Stat {
    pub count: u64,
    pub sum: f64,
    pub min: f64,
    pub max: f64,
    pub last: f64,
}

impl Stat {
    pub fn add(&mut self, x: f64) {
        if self.count == 0 {
            self.min = x;
            self.max = x;
        } else {
            self.min = self.min.min(x);
            self.max = self.max.max(x);
        }
        self.count += 1;
        self.sum += x;
        self.last = x;
    }
    pub fn mean(&self) -> f64 {
        if self.count == 0 {
            0.0
        } else {
            self.sum / self.count as f64
        }
    }
    fn json(&self, scale: f64) -> serde_json::Value {
        json!({
            "count": self.count,
            "mean": self.mean() * scale,
            "min": self.min * scale,
            "max": self.max * scale,
            "total": self.sum * scale,
            "last": self.last * scale,
        })
    }
}

/// What the engine measures; plugins add their own values with [`Diagnostics::record`]
/// (sampled quantities: a time step, an iteration count) and [`Diagnostics::set_count`].
#[derive(Resource)]
pub struct Diagnostics {
    /// Resolve GPU timestamps each frame (a readback; on only when stats are wanted).
    pub gpu_timing: bool,
    pub frames: u64,
    pub frame_cpu: Stat,
    /// The CPU time of the last frame (s).
    pub last_frame_s: f64,
    frame_samples: Vec<f32>,
    pub phases: [Stat; 5],
    pub gpu_passes: BTreeMap<&'static str, Stat>,
    pub values: BTreeMap<String, Stat>,
    pub counts: BTreeMap<String, u64>,
    /// The latest error a plugin reported (shown in the HUD; the log has them all).
    pub last_error: Option<String>,
    /// Errors reported so far.
    pub errors: u64,
    /// GPU devices lost (and replaced) so far in this run.
    pub device_losses: u64,
    /// One status line per plugin (shown in the HUD), e.g. the camera's or the sound's.
    pub status: BTreeMap<&'static str, String>,
    marks: [Option<Instant>; 6],
    started: Instant,
    /// The GPU counters at the end of the last frame.
    gpu_counts: Option<GpuCounts>,
}

impl Default for Diagnostics {
    fn default() -> Self {
        Diagnostics {
            gpu_timing: false,
            frames: 0,
            frame_cpu: Stat::default(),
            last_frame_s: 0.0,
            frame_samples: Vec::new(),
            phases: Default::default(),
            gpu_passes: BTreeMap::new(),
            values: BTreeMap::new(),
            counts: BTreeMap::new(),
            last_error: None,
            errors: 0,
            device_losses: 0,
            status: BTreeMap::new(),
            marks: [None; 6],
            started: Instant::now(),
            gpu_counts: None,
        }
    }
}

impl Diagnostics {
    pub fn new(gpu_timing: bool) -> Self {
        Diagnostics {
            gpu_timing,
            ..Default::default()
        }
    }

    /// When the run began (kept across an app rebuilt after a lost GPU device): the
    /// health's uptime.
    pub fn started(&self) -> Instant {
        self.started
    }

    /// Goes on from an app that lost its GPU device: frame count, errors, uptime.
    pub fn resume(&mut self, r: &crate::app::Resume) {
        self.frames = r.frame;
        self.errors = r.errors;
        self.last_error = r.last_error.clone();
        self.device_losses = r.device_losses;
        self.started = r.started;
    }

    pub fn record(&mut self, name: &str, value: f64) {
        if let Some(s) = self.values.get_mut(name) {
            s.add(value);
        } else {
            let mut s = Stat::default();
            s.add(value);
            self.values.insert(name.to_string(), s);
        }
    }

    /// Logs an error and keeps it as the latest for the HUD.
    pub fn report_error(&mut self, message: impl Into<String>) {
        let m = message.into();
        tracing::error!("{m}");
        self.last_error = Some(m);
        self.errors += 1;
    }

    /// The mean CPU time of a phase (s).
    pub fn phase_mean(&self, phase: Phase) -> f64 {
        self.phases[phase as usize].mean()
    }

    /// Sets the HUD status line of `plugin`.
    pub fn set_status(&mut self, plugin: &'static str, line: String) {
        self.status.insert(plugin, line);
    }

    pub fn set_count(&mut self, name: &str, n: u64) {
        if let Some(c) = self.counts.get_mut(name) {
            *c = n;
        } else {
            self.counts.insert(name.to_string(), n);
        }
    }

    /// The wall time the last frame that ended spent in `phase` (s); none before the
    /// first ends.
    pub fn last_phase_s(&self, phase: Phase) -> Option<f64> {
        let k = phase as usize;
        let (start, end) = (self.marks[k]?, self.marks[k + 1]?);
        Some(end.saturating_duration_since(start).as_secs_f64())
    }

    fn mark(&mut self, k: usize) {
        let now = Instant::now();
        self.marks[k] = Some(now);
        if k > 0
            && let Some(prev) = self.marks[k - 1]
        {
            self.phases[k - 1].add((now - prev).as_secs_f64());
        }
    }

    fn percentile(&self, q: f64) -> f64 {
        if self.frame_samples.is_empty() {
            return 0.0;
        }
        let mut v = self.frame_samples.clone();
        v.sort_by(f32::total_cmp);
        v[((v.len() - 1) as f64 * q).round() as usize] as f64
    }

    /// The figures as JSON (times in milliseconds; field names say so).
    pub fn to_json(&self) -> serde_json::Value {
        let ms = 1e3;
        let phases: serde_json::Map<_, _> = Phase::ALL
            .iter()
            .zip(&self.phases)
            .map(|(p, s)| (p.name().to_string(), s.json(ms)))
            .collect();
        let systems: serde_json::Map<_, _> = system_times()
            .lock()
            .map(|m| m.iter().map(|(k, s)| (k.clone(), s.json(ms))).collect())
            .unwrap_or_default();
        let gpu: serde_json::Map<_, _> = self
            .gpu_passes
            .iter()
            .map(|(k, s)| (k.to_string(), s.json(ms)))
            .collect();
        let values: serde_json::Map<_, _> = self
            .values
            .iter()
            .map(|(k, s)| (k.clone(), s.json(1.0)))
            .collect();
        json!({
            "frames": self.frames,
            "wall_s": self.started.elapsed().as_secs_f64(),
            "frame_cpu_ms": self.frame_cpu.json(ms),
            "frame_cpu_ms_p50": self.percentile(0.5) * ms,
            "frame_cpu_ms_p95": self.percentile(0.95) * ms,
            "phase_cpu_ms": phases,
            "system_cpu_ms": systems,
            "gpu_pass_ms": gpu,
            "values": values,
            "counts": self.counts,
            "errors": self.errors,
            "device_losses": self.device_losses,
        })
    }

    /// A table for the terminal.
    pub fn summary_table(&self) -> String {
        let mut s = String::new();
        let ms = |x: f64| x * 1e3;
        s += &format!(
            "{} frames, frame CPU time mean {:.2} ms, p50 {:.2} ms, p95 {:.2} ms, max {:.2} ms\n",
            self.frames,
            ms(self.frame_cpu.mean()),
            ms(self.percentile(0.5)),
            ms(self.percentile(0.95)),
            ms(self.frame_cpu.max)
        );
        if self.device_losses > 0 {
            s += &format!(
                "GPU device lost {} time(s); the figures below are since the last restart\n",
                self.device_losses
            );
        }
        s += &format!(
            "{:<44} {:>10} {:>10} {:>10}\n",
            "phase / system (CPU)", "mean ms", "max ms", "calls"
        );
        let systems = system_times().lock().map(|m| m.clone()).unwrap_or_default();
        for (p, st) in Phase::ALL.iter().zip(&self.phases) {
            s += &format!(
                "{:<44} {:>10.3} {:>10.3} {:>10}\n",
                p.name(),
                ms(st.mean()),
                ms(st.max),
                st.count
            );
        }
        for (name, st) in &systems {
            s += &format!(
                "  {:<42} {:>10.3} {:>10.3} {:>10}\n",
                short(name),
                ms(st.mean()),
                ms(st.max),
                st.count
            );
        }
        if !self.gpu_passes.is_empty() {
            s += &format!(
                "{:<44} {:>10} {:>10} {:>10}\n",
                "GPU pass", "mean ms", "max ms", "frames"
            );
            for (name, st) in &self.gpu_passes {
                s += &format!(
                    "  {:<42} {:>10.3} {:>10.3} {:>10}\n",
                    name,
                    ms(st.mean()),
                    ms(st.max),
                    st.count
                );
            }
        }
        for (name, st) in &self.values {
            s += &format!(
                "{:<44} mean {:.4e}  min {:.4e}  max {:.4e}\n",
                name,
                st.mean(),
                st.min,
                st.max
            );
        }
        for (name, n) in &self.counts {
            s += &format!("{name:<44} {n}\n");
        }
        s
    }
}

/// `noctiluca_sph::plugin::step_water` → `sph::plugin::step_water`, for narrow tables.
fn short(name: &str) -> String {
    let n = name.strip_prefix("noctiluca_").unwrap_or(name);
    if n.len() > 42 {
        format!("…{}", &n[n.len() - 41..])
    } else {
        n.to_string()
    }
}

pub(crate) fn begin_frame_mark(mut d: ResMut<Diagnostics>) {
    d.mark(0);
}

pub(crate) fn phase_mark<const K: usize>(mut d: ResMut<Diagnostics>) {
    d.mark(K);
}

pub(crate) fn end_frame_mark(world: &mut World) {
    let entities = world.entities().count_spawned() as u64;
    let gpu = world
        .get_resource::<GpuContext>()
        .filter(|_| world.resource::<Diagnostics>().gpu_timing)
        .map(|ctx| {
            ctx.counters.timers_read();
            let mut p = ctx.profiler.lock().expect("profiler lock");
            p.collect(&ctx.device, &ctx.queue)
        })
        .unwrap_or_default();
    let counts = world
        .get_resource::<GpuContext>()
        .map(|ctx| ctx.counters.counts());
    let mut d = world.resource_mut::<Diagnostics>();
    d.mark(5);
    if let (Some(a), Some(b)) = (d.marks[0], d.marks[5]) {
        let t = (b - a).as_secs_f64();
        d.frame_cpu.add(t);
        d.last_frame_s = t;
        if d.frame_samples.len() < 1 << 20 {
            d.frame_samples.push(t as f32);
        }
    }
    d.frames += 1;
    d.set_count("entities", entities);
    for (label, secs) in gpu {
        d.gpu_passes.entry(label).or_default().add(secs);
    }
    if let Some(now) = counts {
        // Per frame; the first frame (start-up uploads and reads) counts from zero.
        let f = now - d.gpu_counts.unwrap_or_default();
        d.gpu_counts = Some(now);
        d.record_gpu_frame(&f);
    }
}

impl Diagnostics {
    /// One frame's GPU transfers and waits (`gpu.*` values).
    fn record_gpu_frame(&mut self, f: &GpuCounts) {
        self.record("gpu.blocking_waits", f.blocking_waits as f64);
        self.record("gpu.readback_bytes", f.readback_bytes as f64);
        self.record("gpu.async_readback_bytes", f.async_readback_bytes as f64);
        self.record("gpu.upload_bytes", f.upload_bytes as f64);
        self.record("gpu.dispatches", f.dispatches as f64);
        self.record("gpu.output_readbacks", f.output_readbacks as f64);
        if f.timer_readbacks > 0 {
            self.record("gpu.timer_readbacks", f.timer_readbacks as f64);
        }
    }

    /// A value's statistics (`gpu.blocking_waits`, `water.dt`, …).
    pub fn value(&self, name: &str) -> Option<&Stat> {
        self.values.get(name)
    }
}

/// Per-system CPU times, filled by [`SystemTimingLayer`] (process-wide, like tracing itself).
pub fn system_times() -> &'static Mutex<BTreeMap<String, Stat>> {
    static TIMES: OnceLock<Mutex<BTreeMap<String, Stat>>> = OnceLock::new();
    TIMES.get_or_init(Default::default)
}

/// A tracing layer that sums the time spent inside bevy's `system` spans by system name.
pub struct SystemTimingLayer;

struct SystemSpan {
    name: String,
    entered: Option<Instant>,
}

struct NameVisitor(Option<String>);

impl tracing::field::Visit for NameVisitor {
    fn record_str(&mut self, field: &tracing::field::Field, value: &str) {
        if field.name() == "name" {
            self.0 = Some(value.to_string());
        }
    }
    fn record_debug(&mut self, field: &tracing::field::Field, value: &dyn std::fmt::Debug) {
        if field.name() == "name" {
            self.0 = Some(format!("{value:?}").trim_matches('"').to_string());
        }
    }
}

impl<S> tracing_subscriber::Layer<S> for SystemTimingLayer
where
    S: tracing::Subscriber + for<'a> LookupSpan<'a>,
{
    fn on_new_span(&self, attrs: &span::Attributes<'_>, id: &span::Id, ctx: Context<'_, S>) {
        if attrs.metadata().name() != "system" {
            return;
        }
        let mut v = NameVisitor(None);
        attrs.record(&mut v);
        if let (Some(name), Some(span)) = (v.0, ctx.span(id)) {
            span.extensions_mut().insert(SystemSpan {
                name,
                entered: None,
            });
        }
    }

    fn on_enter(&self, id: &span::Id, ctx: Context<'_, S>) {
        if let Some(span) = ctx.span(id)
            && let Some(s) = span.extensions_mut().get_mut::<SystemSpan>()
        {
            s.entered = Some(Instant::now());
        }
    }

    fn on_exit(&self, id: &span::Id, ctx: Context<'_, S>) {
        if let Some(span) = ctx.span(id)
            && let Some(s) = span.extensions_mut().get_mut::<SystemSpan>()
            && let Some(t0) = s.entered.take()
            && let Ok(mut times) = system_times().lock()
        {
            let dt = t0.elapsed().as_secs_f64();
            match times.get_mut(&s.name) {
                Some(st) => st.add(dt),
                None => {
                    let mut st = Stat::default();
                    st.add(dt);
                    times.insert(s.name.clone(), st);
                }
            }
        }
    }
}
