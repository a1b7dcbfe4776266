//! A real OSC receiver (a UDP socket, decoded with rosc) against a scene with `sound`.
use std::net::UdpSocket;
use std::time::{Duration, Instant};

use glam::Vec3;
use noctiluca_engine::effect::EffectRegistry;
use noctiluca_engine::prelude::*;
use noctiluca_signals::{Touch, TouchSource, VelocityInput};
use rosc::{OscPacket, OscType};

fn registry() -> EffectRegistry {
    let mut r = EffectRegistry::new();
    r.register::<noctiluca_sph::SphPlugin>()
        .register::<noctiluca_glow::GlowPlugin>()
        .register::<noctiluca_sound::SoundPlugin>();
    r
}

fn scene(dir: &std::path::Path, targets: &str) -> App {
    let text = format!(
        "effects = [\"water\", \"glow\", \"sound\"]\n[tank]\nmax = [0.6, 0.3, 0.3]\n\
         [water]\nspacing = 0.03\n[[water.block]]\nmax = [0.6, 0.15, 0.3]\n\
         [sound]\ntargets = [{targets}]\nrate = 30\nsmoothing = 0.05\nrecord = \"sound.jsonl\"\n"
    );
    let p = dir.join("s.toml");
    std::fs::write(&p, text).unwrap();
    let plan = ScenePlan::load(&p, &registry()).unwrap_or_else(|e| panic!("{e}"));
    plan.build_app(EngineOptions::default())
        .unwrap_or_else(|e| panic!("{e:?}"))
}

fn receiver() -> (UdpSocket, String) {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    s.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let addr = s.local_addr().unwrap().to_string();
    (s, addr)
}

/// Every bundle that has arrived, as (address → args) lists, but the health report's
/// (once a wall second, not a parameter update; `health_is_reported…` in the CLI tests).
fn drain(s: &UdpSocket) -> Vec<Vec<(String, Vec<OscType>)>> {
    let mut out = Vec::new();
    let mut buf = [0u8; 65536];
    while let Ok(n) = s.recv(&mut buf) {
        let (_, p) = rosc::decoder::decode_udp(&buf[..n]).expect("a valid OSC packet");
        let OscPacket::Bundle(b) = p else {
            panic!("expected a bundle, got {p:?}")
        };
        let messages: Vec<(String, Vec<OscType>)> = b
            .content
            .into_iter()
            .map(|c| match c {
                OscPacket::Message(m) => (m.addr, m.args),
                other => panic!("nested {other:?}"),
            })
            .collect();
        if !messages.iter().all(|(a, _)| a == "/noctiluca/health") {
            out.push(messages);
        }
        s.set_read_timeout(Some(Duration::from_millis(20))).unwrap();
    }
    s.set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    out
}

fn float(b: &[(String, Vec<OscType>)], addr: &str) -> f32 {
    match b.iter().find(|(a, _)| a == addr).map(|(_, v)| v.as_slice()) {
        Some([OscType::Float(x)]) => *x,
        other => panic!("{addr}: {other:?}"),
    }
}

