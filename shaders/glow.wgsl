// Glow plugin: per-particle luminescence (plugins/glow/src/model.rs is the same model on the
// CPU, with the equations and their sources). One invocation per particle slot; the state
// is indexed by particle id, so the light travels with its particle through the re-sorts.

struct GlowUniform {
    stim: vec4<f32>,     // μ/threshold, 1 + ln s_sat, latency (s), refractory (s)
    light: vec4<f32>,    // τr (s), τd (s), flash cost, τ_rec (s)
    out: vec4<f32>,      // 1/peak, brightness, ambient, flicker
    time: vec4<f32>,     // flicker rate (Hz), time (s), dt (s), level threshold of the statistics
    counts: vec4<u32>,   // particles, touches, flags (1 shear, 2 touch, 4 hook colours), -
    ramp: array<vec4<f32>, 8>,
};

struct FlashState {
    a: vec4<f32>,        // budget, excitation, light, time since trigger
    b: vec4<f32>,        // pending amplitude
};

@group(0) @binding(0) var<uniform> u: GlowUniform;
// Two vec4 per touch: (centre, radius), (strength, -, -, -).
@group(0) @binding(1) var<storage, read> touches: array<vec4<f32>>;
@group(0) @binding(2) var<storage, read_write> state: array<FlashState>;
@group(0) @binding(3) var<storage, read_write> emission: array<vec4<f32>>;
@group(0) @binding(4) var<storage, read> hook_colours: array<vec4<f32>>;
// Level statistics (level_partials, level_finish): per workgroup, then the total
// (x count at or above the threshold, y Σ level, z peak level).
@group(0) @binding(5) var<storage, read_write> level_partials: array<vec4<f32>>;
@group(0) @binding(6) var<storage, read_write> level_stats: array<vec4<f32>>;

// The water's buffers (SPH plugin), current arrangement.
@group(1) @binding(0) var<storage, read> ids: array<u32>;
@group(1) @binding(1) var<storage, read> positions: array<vec4<f32>>;
@group(1) @binding(2) var<storage, read> aux: array<vec4<f32>>;   // w: shear rate (1/s)

const WG: u32 = 64u;

fn stimulus(slot: u32) -> f32 {
    var s = 0.0;
    if (u.counts.z & 1u) != 0u {
        s = aux[slot].w * u.stim.x;
    }
    if (u.counts.z & 2u) != 0u {
        let p = positions[slot].xyz;
        for (var k = 0u; k < u.counts.y; k++) {
            let c = touches[2u * k];
            let d = p - c.xyz;
            if dot(d, d) <= c.w * c.w {
                s = max(s, touches[2u * k + 1u].x);
            }
        }
    }
    return s;
}

fn relax(st: ptr<function, FlashState>, t: f32) {
    if t <= 0.0 { return; }
    let tr = u.light.x;
    let td = u.light.y;
    let e0 = (*st).a.y;
    let l0 = (*st).a.z;
    let ed = exp(-t / td);
    let er = exp(-t / tr);
    var l: f32;
    if abs((td - tr) / td) < 1e-4 {
        l = (l0 + e0 * t / tr) * er;
    } else {
        l = l0 * er + e0 * td / (td - tr) * (ed - er);
    }
    (*st).a.y = e0 * ed;
    (*st).a.z = l;
    (*st).a.x = 1.0 - (1.0 - (*st).a.x) * exp(-t / u.light.w);
}

fn step(st: ptr<function, FlashState>, s: f32) {
    let dt = u.time.z;
    if dt <= 0.0 { return; }
    let latency = u.stim.z;
    if s >= 1.0 && (*st).a.w >= u.stim.w && (*st).b.x <= 0.0 {
        let r = clamp((1.0 + log(s)) / u.stim.y, 0.0, 1.0);
        let a = r * (*st).a.x;
        (*st).a.x -= u.light.z * a;
        (*st).b.x = a;
        (*st).a.w = 0.0;
    }
    if (*st).b.x > 0.0 && latency - (*st).a.w <= dt {
        let t1 = max(latency - (*st).a.w, 0.0);
        relax(st, t1);
        (*st).a.y += (*st).b.x;
        (*st).b.x = 0.0;
        relax(st, dt - t1);
    } else {
        relax(st, dt);
    }
    (*st).a.w = min((*st).a.w + dt, 1.0e6);
}

