//! Frame and substep plan (`shaders/sph/plan.wgsl`): `begin_frame` starts the frame's
//! bookkeeping, `plan` chooses each substep's dt on the GPU from the previous substep's
//! maximum speed and acceleration (timestep.rs conditions). The CPU's side: the first dt,
//! and how many substeps and DFSPH iterations to record, from the reports that came back.

use super::pass::PassSetup;
use super::shader;
use super::uniforms::StepState;
use crate::cpu::StepReport;
use crate::params::{SolverKind, SphParams};
use noctiluca_engine::wgpu;

const SOURCE: &str = include_str!("../../../../shaders/sph/plan.wgsl");

pub fn source() -> String {
    shader::compose(&[SOURCE])
}

/// `begin_frame` and `plan`: only the shared group.
pub struct PlanPass {
    pub begin_frame: wgpu::ComputePipeline,
    pub plan: wgpu::ComputePipeline,
}

impl PlanPass {
    pub fn new(device: &wgpu::Device, shared: &wgpu::BindGroupLayout, solver: f64) -> Self {
        let setup = PassSetup::new(device, shared, "sph plan", "sph/plan.wgsl", &source(), &[]);
        PlanPass {
            begin_frame: setup.pipeline("begin_frame"),
            plan: setup.pipeline_with(
                "plan",
                &[
                    ("SOLVER", solver),
                    ("LIMIT_SLACK", crate::timestep::LIMIT_SLACK as f64),
                ],
            ),
        }
    }
}

/// The step state before the first frame, and the first substep's dt.
pub fn initial_state(cpu: &crate::CpuSolver) -> (StepState, f32) {
    let params = cpu.params();
    let h = params.support_radius();
    let v_max = cpu
        .velocities()
        .iter()
        .map(|v| v.truncate().length())
        .fold(0.0f32, f32::max);
    // The first substep's dt as the CPU's (`CpuSolver::dt_limit` after `new`): its force
    // condition uses the initial accelerations (huge for overlapping starts), its Tait sound
    // speed the initial ρ_max. The CPU's a_max is private; the acceleration for which the
    // force condition equals the CPU's limit gives `plan` the same first dt (every other
    // condition is at least that limit).
    let dt0 = cpu.dt_limit();
    let a0 = h * (params.force_dt_factor / dt0).powi(2);
    let a0 = if a0.is_finite() && a0 > 0.0 {
        a0
    } else {
        params.gravity.length()
    };
    let rho_max0 = cpu.densities().iter().copied().fold(0.0f32, f32::max);
    let initial = StepState {
        v_max_bits: v_max.to_bits(),
        a_max_bits: a0.to_bits(),
        rho_max_bits: rho_max0.to_bits(),
        ..Default::default()
    };
    (initial, dt0)
}

/// Substeps to record for a frame that owes `owed` seconds: K comes from the last report's
/// smallest dt, with a margin (substeps planned after the frame's time is covered do nothing).
pub fn substeps_for(owed: f32, dt_estimate: f32, params: &SphParams) -> u32 {
    let k = ((owed / dt_estimate.max(1e-7)) * 1.1).ceil() as u32 + 1;
    k.clamp(1, params.max_substeps_per_frame.max(1))
}

/// DFSPH iterations to dispatch per solve before the first report.
pub fn initial_iterations(params: &SphParams) -> u32 {
    params
        .max_iterations
        .min(10)
        .max(params.min_iterations + 1)
        .min(params.max_iterations)
}

/// The iterations a DFSPH solve records by default: twice the estimate.
pub const ITERATION_RESERVE: u32 = 2;

/// DFSPH iterations to record per solve: `reserve` times the estimate (twice by default),
/// for a frame harder than the ones whose reports set it (a hand or a prop driven into the
/// water), as far as a solve may go (it stops at `max_iterations`, tested after the last
/// one), and at least one more than the estimate. The iterations a converged solve leaves
/// over launch no workgroups (density_error.rs), but each still costs its dispatches' fixed
/// overhead: on lavapipe twice the estimate was within the runs' spread of the estimate
/// alone, and all 100 iterations cost about 60 % more (README, notes).
pub fn iterations_to_record(estimate: u32, reserve: u32, params: &SphParams) -> u32 {
    estimate
        .saturating_mul(reserve)
        .min(params.max_iterations.saturating_add(1))
        .max(estimate.saturating_add(1))
}

/// The estimates after a report: the smallest dt, and for DFSPH a little more than the
/// hardest solve needed (double when it needed the whole estimate: it went into the
/// reserve, or ran out).
pub fn update_estimates(
    rep: &StepReport,
    params: &SphParams,
    dt_estimate: &mut f32,
    iterations_estimate: &mut u32,
) {
    if rep.substeps > 0 {
        *dt_estimate = rep.dt_min;
    }
    if params.solver == SolverKind::Dfsph {
        // A little more than the hardest solve needed; double when it needed all of it.
        let want = if rep.max_iterations_in_substep + 1 >= *iterations_estimate {
            *iterations_estimate * 2
        } else {
            rep.max_iterations_in_substep + 2
        };
        // (min_iterations may equal max_iterations: the lower bound never passes the upper.)
        let lo = (params.min_iterations + 1).min(params.max_iterations);
        *iterations_estimate = want.clamp(lo, params.max_iterations);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A scene may ask for exactly as many DFSPH iterations as it allows (the scene reader
    /// accepts min_iterations = max_iterations); the estimate then stays at that count.
    #[test]
    fn the_iteration_estimate_holds_when_min_equals_max_iterations() {
        let params = SphParams {
            solver: SolverKind::Dfsph,
            min_iterations: 2,
            max_iterations: 2,
            ..Default::default()
        };
        let mut it = initial_iterations(&params);
        assert_eq!(it, 2);
        // Both solves may run to max_iterations (tested after the third), no further.
        assert_eq!(iterations_to_record(it, ITERATION_RESERVE, &params), 3);
        let mut dt = 1e-3;
        for hardest in [0, 2, 5] {
            let rep = StepReport {
                substeps: 1,
                dt_min: 1e-3,
                max_iterations_in_substep: hardest,
                ..Default::default()
            };
            update_estimates(&rep, &params, &mut dt, &mut it);
            assert_eq!(it, 2, "after a solve of {hardest} iterations");
        }
    }

    /// Each solve records twice the iterations the last frames' hardest needed (with the
    /// estimate's margin), or the given multiple, at least one more than the estimate, and
    /// never more than a solve can use.
    #[test]
    fn each_solve_records_a_reserve_of_iterations_up_to_the_most_a_solve_may_use() {
        let params = SphParams {
            solver: SolverKind::Dfsph,
            max_iterations: 40,
            ..Default::default()
        };
        let twice = |e| iterations_to_record(e, ITERATION_RESERVE, &params);
        assert_eq!(twice(8), 16);
        assert_eq!(twice(1), 2);
        assert_eq!(twice(0), 1);
        assert_eq!(twice(30), 41);
        assert_eq!(twice(40), 41);
        // No reserve: the estimate and the test after it; any multiple stops at the most.
        assert_eq!(iterations_to_record(8, 1, &params), 9);
        assert_eq!(iterations_to_record(8, 3, &params), 24);
        assert_eq!(iterations_to_record(8, u32::MAX, &params), 41);
    }
}
