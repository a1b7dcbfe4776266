//! Noctiluca particle export (`noctiluca run --export DIR`): each exported frame's water as
//! one binary PLY file, so a show can be rendered offline and the simulation inspected in
//! the tools people already use (ParaView, Blender, Houdini, meshio, Open3D).
//!
//! `DIR/particles_000042.ply` holds frame 42: one vertex per particle **in particle-id
//! order** (ids are stable over a run, so vertex `i` is the same particle in every file, as
//! point caches expect), with the float properties
//!
//! | property | unit | what |
//! | --- | --- | --- |
//! | `x y z` | m | position (tank coordinates, y up) |
//! | `vx vy vz` | m/s | velocity |
//! | `density` | kg/m³ | SPH density of the last density pass |
//! | `light_r light_g light_b` | linear RGB | the light's emission (with a light producer) |
//! | `light` | | its Rec. 709 luminance, for colouring by one value |
//!
//! and `id` (uint). The header's comments give the frame number and simulated time.
//!
//! Not a scene effect: the installation adds [`ExportPlugin`] when asked on the command
//! line, and it reads the water and the light through their contract types only.
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use bevy_app::{App, Plugin};
use bevy_ecs::prelude::*;
use glam::Vec4;
use noctiluca_engine::clock::SimClock;
use noctiluca_engine::diagnostics::Diagnostics;
use noctiluca_engine::gpu::GpuContext;
use noctiluca_engine::phase::{Frame, Phase};
use noctiluca_signals::{Emission, ParticleLight};
use noctiluca_sph::Water;

/// Writes every `every`-th frame's particles to `dir` (created if missing).
#[derive(Clone)]
pub struct ExportPlugin {
    pub dir: PathBuf,
    pub every: u64,
}

impl ExportPlugin {
    /// Checks the folder can be written now, so a bad path fails before the run starts.
    pub fn new(dir: impl Into<PathBuf>, every: u64) -> Result<Self, String> {
        let dir = dir.into();
        if every == 0 {
            return Err("--export-every must be at least 1".into());
        }
        std::fs::create_dir_all(&dir)
            .map_err(|e| format!("cannot create the export folder {}: {e}", dir.display()))?;
        let probe = dir.join(".noctiluca-export-probe");
        std::fs::write(&probe, b"")
            .and_then(|_| std::fs::remove_file(&probe))
            .map_err(|e| format!("cannot write to the export folder {}: {e}", dir.display()))?;
        Ok(ExportPlugin { dir, every })
    }
}

/// What the export wrote.
#[derive(Resource, Debug, Default)]
pub struct ExportLog {
    pub dir: PathBuf,
    pub every: u64,
    pub written: u64,
    pub last_path: Option<PathBuf>,
    /// Frames that could not be written (each reported once).
    pub errors: u64,
}

impl Plugin for ExportPlugin {
    fn build(&self, app: &mut App) {
        app.insert_resource(ExportLog {
            dir: self.dir.clone(),
            every: self.every,
            ..Default::default()
        })
        .add_systems(Frame, export_frame.in_set(Phase::Output));
    }
}

/// One frame's particles, in particle-id order.
#[derive(Debug, Default, Clone, PartialEq)]
pub struct Particles {
    pub positions: Vec<[f32; 3]>,
    pub velocities: Vec<[f32; 3]>,
    pub densities: Vec<f32>,
    /// Linear RGB emission, when the scene has a light producer.
    pub light: Option<Vec<[f32; 3]>>,
}

