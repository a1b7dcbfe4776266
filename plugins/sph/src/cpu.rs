//! The CPU reference backend (rayon), structure of arrays.
//!
//! Every per-step computation is a *pass*: a loop over particles (in parallel) that reads its
//! neighbours' data written by earlier passes and writes only its own particle's entries, so
//! the GPU backend can run each pass as one compute dispatch over the same buffers.
//!
//! Pass sequence per substep (all solvers start with 1–2):
//! 1. **grid**: cell per particle, counts, exclusive prefix sum, scatter → `sorted`.
//! 2. **reorder**: permute `pos`, `vel`, `id` into slot order (ping-pong buffers).
//!
//! `mueller2003` (Müller et al. 2003, seed §3 with docs/sph.md corrections; poly6 / spiky / visc):
//! 3. **density**: ρ_i = Σ_j m W_poly6 + Σ_b ψ_b W_poly6 (eq. 5 + Akinci eq. 6); p_i = k(ρ_i − ρ0).
//! 4. **forces**: a_i = (f_press + f_vis)/ρ_i + g (eqs. 7, 8, 12) plus the boundary terms.
//! 5. **integrate**: v += dt a; velocity inputs; x += dt v (eq. 13); clamp into the tank.
//!
//! `wcsph` (Becker & Teschner 2007; cubic spline): as mueller2003 with the Tait equation in 3,
//! the symmetric pressure acceleration and the Monaghan viscosity in 4.
//!
//! `dfsph` (Bender & Koschier 2015/2017, Alg. 1; cubic spline):
//! 3. **density + α**: the substep's neighbour lists with ∇W_ij (`neighbours.rs`), then over
//!    them ρ_i, α_i = 1/(|Σ_j m∇W_ij + Σ_b ψ_b∇W_ib|² + Σ_j |m∇W_ij|²) and the neighbour
//!    count; every later pass of the substep reads the lists instead of the grid.
//! 4. **divergence solve**, repeated: (a) Dρ_i = Σ_j m v_ij·∇W_ij + Σ_b ψ_b v_ib·∇W_ib,
//!    κ_i = max(Dρ_i, 0)/dt · α_i (0 with < 20 neighbours), mean error; stop if below tolerance;
//!    (b) v_i −= dt (Σ_j m (κ_i + κ_j)∇W_ij + Σ_b ψ_b κ_i ∇W_ib).
//! 5. **non-pressure accel**: a_i = g + viscosity. 6. **predict**: v += dt a; velocity inputs.
//! 7. **density solve**, repeated: (a) ρ*_i = ρ_i + dt (Σ_j m v_ij·∇W_ij + Σ_b ψ_b v_ib·∇W_ib),
//!    κ_i = max(ρ*_i − ρ0, 0)/dt² · α_i, mean error; stop if ≥ min_iterations and below
//!    tolerance; (b) the same velocity update as 4(b).
//! 8. **advect**: x += dt v; clamp into the tank.
//!
//! With `SphParams::warm_start` each DFSPH solve (4 and 7) begins with a warm pass: κ_i is
//! half the particle's κ sum from its previous solve of that kind where its error is
//! positive, and (b) applies it (`dfsph_solve`).
//!
//! `pbf` (Macklin & Müller 2013): predict, then the grid and lists on the predicted positions,
//! then a few Jacobi projections of the density constraint (`cpu/pbf.rs`).
//!
//! Last, when `SphParams::compute_boundary_forces` is set or bodies (props) are in the
//! water: **boundary forces**, a pass over boundary particles gathering from fluid neighbours
//! the opposite of the force each boundary particle exerted (Akinci eq. 11); the tank's
//! walls' only when asked for.

use crate::boundary::{BodyForces, BodyHandle, BodyMotion, BoundarySet};
use crate::grid::{UniformGrid, permute};
use crate::kernels::KernelConstants;
use crate::neighbours::NeighbourLists;
use crate::params::{FrameSubsteps, SolverKind, SphParams, Tank};
use crate::setup::fluid_height;
use crate::timestep::{adaptive_dt, carried_substep, substeps_for_frame};
use glam::{Mat3, Vec3, Vec4};
use rayon::prelude::*;

pub(crate) mod pbf;

/// Forcing of the water (the hand, a stirrer): a contract type, written by other plugins.
pub use noctiluca_signals::VelocityInput;

/// Fields computed only on request (docs/architecture.md: a term nobody reads is not computed).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct DerivedFields {
    /// |v| per particle.
    pub speed: bool,
    /// Shear rate γ̇ = √(2 D:D) per particle, D the symmetric part of the velocity gradient.
    pub shear_rate: bool,
}

/// What one `advance` call did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepReport {
    pub substeps: u32,
    pub dt_min: f32,
    pub dt_max: f32,
    /// Σ dt actually simulated (s).
    pub simulated_time: f32,
    /// The time the frame owed (s): the frame's time, less the lead the water's clock had
    /// at its start ([`crate::FrameSubsteps::Carry`]; ≤ 0 when that lead was a whole frame),
    /// plus, on the GPU, the time earlier frames could not cover. With `Carry`
    /// `simulated_time` may exceed it by less than one substep: the new lead.
    pub requested_time: f32,
    /// The substep cap bound: `simulated_time < requested_time`.
    pub capped: bool,
    /// Largest, over the substeps, mean relative compression ⟨max(ρ − ρ0, 0)⟩/ρ0
    /// (DFSPH: of the predicted density at the end of the density solve).
    pub max_density_error: f32,
    /// DFSPH: total iterations of both solvers over all substeps (0 for the others).
    pub iterations: u32,
    /// DFSPH: largest density-solve iteration count of one substep.
    pub max_iterations_in_substep: u32,
    /// Particle-substeps clamped back into the tank by the safety net.
    pub clamped: u32,
    /// Largest particle speed after the last substep (m/s).
    pub v_max: f32,
    /// The flow at the frame's end, when asked for (`set_flow_stats`).
    pub flow: Option<FlowStats>,
    /// GPU backend: the GPU's own seconds for this frame's water, from timestamps at the
    /// start and end of its passes, where the adapter has them (None on the CPU backend).
    pub gpu_seconds: Option<f32>,
}

impl StepReport {
    /// The report of this call and the `later` one after it, as one call over both: counts
    /// and times summed, extremes taken over both, what describes the end (speed, flow,
    /// GPU seconds) the later one's. The time owed is the frame's less the lead at the
    /// first call's start: the later call owed its own less this one's lead
    /// ([`crate::FrameSubsteps::Carry`]), which the sum adds back.
    pub fn then(&self, later: &StepReport) -> StepReport {
        let dt_min = match (self.substeps, later.substeps) {
            (0, _) => later.dt_min,
            (_, 0) => self.dt_min,
            _ => self.dt_min.min(later.dt_min),
        };
        StepReport {
            substeps: self.substeps + later.substeps,
            dt_min,
            dt_max: self.dt_max.max(later.dt_max),
            simulated_time: self.simulated_time + later.simulated_time,
            requested_time: self.requested_time
                + later.requested_time
                + (self.simulated_time - self.requested_time).max(0.0),
            capped: self.capped || later.capped,
            max_density_error: self.max_density_error.max(later.max_density_error),
            iterations: self.iterations + later.iterations,
            max_iterations_in_substep: self
                .max_iterations_in_substep
                .max(later.max_iterations_in_substep),
            clamped: self.clamped + later.clamped,
            v_max: later.v_max,
            flow: later.flow,
            gpu_seconds: later.gpu_seconds,
        }
    }
}

