//! The simulation clock: fixed steps, independent of the display rate.
//!
//! Each frame the clock decides how many fixed steps of simulated time the
//! simulate phase must cover ([`SimClock::frame_dt`]); plugins choose their own
//! substeps inside that time. In [`ClockMode::Realtime`] wall time feeds an
//! accumulator (a window at any refresh rate sees the same physics); in
//! [`ClockMode::Lockstep`] every frame is exactly one step (headless runs are
//! reproducible and do not depend on how fast the machine renders).
//!
//! A realtime frame catches up at most `max_steps_per_frame` steps, and fewer where the
//! steps cost more wall time than they simulate ([`SimClock::steps_cap`]): catching up
//! cannot succeed there, and more steps a frame would only draw fewer frames.

use crate::scene::{Bounds, Key, SectionReader};
use bevy_ecs::prelude::*;
use std::time::Instant;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClockSettings {
    /// Simulated seconds per fixed step.
    pub fixed_dt: f64,
    /// Steps one frame may take to catch up; beyond it, simulated time slows down
    /// instead of the frame rate collapsing.
    pub max_steps_per_frame: u32,
    /// How far simulated time may fall behind the wall clock (s, realtime runs) before
    /// the service manager's watchdog heartbeat stops (and systemd restarts the piece).
    pub max_lag: f64,
}

impl Default for ClockSettings {
    fn default() -> Self {
        ClockSettings {
            fixed_dt: 1.0 / 60.0,
            max_steps_per_frame: 4,
            max_lag: 30.0,
        }
    }
}

/// The `[clock]` section's keys.
pub const CLOCK_KEYS: &[Key<ClockSettings>] = &[
    crate::key!(f64 "fixed_dt" => fixed_dt, Bounds::above_to(0.0, 1.0), "s", "simulated seconds per fixed step (the physics' frame)"),
    crate::key!(u32 "max_steps_per_frame" => max_steps_per_frame, 1..=64, "", "catch-up bound in a window: beyond it the simulation slows instead of the frame rate collapsing (and a frame takes fewer where a step costs more wall time than it simulates)"),
    crate::key!(f64 "max_lag" => max_lag, Bounds::above_to(0.0, 86_400.0), "s", "under systemd: the watchdog heartbeat stops while simulated time is this far behind the wall clock (realtime runs), so a piece that cannot keep up is restarted"),
];

impl ClockSettings {
    pub fn read(r: &SectionReader) -> Self {
        let mut s = ClockSettings::default();
        r.read_keys(CLOCK_KEYS, &mut s);
        r.finish();
        s
    }
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ClockMode {
    Realtime,
    Lockstep,
}

#[derive(Resource, Debug)]
pub struct SimClock {
    pub settings: ClockSettings,
    pub mode: ClockMode,
    /// Frames begun so far (0 during the first frame).
    pub frame: u64,
    /// Fixed steps this frame covers.
    pub steps_this_frame: u32,
    /// Simulated seconds at the start of this frame.
    pub sim_time: f64,
    accumulator: f64,
    last: Option<Instant>,
    started: bool,
    /// The frame before this one was closed: the wall time since it is closed time too,
    /// not time the simulation owes.
    after_closed: bool,
    /// Wall seconds since the first frame began, closed hours left out.
    wall: f64,
    /// The wall seconds a fixed step cost in the last frames that took steps (their
    /// simulate phase over their steps), newest at `costs_next - 1`; 0 = none yet.
    step_costs: [f64; COST_FRAMES],
    costs_next: usize,
}

/// Frames whose step cost [`SimClock::steps_cap`] looks back over: it takes their
/// cheapest, so that one slow frame (a stall, a shader compiled) does not cost the next
/// its catch-up.
const COST_FRAMES: usize = 8;

impl SimClock {
    pub fn new(settings: ClockSettings, mode: ClockMode) -> Self {
        SimClock {
            settings,
            mode,
            frame: 0,
            steps_this_frame: 0,
            sim_time: 0.0,
            accumulator: 0.0,
            last: None,
            started: false,
            after_closed: false,
            wall: 0.0,
            step_costs: [0.0; COST_FRAMES],
            costs_next: 0,
        }
    }

    /// A clock that goes on from frame `frame` at `sim_time` seconds (an app rebuilt
    /// mid-run: its first frame is `frame`, as if no frame had been lost).
    pub fn resumed(settings: ClockSettings, mode: ClockMode, frame: u64, sim_time: f64) -> Self {
        SimClock {
            frame,
            sim_time,
            wall: sim_time,
            ..SimClock::new(settings, mode)
        }
    }

