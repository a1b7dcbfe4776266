//! The glow on real water, both backends: GPU and CPU agree, the light travels with its
//! particle, only what the parameters use is computed, hooks reach the emission, and the
//! three presets run in a scene and look different.
use std::path::{Path, PathBuf};

use glam::{Vec3, Vec4};
use noctiluca_engine::effect::EffectRegistry;
use noctiluca_engine::gpu::GpuContext;
use noctiluca_engine::prelude::*;
use noctiluca_glow::{Glow, GlowConfig};
use noctiluca_python::{GlowParams, HostConfig};
use noctiluca_signals::{Touch, TouchSource};
use noctiluca_sph::{Backend, FluidBlock, SolverKind, SphParams, Water, WaterConfig};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn water(backend: Backend, block_max: Vec3) -> (Water, Tank) {
    let tank = Tank::new(Vec3::ZERO, Vec3::new(0.6, 0.4, 0.2));
    let params = SphParams {
        solver: SolverKind::Wcsph,
        spacing: 0.02,
        ..SphParams::default()
    };
    let config = WaterConfig {
        backend,
        params,
        blocks: vec![FluidBlock {
            min: Vec3::ZERO,
            max: block_max,
            velocity: Vec3::ZERO,
        }],
        ..Default::default()
    };
    let ctx = (backend == Backend::Gpu).then(|| GpuContext::new().expect("GPU (lavapipe)"));
    (
        Water::new(config, &tank, ctx.as_ref()).expect("water"),
        tank,
    )
}

fn glow(params: GlowParams, water: &Water) -> Glow {
    Glow::new(
        &GlowConfig {
            params,
            pattern: None,
            host: HostConfig::default(),
        },
        water,
    )
    .expect("glow")
}

/// A glow running the pattern file `pattern` with the host's `host` settings.
fn glow_with_pattern(pattern: &std::path::Path, host: HostConfig, water: &Water) -> Glow {
    Glow::new(
        &GlowConfig {
            params: GlowParams::default(),
            pattern: Some(pattern.to_path_buf()),
            host,
        },
        water,
    )
    .expect("glow")
}

/// A host that looks for changes to the pattern file every 10 ms and gives hooks 2 s (the
/// reload tests: edits are seen at once, and a slow CI machine does not interrupt a hook).
fn quick_reloads() -> HostConfig {
    HostConfig {
        reload_interval: std::time::Duration::from_millis(10),
        hook_budget: std::time::Duration::from_secs(2),
        ..HostConfig::default()
    }
}

/// Runs `frames` frames; `touches(f)` gives frame f's touches.
fn run(water: &mut Water, glow: &mut Glow, frames: u32, touches: impl Fn(u32) -> Vec<Touch>) {
    let dt = 1.0 / 60.0;
    for f in 0..frames {
        let t = f as f64 * dt as f64;
        glow.prepare(water, t);
        water.advance(dt);
        glow.update(water, &touches(f), t, dt);
    }
}

fn touch(center: Vec3, radius: f32) -> Touch {
    Touch {
        center,
        radius,
        strength: 20.0,
        source: TouchSource::Script,
    }
}

