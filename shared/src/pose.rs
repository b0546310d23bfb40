//! The pose of a target at a gaze vector g (paper section 6): 3D positions and normals of every vertex, the
//! CPU reference of the client's vertex shader (`shaders/skin.wgsl`, function `pose`).
//!
//! Per frame the CPU computes `e = W g` and one rotation per globe (its Fick angles). Per vertex i, by role:
//! - still: the rest position and normal;
//! - globe (left or right): rotated about the globe's centre of rotation by the globe's Fick rotation R;
//! - covered or extrapolated (skin that moves):
//!   1. `u~ = u~0 + U~ e` (modeling-camera plane),
//!   2. lift: `x_s = P^-1 (u~, D_skull(u~) + delta_i)`, with the target's own skull depth map and the vertex's
//!      depth offset (so the rest pose reproduces the rest mesh exactly),
//!   3. the globe: in the frame of the nearest globe, `q = R^-1 (x_s - c)`, direction `d = q / |q|`, globe
//!      radius `r_g = D_globe(longitude(d), latitude(d))` from the globe depth map.
//!      Covered skin is pushed out to at least `r_g + kappa_i` (kappa: the vertex's clearance over the globe at
//!      rest, at most the lid skin thickness, 0.5 mm per `FACTS.md`; negative where the rest mesh cuts in), so lids slide over the cornea instead
//!      of cutting into it. Extrapolated vertices (lid margins, canthi) keep the radial offset o of the
//!      transfer: their radius is `mix(|q|, r_g + o_i, b_i)` with the blend weight b, so they hug the moving
//!      globe next to the lids and fade to the skull lift toward the still head;
//! - lash (eyelashes, a mesh's own or grown on its margins by `crate::lashes`): rides on its anchor, a
//!   covered lid-margin vertex whose inputs it carries: the anchor's point is lifted at rest and now, and the
//!   lash vertex keeps its offset from it turned by the smallest rotation about the globe's centre that takes
//!   the one to the other (normals turn with it);
//! - normals: covered skin transports the rest normal by the rotation that takes the skull normal at rest
//!   `N(u~_rest)` to the one at `N(u~)`; extrapolated vertices transport it by the rotation of their radial
//!   direction over the globe (parallel transport of the margin).
//!
//! Maps are sampled bilinearly between texel centres and clamped at the border, from texels already turned
//! into physical values ([`GridMap`]), exactly as the shader does with `textureLoad`, so GPU and CPU agree to
//! float rounding.

use glam::{Mat3, Quat, Vec2, Vec3, Vec4};

use crate::camera::ModelingCamera;
use crate::error::{FormatError, FormatErrorKind};
use crate::fick::fick_to_quat;
use crate::gaze::{Eye, GAZE_LEN, Gaze};
use crate::globe::GlobeShape;
use crate::lashes;
use crate::matrix::Matrix;
use crate::target::{LidMarginLists, TargetModel, VertexRole};
use crate::texture::{TextureInfo, TextureKind};

/// Most principal components a pose supports (the shader packs U~ into six vec4 attributes). 12 since the
/// default subject keeps each eye's closing (a wink) with 10; at 8 the components it could keep closed one
/// eye 1.2 mm short of a blink.
pub const MAX_COMPONENTS: usize = 12;

/// Lid skin thickness (mm), `FACTS.md`: "about 0.5 mm thick at the lid"; the most clearance a covered vertex
/// keeps over the globe.
pub const LID_SKIN_THICKNESS_MM: f32 = 0.5;

/// A texture sampled by the pose: physical values per texel, row-major, row 0 at the top (largest domain y),
/// one or four channels (three-channel maps are padded with a zero fourth).
#[derive(Clone, Debug, PartialEq)]
pub struct GridMap {
    /// Width in texels.
    pub width: u32,
    /// Height in texels.
    pub height: u32,
    /// 1 or 4.
    pub channels: u32,
    /// Lower corner of the domain.
    pub domain_min: Vec2,
    /// Upper corner of the domain.
    pub domain_max: Vec2,
    /// Physical values, `channels` per texel.
    pub values: Vec<f32>,
}

