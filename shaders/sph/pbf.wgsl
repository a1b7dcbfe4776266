// Position-based fluids (Macklin & Müller 2013; gpu/pbf.rs; cpu/pbf.rs, whose module docs
// give the algorithm and the equations). Composed after common.wgsl and neighbours.wgsl
// (group 1 bindings 0–3).
//
// The CPU keeps the neighbour rows of the predicted positions for the iterations; here
// every pass walks the grid of the predicted positions (the sort after `pbf_predict`) at
// the current positions. A pair that comes within the support radius during the
// iterations therefore counts here and not on the CPU: its kernel is near zero there, so
// the backends part by far less than a particle's correction, not by rounding alone.

@group(1) @binding(4) var<storage, read_write> pos: array<vec4<f32>>;
@group(1) @binding(5) var<storage, read_write> vel: array<vec4<f32>>;
// x ρ, y p (equivalent), z λ of the current iteration (then κ = p/ρ²), w unused
@group(1) @binding(6) var<storage, read_write> scal: array<vec4<f32>>;
// xyz scratch (Δx, the XSPH velocity, ω), w Σλ over the substep's iterations
@group(1) @binding(7) var<storage, read_write> accel: array<vec4<f32>>;
// x neighbour count, y C_i (the per-particle error), z speed, w shear rate
@group(1) @binding(8) var<storage, read_write> aux: array<vec4<f32>>;
@group(1) @binding(9) var<storage, read> inputs: array<GpuVelocityInput>;

// 1. v += dt g, the velocity inputs; x* = x + dt v; the substep's Σλ restarts.
@compute @workgroup_size(WG)
fn pbf_predict(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let dt = step.dt;
    let xi = pos[i].xyz;
    var vi = apply_velocity_inputs(xi, vel[i].xyz + params.fluid.gravity * dt, dt);
    let c = clamp_into_tank(xi + vi * dt, vi);
    pos[i] = vec4<f32>(c.x, 0.0);
    vel[i] = vec4<f32>(c.v, 0.0);
    accel[i] = vec4<f32>(0.0);
    if i == 0u { atomicMax(&step.a_max_bits, float_bits(length(params.fluid.gravity))); }
}

// 3(a) ρ_i, C_i = max(ρ_i/ρ0 − 1, 0), λ_i = −C_i/(|∇_i C_i|² + Σ_j |∇_j C_i|² + ε).
@compute @workgroup_size(WG)
fn pbf_lambda(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let xi = pos[i].xyz;
    let m = params.fluid.mass;
    let h2 = params.kernel.h2;
    var d = 0.0;
    var count = 0u;
    var grad_i = vec3<f32>(0.0);
    var g2 = 0.0;
    let fr = rows_around(xi, params.grid);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                let r = sqrt(r2);
                d += m * cubic(r);
                let g = cubic_grad(x, r) * m;
                grad_i += g;
                g2 += dot(g, g);
                count += 1u;
            }
        }
    }
    let br = rows_around(xi, params.boundary_grid);
    for (var row = 0u; row < br.count; row++) {
        let slots = boundary_row(br, row);
        for (var k = slots.x; k < slots.y; k++) {
            let x = xi - bpos[k].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                let r = sqrt(r2);
                d += bpos[k].w * cubic(r);
                grad_i += cubic_grad(x, r) * bpos[k].w;
                count += 1u;
            }
        }
    }
    let rho0 = params.fluid.rest_density;
    let c = max(d / rho0 - 1.0, 0.0);
    let denom = (dot(grad_i, grad_i) + g2) / (rho0 * rho0) + params.pbf.relaxation;
    let lambda = select(0.0, -c / denom, denom > 0.0);
    scal[i] = vec4<f32>(d, scal[i].y, lambda, scal[i].w);
    accel[i].w += lambda;
    aux[i] = vec4<f32>(f32(count), c, aux[i].z, aux[i].w);
}

// 3(b) Δx_i = (Σ_j m (λ_i + λ_j + s_corr) ∇W_ij + Σ_b ψ_b λ_i ∇W_ib)/ρ0 into accel.xyz.
@compute @workgroup_size(WG)
fn pbf_delta(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let xi = pos[i].xyz;
    let m = params.fluid.mass;
    let h2 = params.kernel.h2;
    let li = scal[i].z;
    let k = params.pbf.tensile;
    let inv_w_dq = params.pbf.inv_w_dq;
    var dx = vec3<f32>(0.0);
    let fr = rows_around(xi, params.grid);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                let r = sqrt(r2);
                let w = cubic(r) * inv_w_dq;
                let s_corr = -k * (w * w) * (w * w);
                dx += cubic_grad(x, r) * (m * (li + scal[j].z + s_corr));
            }
        }
    }
    if li != 0.0 {
        let mir = mirror();
        let br = rows_around(xi, params.boundary_grid);
        for (var row = 0u; row < br.count; row++) {
            let slots = boundary_row(br, row);
            for (var b = slots.x; b < slots.y; b++) {
                let x = xi - bpos[b].xyz;
                let r2 = dot(x, x);
                if r2 < h2 { dx += cubic_grad(x, sqrt(r2)) * (bpos[b].w * mir * li); }
            }
        }
    }
    accel[i] = vec4<f32>(dx / params.fluid.rest_density, accel[i].w);
}

