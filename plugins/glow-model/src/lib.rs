//! The glow's luminescence model and its vocabulary, as plain Rust: no Python, no GPU, no
//! engine. The glow plugin runs the model on its backends; the Python API (`noctiluca`
//! module) validates patterns against the same parameter table.
//!
//! - [`params`]: the declarative parameters ([`PARAMS`]: unit, range, default, source of each).
//! - [`model`]: one particle's flash, light and budget, with its equations and sources.
pub mod model;
pub mod params;

pub use model::{FlashState, GlowUniform, TouchSphere};
pub use params::{GlowParams, MAX_RAMP_STOPS, PARAMS, ParamSpec, Ramp};
