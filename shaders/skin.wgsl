// skin.wgsl: the eye-region pose and the lit surface pass (paper section 6).
//
// Contract
// - Inputs per vertex (client/src/gpu.rs `GpuVertex`): rest position and normal in the head frame (mm), UV,
//   u~0 and u~ at rest (modeling-camera plane), delta (depth offset, mm), kappa/o (globe clearance, mm), b
//   (blend), role and globe index, and the vertex's row of U~ as six vec4 (twelve (x, y) pairs).
// - Per frame (`Frame`, `GpuFrame` in client/src/gpu.rs, keep in sync): e = W g (computed on the CPU), the
//   globe rotations (Fick) and centres, P^-1, the view-projection, the lights, the texture domains.
// - Textures: skull depth (r32float, mm of modeling-camera depth over u), skull normal (rgba32float, unit
//   normal xyz), globe depth left/right (r32float, radius in mm over Fick longitude/latitude), albedo
//   (rgba8unorm-srgb, mip-mapped), skin detail (rgba8unorm, mip-mapped: pore height, roughness, specular
//   strength; binding 7, used under FLAG_DETAIL). Data textures are read with textureLoad and filtered by hand (`bilinear`), the same
//   arithmetic as the CPU reference `gazeskin_shared::pose`, so positions agree to float rounding.
// - Colour: lighting in linear RGB; the render target is an sRGB format (or an sRGB view), which encodes.
// - Passes: `vs_main`/`fs_main` draw the lit skin, `vs_main`/`fs_eye` the globes, `vs_main`/`fs_lash` the
//   lashes (coverage as alpha: alpha-to-coverage under 4x MSAA, a dithered cut-out with FLAG_CUTOUT);
//   `vs_capture`/`fs_capture` write each vertex's posed position and normal into two rgba32float targets, one
//   texel per vertex (parity tests, readback).
//   The surface pass writes two targets (`SurfaceTargets`): light that does not scatter, and the skin's diffuse
//   light with SSS_SCALE_MM over its distance from the viewer in alpha, which shaders/sss.wgsl blurs by the
//   skin's diffusion profile and adds to the first. The wrinkles are procedural creases placed by the globes'
//   centres and weighted by the action units, bent into the skin's normal here.
// - Named values shared with Rust (client/src/gpu.rs tests check that they agree): the `ROLE_*` consts are
//   `gazeskin_shared::target::VertexRole`'s values, the `FLAG_*` bits are `gpu::FLAG_*`.

// How a vertex moves (`VertexIn.ids.x`; `gazeskin_shared::target::VertexRole`, keep in sync).
const ROLE_STILL: u32 = 0u;
const ROLE_COVERED: u32 = 1u;
const ROLE_EXTRAPOLATED: u32 = 2u;
const ROLE_LEFT_GLOBE: u32 = 3u;
const ROLE_RIGHT_GLOBE: u32 = 4u;
// Carries its anchor's inputs (u~0, U~, delta, kappa) and translates as the anchor's pose moves from rest.
const ROLE_LASH: u32 = 5u;

// Bits of `Frame.flags` (client/src/gpu.rs `FLAG_*`, keep in sync).
// Skin deformation on; off, only the globes move.
const FLAG_DEFORMATION: u32 = 1u;
// The target has an albedo texture; without one the globes get a procedural eye.
const FLAG_ALBEDO: u32 = 2u;
// Unlit flat colours per part instead of lighting (`gazeskin-client render --shading roles`).
const FLAG_ROLES: u32 = 4u;
// One sample per pixel: the lash material cuts its strands out at half coverage (with MSAA it hands the
// coverage to alpha-to-coverage instead).
const FLAG_CUTOUT: u32 = 8u;
// The target has a skin detail map (binding 7): pores bump the normal, roughness and specular strength come
// from it; without one they come from regions placed by the globes.
const FLAG_DETAIL: u32 = 16u;
// Height of the skin detail map's full range (mm): its pits are about a third of it deep.
const PORE_DEPTH_MM: f32 = 0.16;
// The skin pipeline with wrinkles where the action units fold the skin (forehead, glabella, crow's feet, under
// the eyes); the client picks it only while an action unit is active, so frames without pay nothing
// (software rasterizers would run the wrinkles' code under a branch that skips it).
override WRINKLES: bool = false;

struct Frame {
    view_proj: mat4x4<f32>,
    camera_inv: mat4x4<f32>,
    globe_rot: array<mat4x4<f32>, 2>,
    // xyz: centre of rotation (mm); w: unused.
    globe_center: array<vec4<f32>, 2>,
    // e_0..e_11 (MAX_COMPONENTS in `shared/src/pose.rs`).
    e: array<vec4<f32>, 3>,
    // xyz: the viewer's position (mm, head frame).
    eye_pos: vec4<f32>,
    // xyz: direction towards the key light; w: intensity.
    key_light: vec4<f32>,
    // xyz: direction towards the fill light; w: intensity.
    fill_light: vec4<f32>,
    // Domains (min.xy, max.xy) of the skull depth map, the skull normal map and the globe maps.
    depth_domain: vec4<f32>,
    normal_domain: vec4<f32>,
    globe_domain: vec4<f32>,
    // FLAG_* bits.
    flags: u32,
    // The limbus's angle from the optical axis (radians), for the procedural eye.
    limbus_angle_radians: f32,
    // Pupil diameter (mm).
    pupil_mm: f32,
    pad1: u32,
    // xy: width and height (texels) of the capture targets; zw: unused.
    capture_size: vec4<f32>,
    // Per eye: the lid lines' longitude spans (upper min, max, lower min, max; radians; zero where unknown).
    lid_span: array<vec4<f32>, 2>,
    // The lid lines' latitudes (radians): eight per lid in two vec4, eye-major, upper lid first
    // (gazeskin_shared::lid_lines).
    lid_lat: array<vec4<f32>, 8>,
    // Per globe: sclera radius, cornea radius, limbus radius, the corneal sphere's centre along +Z (mm).
    globe_shape: array<vec4<f32>, 2>,
    // Action-unit strengths (0..1) for the wrinkles: AU1, AU2, AU4, AU5; AU43, AU44, unused, unused.
    action_units: array<vec4<f32>, 2>,
};

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var skull_depth: texture_2d<f32>;
@group(0) @binding(2) var skull_normal: texture_2d<f32>;
@group(0) @binding(3) var globe_left: texture_2d<f32>;
@group(0) @binding(4) var globe_right: texture_2d<f32>;
@group(0) @binding(5) var albedo: texture_2d<f32>;
@group(0) @binding(6) var albedo_sampler: sampler;
// Skin detail over the mesh's UVs (linear RGB): pore height (0.5 the surface), roughness, specular strength.
@group(0) @binding(7) var skin_detail: texture_2d<f32>;

