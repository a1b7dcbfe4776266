// DFSPH (Bender & Koschier 2015/2017): the divergence and density solves (gpu/dfsph.rs;
// cpu.rs dfsph_solve). Composed after common.wgsl and neighbours.wgsl (group 1 bindings
// 0–3). The mean error and the convergence test are density_error.wgsl's.

@group(1) @binding(4) var<storage, read> pos: array<vec4<f32>>;
@group(1) @binding(5) var<storage, read_write> vel: array<vec4<f32>>;
// x ρ, y p, z κ of the current iteration, w α
@group(1) @binding(6) var<storage, read_write> scal: array<vec4<f32>>;
// xyz acceleration, w κ sum
@group(1) @binding(7) var<storage, read_write> accel: array<vec4<f32>>;
// x neighbour count, y per-particle error, z speed, w shear rate
@group(1) @binding(8) var<storage, read_write> aux: array<vec4<f32>>;

// (a): density change predicted from the current velocities → κ_i and the per-particle
// error (cpu.rs dfsph_solve).
fn dfsph_kappa(i: u32, divergence: bool) {
    let xi = pos[i].xyz;
    let vi = vel[i].xyz;
    let m = params.fluid.mass;
    let h2 = params.kernel.h2;
    let dt = step.dt;
    var drho = 0.0;
    let fr = rows_around(xi, params.grid);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 { drho += m * dot(vi - vel[j].xyz, cubic_grad(x, sqrt(r2))); }
        }
    }
    let br = rows_around(xi, params.boundary_grid);
    for (var row = 0u; row < br.count; row++) {
        let slots = boundary_row(br, row);
        for (var k = slots.x; k < slots.y; k++) {
            let x = xi - bpos[k].xyz;
            let r2 = dot(x, x);
            if r2 < h2 { drho += bpos[k].w * dot(vi - bvel[k].xyz, cubic_grad(x, sqrt(r2))); }
        }
    }
    let rho0 = params.fluid.rest_density;
    let alpha = scal[i].w;
    var e: f32;
    if divergence {
        // Only compression, and not at a sparse free surface (< 20 neighbours in 3D).
        var d = max(drho, 0.0);
        if aux[i].x < 20.0 { d = 0.0; }
        scal[i].z = d / dt * alpha;
        e = d * dt;
    } else {
        e = max(scal[i].x + dt * drho - rho0, 0.0);
        scal[i].z = e / (dt * dt) * alpha;
    }
    aux[i].y = e / rho0;
}

fn solving() -> bool {
    return step.dt > 0.0 && step.converged == 0u;
}

@compute @workgroup_size(WG)
fn dfsph_kappa_divergence(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x == 0u { step.solve_mode = 1u; }
    if !live(gid.x) || step.converged != 0u { return; }
    dfsph_kappa(gid.x, true);
}

@compute @workgroup_size(WG)
fn dfsph_kappa_density(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x == 0u { step.solve_mode = 2u; }
    if !live(gid.x) || step.converged != 0u { return; }
    dfsph_kappa(gid.x, false);
}

// (b) v_i −= dt (Σ_j m (κ_i + κ_j)∇W_ij + Σ_b ψ_b · mirror · κ_i ∇W_ib); κ sums for output.
@compute @workgroup_size(WG)
fn dfsph_update_velocity(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.counts.fluid || !solving() { return; }
    let xi = pos[i].xyz;
    let m = params.fluid.mass;
    let h2 = params.kernel.h2;
    let ki = scal[i].z;
    var dv = vec3<f32>(0.0);
    let fr = rows_around(xi, params.grid);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 { dv += cubic_grad(x, sqrt(r2)) * (m * (ki + scal[j].z)); }
        }
    }
    if ki != 0.0 {
        let br = rows_around(xi, params.boundary_grid);
        for (var row = 0u; row < br.count; row++) {
            let slots = boundary_row(br, row);
            for (var k = slots.x; k < slots.y; k++) {
                let x = xi - bpos[k].xyz;
                let r2 = dot(x, x);
                if r2 < h2 { dv += cubic_grad(x, sqrt(r2)) * (bpos[k].w * mirror() * ki); }
            }
        }
    }
    vel[i] = vec4<f32>(vel[i].xyz - dv * step.dt, 0.0);
    accel[i].w += ki;
}

@compute @workgroup_size(WG)
fn dfsph_begin_substep(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    accel[i].w = 0.0;
}

// Equivalent pressure for output and boundary forces: κ ≡ p/ρ² (cpu.rs substep).
@compute @workgroup_size(WG)
fn dfsph_pressure(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let ks = accel[i].w;
    let rho = scal[i].x;
    scal[i].z = ks;
    scal[i].y = ks * rho * rho;
}
