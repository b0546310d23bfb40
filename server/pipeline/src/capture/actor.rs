//! The virtual actor: a procedural subject and capture studio (the paper's Appendix A) that writes capture
//! sets in the format a real tracking pipeline would.
//!
//! Everything is deterministic from a seed. The ground truth is deliberately not linear, so the linear models
//! fitted from it have a real, measurable residual:
//! - the lid margins ride on the globe: their midpoints sit at an angle on a circle around the globe centre
//!   that follows vertical gaze about 1:1 for the upper lid (less upward than downward) and about 1:3 for the
//!   lower lid (Becker and Fuchs 1988 via `FACTS.md`); heights are sines of those angles;
//! - the margins wrap over the rotated non-spherical globe, so the corneal bulge lifts the upper lid (and
//!   pushes the lower lid down) where the cornea is under it, which moves with horizontal gaze;
//! - the closing factor and AU43 close the lids along the globe, with the lower lid moving medially (Trutoiu
//!   et al. 2011);
//! - skin displacement decays from the lid margin toward brow and cheek and saturates (tanh), action units act
//!   with saturating strength: AU1/AU2 raise the inner/outer brow, AU4 lowers and gathers the brows, AU5 raises
//!   the upper lid, AU43 closes the eye, AU44 raises the lower lid and pulls the lateral skin in;
//! - skin slides on the skull surface (a smooth maximum of the face and the globe plus lid thickness), and the
//!   perspective modeling camera adds parallax.
//!
//! Head coordinates, mm: +X toward the subject's left, +Y up, +Z out of the face; globe centres at
//! (+-31.75, 0, -12) (interpupillary distance 63.5 mm, `FACTS.md`).

use glam::{Vec2, Vec3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

use gazeskin_shared::ActionUnit;
use gazeskin_shared::fick::{listing_torsion, try_direction_to_fick};
use gazeskin_shared::gaze::{Expression, Eye, GAZE_LAYOUT_VERSION, GAZE_LEN, Gaze};
use gazeskin_shared::globe::GlobeShape;
use gazeskin_shared::model::{EyeGeometry, Lid, SkinMesh, TriMesh};
use gazeskin_shared::{ModelingCamera, fick};

use crate::capture::tracking::SplineFitter;
use crate::capture::{CAPTURE_FORMAT_VERSION, CAPTURE_MAGIC, CaptureFrame, CaptureSet, FrameKind};
use crate::geometry::{gauss, smoothstep};

const DEG: f32 = std::f32::consts::PI / 180.0;

/// Samples the tracker takes along each lid margin.
const MARGIN_SAMPLES: usize = 61;

/// The closing factors of a blink's 7 frames: fast closing, a closed frame, slower opening (Trutoiu et al.
/// 2011).
const BLINK_CLOSING: [f32; 7] = [0.85, 0.55, 0.25, 0.05, 0.0, 0.3, 0.7];

/// Settings of one capture session.
#[derive(Clone, Debug, PartialEq)]
pub struct ActorConfig {
    /// Seed of everything random: the subject's small asymmetries, the gaze targets, the noise.
    pub seed: u64,
    /// Spline control points per lid (the paper: 17 to 22).
    pub n_control_points: usize,
    /// Tracking noise of skin vertices and lid samples: standard deviation per coordinate (mm in u).
    pub tracking_noise_mm: f32,
    /// Noise of the measured apertures g4, g5 (mm).
    pub aperture_noise_mm: f32,
    /// Noise of the eye tracker's Fick angles (degrees).
    pub gaze_noise_deg: f32,
    /// Spacing of the skin mesh grid (mm); 2.9 mm gives about 1000 vertices.
    pub skin_spacing_mm: f32,
    /// Distance from the eyes to the gaze-target screen (mm).
    pub screen_distance_mm: f32,
    /// Random-gaze frames besides the target grid.
    pub n_random_gaze_frames: usize,
    /// Number of blinks (7 frames each), both eyes closing together.
    pub n_blinks: usize,
    /// Number of winks (7 frames each): one eye closes as in a blink while the other stays open, the left and
    /// the right eye in turn.
    pub n_winks: usize,
}

impl ActorConfig {
    /// Checks the settings; the message says which one is wrong.
    pub fn validate(&self) -> Result<(), String> {
        let noise = [
            ("tracking_noise_mm", self.tracking_noise_mm),
            ("aperture_noise_mm", self.aperture_noise_mm),
            ("gaze_noise_deg", self.gaze_noise_deg),
        ];
        for (name, v) in noise {
            if !(v.is_finite() && (0.0..=10.0).contains(&v)) {
                return Err(format!("{name} is {v}; it must be between 0 and 10"));
            }
        }
        if !(4..=22).contains(&self.n_control_points) {
            return Err(format!(
                "n_control_points is {}; it must be between 4 and 22 (the paper uses 17 to 22)",
                self.n_control_points
            ));
        }
        if !(self.skin_spacing_mm.is_finite() && (1.0..=20.0).contains(&self.skin_spacing_mm)) {
            return Err(format!("skin_spacing_mm is {}; it must be between 1 and 20", self.skin_spacing_mm));
        }
        if !(self.screen_distance_mm.is_finite() && (100.0..=5000.0).contains(&self.screen_distance_mm)) {
            return Err(format!("screen_distance_mm is {}; it must be between 100 and 5000", self.screen_distance_mm));
        }
        if self.n_random_gaze_frames > 10_000 || self.n_blinks > 1_000 || self.n_winks > 1_000 {
            return Err("at most 10000 random gaze frames, 1000 blinks and 1000 winks".to_string());
        }
        Ok(())
    }
}

impl Default for ActorConfig {
    fn default() -> Self {
        ActorConfig {
            seed: 1,
            n_control_points: 19,
            tracking_noise_mm: 0.05,
            aperture_noise_mm: 0.05,
            gaze_noise_deg: 0.15,
            skin_spacing_mm: 2.9,
            screen_distance_mm: 650.0,
            n_random_gaze_frames: 120,
            n_blinks: 12,
            n_winks: 12,
        }
    }
}

/// What the subject does in one frame: the truth behind a capture frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActorState {
    /// Fick (horizontal, vertical) angles per eye (radians); torsion follows Listing's law.
    pub gaze: [(f32, f32); 2],
    /// Closing factor c per eye: 1 open, 0 closed.
    pub closing: [f32; 2],
    /// Action-unit strengths in gaze-vector order.
    pub aus: [f32; ActionUnit::COUNT],
}

impl ActorState {
    /// Primary gaze, open eyes, neutral face.
    pub const REST: ActorState = ActorState { gaze: [(0.0, 0.0); 2], closing: [1.0; 2], aus: [0.0; 6] };

    fn au(&self, au: ActionUnit) -> f32 {
        self.aus[au.idx()].clamp(0.0, 1.0)
    }
}

/// Noise-free geometry of one frame in physical space.
#[derive(Clone, Debug)]
pub struct TruthFrame {
    /// Sampled lid margins, [`Lid::ALL`] order, `MARGIN_SAMPLES` points each (medial to lateral).
    pub margins: [Vec<Vec3>; 4],
    /// Skin vertex positions (mm).
    pub skin_mm: Vec<Vec3>,
    /// Measured apertures (upper, lower) per eye (mm), noise-free.
    pub apertures_mm: [(f32, f32); 2],
}

/// Lid margins of one state sampled densely along s, for the per-vertex skin field.
#[derive(Clone, Debug)]
struct MarginTable {
    lids: [Vec<Vec3>; 4],
}

/// Samples of [`MarginTable`] along each margin (linear interpolation between them is below 0.01 mm).
const TABLE_SAMPLES: usize = 241;

