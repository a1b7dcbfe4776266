//! Helpers shared by the integration tests: one simulation handle over both backends
//! ([`Sim`]), a host copy of its state ([`Snapshot`]) that every measurement takes, and the
//! per-backend frame-time check ([`FrameClock`]).
#![allow(dead_code)]

use glam::{Vec3, Vec4};
use noctiluca_engine::gpu::GpuContext;
use noctiluca_sph::cpu::{CpuSolver, StepReport, VelocityInput};
use noctiluca_sph::params::{SolverKind, SphParams, Tank};
use noctiluca_sph::setup::{Scenario, fluid_height};
use noctiluca_sph::{SphBackend, new_backend};
use std::borrow::Cow;
use std::sync::OnceLock;

/// Test parameters: coarse spacing so a test is a few hundred to a few thousand particles.
pub fn params(solver: SolverKind, spacing: f32) -> SphParams {
    SphParams {
        solver,
        spacing,
        kinematic_viscosity: 0.01,
        ..Default::default()
    }
}

/// Which solver implementation a test runs.
pub use noctiluca_sph::Backend;

/// A per-backend value (frame counts, ...): the one place where a case differs by backend.
#[derive(Clone, Copy, Debug)]
pub struct PerBackend<T> {
    pub cpu: T,
    pub gpu: T,
}

impl<T: Copy> PerBackend<T> {
    pub fn both(v: T) -> Self {
        Self { cpu: v, gpu: v }
    }
    pub fn get(&self, b: Backend) -> T {
        match b {
            Backend::Cpu => self.cpu,
            Backend::Gpu => self.gpu,
        }
    }
}

/// One GPU device for the whole test binary (opening lavapipe costs more than a small case).
pub fn gpu_context() -> GpuContext {
    static CTX: OnceLock<GpuContext> = OnceLock::new();
    CTX.get_or_init(|| GpuContext::new().expect("a GPU adapter (lavapipe on CI)"))
        .clone()
}

/// Either backend, driven the same way (through [`SphBackend`]), every call waited for.
pub struct Sim {
    solver: Box<dyn SphBackend>,
    sound_speed: f32,
    /// Before the first frame: the initial state. The GPU solver uploads the state of a
    /// `CpuSolver` built from the same input (positions, velocities, ids), but computes
    /// densities only in the first substep, so its density buffer is still zero here;
    /// this is the CPU's snapshot of that same initial state, densities included.
    initial: Option<Snapshot>,
}

/// Host copy of a simulation's state. Every per-particle array is in slot order, the same
/// order for all of them (slot k of `densities` belongs to the particle at `positions[k]`,
/// whose original index is `ids[k]`). Densities and pressures are those of the last density
/// pass, i.e. at the start of the last substep, on both backends.
///
/// GPU caveat (a backend bug, not fixed here): a frame's trailing substeps that find no time
/// left still run the counting sort, which re-bins positions, velocities and ids by the
/// post-advect positions but leaves the scalars buffer in the previous order; a particle that
/// crossed a cell in the last real substep then reads another slot's density/pressure
/// (measured: 10 of 128 particles, |Δρ| up to 223 kg/m³, after 400 steps and one no-op frame).
/// Sums over particles (internal energy) and per-slot bounds are unaffected; the hydrostatic
/// pressure fit pairs slots with positions and sees a few mispaired samples of a fluid at rest.
#[derive(Clone, Debug)]
pub struct Snapshot {
    pub positions: Vec<Vec4>,
    pub velocities: Vec<Vec4>,
    pub densities: Vec<f32>,
    pub pressures: Vec<f32>,
    pub ids: Vec<u32>,
    pub params: SphParams,
    pub tank: Tank,
    pub mass: f32,
    pub sound_speed: f32,
}

impl Snapshot {
    pub fn len(&self) -> usize {
        self.positions.len()
    }

    /// The per-particle arrays as the backends copy them out (what a validation case reads).
    pub fn state(&self) -> noctiluca_sph::Snapshot {
        noctiluca_sph::Snapshot {
            positions: self.positions.clone(),
            velocities: self.velocities.clone(),
            densities: self.densities.clone(),
            pressures: self.pressures.clone(),
            ids: self.ids.clone(),
        }
    }
}