#[test]
fn parameters_rise_with_a_stir_and_fall_after_it() {
    let dir = tempfile::tempdir().unwrap();
    let (rx, addr) = receiver();
    let mut app = scene(dir.path(), &format!("{addr:?}"));
    for _ in 0..30 {
        app.update();
    }
    let still = drain(&rx);
    // 30 frames of 1/60 s at 30 updates per second.
    assert!(
        (14..=16).contains(&still.len()),
        "{} bundles for 0.5 s at 30 Hz",
        still.len()
    );
    let b = still.last().unwrap();
    // Every documented address, with its types.
    for (addr, ty) in [
        ("/noctiluca/time", "f"),
        ("/noctiluca/glow/count", "i"),
        ("/noctiluca/glow/fraction", "f"),
        ("/noctiluca/glow/mean", "f"),
        ("/noctiluca/glow/peak", "f"),
        ("/noctiluca/glow/total", "f"),
        ("/noctiluca/flow/mean", "f"),
        ("/noctiluca/flow/max", "f"),
        ("/noctiluca/flow/energy", "f"),
        ("/noctiluca/touch/count", "i"),
    ] {
        let args = &b
            .iter()
            .find(|(a, _)| a == addr)
            .unwrap_or_else(|| panic!("{addr} missing"))
            .1;
        let got: String = args
            .iter()
            .map(|a| match a {
                OscType::Float(_) => 'f',
                OscType::Int(_) => 'i',
                _ => '?',
            })
            .collect();
        assert_eq!(got, ty, "{addr}");
    }
    let dark = float(b, "/noctiluca/glow/mean");
    assert!(dark < 0.01, "still water glows: {dark}");
    let calm = float(b, "/noctiluca/flow/mean");
    // Stir: a hand-sized region driven at 1 m/s, touching the glow.
    let c = Vec3::new(0.3, 0.08, 0.15);
    for _ in 0..30 {
        app.world_mut().write_message(VelocityInput {
            center: c,
            radius: 0.08,
            velocity: Vec3::new(1.0, 0.0, 0.0),
            rate: 60.0,
        });
        app.world_mut().write_message(Touch {
            center: c,
            radius: 0.08,
            strength: 10.0,
            source: TouchSource::Script,
        });
        app.update();
    }
    let stir = drain(&rx);
    let b = stir.last().unwrap();
    let (lit, fast) = (
        float(b, "/noctiluca/glow/mean"),
        float(b, "/noctiluca/flow/mean"),
    );
    assert!(
        lit > 0.02 && lit > 10.0 * dark.max(1e-4),
        "light {dark} → {lit}"
    );
    assert!(fast > calm + 0.05, "flow {calm} → {fast}");
    // Released (no more inputs): the light fades with the flash decay, the flow calms down.
    for _ in 0..120 {
        app.update();
    }
    let after = drain(&rx);
    let b = after.last().unwrap();
    let (faded, calmer) = (
        float(b, "/noctiluca/glow/mean"),
        float(b, "/noctiluca/flow/mean"),
    );
    assert!(faded < 0.3 * lit, "light {lit} → {faded}");
    assert!(calmer < fast, "flow {fast} → {calmer}");
    // The recording holds every update.
    let lines = std::fs::read_to_string(dir.path().join("sound.jsonl")).unwrap();
    let n = lines.lines().count();
    assert_eq!(
        n,
        still.len() + stir.len() + after.len(),
        "one line per bundle"
    );
    let last: serde_json::Value = serde_json::from_str(lines.lines().last().unwrap()).unwrap();
    assert!((last["glow_mean"].as_f64().unwrap() - faded as f64).abs() < 1e-6);
}

#[test]
fn an_unreachable_target_never_stalls_a_frame() {
    let dir = tempfile::tempdir().unwrap();
    let (rx, addr) = receiver();
    // A blackholed address first, then the live receiver.
    let mut app = scene(
        dir.path(),
        &format!("\"10.255.255.1:57120\", \"127.0.0.1:9\", {addr:?}"),
    );
    let mut worst = Duration::ZERO;
    for _ in 0..20 {
        let t = Instant::now();
        app.update();
        worst = worst.max(t.elapsed());
    }
    assert!(worst < Duration::from_secs(1), "a frame took {worst:?}");
    assert!(
        drain(&rx).len() >= 9,
        "the reachable target still gets its bundles"
    );
}

#[test]
fn malformed_targets_and_prefixes_are_errors_at_load() {
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("bad.toml");
    std::fs::write(
        &p,
        "effects = [\"water\", \"sound\"]\n[water]\nspacing = 0.05\n[sound]\ntargets = [\"127.0.0.1\", \"127.0.0.1:99999\"]\nprefix = \"no slash\"\n",
    )
    .unwrap();
    let e = ScenePlan::load(&p, &registry()).unwrap_err().to_string();
    assert!(
        e.contains("`sound.targets`") && e.contains("\"127.0.0.1\""),
        "{e}"
    );
    assert!(e.contains("99999"), "{e}");
    assert!(
        e.contains("`sound.prefix`") && e.contains("starts with '/'"),
        "{e}"
    );
}

