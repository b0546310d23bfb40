// sss.wgsl: separable subsurface scattering of the skin's diffuse light, and the composite into the output
// (Jimenez, Zsolnai, Jarabo et al. 2015, "Separable Subsurface Scattering", Computer Graphics Forum 34(6)).
//
// Contract
// - Inputs (`diffuse_full` is the diffuse target, `src` what the pass blurs): the surface pass's two resolved
//   targets (client/src/passes.rs `Targets`): `light`, everything that
//   does not scatter (the skin's specular, the eyes, the lashes, the background), and `diffuse`, the skin's
//   diffuse light (albedo included) in rgb with, in alpha, `SCALE_MM / distance from the viewer (mm)` on skin
//   and 0 elsewhere (skin.wgsl `SSS_SCALE_MM`, keep in sync).
// - `Scatter` (client/src/sss.rs `GpuScatter`, keep in sync): the kernel (rgb weights, offset in mm of skin in
//   w; the centre sample first), the number of samples, the focal length in pixels, the width factor (1 is the
//   measured skin profile) and whether a depth jump stops the blur (`follow`; it needs float precision).
// - `fs_blur_x` blurs `src` (the diffuse target) along x into a temporary target, alpha kept; `fs_blur_y` blurs
//   that along y and adds `light`: the output. `fs_composite` adds `light` and `diffuse` unblurred (SSS off).
//   Software adapters scatter at half the output's size: `fs_blur_x` and `fs_blur_y_half` into two half-size
//   temporaries, `fs_upsample` adds the result to `light` at the output's size. Offsets are in the output's
//   pixels either way.
//   All draw one full-screen triangle (`vs_fullscreen`).

struct Scatter {
    kernel: array<vec4<f32>, 25>,
    // x: samples; y: focal length (pixels); z: width factor; w: follow the surface (1) or not (0).
    params: vec4<f32>,
    // xy: the output's size (pixels), which the focal length is in; the temporary may be half that.
    size: vec4<f32>,
};

@group(0) @binding(0) var<uniform> scatter: Scatter;
@group(0) @binding(1) var src: texture_2d<f32>;
@group(0) @binding(2) var light: texture_2d<f32>;
@group(0) @binding(3) var linear_clamp: sampler;
// The diffuse target at the output's size (the y pass checks each output pixel is skin).
@group(0) @binding(4) var diffuse_full: texture_2d<f32>;

// skin.wgsl's `SSS_SCALE_MM`: the diffuse target's alpha is this over the distance from the viewer (mm).
const SCALE_MM: f32 = 64.0;
// A depth step of this many kernel widths (mm) between a sample and the centre stops the light crossing it.
const FOLLOW_MM: f32 = 1.5;

struct Fullscreen {
    @builtin(position) clip: vec4<f32>,
    @location(0) uv: vec2<f32>,
};

@vertex
fn vs_fullscreen(@builtin(vertex_index) i: u32) -> Fullscreen {
    let p = vec2<f32>(f32((i << 1u) & 2u), f32(i & 2u));
    var out: Fullscreen;
    out.clip = vec4<f32>(p * 2.0 - 1.0, 0.0, 1.0);
    out.uv = vec2<f32>(p.x, 1.0 - p.y);
    return out;
}