/// The fluid's motion at a frame's end, summed over its particles (sound's flow figures).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct FlowStats {
    /// ⟨|v|⟩ (m/s).
    pub mean_speed: f32,
    /// max |v| (m/s).
    pub max_speed: f32,
    /// ⟨½|v|²⟩, kinetic energy per unit mass (J/kg).
    pub mean_kinetic_energy: f32,
}

impl FlowStats {
    /// The statistics of `velocities` (xyz, m/s).
    pub fn of(velocities: &[Vec4]) -> FlowStats {
        let (mut sum, mut energy, mut max) = (0.0f64, 0.0f64, 0.0f32);
        for v in velocities {
            let s = v.truncate().length();
            sum += s as f64;
            energy += 0.5 * (s as f64) * (s as f64);
            max = max.max(s);
        }
        let n = velocities.len().max(1) as f64;
        FlowStats {
            mean_speed: (sum / n) as f32,
            max_speed: max,
            mean_kinetic_energy: (energy / n) as f32,
        }
    }
}

/// Per-substep statistics.
#[derive(Clone, Copy, Debug, Default)]
struct SubstepStats {
    density_error: f32,
    iterations: u32,
    density_iterations: u32,
    clamped: u32,
}

/// Read-only view used by the neighbour loops (no velocities, so passes may write those).
#[derive(Clone, Copy)]
struct Ctx<'a> {
    kc: KernelConstants,
    m: f32,
    pos: &'a [Vec4],
    grid: &'a UniformGrid,
    b: &'a BoundarySet,
}

impl Ctx<'_> {
    #[inline]
    fn fluid(&self, x: Vec3, f: impl FnMut(usize, Vec3, f32)) {
        self.grid.for_each_neighbor(x, self.pos, self.kc.h, f)
    }
    #[inline]
    fn boundary(&self, x: Vec3, f: impl FnMut(usize, Vec3, f32)) {
        self.b
            .grid
            .for_each_neighbor(x, self.b.positions(), self.kc.h, f)
    }
    /// Density kernel of the solver.
    #[inline]
    fn w(&self, solver: SolverKind, r: f32) -> f32 {
        match solver {
            SolverKind::Mueller2003 => self.kc.poly6(r * r),
            _ => self.kc.cubic(r),
        }
    }
    #[inline]
    fn grad(&self, solver: SolverKind, x: Vec3, r: f32) -> Vec3 {
        grad(&self.kc, solver, x, r)
    }
}

/// Pressure-gradient kernel of the solver: spiky for mueller2003, cubic spline otherwise.
#[inline]
fn grad(kc: &KernelConstants, solver: SolverKind, x: Vec3, r: f32) -> Vec3 {
    match solver {
        SolverKind::Mueller2003 => kc.spiky_grad(x, r),
        _ => kc.cubic_grad(x, r),
    }
}

/// Viscosity of Monaghan 2005 ("Smoothed particle hydrodynamics", Rep. Prog. Phys. 68,
/// eq. 6.14 with α-free form; SPlisHSPlasH `Viscosity_Standard`):
/// a_i += 2(d+2) ν Σ_j V_j (v_ij·x_ij)/(|x_ij|² + 0.01h²) ∇W_ij, d = 3, V_j = m_j/ρ_j.
#[inline]
fn visc_monaghan(nu: f32, vol: f32, vij: Vec3, xij: Vec3, r: f32, h2: f32, grad: Vec3) -> Vec3 {
    grad * (10.0 * nu * vol * vij.dot(xij) / (r * r + 0.01 * h2))
}

/// The fluid–boundary pressure factor in a_i −= Σ_b ψ_b · factor · (p_i/ρ_i²) ∇W_ib.
/// - mueller2003 and wcsph: 1, Akinci eq. (10): the energy-consistent (Lagrangian) wall force,
///   the gradient of the internal energy the wall's density contribution stores. With 2
///   ("pressure mirroring", p_b = p_i) wcsph's hydrostatic bottom layer is exact, but each wall
///   impact returns more energy than it stored: without viscosity the energy doubled within
///   0.3 s (`tests/hard_cases.rs::near_zero_viscosity`). The price of 1: the bottom layer
///   crowds the wall a little and its pressure is too high (the slope fit through it gave 1.41×).
///   For mueller2003, 1 with its (p_i + p_j)/2 form is the same mirrored average.
/// - dfsph: 2 (κ_i plays p_i/ρ_i²). With 1 (SPlisHSPlasH) the bottom layer cannot carry the
///   column without crowding the wall (dp/dy 1.5×); DFSPH stores no elastic energy, so the
///   energy pump above does not arise (the inviscid case holds 15 %). α keeps the standard
///   diagonal (a step size only: the fixed point ρ* = ρ0 does not depend on it).
/// - pbf: 1, the projection of its constraint: a wall particle adds ψ_b∇W_ib/ρ0 to ∇_i C_i
///   and has no constraint of its own (`cpu/pbf.rs`). With 2 the Jacobi projection
///   overshoots at the walls and a resting column jitters (mean speed 0.19 m/s against 0.04).
#[inline]
pub(crate) fn mirror(solver: SolverKind) -> f32 {
    match solver {
        SolverKind::Dfsph => 2.0,
        _ => 1.0,
    }
}

/// The safety net of every position update: x = `to` clamped into [lo, hi], and where a face
/// was hit the velocity component pointing out through it dropped. Returns whether it
/// clamped.
#[inline]
fn clamp_into(lo: Vec3, hi: Vec3, x: &mut Vec4, v: &mut Vec3, to: Vec3) -> bool {
    let xc = to.clamp(lo, hi);
    let hit = xc != to;
    if hit {
        let out_lo = to.cmplt(lo) & v.cmplt(Vec3::ZERO);
        let out_hi = to.cmpgt(hi) & v.cmpgt(Vec3::ZERO);
        *v = Vec3::select(out_lo | out_hi, Vec3::ZERO, *v);
    }
    *x = xc.extend(0.0);
    hit
}

/// Acceleration of fluid particle i by boundary particle b: pressure (Akinci 2012 eq. 10 with
/// the [`mirror`] factor) plus optional wall viscosity. `p_rho2` is p_i/ρ_i² (or DFSPH's κ_i).
#[allow(clippy::too_many_arguments)]
#[inline]
fn boundary_accel(
    kc: &KernelConstants,
    solver: SolverKind,
    nu_b: f32,
    rho0: f32,
    xib: Vec3,
    r: f32,
    psi: f32,
    vib: Vec3,
    rho_i: f32,
    p_rho2: f32,
) -> Vec3 {
    let grad = grad(kc, solver, xib, r);
    let mut a = grad * (-psi * mirror(solver) * p_rho2);
    if nu_b > 0.0 {
        a += match solver {
            // Müller eq. 8 with v_b and μ = ρ0 ν_b, divided by ρ_i; boundary volume ψ/ρ0.
            SolverKind::Mueller2003 => -vib * (nu_b * psi / rho_i * kc.visc_laplacian(r)),
            _ => visc_monaghan(nu_b, psi / rho0, vib, xib, r, kc.h2, grad),
        };
    }
    a
}

/// Runs `op` on a worker of the current rayon pool, the calling thread waiting for it.
///
/// A parallel loop started from a thread outside the pool (the installation's frame, a
/// benchmark's loop) hands its work to the pool and sleeps until the pool has done it: a
/// worker woken and then the caller, for every loop, and a PBF substep runs about 25 of
/// them. Started on a worker, a loop splits on that worker's own deque and the other
/// workers steal from it, so a frame pays one hand-over instead of one per loop: the
/// reference dam break's PBF took 0.90–1.03 against 1.04–1.26 wall s per simulated second,
/// DFSPH 2.45–2.57 against 2.59–2.95, in three alternated pairs of runs, the same bits
/// (README, "Where the threads waited"). `rayon::scope` runs its closure on a worker
/// (`rayon::in_place_scope` is the form that does not); called on a worker already (inside
/// `ThreadPool::install`, or nested) it runs in place.
fn on_pool<R: Send>(op: impl FnOnce() -> R + Send) -> R {
    rayon::scope(|_| op())
}