/// Anything the measurements below can read: a [`Snapshot`], a [`Sim`] (takes one), or a
/// bare [`CpuSolver`] (the CPU-only tests, `api.rs` and `no_alloc.rs`).
pub trait State {
    fn view(&self) -> Cow<'_, Snapshot>;
}

impl State for Snapshot {
    fn view(&self) -> Cow<'_, Snapshot> {
        Cow::Borrowed(self)
    }
}

impl State for Sim {
    fn view(&self) -> Cow<'_, Snapshot> {
        Cow::Owned(self.snapshot())
    }
}

impl State for CpuSolver {
    fn view(&self) -> Cow<'_, Snapshot> {
        Cow::Owned(cpu_snapshot(self))
    }
}

fn cpu_snapshot(s: &CpuSolver) -> Snapshot {
    Snapshot {
        positions: s.positions().to_vec(),
        velocities: s.velocities().to_vec(),
        densities: s.densities().to_vec(),
        pressures: s.pressures().to_vec(),
        ids: s.particle_ids().to_vec(),
        params: s.params().clone(),
        tank: *s.tank(),
        mass: s.particle_mass(),
        sound_speed: s.sound_speed(),
    }
}

/// A CPU solver for `s` (the CPU-only tests; the two-backend tests use [`build_sim`]).
pub fn build(s: &Scenario) -> CpuSolver {
    CpuSolver::new(s.params.clone(), s.tank, &s.positions, &s.velocities).expect("valid scenario")
}

/// A simulation of `s` on `backend`. (`build(&Scenario)` keeps its CPU-only signature for
/// `api.rs` and `no_alloc.rs`.)
pub fn build_sim(s: &Scenario, backend: Backend) -> Sim {
    let ctx = (backend == Backend::Gpu).then(gpu_context);
    let solver = new_backend(
        backend,
        ctx.as_ref(),
        s.params.clone(),
        s.tank,
        &s.positions,
        &s.velocities,
        &[],
    )
    .expect("valid scenario");
    // The sound speed both backends use (cpu.rs new, gpu.rs new).
    let sound_speed = s
        .params
        .effective_sound_speed(fluid_height(&s.positions, s.params.spacing));
    let initial = (backend == Backend::Gpu).then(|| cpu_snapshot(&build(s)));
    Sim {
        solver,
        sound_speed,
        initial,
    }
}

impl Sim {
    pub fn backend(&self) -> Backend {
        self.solver.kind()
    }

    /// The backend itself, for what the helpers below do not cover.
    pub fn solver(&self) -> &dyn SphBackend {
        self.solver.as_ref()
    }

    pub fn len(&self) -> usize {
        self.solver.len()
    }

    pub fn params(&self) -> &SphParams {
        self.solver.params()
    }

    pub fn particle_mass(&self) -> f32 {
        self.params().particle_mass()
    }

    /// One frame of `frame_dt`, and the report of that frame. The GPU's `advance` returns
    /// the report of the last frame whose readback arrived, so wait for this one.
    pub fn advance(&mut self, frame_dt: f32) -> StepReport {
        self.initial = None;
        self.solver.advance(frame_dt);
        self.solver.sync()
    }

    /// One substep of exactly `dt` (waits for the GPU).
    pub fn step(&mut self, dt: f32) {
        self.initial = None;
        self.solver.step(dt);
        self.solver.sync();
    }

    pub fn set_velocity_inputs(&mut self, inputs: &[VelocityInput]) {
        self.solver.set_velocity_inputs(inputs);
    }

    /// The fluid's total force on the walls after the last substep (N).
    pub fn boundary_force(&self) -> Vec3 {
        self.solver.boundary_force()
    }

    /// The current state (blocking readbacks on the GPU).
    pub fn snapshot(&self) -> Snapshot {
        if let Some(init) = &self.initial {
            return init.clone();
        }
        let s = self.solver.snapshot();
        let params = self.solver.params().clone();
        Snapshot {
            positions: s.positions,
            velocities: s.velocities,
            densities: s.densities,
            pressures: s.pressures,
            ids: s.ids,
            mass: params.particle_mass(),
            params,
            tank: *self.solver.tank(),
            sound_speed: self.sound_speed,
        }
    }
}