struct VertexIn {
    @builtin(vertex_index) index: u32,
    @location(0) position: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
    // xy: u~0; zw: u~ at rest.
    @location(3) u: vec4<f32>,
    // x: delta (mm); y: kappa or o (mm); z: blend b; w: unused.
    @location(4) params: vec4<f32>,
    // x: role (ROLE_*); y: globe (0 left, 1 right).
    @location(5) ids: vec2<u32>,
    @location(6) basis0: vec4<f32>,
    @location(7) basis1: vec4<f32>,
    @location(8) basis2: vec4<f32>,
    @location(9) basis3: vec4<f32>,
    @location(10) basis4: vec4<f32>,
    @location(11) basis5: vec4<f32>,
};

struct Posed {
    position: vec3<f32>,
    normal: vec3<f32>,
};

struct Texels {
    // x0, y0, x1, y1.
    at: vec4<i32>,
    // tx, ty.
    t: vec2<f32>,
};

// Bilinear between texel centres, clamped at the border (gazeskin_shared::pose::GridMap::sample).
fn texels(size: vec2<u32>, domain: vec4<f32>, p: vec2<f32>) -> Texels {
    let w = i32(size.x);
    let h = i32(size.y);
    let span = domain.zw - domain.xy;
    let fx = clamp((p.x - domain.x) / span.x * f32(w) - 0.5, 0.0, f32(w - 1));
    let fy = clamp((domain.w - p.y) / span.y * f32(h) - 0.5, 0.0, f32(h - 1));
    let x0 = i32(floor(fx));
    let y0 = i32(floor(fy));
    return Texels(vec4<i32>(x0, y0, min(x0 + 1, w - 1), min(y0 + 1, h - 1)), vec2<f32>(fx - f32(x0), fy - f32(y0)));
}

fn mix4(a: vec4<f32>, b: vec4<f32>, c: vec4<f32>, d: vec4<f32>, t: vec2<f32>) -> vec4<f32> {
    let top = a * (1.0 - t.x) + b * t.x;
    let bottom = c * (1.0 - t.x) + d * t.x;
    return top * (1.0 - t.y) + bottom * t.y;
}

fn sample_depth(p: vec2<f32>) -> f32 {
    let s = texels(textureDimensions(skull_depth), frame.depth_domain, p);
    return mix4(
        textureLoad(skull_depth, s.at.xy, 0), textureLoad(skull_depth, s.at.zy, 0),
        textureLoad(skull_depth, s.at.xw, 0), textureLoad(skull_depth, s.at.zw, 0), s.t).x;
}

fn sample_normal(p: vec2<f32>) -> vec3<f32> {
    let s = texels(textureDimensions(skull_normal), frame.normal_domain, p);
    return mix4(
        textureLoad(skull_normal, s.at.xy, 0), textureLoad(skull_normal, s.at.zy, 0),
        textureLoad(skull_normal, s.at.xw, 0), textureLoad(skull_normal, s.at.zw, 0), s.t).xyz;
}

// Globe radius (mm) in globe-frame direction d (gazeskin_shared::pose::globe_radius).
fn globe_radius(g: u32, d: vec3<f32>) -> f32 {
    let p = vec2<f32>(atan2(d.x, d.z), asin(clamp(d.y, -1.0, 1.0)));
    if g == 0u {
        let s = texels(textureDimensions(globe_left), frame.globe_domain, p);
        return mix4(
            textureLoad(globe_left, s.at.xy, 0), textureLoad(globe_left, s.at.zy, 0),
            textureLoad(globe_left, s.at.xw, 0), textureLoad(globe_left, s.at.zw, 0), s.t).x;
    }
    let s = texels(textureDimensions(globe_right), frame.globe_domain, p);
    return mix4(
        textureLoad(globe_right, s.at.xy, 0), textureLoad(globe_right, s.at.zy, 0),
        textureLoad(globe_right, s.at.xw, 0), textureLoad(globe_right, s.at.zw, 0), s.t).x;
}

// The smallest rotation taking direction dir_a to dir_b, applied to n (Rodrigues; gazeskin_shared::pose::transport).
fn transport(dir_a: vec3<f32>, dir_b: vec3<f32>, n: vec3<f32>) -> vec3<f32> {
    let la = length(dir_a);
    let lb = length(dir_b);
    if la == 0.0 || lb == 0.0 {
        return n;
    }
    let a = dir_a / la;
    let b = dir_b / lb;
    let k = cross(a, b);
    let c = dot(a, b);
    if c <= -0.999 {
        return n;
    }
    return n * c + cross(k, n) + k * (dot(k, n) / (1.0 + c));
}

fn has_flag(bit: u32) -> bool {
    return (frame.flags & bit) != 0u;
}

fn is_globe(role: u32) -> bool {
    return role == ROLE_LEFT_GLOBE || role == ROLE_RIGHT_GLOBE;
}

fn rotation(g: u32) -> mat3x3<f32> {
    let m = frame.globe_rot[g];
    return mat3x3<f32>(m[0].xyz, m[1].xyz, m[2].xyz);
}

