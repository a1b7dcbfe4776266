// Explicit forces, integration, advection and the fluid's force on the boundary
// (gpu/forces.rs; cpu.rs explicit_forces, nonpressure_accel, integrate_velocity, advect).
// Composed after common.wgsl and neighbours.wgsl (group 1 bindings 0–3).

@group(1) @binding(4) var<storage, read_write> pos: array<vec4<f32>>;
@group(1) @binding(5) var<storage, read_write> vel: array<vec4<f32>>;
// x ρ, y p, z p/ρ² (mueller2003: p⁺/ρ²; dfsph: κ), w α (dfsph)
@group(1) @binding(6) var<storage, read> scal: array<vec4<f32>>;
// xyz acceleration, w κ sum (dfsph)
@group(1) @binding(7) var<storage, read_write> accel: array<vec4<f32>>;
@group(1) @binding(8) var<storage, read> inputs: array<GpuVelocityInput>;
@group(1) @binding(9) var<storage, read_write> bforce: array<vec4<f32>>;

// Monaghan 2005 viscosity (cpu.rs visc_monaghan).
fn visc_monaghan(nu: f32, vol: f32, vij: vec3<f32>, xij: vec3<f32>, r: f32, grad: vec3<f32>) -> vec3<f32> {
    return grad * (10.0 * nu * vol * dot(vij, xij) / (r * r + 0.01 * params.kernel.h2));
}

// Acceleration of fluid particle i by boundary particle b (cpu.rs boundary_accel).
fn boundary_accel(xib: vec3<f32>, r: f32, psi: f32, vib: vec3<f32>, rho_i: f32, p_rho2: f32) -> vec3<f32> {
    let grad = w_grad(xib, r);
    var a = grad * (-psi * mirror() * p_rho2);
    let nu_b = params.viscosity.boundary;
    if nu_b > 0.0 {
        if SOLVER == MUELLER {
            a += -vib * (nu_b * psi / rho_i * visc_laplacian(r));
        } else {
            a += visc_monaghan(nu_b, psi / params.fluid.rest_density, vib, xib, r, grad);
        }
    }
    return a;
}

// mueller2003 and wcsph: a_i from pressure, viscosity, walls and gravity (cpu.rs explicit_forces).
@compute @workgroup_size(WG)
fn explicit_forces(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let xi = pos[i].xyz;
    let vi = vel[i].xyz;
    let si = scal[i];
    let m = params.fluid.mass;
    let h2 = params.kernel.h2;
    let nu = params.viscosity.kinematic;
    let mu = params.fluid.rest_density * nu;
    var a = vec3<f32>(0.0);
    var f = vec3<f32>(0.0);
    let fr = rows_around(xi, params.grid);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                let r = sqrt(r2);
                let sj = scal[j];
                if SOLVER == MUELLER {
                    // Seed eqs. (7), (8) corrected (docs/sph.md), divided by ρ_i (eq. 12).
                    let mj = m / sj.x;
                    f -= spiky_grad(x, r) * (mj * (si.y + sj.y) * 0.5);
                    f += (vel[j].xyz - vi) * (mu * mj * visc_laplacian(r));
                } else {
                    let grad = cubic_grad(x, r);
                    a -= grad * (m * (si.z + sj.z));
                    a += visc_monaghan(nu, m / sj.x, vi - vel[j].xyz, x, r, grad);
                }
            }
        }
    }
    if SOLVER == MUELLER { a += f / si.x; }
    let br = rows_around(xi, params.boundary_grid);
    for (var row = 0u; row < br.count; row++) {
        let slots = boundary_row(br, row);
        for (var k = slots.x; k < slots.y; k++) {
            let x = xi - bpos[k].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                a += boundary_accel(x, sqrt(r2), bpos[k].w, vi - bvel[k].xyz, si.x, si.z);
            }
        }
    }
    a += params.fluid.gravity;
    accel[i] = vec4<f32>(a, accel[i].w);
    atomicMax(&step.a_max_bits, float_bits(length(a)));
}

