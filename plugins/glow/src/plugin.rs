//! The glow effect: the model advanced every frame on the water's backend, the pattern
//! host fed when a pattern has hooks, the emission handed to the renderer.
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use glam::{Vec3, Vec4};
use noctiluca_engine::key;
use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::schema::{self, Key};
use noctiluca_engine::scene::{Bounds, KeyDoc};
use noctiluca_glow_model::params::{PARAMS, ParamSpec, Ramp, parse_hex_colour};
use noctiluca_python::api::FrameArrays;
use noctiluca_python::{
    GlowParams, HookOutcome, HostConfig, HostEvent, PatternError, PatternHost, PatternSpec,
    TouchEvent,
};
use noctiluca_sph::{DerivedFields, ParticleData, Water};
use rayon::prelude::*;

use crate::gpu::{GlowGpu, WaterBuffers};
use crate::model::{self, FlashState, GlowUniform, MAX_TOUCHES, TouchSphere};
use noctiluca_signals::{
    Emission, LightStats, LiveKeys, ParameterOutcome, ParticleLight, SetParameter, Touch,
};

/// What the scene's `[glow]` section asks for.
#[derive(Clone, Debug)]
pub struct GlowConfig {
    /// The declarative parameters (used as they are without a pattern; a pattern replaces
    /// them).
    pub params: GlowParams,
    /// A Python pattern file (absolute, or resolved against the scene file's folder).
    pub pattern: Option<PathBuf>,
    pub host: HostConfig,
}

/// System sets of the glow plugin.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum GlowSet {
    Update,
}

enum Backend {
    Cpu {
        state: Vec<FlashState>,
        /// Slot order (for the renderer).
        emission: Vec<Vec4>,
        /// Id order (the model's).
        by_id: Vec<Vec4>,
        /// Particle id → slot of this frame.
        slot_of: Vec<u32>,
    },
    Gpu(Box<GlowGpu>),
}

/// The glow: per-particle state, the active parameters and the pattern host.
#[derive(Resource)]
pub struct Glow {
    backend: Backend,
    n: usize,
    params: GlowParams,
    host: Option<PatternHost>,
    arrays: FrameArrays,
    colours: Vec<Vec4>,
    touch_events: Vec<TouchEvent>,
    last_fault: Option<PatternError>,
    faults: u64,
    /// Faults not yet reported to the diagnostics: each with its traceback and what runs
    /// instead, logged once.
    unreported: Vec<String>,
    /// Derived fields last requested from the water.
    shear_requested: Option<bool>,
    /// This frame's touches, the glow's own limit and priority applied.
    touches: Vec<Touch>,
    spheres: Vec<TouchSphere>,
    /// The level threshold of the statistics a consumer asked for this frame.
    stats_threshold: Option<f32>,
    /// Live changes (a control surface), kept over the pattern's parameters until the
    /// pattern is switched.
    live: Vec<LiveChange>,
    host_config: HostConfig,
    /// The scene's pattern file, if it names one.
    pattern_path: Option<PathBuf>,
}

/// One live change of a `[glow]` key.
#[derive(Clone)]
enum LiveChange {
    Number(&'static ParamSpec, f64),
    Shear(bool),
    Touch(bool),
    Colour(Ramp),
}

impl LiveChange {
    /// `key = value` (a TOML literal), read with the getters and checks of the scene's
    /// `[glow]` section (`GlowPlugin::from_scene`).
    fn parse(key: &str, value: &str) -> Result<LiveChange, String> {
        let (r, sink) = schema::live_reader("glow", key, value)?;
        let change = match (ParamSpec::find(key), key) {
            (Some(s), _) => LiveChange::Number(s, r.f32(s.name, s.default, Bounds::ANY) as f64),
            (None, "shear") => LiveChange::Shear(r.bool("shear", true)),
            (None, "touch") => LiveChange::Touch(r.bool("touch", true)),
            (None, "colour") => {
                let text = r.string("colour", "");
                schema::live_result(&sink)?;
                let rgb = parse_hex_colour(&text).map_err(|e| format!("`glow.colour`: {e}"))?;
                LiveChange::Colour(Ramp::solid(rgb))
            }
            _ => {
                return Err(format!(
                    "`glow.{key}` cannot be set live (settable: {})",
                    live_keys().collect::<Vec<_>>().join(", ")
                ));
            }
        };
        schema::live_result(&sink)?;
        // The range, as the scene's section checks it.
        change.apply(&mut GlowParams::default())?;
        Ok(change)
    }

