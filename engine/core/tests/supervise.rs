//! The service manager's notify protocol through a fake `NOTIFY_SOCKET` (this test binary
//! is its own process, so the environment it sets is its own): ready once the first frame
//! is done, heartbeats only while frames advance, none while the loop stalls, and none
//! once simulated time falls behind the clock by more than `clock.max_lag`.
mod common;

use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};

use common::*;
use noctiluca_engine::prelude::*;

/// Every datagram that arrived, split into its `KEY=value` lines.
fn received(sock: &UnixDatagram) -> Vec<String> {
    let mut out = Vec::new();
    let mut buf = [0u8; 4096];
    while let Ok(n) = sock.recv(&mut buf) {
        out.extend(
            String::from_utf8_lossy(&buf[..n])
                .lines()
                .map(str::to_string),
        );
    }
    out
}

fn beats(lines: &[String]) -> usize {
    lines.iter().filter(|l| *l == "WATCHDOG=1").count()
}

/// Runs frames for `wall` seconds, `gap` apart.
fn run_for(app: &mut App, wall: Duration, gap: Duration) {
    let t0 = Instant::now();
    while t0.elapsed() < wall {
        app.update();
        std::thread::sleep(gap);
    }
}

#[test]
fn heartbeats_flow_with_the_frames_and_stop_when_the_loop_stalls_or_falls_behind() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notify");
    let sock = UnixDatagram::bind(&path).unwrap();
    sock.set_nonblocking(true).unwrap();
    // SAFETY: this test binary has one test; nothing else reads the environment now.
    unsafe {
        std::env::set_var("NOTIFY_SOCKET", &path);
        std::env::set_var("WATCHDOG_USEC", "100000");
    }
    let mut app = plan("effects = [\"alpha\"]\n")
        .expect("valid scene")
        .build_app(EngineOptions::default())
        .expect("builds");
    assert_eq!(
        app.world()
            .resource::<noctiluca_engine::supervise::Supervisor>()
            .watchdog,
        Some(Duration::from_millis(100))
    );
    assert!(received(&sock).is_empty(), "nothing before the first frame");
    run_for(
        &mut app,
        Duration::from_millis(500),
        Duration::from_millis(10),
    );
    let lines = received(&sock);
    assert_eq!(
        lines.iter().filter(|l| *l == "READY=1").count(),
        1,
        "{lines:?}"
    );
    // One every half interval: about 10 in half a second.
    let n = beats(&lines);
    assert!((6..=12).contains(&n), "{n} heartbeats: {lines:?}");
    assert!(
        lines.iter().any(|l| l.starts_with("STATUS=frame ")),
        "{lines:?}"
    );
    // The loop stalls: nothing at all.
    std::thread::sleep(Duration::from_millis(400));
    assert!(received(&sock).is_empty());
    // It goes on: heartbeats again, ready not again.
    run_for(
        &mut app,
        Duration::from_millis(200),
        Duration::from_millis(10),
    );
    let lines = received(&sock);
    assert!(
        beats(&lines) >= 2 && !lines.iter().any(|l| l == "READY=1"),
        "{lines:?}"
    );

    // Realtime, frames too slow for the clock: one step (1/60 s) per 50 ms frame, so
    // simulated time falls 1/30 s behind each frame; beyond max_lag the heartbeat stops.
    let mut app = plan("effects = [\"alpha\"]\n[clock]\nmax_steps_per_frame = 1\nmax_lag = 0.3\n")
        .expect("valid scene")
        .build_app(EngineOptions {
            clock_mode: ClockMode::Realtime,
            ..EngineOptions::default()
        })
        .expect("builds");
    run_for(
        &mut app,
        Duration::from_millis(300),
        Duration::from_millis(50),
    );
    let early = received(&sock);
    assert!(beats(&early) >= 1, "{early:?}");
    run_for(
        &mut app,
        Duration::from_millis(900),
        Duration::from_millis(50),
    );
    assert!(app.world().resource::<SimClock>().lag() > 0.3);
    run_for(
        &mut app,
        Duration::from_millis(400),
        Duration::from_millis(50),
    );
    let late = received(&sock);
    let stopped_at = late.iter().position(|l| l.contains("heartbeat stopped"));
    assert!(stopped_at.is_some(), "{late:?}");
    assert_eq!(
        beats(&late[stopped_at.unwrap()..]),
        0,
        "no heartbeat once behind: {late:?}"
    );
}
