//! `noctiluca bench accuracy`: what accuracy costs in time.
//!
//! Runs four validation cases for every solver, particle spacing and time-step factor
//! asked for, and writes `accuracy.md` (a table), `accuracy.svg` (error against cost, one
//! panel per case) and `accuracy.json` (every figure) into the output folder:
//!
//! - **hydrostatic**: a column at rest after settling; error = mean compression
//!   (ρ − ρ0)⁺/ρ0 (also the maximum, and the fitted dp/dy against −ρ0 g);
//! - **dam break**: a column of width a and height 2a (Martin & Moyce 1952, n² = 2) released
//!   in a quasi-2D slab; error = RMS of the surge-front position z/a against the
//!   experiments at t√(g/H) < 3 (Martin & Moyce 1952 a = 2¼ in, and Koshizuka & Oka 1996);
//! - **viscous decay**: one Taylor–Green cell u = U (sin kx cos ky, −cos kx sin ky, 0) in a
//!   closed box with free-slip walls and no gravity, an exact solution whose kinetic
//!   energy decays as exp(−4νk²t); error = |fitted rate / 4νk² − 1|;
//! - **drift**: two blobs colliding head-on without gravity; error = the larger of the
//!   momentum's relative drift and the kinetic energy's relative growth (a collision may
//!   only dissipate).
//!
//! Cost is wall-clock seconds per simulated second and particle-steps per second, of
//! the solver's `advance` only (readbacks for the measurements excluded).

use clap::Args;
use noctiluca_engine::glam::{Vec3, Vec4};
use noctiluca_engine::gpu::GpuContext;
use noctiluca_engine::scene::Tank;
use noctiluca_sph::params::{SolverKind, SphParams};
use noctiluca_sph::setup::lattice_block;
use noctiluca_sph::{CpuSolver, GpuSolver};
use serde_json::json;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

use crate::bench::{BackendArg, SolverArg};

#[derive(Args)]
pub struct AccuracyBench {
    #[arg(long, value_delimiter = ',', value_enum, default_values_t = [SolverArg::Mueller2003, SolverArg::Wcsph, SolverArg::Dfsph])]
    pub solver: Vec<SolverArg>,
    /// Resolution levels: 1 is coarse (about 10 particles across the case's length), each
    /// level one and a half times finer.
    #[arg(long, value_delimiter = ',', default_values_t = [1, 2, 3])]
    pub levels: Vec<u32>,
    /// Multipliers of the solver's default CFL number (0.4) and dt cap (1/240 s).
    #[arg(long, value_delimiter = ',', default_values_t = [0.5, 1.0, 2.0])]
    pub dt_factor: Vec<f32>,
    #[arg(long, value_enum, default_value_t = BackendArg::Cpu)]
    pub backend: BackendArg,
    /// Folder for accuracy.md, accuracy.svg and accuracy.json.
    #[arg(long, default_value = "docs/accuracy")]
    pub out: PathBuf,
}

/// One run of one case.
#[derive(Clone, Debug)]
struct Run {
    case: &'static str,
    solver: SolverKind,
    level: u32,
    spacing: f32,
    dt_factor: f32,
    particles: usize,
    /// The case's error measure (None: the run blew up or left the tank).
    error: Option<f64>,
    extra: serde_json::Value,
    wall_per_sim_s: f64,
    particle_steps_per_s: f64,
    substeps_per_sim_s: f64,
}

enum Solver {
    Cpu(Box<CpuSolver>),
    Gpu(Box<GpuSolver>),
}

