// Bloom / glare (render plugin): the bright part of the HDR image at half resolution,
// blurred by a separable Gaussian, added back before the tone map. Light scattering in the
// eye and in the water makes strong glow bleed into the dark around it.

struct Post {
    bloom: vec4<f32>, // x strength, y threshold (linear HDR units)
};

@group(0) @binding(0) var src: texture_2d<f32>;
@group(0) @binding(1) var<uniform> post: Post;

override HORIZONTAL: bool = true;

@vertex
fn vs_fullscreen(@builtin(vertex_index) vi: u32) -> @builtin(position) vec4<f32> {
    let uv = vec2<f32>(f32((vi << 1u) & 2u), f32(vi & 2u));
    return vec4<f32>(uv * 2.0 - 1.0, 0.0, 1.0);
}

fn load(p: vec2<i32>) -> vec3<f32> {
    let d = vec2<i32>(textureDimensions(src)) - vec2<i32>(1);
    return textureLoad(src, clamp(p, vec2<i32>(0), d), 0).rgb;
}

// Full-resolution HDR → half resolution, keeping only what exceeds the threshold.
@fragment
fn fs_bright(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let p = vec2<i32>(frag.xy) * 2;
    let c = 0.25 * (load(p) + load(p + vec2<i32>(1, 0)) + load(p + vec2<i32>(0, 1)) + load(p + vec2<i32>(1, 1)));
    return vec4<f32>(max(c - vec3<f32>(post.bloom.y), vec3<f32>(0.0)), 1.0);
}

// 9-tap Gaussian (σ ≈ 2 texels) along one axis.
@fragment
fn fs_blur(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    var w = array<f32, 5>(0.2270, 0.1946, 0.1216, 0.0541, 0.0162);
    let axis = select(vec2<i32>(0, 1), vec2<i32>(1, 0), HORIZONTAL);
    let p = vec2<i32>(frag.xy);
    var c = load(p) * w[0];
    for (var k = 1; k < 5; k++) {
        c += (load(p + axis * k) + load(p - axis * k)) * w[k];
    }
    return vec4<f32>(c, 1.0);
}