    fn apply(&self, p: &mut GlowParams) -> Result<(), String> {
        match self {
            LiveChange::Number(s, v) => s.set(p, *v).map_err(|e| format!("`glow.{}`: {e}", s.name)),
            LiveChange::Shear(b) => {
                p.shear = *b;
                Ok(())
            }
            LiveChange::Touch(b) => {
                p.touch = *b;
                Ok(())
            }
            LiveChange::Colour(r) => {
                p.ramp = r.clone();
                Ok(())
            }
        }
    }

    fn same_key(&self, other: &LiveChange) -> bool {
        match (self, other) {
            (LiveChange::Number(a, _), LiveChange::Number(b, _)) => a.name == b.name,
            _ => std::mem::discriminant(self) == std::mem::discriminant(other),
        }
    }
}

/// The `[glow]` keys a control surface may change while the scene runs: every parameter of
/// the table, the switches, one colour, and the pattern file.
pub fn live_keys() -> impl Iterator<Item = &'static str> {
    PARAMS
        .iter()
        .map(|s| s.name)
        .chain(["shear", "touch", "colour", "pattern"])
}

impl Glow {
    /// Glow for every particle of `water`, on its backend.
    pub fn new(config: &GlowConfig, water: &Water) -> Result<Glow, String> {
        let n = water.len();
        let mut glow = Glow {
            backend: Self::backend_for(water)?,
            n,
            params: config.params.clone(),
            host: None,
            arrays: FrameArrays::default(),
            colours: Vec::new(),
            touch_events: Vec::new(),
            stats_threshold: None,
            last_fault: None,
            faults: 0,
            unreported: Vec::new(),
            shear_requested: None,
            touches: Vec::with_capacity(MAX_TOUCHES),
            spheres: Vec::with_capacity(MAX_TOUCHES),
            live: Vec::new(),
            host_config: config.host,
            pattern_path: config.pattern.clone(),
        };
        if let Some(path) = &config.pattern {
            let (host, events) = PatternHost::start(path, config.host);
            glow.host = Some(host);
            glow.absorb(events);
        }
        Ok(glow)
    }

    /// Rested state for every particle of `water`, on its backend.
    fn backend_for(water: &Water) -> Result<Backend, String> {
        let n = water.len();
        Ok(match water.gpu() {
            Some(g) => Backend::Gpu(Box::new(GlowGpu::new(g.context(), n)?)),
            None => Backend::Cpu {
                state: vec![FlashState::RESTED; n],
                emission: vec![Vec4::ZERO; n],
                by_id: vec![Vec4::ZERO; n],
                slot_of: vec![0; n],
            },
        })
    }

    /// The parameters that ran in the last frame.
    pub fn params(&self) -> &GlowParams {
        &self.params
    }

    /// The active pattern, if a pattern file is in use and loaded.
    pub fn pattern(&self) -> Option<&PatternSpec> {
        self.host.as_ref().and_then(|h| h.active())
    }

    /// The last fault of the pattern (load, reload or hook), if any.
    pub fn last_fault(&self) -> Option<&PatternError> {
        self.last_fault.as_ref()
    }

    /// How many faults so far.
    pub fn faults(&self) -> u64 {
        self.faults
    }

    /// Level statistics at `threshold` wanted from this frame's [`Glow::update`] (a
    /// consumer's [`ParticleLight::want_stats`]).
    pub fn want_stats(&mut self, threshold: Option<f32>) {
        self.stats_threshold = threshold;
    }