// The pose of one vertex (paper section 6; gazeskin_shared::pose::PoseMesh::vertex).
fn pose(v: VertexIn) -> Posed {
    let role = v.ids.x;
    let g = v.ids.y;
    let c = frame.globe_center[g].xyz;
    let r = rotation(g);
    if is_globe(role) {
        return Posed(c + r * (v.position - c), r * v.normal);
    }
    if role == ROLE_STILL || !has_flag(FLAG_DEFORMATION) {
        return Posed(v.position, v.normal);
    }
    // One lift at u~ serves every moving role (software rasterizers run every branch of a shader).
    let u = posed_u(v);
    let s = over_globe(v, u, c, r, g);
    if role == ROLE_EXTRAPOLATED {
        let b = v.params.z;
        let rr = s.radius + (s.r_g + v.params.y - s.radius) * b;
        let rest_dir = normalize(v.position - c);
        return Posed(c + r * (s.d * rr), transport(rest_dir, r * s.d, v.normal));
    }
    let now = pushed_out(v, s, c, r);
    if role == ROLE_LASH {
        // Rides on its anchor and turns about the globe's centre as the anchor does.
        let rest = lifted(v, v.u.zw, c, mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0)), g);
        return Posed(now + transport(rest - c, now - c, v.position - rest), transport(rest - c, now - c, v.normal));
    }
    return Posed(now, transport(sample_normal(v.u.zw), sample_normal(u), v.normal));
}

// u~ = u~0 + U~ e.
fn posed_u(v: VertexIn) -> vec2<f32> {
    let e0 = frame.e[0];
    let e1 = frame.e[1];
    let e2 = frame.e[2];
    var u = v.u.xy;
    u = u + v.basis0.xy * e0.x;
    u = u + v.basis0.zw * e0.y;
    u = u + v.basis1.xy * e0.z;
    u = u + v.basis1.zw * e0.w;
    u = u + v.basis2.xy * e1.x;
    u = u + v.basis2.zw * e1.y;
    u = u + v.basis3.xy * e1.z;
    u = u + v.basis3.zw * e1.w;
    u = u + v.basis4.xy * e2.x;
    u = u + v.basis4.zw * e2.y;
    u = u + v.basis5.xy * e2.z;
    u = u + v.basis5.zw * e2.w;
    return u;
}

struct OverGlobe {
    x_s: vec3<f32>,
    radius: f32,
    d: vec3<f32>,
    r_g: f32,
};

// Lift with the skull map and the vertex's depth offset, through P^-1; seen from the globe (centre c,
// rotation r) (gazeskin_shared::pose::PoseMesh::over_globe).
fn over_globe(v: VertexIn, u: vec2<f32>, c: vec3<f32>, r: mat3x3<f32>, g: u32) -> OverGlobe {
    let depth = sample_depth(u) + v.params.x;
    let h = frame.camera_inv * vec4<f32>(u, depth, 1.0);
    let x_s = h.xyz / h.w;
    let q = transpose(r) * (x_s - c);
    let radius = length(q);
    var d = vec3<f32>(0.0, 0.0, 1.0);
    if radius > 0.0 {
        d = q / radius;
    }
    return OverGlobe(x_s, radius, d, globe_radius(g, d));
}

// A covered vertex at u: lifted, pushed out over the globe to its clearance (PoseMesh::lifted).
fn lifted(v: VertexIn, u: vec2<f32>, c: vec3<f32>, r: mat3x3<f32>, g: u32) -> vec3<f32> {
    return pushed_out(v, over_globe(v, u, c, r, g), c, r);
}

// A lifted point pushed out over the globe to the vertex's clearance.
fn pushed_out(v: VertexIn, s: OverGlobe, c: vec3<f32>, r: mat3x3<f32>) -> vec3<f32> {
    let reach = s.r_g + v.params.y;
    if s.radius < reach {
        return c + r * (s.d * reach);
    }
    return s.x_s;
}

struct SurfaceOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) world: vec3<f32>,
    @location(1) normal: vec3<f32>,
    @location(2) uv: vec2<f32>,
    @location(3) @interpolate(flat) role: u32,
    // The vertex's rest position (head frame, mm): where the wrinkles sit on the skin.
    @location(4) rest: vec3<f32>,
};

@vertex
fn vs_main(v: VertexIn) -> SurfaceOut {
    let p = pose(v);
    var out: SurfaceOut;
    out.clip = frame.view_proj * vec4<f32>(p.position, 1.0);
    out.world = p.position;
    out.normal = p.normal;
    out.uv = v.uv;
    out.role = v.ids.x;
    out.rest = v.position;
    return out;
}

// ---- Materials ----------------------------------------------------------------------------------------------

const TAU: f32 = 6.2831853;
// Refractive index of the cornea and aqueous humour (Gullstrand's schematic eye: 1.376 and 1.336; one index
// for both here).
const CORNEA_IOR: f32 = 1.376;
// Depth of the iris plane behind the limbus plane (mm): with the corneal apex 2.6 mm above the limbus plane,
// an anterior chamber of about 3 mm.
const IRIS_BEHIND_LIMBUS_MM: f32 = 0.45;

fn hash2(p: vec2<f32>) -> f32 {
    return fract(sin(dot(p, vec2<f32>(127.1, 311.7))) * 43758.5453);
}

// Value noise in [0, 1], smooth between integer lattice points.
fn value_noise(p: vec2<f32>) -> f32 {
    let i = floor(p);
    let f = fract(p);
    let w = f * f * (3.0 - 2.0 * f);
    let a = hash2(i);
    let b = hash2(i + vec2<f32>(1.0, 0.0));
    let c = hash2(i + vec2<f32>(0.0, 1.0));
    let d = hash2(i + vec2<f32>(1.0, 1.0));
    return mix(mix(a, b, w.x), mix(c, d, w.x), w.y);
}

