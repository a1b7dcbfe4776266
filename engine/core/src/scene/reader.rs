//! Typed, error-collecting access to one section of a scene.
//!
//! A plugin reads its section with a [`SectionReader`]: every getter returns a usable
//! value (the default when the entry is missing or wrong) and records what was wrong,
//! so one pass over a file reports all of its errors. [`SectionReader::finish`] reports
//! the keys nobody asked for, with the allowed ones and a "did you mean".

use super::error::SceneError;
use super::source::{SourceFile, Span};
use super::value::{Spanned, Table, Value};
use glam::Vec3;
use std::cell::RefCell;
use std::rc::Rc;

/// Where errors of one file are collected, with the scene's [`ParticleBudget`].
#[derive(Clone)]
pub struct ErrorSink {
    source: Rc<SourceFile>,
    errors: Rc<RefCell<Vec<(usize, SceneError)>>>,
    warnings: Rc<RefCell<Vec<(usize, SceneError)>>>,
    budget: Rc<RefCell<ParticleBudget>>,
}

/// The particles (and so the memory) a whole scene will allocate: beyond this it is almost
/// surely a typo (a spacing in mm for a tank in m).
pub const MAX_PARTICLES: u64 = 4_000_000;

/// What the scene's effects will allocate in particles, claimed by each as it reads its
/// section (prerequisites first, so a prop sampled at the water's spacing finds it here),
/// against [`MAX_PARTICLES`] for the scene as a whole.
#[derive(Clone, Debug, Default)]
pub struct ParticleBudget {
    /// The particle spacing of the water and its kernel's support radius (m), for effects
    /// that sample particles of their own at it.
    pub water_sampling: Option<(f32, f32)>,
    claims: Vec<(String, f64)>,
    exceeded: bool,
}

impl ParticleBudget {
    /// Claims about `n` particles for `what`. The claim that takes the scene past
    /// [`MAX_PARTICLES`] gets an `Err` saying what the scene claims in all (that one only:
    /// the scene is reported once).
    pub fn claim(&mut self, what: impl Into<String>, n: f64) -> Result<(), String> {
        self.claim_all([(what.into(), n)])
    }

    /// Several claims at once (one effect's kinds of particles), reported together.
    pub fn claim_all(
        &mut self,
        claims: impl IntoIterator<Item = (String, f64)>,
    ) -> Result<(), String> {
        self.claims.extend(claims);
        let total: f64 = self.claims.iter().map(|(_, n)| n).sum();
        if total <= MAX_PARTICLES as f64 || self.exceeded {
            return Ok(());
        }
        self.exceeded = true;
        const SHOWN: usize = 4;
        let mut parts: Vec<String> = self
            .claims
            .iter()
            .take(SHOWN)
            .map(|(what, n)| format!("{n:.0} {what}"))
            .collect();
        if self.claims.len() > SHOWN {
            let rest: f64 = self.claims[SHOWN..].iter().map(|(_, n)| n).sum();
            parts.push(format!("{rest:.0} in {} more", self.claims.len() - SHOWN));
        }
        Err(format!(
            "about {total:.0} particles ({}); at most {MAX_PARTICLES} in all",
            parts.join(", ")
        ))
    }
}

impl ErrorSink {
    pub fn new(source: Rc<SourceFile>) -> Self {
        ErrorSink {
            source,
            errors: Rc::default(),
            warnings: Rc::default(),
            budget: Rc::default(),
        }
    }

    /// The scene's particle budget, shared by every section of the file.
    pub fn particles(&self) -> std::cell::RefMut<'_, ParticleBudget> {
        self.budget.borrow_mut()
    }

    pub fn source(&self) -> &SourceFile {
        &self.source
    }

    pub fn error(&self, span: Span, field: &str, message: impl Into<String>) {
        self.errors
            .borrow_mut()
            .push(self.located(span, field, message));
    }

    /// A setting that runs but is known to be unstable or inaccurate: the scene loads,
    /// and the warning (file, line, field, why) is logged and kept in the plan.
    pub fn warn(&self, span: Span, field: &str, message: impl Into<String>) {
        self.warnings
            .borrow_mut()
            .push(self.located(span, field, message));
    }

    /// The warnings in file order.
    pub fn take_warnings(&self) -> Vec<SceneError> {
        let mut v = std::mem::take(&mut *self.warnings.borrow_mut());
        v.sort_by_key(|(pos, _)| *pos);
        v.into_iter().map(|(_, e)| e).collect()
    }

    fn located(&self, span: Span, field: &str, message: impl Into<String>) -> (usize, SceneError) {
        let (line, column) = self.source.line_column(span.start);
        (
            span.start,
            SceneError {
                file: self.source.path.clone(),
                line,
                column,
                field: field.to_string(),
                message: message.into(),
            },
        )
    }

    pub fn has_errors(&self) -> bool {
        !self.errors.borrow().is_empty()
    }

    /// The errors in file order.
    pub fn take(&self) -> Vec<SceneError> {
        let mut v = std::mem::take(&mut *self.errors.borrow_mut());
        v.sort_by_key(|(pos, _)| *pos);
        v.into_iter().map(|(_, e)| e).collect()
    }
}

