//! Validation cases: set-ups with a known answer, and the error measure of each.
//!
//! The accuracy report (`noctiluca bench accuracy`) runs every case per solver, resolution
//! level and time-step factor; the sph tests run the hydrostatic column
//! (`tests/hydrostatic.rs`). A case is a [`Case`] (the particles, the parameters and how
//! long to run) and an [`Observer`] that is shown the state after each observed frame and
//! ends with the case's error:
//!
//! - **hydrostatic** ([`hydrostatic`], [`hydrostatic_column`]): a column at rest after
//!   settling, p = ρ g h (docs/validation.md); error = mean compression (ρ − ρ0)⁺/ρ0 (also
//!   the maximum, and the fitted dp/dy against −ρ0 g);
//! - **dam break** ([`dam_break`]): a column of width a and height 2a (Martin & Moyce 1952,
//!   n² = 2) released in a quasi-2D slab; error = RMS of the surge-front position z/a
//!   against the experiments at t√(g/H) < 3 (Martin & Moyce 1952 a = 2¼ in, and Koshizuka &
//!   Oka 1996);
//! - **viscous decay** ([`viscous_decay`]): one Taylor–Green cell
//!   u = U (sin kx cos ky, −cos kx sin ky, 0) in a closed box with free-slip walls and no
//!   gravity, an exact solution whose kinetic energy decays as exp(−4νk²t);
//!   error = |fitted rate / 4νk² − 1|;
//! - **drift** ([`drift`]): two blobs colliding head-on without gravity; error = the larger
//!   of the momentum's relative drift and the kinetic energy's relative growth (a collision
//!   may only dissipate).
//!
//! Resolution level 1 is coarse (about 10 particles across the case's length); each level
//! is one and a half times finer.

use crate::backend::Snapshot;
use crate::params::{SolverKind, SphParams, Tank};
use crate::setup::{Scenario, lattice_block};
use glam::{Vec3, Vec4};

/// A validation case's set-up: the particles and parameters, and how the report runs it.
#[derive(Clone, Debug)]
pub struct Case {
    pub scenario: Scenario,
    /// Simulated seconds to run.
    pub duration: f32,
    /// Frame length (s): the case advances frame by frame in adaptive substeps.
    pub frame: f32,
    /// The observer is shown the frames from this time on (and always the last one).
    pub observe_from: f32,
}

impl Case {
    /// Runs the case to its end on the CPU backend, frame by frame, showing `obs` the
    /// initial state and every frame at the water's own time (the frames' plus the lead of
    /// [`crate::FrameSubsteps::Carry`]; the report's runner, `bench accuracy`, times the
    /// frames and shows only those from `observe_from`).
    pub fn observe_on_cpu(&self, obs: &mut dyn Observer) -> Result<(), String> {
        let mut water = self.scenario.backend(crate::Backend::Cpu, None)?;
        let (mut t, mut water_t) = (0.0, 0.0);
        obs.frame(water_t, &water.snapshot());
        while t < self.duration - 1e-4 {
            water.advance(self.frame);
            water_t += water.sync().simulated_time;
            t += self.frame;
            obs.frame(water_t, &water.snapshot());
        }
        Ok(())
    }
}

/// What a case observes each frame, and its error at the end.
pub trait Observer {
    /// The state at the water's simulated time `t` (s), after a frame.
    fn frame(&mut self, t: f32, state: &Snapshot);
    /// The case's error measure (lower is better; None: it could not be measured).
    fn error(&self) -> Option<f64>;
}

/// The parameters every case starts from: ν = 0.01 m²/s, and `dt_factor` times the
/// default CFL number (at most 1) and dt cap. The factor scales every bound on dt that is
/// not a stability limit of its own. (pbf's cap and CFL number are its own,
/// [`SphParams::for_solver`]: PBF is placed beside the others at its real-time step.)
pub fn case_params(solver: SolverKind, spacing: f32, dt_factor: f32) -> SphParams {
    let d = SphParams::for_solver(solver);
    SphParams {
        solver,
        spacing,
        kinematic_viscosity: 0.01,
        cfl_factor: (d.cfl_factor * dt_factor).min(1.0),
        dt_max: d.dt_max * dt_factor,
        ..d
    }
}

