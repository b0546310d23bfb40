//! The ICT-FaceKit face as a built-in character: the neutral identity of the ICT Face Model (USC ICT, MIT
//! licence, `server/assets/ict-facekit/`) with texture coordinates and an albedo generated here.
//!
//! [`ict_face`] imports the asset's OBJ through the same `mesh::import_mesh` as an upload (its own eyeballs,
//! lash strips, tear lines and occlusion shells are found by the transfer like any upload's), names its eye
//! corners from the model's iBUG-68 landmark vertices, and replaces its texture coordinates: ICT's layout is
//! a UDIM set whose face and back-of-head tiles share the vertices along their border, and a target stores one
//! texture coordinate per vertex, so those triangles would stretch across the whole atlas.
//!
//! # The atlas
//!
//! The skin is projected from a centre `C` inside the head as an azimuthal map around the crown: a point's
//! angle `theta` from +Y (up) sets the radius, its longitude `phi = atan2(x, z)` (0 straight ahead) the
//! angle, so the face lies upright in the lower half of the square and the map has no seam (the head and neck
//! are one disk with the neck's rim on the outside). The radius grows fastest across the face (`theta` from
//! 50 to 140 degrees), which gets about 3.4 texels a millimetre vertically and 4.5 across at the default 1536.
//! Surfaces that share a direction from `C` (the eye and mouth sockets behind the face, the skin behind an
//! ear) share texels; the outermost one paints them.
//!
//! # The albedo
//!
//! Painted from the 3D point and normal of each texel with features placed by the iBUG-68 landmarks: a skin
//! tone with low-frequency variation, blotches and pores, redder cheeks, nose and ears, lips inside the outer
//! lip contour with a darker mouth line, brows of streaked hairs along the brow landmarks, a lash line and
//! lid crease, a soft shadow under the eyes, dark nostrils and a short buzz cut above an irregular hairline.

use glam::{Vec2, Vec3};

use gazeskin_shared::texture::TextureInfo;

use super::{ALBEDO_JPEG_QUALITY, CharacterError, DETAIL_JPEG_QUALITY, encode_rgb_jpeg, fbm, noise, threads};
use crate::geometry::{gauss, polygon_contains, smoothstep};
use crate::mesh::{ImportLimits, MeshFormat, TargetMesh, import_mesh};
use crate::transfer::{EyeCorners, LandmarkSpec, Landmarks};

/// The ICT Face Model's neutral mesh (26,719 vertices: face, head and neck, sockets, teeth, eyeballs, tear
/// lines, occlusion shells and lash strips; centimetres).
const ICT_OBJ: &[u8] = include_bytes!("../../../assets/ict-facekit/generic_neutral_mesh.obj");

/// The model's 68 landmark vertices in iBUG-300W order (`vertex_indices.json`, `idx_to_landmark_verts`):
/// 0-16 jaw, 17-21 right brow (outer to inner), 22-26 left brow, 27-30 nose bridge, 31-35 nose base, 36-41 right
/// eye (outer corner, upper lid, inner corner, lower lid), 42-47 left eye (inner corner first), 48-59 outer lip
/// contour, 60-67 inner lip contour. The subject's left is +X.
const IBUG_68: [u32; 68] = [
    1225, 1888, 1052, 367, 1719, 1722, 2199, 1447, 966, 3661, 4390, 3927, 3924, 2608, 3272, 4088, 3443, 268, 493, 1914,
    2044, 1401, 3615, 4240, 4114, 2734, 2509, 978, 4527, 4942, 4857, 1140, 2075, 1147, 4269, 3360, 1507, 1542, 1537,
    1528, 1518, 1511, 3742, 3751, 3756, 3721, 3725, 3732, 5708, 5695, 2081, 0, 4275, 6200, 6213, 6346, 6461, 5518,
    5957, 5841, 5702, 5711, 5533, 6216, 6207, 6470, 5517, 5966,
];

/// Display name of the built-in ICT-FaceKit target.
pub const ICT_FACE_NAME: &str = "ICT-FaceKit face";

/// Settings of the ICT-FaceKit face.
#[derive(Clone, Debug, PartialEq)]
pub struct FaceConfig {
    /// Width and height of the albedo texture in texels.
    pub albedo_size: u32,
    /// Seed of the albedo's noise.
    pub seed: u64,
}

impl Default for FaceConfig {
    fn default() -> Self {
        FaceConfig { albedo_size: 1536, seed: 1 }
    }
}

impl FaceConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), CharacterError> {
        if !(64..=8192).contains(&self.albedo_size) || !self.albedo_size.is_multiple_of(8) {
            return Err(CharacterError::bad_config(format!(
                "albedo_size is {}; it must be a multiple of 8 between 64 and 8192",
                self.albedo_size
            )));
        }
        Ok(())
    }
}

