//! Scenes (TOML): the common part the engine reads, and each effect's own section.
//!
//! ```toml
//! name = "Dark tank"
//! effects = ["water", "render"]
//! [tank]
//! min = [0.0, 0.0, 0.0]
//! max = [2.0, 1.5, 0.5]
//! [clock]
//! fixed_dt = 0.016666
//! [water]          # read by the plugin of the `water` effect
//! ```

mod error;
mod reader;
pub mod schema;
mod source;
mod value;

pub use error::{SceneError, SceneErrors};
pub use reader::{Bounds, ErrorSink, MAX_PARTICLES, ParticleBudget, SectionReader, did_you_mean};
pub use schema::{Key, KeyDoc};
pub use source::{SourceFile, Span};
pub use value::{Spanned, Table, Value};

use crate::clock::ClockSettings;
use crate::effect::EffectRegistry;
use bevy_ecs::resource::Resource;
use glam::Vec3;
use std::path::{Path, PathBuf};
use std::rc::Rc;

/// The tank, an axis-aligned box in metres, y up (shared by every plugin).
#[derive(Resource, Clone, Copy, Debug, PartialEq)]
pub struct Tank {
    pub min: Vec3,
    pub max: Vec3,
}

impl Tank {
    pub fn new(min: Vec3, max: Vec3) -> Self {
        Tank { min, max }
    }
    pub fn size(&self) -> Vec3 {
        self.max - self.min
    }
    pub fn center(&self) -> Vec3 {
        (self.min + self.max) * 0.5
    }
    pub fn contains(&self, p: Vec3) -> bool {
        p.cmpge(self.min).all() && p.cmple(self.max).all()
    }
}

impl Default for Tank {
    fn default() -> Self {
        Tank::new(Vec3::ZERO, Vec3::new(2.0, 1.5, 0.5))
    }
}

/// Where and how big the output frames are, and how a window takes the display.
#[derive(Resource, Clone, Debug, PartialEq)]
pub struct OutputSettings {
    pub width: u32,
    pub height: u32,
    /// The monitor a window goes fullscreen on, as the system names it (`""`: none named).
    pub monitor: String,
    /// Hide the mouse cursor over the window.
    pub hide_cursor: bool,
    /// Keep the display from blanking (the screen saver and power saving) while running.
    pub keep_awake: bool,
}

impl Default for OutputSettings {
    fn default() -> Self {
        OutputSettings {
            width: 640,
            height: 360,
            monitor: String::new(),
            hide_cursor: false,
            keep_awake: true,
        }
    }
}

/// What the engine knows of the running scene.
#[derive(Resource, Clone, Debug, Default)]
pub struct SceneInfo {
    pub name: String,
    pub path: PathBuf,
    pub effects: Vec<String>,
}

impl SceneInfo {
    /// A path the scene names (a mesh, a pattern, a recording): relative ones are relative to
    /// the scene file's folder.
    pub fn resolve(&self, path: impl AsRef<Path>) -> PathBuf {
        let path = path.as_ref();
        if path.is_absolute() {
            path.to_path_buf()
        } else {
            self.path
                .parent()
                .map(|d| d.join(path))
                .unwrap_or_else(|| path.to_path_buf())
        }
    }
}

/// The part of a scene every plugin may read.
#[derive(Clone, Debug)]
pub struct SceneCommon {
    pub info: SceneInfo,
    pub tank: Tank,
    pub clock: ClockSettings,
    pub output: OutputSettings,
    pub hours: crate::hours::OpeningHours,
}

/// The scene's top-level keys (`effects` is read in code: it names the sections that follow).
const TOP_KEYS: &[Key<SceneInfo>] =
    &[crate::key!(string "name" => name, "", "shown in the window title")];

/// The largest tank coordinate (m): a bound a typo in millimetres (or 1e39, infinite in
/// f32) stops at, well inside f32's exact range. What a tank implies (particles, grids) is
/// bounded by the effects that fill it.
pub const MAX_COORDINATE: f64 = 1000.0;

const TANK_KEYS: &[Key<Tank>] = &[
    crate::key!(vec3 "min" => min, Bounds::between(-MAX_COORDINATE, MAX_COORDINATE), "m", "the tank box's lower corner (y up)"),
    crate::key!(vec3 "max" => max, Bounds::between(-MAX_COORDINATE, MAX_COORDINATE), "m", "its upper corner, above `min` on every axis"),
];

