// Density and the equation of state (gpu/density.rs; cpu.rs density_pass). Composed after
// common.wgsl and neighbours.wgsl (group 1 bindings 0–3).

@group(1) @binding(4) var<storage, read> pos: array<vec4<f32>>;
// x ρ, y p, z p/ρ² (mueller2003: p⁺/ρ²; dfsph: κ of the current iteration), w α (dfsph)
@group(1) @binding(5) var<storage, read_write> scal: array<vec4<f32>>;
// x neighbour count, y per-particle error, z speed, w shear rate
@group(1) @binding(6) var<storage, read_write> aux: array<vec4<f32>>;

// (ρ/ρ0)^γ. For the usual γ = 7 by multiplication: a GPU's pow is exp2(γ log2 x), whose
// error, multiplied by the stiffness B, would differ from the CPU's powf far more than
// the summation order does.
fn tait_power(x: f32) -> f32 {
    if params.fluid.tait_gamma == 7.0 {
        let x2 = x * x;
        return x2 * x2 * x2 * x;
    }
    return pow(x, params.fluid.tait_gamma);
}

// ρ_i = Σ_j m W + Σ_b ψ_b W (seed eq. 5 corrected; Akinci eq. 6), the equation of state,
// and for dfsph α_i and the neighbour count (cpu.rs density_pass).
fn density_at(i: u32) {
    let xi = pos[i].xyz;
    let m = params.fluid.mass;
    let h2 = params.kernel.h2;
    var d = 0.0;
    var count = 0u;
    var g_sum = vec3<f32>(0.0);
    var g2 = 0.0;
    let fr = rows_around(xi, params.grid);
    for (var row = 0u; row < fr.count; row++) {
        let slots = fluid_row(fr, row);
        for (var j = slots.x; j < slots.y; j++) {
            let x = xi - pos[j].xyz;
            let r2 = dot(x, x);
            if r2 < h2 {
                let r = sqrt(r2);
                d += m * w_density(r);
                count += 1u;
                if SOLVER == DFSPH {
                    let g = cubic_grad(x, r) * m;
                    g_sum += g;
                    g2 += dot(g, g);
                }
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
                d += bpos[k].w * w_density(r);
                count += 1u;
                if SOLVER == DFSPH { g_sum += cubic_grad(x, r) * bpos[k].w; }
            }
        }
    }
    let rho0 = params.fluid.rest_density;
    var s = scal[i];
    s.x = d;
    aux[i].x = f32(count);
    if SOLVER == MUELLER {
        var p = params.fluid.stiffness * (d - rho0);
        if params.solve.clamp_negative_pressure != 0u { p = max(p, 0.0); }
        s.y = p;
        s.z = max(p, 0.0) / (d * d);
    } else if SOLVER == WCSPH {
        let p = max(params.fluid.tait_b * (tait_power(d / rho0) - 1.0), 0.0);
        s.y = p;
        s.z = p / (d * d);
    } else if SOLVER == DFSPH {
        let denom = dot(g_sum, g_sum) + g2;
        s.w = select(0.0, 1.0 / denom, denom > params.solve.alpha_threshold);
    }
    scal[i] = s;
    // Mean compression ⟨max(ρ − ρ0, 0)⟩/ρ0 for the report (reduced by partial_sums).
    aux[i].y = max(d - rho0, 0.0) / rho0;
}

@compute @workgroup_size(WG)
fn density(@builtin(global_invocation_id) gid: vec3<u32>) {
    if !live(gid.x) { return; }
    density_at(gid.x);
    atomicMax(&step.rho_max_bits, float_bits(scal[gid.x].x));
}

// Density for the derived fields after the frame's last substep (whatever dt was).
@compute @workgroup_size(WG)
fn density_for_derived(@builtin(global_invocation_id) gid: vec3<u32>) {
    if gid.x >= params.counts.fluid { return; }
    density_at(gid.x);
}
