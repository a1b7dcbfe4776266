//! Schema tables: a scene section declared once.
//!
//! Each plugin lists the keys of its section as a table of [`Key`]s (made with the
//! [`key!`](crate::key) macro): the scene key, the config field it sets, its unit, its range
//! or options, and one line of documentation; the default is whatever the plugin's default
//! config holds. The same table
//! - reads the section ([`SectionReader::read_keys`]), with the reader's errors (file, line,
//!   column, key, value, what was expected);
//! - documents it: `noctiluca effects --keys` prints [`KeyDoc`] rows, and the README's key
//!   tables are that output.
//!
//! Only what one key cannot say alone (a block inside the tank, a threshold below another)
//! stays in the plugin's code.

use super::SectionReader;

/// One key of a section whose values land in a config of type `C`.
pub struct Key<C: 'static> {
    /// The key in the scene file.
    pub key: &'static str,
    /// The config field it sets (for readers of the code and of the docs).
    pub field: &'static str,
    pub unit: &'static str,
    pub doc: &'static str,
    /// What a value must be: "a number in [0, 1]", "one of \"cpu\", \"gpu\"".
    pub expects: fn() -> String,
    /// Reads the key (if present) into the config, recording errors on the reader.
    pub read: fn(&SectionReader, &mut C),
    /// The value in a config, as the scene file would write it.
    pub show: fn(&C) -> String,
}

impl<C> Key<C> {
    /// This key's documentation row, with the default from `defaults`.
    pub fn doc_row(&self, defaults: &C) -> KeyDoc {
        KeyDoc {
            key: self.key.to_string(),
            field: self.field.to_string(),
            unit: self.unit.to_string(),
            default: (self.show)(defaults),
            expects: (self.expects)(),
            doc: self.doc.to_string(),
        }
    }
}

/// Documentation rows of a whole table.
pub fn doc_rows<C>(keys: &[Key<C>], defaults: &C) -> Vec<KeyDoc> {
    keys.iter().map(|k| k.doc_row(defaults)).collect()
}

/// Documentation rows of a nested table's keys, named `table.key` (`block.min` for the
/// `min` of each `[[water.block]]`).
pub fn doc_rows_in<C>(table: &str, keys: &[Key<C>], defaults: &C) -> Vec<KeyDoc> {
    keys.iter()
        .map(|k| {
            let mut row = k.doc_row(defaults);
            row.key = format!("{table}.{}", row.key);
            row
        })
        .collect()
}

/// One documented key, for `noctiluca effects --keys` and the README.
#[derive(Clone, Debug, PartialEq)]
pub struct KeyDoc {
    pub key: String,
    pub field: String,
    pub unit: String,
    pub default: String,
    pub expects: String,
    pub doc: String,
}

impl KeyDoc {
    /// This row with a default that depends on the scene ("the tank's min"), said in words.
    pub fn default_in_words(mut self, words: &str) -> KeyDoc {
        self.default = words.to_string();
        self
    }

    /// A documentation row for a key read in code (a nested table, a list).
    pub fn other(key: &str, expects: &str, doc: &str) -> KeyDoc {
        KeyDoc {
            key: key.to_string(),
            field: String::new(),
            unit: String::new(),
            default: String::new(),
            expects: expects.to_string(),
            doc: doc.to_string(),
        }
    }
}

/// A Markdown table of `rows` (the README's key tables).
pub fn markdown_table(rows: &[KeyDoc]) -> String {
    let esc = |s: &str| s.replace('|', "\\|");
    let mut out = String::from("| key | unit | default | allowed | what it does |\n");
    out.push_str("| --- | --- | --- | --- | --- |\n");
    for r in rows {
        out.push_str(&format!(
            "| `{}` | {} | {} | {} | {} |\n",
            r.key,
            esc(&r.unit),
            if r.default.is_empty() {
                String::new()
            } else {
                format!("`{}`", esc(&r.default))
            },
            esc(&r.expects),
            esc(&r.doc),
        ));
    }
    out
}