impl MarginTable {
    fn at(&self, lid: Lid, s: f32) -> Vec3 {
        let pts = &self.lids[lid.idx()];
        let x = s.clamp(0.0, 1.0) * (TABLE_SAMPLES - 1) as f32;
        let i = (x.floor() as usize).min(TABLE_SAMPLES - 2);
        pts[i].lerp(pts[i + 1], x - i as f32)
    }
}

/// Per-eye anatomy of the actor (with the subject's small asymmetries).
#[derive(Clone, Copy, Debug)]
struct EyeAnatomy {
    side: f32,
    center: Vec3,
    globe: GlobeShape,
    /// Medial and lateral canthus: (lateral offset from the globe centre, height), mm.
    medial: Vec2,
    lateral: Vec2,
    /// Rest midpoint angles of upper and lower margin on the lid circle (radians, from the globe centre).
    upper_rest_angle: f32,
    lower_rest_angle: f32,
    /// Closed-lid plane height relative to the globe centre (mm).
    closed_y: f32,
}

/// The procedural subject.
#[derive(Clone, Debug)]
pub struct VirtualActor {
    config: ActorConfig,
    camera: ModelingCamera,
    eyes: [EyeAnatomy; 2],
    lid_thickness_mm: f32,
    skin_rest: Vec<Vec3>,
    skin_triangles: Vec<u32>,
    skin_uv: Vec<f32>,
    rest_margins: MarginTable,
}

/// The skin grid's extent in x and y (mm, head frame): brows, eyes and upper cheeks.
const SKIN_X_RANGE_MM: (f32, f32) = (-62.0, 62.0);
const SKIN_Y_RANGE_MM: (f32, f32) = (-28.0, 34.0);

/// The canthi get a ring of spokes: up, out and down. A blink shears the lid skin medial of a canthus down (the
/// margin falls, the skin straight above the canthus stays, see `skin_displacement`), and a triangle that spans
/// from the margin past the vertical there would turn over at full closure (one did: 129 degrees at the corner,
/// 189 when closed). The vertical spokes bound every corner angle on the skin side to 90 degrees, so the 60
/// degrees a closing lid turns through leave it under 180.
fn canthus_spokes(canthi: &[(Vec2, f32)], ring_radius: f32) -> Vec<Vec2> {
    let mut points = Vec::new();
    for (c, out) in canthi {
        for deg in [-90.0f32, -45.0, 0.0, 45.0, 90.0] {
            let (sin, cos) = (deg * DEG).sin_cos();
            points.push(*c + ring_radius * Vec2::new(out * cos, sin));
        }
    }
    points
}

/// Grid points `spacing` apart over the ranges, alternate rows offset by half a spacing (near-equilateral
/// triangles).
fn hex_rows((x0, x1): (f32, f32), (y0, y1): (f32, f32), spacing: f32) -> impl Iterator<Item = Vec2> {
    let nx = ((x1 - x0) / spacing).round() as usize;
    let ny = ((y1 - y0) / spacing).round() as usize;
    (0..=ny).flat_map(move |j| {
        let offset = if j % 2 == 1 { 0.5 * spacing } else { 0.0 };
        (0..=nx)
            .map(move |i| Vec2::new(x0 + i as f32 * spacing + offset, y0 + j as f32 * spacing))
            .filter(move |p| p.x <= x1)
    })
}

/// Appends each eye's margin loop (upper lid medial to lateral, then the lower lid back; the canthi shared):
/// the point indices of each loop.
fn append_margin_loops(points: &mut Vec<Vec2>, margins: &[Vec<Vec2>]) -> Vec<Vec<usize>> {
    let mut loops = Vec::new();
    for eye_idx in 0..2 {
        let (upper, lower) = (&margins[2 * eye_idx], &margins[2 * eye_idx + 1]);
        let mut ring = Vec::new();
        for p in upper.iter().chain(lower.iter().rev().skip(1).take(lower.len() - 2)) {
            ring.push(points.len());
            points.push(*p);
        }
        loops.push(ring);
    }
    loops
}

/// Constrained Delaunay triangles of `points` with the `loops` as constraints, those whose centroid is
/// `inside` left out, each counter-clockwise seen from +Z, as a flat index list.
fn triangulate_outside(points: &[Vec2], loops: &[Vec<usize>], inside: impl Fn(Vec2) -> bool) -> Vec<u32> {
    use spade::{ConstrainedDelaunayTriangulation, Point2, Triangulation};
    let mut cdt: ConstrainedDelaunayTriangulation<Point2<f64>> = ConstrainedDelaunayTriangulation::new();
    let mut handles = Vec::with_capacity(points.len());
    for p in points {
        let h = cdt.insert(Point2::new(p.x as f64, p.y as f64)).expect("finite grid point");
        handles.push(h);
    }
    for ring in loops {
        for k in 0..ring.len() {
            let (a, b) = (handles[ring[k]], handles[ring[(k + 1) % ring.len()]]);
            if a != b {
                cdt.add_constraint(a, b);
            }
        }
    }
    // Map spade's vertex handles back to our point order.
    let mut index_of = vec![u32::MAX; cdt.num_vertices()];
    for (i, h) in handles.iter().enumerate() {
        index_of[h.index()] = i as u32;
    }
    let mut triangles = Vec::new();
    for face in cdt.inner_faces() {
        let ids = face.vertices().map(|v| index_of[v.fix().index()]);
        if ids.contains(&u32::MAX) {
            continue;
        }
        let [a, b, c] = ids.map(|i| points[i as usize]);
        if inside((a + b + c) / 3.0) {
            continue;
        }
        if (b - a).perp_dot(c - a) > 0.0 {
            triangles.extend(ids);
        } else {
            triangles.extend([ids[0], ids[2], ids[1]]);
        }
    }
    triangles
}

/// Saturating response of a muscle to an action-unit strength in [0, 1]: 0 at 0, 1 at 1, steeper at first.
fn saturate(a: f32) -> f32 {
    (1.0 - (-2.0 * a).exp()) / (1.0 - (-2.0f32).exp())
}

fn smooth_max(a: f32, b: f32, k: f32) -> f32 {
    let h = (0.5 + 0.5 * (b - a) / k).clamp(0.0, 1.0);
    a + (b - a) * h + k * h * (1.0 - h)
}

/// Lid profile across the fissure: 0 at the canthi, 1 at s = 0.5, peak shifted by `skew`.
fn lid_profile(s: f32, skew: f32) -> f32 {
    let p = |s: f32| {
        let q = s.clamp(0.0, 1.0).powf(skew);
        (4.0 * q * (1.0 - q)).max(0.0).powf(0.85)
    };
    p(s) / p(0.5)
}

