//! Supervision by the system's service manager (systemd `Type=notify`, `deploy/systemd/`):
//! `READY=1` once the first frame is done, `WATCHDOG=1` only while frames advance and
//! simulated time keeps up with the clock (`clock.max_lag`), a `STATUS=` line with the frame
//! rate and lag, `STOPPING=1` at the end. A stalled frame loop (a hung GPU, a deadlock)
//! sends no heartbeat, so systemd's `WatchdogSec` restarts the installation. Without
//! `NOTIFY_SOCKET` (not under systemd) nothing is sent. The protocol is the `sd-notify`
//! crate's.
use std::time::{Duration, Instant};

use bevy_ecs::prelude::*;
use sd_notify::NotifyState;

use crate::clock::SimClock;

/// What the service manager asked for, and what was sent.
#[derive(Resource, Debug)]
pub struct Supervisor {
    /// `NOTIFY_SOCKET` is set: notifications go somewhere.
    enabled: bool,
    /// The watchdog interval (`WATCHDOG_USEC`), if systemd watches this process.
    pub watchdog: Option<Duration>,
    ready: bool,
    last_beat: Option<Instant>,
    /// Simulated time fell behind by more than `max_lag` (said once; no more heartbeats).
    behind: bool,
    /// Heartbeats sent.
    pub beats: u64,
    frames_at_beat: u64,
}

impl Supervisor {
    /// From the environment systemd gives a `Type=notify` service.
    pub fn from_env() -> Self {
        let enabled = std::env::var_os("NOTIFY_SOCKET").is_some_and(|s| !s.is_empty());
        Supervisor {
            enabled,
            watchdog: watchdog_interval(),
            ready: false,
            last_beat: None,
            behind: false,
            beats: 0,
            frames_at_beat: 0,
        }
    }

    fn send(&self, states: &[NotifyState]) {
        if self.enabled
            && let Err(e) = sd_notify::notify(false, states)
        {
            tracing::warn!("supervise: cannot notify the service manager: {e}");
        }
    }

    /// After each frame: ready once, then a heartbeat every half watchdog interval while
    /// simulated time is within `clock.max_lag` of the wall clock.
    pub fn frame_done(&mut self, clock: &SimClock, now: Instant) {
        if !self.enabled {
            return;
        }
        if !self.ready {
            self.ready = true;
            self.send(&[NotifyState::Ready, NotifyState::Status("frames flowing")]);
        }
        let Some(interval) = self.watchdog else {
            return;
        };
        let lag = clock.lag();
        if lag > clock.settings.max_lag {
            if !self.behind {
                self.behind = true;
                tracing::error!(
                    "supervise: simulated time is {lag:.1} s behind the clock (clock.max_lag {} s): the watchdog heartbeat stops, so the service manager restarts the installation",
                    clock.settings.max_lag
                );
                self.send(&[NotifyState::Status(&format!(
                    "behind the clock by {lag:.1} s: heartbeat stopped"
                ))]);
            }
            return;
        }
        if self
            .last_beat
            .is_some_and(|t| now.duration_since(t) < interval / 2)
        {
            return;
        }
        let fps = match self.last_beat {
            Some(t) => {
                (clock.frame - self.frames_at_beat) as f64 / now.duration_since(t).as_secs_f64()
            }
            None => 0.0,
        };
        let status = format!(
            "frame {}, {fps:.1} fps, {lag:.2} s behind the clock",
            clock.frame
        );
        self.send(&[NotifyState::Watchdog, NotifyState::Status(&status)]);
        self.beats += 1;
        self.last_beat = Some(now);
        self.frames_at_beat = clock.frame;
    }
}

/// `WATCHDOG_USEC` when `WATCHDOG_PID` is unset or this process (sd_watchdog_enabled(3)).
fn watchdog_interval() -> Option<Duration> {
    let usec: u64 = std::env::var("WATCHDOG_USEC").ok()?.parse().ok()?;
    match std::env::var("WATCHDOG_PID") {
        Ok(pid) if pid.parse::<u32>().ok() != Some(std::process::id()) => None,
        _ => (usec > 0).then(|| Duration::from_micros(usec)),
    }
}

/// Tells the service manager the installation is stopping (at the end of a run).
pub fn stopping() {
    if std::env::var_os("NOTIFY_SOCKET").is_some() {
        let _ = sd_notify::notify(false, &[NotifyState::Stopping]);
    }
}

pub(crate) fn supervise(mut sup: ResMut<Supervisor>, clock: Res<SimClock>) {
    sup.frame_done(&clock, Instant::now());
}
