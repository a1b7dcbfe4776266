//! Writing a benchmark's figures.

use std::path::Path;
use std::process::ExitCode;

/// Writes a benchmark's figures as JSON (`--json FILE`).
pub(crate) fn write_json(path: &Path, value: &serde_json::Value) -> ExitCode {
    match std::fs::write(
        path,
        serde_json::to_string_pretty(value).unwrap_or_default(),
    ) {
        Ok(()) => {
            println!("json: {}", path.display());
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("error: cannot write {}: {e}", path.display());
            ExitCode::from(1)
        }
    }
}