/// The CPU SPH solver. Arrays are in grid-slot order, which changes every substep; follow a
/// particle with [`CpuSolver::particle_ids`].
///
/// Stepping allocates nothing. (rayon itself allocates a queue block every 63 parallel loops
/// started from a thread outside its pool; step inside `ThreadPool::install` to avoid even
/// that — `tests/no_alloc.rs`.)
pub struct CpuSolver {
    params: SphParams,
    tank: Tank,
    kc: KernelConstants,
    mass: f32,
    /// Sound speed used by the CFL condition (m/s).
    sound_speed: f32,
    grid: UniformGrid,
    boundary: BoundarySet,

    pos: Vec<Vec4>,
    vel: Vec<Vec4>,
    id: Vec<u32>,
    density: Vec<f32>,
    /// Pressure (Pa). DFSPH: the equivalent (κ_density + κ_divergence)·ρ².
    pressure: Vec<f32>,
    /// p/ρ² (mueller2003: p⁺/ρ²; dfsph: κ of the current iteration).
    p_rho2: Vec<f32>,
    accel: Vec<Vec4>,
    // DFSPH.
    alpha: Vec<f32>,
    neighbours: Vec<u32>,
    kappa_sum: Vec<f32>,
    /// By particle id: the κ sums of the particle's last divergence and density solves,
    /// times dt and dt² (so they do not depend on the step), for the warm start.
    warm_divergence: Vec<f32>,
    warm_density: Vec<f32>,
    /// The substep's neighbours and kernel gradients, for the DFSPH solves and PBF.
    lists: NeighbourLists,
    pbf: pbf::PbfConstants,
    /// PBF's sums over half rows.
    half: pbf::PbfSums,
    /// PBF: m/ρ_i of the last density pass, for XSPH, vorticity and ∇v.
    volume: Vec<f32>,
    /// PBF: the guard is on (`pbf_guard`): the last substep left more compression than it
    /// (after a doubled substep, than half of it), so the next runs twice the iterations.
    pbf_guarded: bool,
    // Ping-pong scratch for the reorder.
    tmp4: Vec<Vec4>,
    tmp_u32: Vec<u32>,

    inputs: Vec<VelocityInput>,
    derived: DerivedFields,
    /// Flow statistics wanted in the report.
    flow_stats: bool,
    speed: Vec<f32>,
    shear: Vec<f32>,

    v_max: f32,
    /// PBF: the fastest approach of two fluid neighbours in the last substep (m/s).
    v_approach: f32,
    /// How far the water's clock is ahead of the frames' ([`FrameSubsteps::Carry`], s).
    lead: f32,
    a_max: f32,
    /// Largest density at the last density pass (kg/m³), for the Tait sound speed.
    rho_max: f32,
    time: f64,
    /// The last `advance`'s report.
    last_report: StepReport,
}

impl CpuSolver {
    /// A solver for fluid particles at `positions` with `velocities` (same length) in `tank`.
    /// Allocates every buffer here; `step`/`advance` allocate nothing afterwards.
    pub fn new(
        params: SphParams,
        tank: Tank,
        positions: &[Vec3],
        velocities: &[Vec3],
    ) -> Result<Self, String> {
        params.validate()?;
        if positions.len() != velocities.len() {
            return Err(format!(
                "{} positions but {} velocities",
                positions.len(),
                velocities.len()
            ));
        }
        if !(tank.max.cmpgt(tank.min).all() && tank.min.is_finite() && tank.max.is_finite()) {
            return Err(format!(
                "tank min {} must be below max {}",
                tank.min, tank.max
            ));
        }
        if let Some(i) = positions.iter().position(|p| !tank.contains(*p)) {
            return Err(format!(
                "particle {i} at {} is outside the tank",
                positions[i]
            ));
        }
        if let Some(i) = velocities.iter().position(|v| !v.is_finite()) {
            return Err(format!("particle {i} has a non-finite velocity"));
        }
        let n = positions.len();
        let h = params.support_radius();
        let kc = KernelConstants::new(h);
        let sound_speed = params.effective_sound_speed(fluid_height(positions, params.spacing));
        let boundary = BoundarySet::tank(&tank, params.spacing, h, params.rest_density);
        let mut s = Self {
            mass: params.particle_mass(),
            grid: UniformGrid::new(tank.min, tank.max, h, n),
            boundary,
            kc,
            sound_speed,
            pos: positions.iter().map(|p| p.extend(0.0)).collect(),
            vel: velocities.iter().map(|v| v.extend(0.0)).collect(),
            id: (0..n as u32).collect(),
            density: vec![params.rest_density; n],
            pressure: vec![0.0; n],
            p_rho2: vec![0.0; n],
            accel: vec![Vec4::ZERO; n],
            alpha: vec![0.0; n],
            neighbours: vec![0; n],
            kappa_sum: vec![0.0; n],
            warm_divergence: vec![0.0; n],
            warm_density: vec![0.0; n],
            lists: NeighbourLists::default(),
            pbf: pbf::PbfConstants::new(
                &kc,
                params.spacing,
                params.pbf_relaxation,
                params.pbf_tensile,
            ),
            half: pbf::PbfSums::default(),
            volume: vec![0.0; n],
            pbf_guarded: false,
            tmp4: vec![Vec4::ZERO; n],
            tmp_u32: vec![0; n],
            inputs: Vec::with_capacity(16),
            derived: DerivedFields::default(),
            flow_stats: false,
            speed: Vec::new(),
            shear: Vec::new(),
            v_max: 0.0,
            v_approach: 0.0,
            lead: 0.0,
            a_max: params.gravity.length(),
            rho_max: params.rest_density,
            time: 0.0,
            last_report: StepReport::default(),
            params,
            tank,
        };
        s.v_max = s.max_speed();
        s.sort_and_density();
        // The first step's force condition needs the initial accelerations (overlapping
        // starts have huge ones).
        if matches!(s.params.solver, SolverKind::Mueller2003 | SolverKind::Wcsph) {
            s.explicit_forces();
        }
        Ok(s)
    }

    // ---------------------------------------------------------------- public API

    /// One substep of length `dt` (s).
    pub fn step(&mut self, dt: f32) {
        on_pool(|| {
            self.boundary.reset_impulses();
            self.substep(dt);
        })
    }

    /// Advance by `frame_dt` in adaptive substeps, each bounded by the CFL, viscous, force
    /// and approach conditions ([`crate::timestep`]):
    /// - [`FrameSubsteps::Even`]: spread evenly over what remains, so that Σ dt = frame_dt;
    /// - [`FrameSubsteps::Carry`]: each as long as its limit, until the frame's time less
    ///   the water's lead ([`Self::lead`]) is covered; the last may end past the frame,
    ///   which becomes the next lead.
    ///
    /// Unless `max_substeps_per_frame` binds (then `StepReport::capped`). Derived fields,
    /// if requested, are computed at the end. A frame that takes no substep (its time
    /// within the lead) keeps the bodies' forces of the last one that did.
    pub fn advance(&mut self, frame_dt: f32) -> StepReport {
        on_pool(|| self.advance_on_pool(frame_dt))
    }