    /// Hands this frame's light to the other plugins: the emission where it lives (the CPU
    /// backend's copied into `light`'s buffer, which is kept; the GPU's buffer shared), and
    /// the level statistics if a consumer asked for them (the CPU's of this frame, read in
    /// place; the GPU's reduced there and the newest that came back, never waited for).
    pub fn publish(&mut self, light: &mut ParticleLight) {
        match &self.backend {
            Backend::Cpu { emission, .. } => match &mut light.emission {
                Emission::Cpu(out) => {
                    out.clear();
                    out.extend_from_slice(emission);
                }
                other => *other = Emission::Cpu(emission.clone()),
            },
            Backend::Gpu(g) => {
                if !matches!(&light.emission, Emission::Gpu(b) if b == g.emission()) {
                    light.emission = Emission::Gpu(g.emission().clone());
                }
            }
        }
        let Some(threshold) = light.stats_wanted() else {
            return;
        };
        let u = GlowUniform::new(&self.params, self.n, 0, 0.0, 0.0);
        match &mut self.backend {
            Backend::Cpu { state, .. } => light.set_stats(LightStats::of(
                state.iter().map(|s| model::level(s, &u)),
                threshold,
            )),
            Backend::Gpu(g) => {
                if let Some(stats) = g.take_stats() {
                    light.set_stats(stats);
                }
            }
        }
    }

    /// Every particle's state by id (a blocking readback on the GPU; tests and tools).
    pub fn states(&self) -> Vec<FlashState> {
        match &self.backend {
            Backend::Cpu { state, .. } => state.clone(),
            Backend::Gpu(g) => g.read_state(),
        }
    }

    /// The light level ℓ of every particle by id.
    pub fn levels(&self) -> Vec<f32> {
        let u = GlowUniform::new(&self.params, self.n, 0, 0.0, 0.0);
        self.states().iter().map(|s| model::level(s, &u)).collect()
    }

    /// Per-slot emission (a blocking readback on the GPU).
    pub fn read_emission(&self) -> Vec<Vec4> {
        match &self.backend {
            Backend::Cpu { emission, .. } => emission.clone(),
            Backend::Gpu(g) => g.read_emission(),
        }
    }

    fn absorb(&mut self, events: Vec<HostEvent>) {
        for e in events {
            if let HostEvent::Fault { error, kept } = e {
                self.faults += 1;
                self.unreported.push(format!("{error}\n(keeping {kept})"));
                self.last_fault = Some(error);
            }
        }
    }

    /// The derived fields the current parameters need from the water.
    pub fn derived(&self) -> DerivedFields {
        DerivedFields {
            speed: false,
            shear_rate: self.params.shear,
        }
    }

    /// A live change of one `[glow]` key (`value` a TOML literal), checked as the scene's
    /// section is: a parameter of the table, `shear`, `touch`, `colour`, or `pattern`, a
    /// file name (`.py` may be left out) in the folder of the pattern running now (else of
    /// the scene's pattern, else `scene_folder`). Changes hold over the pattern's own
    /// parameters until the pattern is switched. `Err`: why it was refused; nothing changed.
    pub fn set_live(&mut self, key: &str, value: &str, scene_folder: &Path) -> Result<(), String> {
        if key == "pattern" {
            let (r, sink) = schema::live_reader("glow", key, value)?;
            let name = r.string("pattern", "");
            schema::live_result(&sink)?;
            return self.switch_pattern(&name, scene_folder);
        }
        let change = LiveChange::parse(key, value)?;
        change.apply(&mut self.params)?;
        self.live.retain(|c| !c.same_key(&change));
        self.live.push(change);
        Ok(())
    }

