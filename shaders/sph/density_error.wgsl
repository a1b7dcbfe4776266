// The mean density error (gpu/density_error.rs): the reduction of the per-particle error,
// the DFSPH convergence test, the report's maximum, and the solve-mode bookkeeping.
// mode_report uses only the shared group (0).

// x neighbour count, y per-particle error, z speed, w shear rate
@group(1) @binding(0) var<storage, read> aux: array<vec4<f32>>;
@group(1) @binding(1) var<storage, read_write> partials: array<f32>;
// The indirect arguments of a DFSPH iteration's dispatches (buffers.rs SolveArgs): 0–2 its
// per-particle passes (WG), 3–5 its partial sums (SCAN_WG). Bound only by finish_error and
// reset_solve, which are dispatched directly: a dispatch may not read as its arguments a
// buffer it binds for writing.
@group(1) @binding(2) var<storage, read_write> solve_args: array<u32, 6>;

// The rest of the solve's iterations launch nothing.
fn disarm_solve() {
    solve_args[0] = 0u;
    solve_args[3] = 0u;
}

// The next solve's iterations cover the fluid.
fn arm_solve() {
    let n = params.counts.fluid;
    solve_args[0] = max((n + WG - 1u) / WG, 1u);
    solve_args[3] = max((n + SCAN_WG - 1u) / SCAN_WG, 1u);
}

// PBF's guard (cpu/pbf.rs step 7), after a substep's density error `err`: the doubled
// iterations it ran (armed by the substep before, dispatched from solve_args) counted for
// the report, and those of the next substep armed where the water is more compressed than
// the guard allows, or, after a doubled substep, more than half of it.
fn pbf_guard(err: f32) {
    let doubled = solve_args[0] != 0u;
    if doubled {
        step.iterations += params.pbf.iterations;
        step.max_it_substep = max(step.max_it_substep, 2u * params.pbf.iterations);
    }
    let limit = select(params.pbf.guard, 0.5 * params.pbf.guard, doubled);
    if err > limit { arm_solve(); } else { disarm_solve(); }
}

var<workgroup> red_tmp: array<f32, SCAN_WG>;

// Per-workgroup sums of aux.y (the per-particle error) into partials.
@compute @workgroup_size(SCAN_WG)
fn partial_sums(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>,
                @builtin(global_invocation_id) gid: vec3<u32>) {
    var x = 0.0;
    if gid.x < params.counts.fluid { x = aux[gid.x].y; }
    red_tmp[lid.x] = x;
    workgroupBarrier();
    for (var off = SCAN_WG / 2u; off > 0u; off >>= 1u) {
        if lid.x < off { red_tmp[lid.x] += red_tmp[lid.x + off]; }
        workgroupBarrier();
    }
    if lid.x == 0u { partials[wid.x] = red_tmp[0]; }
}

// Mean error from the partials; the dfsph convergence test; the report's maximum.
@compute @workgroup_size(SCAN_WG)
fn finish_error(@builtin(local_invocation_id) lid: vec3<u32>) {
    let groups = (params.counts.fluid + SCAN_WG - 1u) / SCAN_WG;
    var x = 0.0;
    for (var g = lid.x; g < groups; g += SCAN_WG) { x += partials[g]; }
    red_tmp[lid.x] = x;
    workgroupBarrier();
    for (var off = SCAN_WG / 2u; off > 0u; off >>= 1u) {
        if lid.x < off { red_tmp[lid.x] += red_tmp[lid.x + off]; }
        workgroupBarrier();
    }
    if lid.x != 0u { return; }
    let mode = step.solve_mode;
    if step.dt <= 0.0 {
        // A substep planned after the frame's time was covered: nothing to solve.
        if mode != 0u { disarm_solve(); }
        return;
    }
    let err = red_tmp[0] / f32(max(params.counts.fluid, 1u));
    if mode == 0u {
        step.max_density_error = max(step.max_density_error, err);
        // A guard off (the frame budget gave it up) leaves none armed for when it is back.
        if SOLVER == PBF {
            if params.pbf.guard > 0.0 { pbf_guard(err); } else { disarm_solve(); }
        }
        return;
    }
    if step.converged != 0u { return; }
    let min_it = select(params.solve.min_iterations, 0u, mode == 1u);
    step.last_error = err;
    if (step.it >= min_it && err <= params.solve.density_tolerance) || step.it >= params.solve.max_iterations {
        step.converged = 1u;
        disarm_solve();
        step.iterations += step.it;
        if mode == 2u {
            step.max_it_substep = max(step.max_it_substep, step.it);
            step.max_density_error = max(step.max_density_error, err);
        }
    } else {
        step.it += 1u;
    }
}

// After each solve: a fresh convergence flag, and the next solve's dispatches armed.
@compute @workgroup_size(1)
fn reset_solve() {
    arm_solve();
    if step.converged == 0u && step.dt > 0.0 {
        // The dispatched iterations ran out before convergence: count them anyway.
        step.iterations += step.it;
        if step.solve_mode == 2u {
            step.max_it_substep = max(step.max_it_substep, step.it);
            step.max_density_error = max(step.max_density_error, step.last_error);
        }
    }
    step.converged = 0u;
    step.it = 0u;
    step.solve_mode = 0u;
}

// The report's density error for the explicit solvers.
@compute @workgroup_size(1)
fn mode_report() {
    step.solve_mode = 0u;
}