/// The ICT-FaceKit face: mesh (generated texture coordinates), eye-corner landmarks, albedo.
#[derive(Clone, Debug)]
pub struct IctFace {
    /// The mesh as `mesh::import_mesh` returns the asset, with the atlas's texture coordinates.
    pub mesh: TargetMesh,
    /// The four eye corners (iBUG-68 points 45, 42, 39 and 36).
    pub landmarks: Landmarks,
    /// The albedo texture, an 8-bit RGB JPEG in sRGB ([`ALBEDO_JPEG_QUALITY`]).
    pub albedo_jpeg: Vec<u8>,
    /// Its description.
    pub albedo_info: TextureInfo,
    /// The skin detail map (pore height, roughness, specular strength), an 8-bit RGB JPEG
    /// ([`DETAIL_JPEG_QUALITY`]), half the albedo's size.
    pub detail_jpeg: Vec<u8>,
    /// Its description.
    pub detail_info: TextureInfo,
}

/// Builds the ICT-FaceKit face (see the module docs).
pub fn ict_face(config: &FaceConfig) -> Result<IctFace, CharacterError> {
    Ok(ict_face_and_textures(config)?.0)
}

/// [`ict_face`] and its textures as painted, before they were encoded.
fn ict_face_and_textures(config: &FaceConfig) -> Result<(IctFace, FaceTextures), CharacterError> {
    config.validate()?;
    let limits = ImportLimits { max_bytes: ICT_OBJ.len(), ..ImportLimits::default() };
    let mut mesh = import_mesh(ICT_OBJ, Some(MeshFormat::Obj), &limits)
        .map_err(|e| CharacterError::internal(format!("the ICT-FaceKit asset does not import: {e}")))?;
    let features = Features::of(&mesh.positions_mm)?;
    let skin = skin_triangles(&mesh);
    let atlas = Atlas::around(&mesh.positions_mm, &skin, &features);
    mesh.uvs = Some(mesh.positions_mm.iter().map(|&p| atlas.uv(p)).collect());
    let painter = FacePainter::new(features, config.seed);
    let size = config.albedo_size as usize;
    let textures = FaceTextures::paint(&mesh, &skin, &atlas, &painter, size);
    let face = IctFace {
        mesh,
        landmarks: corner_landmarks(),
        albedo_jpeg: encode_rgb_jpeg(&textures.albedo, size as u32, size as u32, ALBEDO_JPEG_QUALITY)?,
        albedo_info: TextureInfo::albedo(size as u32, size as u32),
        detail_jpeg: encode_rgb_jpeg(&textures.detail, size as u32 / 2, size as u32 / 2, DETAIL_JPEG_QUALITY)?,
        detail_info: TextureInfo::skin_detail(size as u32 / 2, size as u32 / 2),
    };
    Ok((face, textures))
}

/// The face's two textures as painted, 8-bit RGB rows top first, before they are encoded.
struct FaceTextures {
    /// `size` x `size`, sRGB.
    albedo: Vec<u8>,
    /// `size / 2` x `size / 2`, linear.
    detail: Vec<u8>,
}

impl FaceTextures {
    fn paint(mesh: &TargetMesh, skin: &[[u32; 3]], atlas: &Atlas, painter: &FacePainter, size: usize) -> FaceTextures {
        let paint_at = |size: usize, colour: &(dyn Fn(Vec3, Vec3) -> Vec3 + Sync), off_skin: Vec3| {
            paint(&rasterize_surface(mesh, skin, atlas, size), size, colour, off_skin)
        };
        FaceTextures {
            albedo: paint_at(size, &|p, n| painter.skin(p, n), BASE_TONE),
            detail: paint_at(size / 2, &|p, n| painter.detail(p, n), SMOOTH_DETAIL),
        }
    }
}

/// The eye corners as landmarks: iBUG-68 points 45 (left outer), 42, 39 and 36 (right outer).
fn corner_landmarks() -> Landmarks {
    let corner = |i: usize| LandmarkSpec::Vertex(IBUG_68[i]);
    Landmarks {
        eye_corners: EyeCorners {
            left_outer: corner(45),
            left_inner: corner(42),
            right_inner: corner(39),
            right_outer: corner(36),
        },
        lid_margins: None,
    }
}

/// Vertices of the face and of the head and neck, ICT's first two geometries (its README's table): the skin the
/// albedo paints. The sockets, teeth, eyeballs, tear lines, occlusion shells and lashes follow them.
const SKIN_VERTICES: u32 = 11248;

/// The triangles of the face, head and neck.
fn skin_triangles(mesh: &TargetMesh) -> Vec<[u32; 3]> {
    mesh.triangles.iter().copied().filter(|t| t.iter().all(|&v| v < SKIN_VERTICES)).collect()
}

// ---------------------------------------------------------------------------------------------------------------
// Landmark features
// ---------------------------------------------------------------------------------------------------------------

/// Where the painted features go, from the iBUG-68 landmark positions (mm).
#[derive(Clone, Debug)]
struct Features {
    /// The 68 landmarks.
    points: [Vec3; 68],
    /// Eye contour centres, left (+X) then right.
    eyes: [Vec3; 2],
}

impl Features {
    fn of(positions: &[Vec3]) -> Result<Features, CharacterError> {
        let mut points = [Vec3::ZERO; 68];
        for (p, &v) in points.iter_mut().zip(&IBUG_68) {
            *p = *positions
                .get(v as usize)
                .ok_or_else(|| CharacterError::internal(format!("landmark vertex {v} is not in the ICT mesh")))?;
        }
        let centre = |r: std::ops::Range<usize>| {
            let n = r.len() as f32;
            r.map(|i| points[i]).sum::<Vec3>() / n
        };
        Ok(Features { eyes: [centre(42..48), centre(36..42)], points })
    }