// Iris albedo at radius `rho` (over the limbus radius) and angle `phi` with a pupil of radius `pupil` (over
// the limbus radius): radial fibres, crypts in the ciliary zone, a wavy collarette around an amber pupillary
// zone, a dark limbal ring and pupillary ruff. The pattern stretches with the pupil as a real iris does.
fn iris_albedo(rho: f32, phi: f32, pupil: f32) -> vec3<f32> {
    let r = clamp((rho - pupil) / max(1.0 - pupil, 1e-3), 0.0, 1.0);
    // Periodic in phi: the lattice wraps after an integer number of cells.
    let a = (phi / TAU + 0.5);
    let fibres = 0.6 * value_noise(vec2<f32>(a * 160.0, r * 2.5)) + 0.4 * value_noise(vec2<f32>(a * 410.0, r * 5.0 + 7.0));
    let crypt_field = value_noise(vec2<f32>(a * 36.0, r * 5.0 + 3.1));
    let crypts = 0.6 * smoothstep(0.72, 0.88, crypt_field) * smoothstep(0.28, 0.4, r) * (1.0 - smoothstep(0.72, 0.86, r));
    let wave = 0.26 + 0.03 * sin(phi * 11.0) + 0.03 * (value_noise(vec2<f32>(a * 24.0, 0.5)) - 0.5);
    let collarette = exp(-pow((r - wave) / 0.045, 2.0));
    var c = mix(vec3<f32>(0.16, 0.27, 0.37), vec3<f32>(0.36, 0.48, 0.55), fibres);
    let pupillary = mix(c, vec3<f32>(0.22, 0.16, 0.08), 0.5) * (0.7 + 0.5 * fibres);
    c = mix(pupillary, c, smoothstep(wave - 0.06, wave + 0.12, r));
    c = c + collarette * vec3<f32>(0.04, 0.035, 0.02);
    c = c * (1.0 - 0.6 * crypts);
    c = c * mix(1.0, 0.22, smoothstep(0.8, 1.0, r));
    c = c * mix(0.4, 1.0, smoothstep(0.0, 0.07, r));
    return select(c, vec3<f32>(0.008, 0.008, 0.01), rho < pupil);
}

// Sclera albedo in globe-frame direction `d`: off-white, pinker and veined toward the corners.
fn sclera_albedo(d: vec3<f32>) -> vec3<f32> {
    let theta = acos(clamp(d.z, -1.0, 1.0));
    let phi = atan2(d.y, d.x);
    let limbus = frame.limbus_angle_radians;
    let horizontal = abs(d.x) / max(sqrt(d.x * d.x + d.y * d.y), 1e-3);
    let toward_corner = smoothstep(limbus + 0.1, limbus + 0.9, theta) * (0.35 + 0.65 * horizontal);
    let base = mix(vec3<f32>(0.70, 0.67, 0.63), vec3<f32>(0.68, 0.48, 0.44), 0.55 * toward_corner);
    let a = phi / TAU + 0.5;
    let field = value_noise(vec2<f32>(a * 14.0, theta * 9.0)) + 0.5 * value_noise(vec2<f32>(a * 38.0, theta * 22.0));
    let vein = 1.0 - smoothstep(0.0, 0.05, abs(field / 1.5 - 0.5));
    return mix(base, vec3<f32>(0.62, 0.16, 0.13), 0.55 * vein * toward_corner);
}

fn schlick(f0: f32, cos_theta: f32) -> f32 {
    return f0 + (1.0 - f0) * pow(1.0 - clamp(cos_theta, 0.0, 1.0), 5.0);
}

// Diffuse light at normal `n` with wrap `wrap` (light bleeding past the terminator), ambient included.
fn diffuse(n: vec3<f32>, wrap: f32) -> f32 {
    let key = normalize(frame.key_light.xyz);
    let fill = normalize(frame.fill_light.xyz);
    let k = max((dot(n, key) + wrap) / (1.0 + wrap), 0.0) * frame.key_light.w;
    let f = max((dot(n, fill) + wrap) / (1.0 + wrap), 0.0) * frame.fill_light.w;
    return 0.12 + k + f;
}

// Blinn-Phong highlight of the key light at normal `n` seen along `view`.
fn highlight(n: vec3<f32>, view: vec3<f32>, shininess: f32) -> f32 {
    let h = normalize(normalize(frame.key_light.xyz) + view);
    return pow(max(dot(n, h), 0.0), shininess) * frame.key_light.w;
}

fn lid_sample(row: u32, j: u32) -> f32 {
    let v = frame.lid_lat[row + j / 4u];
    return v[j % 4u];
}

// Latitude (x) of lid `side` (0 upper, 1 lower) of eye `g` at longitude `lon`, clamped to the lid's ends;
// y is 1 where the lid is known, else 0 (gazeskin_shared::lid_lines).
fn lid_latitude(g: u32, side: u32, lon: f32) -> vec2<f32> {
    let span = frame.lid_span[g];
    let lo = select(span.x, span.z, side == 1u);
    let hi = select(span.y, span.w, side == 1u);
    if hi <= lo {
        return vec2<f32>(0.0, 0.0);
    }
    let f = clamp((lon - lo) / (hi - lo), 0.0, 1.0) * 7.0;
    let j = min(u32(floor(f)), 6u);
    let row = 4u * g + 2u * side;
    return vec2<f32>(mix(lid_sample(row, j), lid_sample(row, j + 1u), f - f32(j)), 1.0);
}

struct LidLight {
    // What the lids leave of the diffuse light (their shadow on the globe).
    shade: f32,
    // 1 on the tear meniscus along the lower lid, 0 elsewhere.
    wet: f32,
};

// The lids' shadow and tear line at globe-frame direction `d` of eye `g`: darker under the upper lid (the
// lashes and lid shade the top of the eye), a little over the lower lid and toward the corners.
fn lid_light(g: u32, d: vec3<f32>) -> LidLight {
    let lon = atan2(d.x, d.z);
    let lat = asin(clamp(d.y, -1.0, 1.0));
    let upper = lid_latitude(g, 0u, lon);
    let lower = lid_latitude(g, 1u, lon);
    var shade = 1.0;
    var wet = 0.0;
    if upper.y > 0.5 {
        shade = shade * (1.0 - 0.45 * (1.0 - smoothstep(0.0, 0.22, upper.x - lat)));
    }
    if lower.y > 0.5 {
        let above = lat - lower.x;
        shade = shade * (1.0 - 0.3 * (1.0 - smoothstep(0.0, 0.12, above)));
        wet = (1.0 - smoothstep(0.015, 0.05, above)) * smoothstep(-0.03, 0.0, above);
    }
    let span = frame.lid_span[g];
    if span.y > span.x {
        let to_end = min(lon - span.x, span.y - lon);
        shade = shade * mix(0.8, 1.0, smoothstep(0.0, 0.15, to_end));
    }
    return LidLight(shade, wet);
}