/// Whether a run is still sound: every position and velocity finite, and every particle
/// within one `spacing` of the `tank`. A case whose state is not has no error to report.
pub fn stable(state: &Snapshot, tank: &Tank, spacing: f32) -> bool {
    let s = Vec3::splat(spacing);
    state
        .positions
        .iter()
        .chain(&state.velocities)
        .all(|v| v.is_finite())
        && state.positions.iter().all(|p| {
            let p = p.truncate();
            p.cmpge(tank.min - s).all() && p.cmple(tank.max + s).all()
        })
}

/// Least-squares slope of y against x; None when the x's do not spread (fewer than two
/// distinct values).
pub fn fit_slope(points: &[(f64, f64)]) -> Option<f64> {
    let n = points.len() as f64;
    let (sx, sy) = points
        .iter()
        .fold((0.0, 0.0), |a, p| (a.0 + p.0, a.1 + p.1));
    let (mx, my) = (sx / n, sy / n);
    let (sxy, sxx) = points.iter().fold((0.0, 0.0), |a, p| {
        (a.0 + (p.0 - mx) * (p.1 - my), a.1 + (p.0 - mx).powi(2))
    });
    (sxx > 0.0).then(|| sxy / sxx)
}

/// Σ ½ m v² (J) of particles of equal mass.
fn kinetic_energy(mass: f32, vel: &[Vec4]) -> f64 {
    vel.iter()
        .map(|v| 0.5 * (mass * v.truncate().length_squared()) as f64)
        .sum()
}

/// Spacing of resolution `level` for `across` particles along `length` at level 1.
fn level_spacing(length: f32, across: f32, level: u32) -> f32 {
    length / (across * 1.5f32.powi(level as i32 - 1))
}

// ------------------------------------------------------------------ hydrostatic column

/// A column of water at rest: p = ρ g h (docs/validation.md).
///
/// Each frame it takes the mean compression (ρ − ρ0)⁺/ρ0, the solvers' own measure (a
/// free surface's density deficit, from incomplete neighbourhoods, is not an error of the
/// column at rest), and the pressures of the interior particles against their height, for
/// a fitted dp/dy. Error: the mean compression over the observed frames.
#[derive(Clone, Debug)]
pub struct Hydrostatic {
    rho0: f32,
    s: f32,
    height: f32,
    width: f32,
    margin: f32,
    paper_factor: f32,
    compression: Vec<f64>,
    max_compression: f64,
    samples: Vec<(f64, f64)>,
}

/// The accuracy report's column: 12 cm wide and 24 cm high, 10 particles up the column at
/// level 1; 1.2 s in frames of 1/60 s, observed over the last 0.3 s.
pub fn hydrostatic(solver: SolverKind, level: u32, dt_factor: f32) -> (Case, Hydrostatic) {
    let (w, h) = (0.12, 0.24);
    let s = level_spacing(h, 10.0, level);
    hydrostatic_column(solver, w, h, s, 2.0 * s, dt_factor)
}

