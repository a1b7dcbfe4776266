//! OSC into a running scene: each change reaches its owner and takes, checked with the
//! scene's rules (a refused one changes nothing), a pattern is switched by name, and a
//! touch lights the water.
use std::net::UdpSocket;

use noctiluca_control::Control;
use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::SourceFile;
use noctiluca_glow::Glow;
use noctiluca_render::Renderer;
use noctiluca_sph::Water;
use rosc::{OscMessage, OscPacket, OscType};

fn registry() -> EffectRegistry {
    let mut r = EffectRegistry::new();
    r.register::<noctiluca_sph::SphPlugin>()
        .register::<noctiluca_glow::GlowPlugin>()
        .register::<noctiluca_render::RenderPlugin>()
        .register::<noctiluca_control::ControlPlugin>();
    r
}

fn send(to: std::net::SocketAddr, addr: &str, args: Vec<OscType>) {
    let s = UdpSocket::bind("127.0.0.1:0").unwrap();
    let bytes = rosc::encoder::encode(&OscPacket::Message(OscMessage {
        addr: addr.into(),
        args,
    }))
    .unwrap();
    s.send_to(&bytes, to).unwrap();
}

/// Frames until `done` holds (at most 50), so a datagram in flight is not missed.
fn until(app: &mut App, done: impl Fn(&World) -> bool) {
    for _ in 0..50 {
        app.update();
        if done(app.world()) {
            return;
        }
        std::thread::sleep(std::time::Duration::from_millis(5));
    }
    panic!("the change never arrived");
}

#[test]
fn osc_changes_take_with_the_scenes_rules_and_a_touch_lights_the_water() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(
        dir.path().join("calm.py"),
        "import noctiluca as nl\npattern = nl.Pattern('calm', decay=0.2)\n",
    )
    .unwrap();
    std::fs::write(
        dir.path().join("storm.py"),
        "import noctiluca as nl\npattern = nl.Pattern('storm', decay=1.5)\n",
    )
    .unwrap();
    let text = format!(
        "effects = [\"water\", \"glow\", \"render\", \"control\"]\n[tank]\nmax = [0.4, 0.3, 0.1]\n\
         [output]\nwidth = 64\nheight = 36\n\
         [water]\nspacing = 0.02\n[[water.block]]\nmax = [0.4, 0.1, 0.1]\n\
         [glow]\npattern = {:?}\nshear = false\n\
         [control]\nlisten = \"127.0.0.1:0\"\n",
        dir.path().join("calm.py").display().to_string()
    );
    let plan = ScenePlan::parse(
        SourceFile::new(dir.path().join("s.toml"), text),
        &registry(),
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let mut app = plan.build_app(EngineOptions::default()).unwrap();
    app.update();
    let to = app.world().resource::<Control>().local_addr().unwrap();

    // A glow parameter over the pattern's, render's exposure, the water's gravity.
    send(to, "/noctiluca/set/glow/decay", vec![OscType::Float(0.75)]);
    send(
        to,
        "/noctiluca/set/render/exposure",
        vec![OscType::Float(3.0)],
    );
    send(
        to,
        "/noctiluca/set/water/gravity",
        vec![OscType::Float(0.0), OscType::Float(-4.0), OscType::Int(0)],
    );
    until(&mut app, |w| w.resource::<Control>().applied == 3);
    assert_eq!(app.world().resource::<Glow>().params().decay, 0.75);
    assert_eq!(app.world().resource::<Renderer>().settings.exposure, 3.0);
    assert_eq!(
        app.world().resource::<Water>().config.params.gravity,
        glam::Vec3::new(0.0, -4.0, 0.0)
    );
    // The change holds over the pattern's own parameters frame after frame.
    app.update();
    assert_eq!(app.world().resource::<Glow>().params().decay, 0.75);

    // Refused with the scene's rules, and nothing changes: out of range, not settable,
    // the wrong solver's viscosity (the scene's is wcsph), a missing pattern.
    send(to, "/noctiluca/set/glow/decay", vec![OscType::Float(-1.0)]);
    send(
        to,
        "/noctiluca/set/render/splat_radius",
        vec![OscType::Float(0.1)],
    );
    send(to, "/noctiluca/set/water/xsph", vec![OscType::Float(0.1)]);
    send(
        to,
        "/noctiluca/set/render/bloom",
        vec![OscType::Float(99.0)],
    );
    send(
        to,
        "/noctiluca/pattern",
        vec![OscType::String("nope".into())],
    );
    until(&mut app, |w| w.resource::<Control>().refused == 5);
    assert_eq!(app.world().resource::<Glow>().params().decay, 0.75);
    let r = app.world().resource::<Renderer>();
    assert!(r.settings.bloom < 10.0);
    let recent: Vec<String> = app
        .world()
        .resource::<Control>()
        .recent
        .iter()
        .cloned()
        .collect();
    let said = |what: &str| {
        recent
            .iter()
            .any(|l| l.starts_with("refused") && l.contains(what))
    };
    assert!(said("`glow.decay`: decay = -1: must be ≥"), "{recent:#?}");
    assert!(
        said("`render.splat_radius` cannot be set live"),
        "{recent:#?}"
    );
    assert!(said("only the pbf solver smooths with XSPH"), "{recent:#?}");
    assert!(
        said("`render.bloom`: value 99 is out of range"),
        "{recent:#?}"
    );
    assert!(
        said("no pattern file nope.py") && said("storm.py"),
        "{recent:#?}"
    );

    // A pattern by name: its own parameters replace the live ones.
    send(
        to,
        "/noctiluca/pattern",
        vec![OscType::String("storm".into())],
    );
    until(&mut app, |w| {
        w.resource::<Glow>()
            .pattern()
            .is_some_and(|p| p.name == "storm")
    });
    app.update();
    assert_eq!(app.world().resource::<Glow>().params().decay, 1.5);

    // A touch in the middle of the water lights it (shear is off: nothing else would).
    let lit = |w: &World| {
        w.resource::<Glow>()
            .levels()
            .iter()
            .filter(|&&l| l > 0.01)
            .count()
    };
    assert_eq!(lit(app.world()), 0);
    send(
        to,
        "/noctiluca/touch",
        vec![
            OscType::Float(0.2),
            OscType::Float(0.05),
            OscType::Float(0.05),
            OscType::Float(50.0),
            OscType::Float(0.08),
        ],
    );
    until(&mut app, |w| w.resource::<Control>().touches == 1);
    for _ in 0..10 {
        app.update();
    }
    assert!(lit(app.world()) > 0, "the touch lit no particle");
}