/// Allowed values of a number, for checks and for the message.
#[derive(Clone, Copy, Debug)]
pub struct Bounds {
    pub min: Option<(f64, bool)>, // (value, inclusive)
    pub max: Option<(f64, bool)>,
}

impl Bounds {
    pub const ANY: Bounds = Bounds {
        min: None,
        max: None,
    };
    /// x > 0
    pub const POSITIVE: Bounds = Bounds {
        min: Some((0.0, false)),
        max: None,
    };
    /// x ≥ 0
    pub const NON_NEGATIVE: Bounds = Bounds {
        min: Some((0.0, true)),
        max: None,
    };
    /// a ≤ x ≤ b
    pub const fn between(a: f64, b: f64) -> Bounds {
        Bounds {
            min: Some((a, true)),
            max: Some((b, true)),
        }
    }
    /// a < x ≤ b
    pub const fn above_to(a: f64, b: f64) -> Bounds {
        Bounds {
            min: Some((a, false)),
            max: Some((b, true)),
        }
    }
    pub const fn at_least(a: f64) -> Bounds {
        Bounds {
            min: Some((a, true)),
            max: None,
        }
    }

    pub fn contains(&self, x: f64) -> bool {
        if !x.is_finite() {
            return false;
        }
        let lo = self
            .min
            .is_none_or(|(m, inc)| if inc { x >= m } else { x > m });
        let hi = self
            .max
            .is_none_or(|(m, inc)| if inc { x <= m } else { x < m });
        lo && hi
    }

    pub fn describe(&self) -> String {
        match (self.min, self.max) {
            (None, None) => "a finite number".into(),
            (Some((0.0, false)), None) => "a number > 0".into(),
            (Some((a, true)), None) => format!("a number ≥ {a}"),
            (Some((a, false)), None) => format!("a number > {a}"),
            (None, Some((b, inc))) => format!("a number {} {b}", if inc { "≤" } else { "<" }),
            (Some((a, ia)), Some((b, ib))) => format!(
                "a number in {}{a}, {b}{}",
                if ia { "[" } else { "(" },
                if ib { "]" } else { ")" }
            ),
        }
    }
}

/// Reads one table of a scene. Cheap to create; nested tables get their own reader.
pub struct SectionReader {
    sink: ErrorSink,
    path: String,
    table: Table,
    span: Span,
    asked: RefCell<Vec<&'static str>>,
}

impl SectionReader {
    pub fn new(sink: ErrorSink, path: impl Into<String>, table: Table, span: Span) -> Self {
        SectionReader {
            sink,
            path: path.into(),
            table,
            span,
            asked: RefCell::default(),
        }
    }

    /// The dotted path of this section (`water`, `render.camera`).
    pub fn path(&self) -> &str {
        &self.path
    }

    pub fn sink(&self) -> &ErrorSink {
        &self.sink
    }

    pub fn field(&self, key: &str) -> String {
        if self.path.is_empty() {
            key.to_string()
        } else {
            format!("{}.{key}", self.path)
        }
    }

    /// The raw entry, marking the key as known.
    pub fn raw(&self, key: &'static str) -> Option<&Spanned<Value>> {
        self.asked.borrow_mut().push(key);
        self.table.get(key).map(|(_, v)| v)
    }

    pub fn contains(&self, key: &'static str) -> bool {
        self.raw(key).is_some()
    }

    /// Records an error about `key` (at its value, or at the section if it is missing).
    pub fn error(&self, key: &str, message: impl Into<String>) {
        let span = self.table.get(key).map_or(self.span, |(_, v)| v.span);
        self.sink.error(span, &self.field(key), message);
    }

    /// Records a warning about `key`: it runs, but is known to be unstable or inaccurate.
    pub fn warn(&self, key: &str, message: impl Into<String>) {
        let span = self.table.get(key).map_or(self.span, |(_, v)| v.span);
        self.sink.warn(span, &self.field(key), message);
    }

