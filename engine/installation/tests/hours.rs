//! Opening hours: outside them the installation idles dark at a frame or two a second,
//! simulated time standing still, and resumes on time where it stopped (not behind the
//! clock); bad hours are refused at `check`.

mod common;

use common::{noctiluca, show};

/// The local time of day `offset` seconds from now, as `[hours]` writes it.
fn at(offset: i64) -> String {
    let t = chrono::Local::now() + chrono::Duration::seconds(offset);
    t.format("%H:%M:%S").to_string()
}

#[test]
fn outside_the_opening_hours_the_scene_idles_dark_and_resumes_on_time() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("hours.toml");
    // Open now, closed from 3 s to 7 s from now, open again after. A frame may catch up
    // 16 steps (a quarter second), so a busy machine's stalls are not dropped as lag.
    let (close, reopen) = (3, 7);
    std::fs::write(
        &scene,
        format!(
            "name = \"hours\"\neffects = [\"water\", \"render\"]\n\
             [tank]\nmax = [0.4, 0.4, 0.2]\n[output]\nwidth = 64\nheight = 48\n\
             [water]\nspacing = 0.04\n[[water.block]]\nmax = [0.2, 0.2, 0.2]\n\
             [clock]\nmax_steps_per_frame = 16\n\
             [hours]\nopen = [\"{}-{}\", \"{}-{}\"]\nclosed_fps = 2\n",
            at(-3600),
            at(close),
            at(reopen),
            at(7200)
        ),
    )
    .unwrap();
    let (frames, stats, health) = (
        dir.path().join("frames"),
        dir.path().join("stats.json"),
        dir.path().join("health.json"),
    );
    let t0 = std::time::Instant::now();
    let out = noctiluca()
        .args([
            "run",
            scene.to_str().unwrap(),
            "--realtime",
            "--seconds",
            "6",
            "--out",
        ])
        .arg(&frames)
        .arg("--stats")
        .arg(&stats)
        .arg("--health")
        .arg(&health)
        .output()
        .unwrap();
    let wall = t0.elapsed().as_secs_f64();
    assert!(out.status.success(), "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("opening hours: closed; idling dark"),
        "{}",
        show(&out)
    );
    assert!(
        err.contains("opening hours: open; the scene goes on"),
        "{}",
        show(&out)
    );
    // 6 simulated seconds took about 6 + 4 closed wall seconds: the clock stood still.
    assert!((9.0..16.0).contains(&wall), "{wall} s");
    // Closed frames drew nothing, two a second.
    let stats: serde_json::Value = serde_json::from_slice(&std::fs::read(&stats).unwrap()).unwrap();
    let drawn = std::fs::read_dir(&frames).unwrap().count() as u64;
    let closed = stats["frames"].as_u64().unwrap() - drawn;
    assert!(
        (5..=11).contains(&closed),
        "{closed} closed frames of {stats}"
    );
    // Open again and not behind: the closed 4 s are owed nothing (a clock that counted
    // them would be 4 s behind; the unit test `reopening_after_closed_frames_adds_no_lag`
    // pins the exact step).
    let health: serde_json::Value =
        serde_json::from_slice(&std::fs::read(&health).unwrap()).unwrap();
    assert_eq!(health["open"], true, "{health}");
    assert!(health["lag_s"].as_f64().unwrap() < 2.0, "{health}");
}

#[test]
fn bad_opening_hours_are_refused_at_check() {
    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("bad_hours.toml");
    std::fs::write(
        &scene,
        "effects = [\"water\"]\n[hours]\nopen = [\"10:00-18:00\", \"25:00-26:00\"]\ndays = [\"mon\", \"funday\"]\n",
    )
    .unwrap();
    let out = noctiluca().arg("check").arg(&scene).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{}", show(&out));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad_hours.toml:3:") && err.contains("`hours.open[1]`"),
        "{err}"
    );
    assert!(err.contains("not a time of day"), "{err}");
    assert!(
        err.contains("`hours.days[1]`") && err.contains("unknown day \"funday\""),
        "{err}"
    );
}
