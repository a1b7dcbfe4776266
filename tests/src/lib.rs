//! Workspace-level integration tests live in `tests/tests/`; this library holds what
//! they share.

use noctiluca_engine::prelude::*;
use std::path::{Path, PathBuf};

/// The repository root.
pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// Every scene file in `scenes/`.
pub fn scene_files() -> Vec<PathBuf> {
    let mut v: Vec<_> = std::fs::read_dir(repo().join("scenes"))
        .expect("scenes/")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|e| e == "toml"))
        .collect();
    v.sort();
    v
}

/// Builds a scene's app with the installation's registry.
pub fn build(path: &Path, options: EngineOptions) -> App {
    let plan = ScenePlan::load(path, &noctiluca::registry()).unwrap_or_else(|e| panic!("{e}"));
    plan.build_app(options).unwrap_or_else(|e| panic!("{e:?}"))
}

/// Scene text in a temporary file (kept alive by the returned handle).
pub fn scene_file(dir: &Path, name: &str, text: &str) -> PathBuf {
    let p = dir.join(name);
    std::fs::write(&p, text).expect("write scene");
    p
}