impl Solver {
    fn new(
        backend: BackendArg,
        gpu: Option<&GpuContext>,
        params: SphParams,
        tank: Tank,
        pos: &[Vec3],
        vel: &[Vec3],
    ) -> Result<Self, String> {
        let cpu = CpuSolver::new(params, tank, pos, vel)?;
        Ok(match (backend, gpu) {
            (BackendArg::Gpu, Some(ctx)) => Solver::Gpu(Box::new(GpuSolver::from_cpu(ctx, &cpu)?)),
            _ => Solver::Cpu(Box::new(cpu)),
        })
    }
    /// Advances a frame; returns the substeps taken.
    fn advance(&mut self, dt: f32) -> u32 {
        match self {
            Solver::Cpu(s) => s.advance(dt).substeps,
            Solver::Gpu(s) => {
                s.advance(dt);
                s.sync().substeps
            }
        }
    }
    fn state(&self) -> (Vec<Vec4>, Vec<Vec4>, Vec<f32>, Vec<f32>) {
        match self {
            Solver::Cpu(s) => (
                s.positions().to_vec(),
                s.velocities().to_vec(),
                s.densities().to_vec(),
                s.pressures().to_vec(),
            ),
            Solver::Gpu(s) => {
                let d = s.read_densities();
                (
                    s.read_positions(),
                    s.read_velocities(),
                    d.clone(),
                    vec![f32::NAN; d.len()],
                )
            }
        }
    }
    fn len(&self) -> usize {
        match self {
            Solver::Cpu(s) => s.len(),
            Solver::Gpu(s) => s.len(),
        }
    }
}

/// What a case observes each frame, and its result at the end.
trait Observer {
    fn frame(&mut self, t: f32, pos: &[Vec4], vel: &[Vec4], rho: &[f32], p: &[f32]);
    /// (error, extra figures).
    fn finish(&self) -> (Option<f64>, serde_json::Value);
}

struct Setup {
    params: SphParams,
    tank: Tank,
    pos: Vec<Vec3>,
    vel: Vec<Vec3>,
    duration: f32,
    frame: f32,
    /// Observe from this time on.
    observe_from: f32,
}

fn base_params(solver: SolverKind, spacing: f32, dt_factor: f32) -> SphParams {
    let d = SphParams::default();
    SphParams {
        solver,
        spacing,
        kinematic_viscosity: 0.01,
        // The factor scales every bound on dt that is not a stability limit of its own:
        // the CFL number and the cap.
        cfl_factor: (d.cfl_factor * dt_factor).min(1.0),
        dt_max: d.dt_max * dt_factor,
        ..d
    }
}

fn finite(pos: &[Vec4], vel: &[Vec4], tank: &Tank, s: f32) -> bool {
    pos.iter().chain(vel).all(|v| v.is_finite())
        && pos.iter().all(|p| {
            let p = p.truncate();
            p.cmpge(tank.min - Vec3::splat(s)).all() && p.cmple(tank.max + Vec3::splat(s)).all()
        })
}

fn simulate(
    backend: BackendArg,
    gpu: Option<&GpuContext>,
    setup: Setup,
    obs: &mut dyn Observer,
) -> Result<(bool, f64, u64, usize), String> {
    let mut solver = Solver::new(
        backend,
        gpu,
        setup.params.clone(),
        setup.tank,
        &setup.pos,
        &setup.vel,
    )?;
    let n = solver.len();
    let frames = (setup.duration / setup.frame).round() as u32;
    let mut wall = 0.0;
    let mut substeps = 0u64;
    let mut ok = true;
    for f in 1..=frames {
        let t0 = Instant::now();
        substeps += solver.advance(setup.frame) as u64;
        wall += t0.elapsed().as_secs_f64();
        let t = f as f32 * setup.frame;
        if t + 1e-6 >= setup.observe_from || f == frames {
            let (p, v, rho, pr) = solver.state();
            if !finite(&p, &v, &setup.tank, setup.params.spacing) {
                ok = false;
                break;
            }
            obs.frame(t, &p, &v, &rho, &pr);
        }
    }
    Ok((ok, wall, substeps, n))
}

// ------------------------------------------------------------------ hydrostatic column

struct Hydrostatic {
    rho0: f32,
    s: f32,
    height: f32,
    width: f32,
    paper_factor: f32,
    mean_err: Vec<f64>,
    max_err: f64,
    samples: Vec<(f32, f32)>,
}