    /// [`Self::advance`] over a part of a frame that later calls go on with: the derived
    /// fields and flow statistics, which describe the frame's end, are left to the call
    /// that ends it (they keep their last values meanwhile).
    pub fn advance_part(&mut self, dt: f32) -> StepReport {
        let derived = std::mem::take(&mut self.derived);
        let flow = std::mem::replace(&mut self.flow_stats, false);
        let report = self.advance(dt);
        self.derived = derived;
        self.flow_stats = flow;
        report
    }

    /// [`Self::advance`], on a worker of the pool.
    fn advance_on_pool(&mut self, frame_dt: f32) -> StepReport {
        let frame_dt = frame_dt.max(0.0);
        let owed = frame_dt - self.lead;
        let mut rep = StepReport {
            requested_time: owed,
            dt_min: f32::INFINITY,
            ..Default::default()
        };
        let cap = self.params.max_substeps_per_frame;
        let carry = self.params.frame_substeps == FrameSubsteps::Carry;
        let mut remaining = owed;
        // Stop at a rounding residue rather than taking a tiny last substep.
        let eps = 1e-6 * frame_dt;
        while remaining > eps && rep.substeps < cap {
            let limit = self.dt_limit();
            let dt = if carry {
                carried_substep(remaining, limit)
            } else {
                match substeps_for_frame(remaining, limit, cap - rep.substeps) {
                    (0, _) => break,
                    (_, dt) => dt,
                }
            };
            if rep.substeps == 0 {
                self.boundary.reset_impulses();
            }
            let st = self.substep(dt);
            rep.substeps += 1;
            rep.dt_min = rep.dt_min.min(dt);
            rep.dt_max = rep.dt_max.max(dt);
            rep.simulated_time += dt;
            rep.max_density_error = rep.max_density_error.max(st.density_error);
            rep.iterations += st.iterations;
            rep.max_iterations_in_substep =
                rep.max_iterations_in_substep.max(st.density_iterations);
            rep.clamped += st.clamped;
            remaining -= dt;
        }
        if rep.substeps == 0 {
            rep.dt_min = 0.0;
        }
        self.lead = (-remaining).max(0.0);
        rep.capped = remaining > eps;
        rep.v_max = self.v_max;
        if self.derived.speed || self.derived.shear_rate {
            // A PBF substep ends with a sweep at its final positions (`pbf_density`): the
            // densities, and the rows' kernels, are those of the state it leaves, so the
            // derived fields read them as they are. Sorting and building the rows again
            // cost a seventh of a `scenes/default.toml` frame's instructions (two
            // substeps). Rows built at the substep's predicted positions miss only the
            // pairs that came within h during its iterations, where W and ∇W are near 0
            // (tests/pbf.rs: densities within 6e-5, shear rates within 0.2 % of the
            // largest, of rows built afresh).
            if self.params.solver != SolverKind::Pbf || rep.substeps == 0 {
                self.sort_and_density();
            }
            self.derived_fields();
        }
        if self.flow_stats {
            rep.flow = Some(FlowStats::of(self.velocities()));
        }
        self.last_report = rep;
        rep
    }

    /// How far the water's clock is ahead of the frames' (s): 0 with
    /// [`FrameSubsteps::Even`], less than one substep with [`FrameSubsteps::Carry`].
    pub fn lead(&self) -> f32 {
        self.lead
    }

    /// The last `advance`'s report (the CPU has nothing in flight to wait for).
    pub fn last_report(&self) -> StepReport {
        self.last_report
    }

    /// The adaptive step limit for the current state (s).
    pub fn dt_limit(&self) -> f32 {
        // Tait: the local sound speed grows with compression, c = c0 (ρ/ρ0)^((γ−1)/2)
        // (dp/dρ = c0² (ρ/ρ0)^(γ−1)); use the most compressed particle.
        let c = if self.params.solver == SolverKind::Wcsph {
            let x = (self.rho_max / self.params.rest_density).max(1.0);
            self.sound_speed * x.powf(0.5 * (self.params.tait_gamma - 1.0))
        } else {
            self.sound_speed
        };
        let (v, a, u) = (self.v_max, self.a_max, self.v_approach);
        adaptive_dt(&self.params, self.kc.h, c, v, a, u).0
    }

    /// Adds a rigid body (a prop) sampled by boundary particles at `local_points` (body
    /// frame) with masses `psi` (see [`crate::boundary::akinci_psi`]). Set-up time only.
    pub fn add_body(
        &mut self,
        local_points: &[Vec3],
        psi: &[f32],
        motion: BodyMotion,
    ) -> BodyHandle {
        self.boundary.add_body(local_points, psi, motion)
    }

    /// The body's motion for the coming frame, from the frame's start: its particles move
    /// with it every substep, from where it is at the water's clock (the lead ahead).
    pub fn set_body_motion(&mut self, body: BodyHandle, motion: BodyMotion) {
        self.boundary.set_body_motion(body, motion, self.lead);
    }

    /// The fluid's mean force and torque on each body over the last `advance` or `step`
    /// (index = handle), and the fastest particle at its end.
    pub fn body_forces(&self) -> BodyForces {
        BodyForces {
            bodies: self.boundary.body_forces(),
            v_max: self.v_max,
        }
    }

    /// Replace the velocity inputs (applied every substep until replaced; `&[]` clears).
    pub fn set_velocity_inputs(&mut self, inputs: &[VelocityInput]) {
        self.inputs.clear();
        self.inputs.extend_from_slice(inputs);
    }

    /// The accuracy the frame budget affords (`budget.rs`): the CFL number, PBF's
    /// iterations and guard, DFSPH's tolerance. Allocates nothing.
    pub fn set_accuracy(&mut self, accuracy: crate::budget::Accuracy) {
        accuracy.apply(&mut self.params);
    }

    /// Gravity, kinematic viscosity and XSPH from `params`, from the next substep on (a
    /// scene's live control); the time step follows them (its force and viscous
    /// conditions read them each substep).
    pub fn set_forces(&mut self, params: &SphParams) {
        self.params.gravity = params.gravity;
        self.params.kinematic_viscosity = params.kinematic_viscosity;
        self.params.xsph = params.xsph;
        self.a_max = self.a_max.max(params.gravity.length());
    }

    /// Choose the derived fields computed at the end of each `advance` (buffers are allocated
    /// here, not per step).
    /// Flow statistics in the reports from the next frame on.
    pub fn set_flow_stats(&mut self, on: bool) {
        self.flow_stats = on;
    }

    pub fn set_derived(&mut self, derived: DerivedFields) {
        self.derived = derived;
        let n = self.len();
        self.speed = if derived.speed {
            vec![0.0; n]
        } else {
            Vec::new()
        };
        self.shear = if derived.shear_rate {
            vec![0.0; n]
        } else {
            Vec::new()
        };
    }

    /// Re-sort, recompute density and the requested derived fields for the current state.
    /// `advance` calls it; call it directly after `step` or `new`.
    pub fn update_derived(&mut self) {
        on_pool(|| {
            self.sort_and_density();
            self.derived_fields();
        })
    }