impl GridMap {
    /// A map from a baked texture's metadata and raw 16-bit texels (channels interleaved).
    pub fn from_raw(info: &TextureInfo, raw: &[u16]) -> Result<GridMap, FormatError> {
        let n = info.width as usize * info.height as usize;
        let c = info.channels as usize;
        if n == 0 || !(c == 1 || c == 3) || raw.len() != n * c {
            return Err(FormatError::new(
                FormatErrorKind::Shape,
                format!(
                    "texture {}: {} texels for {}x{}x{}; fetch the texture again",
                    info.kind.file_name(),
                    raw.len(),
                    info.width,
                    info.height,
                    info.channels
                ),
            ));
        }
        let domain_ok = info.domain_max[0] > info.domain_min[0] && info.domain_max[1] > info.domain_min[1];
        if !domain_ok || ![info.value_min, info.value_max].iter().all(|v| v.is_finite()) {
            return Err(FormatError::new(
                FormatErrorKind::OutOfRange,
                format!("texture {}: empty domain or non-finite value range", info.kind.file_name()),
            ));
        }
        let channels = if c == 1 { 1 } else { 4 };
        let mut values = Vec::with_capacity(n * channels);
        for texel in raw.chunks_exact(c) {
            values.extend(texel.iter().map(|&r| info.value_of(r)));
            if c == 3 {
                values.push(0.0);
            }
        }
        Ok(GridMap {
            width: info.width,
            height: info.height,
            channels: channels as u32,
            domain_min: Vec2::from(info.domain_min),
            domain_max: Vec2::from(info.domain_max),
            values,
        })
    }

    /// The value at domain point `p` (bilinear between texel centres, clamped at the border); channels past
    /// the map's are zero.
    pub fn sample(&self, p: Vec2) -> Vec4 {
        let (w, h) = (self.width as i32, self.height as i32);
        let span = self.domain_max - self.domain_min;
        let fx = (p.x - self.domain_min.x) / span.x * w as f32 - 0.5;
        let fy = (self.domain_max.y - p.y) / span.y * h as f32 - 0.5;
        let fx = if fx.is_finite() { fx.clamp(0.0, (w - 1) as f32) } else { 0.0 };
        let fy = if fy.is_finite() { fy.clamp(0.0, (h - 1) as f32) } else { 0.0 };
        let (x0, y0) = (fx.floor() as i32, fy.floor() as i32);
        let (x1, y1) = ((x0 + 1).min(w - 1), (y0 + 1).min(h - 1));
        let (tx, ty) = (fx - x0 as f32, fy - y0 as f32);
        let top = self.texel(x0, y0) * (1.0 - tx) + self.texel(x1, y0) * tx;
        let bottom = self.texel(x0, y1) * (1.0 - tx) + self.texel(x1, y1) * tx;
        top * (1.0 - ty) + bottom * ty
    }

    fn texel(&self, x: i32, y: i32) -> Vec4 {
        let c = self.channels as usize;
        let at = (y as usize * self.width as usize + x as usize) * c;
        if c == 1 { Vec4::new(self.values[at], 0.0, 0.0, 0.0) } else { Vec4::from_slice(&self.values[at..at + 4]) }
    }
}

/// The maps a pose samples: the target's skull depth and normal maps and the two globe depth maps.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseMaps {
    /// Skull depth over the modeling-camera plane (one channel).
    pub skull_depth: GridMap,
    /// Skull unit normal over the same plane (four channels, xyz used).
    pub skull_normal: GridMap,
    /// Globe radius over Fick longitude and latitude, left and right (one channel).
    pub globe_depth: [GridMap; 2],
}

