//! The default character: a procedural head for the virtual actor, bound to the default subject through the
//! same transfer as any uploaded character (the built-in default character).
//!
//! [`default_head`] builds, deterministically, a [`TargetMesh`] (what `mesh::import_mesh` returns) in the
//! actor's head frame (mm; +X the subject's left, +Y up, +Z out of the face), its four eye corners as
//! [`Landmarks`] and an albedo texture (8-bit sRGB JPEG).
//!
//! # Shape
//!
//! The skin is one radial surface around the cranium centre `C`: every direction `d` from `C` meets it once,
//! at `C + r(d) d`, so the head is a closed-looking sphere-like sheet, open only at the bottom of the neck
//! stub. `r` blends two shapes with a weight `beta` of the hit point:
//! - the face, a height field `z = H(x, y) = S(x, y) + D(x, y)` met by marching the ray: `S` is the actor's own
//!   rest skin surface ([`VirtualActor::rest_skin_z`]: brows, orbits, lids over the globes, nasal bridge,
//!   cheekbones) and `D` adds nose, lips, chin, jaw and the fall-off toward the sides, forehead and under the
//!   chin. Every term of `D` is exactly zero in the eye region (`|x| <= 66`, `-32 <= y <= 38` mm, without the
//!   nose), so there the head *is* the actor's skin and the registration has nothing to correct; outside it
//!   the terms start with zero value and slope, so the eye region blends smoothly into the rest;
//! - the back of the head: an ellipsoid cranium that turns into an elliptic neck cylinder below the occiput,
//!   with two simple ear bumps.
//!
//! Vertices: a fine frontal grid (default 1.2 mm, against the model's 2.9 mm skin mesh) over the eye region,
//! a medium grid (2 mm) over the rest of the face, and rings of about 3.2 mm elsewhere; the fissures are cut
//! out along the actor's rest lid margins (41 points a lid, the canthi shared), so the lids can be covered
//! and their margins extrapolated. Everything is triangulated at once by constrained Delaunay (spade) in the
//! sinusoidal projection of the directions from `C`, whose hull is the whole sphere cut along the back; the
//! crown is a fan around a pole vertex.
//!
//! The eyeballs are two separate parts: spheres at the actor's globe centres with the actor's
//! [`GlobeShape`] (cornea bulge included, [`GlobeShape::surface_point`]), rings of constant angle from the
//! optical axis (+Z at rest), so `mesh::detect_eyeballs` finds them and the transfer gives them the roles
//! `LeftGlobe` and `RightGlobe`.
//!
//! # Texture coordinates and albedo
//!
//! UVs follow the OBJ convention (origin bottom left, v up); the image's row 0 is v = 1. The atlas is twice as
//! wide as high:
//! - skin, `u` in [0, 0.75]: the direction from `C` as longitude (stretched toward the face, `u` grows toward
//!   +X, the seam at the back of the head) and latitude (`v` from the neck's bottom ring to the crown);
//! - left eyeball `u` in [0.75, 1], `v` in [0.5, 1]; right eyeball `v` in [0, 0.5]: an equal-area azimuthal map
//!   around the optical axis (`rho = sin(angle / 2)`), seen from the front, the front pole at the centre of the
//!   square. The texture draws sclera (white, faint veins), iris (radial fibres, blue-grey with a darker
//!   limbal ring) and a black pupil, all centred on the axis.
//!
//! The skin texture is painted from the 3D point of each texel: a skin tone with low-frequency variation and
//! pores, redder lips and cheeks, darker brows, lid creases and lash lines, short hair above the hairline.
//! Noise is a seeded value noise of the 3D position, so the albedo has no seam and is deterministic.

use glam::{Vec2, Vec3};

use gazeskin_shared::GlobeShape;
use gazeskin_shared::model::Lid;
use gazeskin_shared::texture::TextureInfo;

use crate::capture::actor::VirtualActor;
use crate::geometry::{face_normal_sums, gauss, polygon_contains, smoothstep};
use crate::mesh::{Part, TargetMesh, Units};
use crate::transfer::{EyeCorners, LandmarkSpec, Landmarks, LidMargins};

pub mod ict;

/// Settings of the default head.
#[derive(Clone, Debug, PartialEq)]
pub struct HeadConfig {
    /// Vertex spacing over the eye region (mm); the model's skin mesh has 2.9 mm.
    pub fine_spacing_mm: f32,
    /// Vertex spacing over the rest of the face (mm).
    pub medium_spacing_mm: f32,
    /// Vertex spacing over the sides, back and top of the head and the neck (mm).
    pub coarse_spacing_mm: f32,
    /// Width of the albedo texture in texels; its height is half of it.
    pub albedo_width: u32,
    /// Seed of the texture noise.
    pub seed: u64,
}

impl Default for HeadConfig {
    fn default() -> Self {
        HeadConfig { fine_spacing_mm: 1.2, medium_spacing_mm: 2.0, coarse_spacing_mm: 3.2, albedo_width: 2048, seed: 1 }
    }
}

impl HeadConfig {
    /// Checks the settings; the message names the wrong one.
    pub fn validate(&self) -> Result<(), CharacterError> {
        for (name, v, lo, hi) in [
            ("fine_spacing_mm", self.fine_spacing_mm, 0.5, 3.0),
            ("medium_spacing_mm", self.medium_spacing_mm, 0.8, 6.0),
            ("coarse_spacing_mm", self.coarse_spacing_mm, 1.0, 10.0),
        ] {
            if !(v.is_finite() && (lo..=hi).contains(&v)) {
                return Err(CharacterError::bad_config(format!("{name} is {v}; it must be between {lo} and {hi}")));
            }
        }
        if !(self.fine_spacing_mm <= self.medium_spacing_mm && self.medium_spacing_mm <= self.coarse_spacing_mm) {
            return Err(CharacterError::bad_config(
                "spacings must not decrease from fine to medium to coarse".to_string(),
            ));
        }
        if !(64..=8192).contains(&self.albedo_width) || !self.albedo_width.is_multiple_of(8) {
            return Err(CharacterError::bad_config(format!(
                "albedo_width is {}; it must be a multiple of 8 between 64 and 8192",
                self.albedo_width
            )));
        }
        Ok(())
    }
}

/// What kind of failure.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum CharacterErrorKind {
    /// A setting is out of range.
    BadConfig,
    /// Triangulation or JPEG encoding failed (a bug, not an input problem).
    Internal,
}

/// A failed head build, with a lower-case message.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{message}")]
pub struct CharacterError {
    /// What kind.
    pub kind: CharacterErrorKind,
    /// What went wrong.
    pub message: String,
}

impl CharacterError {
    fn bad_config(message: String) -> Self {
        CharacterError { kind: CharacterErrorKind::BadConfig, message: format!("head settings: {message}") }
    }

    fn internal(message: String) -> Self {
        CharacterError { kind: CharacterErrorKind::Internal, message: format!("default head: {message}") }
    }
}

/// The default head: mesh, landmarks and albedo.
#[derive(Clone, Debug)]
pub struct CharacterHead {
    /// The mesh, as `mesh::import_mesh` would return it: parts `head`, `left_eyeball`, `right_eyeball`.
    pub mesh: TargetMesh,
    /// The four eye corners (the canthi of the actor's rest lid margins) as vertex indices.
    pub landmarks: Landmarks,
    /// The same corners: left outer, left inner, right inner, right outer.
    pub eye_corner_vertices: [u32; 4],
    /// Vertices whose position is the actor's rest skin exactly (the fine eye-region grid and the margins).
    pub n_eye_region_vertices: usize,
    /// The albedo texture, an 8-bit RGB JPEG in sRGB ([`ALBEDO_JPEG_QUALITY`]).
    pub albedo_jpeg: Vec<u8>,
    /// Its description ([`gazeskin_shared::texture::TextureKind::Albedo`]).
    pub albedo_info: TextureInfo,
}

