// Frame and substep plan (gpu/plan.rs): the step bookkeeping and each substep's dt.
// Only the shared group (0).

@compute @workgroup_size(1)
fn begin_frame() {
    // Carry: the last frame's last substep may have ended past it (remaining < 0).
    step.lead = max(-step.remaining, 0.0);
    step.remaining += step.frame_dt;
    step.simulated = 0.0;
    step.substeps = 0u;
    step.iterations = 0u;
    step.max_it_substep = 0u;
    step.dt_min = 3.4e38;
    step.dt_max = 0.0;
    step.max_density_error = 0.0;
    atomicStore(&step.clamped, 0u);
    atomicStore(&step.grid_clamped, 0u);
    step.flow_valid = 0u;
}

// timestep.rs LIMIT_SLACK: how far a substep may exceed its limit rather than add one (set
// from Rust by gpu/plan.rs).
override LIMIT_SLACK: f32 = 0.0;

// timestep.rs adaptive_dt, then substeps_for_frame (Even) or carried_substep (Carry), one
// substep at a time.
@compute @workgroup_size(1)
fn plan() {
    let v_max = bitcast<f32>(atomicLoad(&step.v_max_bits));
    let a_max = bitcast<f32>(atomicLoad(&step.a_max_bits));
    let v_approach = bitcast<f32>(atomicLoad(&step.v_approach_bits));
    let rho_max = bitcast<f32>(atomicLoad(&step.rho_max_bits));
    step.v_max_prev = v_max;
    step.a_max_prev = a_max;
    step.it = 0u;
    step.converged = 0u;
    let eps = params.dt_conditions.time_epsilon;
    let max_substeps = params.dt_conditions.max_substeps;
    let left = max_substeps - min(step.substeps, max_substeps);
    if step.fixed_dt > 0.0 {
        // CpuSolver::step: one substep of exactly this dt, whatever the frames owe.
        if step.substeps == 0u && left > 0u { commit_dt(step.fixed_dt); } else { step.dt = 0.0; }
        return;
    }
    if step.remaining <= eps || left == 0u {
        step.dt = 0.0;
        return;
    }
    let h = params.kernel.h;
    let cond = params.dt_conditions;
    var dt = cond.dt_max;
    // Tait: the local sound speed grows with compression, c = c0 (ρ/ρ0)^((γ−1)/2); use the
    // most compressed particle (cpu.rs dt_limit).
    var c = cond.sound_speed;
    if SOLVER == WCSPH {
        let x = max(rho_max / params.fluid.rest_density, 1.0);
        if params.fluid.tait_gamma == 7.0 {
            c *= x * x * x;
        } else {
            c *= pow(x, 0.5 * (params.fluid.tait_gamma - 1.0));
        }
    }
    let speed = c + v_max;
    if speed > 0.0 { let c = cond.cfl * h / speed; if c > 0.0 && c < dt { dt = c; } }
    let nu = max(params.viscosity.kinematic, params.viscosity.boundary);
    if nu > 0.0 { let c = cond.viscous * h * h / nu; if c > 0.0 && c < dt { dt = c; } }
    if a_max > 0.0 { let c = cond.force * sqrt(h / a_max); if c > 0.0 && c < dt { dt = c; } }
    if v_approach > 0.0 { let c = cond.approach / v_approach; if c > 0.0 && c < dt { dt = c; } }
    if cond.carry != 0u {
        // timestep.rs carried_substep: the whole limit, or the frame's end within the slack.
        if abs(step.remaining - dt) <= LIMIT_SLACK * dt { dt = step.remaining; }
    } else {
        let n = max(ceil(step.remaining / dt * (1.0 - LIMIT_SLACK)), 1.0);
        if n <= f32(left) {
            dt = step.remaining / n;
        }
    }
    commit_dt(dt);
}

fn commit_dt(dt: f32) {
    let eps = params.dt_conditions.time_epsilon;
    step.dt = dt;
    step.remaining -= dt;
    // Even: a residue below eps is none. Carry keeps what the substep ran past the frame.
    if abs(step.remaining) < eps || (step.remaining < eps && params.dt_conditions.carry == 0u) {
        step.remaining = 0.0;
    }
    step.simulated += dt;
    step.substeps += 1u;
    step.dt_min = min(step.dt_min, dt);
    step.dt_max = max(step.dt_max, dt);
    atomicStore(&step.v_max_bits, 0u);
    atomicStore(&step.a_max_bits, 0u);
    atomicStore(&step.rho_max_bits, 0u);
    atomicStore(&step.v_approach_bits, 0u);
}