impl Observer for Hydrostatic {
    fn frame(&mut self, _t: f32, pos: &[Vec4], _vel: &[Vec4], rho: &[f32], p: &[f32]) {
        // Compression (ρ − ρ0)⁺/ρ0, the solvers' own measure: a free surface's density
        // deficit (incomplete neighbourhoods) is not an error of the column at rest.
        let c = |r: &f32| ((r / self.rho0) - 1.0).max(0.0) as f64;
        let e: f64 = rho.iter().map(c).sum::<f64>() / rho.len() as f64;
        self.mean_err.push(e);
        self.max_err = self.max_err.max(rho.iter().map(c).fold(0.0, f64::max));
        let (s, w) = (self.s, self.width);
        for (x, p) in pos.iter().zip(p) {
            let inner = |c: f32| c > 2.0 * s && c < w - 2.0 * s;
            if p.is_finite()
                && inner(x.x)
                && inner(x.z)
                && x.y > 2.0 * s
                && x.y < self.height - 2.0 * s
            {
                self.samples.push((x.y, *p));
            }
        }
    }
    fn finish(&self) -> (Option<f64>, serde_json::Value) {
        let mean = self.mean_err.iter().sum::<f64>() / self.mean_err.len().max(1) as f64;
        let slope =
            fit_slope(&self.samples).map(|g| g / (-self.rho0 * 9.81 * self.paper_factor) as f64);
        (
            Some(mean),
            json!({ "mean_density_error": mean, "max_density_error": self.max_err, "dp_dy_over_rho0_g": slope }),
        )
    }
}

/// Σ ½ m v² (J) of particles of equal mass.
fn kinetic_energy(mass: f32, vel: &[Vec4]) -> f64 {
    vel.iter()
        .map(|v| 0.5 * (mass * v.truncate().length_squared()) as f64)
        .sum()
}

/// Least-squares slope of p against y.
fn fit_slope(samples: &[(f32, f32)]) -> Option<f64> {
    let n = samples.len() as f64;
    if n < 3.0 {
        return None;
    }
    let (sx, sy) = samples
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + *x as f64, b + *y as f64));
    let (mx, my) = (sx / n, sy / n);
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for (x, y) in samples {
        sxy += (*x as f64 - mx) * (*y as f64 - my);
        sxx += (*x as f64 - mx).powi(2);
    }
    (sxx > 0.0).then(|| sxy / sxx)
}

fn hydrostatic(solver: SolverKind, level: u32, dt_factor: f32) -> (Setup, Hydrostatic) {
    let (w, h) = (0.12, 0.24);
    let s = h / (10.0 * 1.5f32.powi(level as i32 - 1));
    let tank = Tank::new(Vec3::ZERO, Vec3::new(w, h + 0.1, w));
    let pos = lattice_block(Vec3::ZERO, Vec3::new(w, h, w), s, 0.5 * s);
    let vel = vec![Vec3::ZERO; pos.len()];
    let params = base_params(solver, s, dt_factor);
    let obs = Hydrostatic {
        rho0: params.rest_density,
        s,
        height: h,
        width: w,
        // Müller's symmetrised pressure force estimates ½∇p: its EOS pressure settles at
        // twice the physical one (plugins/sph/tests/hydrostatic.rs).
        paper_factor: if solver == SolverKind::Mueller2003 {
            2.0
        } else {
            1.0
        },
        mean_err: Vec::new(),
        max_err: 0.0,
        samples: Vec::new(),
    };
    (
        Setup {
            params,
            tank,
            pos,
            vel,
            duration: 1.2,
            frame: 1.0 / 60.0,
            observe_from: 0.9,
        },
        obs,
    )
}

// ------------------------------------------------------------------ dam break

/// Martin & Moyce 1952, n² = 2, a = 2.25 in (their Fig. 3): (t√(2g/a), z/a).
const MARTIN_MOYCE: &[(f32, f32)] = &[
    (0.832, 1.217),
    (1.219, 1.474),
    (1.997, 2.292),
    (2.547, 2.995),
    (3.345, 4.134),
    (4.034, 4.944),
    (4.418, 5.881),
    (5.091, 6.980),
    (5.685, 7.945),
    (6.306, 8.966),
    (6.822, 9.986),
    (7.439, 10.963),
];
/// Koshizuka & Oka 1996 (MPS paper, their experiment): (t√(2g/L), z/L).
const KOSHIZUKA_OKA: &[(f32, f32)] = &[
    (0.0, 1.0),
    (0.381, 1.111),
    (0.769, 1.252),
    (1.153, 1.505),
    (1.537, 1.892),
    (1.935, 2.241),
    (2.323, 2.615),
    (2.719, 3.003),
    (3.096, 3.624),
];