/// Name of the default head's target.
pub const DEFAULT_HEAD_NAME: &str = "default head";

// ---------------------------------------------------------------------------------------------------------------
// Small math helpers
// ---------------------------------------------------------------------------------------------------------------

/// A C1 ramp: 0 for `s <= 0`, `s^2 / (2 b)` up to `b`, then `s - b / 2`.
fn ramp(s: f32, b: f32) -> f32 {
    if s <= 0.0 {
        0.0
    } else if s < b {
        s * s / (2.0 * b)
    } else {
        s - 0.5 * b
    }
}

fn direction(phi: f32, psi: f32) -> Vec3 {
    let (sp, cp) = phi.sin_cos();
    let (ss, cs) = psi.sin_cos();
    Vec3::new(cs * sp, ss, cs * cp)
}

fn angles(d: Vec3) -> (f32, f32) {
    (d.x.atan2(d.z), d.y.clamp(-1.0, 1.0).asin())
}

/// Distance from `p` to the segment `a`-`b`.
fn segment_distance(p: Vec2, a: Vec2, b: Vec2) -> f32 {
    let ab = b - a;
    let t = ((p - a).dot(ab) / ab.length_squared().max(1e-12)).clamp(0.0, 1.0);
    p.distance(a + ab * t)
}

// ---------------------------------------------------------------------------------------------------------------
// The surface
// ---------------------------------------------------------------------------------------------------------------

/// Centre of the cranium and of the radial parametrization (mm).
const CENTER: Vec3 = Vec3::new(0.0, 15.0, -88.0);
/// Semi-axes of the cranium ellipsoid (mm): breadth 160, height above the eyes about 127, length about 190.
const CRANIUM: Vec3 = Vec3::new(80.0, 112.0, 92.0);
/// Neck cylinder: axis at x = 0, z = `NECK_Z`; semi-axes in x and z (mm).
const NECK_Z: f32 = -75.0;
const NECK_AXES: Vec2 = Vec2::new(58.0, 60.0);
/// Latitudes of the neck's bottom ring and of the crown's last ring (radians).
const PSI_MIN: f32 = -76.0 * std::f32::consts::PI / 180.0;
const PSI_MAX: f32 = 84.0 * std::f32::consts::PI / 180.0;

/// The eye region where the head is the actor's skin exactly (frontal plane, mm): 4 mm beyond the model's
/// skin mesh (x in [-62, 62], y in [-28, 34]) on every side; the nose below y = -6 is excluded.
const EXACT_X_MM: f32 = 66.0;
const EXACT_Y_MM: (f32, f32) = (-32.0, 38.0);
const NOSE_HALF_WIDTH_MM: f32 = 16.0;
const NOSE_TOP_MM: f32 = -6.0;

fn in_exact_region(x: f32, y: f32) -> bool {
    x.abs() <= EXACT_X_MM
        && (EXACT_Y_MM.0..=EXACT_Y_MM.1).contains(&y)
        && !(x.abs() < NOSE_HALF_WIDTH_MM && y < NOSE_TOP_MM)
}

/// Distance (mm) from (x, y) to the exact region, 0 inside.
fn exact_region_distance(x: f32, y: f32) -> f32 {
    let dx = (x.abs() - EXACT_X_MM).max(0.0);
    let dy = (EXACT_Y_MM.0 - y).max(y - EXACT_Y_MM.1).max(0.0);
    let outside_box = (dx * dx + dy * dy).sqrt();
    if outside_box > 0.0 {
        return outside_box;
    }
    if x.abs() < NOSE_HALF_WIDTH_MM && y < NOSE_TOP_MM {
        (NOSE_HALF_WIDTH_MM - x.abs()).min(NOSE_TOP_MM - y)
    } else {
        0.0
    }
}

/// The medium-density face region (frontal plane, mm).
const FACE_X_MM: f32 = 58.0;
const FACE_Y_MM: (f32, f32) = (-108.0, 75.0);

fn face_region_distance(x: f32, y: f32) -> f32 {
    let dx = (x.abs() - FACE_X_MM).max(0.0);
    let dy = (FACE_Y_MM.0 - y).max(y - FACE_Y_MM.1).max(0.0);
    (dx * dx + dy * dy).sqrt()
}

/// The head's surface functions over the actor.
struct HeadShape<'a> {
    actor: &'a VirtualActor,
    ear_dirs: [Vec3; 2],
}

impl<'a> HeadShape<'a> {
    fn new(actor: &'a VirtualActor) -> Self {
        let ear = |side: f32| (Vec3::new(side * 78.0, -15.0, -95.0) - CENTER).normalize();
        HeadShape { actor, ear_dirs: [ear(1.0), ear(-1.0)] }
    }

    /// What the head adds to the actor's skin height (mm); exactly 0 in the exact region.
    fn d(&self, x: f32, y: f32) -> f32 {
        let ax = x.abs();
        let mut d = 0.0;
        // Below y = -32 the actor's paraboloid would keep falling back; the lower face stays upright instead:
        // with y = -32 - r, (y - 5)^2 = (37 + r)^2, so this cancels the fall-off beyond y = -32.
        let r = ramp(-32.0 - y, 10.0);
        d += (74.0 * r + r * r) / 300.0;
        // Jaw: the lower face narrows toward the chin.
        d -= 1.3 * x * x / 120.0 * smoothstep(-45.0, -115.0, y);
        // Under the chin the surface turns back toward the neck.
        let r = ramp(-112.0 - y, 6.0);
        d -= 0.6 * r * r;
        // The sides fall away behind the temples.
        let r = ramp(ax - EXACT_X_MM, 10.0);
        d -= 0.35 * r * r;
        // The forehead recedes toward the crown.
        let r = ramp(y - 50.0, 25.0);
        d -= r * r / 60.0;
        // Nose: a dorsum from y = -6 to the tip at y = -40, the columella back to the subnasale at y = -51.
        if ax < NOSE_HALF_WIDTH_MM + 10.0 && y < NOSE_TOP_MM {
            let rise = smoothstep(NOSE_TOP_MM, -41.0, y).powf(1.2);
            let under = 1.0 - smoothstep(-41.0, -52.0, y);
            let sigma = 4.5 + 4.0 * smoothstep(-15.0, -42.0, y);
            let half = NOSE_HALF_WIDTH_MM - 1.0 + 9.0 * smoothstep(-30.0, -44.0, y);
            let window = 1.0 - smoothstep(0.6 * half, half, ax);
            d += 18.0 * rise * under * gauss(x, sigma) * window;
        }
        // Everything else lies below the eye region.
        let low = smoothstep(-32.0, -40.0, y);
        if low > 0.0 {
            let mut f = 0.0;
            // Alae beside the nose tip.
            f += 5.0 * gauss(ax - 12.0, 4.0) * gauss(y + 46.0, 4.0);
            // Lips: upper and lower, the mouth line between them, the philtrum.
            f += 4.0 * gauss(x, 16.0) * gauss(y + 62.0, 4.5);
            f += 4.5 * gauss(x, 14.0) * gauss(y + 75.0, 4.5);
            f -= 2.5 * gauss(y + 68.5, 1.1) * (1.0 - smoothstep(20.0, 27.0, ax));
            f -= 0.8 * gauss(x, 2.0) * gauss(y + 56.0, 3.0);
            // Labiomental fold and chin.
            f -= 2.0 * gauss(x, 14.0) * gauss(y + 87.0, 3.5);
            f += 5.0 * gauss(x, 15.0) * gauss(y + 102.0, 8.0);
            // Cheeks and the nasolabial folds.
            f += 4.0 * gauss(ax - 34.0, 12.0) * gauss(y + 50.0, 14.0);
            let fold = segment_distance(Vec2::new(ax, y), Vec2::new(17.0, -46.0), Vec2::new(28.0, -71.0));
            f -= 1.5 * gauss(fold, 2.0);
            d += low * f;
        }
        d
    }