impl PoseMaps {
    /// The maps from decoded textures (metadata and raw texels), in any order; each kind must be present.
    pub fn from_textures<'a>(
        textures: impl IntoIterator<Item = (&'a TextureInfo, &'a [u16])>,
    ) -> Result<PoseMaps, FormatError> {
        let (mut depth, mut normal, mut left, mut right) = (None, None, None, None);
        for (info, raw) in textures {
            let slot = match info.kind {
                TextureKind::SkullDepth => &mut depth,
                TextureKind::SkullNormal => &mut normal,
                TextureKind::GlobeDepth { eye: Eye::Left } => &mut left,
                TextureKind::GlobeDepth { eye: Eye::Right } => &mut right,
                #[allow(unreachable_patterns)]
                _ => continue,
            };
            *slot = Some(GridMap::from_raw(info, raw)?);
        }
        let missing = |name: &str| {
            FormatError::new(FormatErrorKind::Shape, format!("texture {name} is missing; fetch the target's files"))
        };
        let skull_depth = depth.ok_or_else(|| missing("skull_depth.png"))?;
        let skull_normal = normal.ok_or_else(|| missing("skull_normal.png"))?;
        let left = left.ok_or_else(|| missing("globe_depth_left.png"))?;
        let right = right.ok_or_else(|| missing("globe_depth_right.png"))?;
        if skull_depth.channels != 1 || skull_normal.channels != 4 || left.channels != 1 || right.channels != 1 {
            return Err(FormatError::new(FormatErrorKind::Shape, "a texture has the wrong number of channels"));
        }
        Ok(PoseMaps { skull_depth, skull_normal, globe_depth: [left, right] })
    }
}

/// Per-vertex inputs of the pose, one entry per vertex, exactly what the GPU receives as vertex attributes.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseMesh {
    /// Rest positions (head frame, mm).
    pub positions: Vec<Vec3>,
    /// Rest unit normals.
    pub normals: Vec<Vec3>,
    /// Texture coordinates (zero when the mesh has none).
    pub uvs: Vec<Vec2>,
    /// Triangles, three indices each (the lashes' are in `lash_triangles`).
    pub triangles: Vec<u32>,
    /// Triangles of the eyelashes, drawn with the lash material: lashes grown on the lid margins
    /// (`crate::lashes`), else, for a target whose margins are unknown, its own lash parts.
    pub lash_triangles: Vec<u32>,
    /// `u~0` per vertex.
    pub u0: Vec<Vec2>,
    /// `u~` at the rest pose per vertex (where the skull normal is transported from).
    pub rest_u: Vec<Vec2>,
    /// `U~` rows: per vertex [`MAX_COMPONENTS`] pairs (x, y), zero past the model's k.
    pub basis: Vec<[Vec2; MAX_COMPONENTS]>,
    /// [`VertexRole`] per vertex.
    pub roles: Vec<VertexRole>,
    /// Depth offset delta (mm) per vertex.
    pub depth_offset_mm: Vec<f32>,
    /// Clearance over the globe (mm): kappa for covered vertices, the radial offset o for extrapolated ones.
    pub clearance_mm: Vec<f32>,
    /// Blend weight b (1 for covered skin, the transfer's weight for extrapolated vertices).
    pub blend: Vec<f32>,
    /// Globe (0 left, 1 right) each vertex refers to.
    pub globe: Vec<u8>,
    /// W, `k x 16`.
    pub w: Matrix,
    /// The subject's modeling camera.
    pub camera: ModelingCamera,
    /// Globe centres of rotation (head frame, mm), left and right.
    pub globe_centers_mm: [Vec3; 2],
    /// Globe shapes, left and right.
    pub globe_shapes: [GlobeShape; 2],
    /// The target's lid margins (covered vertices, inner corner first).
    pub lid_margins: LidMarginLists,
    /// True when the globes were generated here because the target mesh has no eyeballs of its own.
    pub generated_globes: bool,
}

/// What the pose needs per frame: `e = W g` and the globe rotations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PoseFrame {
    /// `e = W g`, zero past k.
    pub e: [f32; MAX_COMPONENTS],
    /// Fick rotation of each globe (left, right).
    pub globe_rotation: [Quat; 2],
}

/// Latitude and longitude steps of the globes generated for targets without eyeballs.
const GENERATED_GLOBE_STEPS: (u32, u32) = (24, 48);