struct DamBreak {
    a: f32,
    s: f32,
    /// (T = t√(2g/a), Z = front/a).
    front: Vec<(f32, f32)>,
}

impl DamBreak {
    /// The simulated Z at T (linear between frames).
    fn at(&self, t: f32) -> Option<f32> {
        let f = &self.front;
        if t <= 0.0 {
            return Some(1.0);
        }
        f.windows(2).find(|w| w[0].0 <= t && t <= w[1].0).map(|w| {
            let u = (t - w[0].0) / (w[1].0 - w[0].0).max(1e-9);
            w[0].1 + u * (w[1].1 - w[0].1)
        })
    }
    /// RMS of Z_sim − Z_exp over the data with t√(g/H) < 3, i.e. T = t√(2g/a) < 6 for H = 2a.
    fn rms(&self, data: &[(f32, f32)]) -> Option<f64> {
        let mut sum = 0.0;
        let mut n = 0;
        for &(t, z) in data.iter().filter(|(t, _)| *t < 6.0) {
            let zs = self.at(t)?;
            sum += ((zs - z) as f64).powi(2);
            n += 1;
        }
        (n > 0).then(|| (sum / n as f64).sqrt())
    }
}

impl Observer for DamBreak {
    fn frame(&mut self, t: f32, pos: &[Vec4], _vel: &[Vec4], _rho: &[f32], _p: &[f32]) {
        // The leading edge on the floor: the farthest particle of the bottom two layers.
        let x = pos
            .iter()
            .filter(|p| p.y < 2.0 * self.s)
            .map(|p| p.x)
            .fold(0.0, f32::max)
            + 0.5 * self.s;
        let big_t = t * (2.0 * 9.81 / self.a).sqrt();
        self.front.push((big_t, x / self.a));
    }
    fn finish(&self) -> (Option<f64>, serde_json::Value) {
        let mm = self.rms(MARTIN_MOYCE);
        let ko = self.rms(KOSHIZUKA_OKA);
        let err = match (mm, ko) {
            (Some(a), Some(b)) => Some(0.5 * (a + b)),
            _ => None,
        };
        (
            err,
            json!({ "rms_z_vs_martin_moyce": mm, "rms_z_vs_koshizuka_oka": ko, "front": self.front }),
        )
    }
}

fn dam_break(solver: SolverKind, level: u32, dt_factor: f32) -> (Setup, DamBreak) {
    let a = 0.1;
    let s = a / (8.0 * 1.5f32.powi(level as i32 - 1));
    let depth = 4.0 * s;
    let tank = Tank::new(Vec3::ZERO, Vec3::new(10.0 * a, 2.5 * a, depth));
    let pos = lattice_block(Vec3::ZERO, Vec3::new(a, 2.0 * a, depth), s, 0.5 * s);
    let vel = vec![Vec3::ZERO; pos.len()];
    let mut params = base_params(solver, s, dt_factor);
    // Free-slip walls everywhere (the slab's faces must not brake the flow).
    params.boundary_viscosity = 0.0;
    params.kinematic_viscosity = 1e-4;
    // T = 6 is t = 6/√(2g/a).
    let duration = 6.5 / (2.0 * 9.81 / a).sqrt();
    let obs = DamBreak {
        a,
        s,
        front: vec![(0.0, 1.0)],
    };
    (
        Setup {
            params,
            tank,
            pos,
            vel,
            duration,
            frame: 1.0 / 200.0,
            observe_from: 0.0,
        },
        obs,
    )
}

// ------------------------------------------------------------------ Taylor–Green decay

struct ViscousDecay {
    mass: f32,
    energy: Vec<(f32, f64)>,
    exact_rate: f64,
}

impl Observer for ViscousDecay {
    fn frame(&mut self, t: f32, _pos: &[Vec4], vel: &[Vec4], _rho: &[f32], _p: &[f32]) {
        let e = kinetic_energy(self.mass, vel);
        self.energy.push((t, e));
    }
    fn finish(&self) -> (Option<f64>, serde_json::Value) {
        // Fit ln E = c − r t.
        let pts: Vec<(f32, f32)> = self
            .energy
            .iter()
            .filter(|(_, e)| *e > 0.0)
            .map(|(t, e)| (*t, e.ln() as f32))
            .collect();
        let rate = fit_slope(&pts).map(|s| -s);
        let err = rate.map(|r| (r / self.exact_rate - 1.0).abs());
        (
            err,
            json!({ "decay_rate": rate, "exact_decay_rate": self.exact_rate }),
        )
    }
}