const OUTPUT_KEYS: &[Key<OutputSettings>] = &[
    crate::key!(u32 "width" => width, 16..=8192, "px", "frame width (a window's initial size)"),
    crate::key!(u32 "height" => height, 16..=8192, "px", "frame height"),
    crate::key!(string "monitor" => monitor, "", "a window opens fullscreen on this monitor (its name, e.g. `HDMI-1`; the window's log lists them); unknown: the primary"),
    crate::key!(bool "hide_cursor" => hide_cursor, "", "hide the mouse cursor over the window"),
    crate::key!(bool "keep_awake" => keep_awake, "", "keep the display from blanking while a window runs (X11: screen saver and DPMS)"),
];

/// The sections the engine reads, documented as the effects' are: `(section, rows)`, the
/// top level as section `""`.
pub fn common_keys() -> Vec<(&'static str, Vec<KeyDoc>)> {
    let info = SceneInfo {
        name: "untitled".into(),
        ..Default::default()
    };
    let mut top = schema::doc_rows(TOP_KEYS, &info);
    top.push(KeyDoc::other(
        "effects",
        "a list of effect names",
        "the effects to run; an effect's prerequisites must be listed too",
    ));
    vec![
        ("", top),
        ("tank", schema::doc_rows(TANK_KEYS, &Tank::default())),
        (
            "clock",
            schema::doc_rows(crate::clock::CLOCK_KEYS, &ClockSettings::default()),
        ),
        (
            "output",
            schema::doc_rows(OUTPUT_KEYS, &OutputSettings::default()),
        ),
        (
            "hours",
            vec![
                KeyDoc::other(
                    "open",
                    "a list of \"HH:MM-HH:MM\" (or HH:MM:SS)",
                    "the opening hours, local time (none: always open); a period past midnight belongs to the day it opens on",
                ),
                KeyDoc::other(
                    "days",
                    "a list of mon … sun",
                    "the days it opens (none: every day)",
                ),
                KeyDoc {
                    unit: "Hz".into(),
                    default: "1".into(),
                    ..KeyDoc::other(
                        "closed_fps",
                        "a number in [0.1, 30]",
                        "frames a second while closed (dark: only the watchdog and the health report go on)",
                    )
                },
            ],
        ),
    ]
}

/// A validated scene: the common part and the configured plugins of its effects,
/// ready to be built into an [`App`]. Nothing is allocated for an effect until then.
pub struct ScenePlan {
    pub common: SceneCommon,
    /// Effect name and its plugin, prerequisites first.
    pub(crate) plugins: Vec<(&'static str, Box<dyn crate::effect::PlannedEffect>)>,
    /// Settings that run but are known to be unstable or inaccurate (logged at load).
    pub warnings: Vec<SceneError>,
}

impl std::fmt::Debug for ScenePlan {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ScenePlan")
            .field("common", &self.common)
            .field(
                "plugins",
                &self.plugins.iter().map(|(n, _)| *n).collect::<Vec<_>>(),
            )
            .finish()
    }
}

impl ScenePlan {
    /// Reads and validates a scene file; all errors of the file come back at once.
    pub fn load(path: &Path, registry: &EffectRegistry) -> Result<ScenePlan, SceneErrors> {
        Self::parse(Self::read(path)?, registry)
    }

    /// Reads a scene file (within the size limit) for [`ScenePlan::parse`]; the
    /// installation keeps it to build the same scene again after a lost GPU device.
    pub fn read(path: &Path) -> Result<SourceFile, SceneErrors> {
        SourceFile::read(path).map_err(|e| {
            SceneErrors(vec![SceneError {
                file: path.to_path_buf(),
                line: 0,
                column: 0,
                field: String::new(),
                message: format!("cannot read the scene file: {e}"),
            }])
        })
    }