    fn switch_pattern(&mut self, name: &str, scene_folder: &Path) -> Result<(), String> {
        let folder = self
            .host
            .as_ref()
            .and_then(|h| h.active())
            .map(|s| s.path.clone())
            .or_else(|| self.pattern_path.clone())
            .and_then(|p| p.parent().map(Path::to_path_buf))
            .unwrap_or_else(|| scene_folder.to_path_buf());
        if name.is_empty() || name.starts_with('.') || name.contains(['/', '\\']) {
            return Err(format!(
                "`glow.pattern`: {name:?} is not a file name (a pattern in {} is named by its file name)",
                folder.display()
            ));
        }
        let file = if name.ends_with(".py") {
            name.to_string()
        } else {
            format!("{name}.py")
        };
        let path = folder.join(&file);
        if !path.is_file() {
            let mut there: Vec<String> = std::fs::read_dir(&folder)
                .into_iter()
                .flatten()
                .flatten()
                .filter_map(|e| e.file_name().into_string().ok())
                .filter(|n| n.ends_with(".py"))
                .collect();
            there.sort();
            return Err(format!(
                "`glow.pattern`: no pattern file {file} in {} (there: {})",
                folder.display(),
                if there.is_empty() {
                    "none".into()
                } else {
                    there.join(", ")
                }
            ));
        }
        match &mut self.host {
            Some(h) => h
                .switch(&path)
                .map_err(|e| format!("`glow.pattern`: {e}"))?,
            None => {
                let (host, events) = PatternHost::start(&path, self.host_config);
                self.host = Some(host);
                self.absorb(events);
            }
        }
        self.live.clear();
        Ok(())
    }

    /// Pattern upkeep before the water steps: reloads, transitions, the derived fields the
    /// parameters need.
    pub fn prepare(&mut self, water: &mut Water, time: f64) {
        if let Some(h) = &mut self.host {
            let events = h.update(time);
            self.params = h.params();
            for c in &self.live {
                // (Each was checked when it arrived.)
                let _ = c.apply(&mut self.params);
            }
            self.absorb(events);
        }
        if self.shear_requested != Some(self.params.shear) {
            water.request_derived(self.derived());
            self.shear_requested = Some(self.params.shear);
        }
    }

    /// One frame of `dt` seconds at simulation time `time` (after the water stepped), under
    /// this frame's `touches` from every producer. The glow evaluates at most
    /// [`MAX_TOUCHES`]: camera touches first, then props', then scripted ones
    /// ([`TouchSource::priority`](noctiluca_signals::TouchSource::priority)), each source's
    /// in the order they were written.
    pub fn update(&mut self, water: &Water, touches: &[Touch], time: f64, dt: f32) {
        debug_assert_eq!(water.len(), self.n, "the glow is built for this water");
        select_touches(touches, &mut self.touches);
        self.spheres.clear();
        self.spheres
            .extend(self.touches.iter().map(|t| TouchSphere {
                center: t.center,
                radius: t.radius,
                strength: t.strength,
            }));
        if self.n == 0 {
            return;
        }
        let mut u = GlowUniform::new(&self.params, self.n, self.spheres.len(), time, dt);
        u.time.w = self.stats_threshold.unwrap_or(0.0);
        let wants_hook = self.host.as_ref().is_some_and(|h| h.wants_frame());
        match (&mut self.backend, water.particles()) {
            (
                Backend::Cpu {
                    state,
                    emission,
                    by_id,
                    slot_of,
                },
                ParticleData::Cpu {
                    positions,
                    ids,
                    shear_rate,
                    ..
                },
            ) => {
                // Shear is empty until the solver has computed it once.
                let shear = |k: usize| shear_rate.get(k).copied().unwrap_or(0.0);
                // By id (the state's order), reading each particle's slot; then gathered
                // into slot order for the renderer.
                for (k, &id) in ids.iter().enumerate() {
                    slot_of[id as usize] = k as u32;
                }
                let slot_of = &*slot_of;
                let touches = &self.spheres;
                by_id
                    .par_iter_mut()
                    .zip(state.par_iter_mut())
                    .enumerate()
                    .for_each(|(id, (e, st))| {
                        let k = slot_of[id] as usize;
                        let s = model::stimulus(&u, positions[k].truncate(), shear(k), touches);
                        model::step(st, &u, s);
                        *e = model::emission(&u, id as u32, model::level(st, &u)).extend(1.0);
                    });
                emission
                    .par_iter_mut()
                    .zip(ids.par_iter())
                    .for_each(|(e, &id)| *e = by_id[id as usize]);
            }
            (
                Backend::Gpu(g),
                ParticleData::Gpu {
                    positions,
                    ids,
                    aux,
                    ..
                },
            ) => {
                let wb = WaterBuffers {
                    ids: ids.clone(),
                    positions: positions.clone(),
                    aux: aux.clone(),
                };
                g.update(&u, &self.spheres, &wb);
                if self.stats_threshold.is_some() {
                    g.reduce_levels(&wb);
                }
            }
            _ => return,
        }
        if wants_hook {
            let touches = std::mem::take(&mut self.touches);
            self.run_hook(water, &touches, &u, time, dt);
            self.touches = touches;
        }
    }