    fn xy(&self, i: usize) -> Vec2 {
        self.points[i].truncate()
    }

    /// Distance in the front view from `q` to the polyline through landmarks `ids`, and the fraction of the
    /// way along it (0 at the first) of the closest point.
    fn polyline(&self, ids: &[usize], q: Vec2) -> (f32, f32) {
        let (d, t, _) = self.closest_on_polyline(ids, q);
        (d, t)
    }

    /// [`Features::polyline`] and the closest point itself.
    fn closest_on_polyline(&self, ids: &[usize], q: Vec2) -> (f32, f32, Vec2) {
        let lengths: Vec<f32> = ids.windows(2).map(|w| self.xy(w[0]).distance(self.xy(w[1]))).collect();
        let total: f32 = lengths.iter().sum::<f32>().max(1e-6);
        let (mut best, mut at, mut walked, mut point) = (f32::INFINITY, 0.0, 0.0, q);
        for (w, len) in ids.windows(2).zip(&lengths) {
            let (a, b) = (self.xy(w[0]), self.xy(w[1]));
            let ab = b - a;
            let t = ((q - a).dot(ab) / ab.length_squared().max(1e-9)).clamp(0.0, 1.0);
            let d = q.distance(a + ab * t);
            if d < best {
                (best, at, point) = (d, (walked + t * len) / total, a + ab * t);
            }
            walked += len;
        }
        (best, at, point)
    }

    /// Signed distance in the front view from `q` to the closed contour through `ids` (negative inside).
    fn contour(&self, ids: &[usize], q: Vec2) -> f32 {
        let mut closed = ids.to_vec();
        closed.push(ids[0]);
        let (d, _) = self.polyline(&closed, q);
        if polygon_contains(ids.len(), |i| self.xy(ids[i]), q) { -d } else { d }
    }
}

// ---------------------------------------------------------------------------------------------------------------
// The atlas
// ---------------------------------------------------------------------------------------------------------------

/// The azimuthal projection of the skin around the crown (see the module docs).
#[derive(Clone, Copy, Debug)]
struct Atlas {
    centre: Vec3,
    /// Largest angle from +Y of a skin vertex: the rim of the disk.
    theta_max: f32,
}

/// Knots of the radius over the angle from +Y (degrees): the face's band gets most of the disk.
const RADIUS_KNOTS: [(f32, f32); 4] = [(0.0, 0.0), (50.0, 0.09), (140.0, 0.44), (180.0, 0.5)];

impl Atlas {
    fn around(positions: &[Vec3], skin: &[[u32; 3]], features: &Features) -> Atlas {
        let (mut lo, mut hi) = (Vec3::splat(f32::INFINITY), Vec3::splat(f32::NEG_INFINITY));
        for &v in skin.iter().flatten() {
            lo = lo.min(positions[v as usize]);
            hi = hi.max(positions[v as usize]);
        }
        let eye_y = 0.5 * (features.eyes[0].y + features.eyes[1].y);
        let centre = Vec3::new(0.5 * (lo.x + hi.x), eye_y - 10.0, 0.5 * (lo.z + hi.z));
        let theta_max = skin
            .iter()
            .flatten()
            .map(|&v| Atlas::theta_of(positions[v as usize] - centre))
            .fold(0.0f32, f32::max)
            .max(1.0);
        Atlas { centre, theta_max }
    }

    fn theta_of(d: Vec3) -> f32 {
        (d.y / d.length().max(1e-6)).clamp(-1.0, 1.0).acos().to_degrees()
    }

    /// Radius in the unit square at angle `theta` (degrees) from +Y; 0.5 at the rim.
    fn radius(&self, theta: f32) -> f32 {
        // The knots' last angle is stretched to the rim.
        let t = theta.min(self.theta_max) * 180.0 / self.theta_max;
        let k = RADIUS_KNOTS.windows(2).find(|w| t <= w[1].0).unwrap_or(&RADIUS_KNOTS[2..4]);
        let f = ((t - k[0].0) / (k[1].0 - k[0].0)).clamp(0.0, 1.0);
        k[0].1 + f * (k[1].1 - k[0].1)
    }

    /// Texture coordinate (OBJ convention, v up) of a point.
    fn uv(&self, p: Vec3) -> Vec2 {
        let d = p - self.centre;
        let r = self.radius(Atlas::theta_of(d));
        let phi = d.x.atan2(d.z);
        Vec2::new(0.5 + r * phi.sin(), 0.5 - r * phi.cos())
    }
}

// ---------------------------------------------------------------------------------------------------------------
// Painting
// ---------------------------------------------------------------------------------------------------------------

