// HDR accumulation → display colours (render plugin). A fullscreen triangle.

struct Post {
    bloom: vec4<f32>, // x strength, y threshold, z HUD shown (0/1)
};

@group(0) @binding(0) var hdr: texture_2d<f32>;
@group(0) @binding(1) var bloom: texture_2d<f32>;
@group(0) @binding(2) var<uniform> post: Post;
@group(0) @binding(3) var overlay: texture_2d<f32>;   // HUD text, straight alpha

@vertex
fn vs_fullscreen(@builtin(vertex_index) vi: u32) -> @builtin(position) vec4<f32> {
    let uv = vec2<f32>(f32((vi << 1u) & 2u), f32(vi & 2u));
    return vec4<f32>(uv * 2.0 - 1.0, 0.0, 1.0);
}

@fragment
fn fs_tonemap(@builtin(position) frag: vec4<f32>) -> @location(0) vec4<f32> {
    let half = vec2<i32>(textureDimensions(bloom)) - vec2<i32>(1);
    let glare = textureLoad(bloom, min(vec2<i32>(frag.xy) / 2, half), 0).rgb;
    let c = textureLoad(hdr, vec2<i32>(frag.xy), 0).rgb + post.bloom.x * glare;
    // Reinhard on the brightest channel, the same factor for all three: bright glow
    // saturates softly and keeps its hue. (Per channel, c / (1 + c), the weaker channels
    // catch up with the strongest, and a bright blue or green ambient turns white-grey.)
    var mapped = c / (1.0 + max(c.r, max(c.g, c.b)));
    if post.bloom.z > 0.0 {
        let o = textureLoad(overlay, vec2<i32>(frag.xy), 0);
        // The overlay is sRGB-encoded text; bring it to linear before mixing.
        mapped = mix(mapped, pow(o.rgb, vec3<f32>(2.2)), o.a);
    }
    return vec4<f32>(mapped, 1.0);
}