#[test]
fn level_statistics_are_reduced_on_the_gpu_and_agree_with_the_cpu() {
    use noctiluca_signals::{LightStats, ParticleLight};
    let p = GlowParams {
        shear: false,
        ..GlowParams::default()
    };
    let max = Vec3::new(0.6, 0.1, 0.2);
    let (mut wc, _) = water(Backend::Cpu, max);
    let (mut wg, _) = water(Backend::Gpu, max);
    let (mut gc, mut gg) = (glow(p.clone(), &wc), glow(p, &wg));
    let c = Vec3::new(0.31, 0.05, 0.11);
    let threshold = 0.05;
    let (mut lc, mut lg) = (ParticleLight::default(), ParticleLight::default());
    let dt = 1.0 / 60.0;
    // What the GPU's statistics gave in the last frame's own publish (a fast GPU may
    // already be done with that frame's work there).
    let mut gpu_in_last_frame = None;
    for f in 0..8 {
        let t = f as f64 * dt as f64;
        let touches = if f < 3 {
            vec![touch(c, 2.34 * 0.02)]
        } else {
            vec![]
        };
        // The GPU idles between frames (as under a 60 Hz display): a frame three behind on
        // a loaded machine would find the readback's slots all in flight and not be read.
        wg.gpu().unwrap().context().wait();
        for (w, g, l) in [(&mut wc, &mut gc, &mut lc), (&mut wg, &mut gg, &mut lg)] {
            g.prepare(w, t);
            w.advance(dt);
            l.begin_frame();
            l.want_stats(threshold);
            g.want_stats(l.stats_wanted());
            g.update(w, &touches, t, dt);
            g.publish(l);
        }
        gpu_in_last_frame = lg.stats();
    }
    // The CPU answers in the frame; it is the statistics of its levels.
    let cpu = lc.stats().expect("the CPU's statistics of this frame");
    assert_eq!(cpu, LightStats::of(gc.levels(), threshold));
    assert!(cpu.count >= 20, "{} particles lit", cpu.count);
    // The GPU's come back later: once its work is done, the newest is this frame's,
    // unless the last frame's publish had already taken it (then nothing newer is left).
    wg.gpu().unwrap().context().wait();
    lg.begin_frame();
    lg.want_stats(threshold);
    gg.publish(&mut lg);
    let gpu = lg
        .stats()
        .or(gpu_in_last_frame)
        .expect("the GPU's statistics came back");
    assert_eq!(gpu.count, cpu.count);
    assert!(
        (gpu.sum - cpu.sum).abs() < 1e-4 * cpu.sum,
        "{gpu:?} vs {cpu:?}"
    );
    assert!((gpu.peak - cpu.peak).abs() < 1e-5, "{gpu:?} vs {cpu:?}");
}

#[test]
fn gpu_and_cpu_glow_agree() {
    // Water at rest (a full-width layer), lit by a touch: the same ids light up, equally.
    let p = GlowParams {
        shear: false,
        ..GlowParams::default()
    };
    let max = Vec3::new(0.6, 0.1, 0.2);
    let (mut wc, _) = water(Backend::Cpu, max);
    let (mut wg, _) = water(Backend::Gpu, max);
    let (mut gc, mut gg) = (glow(p.clone(), &wc), glow(p, &wg));
    // Radius between lattice distances √5 s and √6 s around a lattice point.
    let c = Vec3::new(0.31, 0.05, 0.11);
    let t = |f: u32| {
        if f < 3 {
            vec![touch(c, 2.34 * 0.02)]
        } else {
            vec![]
        }
    };
    run(&mut wc, &mut gc, 12, t);
    run(&mut wg, &mut gg, 12, t);
    let (lc, lg) = (gc.levels(), gg.levels());
    let lit = lc.iter().filter(|&&l| l > 0.01).count();
    assert!(lit >= 20, "{lit} particles lit");
    let worst = lc
        .iter()
        .zip(&lg)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f32::max);
    assert!(
        worst < 1e-4,
        "largest GPU−CPU difference of a level: {worst}"
    );
    // The emission, per slot, agrees once put in id order.
    let ids_c = wc.cpu().unwrap().particle_ids().to_vec();
    let ids_g = wg.gpu().unwrap().read_ids();
    let by_id = |e: Vec<Vec4>, ids: &[u32]| {
        let mut v = vec![Vec4::ZERO; e.len()];
        for (k, &id) in ids.iter().enumerate() {
            v[id as usize] = e[k];
        }
        v
    };
    let (ec, eg) = (
        by_id(gc.read_emission(), &ids_c),
        by_id(gg.read_emission(), &ids_g),
    );
    let worst = ec
        .iter()
        .zip(&eg)
        .map(|(a, b)| (*a - *b).abs().max_element())
        .fold(0.0, f32::max);
    assert!(worst < 1e-4, "largest GPU−CPU emission difference: {worst}");
}