fn hash01(id: u32, bucket: u32) -> f32 {
    var x = id * 747796405u + bucket * 2891336453u;
    x ^= x >> 16u;
    x *= 0x7feb352du;
    x ^= x >> 15u;
    x *= 0x846ca68bu;
    x ^= x >> 16u;
    return f32(x >> 8u) / 16777216.0;
}

fn ramp(l: f32) -> vec3<f32> {
    let x = clamp(l, 0.0, 1.0) * 7.0;
    let i = min(u32(floor(x)), 6u);
    let f = x - f32(i);
    return mix(u.ramp[i].xyz, u.ramp[i + 1u].xyz, f);
}

fn shade(id: u32, l: f32) -> vec3<f32> {
    let bucket = u32(floor(u.time.y * u.time.x));
    let flicker = 1.0 + u.out.w * (2.0 * hash01(id, bucket) - 1.0);
    return ramp(l) * (l * u.out.y * flicker) + ramp(0.0) * u.out.z;
}

@compute @workgroup_size(WG)
fn update(@builtin(global_invocation_id) gid: vec3<u32>) {
    let slot = gid.x;
    if slot >= u.counts.x { return; }
    let id = ids[slot];
    var st = state[id];
    step(&st, stimulus(slot));
    state[id] = st;
    emission[slot] = vec4<f32>(shade(id, st.a.z * u.out.x), 1.0);
}

// After a frame hook: its colours (by id) replace the declarative emission.
@compute @workgroup_size(WG)
fn apply_hook_colours(@builtin(global_invocation_id) gid: vec3<u32>) {
    let slot = gid.x;
    if slot >= u.counts.x { return; }
    emission[slot] = vec4<f32>(hook_colours[ids[slot]].xyz, 1.0);
}

// ---------------------------------------------------------------- level statistics
// What sound asks of the light (model.rs `level`; signals LightStats), reduced here so it
// comes back as 16 bytes, asynchronously, instead of a level per particle.

var<workgroup> red: array<vec4<f32>, WG>;

fn combine(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(a.x + b.x, a.y + b.y, max(a.z, b.z), 0.0);
}

fn reduce(lid: u32) {
    workgroupBarrier();
    for (var off = WG / 2u; off > 0u; off >>= 1u) {
        if lid < off { red[lid] = combine(red[lid], red[lid + off]); }
        workgroupBarrier();
    }
}

@compute @workgroup_size(WG)
fn level_partials_pass(@builtin(local_invocation_id) lid: vec3<u32>, @builtin(workgroup_id) wid: vec3<u32>,
                       @builtin(global_invocation_id) gid: vec3<u32>) {
    var x = vec4<f32>(0.0);
    if gid.x < u.counts.x {
        let l = state[gid.x].a.z * u.out.x;
        x = vec4<f32>(select(0.0, 1.0, l >= u.time.w), l, l, 0.0);
    }
    red[lid.x] = x;
    reduce(lid.x);
    if lid.x == 0u { level_partials[wid.x] = red[0]; }
}

@compute @workgroup_size(WG)
fn level_finish(@builtin(local_invocation_id) lid: vec3<u32>) {
    let groups = (u.counts.x + WG - 1u) / WG;
    var x = vec4<f32>(0.0);
    for (var g = lid.x; g < groups; g += WG) { x = combine(x, level_partials[g]); }
    red[lid.x] = x;
    reduce(lid.x);
    if lid.x == 0u { level_stats[0] = red[0]; }
}
