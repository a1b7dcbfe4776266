// This crate's binaries and tests embed Python (through the glow plugin). Link arguments of
// a dependency's build script do not reach them, so each linking crate sets the rpath to the
// libpython it was built against itself; otherwise the loader may pick the system's
// libpython of the same version (docs/pitfalls.md).
fn main() {
    pyo3_build_config::add_libpython_rpath_link_args();
}
