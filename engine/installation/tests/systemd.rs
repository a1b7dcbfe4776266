//! The systemd units in `deploy/systemd/` pass `systemd-analyze verify` (no unknown keys, an
//! executable for every command), and the binary speaks the notify protocol end to end.
use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::process::Command;

fn repo() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../.."))
}

#[test]
fn the_units_pass_systemd_analyze_verify() {
    let dir = tempfile::tempdir().unwrap();
    let engine = env!("CARGO_BIN_EXE_noctiluca");
    // The capture binary is built beside it by a workspace build; any executable serves
    // the check of the template otherwise.
    let capture = Path::new(engine).with_file_name("noctiluca-capture");
    let capture = if capture.is_file() {
        capture.display().to_string()
    } else {
        engine.to_string()
    };
    let mut units = Vec::new();
    for (name, instance) in [
        ("noctiluca.service", "noctiluca.service"),
        (
            "noctiluca-capture@.service",
            "noctiluca-capture@cam0.service",
        ),
    ] {
        let text = std::fs::read_to_string(repo().join("deploy/systemd").join(name)).unwrap();
        // Installed binaries live in /usr/local/bin; here, the ones just built.
        let text = text
            .replace("/usr/local/bin/noctiluca-capture", &capture)
            .replace("/usr/local/bin/noctiluca", engine);
        let p = dir.path().join(instance);
        std::fs::write(&p, text).unwrap();
        units.push(p);
    }
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .args(&units)
        .output()
        .expect("systemd-analyze (Debian package systemd; .ci/setup installs it)");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    // Unknown keys and bad values are warnings only: none may be there.
    let ours: Vec<&str> = err
        .lines()
        .filter(|l| l.contains(dir.path().to_str().unwrap()))
        .collect();
    assert!(ours.is_empty(), "{}", ours.join("\n"));
    let unit = std::fs::read_to_string(repo().join("deploy/systemd/noctiluca.service")).unwrap();
    for key in ["Type=notify", "WatchdogSec=", "Restart=always", "WantedBy="] {
        assert!(unit.contains(key), "noctiluca.service lacks {key}");
    }
}

#[test]
fn a_run_under_a_service_manager_says_ready_and_stopping() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("notify");
    let sock = UnixDatagram::bind(&path).unwrap();
    sock.set_nonblocking(true).unwrap();
    let scene = dir.path().join("s.toml");
    std::fs::write(
        &scene,
        "effects = [\"water\"]\n[tank]\nmax = [0.4, 0.4, 0.2]\n[water]\nspacing = 0.04\n",
    )
    .unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_noctiluca"))
        .args([
            "run",
            scene.to_str().unwrap(),
            "--frames",
            "5",
            "--headless",
        ])
        .env("NOTIFY_SOCKET", &path)
        .env("WATCHDOG_USEC", "2000000")
        .env_remove("DISPLAY")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut lines = Vec::new();
    let mut buf = [0u8; 4096];
    while let Ok(n) = sock.recv(&mut buf) {
        lines.extend(String::from_utf8_lossy(&buf[..n]).lines().map(String::from));
    }
    let at = |k: &str| lines.iter().position(|l| l == k);
    let (ready, beat, stop) = (at("READY=1"), at("WATCHDOG=1"), at("STOPPING=1"));
    assert!(
        ready.is_some() && beat.is_some() && stop.is_some(),
        "{lines:?}"
    );
    assert!(ready < stop && beat < stop, "{lines:?}");
}
