// Embedding (docs/pitfalls.md):
// - without an rpath the binary may load the system's older libpython instead of the
//   interpreter it was built against;
// - the embedded interpreter finds its standard library and site-packages from its home,
//   which it would otherwise guess from the `python3` on PATH (a pyenv shim, say) and may
//   get wrong. The home of the build's interpreter is recorded here.
use std::process::Command;

fn main() {
    pyo3_build_config::add_libpython_rpath_link_args();
    let config = pyo3_build_config::get();
    let home = config.executable().and_then(|exe| {
        let out = Command::new(exe)
            .args(["-c", "import sys; print(sys.base_prefix)"])
            .output()
            .ok()?;
        out.status
            .success()
            .then(|| String::from_utf8_lossy(&out.stdout).trim().to_string())
    });
    println!(
        "cargo:rustc-env=NOCTILUCA_PYTHON_HOME={}",
        home.unwrap_or_default()
    );
    println!("cargo:rerun-if-env-changed=PYO3_PYTHON");
}
