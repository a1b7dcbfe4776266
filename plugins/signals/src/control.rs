//! Live control: a change of one scene key while the installation runs, from any producer
//! (the OSC control surface, a script), applied by the plugin that owns the section with
//! the same rules as the scene file ([`noctiluca_engine::scene::schema::set_live`]).
use std::collections::BTreeMap;

use bevy_ecs::prelude::*;

/// "Set `section.key` to `value`", `value` a TOML literal as the scene file would write it
/// (`0.5`, `"#2060ff"`, `[0.0, -9.81, 0.0]`).
#[derive(Message, Clone, Debug, PartialEq)]
pub struct SetParameter {
    pub section: String,
    pub key: String,
    pub value: String,
}

/// What became of a [`SetParameter`], written by the section's owner (or by the producer
/// when no plugin lets that key change).
#[derive(Message, Clone, Debug, PartialEq)]
pub struct ParameterOutcome {
    pub section: String,
    pub key: String,
    pub value: String,
    /// `Err`: why it was refused (the value, what is allowed); nothing changed.
    pub result: Result<(), String>,
}

/// The keys each plugin lets change live, declared by the owners when they are built, so
/// a producer refuses others at once and can list what may be set.
#[derive(Resource, Default, Debug, Clone)]
pub struct LiveKeys {
    by_section: BTreeMap<&'static str, Vec<&'static str>>,
}

impl LiveKeys {
    pub fn add(&mut self, section: &'static str, keys: impl IntoIterator<Item = &'static str>) {
        let v = self.by_section.entry(section).or_default();
        for k in keys {
            if !v.contains(&k) {
                v.push(k);
            }
        }
    }

    pub fn contains(&self, section: &str, key: &str) -> bool {
        self.by_section
            .get(section)
            .is_some_and(|v| v.contains(&key))
    }

    /// Every settable key as `section.key`.
    pub fn names(&self) -> Vec<String> {
        self.by_section
            .iter()
            .flat_map(|(s, ks)| ks.iter().map(move |k| format!("{s}.{k}")))
            .collect()
    }
}

impl SetParameter {
    /// The outcome of applying this change.
    pub fn outcome(&self, result: Result<(), String>) -> ParameterOutcome {
        ParameterOutcome {
            section: self.section.clone(),
            key: self.key.clone(),
            value: self.value.clone(),
            result,
        }
    }
}