    /// How far simulated time is behind the wall clock (s): 0 in lockstep, where every
    /// frame is one fixed step whatever it takes.
    pub fn lag(&self) -> f64 {
        match self.mode {
            ClockMode::Lockstep => 0.0,
            ClockMode::Realtime => (self.wall - self.sim_time - self.frame_dt()).max(0.0),
        }
    }

    /// Simulated seconds the simulate phase must advance this frame.
    pub fn frame_dt(&self) -> f64 {
        self.steps_this_frame as f64 * self.settings.fixed_dt
    }

    /// Begins a frame outside the opening hours: simulated time stands still, and so does
    /// the wall time it keeps pace with, so the scene resumes where it stopped, not behind.
    pub fn begin_closed_frame(&mut self) {
        self.end_last_frame();
        self.steps_this_frame = 0;
        self.accumulator = 0.0;
        self.after_closed = true;
    }

    /// Counts the frame before this one as done (none before the first).
    fn end_last_frame(&mut self) -> bool {
        let had = self.started;
        if had {
            self.sim_time += self.frame_dt();
            self.frame += 1;
        }
        self.started = true;
        had
    }

    /// Takes the wall time the frame now ending spent in its simulate phase (s), before
    /// [`Self::begin_frame`] begins the next: its cost per step, if it took any.
    pub fn observe_simulate(&mut self, wall_s: f64) {
        if self.steps_this_frame > 0 && wall_s.is_finite() && wall_s > 0.0 {
            self.step_costs[self.costs_next % COST_FRAMES] = wall_s / self.steps_this_frame as f64;
            self.costs_next += 1;
        }
    }

    /// The most steps a realtime frame may take: `max_steps_per_frame`, or, where a step
    /// cost more wall time than it simulates in each of the last [`COST_FRAMES`] frames
    /// that took steps, as many as fit at the cheapest of those costs in the wall time
    /// `max_steps_per_frame` steps take at real time (at least one). There the water
    /// cannot catch up, whatever a frame takes: each step costs more than it brings, and
    /// more steps a frame only draw fewer frames. `scenes/dam_break.toml`'s DFSPH (about
    /// 70 ms a step on 2 cores), headless with `--realtime`, drew 3.4 frames a second at 4
    /// steps, its water at 0.22× real time; at 1 step 7.3 frames a second, at 0.17×.
    pub fn steps_cap(&self) -> u32 {
        let max = self.settings.max_steps_per_frame.max(1);
        let seen = self.costs_next.min(COST_FRAMES);
        let cheapest = self.step_costs[..seen]
            .iter()
            .copied()
            .fold(f64::INFINITY, f64::min);
        if seen == 0 || !(cheapest > self.settings.fixed_dt) {
            return max;
        }
        let fit = (max as f64 * self.settings.fixed_dt / cheapest).floor();
        (fit as u32).clamp(1, max)
    }