/// A column `width` × `height` × `width` (m) on the lattice of `spacing`, starting half a
/// spacing inside each face, on the floor of a closed tank `width` × (`height` + 0.1) ×
/// `width`, at rest. The pressure fit samples particles more than `margin` from the side
/// walls and from the surface, and more than 2 spacings above the floor: with Akinci's
/// wall force (factor 1, `cpu::mirror`) the first layer crowds the wall and carries extra
/// pressure, the second correspondingly less. Timing as [`hydrostatic`].
pub fn hydrostatic_column(
    solver: SolverKind,
    width: f32,
    height: f32,
    spacing: f32,
    margin: f32,
    dt_factor: f32,
) -> (Case, Hydrostatic) {
    let (w, h, s) = (width, height, spacing);
    let tank = Tank::new(Vec3::ZERO, Vec3::new(w, h + 0.1, w));
    let positions = lattice_block(Vec3::ZERO, Vec3::new(w, h, w), s, 0.5 * s);
    let velocities = vec![Vec3::ZERO; positions.len()];
    let params = case_params(solver, s, dt_factor);
    let obs = Hydrostatic {
        rho0: params.rest_density,
        s,
        height: h,
        width: w,
        margin,
        // Müller's symmetrisation −Σ V_j (p_i + p_j)/2 ∇W_ij estimates ½∇p (Σ V_j ∇W_ij ≈ 0,
        // Σ V_j p_j ∇W_ij ≈ ∇p), so its EOS pressure settles at twice the physical one.
        paper_factor: if solver == SolverKind::Mueller2003 {
            2.0
        } else {
            1.0
        },
        compression: Vec::new(),
        max_compression: 0.0,
        samples: Vec::new(),
    };
    (
        Case {
            scenario: Scenario {
                tank,
                params,
                positions,
                velocities,
            },
            duration: 1.2,
            frame: 1.0 / 60.0,
            observe_from: 0.9,
        },
        obs,
    )
}

impl Hydrostatic {
    /// The mean compression (ρ − ρ0)⁺/ρ0 of each observed frame.
    pub fn compression(&self) -> &[f64] {
        &self.compression
    }

    /// The largest compression of a single particle over the observed frames.
    pub fn max_compression(&self) -> f64 {
        self.max_compression
    }

    /// The fitted dp/dy (Pa/m) of the interior particles over the observed frames (None
    /// with fewer than 3 samples).
    pub fn pressure_gradient(&self) -> Option<f64> {
        if self.samples.len() < 3 {
            return None;
        }
        fit_slope(&self.samples)
    }

    /// The dp/dy a column at rest settles at: −ρ0 g, and −2ρ0 g for `mueller2003`, whose
    /// pressure force estimates ½∇p.
    pub fn expected_gradient(&self) -> f64 {
        (-self.rho0 * 9.81 * self.paper_factor) as f64
    }
}

impl Observer for Hydrostatic {
    fn frame(&mut self, _t: f32, state: &Snapshot) {
        let rho = &state.densities;
        let c = |r: &f32| ((r / self.rho0) - 1.0).max(0.0) as f64;
        let e: f64 = rho.iter().map(c).sum::<f64>() / rho.len() as f64;
        self.compression.push(e);
        self.max_compression = self
            .max_compression
            .max(rho.iter().map(c).fold(0.0, f64::max));
        let (s, w, m) = (self.s, self.width, self.margin);
        for (x, p) in state.positions.iter().zip(&state.pressures) {
            let inner = |c: f32| c > m && c < w - m;
            if p.is_finite() && inner(x.x) && inner(x.z) && x.y > 2.0 * s && x.y < self.height - m {
                self.samples.push((x.y as f64, *p as f64));
            }
        }
    }

    fn error(&self) -> Option<f64> {
        Some(self.compression.iter().sum::<f64>() / self.compression.len().max(1) as f64)
    }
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

/// The surge front of a collapsing column against the experiments. Error: the mean of the
/// RMS against each data set.
#[derive(Clone, Debug)]
pub struct DamBreak {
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

    /// The front so far: (T = t√(2g/a), Z = front/a) per observed frame, from (0, 1).
    pub fn front(&self) -> &[(f32, f32)] {
        &self.front
    }

    /// RMS of Z against Martin & Moyce 1952 (None: the run did not reach their times).
    pub fn rms_vs_martin_moyce(&self) -> Option<f64> {
        self.rms(MARTIN_MOYCE)
    }