// The eye at a point of globe `g` (world position and normal): the cornea as a transparent layer over the
// iris, refracting the view ray (so the iris shifts with the view) with a wet highlight and a Fresnel
// reflection of the sky; the sclera outside the limbus, veined and wet; blended across the limbus.
fn eye_shade(g: u32, world: vec3<f32>, n_world: vec3<f32>, view: vec3<f32>) -> vec3<f32> {
    let r = rotation(g);
    let to_globe = transpose(r);
    let q = to_globe * (world - frame.globe_center[g].xyz);
    let v = to_globe * view;
    let shape = frame.globe_shape[g];
    let d = normalize(q);
    let theta = acos(clamp(d.z, -1.0, 1.0));
    // Cornea: refract into the anterior chamber, meet the iris plane.
    let nc = normalize(q - vec3<f32>(0.0, 0.0, shape.w));
    let t = refract(-v, nc, 1.0 / CORNEA_IOR);
    let limbus_z = sqrt(max(shape.x * shape.x - shape.z * shape.z, 0.0));
    let z_iris = limbus_z - IRIS_BEHIND_LIMBUS_MM;
    let travel = (z_iris - q.z) / min(t.z, -1e-3);
    let hit = q + t * max(travel, 0.0);
    let rho = length(hit.xy) / shape.z;
    let pupil = clamp(0.5 * frame.pupil_mm / shape.z, 0.05, 0.9);
    let iris = iris_albedo(min(rho, 1.0), atan2(hit.y, hit.x), pupil);
    // The iris is lit through the cornea: light on a plane facing +Z of the globe, dimmed toward its rim.
    let lids = lid_light(g, d);
    let iris_lit = iris * diffuse(r * vec3<f32>(0.0, 0.0, 1.0), 0.2) * (1.0 - 0.5 * smoothstep(0.9, 1.05, rho)) * lids.shade;
    let n_cornea = normalize(r * nc);
    let fresnel = schlick(0.025, dot(n_cornea, view));
    let sky = vec3<f32>(0.10, 0.11, 0.13);
    let cornea = iris_lit * (1.0 - fresnel) + sky * fresnel + vec3<f32>(1.6 * highlight(n_cornea, view, 900.0));
    // Sclera.
    let n = normalize(n_world);
    let sclera = sclera_albedo(d) * diffuse(n, 0.1) * lids.shade
        + vec3<f32>(0.12 * schlick(0.025, dot(n, view)) + 0.25 * highlight(n, view, 180.0));
    let limbus = frame.limbus_angle_radians;
    let eye = mix(cornea, sclera, smoothstep(limbus - 0.02, limbus + 0.03, theta));
    // The meniscus is a concave strip of tear fluid: a bright line from a normal tilted up and out.
    let meniscus = normalize(n + r * vec3<f32>(0.0, 0.6, 0.3));
    return eye * (1.0 - 0.3 * lids.wet) + lids.wet * vec3<f32>(0.04 + 1.2 * highlight(meniscus, view, 60.0));
}

// The flat colour of a part in the roles render: skin red, globes and what rides on them green, lashes blue,
// anything else white (client/src/roles.rs reads these back).
fn role_color(role: u32) -> vec3<f32> {
    if role == ROLE_STILL || role == ROLE_COVERED || role == ROLE_EXTRAPOLATED {
        return vec3<f32>(1.0, 0.0, 0.0);
    }
    if is_globe(role) {
        return vec3<f32>(0.0, 1.0, 0.0);
    }
    if role == ROLE_LASH {
        return vec3<f32>(0.0, 0.0, 1.0);
    }
    return vec3<f32>(1.0, 1.0, 1.0);
}

// How far from a globe's sclera (mm) a back face is still the moist inside of a lid.
const CONJUNCTIVA_REACH_MM: f32 = 2.0;

// The surface pass's targets: light that does not scatter, and the skin's diffuse light with
// SSS_SCALE_MM / distance (mm) in alpha, 0 off the skin (shaders/sss.wgsl `SCALE_MM`, keep in sync).
struct SurfaceTargets {
    @location(0) light: vec4<f32>,
    @location(1) diffuse: vec4<f32>,
};

const SSS_SCALE_MM: f32 = 64.0;

// Light that does not scatter.
fn unscattered(c: vec3<f32>, alpha: f32) -> SurfaceTargets {
    return SurfaceTargets(vec4<f32>(c, alpha), vec4<f32>(0.0));
}

// The slope of a crease of `depth_mm`, `width_mm` wide, at signed distance `d_mm` from its line (a Gaussian
// valley's derivative along the distance): times the distance's gradient, the crease's gradient.
fn crease_slope(d_mm: f32, width_mm: f32, depth_mm: f32) -> f32 {
    let w2 = width_mm * width_mm;
    return depth_mm * 2.0 * d_mm / w2 * exp(-(d_mm * d_mm) / w2);
}