    /// The requested derived fields from the current rows and densities (the state's own:
    /// [`Self::sort_and_density`], or the sweep that ends a PBF substep).
    fn derived_fields(&mut self) {
        if self.derived.speed {
            self.speed
                .par_iter_mut()
                .zip(self.vel.par_iter())
                .for_each(|(s, v)| *s = v.truncate().length());
        }
        if !self.derived.shear_rate {
            return;
        }
        // ∇v_i ≈ Σ_j V_j (v_j − v_i) ⊗ ∇W_ij (Monaghan 2005 §4, the difference form that is
        // exact for constant fields), walls with V_b = ψ_b/ρ0 and their velocity;
        // γ̇ = √(2 D:D), D = ½(∇v + ∇vᵀ), so simple shear u = γ̇ y gives γ̇. PBF's fluid rows
        // are half rows: their sum comes from a sweep over them.
        let solver = self.params.solver;
        if solver == SolverKind::Pbf {
            self.pbf_velocity_gradient();
        }
        let half = self.half.velocity_gradient();
        let c = Ctx {
            kc: self.kc,
            m: self.mass,
            pos: &self.pos,
            grid: &self.grid,
            b: &self.boundary,
        };
        let rho0 = self.params.rest_density;
        let (vel, rho, lists) = (&self.vel, &self.density, &self.lists);
        self.shear.par_iter_mut().enumerate().for_each(|(i, out)| {
            let xi = c.pos[i].truncate();
            let vi = vel[i].truncate();
            // PBF: the fluid's part is its sweep's.
            let mut l = if solver == SolverKind::Pbf {
                half.get(i)
            } else {
                Mat3::ZERO
            };
            let mut add = |dv: Vec3, g: Vec3, vol: f32| {
                l += Mat3::from_cols(dv * g.x, dv * g.y, dv * g.z) * vol;
            };
            match solver {
                SolverKind::Pbf => {}
                // The whole rows `sort_and_density` just built, in the walk's order.
                SolverKind::Dfsph => {
                    let (js, gs) = lists.fluid.row(i);
                    for (&j, g) in js.iter().zip(gs) {
                        let j = j as usize;
                        add(vel[j].truncate() - vi, g.truncate(), c.m / rho[j]);
                    }
                }
                _ => {
                    c.fluid(xi, |j, x, r| {
                        add(vel[j].truncate() - vi, c.grad(solver, x, r), c.m / rho[j])
                    });
                    c.boundary(xi, |b, x, r| {
                        add(
                            c.b.velocities[b].truncate() - vi,
                            c.grad(solver, x, r),
                            c.b.psi[b] / rho0,
                        )
                    });
                }
            }
            // DFSPH and PBF: the walls' rows.
            if matches!(solver, SolverKind::Dfsph | SolverKind::Pbf) {
                let (bs, gs) = lists.boundary.row(i);
                for (&b, g) in bs.iter().zip(gs) {
                    let b = b as usize;
                    add(
                        c.b.velocities[b].truncate() - vi,
                        g.truncate(),
                        c.b.psi[b] / rho0,
                    );
                }
            }
            let d = (l + l.transpose()) * 0.5;
            let dd =
                d.x_axis.length_squared() + d.y_axis.length_squared() + d.z_axis.length_squared();
            *out = (2.0 * dd).sqrt();
        });
    }

    pub fn len(&self) -> usize {
        self.pos.len()
    }

    /// Bytes held by the per-particle arrays (fluid state, scratch, the grid's particle
    /// arrays), per particle; the boundary and the grid's cells are not included.
    pub fn bytes_per_particle(&self) -> usize {
        fn b<T>(v: &Vec<T>) -> usize {
            v.capacity() * std::mem::size_of::<T>()
        }
        let total = b(&self.pos)
            + b(&self.vel)
            + b(&self.id)
            + b(&self.density)
            + b(&self.pressure)
            + b(&self.p_rho2)
            + b(&self.accel)
            + b(&self.alpha)
            + b(&self.neighbours)
            + b(&self.kappa_sum)
            + b(&self.warm_divergence)
            + b(&self.warm_density)
            + self.lists.bytes()
            + self.half.bytes()
            + b(&self.volume)
            + b(&self.tmp4)
            + b(&self.tmp_u32)
            + b(&self.speed)
            + b(&self.shear)
            + b(&self.grid.particle_cell)
            + b(&self.grid.sorted);
        total / self.len().max(1)
    }
    pub fn is_empty(&self) -> bool {
        self.pos.is_empty()
    }
    /// Positions (xyz; w = 0), slot order.
    pub fn positions(&self) -> &[Vec4] {
        &self.pos
    }
    /// Velocities (xyz; w = 0), slot order.
    pub fn velocities(&self) -> &[Vec4] {
        &self.vel
    }
    /// Densities from the start of the last substep (kg/m³).
    pub fn densities(&self) -> &[f32] {
        &self.density
    }
    /// Pressures from the last substep (Pa); DFSPH: the equivalent pressure κ·ρ².
    pub fn pressures(&self) -> &[f32] {
        &self.pressure
    }
    /// `particle_ids()[k]` is the input index of the particle now in slot k.
    pub fn particle_ids(&self) -> &[u32] {
        &self.id
    }
    /// |v| per particle, if requested in [`Self::set_derived`] (else empty).
    pub fn speed(&self) -> &[f32] {
        &self.speed
    }
    /// By particle id: `[κ·dt, κ·dt²]` of its last DFSPH divergence and density solves.
    pub(crate) fn warm_start_sums(&self) -> Vec<[f32; 2]> {
        self.warm_divergence
            .iter()
            .zip(&self.warm_density)
            .map(|(&v, &d)| [v, d])
            .collect()
    }