    /// RMS of Z against Koshizuka & Oka 1996.
    pub fn rms_vs_koshizuka_oka(&self) -> Option<f64> {
        self.rms(KOSHIZUKA_OKA)
    }
}

impl Observer for DamBreak {
    fn frame(&mut self, t: f32, state: &Snapshot) {
        // The leading edge on the floor: the farthest particle of the bottom two layers.
        let x = state
            .positions
            .iter()
            .filter(|p| p.y < 2.0 * self.s)
            .map(|p| p.x)
            .fold(0.0, f32::max)
            + 0.5 * self.s;
        let big_t = t * (2.0 * 9.81 / self.a).sqrt();
        self.front.push((big_t, x / self.a));
    }

    fn error(&self) -> Option<f64> {
        match (self.rms_vs_martin_moyce(), self.rms_vs_koshizuka_oka()) {
            (Some(a), Some(b)) => Some(0.5 * (a + b)),
            _ => None,
        }
    }
}

/// A column a = 10 cm wide and 2a high at the x = 0 end of a quasi-2D slab (4 spacings
/// deep) 10a long, free-slip walls, 8 particles across the column at level 1; run to
/// T = t√(2g/a) = 6.5 in frames of 5 ms.
pub fn dam_break(solver: SolverKind, level: u32, dt_factor: f32) -> (Case, DamBreak) {
    let a = 0.1;
    let s = level_spacing(a, 8.0, level);
    let depth = 4.0 * s;
    let tank = Tank::new(Vec3::ZERO, Vec3::new(10.0 * a, 2.5 * a, depth));
    let positions = lattice_block(Vec3::ZERO, Vec3::new(a, 2.0 * a, depth), s, 0.5 * s);
    let velocities = vec![Vec3::ZERO; positions.len()];
    let mut params = case_params(solver, s, dt_factor);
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
        Case {
            scenario: Scenario {
                tank,
                params,
                positions,
                velocities,
            },
            duration,
            frame: 1.0 / 200.0,
            observe_from: 0.0,
        },
        obs,
    )
}

// ------------------------------------------------------------------ Taylor–Green decay

/// The kinetic energy of a decaying Taylor–Green cell against its exact decay rate 4νk².
/// Error: |fitted rate / 4νk² − 1|.
#[derive(Clone, Debug)]
pub struct ViscousDecay {
    mass: f32,
    energy: Vec<(f32, f64)>,
    exact_rate: f64,
}

impl ViscousDecay {
    /// The fitted decay rate r of E = E0 exp(−r t) (1/s; None with fewer than 3 frames).
    pub fn decay_rate(&self) -> Option<f64> {
        // Fit ln E = c − r t (ln E rounded to f32, t and ln E as the report has always fitted them).
        let pts: Vec<(f64, f64)> = self
            .energy
            .iter()
            .filter(|(_, e)| *e > 0.0)
            .map(|(t, e)| (*t as f64, e.ln() as f32 as f64))
            .collect();
        if pts.len() < 3 {
            return None;
        }
        fit_slope(&pts).map(|s| -s)
    }

    /// The exact rate 4νk² (1/s).
    pub fn exact_decay_rate(&self) -> f64 {
        self.exact_rate
    }
}

impl Observer for ViscousDecay {
    fn frame(&mut self, t: f32, state: &Snapshot) {
        let e = kinetic_energy(self.mass, &state.velocities);
        self.energy.push((t, e));
    }

    fn error(&self) -> Option<f64> {
        self.decay_rate().map(|r| (r / self.exact_rate - 1.0).abs())
    }
}

