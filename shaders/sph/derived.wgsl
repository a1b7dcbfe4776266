// Derived fields for consumers that asked (gpu/derived.rs; cpu.rs update_derived): speed
// and shear rate γ̇ = √(2 D:D), D = ½(∇v + ∇vᵀ), ∇v_i ≈ Σ_j V_j (v_j − v_i) ⊗ ∇W_ij.
// Composed after common.wgsl and neighbours.wgsl (group 1 bindings 0–3).

@group(1) @binding(4) var<storage, read> pos: array<vec4<f32>>;
@group(1) @binding(5) var<storage, read> vel: array<vec4<f32>>;
@group(1) @binding(6) var<storage, read> scal: array<vec4<f32>>;
// x neighbour count, y per-particle error, z speed, w shear rate
@group(1) @binding(7) var<storage, read_write> aux: array<vec4<f32>>;

// Speed only, or speed and shear rate: specialised, not branched per particle.
override DERIVED_SHEAR: bool = false;

@compute @workgroup_size(WG)
fn derived(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if i >= params.counts.fluid { return; }
    let vi = vel[i].xyz;
    aux[i].z = length(vi);
    if !DERIVED_SHEAR { return; }
    let xi = pos[i].xyz;
    let m = params.fluid.mass;
    let h2 = params.kernel.h2;
    var l = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    let fr = rows_around(xi, params.grid);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                let g = w_grad(x, sqrt(r2));
                let dv = (vel[j].xyz - vi) * (m / scal[j].x);
                l += mat3x3<f32>(dv * g.x, dv * g.y, dv * g.z);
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
                let g = w_grad(x, sqrt(r2));
                let dv = (bvel[k].xyz - vi) * (bpos[k].w / params.fluid.rest_density);
                l += mat3x3<f32>(dv * g.x, dv * g.y, dv * g.z);
            }
        }
    }
    let d = (l + transpose(l)) * 0.5;
    let dd = dot(d[0], d[0]) + dot(d[1], d[1]) + dot(d[2], d[2]);
    aux[i].w = sqrt(2.0 * dd);
}