#[test]
fn the_light_travels_with_its_particle() {
    for backend in [Backend::Cpu, Backend::Gpu] {
        // A dam break: particles move and are re-sorted every substep.
        let (mut w, _) = water(backend, Vec3::new(0.2, 0.3, 0.2));
        let mut g = glow(
            GlowParams {
                shear: false,
                decay: 5.0,
                refractory: 100.0,
                ..GlowParams::default()
            },
            &w,
        );
        let c = Vec3::new(0.1, 0.25, 0.1);
        run(&mut w, &mut g, 1, |_| vec![touch(c, 0.05)]);
        let levels = g.levels();
        let touched: Vec<usize> = (0..levels.len())
            .filter(|&i| levels[i] > 0.0 || g.states()[i].pending() > 0.0)
            .collect();
        assert!(touched.len() > 20, "{backend:?}: {} touched", touched.len());
        run(&mut w, &mut g, 40, |_| vec![]);
        let levels = g.levels();
        let lit: Vec<usize> = (0..levels.len()).filter(|&i| levels[i] > 1e-3).collect();
        assert_eq!(
            lit, touched,
            "{backend:?}: the lit particles are the touched ones"
        );
        // The emission follows them to wherever they are now (slot order).
        let (pos, ids) = match backend {
            Backend::Cpu => {
                let s = w.cpu().unwrap();
                (s.positions().to_vec(), s.particle_ids().to_vec())
            }
            Backend::Gpu => {
                let s = w.gpu().unwrap();
                (s.read_positions(), s.read_ids())
            }
        };
        let e = g.read_emission();
        let mut moved = 0.0f32;
        for (k, &id) in ids.iter().enumerate() {
            let bright = e[k].truncate().length() > 1e-3;
            assert_eq!(
                bright,
                touched.contains(&(id as usize)),
                "{backend:?}: slot {k}"
            );
            if bright {
                moved = moved.max((pos[k].truncate() - c).length());
            }
        }
        assert!(
            moved > 0.1,
            "{backend:?}: the lit water moved away ({moved} m)"
        );
    }
}

#[test]
fn shear_is_computed_only_when_the_parameters_use_it() {
    let max = Vec3::new(0.2, 0.3, 0.2);
    let (mut w, _) = water(Backend::Cpu, max);
    let mut g = glow(
        GlowParams {
            shear: false,
            ..GlowParams::default()
        },
        &w,
    );
    run(&mut w, &mut g, 5, |_| vec![]);
    assert!(w.cpu().unwrap().shear_rate().is_empty());
    assert!(
        g.levels().iter().all(|&l| l == 0.0),
        "no stimulus, no light"
    );
    let (mut w, _) = water(Backend::Cpu, max);
    let mut g = glow(GlowParams::default(), &w);
    run(&mut w, &mut g, 30, |_| vec![]);
    assert_eq!(w.cpu().unwrap().shear_rate().len(), w.len());
    // The collapsing column shears: some water flashes on its own.
    let lit = g.levels().iter().filter(|&&l| l > 0.01).count();
    assert!(lit > 10, "{lit} lit by shear");
}

fn registry() -> EffectRegistry {
    let mut r = EffectRegistry::new();
    r.register::<noctiluca_sph::SphPlugin>()
        .register::<noctiluca_glow::GlowPlugin>();
    r
}

/// A scene of a collapsing column (stirred water) with the given pattern file.
fn scene(dir: &Path, backend: &str, pattern: &Path) -> App {
    let text = format!(
        "name = \"t\"\neffects = [\"water\", \"glow\"]\n[tank]\nmax = [0.6, 0.4, 0.2]\n\
         [water]\nbackend = \"{backend}\"\nspacing = 0.025\n\
         [[water.block]]\nmax = [0.2, 0.3, 0.2]\n\
         [glow]\npattern = {:?}\nhook_budget_ms = 2000\n",
        pattern.display().to_string()
    );
    let path = dir.join("scene.toml");
    std::fs::write(&path, text).unwrap();
    let plan = ScenePlan::load(&path, &registry()).unwrap_or_else(|e| panic!("{e}"));
    plan.build_app(EngineOptions::default())
        .unwrap_or_else(|e| panic!("{e:?}"))
}