/// One Taylor–Green cell of side l = 0.2 m, U = 0.1 m/s, in a closed box (4 spacings deep)
/// with free-slip walls and no gravity, c0 = 10 m/s; 10 particles across at level 1; 0.25 s
/// in frames of 10 ms, observed from 0.05 s.
pub fn viscous_decay(solver: SolverKind, level: u32, dt_factor: f32) -> (Case, ViscousDecay) {
    let l = 0.2;
    let s = level_spacing(l, 10.0, level);
    let depth = 4.0 * s;
    let tank = Tank::new(Vec3::ZERO, Vec3::new(l, l, depth));
    let positions = lattice_block(Vec3::ZERO, Vec3::new(l, l, depth), s, 0.5 * s);
    let k = std::f32::consts::PI / l;
    let u0 = 0.1;
    let velocities: Vec<Vec3> = positions
        .iter()
        .map(|p| {
            Vec3::new(
                u0 * (k * p.x).sin() * (k * p.y).cos(),
                -u0 * (k * p.x).cos() * (k * p.y).sin(),
                0.0,
            )
        })
        .collect();
    let mut params = case_params(solver, s, dt_factor);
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
        Case {
            scenario: Scenario {
                tank,
                params,
                positions,
                velocities,
            },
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
/// Error: the larger of the momentum's relative drift and the energy's relative growth.
#[derive(Clone, Debug)]
pub struct Drift {
    mass: f32,
    p0: Option<(Vec3, f64)>,
    momentum: f64,
    energy_growth: f64,
    energy_end: f64,
}

impl Drift {
    /// The largest |p − p0| / |p0| so far.
    pub fn momentum_drift(&self) -> f64 {
        self.momentum
    }

    /// The largest (E − E0) / E0 of the kinetic energy so far.
    pub fn energy_growth(&self) -> f64 {
        self.energy_growth
    }

    /// The kinetic energy at the last frame over the first.
    pub fn energy_end_over_start(&self) -> f64 {
        self.energy_end
    }
}

impl Observer for Drift {
    fn frame(&mut self, _t: f32, state: &Snapshot) {
        let vel = &state.velocities;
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

    fn error(&self) -> Option<f64> {
        Some(self.momentum.max(self.energy_growth.max(0.0)))
    }
}

/// Two cubes of side 10 cm, 10 cm apart, at +0.8 and −0.2 m/s in a 0.8 × 0.3 × 0.3 m tank
/// without gravity, c0 = 10 m/s; 8 particles across a cube at level 1; 0.4 s in frames of
/// 1/60 s.
pub fn drift(solver: SolverKind, level: u32, dt_factor: f32) -> (Case, Drift) {
    let side = 0.1;
    let s = level_spacing(side, 8.0, level);
    let tank = Tank::new(Vec3::ZERO, Vec3::new(0.8, 0.3, 0.3));
    let (a, b) = (Vec3::new(0.15, 0.1, 0.1), Vec3::new(0.35, 0.1, 0.1));
    let mut positions = lattice_block(a, a + Vec3::splat(side), s, 0.5 * s);
    let n_a = positions.len();
    positions.extend(lattice_block(b, b + Vec3::splat(side), s, 0.5 * s));
    // +0.8 and −0.2 m/s: they meet after 0.1 s; the merged blob drifts at +0.3 m/s.
    let velocities: Vec<Vec3> = (0..positions.len())
        .map(|i| Vec3::new(if i < n_a { 0.8 } else { -0.2 }, 0.0, 0.0))
        .collect();
    let mut params = case_params(solver, s, dt_factor);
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
        Case {
            scenario: Scenario {
                tank,
                params,
                positions,
                velocities,
            },
            duration: 0.4,
            frame: 1.0 / 60.0,
            observe_from: 0.0,
        },
        obs,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_slope_of_a_line_and_of_no_spread() {
        let line: Vec<(f64, f64)> = (0..5).map(|i| (i as f64, 3.0 - 2.0 * i as f64)).collect();
        assert!((fit_slope(&line).unwrap() + 2.0).abs() < 1e-12);
        assert_eq!(fit_slope(&[(1.0, 2.0), (1.0, 3.0)]), None);
        assert_eq!(fit_slope(&[]), None);
    }

    #[test]
    fn case_params_scale_the_cfl_number_and_the_cap() {
        let d = SphParams::default();
        let p = case_params(SolverKind::Dfsph, 0.01, 2.0);
        assert_eq!(p.cfl_factor, (d.cfl_factor * 2.0).min(1.0));
        assert_eq!(p.dt_max, d.dt_max * 2.0);
        assert_eq!(case_params(SolverKind::Wcsph, 0.01, 10.0).cfl_factor, 1.0);
    }
}
