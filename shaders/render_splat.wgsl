// Particles as soft additive splats over black (render plugin).
// Positions and velocities are the simulation's own buffers (GPU backend) or an
// upload of them (CPU backend); one instance per particle, six vertices per quad.

struct Camera {
    view_proj: mat4x4<f32>,
    right: vec4<f32>,      // xyz: camera right in world space
    up: vec4<f32>,         // xyz: camera up in world space
    // x: splat radius (m), y: exposure, z: speed for full glow (m/s), w: base light of still water
    params: vec4<f32>,
    // x: speed below which nothing glows (m/s), y: view (0 glow, 1 speed, 2 density,
    // 3 particle index), z: rest density (kg/m³), w: particle count
    params2: vec4<f32>,
    // rgb: emission colour of the speed proxy (Noctiluca peaks near 472-475 nm);
    // w: 1 when the glow plugin's emission is bound
    glow_color: vec4<f32>,
    water_color: vec4<f32>,// rgb: faint colour of still water
    tank_min: vec4<f32>,
    tank_max: vec4<f32>,
};

@group(0) @binding(0) var<uniform> cam: Camera;
@group(0) @binding(1) var<storage, read> positions: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read> velocities: array<vec4<f32>>;
@group(0) @binding(3) var<storage, read> scalars: array<vec4<f32>>;   // x: density
@group(0) @binding(4) var<storage, read> emission: array<vec4<f32>>;  // glow plugin, rgb

// A perceptual-ish ramp (dark blue → cyan → yellow → red) for the operator's debug views.
fn ramp(t: f32) -> vec3<f32> {
    let x = clamp(t, 0.0, 1.0);
    return clamp(vec3<f32>(1.5 * x - 0.25, 1.0 - 2.0 * abs(x - 0.55), 1.2 - 1.6 * x) , vec3<f32>(0.0), vec3<f32>(1.0));
}

struct SplatOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
    @location(1) color: vec3<f32>,
};

const CORNERS = array<vec2<f32>, 6>(
    vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, -1.0), vec2<f32>(1.0, 1.0),
    vec2<f32>(-1.0, -1.0), vec2<f32>(1.0, 1.0), vec2<f32>(-1.0, 1.0),
);

@vertex
fn vs_splat(@builtin(vertex_index) vi: u32, @builtin(instance_index) ii: u32) -> SplatOut {
    let c = CORNERS[vi];
    let p = positions[ii].xyz;
    let world = p + (cam.right.xyz * c.x + cam.up.xyz * c.y) * cam.params.x;
    let speed = length(velocities[ii].xyz);
    // Without the glow plugin: light grows with the flow speed above a threshold (a proxy;
    // the organism flashes only above a stimulus threshold, docs/glow.md).
    let t = cam.params2.x;
    let glow = clamp((speed - t) / max(cam.params.z - t, 1e-6), 0.0, 1.0);
    var out: SplatOut;
    out.clip = cam.view_proj * vec4<f32>(world, 1.0);
    out.uv = c;
    let view = u32(cam.params2.y);
    if view == 1u {
        out.color = ramp(speed / cam.params.z) * 0.3;
    } else if view == 2u {
        // ±3 % around the rest density: compression red, rarefaction blue.
        out.color = ramp(0.5 + (scalars[ii].x / cam.params2.z - 1.0) / 0.06) * 0.3;
    } else if view == 3u {
        out.color = ramp(f32(ii) / max(cam.params2.w, 1.0)) * 0.3;
    } else if cam.glow_color.w > 0.5 {
        out.color = cam.water_color.rgb * cam.params.w + emission[ii].rgb;
    } else {
        out.color = cam.water_color.rgb * cam.params.w + cam.glow_color.rgb * glow * glow;
    }
    return out;
}

// The props' surfaces: `positions` holds points on them (w: brightness), drawn as small
// dim splats of one cool grey, so the visitor sees what stirs the water.
@vertex
fn vs_prop(@builtin(vertex_index) vi: u32, @builtin(instance_index) ii: u32) -> SplatOut {
    let c = CORNERS[vi];
    let p = positions[ii];
    let world = p.xyz + (cam.right.xyz * c.x + cam.up.xyz * c.y) * (0.5 * cam.params.x);
    var out: SplatOut;
    out.clip = cam.view_proj * vec4<f32>(world, 1.0);
    out.uv = c;
    out.color = vec3<f32>(0.55, 0.65, 0.8) * p.w;
    return out;
}

@fragment
fn fs_splat(in: SplatOut) -> @location(0) vec4<f32> {
    let r2 = dot(in.uv, in.uv);
    if r2 > 1.0 {
        discard;
    }
    // Gaussian falloff: overlapping splats add up to a smooth glow.
    let w = exp(-4.0 * r2);
    return vec4<f32>(in.color * w * cam.params.y, 1.0);
}

// The tank's twelve edges, faint, so the operator sees where the water is held.
@vertex
fn vs_tank(@builtin(vertex_index) vi: u32) -> @builtin(position) vec4<f32> {
    // 12 edges × 2 ends; each end is a corner index 0..7 (bit 0: x, bit 1: y, bit 2: z).
    let ends = array<u32, 24>(0u, 1u, 2u, 3u, 4u, 5u, 6u, 7u, 0u, 2u, 1u, 3u, 4u, 6u, 5u, 7u,
                              0u, 4u, 1u, 5u, 2u, 6u, 3u, 7u);
    let k = ends[vi];
    let p = select(cam.tank_min.xyz, cam.tank_max.xyz,
                   vec3<bool>((k & 1u) != 0u, (k & 2u) != 0u, (k & 4u) != 0u));
    return cam.view_proj * vec4<f32>(p, 1.0);
}

@fragment
fn fs_tank() -> @location(0) vec4<f32> {
    return vec4<f32>(0.06, 0.07, 0.09, 1.0);
}
