// Rigid bodies (gpu/bodies.rs): boundary particles of props, moved with their body every
// substep (boundary.rs BodyMotion::pose_at), then sorted like the fluid (sort.wgsl) into
// the boundary grid; the fluid's force on them summed into impulses per body particle.

struct BodyGpu {
    position: vec4<f32>,
    rotation: vec4<f32>,   // quaternion xyzw
    linear: vec4<f32>,
    angular: vec4<f32>,    // xyz ω, w seconds since the motion was set, at the frame start
};

@group(1) @binding(0) var<storage, read> bsrc: array<vec4<f32>>;      // body-frame xyz, w ψ
@group(1) @binding(1) var<storage, read> bsrc_body: array<u32>;       // body, or STATIC
@group(1) @binding(2) var<storage, read> bodies: array<BodyGpu>;
@group(1) @binding(3) var<storage, read_write> bworld: array<vec4<f32>>;
@group(1) @binding(4) var<storage, read_write> bworld_vel: array<vec4<f32>>;

@group(1) @binding(5) var<storage, read> bforce_in: array<vec4<f32>>;  // per slot
@group(1) @binding(6) var<storage, read> bslot: array<u32>;            // slot → source
@group(1) @binding(7) var<storage, read_write> bimpulse: array<vec4<f32>>; // per source: ∫ F dt
@group(1) @binding(8) var<storage, read_write> bangular: array<vec4<f32>>; // per source: ∫ (x − c) × F dt
@group(1) @binding(9) var<storage, read> body_range: array<vec2<u32>>;    // per body: its sources [x, y)
@group(1) @binding(10) var<storage, read_write> body_sums: array<vec4<f32>>; // per body: Σ impulse (w wetted), Σ angular

const STATIC: u32 = 0xffffffffu;

fn quat_mul(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(a.w * b.xyz + b.w * a.xyz + cross(a.xyz, b.xyz), a.w * b.w - dot(a.xyz, b.xyz));
}

fn quat_rotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let t = 2.0 * cross(q.xyz, v);
    return v + q.w * t + cross(q.xyz, t);
}

fn quat_from_scaled_axis(v: vec3<f32>) -> vec4<f32> {
    let a = length(v);
    if a < 1e-12 { return vec4<f32>(0.0, 0.0, 0.0, 1.0); }
    return vec4<f32>(v / a * sin(0.5 * a), cos(0.5 * a));
}

// World position and rigid-body velocity v + ω × (x − c) of every boundary particle at the
// start of the substep just planned (boundary.rs place_bodies); the velocity's w is 1 for
// a body's particle, 0 for a wall's (forces.wgsl boundary_forces reads it).
@compute @workgroup_size(WG)
fn move_bodies(@builtin(global_invocation_id) gid: vec3<u32>) {
    let k = gid.x;
    if k >= params.counts.boundary { return; }
    let src = bsrc[k];
    let b = bsrc_body[k];
    if b == STATIC {
        bworld[k] = src;
        bworld_vel[k] = vec4<f32>(0.0);
        return;
    }
    let body = bodies[b];
    let t = body.angular.w + step.lead + step.simulated - step.dt;
    let c = body.position.xyz + body.linear.xyz * t;
    let q = quat_mul(quat_from_scaled_axis(body.angular.xyz * t), body.rotation);
    let x = c + quat_rotate(q, src.xyz);
    bworld[k] = vec4<f32>(x, src.w);
    bworld_vel[k] = vec4<f32>(body.linear.xyz + cross(body.angular.xyz, x - c), 1.0);
}

// The substep's fluid force on each body particle times dt, summed per source particle
// (slots change with every re-sort, sources do not); boundary.rs accumulate_impulses.
@compute @workgroup_size(WG)
fn accumulate_impulses(@builtin(global_invocation_id) gid: vec3<u32>) {
    let slot = gid.x;
    if slot >= params.counts.boundary || step.dt <= 0.0 { return; }
    let k = bslot[slot];
    let b = bsrc_body[k];
    if b == STATIC { return; }
    let body = bodies[b];
    let t = body.angular.w + step.lead + step.simulated - step.dt;
    let c = body.position.xyz + body.linear.xyz * t;
    let f = bforce_in[slot].xyz * step.dt;
    // w: time with fluid neighbours (BodyForce::wetted).
    bimpulse[k] += vec4<f32>(f, select(0.0, step.dt, any(f != vec3<f32>(0.0))));
    bangular[k] += vec4<f32>(cross(bworld[k].xyz - c, f), 0.0);
}

var<workgroup> red_impulse: array<vec4<f32>, WG>;
var<workgroup> red_angular: array<vec4<f32>, WG>;

// Per body (one workgroup each): the frame's impulses of its sources summed, so a frame's
// forces come back as 32 bytes a body (gpu/bodies.rs body_forces).
@compute @workgroup_size(WG)
fn reduce_bodies(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>) {
    let b = wid.x;
    let range = body_range[b];
    var i = vec4<f32>(0.0);
    var a = vec4<f32>(0.0);
    for (var k = range.x + lid.x; k < range.y; k += WG) {
        if bsrc_body[k] == b {
            i += bimpulse[k];
            a += bangular[k];
        }
    }
    red_impulse[lid.x] = i;
    red_angular[lid.x] = a;
    workgroupBarrier();
    for (var off = WG / 2u; off > 0u; off >>= 1u) {
        if lid.x < off {
            red_impulse[lid.x] += red_impulse[lid.x + off];
            red_angular[lid.x] += red_angular[lid.x + off];
        }
        workgroupBarrier();
    }
    if lid.x == 0u {
        body_sums[2u * b] = red_impulse[0];
        body_sums[2u * b + 1u] = red_angular[0];
    }
}