impl PoseMesh {
    /// The per-vertex inputs of `target`, with clearances measured against `maps`' globe depth maps. A
    /// target without eyeball parts gets two generated globes (the subject's shape at its centres), appended
    /// after its own vertices.
    pub fn new(target: &TargetModel, maps: &PoseMaps) -> Result<PoseMesh, FormatError> {
        target.validate(None)?;
        let n = target.n_vertices();
        let k = target.reduced.n_components();
        if k > MAX_COMPONENTS {
            return Err(FormatError::new(
                FormatErrorKind::OutOfRange,
                format!("the target has {k} components; the renderer takes at most {MAX_COMPONENTS}: refit with fewer"),
            ));
        }
        let m = &target.mesh;
        let v3 = |a: &[f32], i: usize| Vec3::new(a[3 * i], a[3 * i + 1], a[3 * i + 2]);
        let v2 = |a: &[f32], i: usize| Vec2::new(a[2 * i], a[2 * i + 1]);
        let centers = target.eyes.map(|e| Vec3::from(e.center_mm));
        let shapes = target.eyes.map(|e| e.globe);
        let mut mesh = PoseMesh {
            positions: (0..n).map(|i| v3(&m.positions_mm, i)).collect(),
            normals: (0..n).map(|i| v3(&m.normals, i)).collect(),
            uvs: (0..n).map(|i| if m.uvs.is_empty() { Vec2::ZERO } else { v2(&m.uvs, i) }).collect(),
            triangles: m.triangles.clone(),
            lash_triangles: Vec::new(),
            u0: (0..n).map(|i| v2(&target.reduced.u0, i)).collect(),
            rest_u: (0..n).map(|i| v2(&target.rest_u, i)).collect(),
            basis: (0..n)
                .map(|i| {
                    let mut row = [Vec2::ZERO; MAX_COMPONENTS];
                    for (c, r) in row.iter_mut().enumerate().take(k) {
                        let col = target.reduced.u.col(c);
                        *r = Vec2::new(col[2 * i], col[2 * i + 1]);
                    }
                    row
                })
                .collect(),
            roles: target.roles.iter().map(|&r| role_of(r)).collect(),
            depth_offset_mm: target.depth_offset_mm.clone(),
            clearance_mm: vec![0.0; n],
            blend: vec![1.0; n],
            globe: vec![0; n],
            w: target.reduced.w.clone(),
            camera: target.camera,
            globe_centers_mm: centers,
            globe_shapes: shapes,
            lid_margins: target.lid_margins.clone(),
            generated_globes: false,
        };
        let ex = &target.extrapolation;
        for (j, &v) in ex.vertices.iter().enumerate() {
            let v = v as usize;
            mesh.clearance_mm[v] = ex.globe_offset_mm[j];
            mesh.blend[v] = ex.blend[j];
            mesh.globe[v] = ex.globe[j];
        }
        for i in 0..n {
            match mesh.roles[i] {
                VertexRole::Covered => {
                    let p = mesh.positions[i];
                    let g: usize = if p.distance(centers[0]) <= p.distance(centers[1]) { 0 } else { 1 };
                    mesh.globe[i] = g as u8;
                    let q = p - centers[g];
                    let r_g = globe_radius(&maps.globe_depth[g], q.normalize_or(Vec3::Z));
                    // A vertex that already lies closer (or inside, as lids of some meshes do) keeps its rest gap,
                    // so the rest pose is reproduced exactly.
                    mesh.clearance_mm[i] = (q.length() - r_g).min(LID_SKIN_THICKNESS_MM);
                }
                VertexRole::LeftGlobe => mesh.globe[i] = 0,
                VertexRole::RightGlobe => mesh.globe[i] = 1,
                _ => {}
            }
        }
        // A lash vertex lifts its anchor's point: the anchor's inputs, its own rest position and normal.
        for (&v, &a) in target.lashes.vertices.iter().zip(&target.lashes.anchors) {
            let (v, a) = (v as usize, a as usize);
            mesh.u0[v] = mesh.u0[a];
            mesh.rest_u[v] = mesh.rest_u[a];
            mesh.basis[v] = mesh.basis[a];
            mesh.depth_offset_mm[v] = mesh.depth_offset_mm[a];
            mesh.clearance_mm[v] = mesh.clearance_mm[a];
            mesh.globe[v] = mesh.globe[a];
        }
        // Lashes are grown on the lid margins where they are known; a mesh's own lash cards are then posed but
        // not drawn (without their texture the strands on them cannot be recovered). Without margins the own
        // cards are drawn with the lash material on coordinates across the face.
        let is_lash = |t: &[u32]| t.iter().all(|&v| mesh.roles[v as usize] == VertexRole::Lash);
        let (lash, rest): (Vec<[u32; 3]>, Vec<[u32; 3]>) =
            mesh.triangles.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).partition(|t| is_lash(t));
        mesh.triangles = rest.concat();
        if lashes::can_grow(&target.lid_margins) {
            mesh.lash_triangles = lashes::grow(&mut mesh, &target.lid_margins);
        } else {
            let own = &target.lashes;
            for (&v, uv) in own.vertices.iter().zip(lashes::own_card_coordinates(&mesh, &own.vertices, &own.anchors)) {
                mesh.uvs[v as usize] = uv;
            }
            mesh.lash_triangles = lash.concat();
        }
        if !mesh.roles.iter().any(|r| matches!(r, VertexRole::LeftGlobe | VertexRole::RightGlobe)) {
            for g in 0..2 {
                mesh.append_globe(g);
            }
            mesh.generated_globes = true;
        }
        Ok(mesh)
    }

    /// Number of vertices (generated globes included).
    pub fn n_vertices(&self) -> usize {
        self.positions.len()
    }

    /// Number of principal components k.
    pub fn n_components(&self) -> usize {
        self.w.n_rows()
    }

    /// Appends a lash vertex at rest position `p` riding on vertex `anchor` (whose pose inputs it copies).
    pub(crate) fn push_riding(&mut self, anchor: usize, p: Vec3, normal: Vec3, uv: Vec2) {
        self.positions.push(p);
        self.normals.push(normal);
        self.uvs.push(uv);
        self.u0.push(self.u0[anchor]);
        self.rest_u.push(self.rest_u[anchor]);
        self.basis.push(self.basis[anchor]);
        self.roles.push(VertexRole::Lash);
        self.depth_offset_mm.push(self.depth_offset_mm[anchor]);
        self.clearance_mm.push(self.clearance_mm[anchor]);
        self.blend.push(1.0);
        self.globe.push(self.globe[anchor]);
    }

    fn append_globe(&mut self, g: usize) {
        let (n_lat, n_lon) = GENERATED_GLOBE_STEPS;
        let base = self.positions.len() as u32;
        let role = if g == 0 { VertexRole::LeftGlobe } else { VertexRole::RightGlobe };
        for a in 0..=n_lat {
            // Polar angle from the optical axis (+Z), so rings are denser where the cornea bends.
            let theta = std::f32::consts::PI * a as f32 / n_lat as f32;
            for b in 0..=n_lon {
                let phi = std::f32::consts::TAU * b as f32 / n_lon as f32;
                let dir = Vec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
                let p = self.globe_shapes[g].surface_point(dir);
                self.positions.push(self.globe_centers_mm[g] + p);
                self.normals.push(dir);
                self.uvs.push(Vec2::new(b as f32 / n_lon as f32, a as f32 / n_lat as f32));
                self.u0.push(Vec2::ZERO);
                self.rest_u.push(Vec2::ZERO);
                self.basis.push([Vec2::ZERO; MAX_COMPONENTS]);
                self.roles.push(role);
                self.depth_offset_mm.push(0.0);
                self.clearance_mm.push(0.0);
                self.blend.push(0.0);
                self.globe.push(g as u8);
            }
        }
        let row = n_lon + 1;
        for a in 0..n_lat {
            for b in 0..n_lon {
                let i = base + a * row + b;
                // Counter-clockwise seen from outside the globe.
                self.triangles.extend([i, i + 1, i + row, i + 1, i + row + 1, i + row]);
            }
        }
    }

    /// `e = W g` and the globe rotations of a frame.
    pub fn frame(&self, g: &Gaze) -> PoseFrame {
        let mut e = [0.0; MAX_COMPONENTS];
        for (c, ec) in e.iter_mut().enumerate().take(self.n_components()) {
            *ec = (0..GAZE_LEN).map(|j| self.w.get(c, j) * g.0[j]).sum();
        }
        let globe_rotation = Eye::BOTH
            .map(|eye| fick_to_quat(g.horizontal_radians(eye), g.vertical_radians(eye), g.torsion_radians(eye)));
        PoseFrame { e, globe_rotation }
    }

    /// Position and unit normal of vertex `i` in `frame` (head frame, mm).
    pub fn vertex(&self, maps: &PoseMaps, frame: &PoseFrame, i: usize) -> (Vec3, Vec3) {
        let (p0, n0) = (self.positions[i], self.normals[i]);
        let g = self.globe[i] as usize;
        let c = self.globe_centers_mm[g];
        let r = Mat3::from_quat(frame.globe_rotation[g]);
        match self.roles[i] {
            VertexRole::Still => (p0, n0),
            VertexRole::LeftGlobe | VertexRole::RightGlobe => (c + r * (p0 - c), r * n0),
            VertexRole::Lash => {
                // Rides on its anchor (whose inputs it carries): moves with the anchor's pose and turns about the
                // globe's centre as the anchor does, so the lashes of a closing lid tip down with it.
                let now = self.lifted(maps, i, self.u(frame, i), (c, r));
                let rest = self.lifted(maps, i, self.rest_u[i], (c, Mat3::IDENTITY));
                let turn = |v: Vec3| transport(rest - c, now - c, v);
                (now + turn(p0 - rest), turn(n0))
            }
            role => {
                let u = self.u(frame, i);
                if role == VertexRole::Extrapolated {
                    let s = self.over_globe(maps, i, u, (c, r));
                    let radius = s.radius + (s.r_g + self.clearance_mm[i] - s.radius) * self.blend[i];
                    let x = c + r * (s.d * radius);
                    let rest_dir = (p0 - c).normalize_or(Vec3::Z);
                    (x, transport(rest_dir, r * s.d, n0))
                } else {
                    let x = self.lifted(maps, i, u, (c, r));
                    let from = maps.skull_normal.sample(self.rest_u[i]).truncate();
                    let to = maps.skull_normal.sample(u).truncate();
                    (x, transport(from, to, n0))
                }
            }
        }
    }

    /// `u~ = u~0 + U~ e` of vertex `i`.
    fn u(&self, frame: &PoseFrame, i: usize) -> Vec2 {
        let mut u = self.u0[i];
        for (b, e) in self.basis[i].iter().zip(frame.e) {
            u += *b * e;
        }
        u
    }

    /// Vertex `i` lifted at `u` with the skull map and its depth offset, seen from its globe (centre and
    /// rotation `globe`).
    fn over_globe(&self, maps: &PoseMaps, i: usize, u: Vec2, (c, r): (Vec3, Mat3)) -> OverGlobe {
        let depth = maps.skull_depth.sample(u).x + self.depth_offset_mm[i];
        let x_s = unproject(&self.camera, u, depth);
        let q = r.transpose() * (x_s - c);
        let radius = q.length();
        let d = if radius > 0.0 { q / radius } else { Vec3::Z };
        let r_g = globe_radius(&maps.globe_depth[self.globe[i] as usize], d);
        OverGlobe { x_s, radius, d, r_g }
    }

    /// A covered vertex's pose at `u`: lifted, and pushed out over the globe to its clearance.
    fn lifted(&self, maps: &PoseMaps, i: usize, u: Vec2, (c, r): (Vec3, Mat3)) -> Vec3 {
        let s = self.over_globe(maps, i, u, (c, r));
        let reach = s.r_g + self.clearance_mm[i];
        if s.radius < reach { c + r * (s.d * reach) } else { s.x_s }
    }

    /// Positions and normals of every vertex at `g`, into the given buffers (resized; nothing else
    /// allocates).
    pub fn pose_into(&self, maps: &PoseMaps, g: &Gaze, positions: &mut Vec<Vec3>, normals: &mut Vec<Vec3>) {
        let frame = self.frame(g);
        positions.clear();
        normals.clear();
        for i in 0..self.n_vertices() {
            let (p, n) = self.vertex(maps, &frame, i);
            positions.push(p);
            normals.push(n);
        }
    }
}