    fn run_hook(&mut self, water: &Water, touches: &[Touch], u: &GlowUniform, time: f64, dt: f32) {
        let n = self.n;
        self.arrays.resize(n);
        // Per-id state for Python (ids are stable; slots are not). The CPU backend's data
        // is read in place; the GPU's comes back in one submission and one wait.
        let gpu_copy: (Vec<FlashState>, Vec<Vec4>, Vec<Vec4>, Vec<u32>);
        let (states, positions, velocities, ids): (&[FlashState], &[Vec4], &[Vec4], &[u32]) =
            match (&self.backend, water.particles()) {
                (
                    Backend::Cpu { state, .. },
                    ParticleData::Cpu {
                        positions,
                        velocities,
                        ids,
                        ..
                    },
                ) => (state, positions, velocities, ids),
                (
                    Backend::Gpu(g),
                    ParticleData::Gpu {
                        positions,
                        velocities,
                        ids,
                        ..
                    },
                ) => {
                    let nb = n as u64;
                    let r = g.context().read_buffers(&[
                        (g.state_buffer(), nb * 32),
                        (positions, nb * 16),
                        (velocities, nb * 16),
                        (ids, nb * 4),
                    ]);
                    // (Byte vectors carry no alignment guarantee: copy, don't cast in place.)
                    gpu_copy = (
                        bytemuck::pod_collect_to_vec(&r[0]),
                        bytemuck::pod_collect_to_vec(&r[1]),
                        bytemuck::pod_collect_to_vec(&r[2]),
                        bytemuck::pod_collect_to_vec(&r[3]),
                    );
                    (&gpu_copy.0, &gpu_copy.1, &gpu_copy.2, &gpu_copy.3)
                }
                _ => return,
            };
        self.touch_events.clear();
        self.touch_events.extend(touches.iter().map(|t| TouchEvent {
            position: t.center.to_array(),
            radius: t.radius,
            strength: t.strength,
            source: t.source.as_str(),
            time,
        }));
        let host = self.host.as_mut().expect("hook implies a host");
        let mut u = *u;
        // A hook that fails hands the frame to the pattern kept in its place, whose hook
        // (if it has one) runs in the same frame: the failed pattern's colours are never
        // shown, not even for the frame it failed in.
        let mut apply = false;
        for _attempt in 0..2 {
            let a = &mut self.arrays;
            a.resize(n);
            for (k, &id) in ids.iter().enumerate() {
                let i = id as usize;
                a.position[3 * i..3 * i + 3].copy_from_slice(&positions[k].truncate().to_array());
                a.velocity[3 * i..3 * i + 3].copy_from_slice(&velocities[k].truncate().to_array());
            }
            declarative_colours(states, &u, a);
            match host.run_frame(time, dt, a, &self.touch_events) {
                HookOutcome::Ran => {
                    apply = true;
                    break;
                }
                HookOutcome::Fault(e) => {
                    self.faults += 1;
                    self.unreported
                        .push(format!("{e}\n(keeping {})", host.kept()));
                    self.last_fault = Some(e);
                    self.params = host.params();
                    let w = u.time.w;
                    u = GlowUniform::new(&self.params, n, u.counts[1] as usize, time, dt);
                    u.time.w = w;
                    if !host.wants_frame() {
                        // The kept pattern's declarative colours replace this frame's.
                        declarative_colours(states, &u, &mut self.arrays);
                        apply = true;
                        break;
                    }
                }
                HookOutcome::None | HookOutcome::Skipped => break,
            }
        }
        if !apply {
            return;
        }
        self.colours.clear();
        self.colours.extend(
            self.arrays
                .color
                .chunks_exact(3)
                .map(|c| Vec3::from_slice(c).extend(1.0)),
        );
        match &mut self.backend {
            Backend::Cpu {
                emission, slot_of, ..
            } => {
                for (id, c) in self.colours.iter().enumerate() {
                    emission[slot_of[id] as usize] = *c;
                }
            }
            Backend::Gpu(g) => {
                if let ParticleData::Gpu {
                    positions,
                    ids,
                    aux,
                    ..
                } = water.particles()
                {
                    let wb = WaterBuffers {
                        ids: ids.clone(),
                        positions: positions.clone(),
                        aux: aux.clone(),
                    };
                    g.apply_hook_colours(&self.colours, &wb);
                }
            }
        }
    }
}