/// Checks that the frames cover the requested time.
///
/// Each frame owes its own time plus what the last one left owing: `requested_time` is
/// that, and `requested_time − simulated_time` what this one leaves (no time lost or
/// invented).
/// - [`noctiluca_sph::FrameSubsteps::Carry`] (both backends): the last substep may run past
///   the frame, by less than one substep; the next frame owes that much less.
/// - CPU: every frame covers what it owes (`!capped`).
/// - GPU: the number of substeps a frame dispatches is estimated from the previous frame,
///   and time they could not cover is carried into the next frame (`capped` means
///   "carried"), never more than one frame.
///
/// [`FrameClock::finish`] checks Σ simulated = Σ requested within one frame on the GPU and
/// one substep on the CPU.
pub struct FrameClock {
    pub frame_dt: f32,
    pub frames: u32,
    pub requested: f64,
    pub simulated: f64,
    /// The most a frame carried into the next (s).
    pub max_carry: f32,
    /// The most a frame ran past what it owed (s): the water's lead.
    pub max_lead: f32,
    /// The longest substep so far (s).
    pub max_dt: f32,
    /// What the last frame left owing (< 0: ran past it).
    owing: f32,
}

impl FrameClock {
    pub fn new(frame_dt: f32) -> Self {
        Self {
            frame_dt,
            frames: 0,
            requested: 0.0,
            simulated: 0.0,
            max_carry: 0.0,
            max_lead: 0.0,
            max_dt: 0.0,
            owing: 0.0,
        }
    }

    pub fn check(&mut self, backend: Backend, r: &StepReport, tag: &str) {
        let f = self.frames;
        self.frames += 1;
        self.requested += self.frame_dt as f64;
        self.simulated += r.simulated_time as f64;
        self.max_dt = self.max_dt.max(r.dt_max);
        // f32 bookkeeping (remaining −= dt over ≤ a few hundred substeps): rounding is ~1e-9
        // s per operation; 1e-6 s is 6e-5 of a frame.
        let tol = 1e-6;
        // The CPU carries its lead but drops a residue below 1e-6 of the frame.
        let carried = if self.owing < 0.0 || backend == Backend::Gpu {
            self.owing
        } else {
            0.0
        };
        let owed = self.frame_dt + carried;
        assert!(
            (r.requested_time - owed).abs() < tol,
            "{tag}: frame {f} requested {} != frame {} + owed {}",
            r.requested_time,
            self.frame_dt,
            self.owing
        );
        let owing = r.requested_time - r.simulated_time;
        let lead = (-owing).max(0.0);
        assert!(
            lead <= self.max_dt * (1.0 + noctiluca_sph::timestep::LIMIT_SLACK) + tol,
            "{tag}: frame {f} ran {lead} s past what it owed (> one substep, {} s)",
            self.max_dt
        );
        match backend {
            Backend::Cpu => {
                assert!(
                    !r.capped,
                    "{tag}: frame {f} hit the substep cap ({} substeps)",
                    r.substeps
                );
            }
            Backend::Gpu => {
                assert!(
                    owing <= self.frame_dt + tol,
                    "{tag}: frame {f} carries {owing} s (> one frame; {} substeps)",
                    r.substeps
                );
            }
        }
        self.owing = owing;
        self.max_carry = self.max_carry.max(owing);
        self.max_lead = self.max_lead.max(lead);
    }

    /// Σ simulated = Σ requested: within one substep (the lead) on the CPU, within one frame
    /// on the GPU.
    pub fn finish(&self, backend: Backend, tag: &str) {
        let lag = self.requested - self.simulated;
        let tol = match backend {
            Backend::Cpu => {
                1e-5 * self.frames as f64 * self.frame_dt as f64
                    + self.max_dt as f64 * (1.0 + noctiluca_sph::timestep::LIMIT_SLACK as f64)
            }
            Backend::Gpu => (self.frame_dt + self.max_dt) as f64 + 1e-6,
        };
        assert!(
            lag.abs() <= tol,
            "{tag}: simulated {} s of {} s requested",
            self.simulated,
            self.requested
        );
    }
}