fn viscous_decay(solver: SolverKind, level: u32, dt_factor: f32) -> (Setup, ViscousDecay) {
    let l = 0.2;
    let s = l / (10.0 * 1.5f32.powi(level as i32 - 1));
    let depth = 4.0 * s;
    let tank = Tank::new(Vec3::ZERO, Vec3::new(l, l, depth));
    let pos = lattice_block(Vec3::ZERO, Vec3::new(l, l, depth), s, 0.5 * s);
    let k = std::f32::consts::PI / l;
    let u0 = 0.1;
    let vel: Vec<Vec3> = pos
        .iter()
        .map(|p| {
            Vec3::new(
                u0 * (k * p.x).sin() * (k * p.y).cos(),
                -u0 * (k * p.x).cos() * (k * p.y).sin(),
                0.0,
            )
        })
        .collect();
    let mut params = base_params(solver, s, dt_factor);
    params.gravity = Vec3::ZERO;
    // No gravity, so no height to choose c0 from: ten times the flow speed, Mach 0.1.
    params.speed_of_sound = 10.0 * u0 * 10.0;
    params.boundary_viscosity = 0.0;
    let nu = params.kinematic_viscosity as f64;
    let mass = params.particle_mass();
    let obs = ViscousDecay {
        mass,
        energy: Vec::new(),
        exact_rate: 4.0 * nu * (k as f64).powi(2),
    };
    (
        Setup {
            params,
            tank,
            pos,
            vel,
            duration: 0.25,
            frame: 1.0 / 100.0,
            observe_from: 0.05,
        },
        obs,
    )
}

// ------------------------------------------------------------------ drift: colliding blobs

/// Two blobs of water collide head-on without gravity or walls in reach. The pair forces
/// are antisymmetric, so momentum must stay what it was exactly; the collision can only
/// dissipate kinetic energy (viscosity, the clamped pressure), never create it.
struct Drift {
    mass: f32,
    p0: Option<(Vec3, f64)>,
    momentum: f64,
    energy_growth: f64,
    energy_end: f64,
}

impl Observer for Drift {
    fn frame(&mut self, _t: f32, _pos: &[Vec4], vel: &[Vec4], _rho: &[f32], _p: &[f32]) {
        let p: Vec3 = vel.iter().map(|v| v.truncate() * self.mass).sum();
        let e = kinetic_energy(self.mass, vel);
        match self.p0 {
            None => self.p0 = Some((p, e)),
            Some((p0, e0)) => {
                self.momentum = self.momentum.max(((p - p0).length() / p0.length()) as f64);
                self.energy_growth = self.energy_growth.max((e - e0) / e0);
                self.energy_end = e / e0;
            }
        }
    }
    fn finish(&self) -> (Option<f64>, serde_json::Value) {
        let err = self.momentum.max(self.energy_growth.max(0.0));
        (
            Some(err),
            json!({
                "momentum_drift": self.momentum,
                "energy_growth": self.energy_growth,
                "kinetic_energy_end_over_start": self.energy_end,
            }),
        )
    }
}

fn drift(solver: SolverKind, level: u32, dt_factor: f32) -> (Setup, Drift) {
    let side = 0.1;
    let s = side / (8.0 * 1.5f32.powi(level as i32 - 1));
    let tank = Tank::new(Vec3::ZERO, Vec3::new(0.8, 0.3, 0.3));
    let (a, b) = (Vec3::new(0.15, 0.1, 0.1), Vec3::new(0.35, 0.1, 0.1));
    let mut pos = lattice_block(a, a + Vec3::splat(side), s, 0.5 * s);
    let n_a = pos.len();
    pos.extend(lattice_block(b, b + Vec3::splat(side), s, 0.5 * s));
    // +0.8 and −0.2 m/s: they meet after 0.1 s; the merged blob drifts at +0.3 m/s.
    let vel: Vec<Vec3> = (0..pos.len())
        .map(|i| Vec3::new(if i < n_a { 0.8 } else { -0.2 }, 0.0, 0.0))
        .collect();
    let mut params = base_params(solver, s, dt_factor);
    params.gravity = Vec3::ZERO;
    params.speed_of_sound = 10.0;
    let mass = params.particle_mass();
    let obs = Drift {
        mass,
        p0: None,
        momentum: 0.0,
        energy_growth: 0.0,
        energy_end: 1.0,
    };
    (
        Setup {
            params,
            tank,
            pos,
            vel,
            duration: 0.4,
            frame: 1.0 / 60.0,
            observe_from: 0.0,
        },
        obs,
    )
}