// 3(c) x* += Δx, v += Δx/dt, clamped into the tank.
@compute @workgroup_size(WG)
fn pbf_apply(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let dx = accel[i].xyz;
    let c = clamp_into_tank(pos[i].xyz + dx, vel[i].xyz + dx / step.dt);
    pos[i] = vec4<f32>(c.x, 0.0);
    vel[i] = vec4<f32>(c.v, 0.0);
}

// 4. XSPH: the new velocity v_i + c Σ_j V0 (v_j − v_i) W_ij into accel.xyz, V0 = m/ρ0 the
// rest volume (cpu/pbf.rs, step 5), and the fastest approach of two neighbours,
// max (v_j − v_i)·x̂_ij, for the next plan.
@compute @workgroup_size(WG)
fn pbf_xsph(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let xi = pos[i].xyz;
    let vi = vel[i].xyz;
    let m = params.fluid.mass;
    let h2 = params.kernel.h2;
    var dv = vec3<f32>(0.0);
    var approach = 0.0;
    let fr = rows_around(xi, params.grid);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                let r = sqrt(r2);
                let vji = vel[j].xyz - vi;
                dv += vji * cubic(r);
                if r > 0.0 { approach = max(approach, dot(vji, x) / r); }
            }
        }
    }
    accel[i] = vec4<f32>(vi + dv * (params.pbf.xsph * (m / params.fluid.rest_density)), accel[i].w);
    atomicMax(&step.v_approach_bits, float_bits(approach));
}

// The velocity of the pass before (accel.xyz) becomes the particle's.
@compute @workgroup_size(WG)
fn pbf_take_velocity(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    vel[i] = vec4<f32>(accel[i].xyz, 0.0);
}

// 5(a) ω_i = Σ_j (m/ρ_j)(v_j − v_i) × (−∇W_ij) into accel.xyz.
@compute @workgroup_size(WG)
fn pbf_vorticity(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let xi = pos[i].xyz;
    let vi = vel[i].xyz;
    let m = params.fluid.mass;
    let h2 = params.kernel.h2;
    var w = vec3<f32>(0.0);
    let fr = rows_around(xi, params.grid);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 { w += cross(vel[j].xyz - vi, -cubic_grad(x, sqrt(r2))) * (m / scal[j].x); }
        }
    }
    accel[i] = vec4<f32>(w, accel[i].w);
}

// 5(b) η_i = Σ_j (m/ρ_j)(|ω_j| − |ω_i|)∇W_ij, v_i += dt ε (η_i/|η_i| × ω_i).
@compute @workgroup_size(WG)
fn pbf_confine(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let xi = pos[i].xyz;
    let wi = accel[i].xyz;
    let wl = length(wi);
    let m = params.fluid.mass;
    let h2 = params.kernel.h2;
    var eta = vec3<f32>(0.0);
    let fr = rows_around(xi, params.grid);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                eta += cubic_grad(x, sqrt(r2)) * ((length(accel[j].xyz) - wl) * m / scal[j].x);
            }
        }
    }
    var n = vec3<f32>(0.0);
    let el = length(eta);
    if el > 0.0 { n = eta / el; }
    vel[i] = vec4<f32>(vel[i].xyz + cross(n, wi) * (params.pbf.vorticity * step.dt), 0.0);
}

// The substep's end: the equivalent pressure κ = −Σλ/(ρ0 dt²), p = κρ² (for the walls'
// and props' forces and the output), the fastest particle, and the iterations for the
// report.
@compute @workgroup_size(WG)
fn pbf_finish(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let dt = step.dt;
    let kappa = -accel[i].w / (params.fluid.rest_density * dt * dt);
    let rho = scal[i].x;
    scal[i] = vec4<f32>(rho, kappa * rho * rho, kappa, scal[i].w);
    atomicMax(&step.v_max_bits, float_bits(length(vel[i].xyz)));
    if i == 0u {
        step.iterations += params.pbf.iterations;
        step.max_it_substep = max(step.max_it_substep, params.pbf.iterations);
    }
}