    /// The face height field (z, mm).
    fn h(&self, x: f32, y: f32) -> f32 {
        self.actor.rest_skin_z(x, y) + self.d(x, y)
    }

    /// Weight of the back-of-head shape at a face point: 0 over the face, 1 beyond its sides, top and chin.
    fn beta(x: f32, y: f32) -> f32 {
        smoothstep(EXACT_X_MM, 84.0, x.abs()).max(smoothstep(45.0, 100.0, y)).max(smoothstep(-110.0, -140.0, y))
    }

    /// Radius of the back-of-head shape (cranium, neck, ears) in direction `d` from [`CENTER`].
    fn r_base(&self, d: Vec3) -> f32 {
        let q = d / CRANIUM;
        let r_cranium = 1.0 / q.length();
        // Neck: |(t dx / ax, (t dz + CENTER.z - NECK_Z) / az)| = 1, the positive root.
        let oz = CENTER.z - NECK_Z;
        let a = (d.x / NECK_AXES.x).powi(2) + (d.z / NECK_AXES.y).powi(2);
        let b = 2.0 * oz * d.z / (NECK_AXES.y * NECK_AXES.y);
        let c = (oz / NECK_AXES.y).powi(2) - 1.0;
        let r_neck = if a > 1e-9 { (-b + (b * b - 4.0 * a * c).max(0.0).sqrt()) / (2.0 * a) } else { 1e4 };
        let (_, psi) = angles(d);
        let g = smoothstep(-25f32.to_radians(), -50f32.to_radians(), psi);
        let mut r = r_cranium + g * (r_neck.min(1e4) - r_cranium);
        for e in &self.ear_dirs {
            let (pe, se) = angles(*e);
            let (p, s) = angles(d);
            let dp = p - pe;
            let ds = s - se;
            r += 13.0 * gauss(dp, 0.075) * gauss(ds, 0.17);
        }
        r
    }