impl VirtualActor {
    /// A subject built from `config` (geometry and asymmetries depend on the seed); fails when a setting is
    /// out of range ([`ActorConfig::validate`]).
    pub fn new(config: ActorConfig) -> Result<VirtualActor, String> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed ^ 0xA5A5_0001);
        let mut jitter = |scale: f32| 1.0 + scale * (rng.random::<f32>() * 2.0 - 1.0);
        let lid_circle = GlobeShape::ADULT.sclera_radius_mm + 0.6;
        let eye = |side: f32, j: &mut dyn FnMut(f32) -> f32| EyeAnatomy {
            side,
            center: Vec3::new(side * 31.75 * j(0.01), 0.3 * (j(1.0) - 1.0), -12.0),
            globe: GlobeShape::ADULT,
            medial: Vec2::new(-13.5 * j(0.02), -j(0.1)),
            lateral: Vec2::new(15.5 * j(0.02), 0.8 * j(0.1)),
            // FACTS.md: the upper lid covers the top 1 to 2 mm of the iris (limbus radius 5.9 mm), the lower lid
            // sits at the lower limbus; fissure about 10 mm high at the midpoint.
            upper_rest_angle: (4.0 * j(0.03) / lid_circle).asin(),
            lower_rest_angle: (-5.3 * j(0.03) / lid_circle).asin(),
            closed_y: -3.4 * j(0.03),
        };
        let eyes = [eye(1.0, &mut jitter), eye(-1.0, &mut jitter)];
        let camera = ModelingCamera::facing_head(600.0);
        let mut actor = VirtualActor {
            config,
            camera,
            eyes,
            lid_thickness_mm: 0.6,
            skin_rest: Vec::new(),
            skin_triangles: Vec::new(),
            skin_uv: Vec::new(),
            rest_margins: MarginTable { lids: [Vec::new(), Vec::new(), Vec::new(), Vec::new()] },
        };
        actor.rest_margins = actor.margin_table(&ActorState::REST);
        actor.build_skin_mesh();
        Ok(actor)
    }

    /// The actor's settings.
    pub fn config(&self) -> &ActorConfig {
        &self.config
    }

    /// The modeling camera.
    pub fn camera(&self) -> &ModelingCamera {
        &self.camera
    }

    /// Number of skin vertices.
    pub fn n_vertices(&self) -> usize {
        self.skin_rest.len()
    }

    /// The face without the globes: forehead, brow ridge, orbits, nasal bridge, cheekbones (z in mm).
    fn face_z(&self, x: f32, y: f32) -> f32 {
        let ax = x.abs();
        let curvature = 9.0 - x * x / 120.0 - (y - 5.0) * (y - 5.0) / 300.0;
        let brow = 7.0 * gauss(y - 17.0, 5.0) * gauss(ax - 28.0, 22.0);
        let orbit = -14.0 * gauss(ax - 31.75, 12.0) * gauss(y - 1.0, 10.0);
        let nasal = 4.0 * gauss(x, 8.0) * (1.0 - smoothstep(10.0, 30.0, y));
        let cheek = 4.0 * gauss(ax - 38.0, 12.0) * gauss(y + 24.0, 8.0);
        curvature + brow + orbit + nasal + cheek
    }

    /// Front surface of a sphere of `radius` around `center` at (x, y), if it covers that point.
    fn sphere_front_z(center: Vec3, radius: f32, x: f32, y: f32) -> Option<f32> {
        let r2 = (x - center.x).powi(2) + (y - center.y).powi(2);
        (r2 < radius * radius).then(|| center.z + (radius * radius - r2).sqrt())
    }

    /// Front surface (z, mm) of the rotated non-spherical globe plus `offset`, at (x, y), if it covers it,
    /// and the corneal bulge there (radius beyond the sclera, mm).
    fn globe_front_z(eye: &EyeAnatomy, axis: Vec3, offset: f32, x: f32, y: f32) -> Option<(f32, f32)> {
        let dx = x - eye.center.x;
        let dy = y - eye.center.y;
        let r_max = eye.globe.radius_mm_at(0.0) + offset;
        let rho2 = dx * dx + dy * dy;
        if rho2 >= r_max * r_max {
            return None;
        }
        let mut r = eye.globe.sclera_radius_mm + offset;
        let mut bulge = 0.0;
        let mut z = (r * r - rho2).max(0.0).sqrt();
        for _ in 0..4 {
            let d = Vec3::new(dx, dy, z.max(1e-3)).normalize();
            let angle = d.dot(axis).clamp(-1.0, 1.0).acos();
            let rg = eye.globe.radius_mm_at(angle);
            bulge = rg - eye.globe.sclera_radius_mm;
            r = rg + offset;
            if rho2 >= r * r {
                return None;
            }
            z = (r * r - rho2).sqrt();
        }
        Some((eye.center.z + z, bulge))
    }

    /// The skull surface the skin slides on: the face with the eye sockets closed by a smooth cap (the globe's
    /// scleral sphere plus lid thickness), as the paper's "skull".
    pub fn skull_z(&self, x: f32, y: f32) -> f32 {
        let mut z = self.face_z(x, y);
        for eye in &self.eyes {
            let r = eye.globe.sclera_radius_mm + self.lid_thickness_mm;
            if let Some(cap) = Self::sphere_front_z(eye.center, r, x, y) {
                z = smooth_max(z, cap, 1.5);
            }
        }
        z
    }

    /// The skin surface in a given state: the face, or the rotated globe (with its cornea) plus lid thickness.
    fn skin_z(&self, state: &ActorState, x: f32, y: f32) -> f32 {
        let mut z = self.face_z(x, y);
        for (i, eye) in self.eyes.iter().enumerate() {
            let axis = fick::gaze_direction(state.gaze[i].0, state.gaze[i].1);
            if let Some((g, _)) = Self::globe_front_z(eye, axis, self.lid_thickness_mm, x, y) {
                z = smooth_max(z, g, 1.5);
            }
        }
        z
    }

    /// The rest skin surface (z, mm) at frontal-plane (x, y): the face, or the globe with its cornea plus lid
    /// thickness, exactly what the rest skin mesh samples. The default character (`character.rs`) takes its
    /// eye region from it.
    pub fn rest_skin_z(&self, x: f32, y: f32) -> f32 {
        self.skin_z(&ActorState::REST, x, y)
    }

    /// A rest lid margin point at parameter `s` in [0, 1] (medial to lateral canthus), in physical space (mm):
    /// the skin mesh's margin vertices are these points.
    pub fn rest_margin_point(&self, lid: Lid, s: f32) -> Vec3 {
        self.margin_point(lid, &ActorState::REST, s)
    }

    /// Margin midpoint angles (upper, lower) of one eye in a state (radians on the lid circle).
    fn margin_angles(&self, eye_idx: usize, state: &ActorState) -> (f32, f32) {
        let eye = &self.eyes[eye_idx];
        let v = state.gaze[eye_idx].1;
        // Becker and Fuchs 1988: the upper lid follows vertical gaze about 1:1, upward less than downward.
        let k_upper = 0.9 - 0.08 * (v / 0.1).tanh();
        let mut upper = eye.upper_rest_angle + k_upper * v;
        upper += 9.0 * DEG * saturate(state.au(ActionUnit::UpperLidRaiser));
        upper -= 2.5 * DEG * saturate(state.au(ActionUnit::BrowLowerer));
        upper -= 2.0 * DEG * saturate(state.au(ActionUnit::Squint));
        upper += 1.2 * DEG * saturate(state.au(ActionUnit::InnerBrowRaiser));
        upper += 0.8 * DEG * saturate(state.au(ActionUnit::OuterBrowRaiser));
        // The lower lid moves about a third as much, and less again at the extremes.
        let mut lower = eye.lower_rest_angle + 0.33 * 0.35 * (v / 0.35).tanh();
        lower += 7.0 * DEG * saturate(state.au(ActionUnit::Squint));
        lower -= 1.0 * DEG * saturate(state.au(ActionUnit::UpperLidRaiser));
        let lid_circle = eye.globe.sclera_radius_mm + self.lid_thickness_mm;
        let closed = (eye.closed_y / lid_circle).asin();
        let open = state.closing[eye_idx].clamp(0.0, 1.2) * (1.0 - saturate(state.au(ActionUnit::EyesClosed)));
        // The upper lid does most of a blink; the lower lid rises a little to meet it.
        let upper = closed + open * (upper - closed);
        let lower = closed + open.powf(0.7) * (lower - closed);
        (upper, lower.min(upper))
    }

    /// Frontal-plane (x, y) of a lid margin at parameter s in [0, 1] (medial to lateral), without the lift
    /// over the cornea, and the openness used for the medial blink shift.
    fn margin_xy(&self, lid: Lid, state: &ActorState, s: f32) -> Vec2 {
        let eye_idx = lid.eye().idx();
        let eye = &self.eyes[eye_idx];
        let (upper, lower) = self.margin_angles(eye_idx, state);
        let lid_circle = eye.globe.sclera_radius_mm + self.lid_thickness_mm;
        let (angle, skew) = if lid.is_upper() { (upper, 0.92) } else { (lower, 1.1) };
        let mid_y = lid_circle * angle.sin();
        let chord = eye.medial.lerp(eye.lateral, s);
        let chord_mid = eye.medial.lerp(eye.lateral, 0.5);
        let mut lateral = chord.x;
        let y = chord.y + (mid_y - chord_mid.y) * lid_profile(s, skew);
        let bump = 4.0 * s * (1.0 - s);
        // Trutoiu et al. 2011: during a blink the lower lid moves medially (up to 2 mm).
        if !lid.is_upper() {
            let open = state.closing[eye_idx].clamp(0.0, 1.0);
            lateral -= 2.0 * (1.0 - open) * bump;
        }
        // Lids follow horizontal gaze a little at the middle of the fissure.
        let h = state.gaze[eye_idx].0;
        let x = eye.center.x + eye.side * lateral + 0.9 * h.sin() * bump;
        Vec2::new(x, eye.center.y + y)
    }

    /// A lid margin point in physical space: the frontal position lifted over the cornea, on the skin surface.
    fn margin_point(&self, lid: Lid, state: &ActorState, s: f32) -> Vec3 {
        let eye_idx = lid.eye().idx();
        let eye = &self.eyes[eye_idx];
        let mut p = self.margin_xy(lid, state, s);
        let axis = fick::gaze_direction(state.gaze[eye_idx].0, state.gaze[eye_idx].1);
        if let Some((_, bulge)) = Self::globe_front_z(eye, axis, self.lid_thickness_mm, p.x, p.y) {
            // The lid drapes over the corneal bulge: the upper margin rises, the lower one drops; lids that
            // meet (a closed eye) press together instead.
            let other = if lid.is_upper() { lid.idx() + 1 } else { lid.idx() - 1 };
            let gap = (p.y - self.margin_xy(Lid::ALL[other], state, s).y).abs();
            let lift = 0.8 * bulge * lid_profile(s, 1.0).sqrt() * smoothstep(0.0, 3.0, gap);
            p.y += if lid.is_upper() { lift } else { -lift };
        }
        Vec3::new(p.x, p.y, self.skin_z(state, p.x, p.y))
    }

    fn margin_samples(&self, lid: Lid, state: &ActorState) -> Vec<Vec3> {
        (0..MARGIN_SAMPLES).map(|i| self.margin_point(lid, state, i as f32 / (MARGIN_SAMPLES - 1) as f32)).collect()
    }

    fn margin_table(&self, state: &ActorState) -> MarginTable {
        MarginTable {
            lids: Lid::ALL.map(|lid| {
                (0..TABLE_SAMPLES)
                    .map(|i| self.margin_point(lid, state, i as f32 / (TABLE_SAMPLES - 1) as f32))
                    .collect()
            }),
        }
    }

    /// Parameter s along the fissure of a frontal-plane point for one eye, unclamped.
    fn fissure_param(&self, eye_idx: usize, x: f32) -> f32 {
        let eye = &self.eyes[eye_idx];
        let lateral = eye.side * (x - eye.center.x);
        (lateral - eye.medial.x) / (eye.lateral.x - eye.medial.x)
    }

    /// Rest-frame margin height (y) of a lid at parameter s (clamped to the fissure).
    fn rest_margin_y(&self, lid: Lid, s: f32) -> f32 {
        self.rest_margins.at(lid, s).y
    }

    /// Frontal-plane displacement of the skin point at rest position `p` in a state (mm); `margins` are the
    /// state's lid margins.
    fn skin_displacement(&self, state: &ActorState, margins: &MarginTable, p: Vec2) -> Vec2 {
        let mut d = Vec2::ZERO;
        for (eye_idx, eye) in self.eyes.iter().enumerate() {
            let side_weight = smoothstep(-6.0, 6.0, eye.side * p.x);
            if side_weight <= 0.0 {
                continue;
            }
            let s_raw = self.fissure_param(eye_idx, p.x);
            let s = s_raw.clamp(0.0, 1.0);
            let width = eye.lateral.x - eye.medial.x;
            let outside_mm = (s_raw - s).abs() * width;
            let window = gauss(outside_mm, 6.0);
            let lateral = eye.side * (p.x - eye.center.x);
            let y_rel = p.y - eye.center.y;
            let mut de = Vec2::ZERO;
            let (upper, lower) =
                if eye_idx == 0 { (Lid::LeftUpper, Lid::LeftLower) } else { (Lid::RightUpper, Lid::RightLower) };
            let up_rest = self.rest_margin_y(upper, s);
            let low_rest = self.rest_margin_y(lower, s);
            let lid_move = |lid: Lid| -> Vec2 {
                let now = margins.at(lid, s);
                let rest = self.rest_margins.at(lid, s);
                Vec2::new(now.x - rest.x, now.y - rest.y)
            };
            // Above the upper margin: the lid skin follows the margin, decaying toward the brow; saturating.
            let h_up = p.y - up_rest;
            if h_up >= -0.05 {
                let w = (-h_up.max(0.0) / 7.0).exp() * window;
                let m = lid_move(upper);
                let sat = Vec2::new(7.0 * (m.x / 7.0).tanh(), 7.0 * (m.y / 7.0).tanh());
                de += m * (w * w) + sat * (w - w * w);
                // Brows: AU1 inner, AU2 outer raise; AU4 lowers and gathers; upward gaze lifts a little.
                let brow = smoothstep(-2.0, 16.0, y_rel) * (1.0 - smoothstep(30.0, 42.0, y_rel));
                let away_from_margin = 1.0 - (-h_up.max(0.0) / 2.0).exp();
                let b = brow * away_from_margin;
                let mut lift = 5.5 * saturate(state.au(ActionUnit::InnerBrowRaiser)) * gauss(lateral + 8.0, 9.0);
                lift += 5.0 * saturate(state.au(ActionUnit::OuterBrowRaiser)) * gauss(lateral - 14.0, 10.0);
                lift -= 4.0 * saturate(state.au(ActionUnit::BrowLowerer)) * gauss(lateral + 4.0, 14.0);
                lift += 1.2 * smoothstep(0.0, 0.45, state.gaze[eye_idx].1) * gauss(lateral, 18.0);
                let gather = -eye.side * 3.5 * saturate(state.au(ActionUnit::BrowLowerer)) * gauss(lateral + 6.0, 12.0);
                de += Vec2::new(gather, lift) * b;
            }
            // Below the lower margin: the lid skin follows, decaying faster toward the cheek; AU44 lifts it.
            let h_low = low_rest - p.y;
            if h_low >= -0.05 {
                let w = (-h_low.max(0.0) / 4.5).exp() * window;
                let m = lid_move(lower);
                let sat = Vec2::new(4.0 * (m.x / 4.0).tanh(), 4.0 * (m.y / 4.0).tanh());
                de += m * (w * w) + sat * (w - w * w);
                let away_from_margin = 1.0 - (-h_low.max(0.0) / 2.0).exp();
                let squint = saturate(state.au(ActionUnit::Squint));
                de.y += 2.2 * squint * (-h_low.max(0.0) / 6.0).exp() * window * away_from_margin;
            }
            // Crow's feet: AU44 pulls the lateral skin toward the eye.
            let squint = saturate(state.au(ActionUnit::Squint));
            de.x -= eye.side * 1.5 * squint * gauss(lateral - 21.0, 5.0) * gauss(y_rel, 7.0);
            d += de * side_weight;
        }
        d
    }

    fn skin_positions(&self, state: &ActorState) -> Vec<Vec3> {
        let margins = self.margin_table(state);
        self.skin_rest
            .iter()
            .map(|r| {
                let p = Vec2::new(r.x, r.y) + self.skin_displacement(state, &margins, Vec2::new(r.x, r.y));
                Vec3::new(p.x, p.y, self.skin_z(state, p.x, p.y))
            })
            .collect()
    }

    /// Apertures (upper above, lower below the closed-lid plane) of one eye at the margin midpoints (mm).
    fn apertures(&self, eye_idx: usize, state: &ActorState) -> (f32, f32) {
        let eye = &self.eyes[eye_idx];
        let (upper, lower) =
            if eye_idx == 0 { (Lid::LeftUpper, Lid::LeftLower) } else { (Lid::RightUpper, Lid::RightLower) };
        let plane = eye.center.y + eye.closed_y;
        (self.margin_point(upper, state, 0.5).y - plane, plane - self.margin_point(lower, state, 0.5).y)
    }

    /// The noise-free geometry of a state.
    pub fn truth(&self, state: &ActorState) -> TruthFrame {
        TruthFrame {
            margins: Lid::ALL.map(|lid| self.margin_samples(lid, state)),
            skin_mm: self.skin_positions(state),
            apertures_mm: [self.apertures(0, state), self.apertures(1, state)],
        }
    }

    /// Builds the skin mesh: a grid over brows, eyes and upper cheeks with the fissures cut out along the rest
    /// lid margins, triangulated by constrained Delaunay (spade).
    fn build_skin_mesh(&mut self) {
        let spacing = self.config.skin_spacing_mm.max(0.5);
        let (x_range, y_range) = (SKIN_X_RANGE_MM, SKIN_Y_RANGE_MM);
        let rest = ActorState::REST;
        let n_margin = (self.config.n_control_points + 2).max(8);
        let margins = self.rest_margin_polylines(n_margin);
        let ring_radius = 0.42 * spacing;
        let canthi = self.canthi(&margins);
        let mut points = canthus_spokes(&canthi, ring_radius);
        let near_canthus = |p: Vec2| canthi.iter().any(|(c, _)| c.distance(p) < 1.7 * ring_radius);
        points.extend(
            hex_rows(x_range, y_range, spacing)
                .filter(|&p| !self.inside_rest_fissure(p, 0.45 * spacing) && !near_canthus(p)),
        );
        let loops = append_margin_loops(&mut points, &margins);
        let triangles = triangulate_outside(&points, &loops, |c| self.inside_rest_fissure(c, 0.0));
        self.skin_rest = points.iter().map(|p| Vec3::new(p.x, p.y, self.skin_z(&rest, p.x, p.y))).collect();
        self.skin_uv = points
            .iter()
            .flat_map(|p| [(p.x - x_range.0) / (x_range.1 - x_range.0), (p.y - y_range.0) / (y_range.1 - y_range.0)])
            .collect();
        self.skin_triangles = triangles;
    }

    /// The rest margins as `n_margin` points each, in [`Lid`] order, from the medial corner to the lateral.
    fn rest_margin_polylines(&self, n_margin: usize) -> Vec<Vec<Vec2>> {
        let rest = ActorState::REST;
        Lid::ALL
            .iter()
            .map(|&lid| {
                (0..n_margin)
                    .map(|i| self.margin_point(lid, &rest, i as f32 / (n_margin - 1) as f32).truncate())
                    .collect()
            })
            .collect()
    }

    /// Whether `p` lies in a fissure at rest, within `margin_clearance` mm of its margins.
    fn inside_rest_fissure(&self, p: Vec2, margin_clearance: f32) -> bool {
        (0..2).any(|eye_idx| {
            let s = self.fissure_param(eye_idx, p.x);
            if !(0.0..=1.0).contains(&s) {
                return false;
            }
            let (u, l) =
                if eye_idx == 0 { (Lid::LeftUpper, Lid::LeftLower) } else { (Lid::RightUpper, Lid::RightLower) };
            let (yu, yl) = (self.rest_margin_y(u, s), self.rest_margin_y(l, s));
            p.y < yu + margin_clearance && p.y > yl - margin_clearance
        })
    }

    /// The four canthi (medial and lateral of each eye) with the x direction pointing away from the eye there.
    fn canthi(&self, margins: &[Vec<Vec2>]) -> Vec<(Vec2, f32)> {
        let mut canthi = Vec::new();
        for (eye_idx, eye) in self.eyes.iter().enumerate() {
            let upper = &margins[2 * eye_idx];
            // Outward along x: medial toward the nose, lateral toward the temple.
            canthi.push((upper[0], -eye.side));
            canthi.push((upper[upper.len() - 1], eye.side));
        }
        canthi
    }

    /// The skull mesh: a 2.5 mm grid of [`VirtualActor::skull_z`] over the eye region.
    pub fn skull_mesh(&self) -> TriMesh {
        let (nx, ny, step) = (57usize, 37usize, 2.5f32);
        let (x0, y0) = (-70.0f32, -42.0f32);
        let mut positions = Vec::with_capacity(nx * ny * 3);
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = (x0 + i as f32 * step, y0 + j as f32 * step);
                positions.extend([x, y, self.skull_z(x, y)]);
            }
        }
        let mut triangles = Vec::new();
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let a = (j * nx + i) as u32;
                let (b, c, d) = (a + 1, a + nx as u32, a + nx as u32 + 1);
                triangles.extend([a, b, d, a, d, c]);
            }
        }
        TriMesh { positions_mm: positions, triangles }
    }

    /// The skin mesh at rest, in the model's form.
    pub fn skin_mesh(&self) -> SkinMesh {
        let mut rest_u = Vec::with_capacity(2 * self.skin_rest.len());
        let mut rest_x = Vec::with_capacity(3 * self.skin_rest.len());
        for x in &self.skin_rest {
            let (u, _) = self.camera.project(*x);
            rest_u.extend([u.x, u.y]);
            rest_x.extend(x.to_array());
        }
        SkinMesh {
            n_vertices: self.skin_rest.len() as u32,
            rest_u,
            rest_x_mm: rest_x,
            atlas_uv: self.skin_uv.clone(),
            triangles: self.skin_triangles.clone(),
        }
    }

    /// The eye geometry in the model's form.
    pub fn eye_geometry(&self) -> [EyeGeometry; 2] {
        self.eyes.map(|e| EyeGeometry {
            center_mm: e.center.to_array(),
            globe: e.globe,
            closed_plane_y_mm: e.center.y + e.closed_y,
        })
    }

    /// Per-eye Fick (horizontal, vertical) angles to fixate a 3D point (vergence).
    pub fn fixate(&self, target: Vec3) -> [(f32, f32); 2] {
        self.eyes.map(|e| try_direction_to_fick(target - e.center).unwrap_or((0.0, 0.0)))
    }

    /// The session's script: the states the subject is asked to hold, with their frame kinds.
    pub fn script(&self) -> Vec<(FrameKind, ActorState)> {
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed ^ 0x5C41_9700);
        let screen = self.config.screen_distance_mm;
        // The target on the screen seen at cyclopean Fick angles (h, v) from between the eyes.
        let target = |h: f32, v: f32| Vec3::new(0.0, 0.0, -12.0) + screen * fick::gaze_direction(h, v);
        let mut out = Vec::new();
        let state_at = |gaze: [(f32, f32); 2]| ActorState { gaze, ..ActorState::REST };
        // Gaze grid: +-30 degrees horizontal, +-25 vertical, 5 degree steps.
        for vi in -5..=5 {
            for hi in -6..=6 {
                let g = self.fixate(target(hi as f32 * 5.0 * DEG, vi as f32 * 5.0 * DEG));
                out.push((FrameKind::Gaze, state_at(g)));
            }
        }
        let random_gaze = |rng: &mut ChaCha8Rng| {
            let h = (rng.random::<f32>() * 60.0 - 30.0) * DEG;
            let v = (rng.random::<f32>() * 50.0 - 25.0) * DEG;
            self.fixate(target(h, v))
        };
        for _ in 0..self.config.n_random_gaze_frames {
            let g = random_gaze(&mut rng);
            out.push((FrameKind::Gaze, state_at(g)));
        }
        // Blinks, both eyes together.
        for _ in 0..self.config.n_blinks {
            let g = random_gaze(&mut rng);
            for c in BLINK_CLOSING {
                out.push((FrameKind::Blink, ActorState { gaze: g, closing: [c, c], aus: [0.0; 6] }));
            }
        }
        // Sample poses of each AU at several strengths, at primary gaze and two other gazes.
        for au in ActionUnit::ALL {
            for strength in [0.25, 0.5, 0.75, 1.0] {
                for k in 0..3 {
                    let g = if k == 0 { self.fixate(target(0.0, 0.0)) } else { random_gaze(&mut rng) };
                    let mut aus = [0.0; 6];
                    aus[au.idx()] = strength;
                    out.push((FrameKind::Pose, ActorState { gaze: g, closing: [1.0; 2], aus }));
                }
            }
        }
        // Expressions of the paper's Table 1.
        for e in Expression::ALL {
            for intensity in [0.5, 1.0] {
                for _ in 0..2 {
                    let g = random_gaze(&mut rng);
                    let aus = e.to_action_units(intensity);
                    out.push((FrameKind::Pose, ActorState { gaze: g, closing: [1.0; 2], aus }));
                }
            }
        }
        // Winks, last and from their own stream of gaze targets (so the frames before them do not depend on
        // their number): one eye closes as in a blink, the other stays open. Without them every closure of
        // the capture was both eyes' at once, and the fitted model could not tell one eye's from the other's:
        // a wink came out as two half-closed eyes.
        let mut wink_rng = ChaCha8Rng::seed_from_u64(self.config.seed ^ 0x3A17_0000);
        for w in 0..self.config.n_winks {
            let g = random_gaze(&mut wink_rng);
            for c in BLINK_CLOSING {
                let mut closing = [1.0; 2];
                closing[w % 2] = c;
                out.push((FrameKind::Blink, ActorState { gaze: g, closing, aus: [0.0; 6] }));
            }
        }
        out
    }

    /// Records a whole capture session: every scripted state, tracked with noise, as a capture set.
    pub fn capture(&self) -> CaptureSet {
        let mut rng = ChaCha8Rng::seed_from_u64(self.config.seed ^ 0x0015_E000);
        let fitter = SplineFitter::evenly_spaced(self.config.n_control_points, MARGIN_SAMPLES)
            .expect("61 samples cover up to 61 control points");
        let noise = Normal::new(0.0f32, self.config.tracking_noise_mm.max(0.0)).expect("finite sigma");
        let ap_noise = Normal::new(0.0f32, self.config.aperture_noise_mm.max(0.0)).expect("finite sigma");
        let gaze_noise = Normal::new(0.0f32, self.config.gaze_noise_deg.max(0.0) * DEG).expect("finite sigma");
        let frames = self
            .script()
            .into_iter()
            .map(|(kind, state)| {
                let truth = self.truth(&state);
                let mut g = Gaze::ZERO;
                for eye in Eye::BOTH {
                    let (h, v) = state.gaze[eye.idx()];
                    let (h, v) = (h + gaze_noise.sample(&mut rng), v + gaze_noise.sample(&mut rng));
                    g.set_fick_radians(eye, h, v, listing_torsion(h, v));
                    let (up, low) = truth.apertures_mm[eye.idx()];
                    g.set_apertures_mm(eye, up + ap_noise.sample(&mut rng), low + ap_noise.sample(&mut rng));
                }
                for au in ActionUnit::ALL {
                    g.set_au(au, state.aus[au.idx()]);
                }
                let mut lids = Vec::with_capacity(4 * self.config.n_control_points * 2);
                for margin in &truth.margins {
                    let samples: Vec<Vec2> = margin
                        .iter()
                        .map(|x| {
                            let (u, _) = self.camera.project(*x);
                            u + Vec2::new(noise.sample(&mut rng), noise.sample(&mut rng))
                        })
                        .collect();
                    fitter.fit_into(&samples, &mut lids);
                }
                let mut skin_u = Vec::with_capacity(2 * truth.skin_mm.len());
                for x in &truth.skin_mm {
                    let (u, _) = self.camera.project(*x);
                    skin_u.extend([u.x + noise.sample(&mut rng), u.y + noise.sample(&mut rng)]);
                }
                CaptureFrame { kind, g: g.as_array().to_vec(), lids, skin_u }
            })
            .collect();
        CaptureSet {
            magic: CAPTURE_MAGIC.to_string(),
            format_version: CAPTURE_FORMAT_VERSION,
            subject: format!("virtual-actor-{}", self.config.seed),
            gaze_layout_version: GAZE_LAYOUT_VERSION,
            camera: self.camera,
            skull: self.skull_mesh(),
            eyes: self.eye_geometry(),
            lid_skin_thickness_mm: self.lid_thickness_mm,
            skin: self.skin_mesh(),
            n_control_points: self.config.n_control_points as u32,
            tracking_noise_mm: self.config.tracking_noise_mm,
            frames,
        }
    }
}