// The gradient (d/dx, d/dy, mm per mm) of the wrinkles' height at rest position `p` (head frame, mm), one
// evaluation, analytic: creases placed by the globes' centres and weighted by the action units that fold the
// skin there: horizontal forehead lines (AU1 in the middle, AU2 over the outer brows), vertical and one
// horizontal line at the glabella (AU4), crow's feet fanning from the outer corners and arcs under the lower
// lids (AU44 squint, and AU43 more weakly). The weights change over centimetres, so their own gradient is
// left out.
fn wrinkle_gradient(p: vec3<f32>) -> vec2<f32> {
    let c0 = frame.globe_center[0].xyz;
    let c1 = frame.globe_center[1].xyz;
    let mid = 0.5 * (c0 + c1);
    let sep = max(distance(c0, c1), 20.0);
    let au_a = frame.action_units[0];
    let au_b = frame.action_units[1];
    let dx = p.x - mid.x;
    let ax = abs(dx) / sep;
    let sx = select(-1.0, 1.0, dx >= 0.0);
    let up = (p.y - mid.y) / sep;
    var g = vec2<f32>(0.0);
    // Forehead: four lines over the brows, arching up at the sides, wavy.
    let inner = au_a.x * (1.0 - smoothstep(0.3, 0.7, ax));
    let outer = au_a.y * smoothstep(0.15, 0.5, ax);
    let forehead = max(inner, outer) * (1.0 - smoothstep(0.8, 1.0, ax));
    // Branches on the action units (uniform) and on where the point is (coherent over the screen): a
    // software rasterizer skips what no pixel of a block needs.
    if forehead > 0.0 && up > 0.45 {
        let wobble = 1.2 * (value_noise(vec2<f32>(p.x * 0.08, 0.0)) - 0.5);
        for (var k = 0; k < 4; k = k + 1) {
            let y = mid.y + 0.55 * sep + f32(k) * 0.13 * sep + 0.08 * sep * ax * ax;
            let d = p.y - y + wobble * (1.0 - 0.3 * f32(k));
            g = g + crease_slope(d, 0.9, 0.28 * forehead) * vec2<f32>(-0.16 * ax * sx, 1.0);
        }
    }
    // Glabella: two vertical lines between the brows' heads, converging downward and fading out at both ends
    // (about 15 mm long), and the procerus's shallower line across the nose's root, fading out sideways
    // before it meets them (drawn to their full width, it read as a seam).
    let glabella = au_a.z * smoothstep(0.02, 0.12, up) * (1.0 - smoothstep(0.22, 0.36, up));
    if au_a.z > 0.0 && ax < 0.2 {
        let vertical = abs(dx) - (0.055 * sep + 0.06 * (p.y - mid.y));
        g = g + crease_slope(vertical, 0.8, 0.3 * glabella) * vec2<f32>(sx, -0.06);
        let across = au_a.z * (1.0 - smoothstep(0.02, 0.07, ax));
        g = g + crease_slope(p.y - (mid.y + 0.08 * sep), 0.7, 0.12 * across) * vec2<f32>(0.0, 1.0);
    }
    // Around each eye: crow's feet and the lower lid's arcs.
    let squint = clamp(au_b.y + 0.35 * au_b.x, 0.0, 1.0);
    if squint <= 0.0 || abs(up) > 0.5 || ax < 0.2 {
        return g;
    }
    for (var e = 0; e < 2; e = e + 1) {
        let c = frame.globe_center[e].xyz;
        let side = select(-1.0, 1.0, c.x > mid.x);
        if dx * side < 0.0 {
            continue;
        }
        let o = vec2<f32>(c.x + side * 0.28 * sep, c.y - 0.02 * sep);
        let q = vec2<f32>((p.x - o.x) * side, p.y - o.y);
        let r = max(length(q), 1e-3);
        let theta = atan2(q.y, max(q.x, 1e-3));
        let fan = squint * smoothstep(0.06 * sep, 0.12 * sep, r) * select(0.0, 1.0, q.x > 0.0);
        let waver = 0.06 * (value_noise(vec2<f32>(r * 0.35, f32(e) * 3.0)) - 0.5);
        for (var k = 0; k < 4; k = k + 1) {
            let hk = hash2(vec2<f32>(f32(k), f32(e)));
            // Each line curves a little, wavers and ends at its own length.
            let bend = 0.002 * (f32(k) - 1.5);
            let line = -0.6 + 0.37 * f32(k) + 0.12 * (hk - 0.5) + bend * r + waver;
            let end = (0.22 + 0.1 * hk) * sep;
            let along = 1.0 - smoothstep(end - 0.06 * sep, end, r);
            // d = r (theta - line(r)): its gradient over q.
            let dq = (theta - line - bend * r) * q / r + vec2<f32>(-q.y, q.x) / r;
            g = g + crease_slope(r * (theta - line), 0.75, 0.2 * fan * along) * vec2<f32>(dq.x * side, dq.y);
        }
        let below = vec2<f32>(p.x - c.x, p.y - (c.y + 0.05 * sep));
        let lb = max(length(below), 1e-3);
        let arc = squint * smoothstep(0.1, 0.16, -(p.y - c.y) / sep) * (1.0 - smoothstep(0.18, 0.24, abs(p.x - c.x) / sep));
        for (var k = 0; k < 2; k = k + 1) {
            g = g + crease_slope(lb - (0.27 + 0.06 * f32(k)) * sep, 0.6, 0.2 * arc) * below / lb;
        }
    }
    return g;
}

// The skin's normal `n` bent by the wrinkles at rest position `p` (their gradient over the rest frame's x and
// y, the face's plane).
fn wrinkled(n: vec3<f32>, p: vec3<f32>) -> vec3<f32> {
    if !WRINKLES {
        return n;
    }
    let g = vec3<f32>(wrinkle_gradient(p), 0.0);
    return normalize(n - (g - dot(g, n) * n));
}

const PI: f32 = 3.14159265;

// GGX (Trowbridge-Reitz) distribution at cos(normal, half vector) `nh`, roughness alpha `a`.
fn ggx(nh: f32, a: f32) -> f32 {
    let a2 = a * a;
    let d = nh * nh * (a2 - 1.0) + 1.0;
    return a2 / (PI * d * d);
}