impl SectionReader {
    /// Reads every key of `keys` that the section has into `config`; absent keys keep the
    /// config's value (its default).
    pub fn read_keys<C>(&self, keys: &[Key<C>], config: &mut C) {
        for k in keys {
            (k.read)(self, config);
        }
    }
}

/// A change of one key while the scene runs (a control surface, `[control]`): `value`, a
/// TOML literal as the scene file would write it (`0.5`, `"#2060ff"`, `[0, -9.81, 0]`), is
/// read with the key's own rules into a copy of `config`, which replaces `config` only if
/// it was valid. `section` names the section in the error (`glow`, `render`); `keys` is
/// its scene table and `live` the names in it that may change while the scene runs.
pub fn set_live<C: Clone>(
    section: &str,
    keys: &[Key<C>],
    live: &[&str],
    key: &str,
    value: &str,
    config: &mut C,
) -> Result<(), String> {
    let Some(k) = keys.iter().find(|k| k.key == key && live.contains(&k.key)) else {
        return Err(format!(
            "`{section}.{key}` cannot be set live{} (settable: {})",
            super::did_you_mean(key, live.iter().copied()),
            live.join(", ")
        ));
    };
    let (reader, sink) = live_reader(section, k.key, value)?;
    let mut copy = config.clone();
    (k.read)(&reader, &mut copy);
    live_result(&sink)?;
    *config = copy;
    Ok(())
}

/// A reader of one section holding only `key = value` (a TOML literal), for a live change
/// read with the same getters as the scene file; [`live_result`] then gives its error.
pub fn live_reader(
    section: &str,
    key: &str,
    value: &str,
) -> Result<(SectionReader, super::ErrorSink), String> {
    let text = format!("{key} = {value}");
    let (table, syntax) = super::value::parse(&text);
    if let Some(e) = syntax.first() {
        return Err(format!(
            "`{section}.{key}`: cannot read {value:?}: {}",
            e.message
        ));
    }
    let sink = super::ErrorSink::new(std::rc::Rc::new(super::SourceFile::new("<live>", text)));
    let reader = SectionReader::new(sink.clone(), section, table, super::Span::default());
    Ok((reader, sink))
}

/// The first error a [`live_reader`] recorded, as `` `field`: message ``.
pub fn live_result(sink: &super::ErrorSink) -> Result<(), String> {
    match sink.take().first() {
        Some(e) => Err(format!("`{}`: {}", e.field, e.message)),
        None => Ok(()),
    }
}

/// Names and values of a fixed set of choices, for [`key!`](crate::key)'s `choice` form.
pub fn choice_names<T>(options: &[(&str, T)]) -> String {
    let names: Vec<String> = options.iter().map(|(n, _)| format!("\"{n}\"")).collect();
    format!("one of {}", names.join(", "))
}