const _: () = assert!(GAZE_LEN == 16);

#[cfg(test)]
mod tests {
    use super::*;

    fn actor() -> VirtualActor {
        VirtualActor::new(ActorConfig::default()).unwrap()
    }

    fn looking(h_deg: f32, v_deg: f32) -> ActorState {
        ActorState { gaze: [(h_deg * DEG, v_deg * DEG); 2], ..ActorState::REST }
    }

    fn with_au(au: ActionUnit, s: f32) -> ActorState {
        let mut st = ActorState::REST;
        st.aus[au.idx()] = s;
        st
    }

    fn margin_mid(a: &VirtualActor, lid: Lid, st: &ActorState) -> Vec3 {
        a.truth(st).margins[lid.idx()][MARGIN_SAMPLES / 2]
    }

    fn skin_shift(a: &VirtualActor, st: &ActorState) -> Vec<Vec2> {
        let rest = a.truth(&ActorState::REST).skin_mm;
        a.truth(st).skin_mm.iter().zip(&rest).map(|(p, r)| Vec2::new(p.x - r.x, p.y - r.y)).collect()
    }

    #[test]
    fn rest_anatomy_matches_facts() {
        let a = actor();
        let t = a.truth(&ActorState::REST);
        for eye in 0..2 {
            let (up, low) = t.apertures_mm[eye];
            // FACTS.md: palpebral fissure 9 to 10 mm high in primary gaze (0.5 mm of leeway for asymmetry).
            assert!((8.5..=10.5).contains(&(up + low)), "fissure height {}", up + low);
            let m = &t.margins[2 * eye];
            let width = (m[MARGIN_SAMPLES - 1].x - m[0].x).abs();
            // FACTS.md: 28 to 30 mm wide.
            assert!((28.0..=30.5).contains(&width), "fissure width {width}");
        }
        // Upper lid covers the top 1 to 2 mm of the iris (limbus radius 5.9 mm above the globe centre).
        let iris_top = a.eyes[0].center.y + 5.9;
        let cover = iris_top - margin_mid(&a, Lid::LeftUpper, &ActorState::REST).y;
        assert!((0.8..=2.2).contains(&cover), "upper lid covers {cover} mm of the iris");
        // Interpupillary distance about 63 mm.
        let ipd = a.eyes[0].center.x - a.eyes[1].center.x;
        assert!((62.0..=65.0).contains(&ipd));
        // The brow ridge and the nasal bridge stand in front of the cornea; the lateral orbit rim behind it.
        let apex = a.eyes[0].center.z + a.eyes[0].globe.radius_mm_at(0.0);
        assert!(a.skull_z(31.75, 17.0) > apex && a.skull_z(0.0, 0.0) > apex + 5.0);
        assert!(a.skull_z(48.0, 0.0) < apex - 10.0);
    }