// The skin's specular light from one light (direction `l`, intensity `intensity`): two GGX lobes (roughness
// 0.75 and 1.3 times `rough`, mixed 85:15, as Unreal's dual-lobe skin), Schlick's Fresnel on F0 `f0` and a
// Smith-Schlick visibility term.
fn skin_lobes(n: vec3<f32>, v: vec3<f32>, l: vec3<f32>, intensity: f32, rough: f32, f0: f32) -> f32 {
    let h = normalize(l + v);
    let nl = max(dot(n, l), 0.0);
    let nv = max(dot(n, v), 1e-3);
    let nh = max(dot(n, h), 0.0);
    let a0 = max(rough * 0.75, 0.05);
    let a1 = min(rough * 1.3, 1.0);
    let d = mix(ggx(nh, a0 * a0), ggx(nh, a1 * a1), 0.15);
    let k = 0.5 * a0;
    let vis = 0.25 / ((nl * (1.0 - k) + k) * (nv * (1.0 - k) + k));
    return d * vis * schlick(f0, dot(v, h)) * nl * PI * intensity;
}

// Roughness of the skin at rest position `p`, world position `world`, over `base` (the detail map's, or
// else oilier (smoother) on the forehead and the nose, drier elsewhere): wet along the lid margins where they
// lie on a globe.
fn skin_roughness(p: vec3<f32>, world: vec3<f32>, base: f32) -> f32 {
    let c0 = frame.globe_center[0].xyz;
    let c1 = frame.globe_center[1].xyz;
    var rough = base;
    if !has_flag(FLAG_DETAIL) {
        let mid = 0.5 * (c0 + c1);
        let sep = max(distance(c0, c1), 20.0);
        let q = (p - mid) / sep;
        let nose = (1.0 - smoothstep(0.12, 0.22, abs(q.x))) * smoothstep(0.0, 0.25, -q.y) * (1.0 - smoothstep(0.9, 1.1, -q.y));
        let forehead = smoothstep(0.5, 0.75, q.y) * (1.0 - smoothstep(0.7, 1.0, abs(q.x)));
        rough = mix(0.68, 0.52, max(nose, forehead));
    }
    let off_globe = min(distance(world, c0) - frame.globe_shape[0].x, distance(world, c1) - frame.globe_shape[1].x);
    let wet = 1.0 - smoothstep(0.05, 0.4, off_globe);
    return mix(rough, 0.2, wet);
}

// The skin detail at a fragment: the map's texel and the pores' height gradient over the screen (mm per
// pixel along x and y), from the map's differences in texture space carried to the screen by the UVs'
// derivatives. Called in uniform control flow (derivatives).
struct Detail {
    texel: vec4<f32>,
    dh: vec2<f32>,
}

fn skin_detail_at(uv: vec2<f32>) -> Detail {
    let size = vec2<f32>(textureDimensions(skin_detail, 0));
    let step = 1.0 / size;
    let h0 = textureSample(skin_detail, albedo_sampler, uv);
    let hu = textureSample(skin_detail, albedo_sampler, uv + vec2<f32>(step.x, 0.0)).r;
    let hv = textureSample(skin_detail, albedo_sampler, uv + vec2<f32>(0.0, step.y)).r;
    // The map's change per unit of texture coordinate, scaled to mm of height.
    let grad = vec2<f32>(hu - h0.r, hv - h0.r) / step * PORE_DEPTH_MM;
    let duv_x = dpdx(uv);
    let duv_y = dpdy(uv);
    return Detail(h0, vec2<f32>(dot(grad, duv_x), dot(grad, duv_y)));
}

// Normal `n` bumped by a height whose screen derivatives are `dh` at a surface whose screen derivatives are
// `dpx`, `dpy` (Mikkelsen 2010, "Bump mapping unparametrized surfaces on the GPU").
fn bumped(n: vec3<f32>, dpx: vec3<f32>, dpy: vec3<f32>, dh: vec2<f32>) -> vec3<f32> {
    let r1 = cross(dpy, n);
    let r2 = cross(n, dpx);
    let det = dot(dpx, r1);
    if abs(det) < 1e-12 {
        return n;
    }
    let grad = sign(det) * (dh.x * r1 + dh.y * r2);
    return normalize(abs(det) * n - grad);
}

// The skin's light at a point, split into what scatters under the surface (diffuse, albedo included) and
// what the surface reflects (specular). Seen from behind within CONJUNCTIVA_REACH_MM of a globe (the inside
// of a lid, the socket past the globe) it is moist pink conjunctiva instead of unlit darkness; it does not
// scatter.
fn skin_shade(in: SurfaceOut, front: bool, view: vec3<f32>) -> SurfaceTargets {
    var base = vec3<f32>(0.72, 0.52, 0.43);
    // Mesh UVs follow the OBJ convention (v up); texture rows start at the top.
    let uv = vec2<f32>(in.uv.x, 1.0 - in.uv.y);
    if has_flag(FLAG_ALBEDO) {
        base = textureSample(albedo, albedo_sampler, uv).rgb;
    }
    // Sampled here, before any branch that depends on the fragment: the bump needs derivatives.
    var detail = Detail(vec4<f32>(0.5, 0.62, 1.0, 1.0), vec2<f32>(0.0));
    var dpx = vec3<f32>(0.0);
    var dpy = vec3<f32>(0.0);
    if has_flag(FLAG_DETAIL) {
        detail = skin_detail_at(uv);
        dpx = dpdx(in.world);
        dpy = dpdy(in.world);
    }
    var n = normalize(in.normal);
    if !front {
        n = -n;
        // Conjunctiva only where a lid lies on its globe; other back faces (a card standing off the face, the
        // inside of the head) are skin lit from their other side.
        let off_left = distance(in.world, frame.globe_center[0].xyz) - frame.globe_shape[0].x;
        let off_right = distance(in.world, frame.globe_center[1].xyz) - frame.globe_shape[1].x;
        if min(off_left, off_right) < CONJUNCTIVA_REACH_MM {
            return unscattered(vec3<f32>(0.40, 0.13, 0.12) * diffuse(n, 0.5) + vec3<f32>(0.25 * highlight(n, view, 120.0)), 1.0);
        }
    }
    n = wrinkled(n, in.rest);
    var strength = 1.0;
    if has_flag(FLAG_DETAIL) {
        n = bumped(n, dpx, dpy, detail.dh);
        strength = detail.texel.b;
    }
    let rough = skin_roughness(in.rest, in.world, detail.texel.g);
    let spec = strength * (skin_lobes(n, view, normalize(frame.key_light.xyz), frame.key_light.w, rough, 0.028)
        + skin_lobes(n, view, normalize(frame.fill_light.xyz), frame.fill_light.w, rough, 0.028)
        + 0.05 * schlick(0.028, dot(n, view)));
    let d = base * diffuse(n, 0.15);
    return SurfaceTargets(vec4<f32>(vec3<f32>(spec), 1.0), vec4<f32>(d, SSS_SCALE_MM / max(distance(frame.eye_pos.xyz, in.world), 1.0)));
}

