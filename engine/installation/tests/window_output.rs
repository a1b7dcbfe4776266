//! `[output]` in a window (a private Xvfb server): the display is kept awake while the
//! installation runs and may blank again after it; a monitor named is looked up, and an
//! unknown one is said with the monitors there are. Skipped, saying so, without Xvfb.

mod common;

use common::{Xvfb, show};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use x11rb::connection::Connection;
use x11rb::protocol::screensaver::{ConnectionExt as _, State};
use x11rb::protocol::xproto::{Blanking, ConnectionExt as _, Exposures, ScreenSaver};

fn scene(dir: &Path, output: &str) -> PathBuf {
    let p = dir.join("window.toml");
    std::fs::write(
        &p,
        format!(
            "name = \"window\"\neffects = [\"water\", \"render\"]\n\
             [tank]\nmax = [0.4, 0.4, 0.2]\n[output]\nwidth = 64\nheight = 48\n{output}\n\
             [water]\nspacing = 0.04\n[[water.block]]\nmax = [0.2, 0.2, 0.2]\n"
        ),
    )
    .unwrap();
    p
}

/// The binary on `display`.
fn noctiluca(display: &str) -> Command {
    let mut c = common::noctiluca();
    c.env("DISPLAY", display);
    c
}

/// Whether the X server's screen saver is on now.
fn saver_on(conn: &impl Connection, root: u32) -> bool {
    let info = conn.screensaver_query_info(root).unwrap().reply().unwrap();
    info.state == u8::from(State::ON)
}

/// Polls until `on` or `limit` passes; whether it came.
fn wait_for_saver(conn: &impl Connection, root: u32, on: bool, limit: Duration) -> bool {
    let t0 = Instant::now();
    while t0.elapsed() < limit {
        if saver_on(conn, root) == on {
            return true;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    false
}

/// A connection to `x`, whose screen saver now starts after 1 s without input, and its
/// root window.
fn one_second_saver(x: &Xvfb) -> (x11rb::rust_connection::RustConnection, u32) {
    let (conn, screen) = x11rb::connect(Some(&x.display)).unwrap();
    let root = conn.setup().roots[screen].root;
    conn.set_screen_saver(1, 0, Blanking::DEFAULT, Exposures::DEFAULT)
        .unwrap()
        .check()
        .unwrap();
    (conn, root)
}

#[test]
fn a_window_keeps_the_display_awake_while_it_runs() {
    let Some(x) = Xvfb::start(500) else { return };
    let (conn, root) = one_second_saver(&x);
    assert!(
        wait_for_saver(&conn, root, true, Duration::from_secs(5)),
        "the saver never started"
    );

    let dir = tempfile::tempdir().unwrap();
    let mut run = noctiluca(&x.display)
        .args([
            "run",
            scene(dir.path(), "").to_str().unwrap(),
            "--seconds",
            "4",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Woken once the window is up, and held awake for the rest of the run.
    assert!(
        wait_for_saver(&conn, root, false, Duration::from_secs(20)),
        "not woken"
    );
    let t0 = Instant::now();
    let mut on_while_running = 0;
    while run.try_wait().unwrap().is_none() && t0.elapsed() < Duration::from_secs(30) {
        on_while_running += saver_on(&conn, root) as u32;
        std::thread::sleep(Duration::from_millis(100));
    }
    let out = run.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", show(&out));
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("keep_awake: the screen saver is held off"),
        "{}",
        show(&out)
    );
    assert_eq!(
        on_while_running, 0,
        "the saver came on while the installation ran"
    );
    // Given back: the saver starts again once the installation has stopped.
    conn.force_screen_saver(ScreenSaver::RESET)
        .unwrap()
        .check()
        .unwrap();
    assert!(
        wait_for_saver(&conn, root, true, Duration::from_secs(5)),
        "held off after exit"
    );
}

#[test]
fn keep_awake_off_leaves_the_display_to_its_own_settings() {
    let Some(x) = Xvfb::start(600) else { return };
    let (conn, root) = one_second_saver(&x);
    let dir = tempfile::tempdir().unwrap();
    let mut run = noctiluca(&x.display)
        .args([
            "run",
            scene(dir.path(), "keep_awake = false").to_str().unwrap(),
        ])
        .args(["--seconds", "6"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let came_on = wait_for_saver(&conn, root, true, Duration::from_secs(30));
    run.kill().ok();
    run.wait().ok();
    assert!(came_on, "the saver never came on with keep_awake = false");
}

#[test]
fn an_unknown_monitor_is_said_with_the_monitors_there_are() {
    let Some(x) = Xvfb::start(700) else { return };
    let dir = tempfile::tempdir().unwrap();
    let out = noctiluca(&x.display)
        .args([
            "run",
            scene(dir.path(), "monitor = \"HDMI-9\"\nhide_cursor = true")
                .to_str()
                .unwrap(),
        ])
        .args(["--frames", "3"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("[output] monitor \"HDMI-9\" is not connected (monitors: screen 800×600)"),
        "{}",
        show(&out)
    );
    // Xvfb's one monitor is called "screen": named, the window goes fullscreen on it.
    let out = noctiluca(&x.display)
        .args([
            "run",
            scene(dir.path(), "monitor = \"screen\"").to_str().unwrap(),
        ])
        .args(["--frames", "3"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("fullscreen on monitor screen 800×600"),
        "{}",
        show(&out)
    );
}