    fn wrong_type(&self, key: &str, v: &Spanned<Value>, expected: &str) {
        self.sink.error(
            v.span,
            &self.field(key),
            format!(
                "expected {expected}, found {} `{}`",
                v.value.type_name(),
                self.sink.source().snippet(v.span)
            ),
        );
    }

    fn number(&self, key: &'static str, bounds: Bounds) -> Option<f64> {
        let v = self.raw(key)?;
        let x = match v.value {
            Value::Float(x) => x,
            Value::Integer(i) => i as f64,
            _ => {
                self.wrong_type(key, v, &bounds.describe());
                return None;
            }
        };
        if !bounds.contains(x) {
            self.sink.error(
                v.span,
                &self.field(key),
                format!("value {x} is out of range: expected {}", bounds.describe()),
            );
            return None;
        }
        Some(x)
    }

    pub fn f64(&self, key: &'static str, default: f64, bounds: Bounds) -> f64 {
        self.number(key, bounds).unwrap_or(default)
    }

    pub fn f32(&self, key: &'static str, default: f32, bounds: Bounds) -> f32 {
        self.number(key, bounds).map_or(default, |x| x as f32)
    }

    pub fn opt_f32(&self, key: &'static str, bounds: Bounds) -> Option<f32> {
        self.number(key, bounds).map(|x| x as f32)
    }

    /// An integer in `[min, max]`.
    pub fn int(&self, key: &'static str, default: i64, min: i64, max: i64) -> i64 {
        let Some(v) = self.raw(key) else {
            return default;
        };
        let allowed = format!("an integer in [{min}, {max}]");
        match v.value {
            Value::Integer(i) if (min..=max).contains(&i) => i,
            Value::Integer(i) => {
                self.sink.error(
                    v.span,
                    &self.field(key),
                    format!("value {i} is out of range: expected {allowed}"),
                );
                default
            }
            _ => {
                self.wrong_type(key, v, &allowed);
                default
            }
        }
    }

    pub fn u32(&self, key: &'static str, default: u32, min: u32, max: u32) -> u32 {
        self.int(key, default as i64, min as i64, max as i64) as u32
    }

    pub fn bool(&self, key: &'static str, default: bool) -> bool {
        match self.raw(key) {
            None => default,
            Some(Spanned {
                value: Value::Boolean(b),
                ..
            }) => *b,
            Some(v) => {
                self.wrong_type(key, v, "true or false");
                default
            }
        }
    }

    pub fn string(&self, key: &'static str, default: &str) -> String {
        match self.raw(key) {
            None => default.to_string(),
            Some(Spanned {
                value: Value::String(s),
                ..
            }) => s.clone(),
            Some(v) => {
                self.wrong_type(key, v, "a string");
                default.to_string()
            }
        }
    }

    /// One of a fixed set of names.
    pub fn choice<T: Copy>(&self, key: &'static str, default: T, options: &[(&str, T)]) -> T {
        let names = || {
            options
                .iter()
                .map(|(n, _)| format!("\"{n}\""))
                .collect::<Vec<_>>()
                .join(", ")
        };
        match self.raw(key) {
            None => default,
            Some(Spanned {
                value: Value::String(s),
                span,
            }) => match options.iter().find(|(n, _)| n == s) {
                Some((_, t)) => *t,
                None => {
                    let hint = did_you_mean(s, options.iter().map(|(n, _)| *n));
                    self.sink.error(
                        *span,
                        &self.field(key),
                        format!("unknown value \"{s}\": expected one of {}{hint}", names()),
                    );
                    default
                }
            },
            Some(v) => {
                self.wrong_type(key, v, &format!("one of {}", names()));
                default
            }
        }
    }

    /// Three numbers, `[x, y, z]`, each within `bounds`.
    pub fn vec3(&self, key: &'static str, default: Vec3, bounds: Bounds) -> Vec3 {
        let Some(v) = self.raw(key) else {
            return default;
        };
        let expected = format!("an array of 3 numbers, each {}", bounds.describe());
        let Value::Array(items) = &v.value else {
            self.wrong_type(key, v, &expected);
            return default;
        };
        if items.len() != 3 {
            self.sink.error(
                v.span,
                &self.field(key),
                format!("expected {expected}, found {} elements", items.len()),
            );
            return default;
        }
        let mut out = [0.0f32; 3];
        let mut ok = true;
        for (i, item) in items.iter().enumerate() {
            let field = format!("{}[{i}]", self.field(key));
            let x = match item.value {
                Value::Float(x) => x,
                Value::Integer(n) => n as f64,
                _ => {
                    self.sink.error(
                        item.span,
                        &field,
                        format!(
                            "expected {}, found {}",
                            bounds.describe(),
                            item.value.type_name()
                        ),
                    );
                    ok = false;
                    continue;
                }
            };
            if !bounds.contains(x) {
                self.sink.error(
                    item.span,
                    &field,
                    format!("value {x} is out of range: expected {}", bounds.describe()),
                );
                ok = false;
            }
            out[i] = x as f32;
        }
        if ok { Vec3::from(out) } else { default }
    }

