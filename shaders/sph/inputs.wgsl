// Velocity inputs (signals VelocityInput; cpu.rs integrate_velocity): the passes that apply
// them (forces.wgsl integrate, pbf.wgsl pbf_predict) compose this file and declare the
// `inputs` binding (`array<GpuVelocityInput>`) in their own group 1.

struct GpuVelocityInput {
    center_radius: vec4<f32>,     // xyz centre, w radius
    velocity_rate: vec4<f32>,     // xyz velocity, w rate (1/s)
};

// v after this substep's velocity inputs at position x: each input whose sphere holds x
// closes 1 − e^(−rate·dt) of the difference to its velocity.
fn apply_velocity_inputs(x: vec3<f32>, v: vec3<f32>, dt: f32) -> vec3<f32> {
    var vi = v;
    for (var k = 0u; k < params.counts.inputs; k++) {
        let inp = inputs[k];
        let d = x - inp.center_radius.xyz;
        if dot(d, d) < inp.center_radius.w * inp.center_radius.w {
            vi += (inp.velocity_rate.xyz - vi) * input_blend(inp.velocity_rate.w, dt);
        }
    }
    return vi;
}