    /// Distance along direction `d` from [`CENTER`] to the face height field, if the ray crosses it within
    /// 400 mm; `guess` brackets the search near a known point on the ray.
    fn face_hit(&self, d: Vec3, guess: Option<f32>) -> Option<f32> {
        let f = |t: f32| {
            let p = CENTER + d * t;
            p.z - self.h(p.x, p.y)
        };
        let (mut lo, mut hi) = match guess {
            Some(g) if f(g - 4.0) < 0.0 && f(g + 4.0) > 0.0 => (g - 4.0, g + 4.0),
            _ => {
                let mut t = 10.0;
                if f(t) >= 0.0 {
                    return None;
                }
                loop {
                    let next = t + 3.0;
                    if next > 400.0 {
                        return None;
                    }
                    let v = f(next);
                    if v > 0.0 {
                        break (t, next);
                    }
                    t = next;
                }
            }
        };
        for _ in 0..28 {
            let mid = 0.5 * (lo + hi);
            if f(mid) > 0.0 {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        Some(0.5 * (lo + hi))
    }

    /// The surface point in direction `d` from [`CENTER`]; `guess` as for [`HeadShape::face_hit`].
    fn point(&self, d: Vec3, guess: Option<f32>) -> Vec3 {
        let rb = self.r_base(d);
        // Rays that run backward (d.z < 0.1) never see the face.
        let front = smoothstep(0.1, 0.3, d.z);
        if front <= 0.0 {
            return CENTER + d * rb;
        }
        let Some(t) = self.face_hit(d, guess) else { return CENTER + d * rb };
        let p = CENTER + d * t;
        let b = Self::beta(p.x, p.y).max(1.0 - front);
        CENTER + d * (t + b * (rb - t))
    }
}

// ---------------------------------------------------------------------------------------------------------------
// The mesh
// ---------------------------------------------------------------------------------------------------------------

/// Margin points per lid (the canthi shared between the upper and lower lid).
const MARGIN_POINTS: usize = 41;

/// One eye's fissure: the closed margin loop in the frontal plane (upper medial to lateral, lower back).
struct Fissure {
    points: Vec<Vec3>,
}

impl Fissure {
    fn new(actor: &VirtualActor, upper: Lid, lower: Lid) -> Fissure {
        let s = |i: usize| i as f32 / (MARGIN_POINTS - 1) as f32;
        let mut points: Vec<Vec3> = (0..MARGIN_POINTS).map(|i| actor.rest_margin_point(upper, s(i))).collect();
        points.extend((1..MARGIN_POINTS - 1).rev().map(|i| actor.rest_margin_point(lower, s(i))));
        Fissure { points }
    }

    fn xy(&self, i: usize) -> Vec2 {
        let p = self.points[i % self.points.len()];
        Vec2::new(p.x, p.y)
    }

    /// Point-in-polygon (even-odd) in the frontal plane.
    fn contains(&self, p: Vec2) -> bool {
        polygon_contains(self.points.len(), |i| self.xy(i), p)
    }

    fn distance(&self, p: Vec2) -> f32 {
        let (upper, lower) = self.distances(p);
        upper.min(lower)
    }

    /// Distances from `p` to the upper and to the lower margin.
    fn distances(&self, p: Vec2) -> (f32, f32) {
        let n = self.points.len();
        let d = |i: usize| segment_distance(p, self.xy(i), self.xy(i + 1));
        let upper = (0..MARGIN_POINTS - 1).map(d).fold(f32::INFINITY, f32::min);
        let lower = (MARGIN_POINTS - 1..n).map(d).fold(f32::INFINITY, f32::min);
        (upper, lower)
    }

    /// Inside the fissure or within `clearance` of its margin.
    fn excludes(&self, p: Vec2, clearance: f32) -> bool {
        let (lo, hi) = self.bounds();
        if p.x < lo.x - clearance || p.x > hi.x + clearance || p.y < lo.y - clearance || p.y > hi.y + clearance {
            return false;
        }
        self.contains(p) || self.distance(p) < clearance
    }

    fn bounds(&self) -> (Vec2, Vec2) {
        let mut lo = Vec2::splat(f32::INFINITY);
        let mut hi = Vec2::splat(f32::NEG_INFINITY);
        for i in 0..self.points.len() {
            lo = lo.min(self.xy(i));
            hi = hi.max(self.xy(i));
        }
        (lo, hi)
    }
}

/// Skin atlas: longitude stretched toward the face (u' = t - a sin(2 pi t) / (2 pi), 1.6 times the texels
/// per radian at the front than on average, 0.4 times at the back).
const ATLAS_STRETCH: f32 = 0.6;
const SKIN_ATLAS_WIDTH: f32 = 0.75;

fn skin_uv(phi: f32, psi: f32) -> Vec2 {
    let t = (phi + std::f32::consts::PI) / std::f32::consts::TAU;
    let u = t - ATLAS_STRETCH * (std::f32::consts::TAU * t).sin() / std::f32::consts::TAU;
    let v = (psi - PSI_MIN) / (std::f32::consts::FRAC_PI_2 - PSI_MIN);
    Vec2::new(SKIN_ATLAS_WIDTH * u.clamp(0.0, 1.0), v.clamp(0.0, 1.0))
}

/// Inverse of the longitude part of [`skin_uv`]: longitude (radians) of atlas `u` in [0, 0.75].
fn skin_phi(u: f32) -> f32 {
    let target = (u / SKIN_ATLAS_WIDTH).clamp(0.0, 1.0);
    let mut t = target;
    for _ in 0..20 {
        let g = t - ATLAS_STRETCH * (std::f32::consts::TAU * t).sin() / std::f32::consts::TAU - target;
        let dg = 1.0 - ATLAS_STRETCH * (std::f32::consts::TAU * t).cos();
        t = (t - g / dg).clamp(0.0, 1.0);
    }
    t * std::f32::consts::TAU - std::f32::consts::PI
}

/// Eyeball atlas squares: centre (u, v) and half extent (u, v) of eye 0 (left) and 1 (right).
fn eye_square(eye: usize) -> (Vec2, Vec2) {
    let centre = Vec2::new(0.875, if eye == 0 { 0.75 } else { 0.25 });
    (centre, Vec2::new(0.125, 0.25) * 0.98)
}

/// Equal-area azimuthal UV of a globe-frame direction.
fn eye_uv(eye: usize, d: Vec3) -> Vec2 {
    let (c, half) = eye_square(eye);
    let theta = d.z.clamp(-1.0, 1.0).acos();
    let rho = (0.5 * theta).sin();
    let alpha = d.y.atan2(d.x);
    c + half * rho * Vec2::new(alpha.cos(), alpha.sin())
}

struct MeshBuilder {
    positions: Vec<Vec3>,
    uvs: Vec<Vec2>,
    triangles: Vec<[u32; 3]>,
}

/// Builds the default head of `actor` (see the module docs).
pub fn default_head(actor: &VirtualActor, config: &HeadConfig) -> Result<CharacterHead, CharacterError> {
    config.validate()?;
    let shape = HeadShape::new(actor);
    let fissures =
        [Fissure::new(actor, Lid::LeftUpper, Lid::LeftLower), Fissure::new(actor, Lid::RightUpper, Lid::RightLower)];
    let Skin { mesh: mut b, corners, margins, n_exact } = build_skin(&shape, &fissures, config)?;
    let mut parts = vec![Part {
        name: "head".to_string(),
        first_vertex: 0,
        n_vertices: b.positions.len() as u32,
        first_triangle: 0,
        n_triangles: b.triangles.len() as u32,
    }];
    for (k, eye) in actor.eye_geometry().iter().enumerate() {
        let (first_vertex, first_triangle) = (b.positions.len() as u32, b.triangles.len() as u32);
        add_eyeball(&mut b, k, Vec3::from_array(eye.center_mm), &eye.globe);
        parts.push(Part {
            name: if k == 0 { "left_eyeball" } else { "right_eyeball" }.to_string(),
            first_vertex,
            n_vertices: b.positions.len() as u32 - first_vertex,
            first_triangle,
            n_triangles: b.triangles.len() as u32 - first_triangle,
        });
    }
    let normals = vertex_normals(&b.positions, &b.triangles, &parts);
    let mesh = TargetMesh {
        positions_mm: b.positions,
        normals,
        uvs: Some(b.uvs),
        triangles: b.triangles,
        parts,
        source_units: Units::Millimetres,
    };
    let landmarks = Landmarks {
        eye_corners: EyeCorners {
            left_outer: LandmarkSpec::Vertex(corners[0]),
            left_inner: LandmarkSpec::Vertex(corners[1]),
            right_inner: LandmarkSpec::Vertex(corners[2]),
            right_outer: LandmarkSpec::Vertex(corners[3]),
        },
        // The eye region is the actor's own rest skin: its margins are the subject's already, and listing them
        // binds every one of them margin to margin. Unlisted, the margin points between two of the subject's
        // margin vertices landed on the subject's boundary, were left to the extrapolation and lagged behind
        // their neighbours: a saw-toothed slit when the lids closed.
        lid_margins: Some(margins),
    };
    let (albedo_jpeg, albedo_info) = paint_albedo(&shape, &fissures, actor, config)?;
    Ok(CharacterHead {
        mesh,
        landmarks,
        eye_corner_vertices: corners,
        n_eye_region_vertices: n_exact,
        albedo_jpeg,
        albedo_info,
    })
}

/// Points of a hexagonal grid over a rectangle of the frontal plane.
fn hex_grid(x_range: (f32, f32), y_range: (f32, f32), spacing: f32) -> Vec<Vec2> {
    let row = spacing * 0.866_025_4;
    let ny = ((y_range.1 - y_range.0) / row).floor() as usize;
    let nx = ((x_range.1 - x_range.0) / spacing).floor() as usize;
    let mut out = Vec::with_capacity((nx + 1) * (ny + 1));
    for j in 0..=ny {
        let offset = if j % 2 == 1 { 0.5 * spacing } else { 0.0 };
        for i in 0..=nx {
            let x = x_range.0 + i as f32 * spacing + offset;
            if x <= x_range.1 {
                out.push(Vec2::new(x, y_range.0 + j as f32 * row));
            }
        }
    }
    out
}

/// The skin as [`build_skin`] lays it.
struct Skin {
    /// Positions, UVs, triangles.
    mesh: MeshBuilder,
    /// The eye-corner vertices: left outer, left inner, right inner, right outer.
    corners: [u32; 4],
    /// The lid-margin vertices between the corners.
    margins: LidMargins,
    /// The number of exact eye-region vertices (the first ones).
    n_exact: usize,
}

/// The skin of the head (see the module docs).
fn build_skin(shape: &HeadShape<'_>, fissures: &[Fissure; 2], config: &HeadConfig) -> Result<Skin, CharacterError> {
    let mut points = SkinPoints::default();
    let loops = points.add_margins(fissures);
    // Left eye (+X): medial canthus = inner (index 0 of its loop), lateral = outer (index MARGIN_POINTS - 1).
    let corners = [
        loops[0][MARGIN_POINTS - 1] as u32,
        loops[0][0] as u32,
        loops[1][0] as u32,
        loops[1][MARGIN_POINTS - 1] as u32,
    ];
    points.add_exact_grid(shape, fissures, config.fine_spacing_mm);
    let n_exact = points.positions.len();
    points.add_face_grid(shape, fissures, config.medium_spacing_mm);
    let rows = points.add_head_rings(shape, config.coarse_spacing_mm);
    let mut triangles = points.triangulate(&loops, fissures)?;
    // The crown: a fan from the last ring to a pole vertex.
    let (_, top_first, top_n) = *rows.last().ok_or_else(|| CharacterError::internal("no rings".to_string()))?;
    let pole = points.positions.len() as u32;
    points.positions.push(shape.point(Vec3::Y, None));
    points.lon_lat.push(Vec2::new(0.0, std::f32::consts::FRAC_PI_2));
    for k in 0..top_n - 1 {
        triangles.push([(top_first + k) as u32, (top_first + k + 1) as u32, pole]);
    }
    // Outward winding: the surface is radial around the centre, so every outward normal points away from it.
    let SkinPoints { positions, lon_lat } = points;
    for t in &mut triangles {
        let [a, b, c] = t.map(|v| positions[v as usize]);
        if (b - a).cross(c - a).dot((a + b + c) / 3.0 - CENTER) < 0.0 {
            t.swap(1, 2);
        }
    }
    let uvs = lon_lat.iter().map(|ll| skin_uv(ll.x, ll.y)).collect();
    Ok(Skin { mesh: MeshBuilder { positions, uvs, triangles }, corners, margins: margin_lists(&loops), n_exact })
}

/// The lid margins of the two fissure loops (each: the upper margin from the inner corner to the outer one,
/// then the lower margin back), the corners left out.
fn margin_lists(loops: &[Vec<usize>]) -> LidMargins {
    let upper = |l: &Vec<usize>| l[1..MARGIN_POINTS - 1].iter().map(|&v| v as u32).collect();
    let lower = |l: &Vec<usize>| l[MARGIN_POINTS..].iter().map(|&v| v as u32).collect();
    LidMargins {
        left_upper: upper(&loops[0]),
        left_lower: lower(&loops[0]),
        right_upper: upper(&loops[1]),
        right_lower: lower(&loops[1]),
    }
}

/// The skin's points as they are laid: each 3D position and its (longitude, latitude) for the UV (the seam's
/// duplicates differ there).
#[derive(Default)]
struct SkinPoints {
    positions: Vec<Vec3>,
    lon_lat: Vec<Vec2>,
}

impl SkinPoints {
    fn push(&mut self, p: Vec3) {
        let (phi, psi) = angles((p - CENTER).normalize());
        self.positions.push(p);
        self.lon_lat.push(Vec2::new(phi, psi));
    }

    /// The fissure loops, exactly the actor's rest margins: the point indices of each loop.
    fn add_margins(&mut self, fissures: &[Fissure; 2]) -> Vec<Vec<usize>> {
        let mut loops: Vec<Vec<usize>> = Vec::new();
        for f in fissures {
            let mut ring = Vec::new();
            for p in &f.points {
                ring.push(self.positions.len());
                self.push(*p);
            }
            loops.push(ring);
        }
        loops
    }

    /// A fine grid (`spacing` mm) over the exact eye region: the actor's skin surface itself.
    fn add_exact_grid(&mut self, shape: &HeadShape<'_>, fissures: &[Fissure; 2], spacing: f32) {
        let excluded = |p: Vec2, clearance: f32| fissures.iter().any(|f| f.excludes(p, clearance));
        for p in hex_grid((-EXACT_X_MM, EXACT_X_MM), EXACT_Y_MM, spacing) {
            if in_exact_region(p.x, p.y) && !excluded(p, 0.45 * spacing) {
                self.push(Vec3::new(p.x, p.y, shape.actor.rest_skin_z(p.x, p.y)));
            }
        }
    }

    /// A medium grid (`spacing` mm) over the rest of the face, projected onto the head along the rays from the
    /// centre.
    fn add_face_grid(&mut self, shape: &HeadShape<'_>, fissures: &[Fissure; 2], spacing: f32) {
        let excluded = |p: Vec2, clearance: f32| fissures.iter().any(|f| f.excludes(p, clearance));
        for p in hex_grid((-FACE_X_MM, FACE_X_MM), FACE_Y_MM, spacing) {
            if exact_region_distance(p.x, p.y) < 0.6 * spacing || excluded(p, 0.6 * spacing) {
                continue;
            }
            let guess_point = Vec3::new(p.x, p.y, shape.h(p.x, p.y));
            let d = (guess_point - CENTER).normalize();
            self.push(shape.point(d, Some((guess_point - CENTER).length())));
        }
    }

    /// Rings over the rest of the head, metric-adapted: about `spacing` mm between rings and along each ring.
    /// Per ring: its latitude, its first point and its number of points (with the seam twin).
    fn add_head_rings(&mut self, shape: &HeadShape<'_>, spacing: f32) -> Vec<(f32, usize, usize)> {
        use std::f32::consts::{PI, TAU};
        let ring_point = |phi: f32, psi: f32| shape.point(direction(phi, psi), None);
        let mut rows: Vec<(f32, usize, usize)> = Vec::new();
        let mut psi = PSI_MIN;
        loop {
            let probe = [0.0f32, 1.5, 3.1, -1.5];
            let circumference: f32 = {
                let n = 48;
                let pts: Vec<Vec3> = (0..n).map(|k| ring_point(-PI + TAU * k as f32 / n as f32, psi)).collect();
                (0..n).map(|k| pts[k].distance(pts[(k + 1) % n])).sum()
            };
            let n = ((circumference / spacing).ceil() as usize).max(6);
            let first = self.positions.len();
            let seam = ring_point(-PI, psi);
            for k in 0..=n {
                let phi = -PI + TAU * k as f32 / n as f32;
                // Both ends of the ring are the same point (the UV seam at the back of the head).
                let p = if k == 0 || k == n { seam } else { ring_point(phi, psi) };
                let front = p.z > -40.0;
                let covered = front
                    && (face_region_distance(p.x, p.y) < 0.6 * spacing
                        || exact_region_distance(p.x, p.y) < 0.6 * spacing);
                // Keep the seam pair always (it bounds the triangulation).
                if covered && k != 0 && k != n {
                    continue;
                }
                self.positions.push(p);
                self.lon_lat.push(Vec2::new(if k == n { PI } else { phi }, psi));
            }
            rows.push((psi, first, self.positions.len() - first));
            if psi >= PSI_MAX {
                break;
            }
            // Next latitude: the largest rate of change of the surface point among a few longitudes.
            let h = 1e-3;
            let rate = probe
                .iter()
                .map(|&phi| ring_point(phi, psi + h).distance(ring_point(phi, psi)) / h)
                .fold(1.0f32, f32::max);
            psi = (psi + spacing / rate).min(PSI_MAX);
        }
        rows
    }

    /// Constrained Delaunay triangulation in the sinusoidal projection, the margin loops as constraints; the
    /// triangles inside the fissures are left out.
    fn triangulate(&self, loops: &[Vec<usize>], fissures: &[Fissure; 2]) -> Result<Vec<[u32; 3]>, CharacterError> {
        use spade::{ConstrainedDelaunayTriangulation, Point2, Triangulation};
        let positions = &self.positions;
        let param = |i: usize| -> Vec2 {
            let ll = self.lon_lat[i];
            Vec2::new(ll.x * ll.y.cos(), ll.y)
        };
        let mut cdt: ConstrainedDelaunayTriangulation<Point2<f64>> = ConstrainedDelaunayTriangulation::new();
        let mut index_of: Vec<u32> = Vec::new();
        let mut handles = Vec::with_capacity(positions.len());
        for i in 0..positions.len() {
            let q = param(i);
            let h = cdt
                .insert(Point2::new(q.x as f64, q.y as f64))
                .map_err(|e| CharacterError::internal(format!("triangulation insert: {e:?}")))?;
            if h.index() >= index_of.len() {
                index_of.resize(h.index() + 1, u32::MAX);
            }
            if index_of[h.index()] != u32::MAX {
                return Err(CharacterError::internal(format!(
                    "two skin points coincide in the parametrization at {i}"
                )));
            }
            index_of[h.index()] = i as u32;
            handles.push(h);
        }
        for ring in loops {
            for k in 0..ring.len() {
                let (a, b) = (handles[ring[k]], handles[ring[(k + 1) % ring.len()]]);
                if cdt.can_add_constraint(a, b) {
                    cdt.add_constraint(a, b);
                } else {
                    return Err(CharacterError::internal("a lid margin edge crosses another constraint".to_string()));
                }
            }
        }
        let mut triangles: Vec<[u32; 3]> = Vec::with_capacity(2 * positions.len());
        for face in cdt.inner_faces() {
            let ids = face.vertices().map(|v| index_of[v.fix().index()]);
            if ids.contains(&u32::MAX) {
                continue;
            }
            let c = (positions[ids[0] as usize] + positions[ids[1] as usize] + positions[ids[2] as usize]) / 3.0;
            if c.z > -40.0 && fissures.iter().any(|f| f.contains(Vec2::new(c.x, c.y))) {
                continue;
            }
            triangles.push(ids);
        }
        Ok(triangles)
    }
}

/// Appends one eyeball: rings of constant angle from the optical axis (+Z), equal areas apart. Equal areas keep
/// the cornea's share of the vertices at its share of the surface (7 %): `detect_eyeballs` fits a sphere to
/// the vertices, and the bulge pulls that fit forward by 0.08 mm this way, 0.33 mm with rings packed over the
/// cornea.
fn add_eyeball(b: &mut MeshBuilder, eye: usize, center: Vec3, globe: &GlobeShape) {
    const RINGS: usize = 48;
    const SEGMENTS: usize = 60;
    let first = b.positions.len() as u32;
    let add = |d: Vec3, b: &mut MeshBuilder| {
        b.positions.push(center + globe.surface_point(d));
        b.uvs.push(eye_uv(eye, d));
    };
    add(Vec3::Z, b);
    for i in 1..RINGS {
        let theta = (1.0 - 2.0 * i as f32 / RINGS as f32).clamp(-1.0, 1.0).acos();
        for k in 0..SEGMENTS {
            let alpha = std::f32::consts::TAU * k as f32 / SEGMENTS as f32;
            add(Vec3::new(theta.sin() * alpha.cos(), theta.sin() * alpha.sin(), theta.cos()), b);
        }
    }
    add(-Vec3::Z, b);
    let back = b.positions.len() as u32 - 1;
    let ring = |i: usize, k: usize| first + 1 + ((i - 1) * SEGMENTS + k % SEGMENTS) as u32;
    let mut tris = Vec::new();
    for k in 0..SEGMENTS {
        tris.push([first, ring(1, k), ring(1, k + 1)]);
        tris.push([back, ring(RINGS - 1, k + 1), ring(RINGS - 1, k)]);
    }
    for i in 1..RINGS - 1 {
        for k in 0..SEGMENTS {
            tris.push([ring(i, k), ring(i + 1, k), ring(i + 1, k + 1)]);
            tris.push([ring(i, k), ring(i + 1, k + 1), ring(i, k + 1)]);
        }
    }
    for mut t in tris {
        let [p0, p1, p2] = t.map(|v| b.positions[v as usize]);
        if (p1 - p0).cross(p2 - p0).dot((p0 + p1 + p2) / 3.0 - center) < 0.0 {
            t.swap(1, 2);
        }
        b.triangles.push(t);
    }
}

/// Area-weighted vertex normals; vertices at the same position within a part (the skin's UV seam) share one.
fn vertex_normals(positions: &[Vec3], triangles: &[[u32; 3]], parts: &[Part]) -> Vec<Vec3> {
    use std::collections::HashMap;
    let mut canonical: Vec<u32> = (0..positions.len() as u32).collect();
    for part in parts {
        let mut seen: HashMap<[u32; 3], u32> = HashMap::new();
        for v in part.first_vertex..part.first_vertex + part.n_vertices {
            let key = positions[v as usize].to_array().map(f32::to_bits);
            canonical[v as usize] = *seen.entry(key).or_insert(v);
        }
    }
    let sum = face_normal_sums(positions, triangles, Some(&canonical), |n| n);
    (0..positions.len()).map(|v| sum[canonical[v] as usize].normalize_or(Vec3::Z)).collect()
}

// ---------------------------------------------------------------------------------------------------------------
// The albedo
// ---------------------------------------------------------------------------------------------------------------

fn hash(seed: u32, x: i32, y: i32, z: i32) -> f32 {
    let mut h = seed
        ^ (x as u32).wrapping_mul(0x8da6_b343)
        ^ (y as u32).wrapping_mul(0xd816_3841)
        ^ (z as u32).wrapping_mul(0xcb1a_b31f);
    h ^= h >> 13;
    h = h.wrapping_mul(0x5bd1_e995);
    h ^= h >> 15;
    h = h.wrapping_mul(0x2c1b_3c6d);
    h ^= h >> 12;
    h as f32 / u32::MAX as f32
}

/// Value noise in [0, 1] of a 3D point (unit lattice), smooth.
fn noise(seed: u32, p: Vec3) -> f32 {
    let f = p.floor();
    let t = p - f;
    let t = t * t * (Vec3::splat(3.0) - 2.0 * t);
    let (x, y, z) = (f.x as i32, f.y as i32, f.z as i32);
    let c = |dx: i32, dy: i32, dz: i32| hash(seed, x + dx, y + dy, z + dz);
    let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
    let x00 = lerp(c(0, 0, 0), c(1, 0, 0), t.x);
    let x10 = lerp(c(0, 1, 0), c(1, 1, 0), t.x);
    let x01 = lerp(c(0, 0, 1), c(1, 0, 1), t.x);
    let x11 = lerp(c(0, 1, 1), c(1, 1, 1), t.x);
    lerp(lerp(x00, x10, t.y), lerp(x01, x11, t.y), t.z)
}

/// Fractal noise in about [-1, 1]: `octaves` of [`noise`] from `scale_mm`.
fn fbm(seed: u32, p: Vec3, scale_mm: f32, octaves: u32) -> f32 {
    let (mut sum, mut amp, mut total, mut q) = (0.0, 1.0, 0.0, p / scale_mm);
    for o in 0..octaves {
        sum += amp * (noise(seed.wrapping_add(o * 7919), q) * 2.0 - 1.0);
        total += amp;
        amp *= 0.5;
        q *= 2.03;
    }
    sum / total
}

struct Painter<'a> {
    seed: u32,
    ear_dirs: [Vec3; 2],
    fissures: &'a [Fissure; 2],
    eye_centers: [Vec3; 2],
    globes: [GlobeShape; 2],
}

impl Painter<'_> {
    /// Skin colour (sRGB, 0..1) at a point of the head.
    fn skin(&self, p: Vec3) -> Vec3 {
        let s = self.seed;
        let (x, y, ax) = (p.x, p.y, p.x.abs());
        let dir = (p - CENTER).normalize();
        let front = smoothstep(0.05, 0.45, dir.z);
        let mut c = Vec3::new(0.80, 0.61, 0.51);
        // Low-frequency variation of tone and redness.
        let low = fbm(s, p, 30.0, 3);
        c *= 1.0 + 0.05 * low;
        let blotch = fbm(s ^ 0x51, p, 12.0, 2);
        c += Vec3::new(0.025, -0.01, -0.01) * blotch;
        // Pores and fine grain.
        let pore = noise(s ^ 0x77, p / 0.55);
        c *= 1.0 - 0.07 * smoothstep(0.72, 0.92, pore);
        c *= 1.0 + 0.025 * (noise(s ^ 0x99, p / 0.25) - 0.5);
        // Cheeks, nose tip and ears a little redder.
        let flush =
            0.9 * gauss(ax - 38.0, 11.0) * gauss(y + 34.0, 11.0) * front + 0.5 * gauss(x, 7.0) * gauss(y + 40.0, 6.0);
        let ear = gauss(ax - 80.0, 8.0) * gauss(y + 15.0, 18.0) * smoothstep(-0.3, 0.0, -dir.z.abs() + 0.3);
        c = c.lerp(Vec3::new(0.80, 0.50, 0.45), (0.35 * flush + 0.3 * ear).clamp(0.0, 1.0));
        // Lips: vermilion between the lip lines, the mouth line darker.
        if front > 0.5 && (-85.0..-55.0).contains(&y) && ax < 30.0 {
            let w = (1.0 - (x / 25.0).powi(2)).max(0.0).sqrt();
            let top = -68.5 + 5.5 * w;
            let bottom = -68.5 - 6.5 * w;
            let lip = smoothstep(top + 0.8, top - 0.8, y) * smoothstep(bottom - 0.8, bottom + 0.8, y) * front;
            c = c.lerp(Vec3::new(0.70, 0.38, 0.38) * (1.0 + 0.05 * low), lip);
            let line = gauss(y + 68.5, 0.45) * (1.0 - smoothstep(22.0, 26.0, ax));
            c = c.lerp(Vec3::new(0.33, 0.16, 0.16), 0.8 * line);
        }
        // Nostrils on the underside of the nose.
        let nostril = gauss(ax - 6.5, 2.0) * gauss(y + 49.0, 1.6) * smoothstep(15.5, 18.0, p.z);
        c = c.lerp(Vec3::new(0.25, 0.12, 0.10), 0.85 * nostril);
        // Around the eyes.
        for (k, f) in self.fissures.iter().enumerate() {
            let e = self.eye_centers[k];
            let (lx, ly) = ((x - e.x) * e.x.signum(), y - e.y);
            if lx.abs() > 40.0 || !(-25.0..40.0).contains(&ly) || front < 0.5 {
                continue;
            }
            let q = Vec2::new(x, y);
            // Lash lines: a dark line along each margin, strong on the upper lid.
            let (d_upper, d_lower) = f.distances(q);
            let lash = 0.85 * gauss(d_upper, 0.45) + 0.4 * gauss(d_lower, 0.3);
            // Upper lid crease about 7 mm above the margin, and a slightly darker lid between them.
            let crease_d = ((lx - 1.0) / 16.5).powi(2) + ((ly - 1.0) / 10.0).powi(2);
            let crease = gauss(crease_d.sqrt() - 1.0, 0.05) * smoothstep(1.0, 4.0, ly);
            let lid = (1.0 - smoothstep(0.85, 1.05, crease_d.sqrt())) * smoothstep(3.0, 6.0, ly);
            // Under-eye shadow.
            let under = gauss(lx - 1.0, 10.0) * gauss(ly + 8.0, 3.5);
            c *= 1.0 - 0.12 * crease - 0.05 * lid - 0.07 * under;
            c = c.lerp(Vec3::new(0.12, 0.08, 0.07), lash.clamp(0.0, 0.9));
            // Brows: an arc from above the inner canthus to beyond the outer one, hairs streaked along it.
            let t = ((lx + 13.0) / 40.0).clamp(0.0, 1.0);
            let centre_y = 14.0 + 6.0 * (std::f32::consts::PI * (0.15 + 0.7 * t)).sin() - 2.0 * t;
            let half = 3.2 - 1.6 * t;
            let along = smoothstep(-15.0, -11.0, lx) * (1.0 - smoothstep(24.0, 30.0, lx));
            let across = 1.0 - smoothstep(half - 0.8, half + 0.8, (ly - centre_y).abs());
            let hairs = noise(s ^ 0xB0 ^ k as u32, Vec3::new(lx * 0.35, ly * 2.8, 0.0));
            let brow = along * across * (0.55 + 0.45 * smoothstep(0.3, 0.7, hairs));
            c = c.lerp(Vec3::new(0.27, 0.19, 0.14), brow.clamp(0.0, 1.0));
        }
        // Hair above the hairline: low at the back, above the ears at the sides, high over the forehead.
        let ear_zone = self.ear_dirs.iter().map(|e| gauss(dir.angle_between(*e), 0.35)).fold(0.0, f32::max);
        let hairline = -45.0 + 127.0 * smoothstep(-0.2, 0.55, dir.z) + 0.004 * x * x * front + 45.0 * ear_zone;
        let hair = smoothstep(hairline - 2.0, hairline + 3.0, y);
        if hair > 0.0 {
            let streak = noise(s ^ 0xC3, Vec3::new(p.x * 0.25, p.y * 1.5, p.z * 0.25) + p / 3.0);
            let hc = Vec3::new(0.17, 0.11, 0.08) * (0.75 + 0.5 * streak);
            c = c.lerp(hc, hair);
        }
        c.clamp(Vec3::ZERO, Vec3::ONE)
    }