/// The skin's 3D point and normal at each texel (rows top first), `None` where no skin maps.
fn rasterize_surface(mesh: &TargetMesh, skin: &[[u32; 3]], atlas: &Atlas, size: usize) -> Vec<Option<(Vec3, Vec3)>> {
    let mut out: Vec<Option<(Vec3, Vec3)>> = vec![None; size * size];
    let mut depth = vec![f32::NEG_INFINITY; size * size];
    let texel = |uv: Vec2| Vec2::new(uv.x * size as f32, (1.0 - uv.y) * size as f32);
    for t in skin {
        let [a, b, c] = t.map(|v| v as usize);
        let (pa, pb, pc) = (mesh.positions_mm[a], mesh.positions_mm[b], mesh.positions_mm[c]);
        let (ta, tb, tc) = (texel(atlas.uv(pa)), texel(atlas.uv(pb)), texel(atlas.uv(pc)));
        let area = (tb - ta).perp_dot(tc - ta);
        if area.abs() < 1e-9 {
            continue;
        }
        let lo = ta.min(tb).min(tc).floor().max(Vec2::ZERO);
        let hi = ta.max(tb).max(tc).ceil().min(Vec2::splat(size as f32 - 1.0));
        for y in lo.y as usize..=hi.y as usize {
            for x in lo.x as usize..=hi.x as usize {
                let q = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
                let (wb, wc) = ((q - ta).perp_dot(tc - ta) / area, (tb - ta).perp_dot(q - ta) / area);
                let wa = 1.0 - wb - wc;
                if wa < -1e-4 || wb < -1e-4 || wc < -1e-4 {
                    continue;
                }
                let p = pa * wa + pb * wb + pc * wc;
                let reach = (p - atlas.centre).length();
                if reach > depth[y * size + x] {
                    depth[y * size + x] = reach;
                    let n = mesh.normals[a] * wa + mesh.normals[b] * wb + mesh.normals[c] * wc;
                    out[y * size + x] = Some((p, n.normalize_or_zero()));
                }
            }
        }
    }
    out
}

/// Paints every texel with `colour` of its point and normal (8-bit RGB, rows top first); texels off the skin
/// take `off_skin`.
fn paint(
    surface: &[Option<(Vec3, Vec3)>],
    size: usize,
    colour: &(dyn Fn(Vec3, Vec3) -> Vec3 + Sync),
    off_skin: Vec3,
) -> Vec<u8> {
    let mut pixels = vec![0u8; size * size * 3];
    let rows_per = size.div_ceil(threads());
    std::thread::scope(|scope| {
        for (chunk, texels) in pixels.chunks_mut(size * 3 * rows_per).zip(surface.chunks(size * rows_per)) {
            scope.spawn(move || {
                for (px, texel) in chunk.chunks_exact_mut(3).zip(texels) {
                    let c = texel.map_or(off_skin, |(p, n)| colour(p, n));
                    for (o, ch) in px.iter_mut().zip(c.to_array()) {
                        *o = (ch.clamp(0.0, 1.0) * 255.0).round() as u8;
                    }
                }
            });
        }
    });
    pixels
}

/// Detail of smooth skin: the surface's height, a middling roughness, full specular.
const SMOOTH_DETAIL: Vec3 = Vec3::new(0.5, 0.62, 1.0);

/// The skin's base tone (sRGB).
const BASE_TONE: Vec3 = Vec3::new(0.80, 0.62, 0.52);

/// Paints the skin from landmark features.
struct FacePainter {
    f: Features,
    seed: u32,
    /// The lips' contours' lowest depth: lips are painted only in front of it.
    lip_z: f32,
}

impl FacePainter {
    fn new(f: Features, seed: u64) -> FacePainter {
        let lip_z = (48..60).map(|i| f.points[i].z).fold(f32::INFINITY, f32::min) - 6.0;
        FacePainter { f, seed: (seed as u32) ^ ((seed >> 32) as u32) ^ 0x1C7F_0001, lip_z }
    }

    /// Skin colour (sRGB, 0..1) at point `p` with normal `n`.
    fn skin(&self, p: Vec3, n: Vec3) -> Vec3 {
        let mut c = self.tone(p);
        c = self.flush(p, n, c);
        c = self.eyes(p, n, c);
        c = self.brows(p, n, c);
        c = self.nose(p, n, c);
        c = self.lips(p, n, c);
        c = self.hair(p, c);
        c.clamp(Vec3::ZERO, Vec3::ONE)
    }