/// (kinetic, potential) energy in J; potential measured from the tank floor (y = tank.min.y).
pub fn energy(s: &impl State) -> (f64, f64) {
    let s = &*s.view();
    let m = s.mass as f64;
    let g = -s.params.gravity;
    let floor = s.tank.min;
    let mut ke = 0.0f64;
    let mut pe = 0.0f64;
    for (x, v) in s.positions.iter().zip(&s.velocities) {
        ke += 0.5 * m * v.truncate().length_squared() as f64;
        pe += m * g.dot(x.truncate() - floor) as f64;
    }
    (ke, pe)
}

/// Asserts the invariants every test shares: finite state, every particle in the tank, the
/// particle count and the set of ids conserved.
pub fn assert_sane(s: &impl State, n0: usize, what: &str) {
    let s = &*s.view();
    assert_eq!(s.len(), n0, "{what}: particle count");
    assert_eq!(s.velocities.len(), n0, "{what}: velocity count");
    assert_eq!(s.densities.len(), n0, "{what}: density count");
    assert_eq!(s.ids.len(), n0, "{what}: id count");
    let t = s.tank;
    for (k, (x, v)) in s.positions.iter().zip(&s.velocities).enumerate() {
        assert!(
            x.is_finite() && v.is_finite(),
            "{what}: slot {k} x={x} v={v}"
        );
        assert!(
            t.contains(x.truncate()),
            "{what}: slot {k} at {x} left the tank"
        );
    }
    assert!(
        s.densities.iter().all(|d| d.is_finite() && *d > 0.0),
        "{what}: density"
    );
    let mut ids = s.ids.clone();
    ids.sort_unstable();
    assert!(
        ids.iter().enumerate().all(|(i, &id)| i as u32 == id),
        "{what}: ids not a permutation"
    );
}

pub fn max_speed(s: &impl State) -> f32 {
    let s = &*s.view();
    s.velocities
        .iter()
        .map(|v| v.truncate().length())
        .fold(0.0, f32::max)
}

pub fn mean_speed(s: &impl State) -> f32 {
    let s = &*s.view();
    s.velocities
        .iter()
        .map(|v| v.truncate().length())
        .sum::<f32>()
        / s.len().max(1) as f32
}

/// Per-slot values `vals` in particle-id order (`ids[slot]` the particle in each slot).
pub fn per_id(vals: &[f32], ids: &[u32]) -> Vec<f32> {
    let mut out = vec![0.0f32; vals.len()];
    for (slot, &id) in ids.iter().enumerate() {
        out[id as usize] = vals[slot];
    }
    out
}

pub fn v4(v: Vec4) -> Vec3 {
    v.truncate()
}

pub fn tank(x: f32, y: f32, z: f32) -> Tank {
    Tank::new(Vec3::ZERO, Vec3::new(x, y, z))
}

/// Σ m e(ρ_i): the elastic energy the equation of state stores in compressed particles (J),
/// e(ρ) = ∫_{ρ0}^{ρ} p(ρ')/ρ'² dρ' (the SPH Lagrangian's internal energy; Monaghan 2005 §3).
/// Tait: e = (B/ρ0)[(x^{γ−1} − 1)/(γ−1) + 1/x − 1]; mueller2003 (clamped): e = k[ln x + 1/x − 1];
/// x = ρ/ρ0 > 1, 0 otherwise (pressures clamped at 0). DFSPH and PBF are incompressible
/// (constraints, no equation of state): 0.
pub fn internal_energy(s: &impl State) -> f64 {
    let s = &*s.view();
    let p = &s.params;
    let rho0 = p.rest_density as f64;
    let m = s.mass as f64;
    let e = |x: f64| -> f64 {
        if x <= 1.0 {
            return 0.0;
        }
        match p.solver {
            SolverKind::Wcsph => {
                let g = p.tait_gamma as f64;
                let c = s.sound_speed as f64;
                let b = rho0 * c * c / g;
                b / rho0 * ((x.powf(g - 1.0) - 1.0) / (g - 1.0) + 1.0 / x - 1.0)
            }
            SolverKind::Mueller2003 => p.stiffness as f64 * (x.ln() + 1.0 / x - 1.0),
            SolverKind::Dfsph | SolverKind::Pbf => 0.0,
        }
    };
    s.densities.iter().map(|&d| m * e(d as f64 / rho0)).sum()
}

/// Mechanical + internal energy (J).
pub fn total_energy(s: &impl State) -> f64 {
    let s = &*s.view();
    let (k, p) = energy(s);
    k + p + internal_energy(s)
}
