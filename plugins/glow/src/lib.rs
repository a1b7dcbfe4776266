//! Noctiluca glow (effect `glow`): per-particle bioluminescence on the water's backend
//! (GPU or CPU), shaped by declarative parameters and Python patterns.
//!
//! - the model and its parameter table: crate `noctiluca-glow-model` (re-exported as
//!   [`model`] and [`params`]), shared with the Python API;
//! - [`gpu`]: the same model as a compute pass over the SPH solver's buffers;
//! - [`plugin`]: the effect and the [`Glow`] resource. It reads this frame's
//!   [`Touch`](noctiluca_signals::Touch) messages (stereo, props) and publishes
//!   [`ParticleLight`](noctiluca_signals::ParticleLight) (render, sound).
//!
//! A scene without the glow effect builds none of this; a glow without a pattern file
//! starts no Python; a pattern without hooks costs no readback.
pub mod gpu;
pub mod plugin;

pub use noctiluca_glow_model::{model, params};

pub use model::FlashState;
pub use plugin::{Glow, GlowConfig, GlowPlugin, GlowSet};

pub mod prelude {
    pub use crate::{Glow, GlowPlugin, GlowSet};
}