    /// Eyeball colour at globe-frame direction `d` (optical axis +Z).
    fn eye(&self, eye: usize, d: Vec3) -> Vec3 {
        let s = self.seed ^ (0xE0 + eye as u32);
        let g = &self.globes[eye];
        let theta = d.z.clamp(-1.0, 1.0).acos();
        let r = g.radius_mm_at(theta);
        // Distance from the optical axis on the iris plane (mm), and the angle around it.
        let rho = r * theta.sin();
        let alpha = d.y.atan2(d.x);
        let p = d * 12.0;
        // Sclera: white, a little warmer toward the back, faint red veins that thin toward the limbus.
        let mut sclera = Vec3::new(0.93, 0.91, 0.88) * (1.0 - 0.03 * fbm(s, p, 4.0, 2));
        let vein = 1.0 - (fbm(s ^ 0x11, p, 2.5, 3).abs() * 14.0).min(1.0);
        let vein_weight = smoothstep(0.6, 1.4, theta) * 0.55;
        sclera = sclera.lerp(Vec3::new(0.75, 0.32, 0.30), vein * vein_weight);
        sclera = sclera.lerp(Vec3::new(0.88, 0.70, 0.66), smoothstep(1.0, 1.6, theta) * 0.35);
        let limbus = g.limbus_radius_mm;
        if theta > 1.2 || rho > limbus + 0.6 {
            return sclera;
        }
        // Iris: blue-grey radial fibres, a lighter collarette, a dark limbal ring; pupil 1.8 mm in radius.
        let t = (rho / limbus).clamp(0.0, 1.0);
        let fibres = noise(s ^ 0x23, Vec3::new(alpha * 28.0, t * 3.0, 0.0)) * 0.6
            + noise(s ^ 0x29, Vec3::new(alpha * 70.0, t * 6.0, 1.0)) * 0.4;
        let mut iris = Vec3::new(0.30, 0.42, 0.52).lerp(Vec3::new(0.52, 0.62, 0.68), fibres);
        let collarette = gauss(t - 0.45, 0.06);
        iris = iris.lerp(Vec3::new(0.55, 0.48, 0.32), 0.45 * collarette);
        iris *= 1.0 - 0.55 * smoothstep(0.8, 1.0, t);
        let pupil_mm = 1.8;
        let pupil = 1.0 - smoothstep(pupil_mm - 0.12, pupil_mm + 0.12, rho);
        let iris = iris.lerp(Vec3::new(0.02, 0.02, 0.025), pupil);
        let into_sclera = smoothstep(limbus - 0.15, limbus + 0.45, rho);
        iris.lerp(sclera, into_sclera)
    }
}