#[test]
fn hook_colours_reach_the_emission_on_both_backends() {
    let dir = tempfile::tempdir().unwrap();
    let pat = dir.path().join("green.py");
    std::fs::write(
        &pat,
        "import noctiluca as nl\npattern = nl.Pattern('green')\n\
         @pattern.on_frame\ndef f(frame):\n    frame.color[:] = (0.0, 1.0, 0.0)\n    frame.color[0] = (frame.position[0, 0], 0.0, 7.0)\n",
    )
    .unwrap();
    for backend in ["cpu", "gpu"] {
        let mut app = scene(dir.path(), backend, &pat);
        for _ in 0..3 {
            app.update();
        }
        let g = app.world().resource::<Glow>();
        assert_eq!(g.faults(), 0, "{:?}", g.last_fault());
        let e = g.read_emission();
        let w = app.world().resource::<Water>();
        let (pos, ids) = match w.backend() {
            Backend::Cpu => (
                w.cpu().unwrap().positions().to_vec(),
                w.cpu().unwrap().particle_ids().to_vec(),
            ),
            Backend::Gpu => (
                w.gpu().unwrap().read_positions(),
                w.gpu().unwrap().read_ids(),
            ),
        };
        for (k, &id) in ids.iter().enumerate() {
            if id == 0 {
                // Particle 0 was painted from its own position: the hook saw id order.
                assert!(
                    (e[k].x - pos[k].x).abs() < 0.05 && e[k].z == 7.0,
                    "{backend}: {:?}",
                    e[k]
                );
            } else {
                assert_eq!(e[k].truncate(), Vec3::Y, "{backend}: slot {k}");
            }
        }
    }
}

#[test]
fn a_faulty_hook_in_a_running_scene_is_reported_and_the_frames_go_on() {
    let dir = tempfile::tempdir().unwrap();
    let pat = dir.path().join("bad.py");
    std::fs::write(
        &pat,
        "import noctiluca as nl\npattern = nl.Pattern('bad')\n@pattern.on_frame\ndef f(frame):\n    raise ValueError('no colours today')\n",
    )
    .unwrap();
    let mut app = scene(dir.path(), "cpu", &pat);
    for _ in 0..5 {
        app.update();
    }
    let g = app.world().resource::<Glow>();
    assert_eq!(g.faults(), 1, "one fault, then the hook is off");
    assert!(!g.pattern().unwrap().frame_hook);
    let diag = app.world().resource::<Diagnostics>();
    let err = diag.last_error.as_deref().unwrap_or("");
    assert!(
        err.contains("bad.py:5: ValueError: no colours today"),
        "{err}"
    );
    // Frames 0…4 ran.
    assert_eq!(app.world().resource::<SimClock>().frame, 4);
}

#[test]
fn the_three_presets_run_and_look_different() {
    let dir = tempfile::tempdir().unwrap();
    let mut looks = Vec::new();
    for name in ["beautiful", "mystical", "fantastic"] {
        let pat = repo().join(format!("python/patterns/{name}.py"));
        let mut app = scene(dir.path(), "cpu", &pat);
        for _ in 0..45 {
            app.update();
        }
        let g = app.world().resource::<Glow>();
        assert_eq!(g.faults(), 0, "{name}: {:?}", g.last_fault());
        assert_eq!(g.pattern().map(|p| p.name.as_str()), Some(name));
        let e = g.read_emission();
        assert!(
            e.iter().all(|c| c.is_finite() && c.min_element() >= 0.0),
            "{name}"
        );
        let lit: Vec<Vec3> = e
            .iter()
            .map(|c| c.truncate())
            .filter(|c| c.length() > 0.02)
            .collect();
        assert!(lit.len() > 20, "{name}: {} particles lit", lit.len());
        // The look: mean chromaticity of the lit water, and how bright it is.
        let sum: Vec3 = lit.iter().copied().sum();
        let chroma = sum / sum.element_sum();
        let brightness = sum.element_sum() / lit.len() as f32;
        looks.push((name, chroma, brightness));
    }
    for i in 0..3 {
        for j in i + 1..3 {
            let (a, b) = (looks[i], looks[j]);
            let dc = (a.1 - b.1).length();
            let db = (a.2 / b.2).ln().abs();
            assert!(
                dc > 0.05 || db > 0.3,
                "{} and {} look alike: {looks:?}",
                a.0,
                b.0
            );
        }
    }
}