    /// Surface detail at point `p` with normal `n`: pore height (0.5 the surface), roughness, specular strength.
    fn detail(&self, p: Vec3, n: Vec3) -> Vec3 {
        let f = &self.f;
        let s = self.seed;
        // Pores: pits about 0.5 mm apart, wider on the nose and cheeks, finest on the lids.
        let nose = gauss(p.distance(f.points[30]), 14.0);
        let lids = f.eyes.iter().map(|e| gauss(p.distance(*e), 14.0)).fold(0.0, f32::max);
        let scale = 0.5 * (1.0 + 0.35 * nose - 0.3 * lids);
        let pit = smoothstep(0.68, 0.92, noise(s ^ 0x3D, p / scale));
        let grain = noise(s ^ 0x3F, p / 0.25) - 0.5;
        // Fine lines across the forehead and radiating from the outer canthi, faint at rest.
        let lines = (noise(s ^ 0x41, Vec3::new(p.x / 6.0, p.y / 0.6, p.z / 6.0)) - 0.5) * (1.0 - lids);
        let height = 0.5 - 0.32 * pit + 0.06 * grain + 0.08 * lines;
        // Roughness: oily T-zone (forehead, nose), moist lips, matte cheeks; hair is rough.
        let forehead = smoothstep(f.eyes[0].y + 15.0, f.eyes[0].y + 30.0, p.y) * gauss(p.x, 35.0);
        let tzone = (0.8 * forehead + nose).clamp(0.0, 1.0) * smoothstep(0.0, 0.4, n.z);
        let lip = {
            let outer: Vec<usize> = (48..60).collect();
            let lip_front = (p.z >= self.lip_z) as u8 as f32;
            smoothstep(0.9, -0.9, f.contour(&outer, p.truncate())) * lip_front
        };
        // Hair, brows included, is rough and reflects little of the skin's specular.
        let hair = self.hair_cover(p).max(self.brow_cover(p, n));
        let mut roughness = 0.64 - 0.16 * tzone - 0.24 * lip + 0.2 * hair + 0.03 * fbm(s ^ 0x43, p, 8.0, 2);
        roughness += 0.06 * pit;
        let specular = (1.0 - 0.55 * pit) * (1.0 - 0.5 * hair);
        Vec3::new(height, roughness.clamp(0.2, 0.95), specular.clamp(0.0, 1.0))
    }

    /// Base tone with low-frequency variation and blotches; the pores are the detail map's (they darken
    /// through its bump and specular strength, and fine noise here would only cost download bytes).
    fn tone(&self, p: Vec3) -> Vec3 {
        let s = self.seed;
        let c = BASE_TONE * (1.0 + 0.05 * fbm(s, p, 30.0, 3));
        c + Vec3::new(0.025, -0.008, -0.008) * fbm(s ^ 0x51, p, 10.0, 2)
    }

    /// Redder cheeks, nose, chin and ears.
    fn flush(&self, p: Vec3, n: Vec3, c: Vec3) -> Vec3 {
        let f = &self.f;
        let front = smoothstep(0.1, 0.5, n.z);
        let mut red = 0.0;
        for e in f.eyes {
            let cheek = e + Vec3::new(0.35 * e.x.signum() * e.x.abs().min(40.0), -28.0, 0.0);
            red += 0.3 * gauss(p.x - cheek.x, 16.0) * gauss(p.y - cheek.y, 13.0) * front;
        }
        let tip = f.points[30];
        red += 0.3 * gauss(p.x - tip.x, 9.0) * gauss(p.y - tip.y, 9.0) * smoothstep(tip.z - 25.0, tip.z - 5.0, p.z);
        let chin = f.points[8];
        red += 0.25 * gauss(p.x - chin.x, 14.0) * gauss(p.y - chin.y - 12.0, 10.0) * front;
        let ear_x = f.points[0].x.abs() - 4.0;
        let ear = smoothstep(ear_x - 4.0, ear_x + 6.0, p.x.abs())
            * gauss(p.y - f.eyes[0].y + 12.0, 22.0)
            * gauss(p.z - f.points[0].z + 28.0, 22.0);
        red += 0.5 * ear;
        c.lerp(Vec3::new(0.80, 0.50, 0.46), red.clamp(0.0, 0.7))
    }

    /// Lash line, lid crease, the lid's own tone and the shadow under each eye.
    fn eyes(&self, p: Vec3, n: Vec3, c: Vec3) -> Vec3 {
        let f = &self.f;
        let q = p.truncate();
        let mut c = c;
        for (k, e) in f.eyes.iter().enumerate() {
            let (upper, lower): (&[usize], &[usize]) =
                if k == 0 { (&[42, 43, 44, 45], &[45, 46, 47, 42]) } else { (&[36, 37, 38, 39], &[39, 40, 41, 36]) };
            let (lx, ly) = ((p.x - e.x) * e.x.signum(), p.y - e.y);
            if lx.abs() > 45.0 || !(-35.0..40.0).contains(&ly) || n.z < 0.0 || p.z < e.z - 25.0 {
                continue;
            }
            let (d_upper, _) = f.polyline(upper, q);
            let (d_lower, _) = f.polyline(lower, q);
            let above = ly > 0.0;
            let lash = 0.85 * gauss(d_upper, 0.75) * above as u8 as f32 + 0.4 * gauss(d_lower, 0.45);
            let crease = gauss(d_upper - 7.5, 1.6) * smoothstep(1.0, 5.0, ly);
            let lid = smoothstep(1.5, 4.0, ly) * (1.0 - smoothstep(6.0, 9.0, d_upper));
            let under = gauss(lx, 11.0) * gauss(d_lower - 7.0, 3.5) * (!above) as u8 as f32;
            c *= 1.0 - 0.1 * crease - 0.04 * lid - 0.08 * under;
            c = c.lerp(Vec3::new(0.62, 0.46, 0.46), 0.25 * under + 0.15 * lid);
            c = c.lerp(Vec3::new(0.14, 0.09, 0.08), lash.clamp(0.0, 0.85));
        }
        c
    }