// Skin and everything else that is neither globe nor lash.
@fragment
fn fs_main(in: SurfaceOut, @builtin(front_facing) front: bool) -> SurfaceTargets {
    if has_flag(FLAG_ROLES) {
        return unscattered(role_color(in.role), 1.0);
    }
    return skin_shade(in, front, normalize(frame.eye_pos.xyz - in.world));
}

// The globes: a pass of their own, so skin fragments never carry the eye material (software rasterizers run
// both sides of a branch).
@fragment
fn fs_eye(in: SurfaceOut) -> SurfaceTargets {
    if has_flag(FLAG_ROLES) {
        return unscattered(role_color(in.role), 1.0);
    }
    let g = select(1u, 0u, in.role == ROLE_LEFT_GLOBE);
    return unscattered(eye_shade(g, in.world, in.normal, normalize(frame.eye_pos.xyz - in.world)), 1.0);
}

// Coverage of lash strands at card coordinates `card` (x: strands along the margin, one unit apart; y: 0 at
// the root, 1 at the card's tip), `px` the card's x change per pixel: each strand leans and sways by its own
// hash, tapers toward a tip at its own length, and covers no more of a pixel than its width does.
fn lash_coverage(card: vec2<f32>, px: f32) -> f32 {
    let t = card.y;
    let i0 = floor(card.x);
    var cover = 0.0;
    for (var k = -1; k <= 1; k = k + 1) {
        let i = i0 + f32(k);
        let h = vec3<f32>(hash2(vec2<f32>(i, 1.0)), hash2(vec2<f32>(i, 2.0)), hash2(vec2<f32>(i, 3.0)));
        let tip = 0.62 + 0.38 * h.x;
        // Strands gather toward their clump's centre (every fourth strand) as they leave the root.
        let clump = floor(i / 4.0) * 4.0 + 2.0;
        let own = i + 0.5 + (h.y - 0.5) * 0.6;
        let centre = mix(own, clump, 0.45 * smoothstep(0.1, 0.8, t)) + (h.z - 0.5) * 1.2 * t * t;
        let half = mix(0.3, 0.05, clamp(t / tip, 0.0, 1.0));
        let dist = abs(card.x - centre);
        let edge = clamp((half - dist) / px + 0.5, 0.0, 1.0) * min(1.0, 2.0 * half / px);
        let along = 1.0 - smoothstep(tip - 0.1, tip, t);
        cover = max(cover, edge * along);
    }
    return cover;
}

// Eyelashes: dark strands with a hair highlight along them (Kajiya-Kay), coverage as alpha.
// With one sample per pixel (FLAG_CUTOUT, and the roles render) a pixel keeps the strand where its coverage
// beats a fixed per-pixel threshold (ordered dithering), so thin strands keep their share of pixels.
@fragment
fn fs_lash(in: SurfaceOut) -> SurfaceTargets {
    // Derivatives first, in uniform control flow.
    let px = max(fwidth(in.uv.x), 1e-4);
    let along = dpdx(in.world) * dpdy(in.uv.x) - dpdy(in.world) * dpdx(in.uv.x);
    let cover = lash_coverage(in.uv, px);
    if has_flag(FLAG_ROLES) || has_flag(FLAG_CUTOUT) {
        if cover <= hash2(floor(in.clip.xy)) {
            discard;
        }
    }
    if has_flag(FLAG_ROLES) {
        return unscattered(role_color(in.role), 1.0);
    }
    let view = normalize(frame.eye_pos.xyz - in.world);
    let tangent = normalize(along + vec3<f32>(0.0, 1e-6, 0.0));
    let h = normalize(normalize(frame.key_light.xyz) + view);
    let th = dot(tangent, h);
    let sheen = pow(sqrt(max(1.0 - th * th, 0.0)), 300.0) * frame.key_light.w;
    let base = vec3<f32>(0.018, 0.014, 0.012);
    let color = base * diffuse(normalize(in.normal), 0.6) + vec3<f32>(0.05 * sheen);
    return unscattered(color, cover);
}

struct CaptureOut {
    @builtin(position) clip: vec4<f32>,
    @location(0) @interpolate(flat) position: vec3<f32>,
    @location(1) @interpolate(flat) normal: vec3<f32>,
};

// One texel per vertex: vertex i lands on texel (i mod width, i / width) of the capture targets.
@vertex
fn vs_capture(v: VertexIn) -> CaptureOut {
    let p = pose(v);
    let size = frame.capture_size.xy;
    let width = u32(size.x);
    let texel = vec2<f32>(f32(v.index % width) + 0.5, f32(v.index / width) + 0.5);
    var out: CaptureOut;
    out.clip = vec4<f32>(texel.x / size.x * 2.0 - 1.0, 1.0 - texel.y / size.y * 2.0, 0.5, 1.0);
    out.position = p.position;
    out.normal = p.normal;
    return out;
}

struct CaptureTargets {
    @location(0) position: vec4<f32>,
    @location(1) normal: vec4<f32>,
};

@fragment
fn fs_capture(in: CaptureOut) -> CaptureTargets {
    return CaptureTargets(vec4<f32>(in.position, 1.0), vec4<f32>(in.normal, 0.0));
}