/// The name of `value` among `options`.
pub fn choice_name<T: PartialEq>(options: &[(&'static str, T)], value: &T) -> String {
    options
        .iter()
        .find(|(_, v)| v == value)
        .map(|(n, _)| format!("\"{n}\""))
        .unwrap_or_default()
}

/// One [`Key`] of a schema table:
///
/// ```ignore
/// key!(f32 "spacing" => params.spacing, Bounds::above_to(0.0, 1.0), "m", "particle spacing 2r"),
/// key!(f64 "fixed_dt" => fixed_dt, Bounds::above_to(0.0, 1.0), "s", "simulated seconds per step"),
/// key!(u32 "max_substeps" => params.max_substeps_per_frame, 1..=100_000, "", "substeps per frame at most"),
/// key!(usize "max_points" => limits.max_points, 1..=MAX, "", "points per frame at most"),
/// key!(bool "vsync" => vsync, "", "wait for the display"),
/// key!(vec3 "gravity" => params.gravity, Bounds::between(-1e3, 1e3), "m/s²", "gravity"),
/// key!(string "service" => service, "", "iceoryx2 service name"),
/// key!(choice "solver" => params.solver, SOLVERS, "", "the SPH solver"),
/// ```
#[macro_export]
macro_rules! key {
    (f32 $key:literal => $($f:ident).+, $bounds:expr, $unit:literal, $doc:literal) => {
        $crate::scene::schema::Key {
            key: $key,
            field: stringify!($($f).+),
            unit: $unit,
            doc: $doc,
            expects: || $bounds.describe(),
            read: |r, c| c.$($f).+ = r.f32($key, c.$($f).+, $bounds),
            show: |c| format!("{}", c.$($f).+),
        }
    };
    (f64 $key:literal => $($f:ident).+, $bounds:expr, $unit:literal, $doc:literal) => {
        $crate::scene::schema::Key {
            key: $key,
            field: stringify!($($f).+),
            unit: $unit,
            doc: $doc,
            expects: || $bounds.describe(),
            read: |r, c| c.$($f).+ = r.f64($key, c.$($f).+, $bounds),
            show: |c| format!("{}", c.$($f).+),
        }
    };
    (u32 $key:literal => $($f:ident).+, $lo:literal ..= $hi:expr, $unit:literal, $doc:literal) => {
        $crate::scene::schema::Key {
            key: $key,
            field: stringify!($($f).+),
            unit: $unit,
            doc: $doc,
            expects: || format!("an integer in [{}, {}]", $lo, $hi),
            read: |r, c| c.$($f).+ = r.u32($key, c.$($f).+, $lo, $hi as u32),
            show: |c| format!("{}", c.$($f).+),
        }
    };
    (usize $key:literal => $($f:ident).+, $lo:literal ..= $hi:expr, $unit:literal, $doc:literal) => {
        $crate::scene::schema::Key {
            key: $key,
            field: stringify!($($f).+),
            unit: $unit,
            doc: $doc,
            expects: || format!("an integer in [{}, {}]", $lo, $hi),
            read: |r, c| {
                c.$($f).+ = r.u32($key, c.$($f).+ as u32, $lo, $hi as u32) as usize
            },
            show: |c| format!("{}", c.$($f).+),
        }
    };
    (bool $key:literal => $($f:ident).+, $unit:literal, $doc:literal) => {
        $crate::scene::schema::Key {
            key: $key,
            field: stringify!($($f).+),
            unit: $unit,
            doc: $doc,
            expects: || "true or false".to_string(),
            read: |r, c| c.$($f).+ = r.bool($key, c.$($f).+),
            show: |c| format!("{}", c.$($f).+),
        }
    };
    (vec3 $key:literal => $($f:ident).+, $bounds:expr, $unit:literal, $doc:literal) => {
        $crate::scene::schema::Key {
            key: $key,
            field: stringify!($($f).+),
            unit: $unit,
            doc: $doc,
            expects: || format!("[x, y, z], each {}", $bounds.describe()),
            read: |r, c| c.$($f).+ = r.vec3($key, c.$($f).+, $bounds),
            show: |c| {
                let v = c.$($f).+;
                format!("[{}, {}, {}]", v.x, v.y, v.z)
            },
        }
    };
    (string $key:literal => $($f:ident).+, $unit:literal, $doc:literal) => {
        $crate::scene::schema::Key {
            key: $key,
            field: stringify!($($f).+),
            unit: $unit,
            doc: $doc,
            expects: || "a string".to_string(),
            read: |r, c| c.$($f).+ = r.string($key, &c.$($f).+),
            show: |c| format!("{:?}", c.$($f).+),
        }
    };
    (choice $key:literal => $($f:ident).+, $options:expr, $unit:literal, $doc:literal) => {
        $crate::scene::schema::Key {
            key: $key,
            field: stringify!($($f).+),
            unit: $unit,
            doc: $doc,
            expects: || $crate::scene::schema::choice_names($options),
            read: |r, c| c.$($f).+ = r.choice($key, c.$($f).+, $options),
            show: |c| $crate::scene::schema::choice_name($options, &c.$($f).+),
        }
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Bounds, ErrorSink, SourceFile, Span};
    use glam::Vec3;
    use std::rc::Rc;

    #[derive(Default, Debug, PartialEq)]
    struct Inner {
        depth: f32,
    }

    #[derive(Debug, PartialEq)]
    struct Config {
        speed: f32,
        count: u32,
        on: bool,
        at: Vec3,
        name: String,
        mode: Mode,
        inner: Inner,
    }

    #[derive(Clone, Copy, Debug, PartialEq)]
    enum Mode {
        Slow,
        Fast,
    }

    const MODES: &[(&str, Mode)] = &[("slow", Mode::Slow), ("fast", Mode::Fast)];

    impl Default for Config {
        fn default() -> Self {
            Config {
                speed: 1.5,
                count: 3,
                on: false,
                at: Vec3::ZERO,
                name: "a".into(),
                mode: Mode::Slow,
                inner: Inner { depth: 0.25 },
            }
        }
    }

    const KEYS: &[Key<Config>] = &[
        key!(f32 "speed" => speed, Bounds::above_to(0.0, 10.0), "m/s", "how fast"),
        key!(u32 "count" => count, 1..=8, "", "how many"),
        key!(bool "on" => on, "", "switch"),
        key!(vec3 "at" => at, Bounds::between(-1.0, 1.0), "m", "where"),
        key!(string "name" => name, "", "its name"),
        key!(choice "mode" => mode, MODES, "", "the mode"),
        key!(f32 "depth" => inner.depth, Bounds::NON_NEGATIVE, "m", "how deep"),
    ];

    fn read(text: &str) -> (Config, ErrorSink) {
        let source = Rc::new(SourceFile::new("t.toml", text));
        let sink = ErrorSink::new(source.clone());
        let (table, syntax) = super::super::value::parse(text);
        assert!(syntax.is_empty());
        let span = Span {
            start: 0,
            end: text.len(),
        };
        let r = SectionReader::new(sink.clone(), "s", table, span);
        let mut c = Config::default();
        r.read_keys(KEYS, &mut c);
        (c, sink)
    }

    #[test]
    fn a_table_reads_every_kind_of_key_and_keeps_defaults_for_absent_ones() {
        let (c, sink) = read(
            "speed = 2.0\ncount = 5\non = true\nat = [0.5, 0, -1]\nname = \"b\"\nmode = \"fast\"\ndepth = 0.5\n",
        );
        assert!(!sink.has_errors(), "{:?}", sink.take());
        assert_eq!(
            c,
            Config {
                speed: 2.0,
                count: 5,
                on: true,
                at: Vec3::new(0.5, 0.0, -1.0),
                name: "b".into(),
                mode: Mode::Fast,
                inner: Inner { depth: 0.5 },
            }
        );
        let (c, sink) = read("");
        assert!(!sink.has_errors());
        assert_eq!(c, Config::default());
    }

    #[test]
    fn out_of_range_values_are_errors_naming_the_key_and_the_range() {
        let (c, sink) = read("speed = 20.0\nmode = \"medium\"\n");
        let errors: Vec<String> = sink.take().iter().map(|e| e.to_string()).collect();
        assert_eq!(errors.len(), 2, "{errors:?}");
        assert!(
            errors[0].contains("s.speed") && errors[0].contains("(0, 10]"),
            "{errors:?}"
        );
        assert!(errors[1].contains("\"slow\", \"fast\""), "{errors:?}");
        assert_eq!(c.speed, 1.5, "a bad value keeps the default");
    }

    #[test]
    fn documentation_rows_show_defaults_ranges_and_fields() {
        let rows = doc_rows(KEYS, &Config::default());
        assert_eq!(rows.len(), KEYS.len());
        assert_eq!(rows[0].default, "1.5");
        assert_eq!(rows[0].expects, "a number in (0, 10]");
        assert_eq!(rows[5].default, "\"slow\"");
        assert_eq!(rows[6].field, "inner.depth");
        let md = markdown_table(&rows);
        assert!(
            md.contains("| `speed` | m/s | `1.5` | a number in (0, 10] | how fast |"),
            "{md}"
        );
    }
}
