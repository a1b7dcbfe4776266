//! What the installation's end-to-end tests share: the binary, its output for a failed
//! assertion, and a private X server.
#![allow(dead_code)] // each test file uses its part

use std::process::{Child, Command, Output, Stdio};
use std::time::Duration;

/// The `noctiluca` binary, headless whatever the developer's session has.
pub fn noctiluca() -> Command {
    let mut c = Command::new(env!("CARGO_BIN_EXE_noctiluca"));
    c.env_remove("DISPLAY")
        .env_remove("WAYLAND_DISPLAY")
        .env_remove("RUST_LOG");
    c
}

/// A finished run's exit status and output, for an assertion's message.
pub fn show(out: &Output) -> String {
    format!(
        "status {:?}\n--- stdout\n{}\n--- stderr\n{}",
        out.status.code(),
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// A private Xvfb server (800×600) on a display of its own, stopped when dropped.
pub struct Xvfb {
    child: Child,
    pub display: String,
}

impl Xvfb {
    /// Starts one on display `:100 + (pid + offset) % 800` (tests running at once take
    /// different offsets); `None`, saying so, where Xvfb is not installed (`.ci/setup`
    /// installs it).
    pub fn start(offset: u32) -> Option<Xvfb> {
        if Command::new("Xvfb")
            .arg("-help")
            .stderr(Stdio::null())
            .status()
            .is_err()
        {
            eprintln!("skipped: Xvfb is not installed");
            return None;
        }
        let display = format!(":{}", 100 + (std::process::id() + offset) % 800);
        let child = Command::new("Xvfb")
            .args([&display, "-screen", "0", "800x600x24", "-nolisten", "tcp"])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        // Ready once its socket takes a connection: polled, not a fixed wait, which a
        // loaded machine can outlast (a stale socket of an earlier server refuses).
        let socket = format!("/tmp/.X11-unix/X{}", &display[1..]);
        let deadline = std::time::Instant::now() + Duration::from_secs(20);
        while std::os::unix::net::UnixStream::connect(&socket).is_err()
            && std::time::Instant::now() < deadline
        {
            std::thread::sleep(Duration::from_millis(20));
        }
        Some(Xvfb { child, display })
    }
}

impl Drop for Xvfb {
    fn drop(&mut self) {
        self.child.kill().ok();
        self.child.wait().ok();
    }
}
