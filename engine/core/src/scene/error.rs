//! Scene errors: each names the file, line, column, field path, the bad value and what is allowed.

use std::fmt;
use std::path::PathBuf;

#[derive(Clone, Debug, PartialEq)]
pub struct SceneError {
    pub file: PathBuf,
    /// 1-based; 0 when the error concerns the whole file (it could not be read).
    pub line: usize,
    pub column: usize,
    /// Dotted path of the field, e.g. `water.spacing` or `effects[2]`; empty for the file.
    pub field: String,
    pub message: String,
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if self.line > 0 {
            write!(f, ":{}:{}", self.line, self.column)?;
        }
        if !self.field.is_empty() {
            write!(f, ": `{}`", self.field)?;
        }
        write!(f, ": {}", self.message)
    }
}

/// Every error found in one scene file, in file order.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneErrors(pub Vec<SceneError>);

impl SceneErrors {
    pub fn iter(&self) -> impl Iterator<Item = &SceneError> {
        self.0.iter()
    }
    pub fn len(&self) -> usize {
        self.0.len()
    }
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

/// Errors printed at most; the rest are counted.
pub const MAX_SHOWN: usize = 50;

impl fmt::Display for SceneErrors {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        for e in self.0.iter().take(MAX_SHOWN) {
            writeln!(f, "error: {e}")?;
        }
        let n = self.0.len();
        if n > MAX_SHOWN {
            writeln!(f, "… and {} more errors not shown", n - MAX_SHOWN)?;
        }
        write!(f, "{n} error{} in scene", if n == 1 { "" } else { "s" })
    }
}

impl std::error::Error for SceneErrors {}
