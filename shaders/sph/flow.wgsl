// Flow statistics for consumers that asked (gpu/flow.rs; cpu.rs FlowStats::of): Σ|v|,
// Σ½|v|² and max |v| over the fluid at the frame's end, reduced per workgroup, then by one
// workgroup into the step state, which comes back with the report (a frame late, no wait).

@group(1) @binding(0) var<storage, read> vel: array<vec4<f32>>;
@group(1) @binding(1) var<storage, read_write> flow_partials: array<vec4<f32>>;

var<workgroup> red: array<vec4<f32>, SCAN_WG>;

// x Σ|v|, y Σ½|v|², z max |v|.
fn combine(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(a.x + b.x, a.y + b.y, max(a.z, b.z), 0.0);
}

fn reduce(lid: u32) {
    workgroupBarrier();
    for (var off = SCAN_WG / 2u; off > 0u; off >>= 1u) {
        if lid < off { red[lid] = combine(red[lid], red[lid + off]); }
        workgroupBarrier();
    }
}

@compute @workgroup_size(SCAN_WG)
fn flow_partial_sums(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>,
                     @builtin(global_invocation_id) gid: vec3<u32>) {
    var x = vec4<f32>(0.0);
    if gid.x < params.counts.fluid {
        let s = length(vel[gid.x].xyz);
        x = vec4<f32>(s, 0.5 * s * s, s, 0.0);
    }
    red[lid.x] = x;
    reduce(lid.x);
    if lid.x == 0u { flow_partials[wid.x] = red[0]; }
}

@compute @workgroup_size(SCAN_WG)
fn flow_finish(@builtin(local_invocation_id) lid: vec3<u32>) {
    let groups = (params.counts.fluid + SCAN_WG - 1u) / SCAN_WG;
    var x = vec4<f32>(0.0);
    for (var g = lid.x; g < groups; g += SCAN_WG) { x = combine(x, flow_partials[g]); }
    red[lid.x] = x;
    reduce(lid.x);
    if lid.x == 0u {
        step.flow_speed_sum = red[0].x;
        step.flow_energy_sum = red[0].y;
        step.flow_speed_max = red[0].z;
        step.flow_valid = 1u;
    }
}
