// Copies the viewport's own colour target (rendered with depth in `prepare`) into egui's render
// pass, inside the viewport's rectangle. egui's pass has no depth buffer, hence the two steps.

struct Composite {
    // x = 1 when the egui target is not sRGB, so the linear colour must be encoded here.
    encode_srgb: vec4<f32>,
};

@group(0) @binding(0) var scene_colour: texture_2d<f32>;
@group(0) @binding(1) var scene_sampler: sampler;
@group(0) @binding(2) var<uniform> composite: Composite;

struct Out {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

// One triangle that covers the viewport: vertices 0, 1, 2 at (-1,-1), (3,-1), (-1,3).
@vertex
fn vs_fullscreen(@builtin(vertex_index) index: u32) -> Out {
    let x = f32((index << 1u) & 2u);
    let y = f32(index & 2u);
    var out: Out;
    out.clip = vec4<f32>(x * 2.0 - 1.0, y * 2.0 - 1.0, 0.0, 1.0);
    out.uv = vec2<f32>(x, 1.0 - y);
    return out;
}

fn srgb_from_linear(c: vec3<f32>) -> vec3<f32> {
    let low = c * 12.92;
    let high = 1.055 * pow(c, vec3<f32>(1.0 / 2.4)) - 0.055;
    return select(high, low, c <= vec3<f32>(0.0031308));
}

@fragment
fn fs_composite(in: Out) -> @location(0) vec4<f32> {
    let c = textureSample(scene_colour, scene_sampler, in.uv);
    if (composite.encode_srgb.x > 0.5) {
        return vec4<f32>(srgb_from_linear(c.rgb), c.a);
    }
    return c;
}