/// Paints the albedo: the skin atlas from a table of surface points, the eyeballs from their directions.
fn paint_albedo(
    shape: &HeadShape<'_>,
    fissures: &[Fissure; 2],
    actor: &VirtualActor,
    config: &HeadConfig,
) -> Result<(Vec<u8>, TextureInfo), CharacterError> {
    let (w, h) = (config.albedo_width as usize, config.albedo_width as usize / 2);
    let skin_w = (SKIN_ATLAS_WIDTH * w as f32).round() as usize;
    // Surface points on a (u, v) grid of the skin atlas, interpolated per texel.
    let (tw, th) = (257usize, 129usize);
    let mut table = vec![Vec3::ZERO; tw * th];
    std::thread::scope(|scope| {
        let chunks: Vec<&mut [Vec3]> = table.chunks_mut(tw * th.div_ceil(threads())).collect();
        let rows_per = th.div_ceil(threads());
        for (c, chunk) in chunks.into_iter().enumerate() {
            scope.spawn(move || {
                for (i, out) in chunk.iter_mut().enumerate() {
                    let (j, k) = (c * rows_per + i / tw, i % tw);
                    let u = SKIN_ATLAS_WIDTH * k as f32 / (tw - 1) as f32;
                    let v = j as f32 / (th - 1) as f32;
                    let psi = PSI_MIN + v * (std::f32::consts::FRAC_PI_2 - PSI_MIN);
                    *out = shape.point(direction(skin_phi(u), psi.min(std::f32::consts::FRAC_PI_2 - 1e-4)), None);
                }
            });
        }
    });
    let eyes = actor.eye_geometry();
    let painter = Painter {
        seed: (config.seed as u32) ^ ((config.seed >> 32) as u32) ^ 0x6A5E_0001,
        ear_dirs: shape.ear_dirs,
        fissures,
        eye_centers: eyes.map(|e| Vec3::from_array(e.center_mm)),
        globes: eyes.map(|e| e.globe),
    };
    let mut pixels = vec![0u8; w * h * 3];
    let rows_per = h.div_ceil(threads());
    std::thread::scope(|scope| {
        for (c, chunk) in pixels.chunks_mut(w * 3 * rows_per).enumerate() {
            let (painter, table) = (&painter, &table);
            scope.spawn(move || {
                for (i, px) in chunk.chunks_exact_mut(3).enumerate() {
                    let (row, col) = (c * rows_per + i / w, i % w);
                    let u = (col as f32 + 0.5) / w as f32;
                    let v = 1.0 - (row as f32 + 0.5) / h as f32;
                    let colour = if col < skin_w {
                        let fx = (u / SKIN_ATLAS_WIDTH).clamp(0.0, 1.0) * (tw - 1) as f32;
                        let fy = v.clamp(0.0, 1.0) * (th - 1) as f32;
                        let (x0, y0) = ((fx as usize).min(tw - 2), (fy as usize).min(th - 2));
                        let (ax, ay) = (fx - x0 as f32, fy - y0 as f32);
                        let at = |x: usize, y: usize| table[y * tw + x];
                        let p =
                            at(x0, y0).lerp(at(x0 + 1, y0), ax).lerp(at(x0, y0 + 1).lerp(at(x0 + 1, y0 + 1), ax), ay);
                        painter.skin(p)
                    } else {
                        let eye = if v >= 0.5 { 0 } else { 1 };
                        let (centre, half) = eye_square(eye);
                        let q = (Vec2::new(u, v) - centre) / half;
                        let rho = q.length().min(1.0);
                        let theta = 2.0 * rho.asin();
                        let alpha = q.y.atan2(q.x);
                        let d = Vec3::new(theta.sin() * alpha.cos(), theta.sin() * alpha.sin(), theta.cos());
                        painter.eye(eye, d)
                    };
                    for (o, ch) in px.iter_mut().zip(colour.to_array()) {
                        *o = (ch.clamp(0.0, 1.0) * 255.0).round() as u8;
                    }
                }
            });
        }
    });
    let jpeg = encode_rgb_jpeg(&pixels, w as u32, h as u32, ALBEDO_JPEG_QUALITY)?;
    Ok((jpeg, TextureInfo::albedo(w as u32, h as u32)))
}

