//! An owned TOML tree in which every key and value keeps its span.
//!
//! The `toml` crate parses; this tree is what the rest of the engine reads, so that
//! a change in the parser's API stays in [`parse`].

use super::source::Span;
use toml::de::{DeTable, DeValue};

#[derive(Clone, Debug)]
pub struct Spanned<T> {
    pub value: T,
    pub span: Span,
}

#[derive(Clone, Debug)]
pub enum Value {
    String(String),
    Integer(i64),
    Float(f64),
    Boolean(bool),
    Datetime(String),
    Array(Vec<Spanned<Value>>),
    Table(Table),
}

impl Value {
    /// The TOML type name, for messages ("expected a number, found a string").
    pub fn type_name(&self) -> &'static str {
        match self {
            Value::String(_) => "a string",
            Value::Integer(_) => "an integer",
            Value::Float(_) => "a float",
            Value::Boolean(_) => "a boolean",
            Value::Datetime(_) => "a date-time",
            Value::Array(_) => "an array",
            Value::Table(_) => "a table",
        }
    }
}

/// A table in file order.
#[derive(Clone, Debug, Default)]
pub struct Table {
    pub entries: Vec<(Spanned<String>, Spanned<Value>)>,
}

impl Table {
    pub fn get(&self, key: &str) -> Option<(&Spanned<String>, &Spanned<Value>)> {
        self.entries
            .iter()
            .find(|(k, _)| k.value == key)
            .map(|(k, v)| (k, v))
    }
}

/// A syntax error from the parser.
#[derive(Debug)]
pub struct SyntaxError {
    pub message: String,
    pub span: Span,
}

/// Parses TOML text, recovering after errors so that all of them are reported.
pub fn parse(text: &str) -> (Table, Vec<SyntaxError>) {
    let (root, errors) = DeTable::parse_recoverable(text);
    let errors = errors
        .into_iter()
        .map(|e| SyntaxError {
            message: e.message().trim().to_string(),
            span: e.span().map(Span::from).unwrap_or_default(),
        })
        .collect();
    (convert_table(root.into_inner()), errors)
}

fn convert_table(table: DeTable<'_>) -> Table {
    let mut entries: Vec<_> = table
        .into_iter()
        .map(|(k, v)| {
            let key = Spanned {
                span: k.span().into(),
                value: k.into_inner().into_owned(),
            };
            (key, convert_value(v))
        })
        .collect();
    entries.sort_by_key(|(k, _)| k.span.start);
    Table { entries }
}

fn convert_value(v: toml::Spanned<DeValue<'_>>) -> Spanned<Value> {
    let span: Span = v.span().into();
    let value = match v.into_inner() {
        DeValue::String(s) => Value::String(s.into_owned()),
        DeValue::Integer(i) => {
            let digits: String = i.as_str().chars().filter(|c| *c != '_').collect();
            match i64::from_str_radix(&digits, i.radix()) {
                Ok(n) => Value::Integer(n),
                // Out of i64 range: keep it as a float so range checks still report it.
                Err(_) => Value::Float(digits.parse().unwrap_or(f64::INFINITY)),
            }
        }
        DeValue::Float(f) => {
            let s: String = f.as_str().chars().filter(|c| *c != '_').collect();
            let x = match s.trim_start_matches('+') {
                "inf" => f64::INFINITY,
                "-inf" => f64::NEG_INFINITY,
                "nan" | "-nan" => f64::NAN,
                t => t.parse().unwrap_or(f64::NAN),
            };
            Value::Float(x)
        }
        DeValue::Boolean(b) => Value::Boolean(b),
        DeValue::Datetime(d) => Value::Datetime(d.to_string()),
        DeValue::Array(a) => Value::Array(a.into_iter().map(convert_value).collect()),
        DeValue::Table(t) => Value::Table(convert_table(t)),
    };
    Spanned { value, span }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keeps_values_spans_and_file_order() {
        let text = "b = 1_000\na = 2.5\n[t]\nx = [1, 2]\ns = \"hi\"\n";
        let (t, errors) = parse(text);
        assert!(errors.is_empty());
        let keys: Vec<_> = t.entries.iter().map(|(k, _)| k.value.as_str()).collect();
        assert_eq!(keys, ["b", "a", "t"]);
        let (_, b) = t.get("b").unwrap();
        assert!(matches!(b.value, Value::Integer(1000)));
        assert_eq!(&text[b.span.start..b.span.end], "1_000");
        let (_, a) = t.get("a").unwrap();
        assert!(matches!(a.value, Value::Float(x) if x == 2.5));
        let Value::Table(sub) = &t.get("t").unwrap().1.value else {
            panic!("t is a table")
        };
        assert!(matches!(&sub.get("x").unwrap().1.value, Value::Array(v) if v.len() == 2));
    }

    #[test]
    fn reports_several_syntax_errors() {
        let (_, errors) = parse("a = \nb = 1\nc = ]\n");
        assert!(errors.len() >= 2, "{errors:?}");
    }
}