    /// Validates scene text (`path` only names it in messages).
    pub fn parse(source: SourceFile, registry: &EffectRegistry) -> Result<ScenePlan, SceneErrors> {
        let source = Rc::new(source);
        let sink = ErrorSink::new(source.clone());
        let (root, syntax) = value::parse(&source.text);
        for e in &syntax {
            sink.error(e.span, "", format!("TOML syntax error: {}", e.message));
        }
        let span = Span {
            start: 0,
            end: source.text.len(),
        };
        let top = SectionReader::new(sink.clone(), "", root, span);

        let mut info = SceneInfo {
            name: "untitled".into(),
            path: source.path.clone(),
            effects: Vec::new(),
        };
        top.read_keys(TOP_KEYS, &mut info);
        let tank_r = top.table("tank");
        let mut tank = Tank::default();
        tank_r.read_keys(TANK_KEYS, &mut tank);
        if !(tank.max.cmpgt(tank.min).all()) {
            tank_r.error(
                "max",
                format!(
                    "tank max {} must be greater than min {} on every axis",
                    tank.max, tank.min
                ),
            );
        }
        tank_r.finish();
        let clock = ClockSettings::read(&top.table("clock"));
        let out_r = top.table("output");
        let mut output = OutputSettings::default();
        out_r.read_keys(OUTPUT_KEYS, &mut output);
        out_r.finish();
        let hours_r = top.table("hours");
        let hours = crate::hours::OpeningHours::read(&hours_r);
        hours_r.finish();

        // Effects: known names, no duplicates, prerequisites present.
        let requested = top.string_list("effects");
        let mut effects: Vec<&'static str> = Vec::new();
        for (i, e) in requested.iter().enumerate() {
            let field = format!("effects[{i}]");
            match registry.get(&e.value) {
                None => {
                    let hint = did_you_mean(&e.value, registry.names());
                    sink.error(
                        e.span,
                        &field,
                        format!(
                            "unknown effect \"{}\": expected one of {}{hint}",
                            e.value,
                            {
                                let mut names: Vec<_> = registry.names().collect();
                                names.sort_unstable();
                                names.join(", ")
                            }
                        ),
                    );
                }
                Some(spec) if effects.contains(&spec.name) => sink.error(
                    e.span,
                    &field,
                    format!("effect \"{}\" is listed twice", e.value),
                ),
                Some(spec) => effects.push(spec.name),
            }
        }
        for e in &requested {
            let Some(spec) = registry.get(&e.value) else {
                continue;
            };
            for req in spec.requires {
                if !effects.contains(req) {
                    sink.error(
                        e.span,
                        "effects",
                        format!(
                            "effect \"{}\" needs effect \"{req}\": add \"{req}\" to `effects`",
                            spec.name
                        ),
                    );
                }
            }
        }

        info.effects = effects.iter().map(|s| s.to_string()).collect();
        let common = SceneCommon {
            info,
            tank,
            clock,
            output,
            hours,
        };

        // Each requested effect reads its own section, prerequisites first.
        let mut plugins = Vec::new();
        for spec in registry.in_dependency_order(&effects) {
            let section = top.table(spec.name);
            let add = (spec.configure)(&common, &section);
            section.finish();
            plugins.push((spec.name, add));
        }
        // Sections of known effects that the scene does not ask for are allowed (an
        // artist can switch an effect off by removing it from `effects`), but said.
        for name in registry.names() {
            if !effects.contains(&name) && top.contains(name) {
                tracing::info!(
                    "{}: section [{name}] is ignored: \"{name}\" is not in `effects`",
                    source.path.display()
                );
            }
        }
        top.finish();

        let errors = sink.take();
        let warnings = sink.take_warnings();
        if errors.is_empty() {
            for w in &warnings {
                tracing::warn!("{w}");
            }
            Ok(ScenePlan {
                common,
                plugins,
                warnings,
            })
        } else {
            Err(SceneErrors(errors))
        }
    }

    pub fn effects(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.plugins.iter().map(|(n, _)| *n)
    }

    /// Every effect's [`Effect::preflight`](crate::effect::Effect::preflight) problems, as
    /// `(effect, message)`.
    pub fn preflight(&self) -> Vec<(&'static str, String)> {
        self.plugins
            .iter()
            .flat_map(|(n, p)| p.preflight().into_iter().map(move |m| (*n, m)))
            .collect()
    }
}

/// Checks an OSC address prefix (a scene's `prefix` key: sound, control): starts with
/// `/`, does not end with one, no spaces or pattern characters.
pub fn check_osc_prefix(p: &str) -> Result<(), String> {
    if !p.starts_with('/') || p.len() < 2 {
        return Err(format!(
            "prefix {p:?}: an OSC address starts with '/' (e.g. \"/noctiluca\")"
        ));
    }
    if let Some(c) = p
        .chars()
        .find(|c| c.is_whitespace() || "#*,?[]{}".contains(*c) || c.is_control())
    {
        return Err(format!(
            "prefix {p:?}: the character {c:?} is not allowed in an OSC address"
        ));
    }
    if p.ends_with('/') {
        return Err(format!("prefix {p:?}: must not end with '/'"));
    }
    Ok(())
}
