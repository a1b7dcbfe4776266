//! Noctiluca's engine core: a plugin host on bevy_ecs / bevy_app.
//!
//! - [`phase`]: the [`Frame`](phase::Frame) schedule and its phases
//!   input → simulate → effects → output → render, and inside the simulate phase the
//!   [`Step`](phase::Step) schedule of the solvers.
//! - [`scene`]: scene files (TOML), validated with every error's file, line and column.
//! - [`effect`]: the effects a scene may ask for; only those plugins are built.
//! - [`clock`]: fixed-step simulation clock.
//! - [`gpu`]: the wgpu context, created only when a plugin needs it; GPU pass timing.
//! - [`diagnostics`]: CPU time per system and phase, GPU time per pass, counts.
//! - [`frame`]: the frame image and PNG output.

pub mod app;
pub mod clock;
pub mod diagnostics;
pub mod effect;
pub mod frame;
pub mod gpu;
pub mod health;
pub mod hours;
pub mod logging;
pub mod phase;
pub mod runtime_dir;
pub mod scene;
pub mod supervise;
pub mod testing;

// One version of each for every plugin.
pub use bevy_app;
pub use bevy_ecs;
pub use glam;
pub use wgpu;

pub mod prelude {
    pub use crate::app::{EngineOptions, RunLimits, startup_error};
    pub use crate::clock::{ClockMode, SimClock};
    pub use crate::diagnostics::Diagnostics;
    pub use crate::effect::{Effect, EffectRegistry};
    pub use crate::frame::{FrameCapture, FrameImage};
    pub use crate::gpu::GpuContext;
    pub use crate::phase::{EngineSet, Frame, Phase, Step, StepTime, Stepping};
    pub use crate::scene::{Bounds, SceneCommon, ScenePlan, SectionReader, Tank};
    pub use bevy_app::{App, Plugin};
    pub use bevy_ecs::prelude::*;
    pub use glam::{Vec3, Vec4};
}
