//! A runtime directory for the process.
//!
//! Mesa's Vulkan window-system code (through the Wayland client library) prints `error:
//! XDG_RUNTIME_DIR is invalid or not set in the environment.` when the variable is missing:
//! a false error on headless machines, under services and in containers, printed on every
//! run. Where the variable is missing or names no directory, the process gets a private one
//! (`<temp>/noctiluca-runtime-<uid>`, mode 0700, created if needed) before anything reads it.

use std::os::unix::fs::{DirBuilderExt, MetadataExt, PermissionsExt};
use std::path::{Path, PathBuf};

/// The directory to use when `XDG_RUNTIME_DIR` is unusable, creating it if needed; None if
/// the variable is usable (or no private directory could be made).
pub fn private_runtime_dir() -> Option<PathBuf> {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some_and(|d| Path::new(&d).is_dir()) {
        return None;
    }
    // The process's own uid: the owner of /proc/self.
    let uid = std::fs::metadata("/proc/self").map(|m| m.uid()).ok()?;
    let base = std::env::temp_dir();
    let candidates = [
        base.join(format!("noctiluca-runtime-{uid}")),
        base.join(format!("noctiluca-runtime-{uid}-{}", std::process::id())),
    ];
    candidates.into_iter().find(|dir| {
        let _ = std::fs::DirBuilder::new().mode(0o700).create(dir);
        // Ours alone, as the XDG spec asks (a directory someone else made is not used).
        std::fs::symlink_metadata(dir)
            .is_ok_and(|m| m.is_dir() && m.uid() == uid && m.permissions().mode() & 0o777 == 0o700)
    })
}

/// Sets `XDG_RUNTIME_DIR` to [`private_runtime_dir`] where it is unusable. Call it first
/// thing in `main`, before any thread starts.
pub fn ensure_runtime_dir() {
    if let Some(dir) = private_runtime_dir() {
        // SAFETY: called at the start of `main`, before this process starts any thread, so
        // nothing reads the environment concurrently.
        unsafe { std::env::set_var("XDG_RUNTIME_DIR", &dir) };
    }
}
