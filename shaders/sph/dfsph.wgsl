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
// the particle id of each slot
@group(1) @binding(9) var<storage, read> ids: array<u32>;
// by particle id: x κ·dt of its last divergence solve, y κ·dt² of its last density solve
@group(1) @binding(10) var<storage, read_write> warm: array<vec2<f32>>;

// (a): density change predicted from the current velocities → the error e_i (kg/m³ per
// step; cpu.rs dfsph_solve).
fn dfsph_error(i: u32, divergence: bool) -> f32 {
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
    if divergence {
        // Only compression, and not at a sparse free surface (< 20 neighbours in 3D).
        var d = max(drho, 0.0);
        if aux[i].x < 20.0 { d = 0.0; }
        return d * dt;
    }
    return max(scal[i].x + dt * drho - params.fluid.rest_density, 0.0);
}

// (a) κ_i = e_i/dt² · α_i (both solves: the divergence error is Dρ·dt) and the error.
fn dfsph_kappa(i: u32, divergence: bool) {
    let e = dfsph_error(i, divergence);
    let dt = step.dt;
    scal[i].z = e / (dt * dt) * scal[i].w;
    aux[i].y = e / params.fluid.rest_density;
}

// The warm start (cpu.rs dfsph_solve): κ_i is half the particle's last sum where its
// error is positive; the velocity update (b) then applies it.
fn dfsph_warm(i: u32, divergence: bool) {
    let e = dfsph_error(i, divergence);
    let dt = step.dt;
    let w = warm[ids[i]];
    var k = 0.0;
    if e > 0.0 {
        if divergence { k = 0.5 * w.x / dt; } else { k = 0.5 * w.y / (dt * dt); }
    }
    scal[i].z = k;
}

// The iterations recorded after a solve has converged launch no workgroups:
// density_error.wgsl zeroes their indirect arguments when it sets the convergence flag, and
// nothing arms them again before the next solve. So κ and the update need not test the
// flag (counted on lavapipe: the update's launches per frame were the same with 1, 2 and
// 100 times the estimated iterations recorded).

@compute @workgroup_size(WG)
fn dfsph_kappa_divergence(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x == 0u { step.solve_mode = 1u; }
    if !live(gid.x) { return; }
    dfsph_kappa(gid.x, true);
}

@compute @workgroup_size(WG)
fn dfsph_kappa_density(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x == 0u { step.solve_mode = 2u; }
    if !live(gid.x) { return; }
    dfsph_kappa(gid.x, false);
}

@compute @workgroup_size(WG)
fn dfsph_warm_divergence(@builtin(global_invocation_id) gid: vec3<u32>) {
    if !live(gid.x) { return; }
    dfsph_warm(gid.x, true);
}

@compute @workgroup_size(WG)
fn dfsph_warm_density(@builtin(global_invocation_id) gid: vec3<u32>) {
    if !live(gid.x) { return; }
    dfsph_warm(gid.x, false);
}

// After a solve: its κ sum for the next warm start. The sum (accel.w) restarts at each
// substep and the divergence solve runs first, so the density solve's own sum is the
// total less the divergence solve's.
@compute @workgroup_size(WG)
fn dfsph_store_divergence(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    warm[ids[i]].x = accel[i].w * step.dt;
}

@compute @workgroup_size(WG)
fn dfsph_store_density(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let dt = step.dt;
    let id = ids[i];
    warm[id].y = (accel[i].w - warm[id].x / dt) * dt * dt;
}

// (b) v_i −= dt (Σ_j m (κ_i + κ_j)∇W_ij + Σ_b ψ_b · mirror · κ_i ∇W_ib); κ sums for output.
@compute @workgroup_size(WG)
fn dfsph_update_velocity(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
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