/// JPEG quality of the characters' albedo (libjpeg's scale of the standard tables; the encoder keeps full
/// chroma resolution, 4:4:4). At 85 the ICT face's 1536^2 albedo is 0.23 MB instead of the PNG's 1.59 MB and
/// decodes within 1.5 levels of 255 a channel on average of the painted texels (tested in `ict.rs`).
pub const ALBEDO_JPEG_QUALITY: u8 = 85;

/// JPEG quality of the skin detail map, higher than the albedo's: its red channel is a height whose
/// screen-space gradient bumps the normal, so its error shows more than a colour's, and its channels are not
/// colours (4:4:4 keeps them at full resolution). At 90 the face's 768^2 map is 0.28 MB instead of 0.74 MB.
pub const DETAIL_JPEG_QUALITY: u8 = 90;

/// An 8-bit RGB image (rows top first) as a baseline JPEG at `quality` (1..=100), chroma not subsampled.
pub(crate) fn encode_rgb_jpeg(pixels: &[u8], w: u32, h: u32, quality: u8) -> Result<Vec<u8>, CharacterError> {
    use image::ImageEncoder;
    let mut jpeg = Vec::new();
    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut jpeg, quality)
        .write_image(pixels, w, h, image::ExtendedColorType::Rgb8)
        .map_err(|e| CharacterError::internal(format!("texture jpeg: {e}")))?;
    Ok(jpeg)
}

