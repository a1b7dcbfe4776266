//! Module `noctiluca`: the artists' Python API for glow patterns (docs/patterns.md).
//!
//! The same code is the wheel that `pytest` imports (built by maturin from
//! `python/pyproject.toml`) and the module the installation embeds ([`host`]). A pattern is
//! a Python file that sets `pattern = noctiluca.Pattern(...)`:
//!
//! ```python
//! import noctiluca as nl
//! pattern = nl.Pattern("calm", threshold=0.05, decay=0.3, colour="#2060ff")
//!
//! @pattern.on_frame
//! def shimmer(frame):
//!     frame.color[:, 2] += 0.1 * frame.light
//! ```
//!
//! - [`params`]: the declarative parameters (units, ranges, defaults with their sources),
//!   shared with the glow plugin and the scene's `[glow]` section.
//! - [`api`]: the Python classes.
//! - [`host`]: the embedded interpreter (hot reload, hook budget, faults).
pub mod api;
pub mod host;
/// The parameter table lives with the model (`noctiluca-glow-model`, no Python there).
pub use noctiluca_glow_model::params;

pub use host::{
    HookOutcome, HostConfig, HostEvent, PatternError, PatternHost, PatternSpec, TouchEvent,
};
pub use params::{GlowParams, PARAMS, ParamSpec, Ramp};

use pyo3::prelude::*;

/// The Python module.
#[pymodule]
pub fn noctiluca(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<api::PyPattern>()?;
    m.add_class::<api::PyRamp>()?;
    m.add_class::<api::PyFrame>()?;
    m.add_class::<api::PyTouch>()?;
    m.add_function(wrap_pyfunction!(api::py_load, m)?)?;
    m.add("PARAMETERS", api::parameter_table(m.py())?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