#[test]
fn a_broken_glow_section_names_every_field() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("bad.toml");
    std::fs::write(
        &path,
        "effects = [\"water\", \"glow\"]\n[water]\nspacing = 0.05\n[glow]\ndecay = -1.0\n\
         colour = \"blue\"\npattern = \"nope.py\"\n[[glow.ramp]]\nlevel = 2.0\ncolour = \"#ffffff\"\n",
    )
    .unwrap();
    let err = ScenePlan::load(&path, &registry()).unwrap_err().to_string();
    for want in [
        "bad.toml:5:9: `glow.decay`: decay = -1",
        "bad.toml:6:10: `glow.colour`",
        "bad.toml:7:11: `glow.pattern`: pattern file",
        "`glow.ramp[0].level`",
    ] {
        assert!(err.contains(want), "missing {want:?} in\n{err}");
    }
}

/// Frames of a glow whose pattern is reloaded, mid-run, to one whose hook fails: no frame
/// ever shows the failed pattern's colours (blue), not even the one it failed in; the
/// pattern kept instead (red, or green from its own hook) shows throughout.
#[test]
fn a_reload_to_a_failing_pattern_never_shows_its_colours() {
    let good_declarative = "import noctiluca as nl\npattern = nl.Pattern('good', colour='#ff0000', ambient=1.0, brightness=0.0)\n";
    let good_hook = "import noctiluca as nl\npattern = nl.Pattern('good', colour='#ff0000', ambient=1.0, brightness=0.0)\n\
                     @pattern.on_frame\ndef f(frame):\n    frame.color[:] = (0.0, 1.0, 0.0)\n";
    let bad = "import noctiluca as nl\npattern = nl.Pattern('bad', colour='#0000ff', ambient=1.0, brightness=0.0)\n\
               @pattern.on_frame\ndef f(frame):\n    raise RuntimeError('broken')\n";
    for (backend, good, kept) in [
        (Backend::Cpu, good_declarative, Vec3::X),
        (Backend::Cpu, good_hook, Vec3::Y),
        (Backend::Gpu, good_hook, Vec3::Y),
    ] {
        let dir = tempfile::tempdir().unwrap();
        let pat = dir.path().join("p.py");
        std::fs::write(&pat, good).unwrap();
        let (mut w, _) = water(backend, Vec3::new(0.1, 0.1, 0.1));
        let mut g = glow_with_pattern(&pat, quick_reloads(), &w);
        let dt = 1.0 / 60.0;
        let mut frame = 0u32;
        let mut step = |w: &mut Water, g: &mut Glow| {
            let t = frame as f64 * dt as f64;
            g.prepare(w, t);
            w.advance(dt);
            g.update(w, &[], t, dt);
            frame += 1;
            let e = g.read_emission();
            let want = kept.extend(1.0);
            assert!(
                e.iter().all(|c| (*c - want).abs().max_element() < 1e-5),
                "{backend:?}, frame {frame}: {:?} instead of {want:?}",
                e[0]
            );
        };
        for _ in 0..3 {
            step(&mut w, &mut g);
        }
        std::fs::write(&pat, bad).unwrap();
        let t0 = std::time::Instant::now();
        while g.faults() == 0 && t0.elapsed() < std::time::Duration::from_secs(10) {
            step(&mut w, &mut g);
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(g.faults(), 1, "{backend:?}: the reload ran and failed");
        assert!(
            g.last_fault()
                .unwrap()
                .to_string()
                .contains("RuntimeError: broken"),
            "{:?}",
            g.last_fault()
        );
        for _ in 0..3 {
            step(&mut w, &mut g);
        }
        assert_eq!(g.pattern().unwrap().name, "good");
    }
}

/// A pattern with a frame hook is reloaded to a file that does not load (a syntax error),
/// then to a good one: the failed load is reported as a fault with its line, though its
/// reply arrives while the engine waits for a frame hook, and the good one becomes active.
#[test]
fn a_failed_reload_of_a_pattern_with_a_frame_hook_is_reported() {
    let hook = |name: &str| {
        format!(
            "import noctiluca as nl\npattern = nl.Pattern('{name}', colour='#ff0000')\n\
             @pattern.on_frame\ndef f(frame):\n    frame.color[:] = (0.0, 1.0, 0.0)\n"
        )
    };
    let dir = tempfile::tempdir().unwrap();
    let pat = dir.path().join("p.py");
    std::fs::write(&pat, hook("first")).unwrap();
    let (mut w, _) = water(Backend::Cpu, Vec3::new(0.1, 0.1, 0.1));
    let mut g = glow_with_pattern(&pat, quick_reloads(), &w);
    let dt = 1.0 / 60.0;
    let mut t = 0.0;
    let mut until = |w: &mut Water, g: &mut Glow, done: &dyn Fn(&Glow) -> bool| {
        let t0 = std::time::Instant::now();
        while !done(g) && t0.elapsed() < std::time::Duration::from_secs(10) {
            g.prepare(w, t);
            w.advance(dt);
            g.update(w, &[], t, dt);
            t += dt as f64;
            std::thread::sleep(std::time::Duration::from_millis(2));
        }
    };
    let three = std::cell::Cell::new(0);
    until(&mut w, &mut g, &|_| {
        three.set(three.get() + 1);
        three.get() > 3
    });
    std::fs::write(&pat, hook("second") + "x = (\n").unwrap();
    until(&mut w, &mut g, &|g| g.faults() > 0);
    assert_eq!(g.faults(), 1, "the failed reload was not reported");
    let fault = g.last_fault().unwrap().to_string();
    assert!(
        fault.contains("p.py:6") && fault.contains("SyntaxError"),
        "{fault}"
    );
    assert_eq!(g.pattern().unwrap().name, "first");
    std::fs::write(&pat, hook("third")).unwrap();
    until(&mut w, &mut g, &|g| {
        g.pattern().is_some_and(|p| p.name == "third")
    });
    assert_eq!(g.pattern().unwrap().name, "third");
    assert_eq!(g.faults(), 1);
}

/// A frame hook blocked where Python cannot interrupt it (inside `time.sleep`) overruns
/// its budget and keeps the frame's arrays: the glow goes on with the declarative colours
/// of the pattern, frame after frame, and never indexes the arrays it no longer has.
#[test]
fn a_hook_stuck_past_its_budget_leaves_the_declarative_colours() {
    let dir = tempfile::tempdir().unwrap();
    let pat = dir.path().join("p.py");
    std::fs::write(
        &pat,
        "import time\nimport noctiluca as nl\n\
         pattern = nl.Pattern('stuck', colour='#ff0000', ambient=1.0, brightness=0.0)\n\
         @pattern.on_frame\ndef f(frame):\n    time.sleep(0.6)\n",
    )
    .unwrap();
    for backend in [Backend::Cpu, Backend::Gpu] {
        let (mut w, _) = water(backend, Vec3::new(0.1, 0.1, 0.1));
        let mut g = glow_with_pattern(
            &pat,
            HostConfig {
                hook_budget: std::time::Duration::from_millis(20),
                ..HostConfig::default()
            },
            &w,
        );
        let dt = 1.0 / 60.0;
        for frame in 0..6 {
            let t = frame as f64 * dt as f64;
            g.prepare(&mut w, t);
            w.advance(dt);
            g.update(&w, &[], t, dt);
            let e = g.read_emission();
            assert!(
                e.iter()
                    .all(|c| (*c - Vec3::X.extend(1.0)).abs().max_element() < 1e-5),
                "{backend:?}, frame {frame}: {:?}",
                e[0]
            );
        }
        assert!(g.faults() >= 1, "{backend:?}: the overrun was not reported");
        // Let the sleeping hook return before the next backend's interpreter work.
        std::thread::sleep(std::time::Duration::from_millis(700));
    }
}