/// The light levels, budgets and declarative colours of `u` for every particle id, as a
/// hook receives them (`arrays` sized for `states`).
fn declarative_colours(states: &[FlashState], u: &GlowUniform, a: &mut FrameArrays) {
    // A hook stuck past its budget keeps the arrays it was lent: these are then new.
    a.resize(states.len());
    for (i, s) in states.iter().enumerate() {
        let l = model::level(s, u);
        a.light[i] = l;
        a.budget[i] = s.budget();
        let c = model::emission(u, i as u32, l);
        a.color[3 * i..3 * i + 3].copy_from_slice(&c.to_array());
    }
}

/// The switches of the glow model (its numbers are the [`PARAMS`] table).
const SWITCH_KEYS: &[Key<GlowParams>] = &[
    key!(bool "shear" => shear, "", "flashes where the flow shears"),
    key!(bool "touch" => touch, "", "flashes where a hand or a prop touches"),
];

/// A `[[glow.ramp]]` stop as the scene writes it.
struct StopKeys {
    level: f32,
    colour: String,
}

impl Default for StopKeys {
    fn default() -> Self {
        StopKeys {
            level: 0.0,
            colour: "#000000".into(),
        }
    }
}

const STOP_KEYS: &[Key<StopKeys>] = &[
    key!(f32 "level" => level, Bounds::between(0.0, 1.0), "", "the light level of this stop"),
    key!(string "colour" => colour, "", "its colour, \"#rrggbb\""),
];

/// The pattern host's keys.
struct HostKeys {
    hook_budget_ms: f32,
}

impl From<&HostConfig> for HostKeys {
    fn from(c: &HostConfig) -> Self {
        HostKeys {
            hook_budget_ms: c.hook_budget.as_secs_f32() * 1e3,
        }
    }
}

const HOST_KEYS: &[Key<HostKeys>] = &[
    key!(f32 "hook_budget_ms" => hook_budget_ms, Bounds::above_to(0.0, 10_000.0), "ms", "longest a frame waits for the pattern's hooks; an overrun is interrupted"),
];

/// The glow effect.
pub struct GlowPlugin {
    pub config: GlowConfig,
}