/// A lifted vertex seen from its globe's centre.
struct OverGlobe {
    /// The lifted point (head frame, mm).
    x_s: Vec3,
    /// Its distance from the centre.
    radius: f32,
    /// Its direction in the globe's frame.
    d: Vec3,
    /// The globe's radius in that direction.
    r_g: f32,
}

fn role_of(r: u8) -> VertexRole {
    match r {
        1 => VertexRole::Covered,
        2 => VertexRole::Extrapolated,
        3 => VertexRole::LeftGlobe,
        4 => VertexRole::RightGlobe,
        5 => VertexRole::Lash,
        _ => VertexRole::Still,
    }
}

/// `ModelingCamera::unproject` with the inverse taken once per call site in the same order as the shader
/// (`P^-1` times the homogeneous point, then the divide).
fn unproject(camera: &ModelingCamera, u: Vec2, depth: f32) -> Vec3 {
    let h = camera.to_mat4().inverse() * Vec4::new(u.x, u.y, depth, 1.0);
    h.truncate() / h.w
}

/// The globe's radius (mm) in globe-frame direction `d` (unit), from its depth map over Fick longitude
/// `atan2(d.x, d.z)` and latitude `asin(d.y)`.
pub fn globe_radius(map: &GridMap, d: Vec3) -> f32 {
    let longitude = d.x.atan2(d.z);
    let latitude = d.y.clamp(-1.0, 1.0).asin();
    map.sample(Vec2::new(longitude, latitude)).x
}

