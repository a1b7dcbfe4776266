//! A scene file's text, kept so that every error can name its line and column.

use std::path::{Path, PathBuf};

/// A byte range in a [`SourceFile`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Span {
    pub start: usize,
    pub end: usize,
}

impl From<std::ops::Range<usize>> for Span {
    fn from(r: std::ops::Range<usize>) -> Self {
        Span {
            start: r.start,
            end: r.end,
        }
    }
}

/// The largest scene file read.
pub const MAX_SCENE_BYTES: u64 = 1 << 20;

/// One scene file: its path, its text and where its lines start.
#[derive(Clone, Debug)]
pub struct SourceFile {
    pub path: PathBuf,
    pub text: String,
    line_starts: Vec<usize>,
}

impl SourceFile {
    pub fn new(path: impl Into<PathBuf>, text: impl Into<String>) -> Self {
        let text = text.into();
        let line_starts = std::iter::once(0)
            .chain(text.match_indices('\n').map(|(i, _)| i + 1))
            .collect();
        SourceFile {
            path: path.into(),
            text,
            line_starts,
        }
    }

    /// Reads a scene file: a regular file of at most [`MAX_SCENE_BYTES`] (so `/dev/zero`
    /// or a huge file is refused before it is read).
    pub fn read(path: &Path) -> std::io::Result<Self> {
        let meta = std::fs::metadata(path)?;
        if !meta.is_file() {
            return Err(std::io::Error::other("not a regular file"));
        }
        if meta.len() > MAX_SCENE_BYTES {
            return Err(std::io::Error::other(format!(
                "{} bytes; a scene file has at most {MAX_SCENE_BYTES} (1 MiB)",
                meta.len()
            )));
        }
        Ok(Self::new(path, std::fs::read_to_string(path)?))
    }

    /// 1-based line and column (in characters) of a byte offset.
    pub fn line_column(&self, offset: usize) -> (usize, usize) {
        let offset = offset.min(self.text.len());
        let line = self.line_starts.partition_point(|&s| s <= offset) - 1;
        let start = self.line_starts[line];
        let column = self.text[start..offset].chars().count() + 1;
        (line + 1, column)
    }

    /// The text a span covers, shortened for messages.
    pub fn snippet(&self, span: Span) -> String {
        let s = self.text.get(span.start..span.end).unwrap_or("");
        let s = s.lines().next().unwrap_or("");
        if s.chars().count() > 60 {
            format!("{}…", s.chars().take(60).collect::<String>())
        } else {
            s.to_string()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_and_column_are_one_based() {
        let f = SourceFile::new("x.toml", "a = 1\nbé = 2\n");
        assert_eq!(f.line_column(0), (1, 1));
        assert_eq!(f.line_column(4), (1, 5));
        assert_eq!(f.line_column(6), (2, 1));
        // 'é' is two bytes but one column.
        assert_eq!(f.line_column(9), (2, 3));
    }
}