    #[test]
    fn skin_mesh_covers_both_eyes_with_about_a_thousand_vertices() {
        let a = actor();
        let mesh = a.skin_mesh();
        assert!((900..=1200).contains(&mesh.n_vertices), "{}", mesh.n_vertices);
        let p = |i: u32| Vec2::new(mesh.rest_x_mm[3 * i as usize], mesh.rest_x_mm[3 * i as usize + 1]);
        for t in mesh.triangles.chunks_exact(3) {
            let area = 0.5 * (p(t[1]) - p(t[0])).perp_dot(p(t[2]) - p(t[0]));
            assert!(area > 0.05, "degenerate or clockwise triangle {t:?}: {area}");
        }
        // No triangle covers the open fissure: the midpoint between the lids at rest is in no triangle.
        for eye in &a.eyes {
            let c = Vec2::new(eye.center.x, eye.center.y);
            for t in mesh.triangles.chunks_exact(3) {
                let (a0, b0, c0) = (p(t[0]), p(t[1]), p(t[2]));
                let inside = (b0 - a0).perp_dot(c - a0) > 0.0
                    && (c0 - b0).perp_dot(c - b0) > 0.0
                    && (a0 - c0).perp_dot(c - c0) > 0.0;
                assert!(!inside, "triangle {t:?} covers the pupil");
            }
        }
        assert!(mesh.atlas_uv.iter().all(|v| (0.0..=1.0).contains(v)));
    }