impl Effect for GlowPlugin {
    const NAME: &'static str = "glow";
    const SUMMARY: &'static str =
        "bioluminescence: particles flash where the flow shears or a hand touches; Python patterns";
    const REQUIRES: &'static [&'static str] = &["water"];

    /// The numeric keys are the parameter table the Python API shares ([`PARAMS`]).
    fn keys() -> Vec<KeyDoc> {
        let mut rows: Vec<KeyDoc> = PARAMS
            .iter()
            .map(|s| KeyDoc {
                key: s.name.to_string(),
                field: format!("params.{}", s.name),
                unit: s.unit.to_string(),
                default: format!("{}", s.default),
                // (Through the f32's shortest decimal: 1e-4, not 0.0000999999974…)
                expects: Bounds {
                    min: Some((f64_of(s.min), s.min_inclusive)),
                    max: Some((f64_of(s.max), true)),
                }
                .describe(),
                doc: s.doc.to_string(),
            })
            .collect();
        rows.extend(schema::doc_rows(SWITCH_KEYS, &GlowParams::default()));
        rows.push(KeyDoc::other(
            "colour",
            "\"#rrggbb\"",
            "one colour for every level",
        ));
        rows.push(KeyDoc::other(
            "ramp",
            "`[[glow.ramp]]` tables, 1 to 8, keys below",
            "colour by light level (default: Noctiluca's blue)",
        ));
        rows.extend(schema::doc_rows_in("ramp", STOP_KEYS, &StopKeys::default()));
        rows.push(KeyDoc::other(
            "pattern",
            "a path (relative: to the scene file's folder)",
            "a Python pattern file; replaces the keys above while it runs",
        ));
        rows.extend(schema::doc_rows(
            HOST_KEYS,
            &HostKeys::from(&HostConfig::default()),
        ));
        rows
    }

    fn from_scene(scene: &SceneCommon, r: &SectionReader) -> Self {
        let mut params = GlowParams::default();
        for s in PARAMS {
            let v = r.f32(s.name, s.default, Bounds::ANY);
            if let Err(e) = s.set(&mut params, v as f64) {
                r.error(s.name, e);
            }
        }
        r.read_keys(SWITCH_KEYS, &mut params);
        if r.contains("colour") {
            let c = r.string("colour", "");
            match parse_hex_colour(&c) {
                Ok(rgb) => params.ramp = Ramp::solid(rgb),
                Err(e) => r.error("colour", e),
            }
        }
        let stops = r.tables("ramp");
        if !stops.is_empty() {
            let mut v = Vec::new();
            for s in &stops {
                let mut stop = StopKeys::default();
                s.read_keys(STOP_KEYS, &mut stop);
                match parse_hex_colour(&stop.colour) {
                    Ok(rgb) => v.push((stop.level, rgb)),
                    Err(e) => s.error("colour", e),
                }
                s.finish();
            }
            match Ramp::new(v) {
                Ok(ramp) => params.ramp = ramp,
                Err(e) => r.error("ramp", e),
            }
        }
        let pattern = if r.contains("pattern") {
            let p = scene.info.resolve(r.string("pattern", ""));
            if !p.is_file() {
                r.error(
                    "pattern",
                    format!(
                        "pattern file {} not found (a path relative to the scene file's folder)",
                        p.display()
                    ),
                );
            }
            Some(p)
        } else {
            None
        };
        let d = HostConfig::default();
        let mut host_keys = HostKeys::from(&d);
        r.read_keys(HOST_KEYS, &mut host_keys);
        let host = HostConfig {
            hook_budget: Duration::from_secs_f32(host_keys.hook_budget_ms / 1e3),
            ..d
        };
        GlowPlugin {
            config: GlowConfig {
                params,
                pattern,
                host,
            },
        }
    }

    /// Runs the pattern file as the installation would (starting Python only here).
    fn preflight(&self) -> Vec<String> {
        let Some(path) = &self.config.pattern else {
            return Vec::new();
        };
        if !path.is_file() {
            return Vec::new(); // already a scene error
        }
        let (_host, events) = PatternHost::start(path, self.config.host);
        events
            .into_iter()
            .filter_map(|e| match e {
                HostEvent::Fault { error, .. } => Some(format!("`glow.pattern`: {error}")),
                HostEvent::Activated(_) => None,
            })
            .collect()
    }
}

impl Plugin for GlowPlugin {
    fn build(&self, app: &mut App) {
        noctiluca_signals::register(app);
        app.world_mut()
            .resource_mut::<LiveKeys>()
            .add("glow", live_keys());
        app.add_systems(
            Frame,
            (
                set_live
                    .before(prepare_glow)
                    .before(EngineSet::Steps)
                    .in_set(Phase::Simulate),
                prepare_glow
                    .before(EngineSet::Steps)
                    .in_set(Phase::Simulate),
                update_glow.in_set(GlowSet::Update).in_set(Phase::Effects),
            ),
        );
    }