fn threads() -> usize {
    std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1).clamp(1, 8)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::capture::actor::ActorConfig;

    fn small() -> HeadConfig {
        HeadConfig { fine_spacing_mm: 2.0, medium_spacing_mm: 3.0, coarse_spacing_mm: 5.0, albedo_width: 256, seed: 1 }
    }

    #[test]
    fn offsets_vanish_in_the_eye_region_and_start_smoothly() {
        let actor = VirtualActor::new(ActorConfig::default()).unwrap();
        let shape = HeadShape::new(&actor);
        for i in 0..=60 {
            for j in 0..=30 {
                let (x, y) = (-66.0 + 2.2 * i as f32, -32.0 + 70.0 * j as f32 / 30.0);
                if in_exact_region(x, y) {
                    assert_eq!(shape.d(x, y), 0.0, "D at ({x}, {y})");
                    assert_eq!(HeadShape::beta(x, y), 0.0, "beta at ({x}, {y})");
                }
            }
        }
        // 0.5 mm outside the region the offset is still tiny (C1 start: quadratic in the distance).
        for (x, y) in [(0.0, 38.5), (66.5, 0.0), (30.0, -32.5)] {
            assert!(shape.d(x, y).abs() < 0.05, "D at ({x}, {y}) = {}", shape.d(x, y));
        }
    }

    #[test]
    fn skin_atlas_longitude_inverts() {
        for i in 0..=20 {
            let phi = -3.1 + 6.2 * i as f32 / 20.0;
            let uv = skin_uv(phi, 0.0);
            assert!((skin_phi(uv.x) - phi).abs() < 1e-4, "{phi}");
        }
    }

    #[test]
    fn bad_settings_are_named() {
        let actor = VirtualActor::new(ActorConfig::default()).unwrap();
        let e = default_head(&actor, &HeadConfig { fine_spacing_mm: 0.1, ..small() }).unwrap_err();
        assert_eq!(e.kind, CharacterErrorKind::BadConfig);
        assert!(e.message.contains("fine_spacing_mm"), "{e}");
    }
}
