//! One run of one validation case on a backend: the case's error, its figures and the cost.

use noctiluca_engine::gpu::GpuContext;
use noctiluca_sph::validation::{self, Case, Observer};
use noctiluca_sph::{Backend, SolverKind};
use serde_json::json;
use std::time::Instant;

/// The cases, in the order of the report.
pub(super) const CASES: [&str; 4] = ["hydrostatic", "dam_break", "viscous_decay", "drift"];

/// One run of one case.
#[derive(Clone, Debug)]
pub(super) struct Run {
    pub case: &'static str,
    pub solver: SolverKind,
    pub level: u32,
    pub spacing: f32,
    pub dt_factor: f32,
    pub particles: usize,
    /// The case's error measure (None: the run blew up or left the tank).
    pub error: Option<f64>,
    pub extra: serde_json::Value,
    pub wall_per_sim_s: f64,
    pub particle_steps_per_s: f64,
    pub substeps_per_sim_s: f64,
}

/// What a simulation of a case cost, and whether it stayed sound.
struct Simulated {
    stable: bool,
    wall_s: f64,
    substeps: u64,
    particles: usize,
}

/// Runs `case` frame by frame on `backend`, showing `obs` the frames it observes; only
/// `advance` (and the wait for the device) is timed.
fn simulate(
    backend: Backend,
    gpu: Option<&GpuContext>,
    case: &Case,
    obs: &mut dyn Observer,
) -> Result<Simulated, String> {
    let sc = &case.scenario;
    let mut water = sc.backend(backend, gpu)?;
    let particles = water.len();
    let frames = (case.duration / case.frame).round() as u32;
    let mut wall_s = 0.0;
    let mut substeps = 0u64;
    let mut stable = true;
    // The water's own time: the frames' plus the lead of carried substeps.
    let mut water_t = 0.0f32;
    for f in 1..=frames {
        let t0 = Instant::now();
        water.advance(case.frame);
        let r = water.sync();
        wall_s += t0.elapsed().as_secs_f64();
        substeps += r.substeps as u64;
        water_t += r.simulated_time;
        let t = f as f32 * case.frame;
        if t + 1e-6 >= case.observe_from || f == frames {
            let state = water.snapshot();
            if !validation::stable(&state, &sc.tank, sc.params.spacing) {
                stable = false;
                break;
            }
            obs.frame(water_t, &state);
        }
    }
    Ok(Simulated {
        stable,
        wall_s,
        substeps,
        particles,
    })
}

/// Simulates `case` and measures it: the error and the figures of `obs` (the JSON
/// `details`), or none when the run was not stable.
fn measure<O: Observer>(
    (case, mut obs): (Case, O),
    backend: Backend,
    gpu: Option<&GpuContext>,
    figures: impl Fn(&O) -> serde_json::Value,
) -> Result<(Case, Simulated, Option<f64>, serde_json::Value), String> {
    let sim = simulate(backend, gpu, &case, &mut obs)?;
    let (error, extra) = if sim.stable {
        (obs.error(), figures(&obs))
    } else {
        (None, json!({ "unstable": true }))
    };
    Ok((case, sim, error, extra))
}

pub(super) fn run_case(
    case: &'static str,
    solver: SolverKind,
    level: u32,
    dt_factor: f32,
    backend: Backend,
    gpu: Option<&GpuContext>,
) -> Result<Run, String> {
    let (setup, sim, error, extra) = match case {
        "hydrostatic" => measure(
            validation::hydrostatic(solver, level, dt_factor),
            backend,
            gpu,
            |h| {
                let slope = h.pressure_gradient().map(|g| g / h.expected_gradient());
                json!({
                    "mean_density_error": h.error(),
                    "max_density_error": h.max_compression(),
                    "dp_dy_over_rho0_g": slope,
                })
            },
        )?,
        "dam_break" => measure(
            validation::dam_break(solver, level, dt_factor),
            backend,
            gpu,
            |d| {
                json!({
                    "rms_z_vs_martin_moyce": d.rms_vs_martin_moyce(),
                    "rms_z_vs_koshizuka_oka": d.rms_vs_koshizuka_oka(),
                    "front": d.front(),
                })
            },
        )?,
        "viscous_decay" => measure(
            validation::viscous_decay(solver, level, dt_factor),
            backend,
            gpu,
            |v| json!({ "decay_rate": v.decay_rate(), "exact_decay_rate": v.exact_decay_rate() }),
        )?,
        _ => measure(
            validation::drift(solver, level, dt_factor),
            backend,
            gpu,
            |d| {
                json!({
                    "momentum_drift": d.momentum_drift(),
                    "energy_growth": d.energy_growth(),
                    "kinetic_energy_end_over_start": d.energy_end_over_start(),
                })
            },
        )?,
    };
    let (spacing, duration) = (setup.scenario.params.spacing, setup.duration);
    let (wall, n) = (sim.wall_s, sim.particles);
    Ok(Run {
        case,
        solver,
        level,
        spacing,
        dt_factor,
        particles: n,
        error: error.filter(|e| e.is_finite()),
        extra,
        wall_per_sim_s: wall / duration as f64,
        particle_steps_per_s: (sim.substeps as f64 * n as f64) / wall.max(1e-9),
        substeps_per_sim_s: sim.substeps as f64 / duration as f64,
    })
}
