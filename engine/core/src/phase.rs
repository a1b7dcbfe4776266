//! The frame: one schedule whose phases run in a fixed order, data flowing one way.

use bevy_ecs::prelude::*;
use bevy_ecs::schedule::ScheduleLabel;

/// The schedule the engine runs once per frame.
#[derive(ScheduleLabel, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Frame;

/// The phases of a frame, in order. Each plugin adds its systems to one phase and
/// meets other plugins only through resources, components and messages.
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Phase {
    /// Read the world outside: camera points, network, files.
    Input,
    /// Advance the physics by the clock's frame time.
    Simulate,
    /// Derive what the visitor perceives: glow, stimuli.
    Effects,
    /// Send parameters out: sound, recorders.
    Output,
    /// Draw the frame.
    Render,
}

impl Phase {
    pub const ALL: [Phase; 5] = [
        Phase::Input,
        Phase::Simulate,
        Phase::Effects,
        Phase::Output,
        Phase::Render,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Phase::Input => "input",
            Phase::Simulate => "simulate",
            Phase::Effects => "effects",
            Phase::Output => "output",
            Phase::Render => "render",
        }
    }
}

/// Engine bookkeeping around the phases (clock tick before, frame output after).
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EngineSet {
    BeginFrame,
    /// After the phases, in every frame, even while the scene is closed (outside its
    /// opening hours the phases do not run): reports such as the health's.
    Report,
    EndFrame,
}