    #[test]
    fn upper_lid_follows_vertical_gaze_about_one_to_one_and_lower_lid_a_third() {
        let a = actor();
        let r = a.eyes[0].globe.sclera_radius_mm + a.lid_thickness_mm;
        for v in [-20.0f32, 20.0] {
            let st = looking(0.0, v);
            // Lid motion expressed as an angle on the lid circle, compared to the gaze change.
            let angle = |lid: Lid, st: &ActorState| ((margin_mid(&a, lid, st).y - a.eyes[0].center.y) / r).asin();
            let upper = (angle(Lid::LeftUpper, &st) - angle(Lid::LeftUpper, &ActorState::REST)) / (v * DEG);
            let lower = (angle(Lid::LeftLower, &st) - angle(Lid::LeftLower, &ActorState::REST)) / (v * DEG);
            // Becker and Fuchs 1988: about 1:1 (upward movements smaller); lower lid about a third.
            assert!((0.75..=1.1).contains(&upper), "v {v}: upper ratio {upper}");
            assert!((0.15..=0.5).contains(&lower), "v {v}: lower ratio {lower}");
        }
    }

    #[test]
    fn ground_truth_is_not_linear_in_gaze() {
        // g4 against vertical gaze over +-25 degrees: the best straight line misses by more than the aperture
        // noise (0.05 mm), so a linear fit has a real residual.
        let a = actor();
        let vs: Vec<f32> = (-5..=5).map(|i| i as f32 * 5.0).collect();
        let ys: Vec<f32> = vs.iter().map(|v| a.truth(&looking(0.0, *v)).apertures_mm[0].0).collect();
        let n = vs.len() as f32;
        let (mx, my) = (vs.iter().sum::<f32>() / n, ys.iter().sum::<f32>() / n);
        let sxy: f32 = vs.iter().zip(&ys).map(|(x, y)| (x - mx) * (y - my)).sum();
        let sxx: f32 = vs.iter().map(|x| (x - mx) * (x - mx)).sum();
        let slope = sxy / sxx;
        let worst = vs.iter().zip(&ys).map(|(x, y)| (y - (my + slope * (x - mx))).abs()).fold(0.0, f32::max);
        assert!(worst > 0.2, "g4(v) is too close to linear: worst residual {worst} mm");
    }