    /// Brows: hairs streaked along the brow landmarks, thicker toward the nose.
    fn brows(&self, p: Vec3, n: Vec3, c: Vec3) -> Vec3 {
        c.lerp(Vec3::new(0.17, 0.12, 0.09), self.brow_cover(p, n))
    }

    /// How much of the skin at `p` (normal `n`) the brow hairs cover, 0 to 0.9.
    fn brow_cover(&self, p: Vec3, n: Vec3) -> f32 {
        let f = &self.f;
        let q = p.truncate();
        let mut cover = 0.0f32;
        for (k, ids) in [[22usize, 23, 24, 25, 26], [21, 20, 19, 18, 17]].iter().enumerate() {
            let start = f.points[ids[0]];
            if n.z < 0.2 || p.z < start.z - 30.0 || (p.x - start.x) * start.x.signum() < -6.0 {
                continue;
            }
            let (d, t, closest) = f.closest_on_polyline(ids, q);
            // Below the landmark line the brow reaches further: its landmarks follow its upper half.
            let below = q.y < closest.y;
            let side = if below { 1.15 } else { 0.7 };
            let half = (5.2 - 3.0 * t) * side;
            let ragged = 0.8 * (noise(self.seed ^ 0xB4, Vec3::new(t * 40.0, k as f32 * 5.0, 0.0)) - 0.5);
            let across = 1.0 - smoothstep(half - 1.4, half + 0.9, d + ragged);
            let ends = smoothstep(-0.02, 0.12, t) * (1.0 - smoothstep(0.9, 1.04, t));
            // Hairs about 4 mm long and 0.2 mm thick: upright at the head of the brow, lying along it outward.
            let (s_mm, a_mm) = (t * 50.0, if below { -d } else { d });
            let angle = (70.0 - 55.0 * smoothstep(0.0, 0.35, t)).to_radians();
            let (sin, cos) = angle.sin_cos();
            let strand = |seed: u32, shift: f32| {
                let along = (s_mm * cos + a_mm * sin) / 4.0 + shift;
                let across = (-s_mm * sin + a_mm * cos) / 0.22;
                smoothstep(0.58, 0.85, noise(seed, Vec3::new(along, across, k as f32 * 7.0)))
            };
            let hairs = strand(self.seed ^ 0xB0, 0.0).max(strand(self.seed ^ 0xB1, 0.5));
            // Sparser and lighter at the head of the brow, densest over the arch; seen from afar the hairs
            // and the skin between them average to a brow of about two thirds cover.
            let body = 0.65 + 0.35 * smoothstep(0.0, 0.3, t);
            let density = (0.5 + 0.5 * hairs) * body * (1.0 - 0.2 * t);
            cover = cover.max((across * ends * density).clamp(0.0, 0.9));
        }
        cover
    }

    /// Nostrils dark on the underside of the nose, the alae a little redder.
    fn nose(&self, p: Vec3, n: Vec3, c: Vec3) -> Vec3 {
        let f = &self.f;
        let base = f.points[33];
        let mut c = c;
        for side in [31usize, 35] {
            let wing = f.points[side];
            let hole = base.lerp(wing, 0.55) + Vec3::new(0.0, 1.0, -3.0);
            let under = smoothstep(-0.2, -0.6, n.y);
            let d = Vec2::new((p.x - hole.x) / 4.2, (p.z - hole.z) / 3.0).length();
            let nostril = under * (1.0 - smoothstep(0.7, 1.1, d)) * gauss(p.y - hole.y, 4.0);
            c = c.lerp(Vec3::new(0.28, 0.13, 0.11), 0.9 * nostril);
            let ala = gauss(p.distance(wing), 6.0) * smoothstep(0.0, 0.4, n.z);
            c = c.lerp(Vec3::new(0.78, 0.48, 0.44), 0.35 * ala);
        }
        c
    }

    /// Lips inside the outer lip contour, the mouth line along the inner contour.
    fn lips(&self, p: Vec3, n: Vec3, c: Vec3) -> Vec3 {
        let f = &self.f;
        if p.z < self.lip_z || n.z < -0.2 {
            return c;
        }
        let q = p.truncate();
        let outer: Vec<usize> = (48..60).collect();
        let sd = f.contour(&outer, q);
        let lip = smoothstep(0.9, -0.9, sd);
        let lines = noise(self.seed ^ 0x1B, Vec3::new(p.x * 0.9, p.y * 0.12, 0.0));
        let colour = Vec3::new(0.70, 0.45, 0.43) * (0.96 + 0.08 * lines);
        let mut c = c.lerp(colour, lip);
        let inner: Vec<usize> = (60..68).collect();
        let (d, _) = f.polyline(&[inner.as_slice(), &[60]].concat(), q);
        let corners = (f.xy(48).x.abs() - q.x.abs()).max(0.0);
        let line = gauss(d, 0.55) * smoothstep(0.0, 4.0, corners);
        c = c.lerp(Vec3::new(0.32, 0.15, 0.15), 0.75 * line);
        c
    }

