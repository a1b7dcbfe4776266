//! Noctiluca stereo ingestion (effect `stereo`, docs/stereo.md): point clouds of a visitor's
//! hand from a separate capture process, over iceoryx2 shared memory.
//!
//! - [`contract`]: the service, payload and header types both processes share.
//! - [`ingest`]: validation and the camera → tank calibration.
//! - [`touch`]: touched grid cells (seed §4.1) and per-region motion (seed §4.2, corrected).
//! - [`plugin`]: the effect: velocity inputs for the water, touches for the glow.
//! - [`capture`]: the sources of `noctiluca-capture` (synthetic hands, PLY replay, recording).
pub mod capture;
pub mod check;
pub mod contract;
pub mod ingest;
pub mod plugin;
pub mod touch;

pub use plugin::{Stereo, StereoConfig, StereoPlugin, StereoSet};

pub mod prelude {
    pub use crate::{Stereo, StereoPlugin, StereoSet};
}