/// `n` turned by the smallest rotation that takes the direction `from` to `to` (both any length); `n`
/// itself when either is zero or they are opposite.
pub fn transport(from: Vec3, to: Vec3, n: Vec3) -> Vec3 {
    let (a, b) = (from.normalize_or_zero(), to.normalize_or_zero());
    let axis = a.cross(b);
    let cos = a.dot(b);
    if a == Vec3::ZERO || b == Vec3::ZERO || cos <= -0.999 {
        return n;
    }
    // Rodrigues with k = a x b, |k| = sin: n cos + k x n + k (k . n) / (1 + cos).
    n * cos + axis.cross(n) + axis * (axis.dot(n) / (1.0 + cos))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic;
    use crate::target::LashBinding;

    #[test]
    fn rest_pose_reproduces_the_rest_mesh() {
        let (target, maps) = synthetic::target(7, 4);
        let mesh = PoseMesh::new(&target, &maps).unwrap();
        assert!(!mesh.generated_globes);
        let g = synthetic::target_rest_gaze(&target);
        let (mut p, mut n) = (Vec::new(), Vec::new());
        mesh.pose_into(&maps, &g, &mut p, &mut n);
        for i in 0..mesh.n_vertices() {
            // 1e-3 mm: the depth offsets are computed from the same sampling, so only float rounding is left.
            assert!(
                p[i].distance(mesh.positions[i]) < 1e-3,
                "vertex {i} ({:?}): {} vs {}",
                mesh.roles[i],
                p[i],
                mesh.positions[i]
            );
            assert!(n[i].distance(mesh.normals[i]) < 1e-4, "normal {i}");
        }
    }

    #[test]
    fn skin_moves_with_e_globes_rotate_and_lids_stay_outside_the_globe() {
        let (target, maps) = synthetic::target(7, 4);
        let mesh = PoseMesh::new(&target, &maps).unwrap();
        let mut g = synthetic::target_rest_gaze(&target);
        for eye in Eye::BOTH {
            g.set_fick_radians(eye, 0.3, -0.2, 0.0);
        }
        g.0[4] -= 3.0;
        let (mut p, mut n) = (Vec::new(), Vec::new());
        mesh.pose_into(&maps, &g, &mut p, &mut n);
        let mut moved = 0;
        for i in 0..mesh.n_vertices() {
            let gi = mesh.globe[i] as usize;
            let c = mesh.globe_centers_mm[gi];
            match mesh.roles[i] {
                VertexRole::Still => assert_eq!(p[i], mesh.positions[i]),
                VertexRole::LeftGlobe | VertexRole::RightGlobe => {
                    // Rigid: the distance to the centre is kept.
                    assert!(((p[i] - c).length() - (mesh.positions[i] - c).length()).abs() < 1e-4);
                }
                VertexRole::Covered => {
                    let q = Mat3::from_quat(mesh.frame(&g).globe_rotation[gi]).transpose() * (p[i] - c);
                    let r_g = globe_radius(&maps.globe_depth[gi], q.normalize());
                    assert!(q.length() >= r_g + mesh.clearance_mm[i] - 1e-3, "covered vertex {i} cuts the globe");
                    moved += usize::from(p[i].distance(mesh.positions[i]) > 0.01);
                }
                VertexRole::Extrapolated | VertexRole::Lash => {}
            }
            assert!((n[i].length() - 1.0).abs() < 1e-3, "normal {i} not unit");
        }
        assert!(moved > 0, "no covered vertex moved");
    }

    #[test]
    fn a_lash_vertex_moves_with_its_anchor() {
        let (mut target, maps) = synthetic::target(5, 3);
        let covered: Vec<u32> = (0..target.n_vertices() as u32)
            .filter(|&v| target.roles[v as usize] == VertexRole::Covered as u8)
            .collect();
        let still = (0..target.n_vertices() as u32).find(|&v| target.roles[v as usize] == VertexRole::Still as u8);
        let (lash, anchor) = (still.expect("the synthetic target has still vertices"), covered[covered.len() / 2]);
        target.roles[lash as usize] = VertexRole::Lash as u8;
        target.lashes = LashBinding { vertices: vec![lash], anchors: vec![anchor] };
        let mesh = PoseMesh::new(&target, &maps).unwrap();
        let mut g = Gaze::ZERO;
        for eye in Eye::BOTH {
            g.set_fick_radians(eye, 0.2, -0.3, 0.0);
        }
        g.0[4] -= 4.0;
        let frame = mesh.frame(&g);
        let (a, l) = (anchor as usize, lash as usize);
        let (anchor_now, _) = mesh.vertex(&maps, &frame, a);
        let anchor_rest =
            mesh.lifted(&maps, a, mesh.rest_u[a], (mesh.globe_centers_mm[mesh.globe[a] as usize], Mat3::IDENTITY));
        let (lash_now, lash_normal) = mesh.vertex(&maps, &frame, l);
        let moved = anchor_now - anchor_rest;
        assert!(moved.length() > 0.1, "the anchor must move for the test to mean anything: {moved}");
        // The offset from the anchor turns about the globe's centre as the anchor does; so does the normal.
        let c = mesh.globe_centers_mm[mesh.globe[a] as usize];
        let turn = |v: Vec3| transport(anchor_rest - c, anchor_now - c, v);
        assert!(lash_now.distance(anchor_now + turn(mesh.positions[l] - anchor_rest)) < 1e-4);
        assert!(lash_normal.distance(turn(mesh.normals[l])) < 1e-5);
        assert!((lash_now - anchor_now).length() - (mesh.positions[l] - anchor_rest).length() < 1e-3);
        // A lash on a vertex that is not covered, or a lash role without an anchor, is refused.
        let mut bad = target.clone();
        bad.lashes.anchors = vec![lash];
        assert!(bad.validate(None).is_err());
        let mut unlisted = target.clone();
        unlisted.lashes = LashBinding::default();
        assert!(unlisted.validate(None).is_err());
    }

    #[test]
    fn generated_globes_for_targets_without_eyeballs() {
        let (mut target, maps) = synthetic::target(5, 3);
        for r in target.roles.iter_mut() {
            if *r >= VertexRole::LeftGlobe as u8 {
                *r = VertexRole::Still as u8;
            }
        }
        let mesh = PoseMesh::new(&target, &maps).unwrap();
        assert!(mesh.generated_globes);
        assert_eq!(mesh.n_vertices(), target.n_vertices() + 2 * 25 * 49);
        assert!(mesh.triangles.iter().all(|&t| (t as usize) < mesh.n_vertices()));
    }

    #[test]
    fn transport_rotates_normals_and_keeps_degenerate_cases() {
        let n = transport(Vec3::Z, Vec3::X, Vec3::Z);
        assert!(n.distance(Vec3::X) < 1e-6);
        assert_eq!(transport(Vec3::ZERO, Vec3::X, Vec3::Y), Vec3::Y);
        let m = transport(Vec3::Z, Vec3::new(0.0, 0.6, 0.8), Vec3::X);
        assert!((m - Vec3::X).length() < 1e-6, "a normal along the axis stays");
    }

    #[test]
    fn maps_reject_wrong_shapes() {
        let (_, maps) = synthetic::target(3, 2);
        let info = TextureInfo {
            kind: TextureKind::SkullDepth,
            width: 4,
            height: 4,
            channels: 1,
            domain_min: [0.0, 0.0],
            domain_max: [1.0, 1.0],
            value_min: 0.0,
            value_max: 1.0,
            unit: String::new(),
        };
        assert!(GridMap::from_raw(&info, &[0; 15]).unwrap_err().to_string().contains("15 texels"));
        assert_eq!(maps.skull_depth.channels, 1);
    }
}
