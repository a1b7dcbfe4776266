//! Effects: what a scene can ask for, and the plugin that provides each.
//!
//! The engine knows no plugin. The installation registers the effects it ships
//! ([`EffectRegistry::register`]); a scene names the ones it wants, and only their
//! plugins are built ("simulate only the effects a scene calls for").

use crate::scene::{KeyDoc, SceneCommon, SectionReader};
use bevy_app::{App, Plugin};

/// A plugin that a scene can ask for by name.
pub trait Effect: Plugin + Sized {
    /// The name in a scene's `effects` list, and of its section.
    const NAME: &'static str;
    /// One line for `noctiluca effects` and error messages.
    const SUMMARY: &'static str;
    /// Effects that must also be listed (their plugins are added first).
    const REQUIRES: &'static [&'static str] = &[];

    /// Reads this effect's section. Record problems on `section` and return
    /// defaults: the scene is rejected as a whole if any error was recorded.
    fn from_scene(scene: &SceneCommon, section: &SectionReader) -> Self;

    /// The keys of this effect's section, from its schema table (`noctiluca effects
    /// --keys`, the README's key tables).
    fn keys() -> Vec<KeyDoc> {
        Vec::new()
    }

    /// Checks that need more than the scene file (a pattern file that has to run, say),
    /// each a message naming what and where. `noctiluca check` runs them; building a scene
    /// does not (a fault there is reported and survived at run time).
    fn preflight(&self) -> Vec<String> {
        Vec::new()
    }
}

/// An effect read from a scene, not yet added to an app.
pub(crate) trait PlannedEffect {
    fn preflight(&self) -> Vec<String>;
    fn add_to(self: Box<Self>, app: &mut App);
}

impl<E: Effect> PlannedEffect for E {
    fn preflight(&self) -> Vec<String> {
        Effect::preflight(self)
    }
    fn add_to(self: Box<Self>, app: &mut App) {
        app.add_plugins(*self);
    }
}

type Configure = fn(&SceneCommon, &SectionReader) -> Box<dyn PlannedEffect>;

pub struct EffectSpec {
    pub name: &'static str,
    pub summary: &'static str,
    pub requires: &'static [&'static str],
    /// The section's keys, documented.
    pub keys: fn() -> Vec<KeyDoc>,
    pub(crate) configure: Configure,
}

impl EffectSpec {
    pub fn of<E: Effect>() -> Self {
        EffectSpec {
            name: E::NAME,
            summary: E::SUMMARY,
            requires: E::REQUIRES,
            keys: E::keys,
            configure: |scene, section| Box::new(E::from_scene(scene, section)),
        }
    }
}

#[derive(Default)]
pub struct EffectRegistry {
    specs: Vec<EffectSpec>,
}

impl EffectRegistry {
    pub fn new() -> Self {
        Self::default()
    }

    pub fn register<E: Effect>(&mut self) -> &mut Self {
        assert!(
            self.get(E::NAME).is_none(),
            "effect `{}` registered twice",
            E::NAME
        );
        self.specs.push(EffectSpec::of::<E>());
        self
    }

    pub fn get(&self, name: &str) -> Option<&EffectSpec> {
        self.specs.iter().find(|s| s.name == name)
    }

    pub fn names(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.specs.iter().map(|s| s.name)
    }

    pub fn specs(&self) -> &[EffectSpec] {
        &self.specs
    }

    /// The specs of `names`, each after the effects it requires.
    pub(crate) fn in_dependency_order(&self, names: &[&'static str]) -> Vec<&EffectSpec> {
        let mut out: Vec<&EffectSpec> = Vec::new();
        fn visit<'a>(
            reg: &'a EffectRegistry,
            name: &str,
            out: &mut Vec<&'a EffectSpec>,
            depth: usize,
        ) {
            let Some(spec) = reg.get(name) else { return };
            if depth > reg.specs.len() || out.iter().any(|s| s.name == spec.name) {
                return;
            }
            for r in spec.requires {
                visit(reg, r, out, depth + 1);
            }
            if !out.iter().any(|s| s.name == spec.name) {
                out.push(spec);
            }
        }
        for n in names {
            visit(self, n, &mut out, 0);
        }
        out.retain(|s| names.contains(&s.name));
        out
    }
}
