// skin.wgsl: the eye-region pose and the lit surface pass (paper section 6).
//
// Contract
// - Inputs per vertex (client/src/gpu.rs `GpuVertex`): rest position and normal in the head frame (mm), UV,
//   u~0 and u~ at rest (modeling-camera plane), delta (depth offset, mm), kappa/o (globe clearance, mm), b
//   (blend), role and globe index, and the vertex's row of U~ as four vec4 (eight (x, y) pairs).
// - Per frame (`Frame`, `GpuFrame` in client/src/gpu.rs, keep in sync): e = W g (computed on the CPU), the
//   globe rotations (Fick) and centres, P^-1, the view-projection, the lights, the texture domains.
// - Textures: skull depth (r32float, mm of modeling-camera depth over u), skull normal (rgba32float, unit
//   normal xyz), globe depth left/right (r32float, radius in mm over Fick longitude/latitude), albedo
//   (rgba8unorm-srgb). Data textures are read with textureLoad and filtered by hand (`bilinear`), the same
//   arithmetic as the CPU reference `gazeskin_shared::pose`, so positions agree to float rounding.
// - Colour: lighting in linear RGB; the render target is an sRGB format (or an sRGB view), which encodes.
// - Passes: `vs_main`/`fs_main` draw the lit surface; `vs_capture`/`fs_capture` write each vertex's posed
//   position and normal into two rgba32float targets, one texel per vertex (parity tests, readback).
//   Subsurface scattering and wrinkle maps are later passes that read the surface pass's outputs.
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

struct Frame {
    view_proj: mat4x4<f32>,
    camera_inv: mat4x4<f32>,
    globe_rot: array<mat4x4<f32>, 2>,
    // xyz: centre of rotation (mm); w: unused.
    globe_center: array<vec4<f32>, 2>,
    // e_0..e_7.
    e: array<vec4<f32>, 2>,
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
    pad0: u32,
    pad1: u32,
    // xy: width and height (texels) of the capture targets; zw: unused.
    capture_size: vec4<f32>,
};

@group(0) @binding(0) var<uniform> frame: Frame;
@group(0) @binding(1) var skull_depth: texture_2d<f32>;
@group(0) @binding(2) var skull_normal: texture_2d<f32>;
@group(0) @binding(3) var globe_left: texture_2d<f32>;
@group(0) @binding(4) var globe_right: texture_2d<f32>;
@group(0) @binding(5) var albedo: texture_2d<f32>;
@group(0) @binding(6) var albedo_sampler: sampler;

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
    let u = posed_u(v);
    if role == ROLE_LASH {
        let now = lifted(v, u, c, r, g);
        let rest = lifted(v, v.u.zw, c, mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0)), g);
        return Posed(v.position + (now - rest), v.normal);
    }
    if role == ROLE_EXTRAPOLATED {
        let s = over_globe(v, u, c, r, g);
        let b = v.params.z;
        let rr = s.radius + (s.r_g + v.params.y - s.radius) * b;
        let rest_dir = normalize(v.position - c);
        return Posed(c + r * (s.d * rr), transport(rest_dir, r * s.d, v.normal));
    }
    return Posed(lifted(v, u, c, r, g), transport(sample_normal(v.u.zw), sample_normal(u), v.normal));
}

// u~ = u~0 + U~ e.
fn posed_u(v: VertexIn) -> vec2<f32> {
    let e0 = frame.e[0];
    let e1 = frame.e[1];
    var u = v.u.xy;
    u = u + v.basis0.xy * e0.x;
    u = u + v.basis0.zw * e0.y;
    u = u + v.basis1.xy * e0.z;
    u = u + v.basis1.zw * e0.w;
    u = u + v.basis2.xy * e1.x;
    u = u + v.basis2.zw * e1.y;
    u = u + v.basis3.xy * e1.z;
    u = u + v.basis3.zw * e1.w;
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
    let s = over_globe(v, u, c, r, g);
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
    // Globe-frame direction of the vertex at rest (for procedural eyes).
    @location(3) globe_dir: vec3<f32>,
    @location(4) @interpolate(flat) role: u32,
};

@vertex
fn vs_main(v: VertexIn) -> SurfaceOut {
    let p = pose(v);
    var out: SurfaceOut;
    out.clip = frame.view_proj * vec4<f32>(p.position, 1.0);
    out.world = p.position;
    out.normal = p.normal;
    out.uv = v.uv;
    out.globe_dir = normalize(v.position - frame.globe_center[v.ids.y].xyz);
    out.role = v.ids.x;
    return out;
}

// A procedural eye for targets without an albedo (sclera, iris, pupil around the optical axis +Z).
fn eye_color(d: vec3<f32>) -> vec3<f32> {
    let angle = acos(clamp(d.z, -1.0, 1.0));
    let limbus = frame.limbus_angle_radians;
    let pupil = limbus * 0.42;
    let sclera = vec3<f32>(0.82, 0.78, 0.74);
    let fibres = 0.5 + 0.5 * sin(atan2(d.y, d.x) * 40.0);
    let iris = mix(vec3<f32>(0.10, 0.16, 0.24), vec3<f32>(0.28, 0.38, 0.46), fibres * (angle / limbus));
    let ring = smoothstep(limbus * 0.92, limbus, angle);
    var col = mix(iris, vec3<f32>(0.05, 0.06, 0.07), ring);
    col = select(col, vec3<f32>(0.01, 0.01, 0.012), angle < pupil);
    return select(col, sclera, angle > limbus);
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

@fragment
fn fs_main(in: SurfaceOut) -> @location(0) vec4<f32> {
    if has_flag(FLAG_ROLES) {
        return vec4<f32>(role_color(in.role), 1.0);
    }
    let n = normalize(in.normal);
    let view = normalize(frame.eye_pos.xyz - in.world);
    let globe = is_globe(in.role);
    let has_albedo = has_flag(FLAG_ALBEDO);
    var base = vec3<f32>(0.72, 0.52, 0.43);
    if has_albedo {
        // Mesh UVs follow the OBJ convention (v up); texture rows start at the top.
        base = textureSample(albedo, albedo_sampler, vec2<f32>(in.uv.x, 1.0 - in.uv.y)).rgb;
    }
    if globe && !has_albedo {
        base = eye_color(in.globe_dir);
    }
    if in.role == ROLE_LASH && !has_albedo {
        base = vec3<f32>(0.035, 0.028, 0.024);
    }
    let key = normalize(frame.key_light.xyz);
    let fill = normalize(frame.fill_light.xyz);
    // Wrapped diffuse on skin (light bleeding past the terminator, a cheap stand-in until the SSS pass).
    let wrap = select(0.35, 0.0, globe);
    let diffuse_key = max((dot(n, key) + wrap) / (1.0 + wrap), 0.0) * frame.key_light.w;
    let diffuse_fill = max((dot(n, fill) + wrap) / (1.0 + wrap), 0.0) * frame.fill_light.w;
    let ambient = 0.12;
    // Blinn-Phong: broad and weak on skin, tight and bright on the wet cornea and sclera.
    let half_key = normalize(key + view);
    let shininess = select(24.0, 400.0, globe);
    let strength = select(0.06, 0.9, globe);
    let spec = pow(max(dot(n, half_key), 0.0), shininess) * strength * frame.key_light.w;
    let color = base * (ambient + diffuse_key + diffuse_fill) + vec3<f32>(spec);
    return vec4<f32>(color, 1.0);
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
