//! The export read back by a real reader (meshio, as ParaView-style tools read PLY): the
//! files are there for every `every`-th frame, and their particles are the water's and the
//! light's, by particle id, on both backends.
use std::path::Path;
use std::process::Command;

use noctiluca_engine::prelude::*;
use noctiluca_engine::scene::SourceFile;
use noctiluca_export::{ExportLog, ExportPlugin, frame_path};
use noctiluca_signals::{Emission, ParticleLight};
use noctiluca_sph::Water;

fn registry() -> EffectRegistry {
    let mut r = EffectRegistry::new();
    r.register::<noctiluca_sph::SphPlugin>()
        .register::<noctiluca_glow::GlowPlugin>();
    r
}

/// A collapsing column with a glow that varies per particle (its light follows the shear).
fn scene(backend: &str) -> String {
    format!(
        "effects = [\"water\", \"glow\"]\n[tank]\nmax = [0.4, 0.3, 0.1]\n\
         [water]\nbackend = \"{backend}\"\nspacing = 0.02\n\
         [[water.block]]\nmax = [0.1, 0.2, 0.1]\n\
         [glow]\nthreshold = 0.001\nambient = 0.05\nbrightness = 2.0\n"
    )
}

/// `meshio.read(path)` as JSON: points and point data.
fn read_with_meshio(path: &Path) -> serde_json::Value {
    let py = std::env::var("PYO3_PYTHON").unwrap_or_else(|_| "python3".into());
    let out = Command::new(py)
        .args([
            "-c",
            "import json, sys, meshio\n\
             m = meshio.read(sys.argv[1])\n\
             print(json.dumps({'points': m.points.tolist(),\n\
                               'data': {k: v.tolist() for k, v in m.point_data.items()}}))",
        ])
        .arg(path)
        .output()
        .expect("python3");
    assert!(
        out.status.success(),
        "meshio could not read {}: {}",
        path.display(),
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("json")
}

fn column(v: &serde_json::Value, name: &str) -> Vec<f64> {
    v["data"][name]
        .as_array()
        .unwrap_or_else(|| {
            panic!(
                "no {name} in {:?}",
                v["data"].as_object().map(|o| o.keys().collect::<Vec<_>>())
            )
        })
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

#[test]
fn exported_frames_read_back_with_meshio_hold_the_waters_particles_by_id() {
    for backend in ["cpu", "gpu"] {
        let dir = tempfile::tempdir().unwrap();
        let plan =
            ScenePlan::parse(SourceFile::new("export.toml", scene(backend)), &registry()).unwrap();
        let export = ExportPlugin::new(dir.path(), 2).unwrap();
        let mut app = plan
            .build_app_with(EngineOptions::default(), |app| {
                app.add_plugins(export);
            })
            .unwrap();
        for _ in 0..5 {
            app.update();
        }
        // Frames 0, 2 and 4, nothing else.
        let mut names: Vec<String> = std::fs::read_dir(dir.path())
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(
            names,
            [
                "particles_000000.ply",
                "particles_000002.ply",
                "particles_000004.ply"
            ],
            "{backend}"
        );
        assert_eq!(app.world().resource::<ExportLog>().written, 3);

        let file = read_with_meshio(&frame_path(dir.path(), 4));
        let world = app.world();
        let water = world.resource::<Water>();
        let s = water.snapshot();
        let n = s.ids.len();
        let points = file["points"].as_array().unwrap();
        assert_eq!(points.len(), n, "{backend}");
        let emission: Vec<glam::Vec4> = match &world.resource::<ParticleLight>().emission {
            Emission::Cpu(e) => e.clone(),
            Emission::Gpu(_) => world.resource::<noctiluca_glow::Glow>().read_emission(),
            Emission::None => panic!("the glow publishes light"),
        };
        let (vx, dens, r, b, lum, ids) = (
            column(&file, "vx"),
            column(&file, "density"),
            column(&file, "light_r"),
            column(&file, "light_b"),
            column(&file, "light"),
            column(&file, "id"),
        );
        let mut lit = 0;
        for (k, &id) in s.ids.iter().enumerate() {
            let i = id as usize;
            assert_eq!(ids[i], id as f64, "{backend}: vertex {i} is particle {i}");
            let p: Vec<f64> = points[i]
                .as_array()
                .unwrap()
                .iter()
                .map(|x| x.as_f64().unwrap())
                .collect();
            let want = s.positions[k];
            assert!(
                (p[0] - want.x as f64).abs() < 1e-6
                    && (p[1] - want.y as f64).abs() < 1e-6
                    && (p[2] - want.z as f64).abs() < 1e-6,
                "{backend}: particle {id} at {p:?}, water has {want:?}"
            );
            assert!((vx[i] - s.velocities[k].x as f64).abs() < 1e-6, "{backend}");
            assert!((dens[i] - s.densities[k] as f64).abs() < 1e-3, "{backend}");
            assert!((r[i] - emission[k].x as f64).abs() < 1e-6, "{backend}");
            assert!((b[i] - emission[k].z as f64).abs() < 1e-6, "{backend}");
            assert!(lum[i] >= 0.0);
            if lum[i] > 0.0 {
                lit += 1;
            }
        }
        assert!(lit > 0, "{backend}: some light was exported");
        // Water at rest density, roughly (kg/m³).
        let mean = dens.iter().sum::<f64>() / n as f64;
        assert!((500.0..1500.0).contains(&mean), "{backend}: {mean}");
    }
}

#[test]
fn an_export_folder_that_cannot_be_written_is_refused_before_the_run() {
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("a-file");
    std::fs::write(&file, b"x").unwrap();
    let e = ExportPlugin::new(file.join("sub"), 1)
        .err()
        .expect("refused");
    assert!(e.contains("cannot create the export folder"), "{e}");
    let e = ExportPlugin::new(dir.path(), 0).err().expect("refused");
    assert!(e.contains("at least 1"), "{e}");
}