// ------------------------------------------------------------------ sweep and report

const CASES: [&str; 4] = ["hydrostatic", "dam_break", "viscous_decay", "drift"];

fn run_case(
    case: &'static str,
    solver: SolverKind,
    level: u32,
    dt_factor: f32,
    backend: BackendArg,
    gpu: Option<&GpuContext>,
) -> Result<Run, String> {
    let (setup, mut obs): (Setup, Box<dyn Observer>) = match case {
        "hydrostatic" => {
            let (s, o) = hydrostatic(solver, level, dt_factor);
            (s, Box::new(o))
        }
        "dam_break" => {
            let (s, o) = dam_break(solver, level, dt_factor);
            (s, Box::new(o))
        }
        "viscous_decay" => {
            let (s, o) = viscous_decay(solver, level, dt_factor);
            (s, Box::new(o))
        }
        _ => {
            let (s, o) = drift(solver, level, dt_factor);
            (s, Box::new(o))
        }
    };
    let (spacing, duration) = (setup.params.spacing, setup.duration);
    let (ok, wall, substeps, n) = simulate(backend, gpu, setup, obs.as_mut())?;
    let (error, extra) = if ok {
        obs.finish()
    } else {
        (None, json!({ "unstable": true }))
    };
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
        particle_steps_per_s: (substeps as f64 * n as f64) / wall.max(1e-9),
        substeps_per_sim_s: substeps as f64 / duration as f64,
    })
}

pub fn run(a: AccuracyBench) -> ExitCode {
    let gpu = match crate::bench::gpu_if(a.backend == BackendArg::Gpu) {
        Ok(g) => g,
        Err(code) => return code,
    };
    let backend_name = match a.backend {
        BackendArg::Cpu => format!("cpu ({} threads)", rayon::current_num_threads()),
        BackendArg::Gpu => format!(
            "gpu ({})",
            gpu.as_ref()
                .map(|c| c.info.name.clone())
                .unwrap_or_default()
        ),
    };
    println!(
        "accuracy benchmark on {backend_name}: {} cases × {} solvers × {} levels × {} dt factors",
        CASES.len(),
        a.solver.len(),
        a.levels.len(),
        a.dt_factor.len()
    );
    println!(
        "{:>14} {:>12} {:>5} {:>6} {:>9} {:>12} {:>14} {:>14}",
        "case", "solver", "level", "dt×", "particles", "error", "s per sim s", "p-steps/s"
    );
    let mut runs = Vec::new();
    for case in CASES {
        for s in &a.solver {
            let solver = s.kind();
            for &level in &a.levels {
                for &f in &a.dt_factor {
                    match run_case(case, solver, level, f, a.backend, gpu.as_ref()) {
                        Ok(r) => {
                            println!(
                                "{:>14} {:>12} {:>5} {:>6.2} {:>9} {:>12} {:>14.3} {:>14.3e}",
                                r.case,
                                r.solver.as_str(),
                                r.level,
                                r.dt_factor,
                                r.particles,
                                r.error
                                    .map(|e| format!("{e:.3e}"))
                                    .unwrap_or_else(|| "unstable".into()),
                                r.wall_per_sim_s,
                                r.particle_steps_per_s
                            );
                            runs.push(r);
                        }
                        Err(e) => {
                            eprintln!("error: {case} {}: {e}", solver.as_str());
                            return ExitCode::from(1);
                        }
                    }
                }
            }
        }
    }
    if let Err(e) = std::fs::create_dir_all(&a.out) {
        eprintln!("error: cannot create {}: {e}", a.out.display());
        return ExitCode::from(1);
    }
    let md = a.out.join("accuracy.md");
    let svg = a.out.join("accuracy.svg");
    let js = a.out.join("accuracy.json");
    let rows: Vec<serde_json::Value> = runs
        .iter()
        .map(|r| {
            json!({
                "case": r.case, "solver": r.solver.as_str(), "level": r.level, "spacing_m": r.spacing,
                "dt_factor": r.dt_factor, "cfl": 0.4 * r.dt_factor, "dt_max_s": r.dt_factor / 240.0, "particles": r.particles, "error": r.error,
                "wall_s_per_simulated_s": r.wall_per_sim_s, "particle_steps_per_s": r.particle_steps_per_s,
                "substeps_per_simulated_s": r.substeps_per_sim_s, "details": r.extra,
            })
        })
        .collect();
    let doc = json!({ "benchmark": "accuracy", "backend": backend_name, "runs": rows });
    let written = std::fs::write(&js, serde_json::to_string_pretty(&doc).unwrap_or_default())
        .and_then(|_| std::fs::write(&md, markdown(&runs, &backend_name)))
        .map_err(|e| e.to_string())
        .and_then(|_| plot(&runs, &svg, &backend_name));
    match written {
        Ok(()) => {
            println!(
                "report: {}, {}, {}",
                md.display(),
                svg.display(),
                js.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!(
                "error: cannot write the report into {}: {e}",
                a.out.display()
            );
            ExitCode::from(1)
        }
    }
}

fn error_name(case: &str) -> &'static str {
    match case {
        "hydrostatic" => "mean compression (ρ − ρ0)⁺/ρ0",
        "dam_break" => "RMS front z/a vs experiments",
        "viscous_decay" => "|decay rate / 4νk² − 1|",
        _ => "max(momentum drift, energy growth)",
    }
}