    /// Shear rate (1/s) per particle, if requested (else empty).
    pub fn shear_rate(&self) -> &[f32] {
        &self.shear
    }
    pub fn boundary(&self) -> &BoundarySet {
        &self.boundary
    }
    pub fn params(&self) -> &SphParams {
        &self.params
    }
    pub fn tank(&self) -> &Tank {
        &self.tank
    }
    /// Mass of each fluid particle (kg).
    pub fn particle_mass(&self) -> f32 {
        self.mass
    }
    /// The sound speed in the CFL condition (m/s).
    pub fn sound_speed(&self) -> f32 {
        self.sound_speed
    }
    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }
    /// PBF's absolute constants (the GPU backend uploads them).
    pub(crate) fn pbf_constants(&self) -> pbf::PbfConstants {
        self.pbf
    }
    /// Particles the neighbour grid had to clamp at the last sort (0 while all are in the tank).
    pub fn grid_clamped(&self) -> u32 {
        self.grid.clamped
    }

    // ---------------------------------------------------------------- passes

    fn max_speed(&self) -> f32 {
        self.vel
            .par_iter()
            .map(|v| v.truncate().length())
            .reduce(|| 0.0, f32::max)
    }

    /// Passes 1–2 (grid, reorder) and the density pass.
    fn sort_and_density(&mut self) {
        self.sort();
        match self.params.solver {
            SolverKind::Dfsph => {
                self.lists
                    .build(&self.pos, &self.grid, &self.boundary, &self.kc, false);
                self.dfsph_density_pass();
            }
            SolverKind::Pbf => {
                self.lists
                    .build(&self.pos, &self.grid, &self.boundary, &self.kc, true);
                self.pbf_density(false);
            }
            _ => self.density_pass(),
        }
        self.rho_max = self.density.par_iter().copied().reduce(|| 0.0, f32::max);
    }

    /// Passes 1–2: the grid of the current positions, and the particles' arrays in its order.
    fn sort(&mut self) {
        let n = self.len();
        self.grid.build(&self.pos);
        let sorted = &self.grid.sorted[..n];
        permute(sorted, &self.pos, &mut self.tmp4);
        std::mem::swap(&mut self.pos, &mut self.tmp4);
        permute(sorted, &self.vel, &mut self.tmp4);
        std::mem::swap(&mut self.vel, &mut self.tmp4);
        permute(sorted, &self.id, &mut self.tmp_u32);
        std::mem::swap(&mut self.id, &mut self.tmp_u32);
    }

    /// ρ_i = Σ_j m W_ij + Σ_b ψ_b W_ib (seed eq. 5 corrected; Akinci eq. 6), the equation of
    /// state, and the neighbour count, for the explicit solvers (DFSPH:
    /// [`Self::dfsph_density_pass`]).
    fn density_pass(&mut self) {
        let c = Ctx {
            kc: self.kc,
            m: self.mass,
            pos: &self.pos,
            grid: &self.grid,
            b: &self.boundary,
        };
        let p = &self.params;
        let solver = p.solver;
        let rho0 = p.rest_density;
        // Tait (Becker & Teschner 2007 eq. 7): B = ρ0 c0²/γ.
        let gamma = p.tait_gamma;
        let tait_b = rho0 * self.sound_speed * self.sound_speed / gamma;
        let k = p.stiffness;
        let clamp_neg = p.clamp_negative_pressure;
        self.density
            .par_iter_mut()
            .zip(self.pressure.par_iter_mut())
            .zip(self.p_rho2.par_iter_mut())
            .zip(self.neighbours.par_iter_mut())
            .enumerate()
            .for_each(|(i, (((rho, pr), prr), nb))| {
                let xi = c.pos[i].truncate();
                let mut d = 0.0;
                let mut count = 0u32;
                c.fluid(xi, |_, _, r| {
                    d += c.m * c.w(solver, r);
                    count += 1;
                });
                c.boundary(xi, |b, _, r| {
                    d += c.b.psi[b] * c.w(solver, r);
                    count += 1;
                });
                *rho = d;
                *nb = count;
                match solver {
                    SolverKind::Mueller2003 => {
                        // docs/sph.md eq. (6): p = k(ρ − ρ0). Unclamped, negative values are the
                        // paper's cohesion (see `SphParams::clamp_negative_pressure`); walls
                        // always see only p⁺ (they push, never pull).
                        *pr = k * (d - rho0);
                        if clamp_neg {
                            *pr = pr.max(0.0);
                        }
                        *prr = pr.max(0.0) / (d * d);
                    }
                    SolverKind::Wcsph => {
                        // Tait, clamped at 0: at the free surface the neighbourhood is
                        // incomplete, ρ < ρ0 and a negative pressure would pull particles
                        // together (tensile instability / clumping), so only compression pushes.
                        *pr = (tait_b * ((d / rho0).powf(gamma) - 1.0)).max(0.0);
                        *prr = *pr / (d * d);
                    }
                    // Their densities come from the neighbour lists.
                    SolverKind::Dfsph | SolverKind::Pbf => {}
                }
            });
    }

    /// The density pass of DFSPH over the substep's neighbour lists (just built, in the grid
    /// walk's order): ρ_i as [`Self::density_pass`], the factor α_i and the neighbour count.
    fn dfsph_density_pass(&mut self) {
        let (kc, m) = (self.kc, self.mass);
        // Below this, α_i = 0: a particle with no neighbours cannot be corrected.
        let alpha_eps = 1e-6 * (m * kc.cubic_l * kc.inv_h).powi(2);
        let (b, lists) = (&self.boundary, &self.lists);
        self.density
            .par_iter_mut()
            .zip(self.alpha.par_iter_mut())
            .zip(self.neighbours.par_iter_mut())
            .enumerate()
            .for_each(|(i, ((rho, alpha), nb))| {
                let (mut d, mut g_sum, mut g2) = (0.0, Vec3::ZERO, 0.0);
                let (js, gs) = lists.fluid.row(i);
                for g in gs {
                    d += m * g.w;
                    let g = g.truncate() * m;
                    g_sum += g;
                    g2 += g.length_squared();
                }
                let (bs, gs) = lists.boundary.row(i);
                for (&k, g) in bs.iter().zip(gs) {
                    let k = k as usize;
                    d += b.psi[k] * g.w;
                    g_sum += g.truncate() * b.psi[k];
                }
                *rho = d;
                *nb = (js.len() + bs.len()) as u32;
                let denom = g_sum.length_squared() + g2;
                *alpha = if denom > alpha_eps { 1.0 / denom } else { 0.0 };
            });
    }

    /// One substep: the pass sequence in the module docs.
    fn substep(&mut self, dt: f32) -> SubstepStats {
        if self.is_empty() || !(dt > 0.0) {
            return SubstepStats::default();
        }
        // Rigid bodies (props) where their motions put them at this substep's start.
        self.boundary.place_bodies();
        let st = if self.params.solver == SolverKind::Pbf {
            self.pbf_substep(dt)
        } else {
            self.sph_substep(dt)
        };
        if self.params.compute_boundary_forces || self.boundary.is_dynamic() {
            self.boundary_forces();
        }
        self.boundary.accumulate_impulses(dt);
        self.boundary.advance_clocks(dt);
        self.time += dt as f64;
        st
    }

    /// The substep of the SPH solvers (mueller2003, wcsph, dfsph) up to the boundary forces.
    fn sph_substep(&mut self, dt: f32) -> SubstepStats {
        self.sort_and_density();
        let mut st = SubstepStats {
            density_error: self.mean_compression(),
            ..Default::default()
        };
        match self.params.solver {
            SolverKind::Mueller2003 | SolverKind::Wcsph => {
                self.explicit_forces();
                self.integrate_velocity(dt);
            }
            SolverKind::Pbf => unreachable!("pbf has its own substep"),
            SolverKind::Dfsph => {
                self.kappa_sum.fill(0.0);
                let (div_it, _) = self.dfsph_solve(dt, true);
                self.nonpressure_accel();
                self.integrate_velocity(dt);
                let (dens_it, err) = self.dfsph_solve(dt, false);
                st.iterations = div_it + dens_it;
                st.density_iterations = dens_it;
                st.density_error = err;
                // Equivalent pressure for output and boundary forces: κ ≡ p/ρ².
                let ks = &self.kappa_sum;
                self.pressure
                    .par_iter_mut()
                    .zip(self.p_rho2.par_iter_mut())
                    .zip(self.density.par_iter())
                    .enumerate()
                    .for_each(|(i, ((p, prr), rho))| {
                        *prr = ks[i];
                        *p = ks[i] * rho * rho;
                    });
            }
        }
        st.clamped = self.advect(dt);
        st
    }

    /// ⟨max(ρ − ρ0, 0)⟩/ρ0 over the particles.
    fn mean_compression(&self) -> f32 {
        let rho0 = self.params.rest_density;
        let s: f64 = self
            .density
            .par_iter()
            .map(|&r| ((r - rho0).max(0.0) / rho0) as f64)
            .sum();
        (s / self.len().max(1) as f64) as f32
    }

    /// Pass "forces" of mueller2003 and wcsph: a_i from pressure, viscosity, walls and gravity.
    fn explicit_forces(&mut self) {
        let c = Ctx {
            kc: self.kc,
            m: self.mass,
            pos: &self.pos,
            grid: &self.grid,
            b: &self.boundary,
        };
        let p = &self.params;
        let (solver, g, nu, nu_b, rho0) = (
            p.solver,
            p.gravity,
            p.kinematic_viscosity,
            p.boundary_viscosity,
            p.rest_density,
        );
        let mu = rho0 * nu;
        let (vel, rho, pr, prr) = (&self.vel, &self.density, &self.pressure, &self.p_rho2);
        self.a_max = self
            .accel
            .par_iter_mut()
            .enumerate()
            .map(|(i, out)| {
                let xi = c.pos[i].truncate();
                let vi = vel[i].truncate();
                let (rho_i, p_i, prr_i) = (rho[i], pr[i], prr[i]);
                let mut a = Vec3::ZERO;
                match solver {
                    SolverKind::Mueller2003 => {
                        // Seed eqs. (7), (8) corrected (docs/sph.md), then divided by ρ_i (eq. 12).
                        let mut f = Vec3::ZERO;
                        c.fluid(xi, |j, x, r| {
                            let mj = c.m / rho[j];
                            f -= c.kc.spiky_grad(x, r) * (mj * (p_i + pr[j]) * 0.5);
                            f += (vel[j].truncate() - vi) * (mu * mj * c.kc.visc_laplacian(r));
                        });
                        a += f / rho_i;
                    }
                    _ => {
                        // Symmetric pressure acceleration (Monaghan 1992; Becker & Teschner
                        // 2007 eq. 6) and the Monaghan 2005 viscosity.
                        c.fluid(xi, |j, x, r| {
                            let grad = c.kc.cubic_grad(x, r);
                            a -= grad * (c.m * (prr_i + prr[j]));
                            let vij = vi - vel[j].truncate();
                            a += visc_monaghan(nu, c.m / rho[j], vij, x, r, c.kc.h2, grad);
                        });
                    }
                }
                c.boundary(xi, |b, x, r| {
                    let vib = vi - c.b.velocities[b].truncate();
                    a += boundary_accel(
                        &c.kc, solver, nu_b, rho0, x, r, c.b.psi[b], vib, rho_i, prr_i,
                    );
                });
                a += g;
                *out = a.extend(0.0);
                a.length()
            })
            .reduce(|| 0.0, f32::max);
    }

    /// DFSPH pass "non-pressure accel": gravity and viscosity (Monaghan 2005 form), over the
    /// substep's neighbour lists.
    fn nonpressure_accel(&mut self) {
        let c = Ctx {
            kc: self.kc,
            m: self.mass,
            pos: &self.pos,
            grid: &self.grid,
            b: &self.boundary,
        };
        let p = &self.params;
        let (solver, g, nu, nu_b, rho0) = (
            p.solver,
            p.gravity,
            p.kinematic_viscosity,
            p.boundary_viscosity,
            p.rest_density,
        );
        let (vel, rho, lists) = (&self.vel, &self.density, &self.lists);
        self.a_max = self
            .accel
            .par_iter_mut()
            .enumerate()
            .map(|(i, out)| {
                let xi = c.pos[i].truncate();
                let vi = vel[i].truncate();
                let mut a = g;
                // The substep's neighbour lists (built before the divergence solve; the
                // positions have not moved since), in the grid walk's order.
                if nu > 0.0 {
                    let (js, gs) = lists.fluid.row(i);
                    for (&j, grad) in js.iter().zip(gs) {
                        let j = j as usize;
                        let x = xi - c.pos[j].truncate();
                        a += visc_monaghan(
                            nu,
                            c.m / rho[j],
                            vi - vel[j].truncate(),
                            x,
                            x.length(),
                            c.kc.h2,
                            grad.truncate(),
                        );
                    }
                }
                if nu_b > 0.0 {
                    let (bs, _) = lists.boundary.row(i);
                    for &b in bs {
                        let b = b as usize;
                        let x = xi - c.b.positions()[b].truncate();
                        let vib = vi - c.b.velocities[b].truncate();
                        a += boundary_accel(
                            &c.kc,
                            solver,
                            nu_b,
                            rho0,
                            x,
                            x.length(),
                            c.b.psi[b],
                            vib,
                            rho[i],
                            0.0,
                        );
                    }
                }
                *out = a.extend(0.0);
                a.length()
            })
            .reduce(|| 0.0, f32::max);
    }

    /// Pass "integrate"/"predict": v += dt a, then the velocity inputs.
    fn integrate_velocity(&mut self, dt: f32) {
        let (acc, pos, inputs) = (&self.accel, &self.pos, &self.inputs);
        self.vel.par_iter_mut().enumerate().for_each(|(i, v)| {
            let mut vi = v.truncate() + acc[i].truncate() * dt;
            let xi = pos[i].truncate();
            for inp in inputs {
                if (xi - inp.center).length_squared() < inp.radius * inp.radius {
                    vi += (inp.velocity - vi) * inp.blend(dt);
                }
            }
            *v = vi.extend(0.0);
        });
    }

    /// Pass "advect": x += dt v (seed eq. 13, symplectic Euler), then the safety net: clamp into
    /// the tank (a tiny margin inside) and drop the outward normal velocity. Returns how many
    /// particles were clamped; updates v_max.
    fn advect(&mut self, dt: f32) -> u32 {
        let (lo, hi) = self.tank_interior();
        let (clamped, vmax) = self
            .pos
            .par_iter_mut()
            .zip(self.vel.par_iter_mut())
            .map(|(x, v)| {
                let mut vi = v.truncate();
                let to = x.truncate() + vi * dt;
                let hit = clamp_into(lo, hi, x, &mut vi, to);
                if hit {
                    *v = vi.extend(0.0);
                }
                (hit as u32, vi.length())
            })
            .reduce(|| (0, 0.0), |a, b| (a.0 + b.0, a.1.max(b.1)));
        self.v_max = vmax;
        clamped
    }

    /// The box particles are clamped into: the tank, a tiny margin inside.
    fn tank_interior(&self) -> (Vec3, Vec3) {
        let margin = 1e-3 * self.params.spacing;
        (
            self.tank.min + Vec3::splat(margin),
            self.tank.max - Vec3::splat(margin),
        )
    }

    /// DFSPH divergence (`divergence = true`) or constant-density solve (Bender & Koschier
    /// 2017, Alg. 2 and 3), Jacobi-style with the κ of one iteration in `p_rho2`.
    ///
    /// With [`SphParams::warm_start`], the solve first applies, to each particle whose
    /// predicted error is positive, half the κ sum of its previous solve of the same kind
    /// (Bender & Koschier 2017 §4.4; the factor ½ and the "only where compressed" rule are
    /// SPlisHSPlasH's `warmstartDivergenceSolve`/`warmstartPressureSolve`). The sums are kept
    /// by particle id as κ·dt (divergence) and κ·dt² (density), which do not depend on dt.
    /// The warm start is one (a)+(b) pass and is not counted as an iteration.
    ///
    /// Returns (iterations, final mean relative density error per step).
    fn dfsph_solve(&mut self, dt: f32, divergence: bool) -> (u32, f32) {
        let rho0 = self.params.rest_density;
        let tol = self.params.density_tolerance;
        let (min_it, max_it) = if divergence {
            (0, self.params.max_iterations)
        } else {
            (self.params.min_iterations, self.params.max_iterations)
        };
        // κ·dt^p does not depend on dt: p = 1 for the divergence solve, 2 for the density.
        let dt_p = if divergence { dt } else { dt * dt };
        let n = self.len().max(1) as f64;
        let mut warm = self.params.warm_start;
        let mut it = 0;
        let result = loop {
            // (a) density change predicted from the current velocities → κ_i and the error
            // (on the warm start: κ_i from the last solve where the error is positive).
            let err = {
                let c = Ctx {
                    kc: self.kc,
                    m: self.mass,
                    pos: &self.pos,
                    grid: &self.grid,
                    b: &self.boundary,
                };
                let (vel, rho, alpha, nb, ids) = (
                    &self.vel,
                    &self.density,
                    &self.alpha,
                    &self.neighbours,
                    &self.id,
                );
                let stored = if divergence {
                    &self.warm_divergence
                } else {
                    &self.warm_density
                };
                let lists = &self.lists;
                let sum: f64 = self
                    .p_rho2
                    .par_iter_mut()
                    .enumerate()
                    .map(|(i, k)| {
                        let vi = vel[i].truncate();
                        let mut drho = 0.0;
                        let (js, gs) = lists.fluid.row(i);
                        for (&j, g) in js.iter().zip(gs) {
                            drho += c.m * (vi - vel[j as usize].truncate()).dot(g.truncate());
                        }
                        let (bs, gs) = lists.boundary.row(i);
                        for (&b, g) in bs.iter().zip(gs) {
                            let b = b as usize;
                            let vib = vi - c.b.velocities[b].truncate();
                            drho += c.b.psi[b] * vib.dot(g.truncate());
                        }
                        let e = if divergence {
                            // Only compression is corrected, and not at a sparse free surface
                            // (SPlisHSPlasH: fewer than 20 neighbours in 3D).
                            let d = if nb[i] < 20 { 0.0 } else { drho.max(0.0) };
                            *k = d / dt * alpha[i];
                            d * dt
                        } else {
                            let e = (rho[i] + dt * drho - rho0).max(0.0);
                            *k = e / (dt * dt) * alpha[i];
                            e
                        };
                        if warm {
                            *k = if e > 0.0 {
                                0.5 * stored[ids[i] as usize] / dt_p
                            } else {
                                0.0
                            };
                        }
                        (e / rho0) as f64
                    })
                    .sum();
                (sum / n) as f32
            };
            if !warm && ((it >= min_it && err <= tol) || it >= max_it) {
                break (it, err);
            }
            // (b) velocity update from the κ of all neighbours.
            {
                let c = Ctx {
                    kc: self.kc,
                    m: self.mass,
                    pos: &self.pos,
                    grid: &self.grid,
                    b: &self.boundary,
                };
                let kap = &self.p_rho2;
                let lists = &self.lists;
                let mir = mirror(SolverKind::Dfsph);
                self.vel
                    .par_iter_mut()
                    .zip(self.kappa_sum.par_iter_mut())
                    .enumerate()
                    .for_each(|(i, (v, ks))| {
                        let ki = kap[i];
                        let mut dv = Vec3::ZERO;
                        let (js, gs) = lists.fluid.row(i);
                        for (&j, g) in js.iter().zip(gs) {
                            dv += g.truncate() * (c.m * (ki + kap[j as usize]));
                        }
                        if ki != 0.0 {
                            let (bs, gs) = lists.boundary.row(i);
                            for (&b, g) in bs.iter().zip(gs) {
                                dv += g.truncate() * (c.b.psi[b as usize] * mir * ki);
                            }
                        }
                        *v -= (dv * dt).extend(0.0);
                        *ks += ki;
                    });
            }
            if warm {
                warm = false;
            } else {
                it += 1;
            }
        };
        // This solve's κ sum for the next warm start. `kappa_sum` restarts at each substep and
        // the divergence solve runs first, so the density solve's own sum is the total less
        // the divergence solve's (as the GPU's `dfsph_store_density`).
        if !self.params.warm_start {
            return result;
        }
        for (i, &pid) in self.id.iter().enumerate() {
            let pid = pid as usize;
            let ks = self.kappa_sum[i];
            if divergence {
                self.warm_divergence[pid] = ks * dt_p;
            } else {
                self.warm_density[pid] = (ks - self.warm_divergence[pid] / dt) * dt_p;
            }
        }
        result
    }

    /// Pass over boundary particles: F_b = −Σ_i m a_{i←b} (Akinci eq. 11), gathering from the
    /// fluid neighbours the same pair term the fluid pass used. The tank's walls only when
    /// `compute_boundary_forces` asks for them: the bodies' impulses read only the bodies'
    /// particles. In `scenes/props.toml` the walls are 10,700 of the 11,400, and their
    /// forces were 14 % of the water's instructions (PBF).
    fn boundary_forces(&mut self) {
        let solver = self.params.solver;
        // PBF has no wall viscosity.
        let nu_b = if solver == SolverKind::Pbf {
            0.0
        } else {
            self.params.boundary_viscosity
        };
        let rho0 = self.params.rest_density;
        // Gather only needs the fluid grid and fluid arrays; the boundary set is split so its
        // forces can be written while its positions are read.
        let walls_too = self.params.compute_boundary_forces;
        let (forces, positions, psi, velocities, bodies) = self.boundary.forces_mut();
        let (fpos, grid, vel, rho, prr) = (
            &self.pos,
            &self.grid,
            &self.vel,
            &self.density,
            &self.p_rho2,
        );
        let kc = self.kc;
        let m = self.mass;
        forces
            .par_iter_mut()
            .zip(positions.par_iter())
            .zip(psi.par_iter().zip(velocities.par_iter()))
            .enumerate()
            .for_each(|(slot, ((f, xb), (&psi_b, vb)))| {
                if !walls_too && !bodies.moves(slot) {
                    *f = Vec4::ZERO;
                    return;
                }
                let xb = xb.truncate();
                let vb = vb.truncate();
                let mut sum = Vec3::ZERO;
                grid.for_each_neighbor(xb, fpos, kc.h, |i, x, r| {
                    // x = x_b − x_i; the pair term takes x_i − x_b.
                    let vib = vel[i].truncate() - vb;
                    sum -=
                        boundary_accel(&kc, solver, nu_b, rho0, -x, r, psi_b, vib, rho[i], prr[i])
                            * m;
                });
                *f = sum.extend(0.0);
            });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::timestep::viscous_dt_coefficient;

    #[test]
    fn work_handed_to_the_pool_runs_on_one_of_its_workers() {
        // The test's own thread is none of the pool's.
        assert_eq!(rayon::current_thread_index(), None);
        assert!(on_pool(rayon::current_thread_index).is_some());
        // On a worker already, in place: the same worker.
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(2)
            .build()
            .unwrap();
        let (outer, inner) = pool.install(|| {
            let outer = rayon::current_thread_index();
            (outer, on_pool(rayon::current_thread_index))
        });
        assert!(outer.is_some());
        assert_eq!(outer, inner);
    }

    /// The viscous condition keeps forward Euler on Monaghan's viscosity stable: on the rest
    /// lattice (spacing h/2, V_j = spacing³) the velocity mode that alternates from one
    /// lattice plane to the next, v_j = (−1)^{j_x} v, is the one that decays fastest; one
    /// step of the default condition's dt must shrink it (|1 − dt ν λ| < 1), and the rule
    /// applied to the support radius (0.125 h²/ν at the factor ½) must not.
    #[test]
    fn the_monaghan_viscosity_is_stable_at_its_step() {
        let (s, nu) = (0.01f32, 0.01f32);
        let kc = KernelConstants::new(2.0 * s);
        let (h, vol) = (kc.h, s * s * s);
        let mut a = Vec3::ZERO;
        for i in -2i32..=2 {
            for j in -2i32..=2 {
                for k in -2i32..=2 {
                    let x = Vec3::new(i as f32, j as f32, k as f32) * s;
                    let r = x.length();
                    if r == 0.0 || r >= h {
                        continue;
                    }
                    // x_ij = x_i − x_j with i at the origin; v_i = X, v_j = ±X.
                    let vij = Vec3::X * (1.0 - if i % 2 == 0 { 1.0 } else { -1.0 });
                    a += visc_monaghan(nu, vol, vij, -x, r, kc.h2, kc.cubic_grad(-x, r));
                }
            }
        }
        // a = −ν λ v_i along x.
        let lambda = -a.x / nu;
        assert!(lambda > 0.0 && a.y.abs() < 1e-3 * a.x.abs(), "{a:?}");
        assert!(
            (lambda * h * h - 57.0).abs() < 0.5,
            "λ h² = {}",
            lambda * h * h
        );
        let p = SphParams::default();
        let dt = p.viscous_dt_factor * viscous_dt_coefficient(SolverKind::Dfsph) * h * h / nu;
        assert!(
            (1.0 - dt * nu * lambda).abs() < 1.0,
            "dt {dt} grows the mode"
        );
        let old = p.viscous_dt_factor * 0.125 * h * h / nu;
        assert!((1.0 - old * nu * lambda).abs() > 1.0);
    }
}