// dfsph: gravity and viscosity (cpu.rs nonpressure_accel).
@compute @workgroup_size(WG)
fn nonpressure_accel(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let xi = pos[i].xyz;
    let vi = vel[i].xyz;
    let m = params.fluid.mass;
    let h2 = params.kernel.h2;
    let nu = params.viscosity.kinematic;
    var a = params.fluid.gravity;
    if nu > 0.0 {
        let fr = rows_around(xi, params.grid);
        for (var row = 0u; row < fr.count; row++) {
            let slots = fluid_row(fr, row);
            for (var j = slots.x; j < slots.y; j++) {
                let x = xi - pos[j].xyz;
                let r2 = dot(x, x);
                if r2 < h2 {
                    let r = sqrt(r2);
                    a += visc_monaghan(nu, m / scal[j].x, vi - vel[j].xyz, x, r, cubic_grad(x, r));
                }
            }
        }
    }
    if params.viscosity.boundary > 0.0 {
        let br = rows_around(xi, params.boundary_grid);
        for (var row = 0u; row < br.count; row++) {
            let slots = boundary_row(br, row);
            for (var k = slots.x; k < slots.y; k++) {
                let x = xi - bpos[k].xyz;
                let r2 = dot(x, x);
                if r2 < h2 {
                    a += boundary_accel(x, sqrt(r2), bpos[k].w, vi - bvel[k].xyz, scal[i].x, 0.0);
                }
            }
        }
    }
    accel[i] = vec4<f32>(a, accel[i].w);
    atomicMax(&step.a_max_bits, float_bits(length(a)));
    // κ sums restart each substep (cpu.rs substep: kappa_sum.fill(0) before the solves).
}

// v += dt a, then the velocity inputs (cpu.rs integrate_velocity).
@compute @workgroup_size(WG)
fn integrate(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let dt = step.dt;
    let vi = apply_velocity_inputs(pos[i].xyz, vel[i].xyz + accel[i].xyz * dt, dt);
    vel[i] = vec4<f32>(vi, 0.0);
}

// x += dt v (seed eq. 13), then the safety net: clamp into the tank, drop the outward
// normal velocity (cpu.rs advect).
@compute @workgroup_size(WG)
fn advect(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if !live(i) { return; }
    let vi = vel[i].xyz;
    let c = clamp_into_tank(pos[i].xyz + vi * step.dt, vi);
    pos[i] = vec4<f32>(c.x, 0.0);
    vel[i] = vec4<f32>(c.v, 0.0);
    atomicMax(&step.v_max_bits, float_bits(length(c.v)));
}

// Fluid force on each boundary particle, F_b = −Σ_i m a_{i←b} (Akinci eq. 11). A wall's
// (bvel.w = 0, bodies.wgsl move_bodies) only when asked for (`compute_boundary_forces`;
// the bodies' impulses read their own particles' alone), else 0, as on the CPU
// (boundary.rs SlotBodies::moves).
@compute @workgroup_size(WG)
fn boundary_forces(@builtin(global_invocation_id) gid: vec3<u32>) {
    let b = gid.x;
    if b >= params.counts.boundary || step.dt <= 0.0 { return; }
    if params.solve.walls_forces == 0u && bvel[b].w == 0.0 {
        bforce[b] = vec4<f32>(0.0);
        return;
    }
    let xb = bpos[b].xyz;
    let psi = bpos[b].w;
    let vb = bvel[b].xyz;
    let m = params.fluid.mass;
    let h2 = params.kernel.h2;
    var sum = vec3<f32>(0.0);
    let fr = rows_around(xb, params.grid);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var i = slots.x; i < slots.y; i++) {
            let x = xb - pos[i].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                sum -= boundary_accel(-x, sqrt(r2), psi, vel[i].xyz - vb, scal[i].x, scal[i].z) * m;
            }
        }
    }
    bforce[b] = vec4<f32>(sum, 0.0);
}