    /// The glow is sized to the water, which exists from the water's `finish` on (it runs
    /// first: the water is a required effect, so its plugin was added first).
    fn finish(&self, app: &mut App) {
        let Some(water) = app.world().get_resource::<Water>() else {
            // The water failed to start and said so.
            return;
        };
        match Glow::new(&self.config, water) {
            Ok(glow) => {
                app.insert_resource(glow);
            }
            Err(e) => startup_error(app, format!("glow: {e}")),
        }
    }
}

/// Live changes of the `[glow]` section.
fn set_live(
    mut changes: MessageReader<SetParameter>,
    mut outcomes: MessageWriter<ParameterOutcome>,
    glow: Option<ResMut<Glow>>,
    info: Res<noctiluca_engine::scene::SceneInfo>,
) {
    let Some(mut glow) = glow else {
        return;
    };
    for c in changes.read().filter(|c| c.section == "glow") {
        let folder = info
            .path
            .parent()
            .map(Path::to_path_buf)
            .unwrap_or_default();
        let r = glow.set_live(&c.key, &c.value, &folder);
        outcomes.write(c.outcome(r));
    }
}

fn prepare_glow(mut glow: ResMut<Glow>, mut water: ResMut<Water>, clock: Res<SimClock>) {
    glow.prepare(&mut water, clock.sim_time);
}

fn update_glow(
    mut glow: ResMut<Glow>,
    water: Res<Water>,
    mut touches: MessageReader<Touch>,
    mut scratch: Local<Vec<Touch>>,
    mut light: ResMut<ParticleLight>,
    clock: Res<SimClock>,
    mut diag: ResMut<Diagnostics>,
) {
    let dt = clock.frame_dt() as f32;
    let t0 = Instant::now();
    scratch.clear();
    scratch.extend(touches.read().copied());
    light.begin_frame();
    glow.want_stats(light.stats_wanted());
    glow.update(&water, &scratch, clock.sim_time, dt);
    glow.publish(&mut light);
    diag.record("glow.update_ms", t0.elapsed().as_secs_f64() * 1e3);
    if !glow.unreported.is_empty() {
        for e in std::mem::take(&mut glow.unreported) {
            diag.report_error(format!("glow pattern: {e}"));
        }
        diag.record("glow.faults", glow.faults as f64);
    }
    let pattern = match (glow.pattern(), glow.last_fault()) {
        (Some(p), fault) => format!(
            "{} ({}){}",
            p.name,
            p.path.display(),
            if fault.is_some() {
                "   faults: see last error"
            } else {
                ""
            }
        ),
        (None, _) => "scene parameters".to_string(),
    };
    if diag.status.get("pattern") != Some(&pattern) {
        diag.set_status("pattern", pattern);
    }
}

/// The touches the glow evaluates: at most [`MAX_TOUCHES`] (its GPU array), by source
/// priority, each source's in the order they were written (a stable sort).
fn select_touches(all: &[Touch], out: &mut Vec<Touch>) {
    out.clear();
    out.extend_from_slice(all);
    out.sort_by_key(|t| t.source.priority());
    out.truncate(MAX_TOUCHES);
}

fn f64_of(x: f32) -> f64 {
    x.to_string().parse().unwrap_or(x as f64)
}

#[cfg(test)]
mod tests {
    use super::*;
    use noctiluca_signals::TouchSource;

    fn touch(x: f32, source: TouchSource) -> Touch {
        Touch {
            center: Vec3::new(x, 0.0, 0.0),
            radius: 0.1,
            strength: 1.0,
            source,
        }
    }

    #[test]
    fn a_hand_is_kept_when_props_fill_the_touch_limit() {
        let mut all: Vec<Touch> = (0..MAX_TOUCHES + 10)
            .map(|i| touch(i as f32, TouchSource::Prop))
            .collect();
        all.push(touch(-1.0, TouchSource::Camera));
        let mut out = Vec::new();
        select_touches(&all, &mut out);
        assert_eq!(out.len(), MAX_TOUCHES);
        assert_eq!(out[0], touch(-1.0, TouchSource::Camera));
        // The props that fit keep the order they were written in.
        assert!(
            out[1..]
                .iter()
                .enumerate()
                .all(|(i, t)| t.center.x == i as f32)
        );
    }
}
