//! Keeping the display awake while the installation runs (`[output] keep_awake`): on X11
//! the screen saver and DPMS are suspended through the MIT-SCREEN-SAVER extension, and
//! the screen saver's timer is reset every few seconds (the core protocol's
//! `ForceScreenSaver(Reset)`), which also wakes a display that blanked before we started.
//! Elsewhere (Wayland) it says once that the compositor's settings decide.

use std::time::{Duration, Instant};
use x11rb::connection::Connection;
use x11rb::protocol::screensaver::ConnectionExt as _;
use x11rb::protocol::xproto::{ConnectionExt as _, ScreenSaver};
use x11rb::rust_connection::RustConnection;

/// How often the screen saver's timer is reset (well inside any timeout a person sets).
pub const PERIOD: Duration = Duration::from_secs(5);

/// An X11 connection that holds the screen saver off until dropped.
pub struct KeepAwake {
    conn: RustConnection,
    suspended: bool,
    last: Option<Instant>,
}

impl KeepAwake {
    /// Connects to `$DISPLAY` and suspends the screen saver; `None` (said in the log) where
    /// there is no X11 display.
    pub fn start() -> Option<KeepAwake> {
        let conn = match x11rb::connect(None) {
            Ok((conn, _)) => conn,
            Err(e) => {
                tracing::warn!(
                    "keep_awake: no X11 display ({e}); the display's own power settings decide whether it blanks"
                );
                return None;
            }
        };
        let suspended = conn
            .screensaver_suspend(1)
            .ok()
            .and_then(|c| c.check().ok())
            .is_some();
        let mut awake = KeepAwake {
            conn,
            suspended,
            last: None,
        };
        awake.tick(Instant::now());
        tracing::info!(
            "keep_awake: the screen saver is held off{}",
            if suspended {
                " (suspended, and its timer reset)"
            } else {
                " (its timer reset; no MIT-SCREEN-SAVER extension)"
            }
        );
        Some(awake)
    }

    /// Resets the screen saver's timer when a [`PERIOD`] has passed since the last reset.
    pub fn tick(&mut self, now: Instant) {
        if self.last.is_some_and(|t| now.duration_since(t) < PERIOD) {
            return;
        }
        self.last = Some(now);
        let reset = self
            .conn
            .force_screen_saver(ScreenSaver::RESET)
            .map(|_| ())
            .and_then(|()| self.conn.flush());
        if let Err(e) = reset {
            tracing::debug!("keep_awake: {e}");
        }
    }
}

impl Drop for KeepAwake {
    fn drop(&mut self) {
        if self.suspended {
            let _ = self.conn.screensaver_suspend(0);
            let _ = self.conn.flush();
        }
    }
}