    /// A short buzz cut above an irregular hairline: high over the forehead, above the ears, low at the nape.
    fn hair(&self, p: Vec3, c: Vec3) -> Vec3 {
        let hair = self.hair_cover(p);
        if hair <= 0.0 {
            return c;
        }
        let dots = smoothstep(0.35, 0.75, noise(self.seed ^ 0xC3, p / 0.35));
        let density = 0.55 + 0.25 * dots + 0.1 * fbm(self.seed ^ 0xC7, p, 8.0, 2);
        c.lerp(Vec3::new(0.16, 0.11, 0.08), (hair * density).clamp(0.0, 0.85))
    }

    /// How much of the scalp at `p` the hair covers, 0 to 1.
    fn hair_cover(&self, p: Vec3) -> f32 {
        let f = &self.f;
        let d = p - Vec3::new(0.0, f.eyes[0].y, 0.5 * (f.points[0].z + f.points[8].z) - 40.0);
        let phi = d.x.atan2(d.z);
        let brow_y = f.points[19].y.max(f.points[24].y);
        let front = brow_y + 36.0;
        // Heights over the eyes at the front (0), the sides (90 degrees) and the back (180).
        let (h0, h90, h180) = (front - f.eyes[0].y, 38.0, -85.0);
        let (a_c, a_m) = (0.5 * (h0 + h180), h90);
        let b = 0.5 * (h0 - h180);
        let a = 0.5 * (a_c + a_m);
        let cc = 0.5 * (a_c - a_m);
        let line = a + b * phi.cos() + cc * (2.0 * phi).cos() + 3.0 * fbm(self.seed ^ 0x4A, p, 6.0, 2);
        // No hair on the ears: beyond the jaw's top landmark's width, below the ear's top.
        let ear_x = f.points[0].x.abs() - 2.0;
        let ear = smoothstep(ear_x - 3.0, ear_x + 3.0, p.x.abs()) * (1.0 - smoothstep(25.0, 35.0, p.y - f.eyes[0].y));
        smoothstep(line - 2.0, line + 5.0, d.y) * (1.0 - ear)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> IctFace {
        ict_face(&FaceConfig { albedo_size: 256, seed: 1 }).unwrap()
    }

    #[test]
    fn the_face_imports_with_its_eyeballs_and_corners_on_the_skin() {
        let face = small();
        assert_eq!(face.mesh.positions_mm.len(), 26719);
        let uvs = face.mesh.uvs.as_ref().unwrap();
        assert!(uvs.iter().all(|uv| uv.is_finite() && (0.0..=1.0).contains(&uv.x) && (0.0..=1.0).contains(&uv.y)));
        // The subject's left corners at +X, the outer ones further out.
        let x = |s: LandmarkSpec| match s {
            LandmarkSpec::Vertex(v) => face.mesh.positions_mm[v as usize].x,
            LandmarkSpec::Point(p) => p[0],
        };
        let c = face.landmarks.eye_corners;
        assert!(x(c.left_outer) > x(c.left_inner) && x(c.left_inner) > 0.0);
        assert!(x(c.right_outer) < x(c.right_inner) && x(c.right_inner) < 0.0);
    }

    #[test]
    fn the_atlas_has_no_seam_on_the_skin() {
        let face = small();
        let uvs = face.mesh.uvs.as_ref().unwrap();
        let span = |t: &[u32; 3]| {
            let [a, b, c] = t.map(|v| uvs[v as usize]);
            a.distance(b).max(b.distance(c)).max(c.distance(a))
        };
        let skin = skin_triangles(&face.mesh);
        let worst = skin.iter().max_by(|a, b| span(a).total_cmp(&span(b))).unwrap();
        let (longest, at) = (span(worst), worst.map(|v| face.mesh.positions_mm[v as usize]));
        // ICT's own layout spans a whole UDIM tile (1.0) across a triangle at the border of the face's tile, a
        // wrapped projection the whole atlas; here the front of the neck, almost straight below the centre, is
        // the most stretched (0.16 across 5 mm).
        assert!(longest < 0.25, "a skin triangle spans {longest} of the atlas: {at:?}");
    }

    #[test]
    fn the_albedo_paints_lips_redder_and_brows_darker_than_the_cheek() {
        let face = ict_face(&FaceConfig { albedo_size: 512, seed: 1 }).unwrap();
        let img = image::load_from_memory(&face.albedo_jpeg).unwrap().to_rgb8();
        let uvs = face.mesh.uvs.as_ref().unwrap();
        let at = |v: u32| {
            let uv = uvs[v as usize];
            let (x, y) = ((uv.x * 512.0) as u32, ((1.0 - uv.y) * 512.0) as u32);
            let p = img.get_pixel(x.min(511), y.min(511)).0;
            Vec3::new(p[0] as f32, p[1] as f32, p[2] as f32) / 255.0
        };
        // Upper lip's middle (landmark 51 is on its outer edge: take the point between 51 and 62), brow middle,
        // a cheek vertex below the eye.
        let mesh = &face.mesh;
        let nearest = |p: Vec3| {
            (0..9409u32)
                .min_by(|&a, &b| {
                    mesh.positions_mm[a as usize].distance(p).total_cmp(&mesh.positions_mm[b as usize].distance(p))
                })
                .unwrap()
        };
        let pos = |i: usize| mesh.positions_mm[IBUG_68[i] as usize];
        let lip = at(nearest(pos(51).lerp(pos(62), 0.5)));
        let brow = at(nearest(pos(24) + Vec3::new(0.0, -2.0, 0.0)));
        let cheek = at(nearest(pos(46) + Vec3::new(4.0, -25.0, 0.0)));
        let redness = |c: Vec3| c.x / (c.y + 1e-3);
        assert!(redness(lip) > redness(cheek) * 1.08, "lip {lip} cheek {cheek}");
        assert!(brow.length() < cheek.length() * 0.7, "brow {brow} cheek {cheek}");
    }

    #[test]
    fn the_detail_map_has_pores_and_a_smoother_t_zone_and_lips_than_the_cheeks() {
        let face = ict_face(&FaceConfig { albedo_size: 1024, seed: 1 }).unwrap();
        assert_eq!((face.detail_info.width, face.detail_info.height), (512, 512));
        let img = image::load_from_memory(&face.detail_jpeg).unwrap().to_rgb8();
        let uvs = face.mesh.uvs.as_ref().unwrap();
        let mesh = &face.mesh;
        let pos = |i: usize| mesh.positions_mm[IBUG_68[i] as usize];
        // The mean texel over a 5 x 5 window around the vertex nearest to `p`.
        let around = |p: Vec3| {
            let v = (0..9409usize)
                .min_by(|&a, &b| mesh.positions_mm[a].distance(p).total_cmp(&mesh.positions_mm[b].distance(p)))
                .unwrap();
            let (x, y) = ((uvs[v].x * 512.0) as i32, ((1.0 - uvs[v].y) * 512.0) as i32);
            let mut sum = Vec3::ZERO;
            for dy in -2..=2 {
                for dx in -2..=2 {
                    let t = img.get_pixel((x + dx).clamp(0, 511) as u32, (y + dy).clamp(0, 511) as u32).0;
                    sum += Vec3::new(t[0] as f32, t[1] as f32, t[2] as f32) / 255.0;
                }
            }
            sum / 25.0
        };
        let cheek = around(pos(46) + Vec3::new(4.0, -25.0, 0.0));
        let nose = around(pos(30));
        let lip = around(pos(51).lerp(pos(62), 0.5));
        assert!(nose.y < cheek.y - 0.08 && lip.y < cheek.y - 0.1, "roughness: nose {nose} lip {lip} cheek {cheek}");
        // Pores: the height varies texel to texel about the surface's 0.5, pits below it.
        let heights: Vec<f32> = img.pixels().map(|p| p.0[0] as f32 / 255.0).collect();
        let low = heights.iter().filter(|&&h| h < 0.4).count() as f32 / heights.len() as f32;
        assert!(low > 0.02 && low < 0.5, "{low} of the texels are pits");
    }

    #[test]
    fn the_jpeg_textures_decode_close_to_the_painted_texels() {
        // At the size the server ships: the error bound is about what the page shows.
        let (face, painted) = ict_face_and_textures(&FaceConfig::default()).unwrap();
        let decoded = |jpeg: &[u8]| image::load_from_memory_with_format(jpeg, image::ImageFormat::Jpeg).unwrap();
        let mean_abs_error = |jpeg: &[u8], texels: &[u8]| {
            let got = decoded(jpeg).to_rgb8().into_raw();
            assert_eq!(got.len(), texels.len());
            let mut sum = [0u64; 3];
            for (a, b) in got.chunks_exact(3).zip(texels.chunks_exact(3)) {
                for c in 0..3 {
                    sum[c] += a[c].abs_diff(b[c]) as u64;
                }
            }
            sum.map(|s| s as f64 / (texels.len() / 3) as f64)
        };
        let png = |texels: &[u8], side: u32| {
            let mut out = Vec::new();
            image::ImageEncoder::write_image(
                image::codecs::png::PngEncoder::new(&mut out),
                texels,
                side,
                side,
                image::ExtendedColorType::Rgb8,
            )
            .unwrap();
            out.len()
        };
        let side = FaceConfig::default().albedo_size;
        let albedo = mean_abs_error(&face.albedo_jpeg, &painted.albedo);
        let detail = mean_abs_error(&face.detail_jpeg, &painted.detail);
        println!(
            "albedo: jpeg {} bytes, png {}, mean abs error per channel {albedo:.3?} of 255; detail: jpeg {}, png {}, {detail:.3?}",
            face.albedo_jpeg.len(),
            png(&painted.albedo, side),
            face.detail_jpeg.len(),
            png(&painted.detail, side / 2),
        );
        // 1.5 levels of 255 a channel on average (0.6 %; quality 85 measured 0.9 to 1.4, quality 75 up to 1.7).
        assert!(albedo.iter().all(|&e| e < 1.5), "albedo: mean absolute error per channel {albedo:?} of 255");
        // 5.5 levels (0.022) of pore height on average: under a quarter of a pit's depth (0.1 and more below the
        // surface's 0.5, see the test above); roughness and specular strength are smoother and err less.
        assert!(detail.iter().all(|&e| e < 5.5), "detail: mean absolute error per channel {detail:?} of 255");
    }
}