fn markdown(runs: &[Run], backend: &str) -> String {
    let mut s = format!(
        "# What accuracy costs in time\n\nGenerated by `noctiluca bench accuracy` on {backend}. Error: the case's measure \
         (lower is better); cost: wall-clock seconds per simulated second, and particle-steps per second. \
         `unstable`: the run produced non-finite values or particles left the tank.\n"
    );
    for case in CASES {
        s += &format!(
            "\n## {case}: {}\n\n| solver | level | spacing (m) | CFL | particles | error | s per simulated s | particle-steps/s |\n| --- | --- | --- | --- | --- | --- | --- | --- |\n",
            error_name(case)
        );
        for r in runs.iter().filter(|r| r.case == case) {
            s += &format!(
                "| {} | {} | {:.4} | {:.2} | {} | {} | {:.3} | {:.3e} |\n",
                r.solver.as_str(),
                r.level,
                r.spacing,
                0.4 * r.dt_factor,
                r.particles,
                r.error
                    .map(|e| format!("{e:.3e}"))
                    .unwrap_or_else(|| "unstable".into()),
                r.wall_per_sim_s,
                r.particle_steps_per_s
            );
        }
        // The cheapest run of each solver within twice the best error of the case.
        if let Some(best) = runs
            .iter()
            .filter(|r| r.case == case)
            .filter_map(|r| r.error)
            .min_by(f64::total_cmp)
        {
            s += &format!("\nCheapest within twice the best error ({best:.3e}):");
            for solver in [
                SolverKind::Mueller2003,
                SolverKind::Wcsph,
                SolverKind::Dfsph,
            ] {
                if let Some(r) = runs
                    .iter()
                    .filter(|r| {
                        r.case == case
                            && r.solver == solver
                            && r.error.is_some_and(|e| e <= 2.0 * best)
                    })
                    .min_by(|a, b| a.wall_per_sim_s.total_cmp(&b.wall_per_sim_s))
                {
                    s += &format!(
                        " {} level {} CFL {:.2} ({:.3} s/s);",
                        solver.as_str(),
                        r.level,
                        0.4 * r.dt_factor,
                        r.wall_per_sim_s
                    );
                }
            }
            s += "\n";
        }
    }
    s += "\n## For an installation: particles that fit a 16 ms frame\n\n\
          From the dam break (the most demanding case: impacts set the time step) at the default \
          CFL: the substeps a 60 Hz frame needs at each spacing, and how many particles this \
          machine's measured throughput steps in 16 ms at that rate. Throughput per particle \
          is nearly flat in the particle count on the CPU, so the figure scales; on a GPU run \
          `noctiluca bench accuracy --backend gpu` there (lavapipe figures say nothing).\n\n\
          | solver | spacing (m) | substeps per frame | particle-steps/s | particles in 16 ms |\n| --- | --- | --- | --- | --- |\n";
    for r in runs
        .iter()
        .filter(|r| r.case == "dam_break" && (r.dt_factor - 1.0).abs() < 1e-3 && r.error.is_some())
    {
        let per_frame = r.substeps_per_sim_s / 60.0;
        let fits = r.particle_steps_per_s * 0.016 / per_frame.max(1e-9);
        s += &format!(
            "| {} | {:.4} | {:.1} | {:.3e} | {:.0} |\n",
            r.solver.as_str(),
            r.spacing,
            per_frame,
            r.particle_steps_per_s,
            fits
        );
    }
    s
}