    #[test]
    fn cornea_bulge_shifts_the_upper_lid_with_horizontal_gaze() {
        let a = actor();
        let heights = |h: f32| -> (f32, f32) {
            let m = &a.truth(&looking(h, 0.0)).margins[Lid::LeftUpper.idx()];
            (m[MARGIN_SAMPLES / 4].y, m[3 * MARGIN_SAMPLES / 4].y)
        };
        // Looking toward the subject's left (+h) turns the left cornea laterally, under the lateral part of the
        // left upper lid: the lateral margin rises relative to the medial one.
        let (med_l, lat_l) = heights(25.0);
        let (med_r, lat_r) = heights(-25.0);
        assert!((lat_l - med_l) - (lat_r - med_r) > 0.2, "{med_l} {lat_l} / {med_r} {lat_r}");
    }

    #[test]
    fn blinks_close_the_eye_and_move_the_lower_lid_medially() {
        let a = actor();
        let closed = ActorState { closing: [0.0; 2], ..ActorState::REST };
        let t = a.truth(&closed);
        let (up, low) = t.apertures_mm[0];
        assert!(up.abs() < 0.3 && low.abs() < 0.3, "closed apertures {up} {low}");
        let rest = margin_mid(&a, Lid::LeftLower, &ActorState::REST);
        let now = margin_mid(&a, Lid::LeftLower, &closed);
        // The left eye's medial side is toward -X (the midline).
        assert!(rest.x - now.x > 1.0, "lower lid moved {} mm medially", rest.x - now.x);
        let au43 = a.truth(&with_au(ActionUnit::EyesClosed, 1.0)).apertures_mm[1];
        assert!(au43.0.abs() < 0.3 && au43.1.abs() < 0.3, "AU43 {au43:?}");
    }

    #[test]
    fn a_wink_closes_one_eye_and_leaves_the_other_and_its_skin_as_at_rest() {
        let a = actor();
        let rest = a.truth(&ActorState::REST);
        let wink = a.truth(&ActorState { closing: [0.0, 1.0], ..ActorState::REST });
        let (up, low) = wink.apertures_mm[0];
        assert!(up.abs() < 0.3 && low.abs() < 0.3, "the shut eye's apertures {up} {low}");
        assert_eq!(wink.apertures_mm[1], rest.apertures_mm[1]);
        assert_eq!(wink.margins[Lid::RightUpper.idx()], rest.margins[Lid::RightUpper.idx()]);
        // The skin on the open eye's side of the midline (6 mm, where the two eyes' skin fields blend) stays.
        for (w, r) in wink.skin_mm.iter().zip(&rest.skin_mm) {
            if r.x < -6.0 {
                assert!(w.distance(*r) < 1e-5, "{r} moved to {w}");
            }
        }
        // The script's winks shut the left and the right eye in turn, the other one open.
        let winks: Vec<[f32; 2]> =
            a.script().iter().filter(|(_, s)| s.closing[0] != s.closing[1]).map(|(_, s)| s.closing).collect();
        assert_eq!(winks.len(), 7 * a.config().n_winks);
        assert!(winks.iter().all(|c| c.contains(&1.0)));
        assert!(winks.iter().any(|c| c[0] == 0.0) && winks.iter().any(|c| c[1] == 0.0));
    }

