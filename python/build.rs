// Embedding: without an rpath the binary may load the system's older libpython instead of the
// interpreter it was built against (DESIGN.md §10).
fn main() {
    pyo3_build_config::add_libpython_rpath_link_args();
}