#[test]
fn the_python_osc_receiver_example_hears_the_engine() {
    let dir = tempfile::tempdir().unwrap();
    let port = {
        let s = UdpSocket::bind("127.0.0.1:0").unwrap();
        s.local_addr().unwrap().port()
    };
    let script =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../python/examples/osc_receiver.py");
    let child = std::process::Command::new(
        std::env::var("PYO3_PYTHON").unwrap_or_else(|_| "python3".into()),
    )
    .arg(&script)
    .args(["--port", &port.to_string(), "--seconds", "3"])
    .stdout(std::process::Stdio::piped())
    .stderr(std::process::Stdio::piped())
    .spawn()
    .expect("python3");
    // Let it bind, then send for a couple of seconds.
    std::thread::sleep(Duration::from_millis(700));
    let mut app = scene(dir.path(), &format!("\"127.0.0.1:{port}\""));
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_millis(1800) {
        app.update();
        std::thread::sleep(Duration::from_millis(10));
    }
    let out = child.wait_with_output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(
        text.contains("listening on")
            && text
                .lines()
                .any(|l| l.starts_with("glow ") && l.contains("flow")),
        "stdout: {text}\nstderr: {}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// A ball dropped onto the tank's dry floor is heard: one `/noctiluca/prop/impact` with its
/// name, what it struck, its speed and where (normalised over the tank), at once rather
/// than on the bundle schedule.
#[test]
fn a_prop_impact_is_sent_as_it_happens() {
    let dir = tempfile::tempdir().unwrap();
    let (rx, addr) = receiver();
    let text = format!(
        "effects = [\"water\", \"props\", \"sound\"]\n[tank]\nmax = [0.6, 0.4, 0.3]\n\
         [water]\nspacing = 0.03\n[[water.block]]\nmax = [0.1, 0.1, 0.1]\n\
         [[props.prop]]\nname = \"ball\"\nshape = \"ball\"\nradius = 0.04\ndensity = 500\n\
         position = [0.4, 0.3, 0.15]\n\
         [sound]\ntargets = [\"{addr}\"]\nrate = 5\n"
    );
    let p = dir.path().join("s.toml");
    std::fs::write(&p, text).unwrap();
    let mut r = registry();
    r.register::<noctiluca_props::PropsPlugin>();
    let plan = ScenePlan::load(&p, &r).unwrap_or_else(|e| panic!("{e}"));
    let mut app = plan.build_app(EngineOptions::default()).unwrap();
    let mut impacts = Vec::new();
    for _ in 0..40 {
        app.update();
        for b in drain(&rx) {
            impacts.extend(
                b.into_iter()
                    .filter(|(a, _)| a == "/noctiluca/prop/impact")
                    .map(|(_, args)| args),
            );
        }
        if !impacts.is_empty() {
            break;
        }
    }
    let first = impacts.first().expect("the fall was heard");
    let [
        OscType::String(prop),
        OscType::String(other),
        OscType::Float(speed),
        OscType::Float(x),
        OscType::Float(y),
        OscType::Float(_z),
    ] = first.as_slice()
    else {
        panic!("{first:?}")
    };
    assert_eq!((prop.as_str(), other.as_str()), ("ball", "tank"));
    let expected = (2.0f32 * 9.81 * 0.26).sqrt();
    assert!(
        (speed - expected).abs() < 0.2 * expected,
        "{speed} vs {expected}"
    );
    assert!(y.abs() < 0.05 && (x - 0.4 / 0.6).abs() < 0.05, "{x} {y}");
}