    /// Begins a frame given the wall time elapsed since the last one. After a closed
    /// frame that time (up to a closed frame's sleep) was closed, so it counts as none.
    pub fn begin_frame(&mut self, wall_elapsed: f64) {
        let wall_elapsed = if std::mem::take(&mut self.after_closed) {
            0.0
        } else {
            wall_elapsed
        };
        if self.end_last_frame() {
            self.wall += wall_elapsed.max(0.0);
        }
        self.steps_this_frame = match self.mode {
            ClockMode::Lockstep => 1,
            ClockMode::Realtime => {
                self.accumulator += wall_elapsed.max(0.0);
                let dt = self.settings.fixed_dt;
                let n = (self.accumulator / dt).floor() as u64;
                let capped = n.min(self.steps_cap() as u64);
                // Time beyond the cap is dropped: the simulation slows rather than spirals.
                self.accumulator = if n > capped {
                    0.0
                } else {
                    self.accumulator - n as f64 * dt
                };
                capped as u32
            }
        };
    }
}

/// First system of every frame.
pub(crate) fn tick_clock(
    mut clock: ResMut<SimClock>,
    opening: Res<crate::hours::Opening>,
    diagnostics: Res<crate::diagnostics::Diagnostics>,
) {
    let now = Instant::now();
    let elapsed = clock.last.map_or(0.0, |t| (now - t).as_secs_f64());
    clock.last = Some(now);
    if let Some(s) = diagnostics.last_phase_s(crate::phase::Phase::Simulate) {
        clock.observe_simulate(s);
    }
    if opening.open {
        clock.begin_frame(elapsed);
    } else {
        clock.begin_closed_frame();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lockstep_advances_one_step_per_frame() {
        let mut c = SimClock::new(ClockSettings::default(), ClockMode::Lockstep);
        for _ in 0..10 {
            c.begin_frame(5.0); // wall time is irrelevant in lockstep
            assert_eq!(c.steps_this_frame, 1);
        }
        assert_eq!(c.frame, 9);
        assert!((c.sim_time - 9.0 / 60.0).abs() < 1e-12);
    }

    #[test]
    fn realtime_is_independent_of_display_rate() {
        // One simulated second at 30 Hz and at 144 Hz display: same number of steps.
        let total = |hz: f64| {
            let mut c = SimClock::new(ClockSettings::default(), ClockMode::Realtime);
            let mut steps = 0;
            for _ in 0..(hz as usize) {
                c.begin_frame(1.0 / hz);
                steps += c.steps_this_frame;
            }
            steps
        };
        let (a, b) = (total(30.0), total(144.0));
        assert!(
            (a as i64 - 60).abs() <= 1 && (b as i64 - 60).abs() <= 1,
            "{a} {b}"
        );
    }

    #[test]
    fn realtime_caps_catch_up() {
        let mut c = SimClock::new(ClockSettings::default(), ClockMode::Realtime);
        c.begin_frame(10.0);
        assert_eq!(c.steps_this_frame, 4);
        c.begin_frame(0.0);
        assert_eq!(c.steps_this_frame, 0, "dropped time must not come back");
    }

    #[test]
    fn steps_that_cost_more_than_they_simulate_are_not_caught_up_and_the_frames_keep_coming() {
        let dt = 1.0 / 60.0;
        // Frames of `cost` wall seconds a step: `frames` of them, each as long as its steps.
        let run = |cost: f64, frames: usize| {
            let mut c = SimClock::new(ClockSettings::default(), ClockMode::Realtime);
            c.begin_frame(0.0);
            let mut elapsed = dt;
            let mut steps = Vec::new();
            for _ in 0..frames {
                c.observe_simulate(c.steps_this_frame as f64 * cost);
                c.begin_frame(elapsed);
                steps.push(c.steps_this_frame);
                elapsed = (c.steps_this_frame as f64 * cost).max(dt);
            }
            (steps, c)
        };
        // Three times real time: one step a frame, and the frame rate is a step's.
        let (steps, c) = run(3.0 * dt, 20);
        assert!(steps[2..].iter().all(|&n| n == 1), "{steps:?}");
        assert!(c.lag() > 0.5, "simulated time falls behind: {}", c.lag());
        // A little over real time: once behind, as many as fit in four steps' real time.
        let (steps, _) = run(1.2 * dt, 40);
        assert!(steps[20..].iter().all(|&n| n == 3), "{steps:?}");
        // Under real time the frame keeps up, at one step a frame.
        let (steps, c) = run(0.5 * dt, 20);
        assert!(steps[1..].iter().all(|&n| n == 1), "{steps:?}");
        assert!(c.lag() < dt, "{}", c.lag());
    }

    #[test]
    fn one_slow_frame_does_not_cost_the_next_its_catch_up() {
        let dt = 1.0 / 60.0;
        let mut c = SimClock::new(ClockSettings::default(), ClockMode::Realtime);
        c.begin_frame(0.0);
        for _ in 0..10 {
            c.observe_simulate(c.steps_this_frame as f64 * 0.1 * dt);
            c.begin_frame(dt);
        }
        // A stall of a tenth of a second inside the simulate phase.
        c.observe_simulate(0.1);
        c.begin_frame(0.1);
        assert_eq!(c.steps_this_frame, 4, "the stall's time is caught up");
        assert_eq!(c.steps_cap(), 4);
    }

    #[test]
    fn reopening_after_closed_frames_adds_no_lag() {
        let mut c = SimClock::new(ClockSettings::default(), ClockMode::Realtime);
        for _ in 0..60 {
            c.begin_frame(1.0 / 60.0);
        }
        let (lag, sim) = (c.lag(), c.sim_time);
        // Closed at 2 frames a second: each closed frame sleeps half a second.
        for _ in 0..8 {
            c.begin_closed_frame();
        }
        // The first open frame comes half a second after the last closed one.
        c.begin_frame(0.5);
        assert_eq!(
            c.steps_this_frame, 0,
            "the closed half second is owed nothing"
        );
        assert!((c.lag() - lag).abs() < 1e-9, "{} against {lag}", c.lag());
        for _ in 0..60 {
            c.begin_frame(1.0 / 60.0);
        }
        assert!(c.lag() < lag + 1e-9, "{} against {lag}", c.lag());
        assert!(
            (c.sim_time - sim - 60.0 / 60.0).abs() < 2.0 / 60.0,
            "{}",
            c.sim_time
        );
    }
}