// The diffuse light at `uv` blurred along `dir` (a unit pixel step) by the skin's profile.
fn blur(uv: vec2<f32>, dir: vec2<f32>) -> vec4<f32> {
    let centre = textureSampleLevel(src, linear_clamp, uv, 0.0);
    let n = u32(scatter.params.x);
    // Pixels per mm of skin here (0 off the skin, where nothing scatters).
    let px_per_mm = scatter.params.y * centre.a / SCALE_MM;
    if centre.a <= 0.0 || n < 2u {
        return centre;
    }
    let depth = SCALE_MM / centre.a;
    let step = dir * (scatter.params.z * px_per_mm) / scatter.size.xy;
    var sum = centre.rgb * scatter.kernel[0].rgb;
    for (var i = 1u; i < n; i = i + 1u) {
        let k = scatter.kernel[i];
        let s = textureSampleLevel(src, linear_clamp, uv + step * k.w, 0.0);
        var rgb = s.rgb;
        // Off the skin, or across a depth step (a lid over the globe, the nose's side): the centre's light.
        var keep = select(1.0, 0.0, s.a > 0.0);
        if s.a > 0.0 && scatter.params.w > 0.5 {
            keep = clamp(abs(SCALE_MM / s.a - depth) / (FOLLOW_MM * scatter.params.z), 0.0, 1.0);
        }
        rgb = mix(rgb, centre.rgb, keep);
        sum = sum + k.rgb * rgb;
    }
    return vec4<f32>(sum, centre.a);
}

@fragment
fn fs_blur_x(in: Fullscreen) -> @location(0) vec4<f32> {
    return blur(in.uv, vec2<f32>(1.0, 0.0));
}

// The scattered light at output pixel `texel` from the y-blurred light `b` (at the pixel's uv): this pixel's own
// diffuse light where it is not skin (the background, a lash's strand: the blurred neighbourhood stays out). A
// half-size temporary mixes skin with what is not at the skin's edge (alpha 0, no light): the share of skin in
// the mix is its alpha over this pixel's own, and the light is divided by it.
fn scattered(texel: vec2<i32>, b: vec4<f32>) -> vec3<f32> {
    let own = textureLoad(diffuse_full, texel, 0);
    if own.a <= 0.0 || b.a <= 0.0 {
        return own.rgb;
    }
    return b.rgb * clamp(own.a / b.a, 0.0, 4.0);
}

@fragment
fn fs_blur_y(in: Fullscreen) -> @location(0) vec4<f32> {
    let texel = vec2<i32>(in.clip.xy);
    let rest = textureLoad(light, texel, 0).rgb;
    return vec4<f32>(scattered(texel, blur(in.uv, vec2<f32>(0.0, 1.0))) + rest, 1.0);
}

// Half-size scattering: the y blur into a second half-size temporary, alpha kept.
@fragment
fn fs_blur_y_half(in: Fullscreen) -> @location(0) vec4<f32> {
    return blur(in.uv, vec2<f32>(0.0, 1.0));
}

// Half-size scattering: the blurred light brought up to the output's size and added to `light`. The half-size
// passes lose the detail finer than their texels (pores, freckles, a lash's shadow), which the full-size
// passes keep at the centre sample's weight (one per pass): it is put back at that weight, from the
// difference between this pixel's diffuse light and the mean over its half-size texel, where all of that
// texel is skin.
@fragment
fn fs_upsample(in: Fullscreen) -> @location(0) vec4<f32> {
    let texel = vec2<i32>(in.clip.xy);
    let rest = textureLoad(light, texel, 0).rgb;
    let own = textureLoad(diffuse_full, texel, 0);
    let cell = (floor(vec2<f32>(texel) * 0.5) * 2.0 + 1.0) / scatter.size.xy;
    let mean = textureSampleLevel(diffuse_full, linear_clamp, cell, 0.0);
    let w0 = scatter.kernel[0].rgb;
    let whole = own.a > 0.0 && abs(mean.a - own.a) < 0.02 * own.a;
    let detail = select(vec3<f32>(0.0), (own.rgb - mean.rgb) * w0 * w0, whole);
    let blurred = scattered(texel, textureSampleLevel(src, linear_clamp, in.uv, 0.0));
    return vec4<f32>(max(blurred + detail, vec3<f32>(0.0)) + rest, 1.0);
}

@fragment
fn fs_composite(in: Fullscreen) -> @location(0) vec4<f32> {
    let texel = vec2<i32>(in.clip.xy);
    let rest = textureLoad(light, texel, 0).rgb;
    let diffuse = textureLoad(diffuse_full, texel, 0).rgb;
    return vec4<f32>(rest + diffuse, 1.0);
}