fn plot(runs: &[Run], path: &std::path::Path, backend: &str) -> Result<(), String> {
    use plotters::prelude::*;
    let root = SVGBackend::new(path, (1100, 820)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (title, body) = root.split_vertically(40);
    title
        .draw_text(&format!("Error against cost ({backend}); colour: solver, marker: CFL ×0.5 ▲ ×1 ● ×2 ✕, larger = finer"), &TextStyle::from(("sans-serif", 18)), (10, 10))
        .map_err(|e| e.to_string())?;
    let panels = body.split_evenly((2, 2));
    let colour = |s: SolverKind| match s {
        SolverKind::Mueller2003 => RGBColor(200, 80, 40),
        SolverKind::Wcsph => RGBColor(40, 110, 200),
        SolverKind::Dfsph => RGBColor(40, 160, 80),
    };
    for (panel, case) in panels.iter().zip(CASES) {
        let pts: Vec<&Run> = runs
            .iter()
            .filter(|r| r.case == case && r.error.is_some_and(|e| e > 0.0))
            .collect();
        let (mut x0, mut x1, mut y0, mut y1) = (f64::MAX, f64::MIN, f64::MAX, f64::MIN);
        for r in &pts {
            let e = r.error.unwrap_or(1.0);
            x0 = x0.min(r.wall_per_sim_s);
            x1 = x1.max(r.wall_per_sim_s);
            y0 = y0.min(e);
            y1 = y1.max(e);
        }
        if pts.is_empty() {
            (x0, x1, y0, y1) = (0.1, 1.0, 0.1, 1.0);
        }
        let mut chart = ChartBuilder::on(panel)
            .caption(format!("{case}: {}", error_name(case)), ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(36)
            .y_label_area_size(60)
            .build_cartesian_2d(
                (x0 * 0.7..x1 * 1.4).log_scale(),
                (y0 * 0.7..y1 * 1.4).log_scale(),
            )
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("wall s per simulated s")
            .y_desc("error")
            .draw()
            .map_err(|e| e.to_string())?;
        for r in pts {
            let c = colour(r.solver).filled();
            let xy = (r.wall_per_sim_s, r.error.unwrap_or(1.0));
            let size = 3 + 2 * r.level as i32;
            let drawn = if r.dt_factor < 0.75 {
                chart.draw_series(std::iter::once(TriangleMarker::new(xy, size, c)))
            } else if r.dt_factor > 1.5 {
                chart.draw_series(std::iter::once(Cross::new(xy, size, c)))
            } else {
                chart.draw_series(std::iter::once(Circle::new(xy, size, c)))
            };
            drawn.map_err(|e| e.to_string())?;
        }
        for s in [
            SolverKind::Mueller2003,
            SolverKind::Wcsph,
            SolverKind::Dfsph,
        ] {
            chart
                .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())
                .map_err(|e| e.to_string())?
                .label(s.as_str())
                .legend(move |(x, y)| Circle::new((x, y), 4, colour(s).filled()));
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| e.to_string())?;
    }
    root.present().map_err(|e| e.to_string())
}
