//! The frame: one schedule whose phases run in a fixed order, data flowing one way, and
//! inside its simulate phase the [`Step`] schedule of the solvers that advance time.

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

/// The schedule of the systems that advance simulated time (the water, the props' bodies).
/// The engine runs it in [`EngineSet::Steps`], inside [`Phase::Simulate`]: once over the
/// whole frame time, or, where [`Stepping::per_fixed_step`] asks for it, once per fixed
/// step of the frame, in order ([`StepTime`] says which). A frame that takes no step runs
/// it once with dt = 0, so that its systems still drain the frame's messages.
///
/// Two solvers that each advance the whole frame meet only at its ends: each sees the
/// other's state a frame late. Where the frame is several fixed steps (a window or
/// `--realtime` catching up), that lag grows with it; coupling per fixed step keeps it at
/// one step whatever the frame takes (Bevy's `FixedUpdate` is the same idea).
#[derive(ScheduleLabel, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Step;

/// The stretch of simulated time the [`Step`] schedule is advancing now.
#[derive(Resource, Clone, Copy, Debug, PartialEq)]
pub struct StepTime {
    /// Simulated seconds to advance (0 in a frame that takes no step).
    pub dt: f64,
    /// Which of the frame's runs this is, from 0.
    pub index: u32,
    /// Runs of the schedule this frame (≥ 1).
    pub count: u32,
}

impl StepTime {
    /// The first run of the frame: where a frame's inputs are taken.
    pub fn is_first(&self) -> bool {
        self.index == 0
    }

    /// The last run of the frame: where what describes the frame's end is made, and the
    /// frame's figures are reported.
    pub fn is_last(&self) -> bool {
        self.index + 1 >= self.count
    }
}

impl Default for StepTime {
    fn default() -> Self {
        StepTime {
            dt: 0.0,
            index: 0,
            count: 1,
        }
    }
}

/// How the engine runs the [`Step`] schedule: once per frame (the default), or once per
/// fixed step where a plugin couples two solvers ([`Stepping::per_fixed_step`]).
#[derive(Resource, Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Stepping {
    per_fixed_step: bool,
}

impl Stepping {
    /// Runs the [`Step`] schedule once per fixed step from now on (a plugin's `build`).
    pub fn per_fixed_step(&mut self) {
        self.per_fixed_step = true;
    }

    pub fn is_per_fixed_step(&self) -> bool {
        self.per_fixed_step
    }

    /// The runs of a frame of `steps` fixed steps of `fixed_dt`: (dt of each, how many).
    pub fn runs(&self, steps: u32, fixed_dt: f64) -> (f64, u32) {
        match steps {
            0 => (0.0, 1),
            n if self.per_fixed_step => (fixed_dt, n),
            n => (n as f64 * fixed_dt, 1),
        }
    }
}

/// Engine bookkeeping around the phases (clock tick before, frame output after).
#[derive(SystemSet, Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum EngineSet {
    BeginFrame,
    /// Inside [`Phase::Simulate`], after what prepares it there: the runs of the [`Step`]
    /// schedule. A simulate-phase system of [`Frame`] that sets up the frame's steps (a
    /// request to the water, a live change) runs `.before(EngineSet::Steps)`.
    Steps,
    /// After the phases, in every frame, even while the scene is closed (outside its
    /// opening hours the phases do not run): reports such as the health's.
    Report,
    EndFrame,
}