    /// An array of strings, each with its span (for later checks such as unknown names).
    pub fn string_list(&self, key: &'static str) -> Vec<Spanned<String>> {
        let Some(v) = self.raw(key) else {
            return Vec::new();
        };
        let Value::Array(items) = &v.value else {
            self.wrong_type(key, v, "an array of strings");
            return Vec::new();
        };
        let mut out = Vec::new();
        for (i, item) in items.iter().enumerate() {
            match &item.value {
                Value::String(s) => out.push(Spanned {
                    value: s.clone(),
                    span: item.span,
                }),
                other => self.sink.error(
                    item.span,
                    &format!("{}[{i}]", self.field(key)),
                    format!("expected a string, found {}", other.type_name()),
                ),
            }
        }
        out
    }

    /// A nested table; missing gives an empty one (all defaults).
    pub fn table(&self, key: &'static str) -> SectionReader {
        let path = self.field(key);
        match self.raw(key) {
            Some(Spanned {
                value: Value::Table(t),
                span,
            }) => SectionReader::new(self.sink.clone(), path, t.clone(), *span),
            Some(v) => {
                self.wrong_type(key, v, "a table");
                SectionReader::new(self.sink.clone(), path, Table::default(), v.span)
            }
            None => SectionReader::new(self.sink.clone(), path, Table::default(), self.span),
        }
    }

    /// An array of tables (`[[water.blocks]]`).
    pub fn tables(&self, key: &'static str) -> Vec<SectionReader> {
        let base = self.field(key);
        let Some(v) = self.raw(key) else {
            return Vec::new();
        };
        let Value::Array(items) = &v.value else {
            self.wrong_type(key, v, "an array of tables");
            return Vec::new();
        };
        let mut out = Vec::new();
        for (i, item) in items.iter().enumerate() {
            let path = format!("{base}[{i}]");
            match &item.value {
                Value::Table(t) => out.push(SectionReader::new(
                    self.sink.clone(),
                    path,
                    t.clone(),
                    item.span,
                )),
                other => self.sink.error(
                    item.span,
                    &path,
                    format!("expected a table, found {}", other.type_name()),
                ),
            }
        }
        out
    }

    /// Reports every key that no getter asked for. Call once, after reading.
    pub fn finish(&self) {
        let asked = self.asked.borrow();
        for (key, _) in &self.table.entries {
            if asked.contains(&key.value.as_str()) {
                continue;
            }
            let mut allowed: Vec<&str> = asked.to_vec();
            allowed.sort_unstable();
            allowed.dedup();
            let hint = did_you_mean(&key.value, allowed.iter().copied());
            let list = if allowed.is_empty() {
                "this section takes no keys".to_string()
            } else {
                format!("allowed keys: {}", allowed.join(", "))
            };
            let section = if self.path.is_empty() {
                "at the top level".to_string()
            } else {
                format!("in [{}]", self.path)
            };
            self.sink.error(
                key.span,
                &self.field(&key.value),
                format!("unknown key `{}` {section}; {list}{hint}", key.value),
            );
        }
    }
}

/// ", did you mean `x`?" when a candidate is within a small edit distance.
pub fn did_you_mean<'a>(word: &str, candidates: impl Iterator<Item = &'a str>) -> String {
    candidates
        .map(|c| (edit_distance(word, c), c))
        .filter(|(d, c)| *d <= 2.max(c.len() / 4))
        .min_by_key(|(d, _)| *d)
        .map(|(_, c)| format!(" (did you mean `{c}`?)"))
        .unwrap_or_default()
}

fn edit_distance(a: &str, b: &str) -> usize {
    let b: Vec<char> = b.chars().collect();
    let mut row: Vec<usize> = (0..=b.len()).collect();
    for (i, ca) in a.chars().enumerate() {
        let mut prev = row[0];
        row[0] = i + 1;
        for (j, cb) in b.iter().enumerate() {
            let cur = row[j + 1];
            row[j + 1] = (prev + usize::from(ca != *cb)).min(row[j] + 1).min(cur + 1);
            prev = cur;
        }
    }
    row[b.len()]
}