impl Particles {
    /// The water's state now (and the light's, if given), reordered by particle id. On the
    /// GPU backend this reads the buffers back (a blocking wait per exported frame).
    pub fn gather(water: &Water, light: Option<&ParticleLight>, gpu: Option<&GpuContext>) -> Self {
        let s = water.snapshot();
        let n = s.ids.len();
        let emission: Option<Vec<Vec4>> = match light.map(|l| &l.emission) {
            Some(Emission::Cpu(e)) if e.len() == n => Some(e.clone()),
            Some(Emission::Gpu(b)) => gpu.map(|ctx| {
                let bytes = ctx.read_buffers(&[(b, n as u64 * 16)]);
                bytemuck::pod_collect_to_vec(&bytes[0])
            }),
            _ => None,
        };
        let mut p = Particles {
            positions: vec![[0.0; 3]; n],
            velocities: vec![[0.0; 3]; n],
            densities: vec![0.0; n],
            light: emission.as_ref().map(|_| vec![[0.0; 3]; n]),
        };
        for (k, &id) in s.ids.iter().enumerate() {
            let i = id as usize;
            p.positions[i] = s.positions[k].truncate().to_array();
            p.velocities[i] = s.velocities[k].truncate().to_array();
            p.densities[i] = s.densities.get(k).copied().unwrap_or(0.0);
            if let (Some(out), Some(e)) = (&mut p.light, &emission) {
                out[i] = e[k].truncate().to_array();
            }
        }
        p
    }

    /// Binary little-endian PLY (the layout in the crate docs).
    pub fn write_ply(&self, out: &mut impl Write, frame: u64, time: f64) -> std::io::Result<()> {
        let n = self.positions.len();
        let mut h = format!(
            "ply\nformat binary_little_endian 1.0\ncomment noctiluca particles frame {frame} time {time:.6} s\n\
             comment units: position m, velocity m/s, density kg/m^3, light linear RGB\n\
             element vertex {n}\n"
        );
        let mut props = vec!["x", "y", "z", "vx", "vy", "vz", "density"];
        if self.light.is_some() {
            props.extend(["light_r", "light_g", "light_b", "light"]);
        }
        for p in &props {
            h.push_str(&format!("property float {p}\n"));
        }
        h.push_str("property uint id\nend_header\n");
        out.write_all(h.as_bytes())?;
        let mut rec = Vec::with_capacity(4 * (props.len() + 1));
        for i in 0..n {
            rec.clear();
            let mut f = |v: f32| rec.extend_from_slice(&v.to_le_bytes());
            self.positions[i].iter().for_each(|&v| f(v));
            self.velocities[i].iter().for_each(|&v| f(v));
            f(self.densities[i]);
            if let Some(l) = &self.light {
                let [r, g, b] = l[i];
                [r, g, b].iter().for_each(|&v| f(v));
                f(0.2126 * r + 0.7152 * g + 0.0722 * b);
            }
            rec.extend_from_slice(&(i as u32).to_le_bytes());
            out.write_all(&rec)?;
        }
        Ok(())
    }
}

/// `dir/particles_{frame:06}.ply`.
pub fn frame_path(dir: &Path, frame: u64) -> PathBuf {
    dir.join(format!("particles_{frame:06}.ply"))
}

fn export_frame(
    mut log: ResMut<ExportLog>,
    clock: Res<SimClock>,
    water: Option<Res<Water>>,
    light: Option<Res<ParticleLight>>,
    gpu: Option<Res<GpuContext>>,
    mut diag: ResMut<Diagnostics>,
) {
    let Some(water) = water else {
        return;
    };
    if !clock.frame.is_multiple_of(log.every) {
        return;
    }
    let p = Particles::gather(&water, light.as_deref(), gpu.as_deref());
    let path = frame_path(&log.dir, clock.frame);
    let result = File::create(&path).and_then(|f| {
        let mut w = BufWriter::new(f);
        p.write_ply(&mut w, clock.frame, clock.sim_time)?;
        w.flush()
    });
    match result {
        Ok(()) => {
            log.written += 1;
            log.last_path = Some(path);
        }
        Err(e) => {
            log.errors += 1;
            if log.errors == 1 {
                diag.report_error(format!(
                    "export: cannot write {}: {e} (the run goes on; later failures are counted)",
                    path.display()
                ));
            }
        }
    }
}