    #[test]
    fn no_skin_triangle_turns_over_at_the_extremes() {
        // A blink shears the lid skin beside each canthus; the canthal spokes keep every triangle there from
        // turning over (before them, one at the right outer canthus did at full closure).
        let a = actor();
        let mesh = a.skin_mesh();
        let rest = a.truth(&ActorState::REST).skin_mm;
        let area = |x: &[Vec3], t: &[u32]| {
            let p = |i: u32| Vec2::new(x[i as usize].x, x[i as usize].y);
            (p(t[1]) - p(t[0])).perp_dot(p(t[2]) - p(t[0]))
        };
        let mut states = Vec::new();
        for (h, v) in [(0.0, 0.0), (-25.0, 0.0), (25.0, 0.0), (0.0, -25.0), (0.0, 25.0)] {
            states.push(looking(h, v));
            states.push(ActorState { closing: [0.0; 2], ..looking(h, v) });
        }
        states.push(ActorState { closing: [1.2; 2], ..ActorState::REST });
        for au in ActionUnit::ALL {
            states.push(with_au(au, 1.0));
        }
        states.push(ActorState { closing: [0.0, 1.0], ..ActorState::REST });
        states.push(ActorState { closing: [1.0, 0.0], ..ActorState::REST });
        for (k, st) in states.iter().enumerate() {
            let x = a.truth(st).skin_mm;
            for t in mesh.triangles.chunks_exact(3) {
                assert!(area(&rest, t) > 0.0, "triangle {t:?} is not counter-clockwise at rest");
                assert!(area(&x, t) > 0.0, "triangle {t:?} turns over in state {k}: {st:?}");
            }
        }
    }

    #[test]
    fn action_units_move_the_skin_as_facs_describes() {
        let a = actor();
        let rest = a.truth(&ActorState::REST).skin_mm;
        // Brow vertices of the left eye: medial (above the inner canthus) and lateral (above the outer).
        let near = |x: f32, y: f32| -> usize {
            (0..rest.len())
                .min_by(|&i, &j| {
                    let d = |k: usize| (rest[k].x - x).powi(2) + (rest[k].y - y).powi(2);
                    d(i).total_cmp(&d(j))
                })
                .unwrap()
        };
        let inner = near(31.75 - 10.0, 17.0);
        let outer = near(31.75 + 14.0, 16.0);
        let au1 = skin_shift(&a, &with_au(ActionUnit::InnerBrowRaiser, 1.0));
        let au2 = skin_shift(&a, &with_au(ActionUnit::OuterBrowRaiser, 1.0));
        let au4 = skin_shift(&a, &with_au(ActionUnit::BrowLowerer, 1.0));
        assert!(au1[inner].y > 2.0 && au1[inner].y > 2.0 * au1[outer].y, "AU1 {} {}", au1[inner], au1[outer]);
        assert!(au2[outer].y > 2.0 && au2[outer].y > 2.0 * au2[inner].y, "AU2 {} {}", au2[inner], au2[outer]);
        // AU4 lowers the brow and gathers it toward the midline (-X for the left brow).
        assert!(au4[inner].y < -1.5 && au4[inner].x < -1.0, "AU4 {}", au4[inner]);
        // AU5 raises the upper lid, AU44 raises the lower lid.
        let up5 = margin_mid(&a, Lid::LeftUpper, &with_au(ActionUnit::UpperLidRaiser, 1.0)).y;
        assert!(up5 - margin_mid(&a, Lid::LeftUpper, &ActorState::REST).y > 1.0);
        let low44 = margin_mid(&a, Lid::LeftLower, &with_au(ActionUnit::Squint, 1.0)).y;
        assert!(low44 - margin_mid(&a, Lid::LeftLower, &ActorState::REST).y > 1.0);
        // Saturation: half strength does more than half the full movement.
        let half = skin_shift(&a, &with_au(ActionUnit::InnerBrowRaiser, 0.5));
        assert!(half[inner].y > 0.55 * au1[inner].y);
    }

    #[test]
    fn skin_displacement_decays_from_the_margin_toward_the_brow() {
        let a = actor();
        let rest = a.truth(&ActorState::REST).skin_mm;
        let down = skin_shift(&a, &looking(0.0, -20.0));
        let x = a.eyes[0].center.x;
        let column: Vec<(f32, f32)> = (0..rest.len())
            .filter(|&i| (rest[i].x - x).abs() < 1.6 && rest[i].y > 4.0)
            .map(|i| (rest[i].y, down[i].y))
            .collect();
        let lowest = column.iter().min_by(|a, b| a.0.total_cmp(&b.0)).unwrap();
        let highest = column.iter().max_by(|a, b| a.0.total_cmp(&b.0)).unwrap();
        assert!(lowest.1 < -2.0, "skin above the margin moves with the lid: {lowest:?}");
        assert!(highest.1.abs() < 0.1 * lowest.1.abs(), "brow skin stays nearly still: {highest:?}");
    }

    #[test]
    fn capture_is_deterministic_valid_and_has_the_stated_noise() {
        let cfg = ActorConfig { n_random_gaze_frames: 10, n_blinks: 2, n_winks: 2, ..ActorConfig::default() };
        let a = VirtualActor::new(cfg.clone()).unwrap();
        let c1 = a.capture();
        c1.validate().unwrap();
        assert_eq!(c1, VirtualActor::new(cfg.clone()).unwrap().capture());
        let other = VirtualActor::new(ActorConfig { seed: 2, ..cfg.clone() }).unwrap().capture();
        assert_ne!(c1.frames[0].skin_u, other.frames[0].skin_u);
        // 143 grid + 10 random + 2 blinks x 7 + 72 AU poses + 24 expressions + 2 winks x 7.
        assert_eq!(c1.frames.len(), 143 + 10 + 14 + 72 + 24 + 14);
        // Noise: tracked skin minus the projected truth has the configured standard deviation.
        let (kind, state) = a.script()[0];
        assert_eq!(kind, FrameKind::Gaze);
        let truth = a.truth(&state);
        let mut sq = 0.0f64;
        for (i, x) in truth.skin_mm.iter().enumerate() {
            let (u, _) = a.camera().project(*x);
            sq += ((c1.frames[0].skin_u[2 * i] - u.x) as f64).powi(2);
            sq += ((c1.frames[0].skin_u[2 * i + 1] - u.y) as f64).powi(2);
        }
        let sigma = (sq / (2.0 * truth.skin_mm.len() as f64)).sqrt();
        // About 1900 samples: the estimate of sigma is within about 5 % (3 standard errors).
        assert!((sigma - 0.05).abs() < 0.0025 * 1.5, "measured noise {sigma}");
        // Torsion in g follows Listing's law of the recorded angles.
        let g = &c1.frames[5].g;
        assert!((g[2] - listing_torsion(g[0], g[1])).abs() < 1e-6);
    }

    #[test]
    fn bad_settings_are_refused_with_the_setting_named() {
        let bad = ActorConfig { tracking_noise_mm: f32::NAN, ..ActorConfig::default() };
        assert!(VirtualActor::new(bad).unwrap_err().contains("tracking_noise_mm"));
        let bad = ActorConfig { n_control_points: 40, ..ActorConfig::default() };
        assert!(VirtualActor::new(bad).unwrap_err().contains("n_control_points"));
    }
}
