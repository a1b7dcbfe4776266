//! Noctiluca glow (effect `glow`): per-particle bioluminescence on the water's backend
//! (GPU or CPU), shaped by declarative parameters and Python patterns.
//!
//! - [`model`]: the luminescence model of one particle, with its equations and sources.
//! - [`gpu`]: the same model as a compute pass over the SPH solver's buffers.
//! - [`plugin`]: the effect, the [`Glow`] resource (emission for the renderer), and
//!   [`Touches`], where stimulus sources (stereo, props) put this frame's touches.
//!
//! A scene without the glow effect builds none of this; a glow without a pattern file
//! starts no Python; a pattern without hooks costs no readback.
pub mod gpu;
pub mod model;
pub mod plugin;

pub use model::{FlashState, Touch, TouchSource};
pub use plugin::{Emission, Glow, GlowConfig, GlowPlugin, GlowSet, Touches};

pub mod prelude {
    pub use crate::{Glow, GlowPlugin, GlowSet, Touch, TouchSource, Touches};
}
