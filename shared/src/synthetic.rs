//! Deterministic synthetic models of any size, for tests and benchmarks (not fitted to anything).
//!
//! The numbers come from a fixed integer hash, so the same arguments give the same model on every platform.

use glam::{Vec2, Vec3};

use crate::camera::ModelingCamera;
use crate::gaze::{GAZE_LAYOUT_VERSION, GAZE_LEN};
use crate::globe::GlobeShape;
use crate::matrix::Matrix;
use crate::model::{
    APERTURE_INPUTS, ApertureModel, EyeGeometry, FitReport, FullModel, LidShapeModel, ReducedModel, SkinMesh,
    SkinMotionModel, SubjectModel, TriMesh,
};
use crate::pose::{GridMap, PoseMaps, globe_radius};
use crate::target::{
    Extrapolation, LidMarginLists, SparseRows, TargetModel, TargetRestMesh, TransferReport, VertexRole,
};

/// A value in [-1, 1) from a 64-bit hash of `(seed, i)` (splitmix64).
pub fn hash_unit(seed: u64, i: u64) -> f32 {
    let mut z = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(i.wrapping_mul(0xBF58_476D_1CE4_E5B9));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    ((z >> 40) as f32 / (1u64 << 23) as f32) - 1.0
}

/// A valid model with `n_vertices` skin vertices on a grid, `n_components` principal components (U with
/// orthonormal columns), `n_control_points` per lid, and random small matrices.
pub fn model(n_vertices: usize, n_components: usize, n_control_points: usize, seed: u64) -> SubjectModel {
    let n = n_vertices.max(3);
    let side = (n as f32).sqrt().ceil() as usize;
    let mut rest_u = Vec::with_capacity(2 * n);
    let mut rest_x = Vec::with_capacity(3 * n);
    let mut uv = Vec::with_capacity(2 * n);
    for i in 0..n {
        let (x, y) = ((i % side) as f32, (i / side) as f32);
        let s = 100.0 / side as f32;
        rest_u.extend([x * s - 50.0, y * s - 30.0]);
        rest_x.extend([x * s - 50.0, y * s - 30.0, 0.0]);
        uv.extend([x / side as f32, y / side as f32]);
    }
    let mut triangles = Vec::new();
    for i in 0..n {
        let (x, y) = (i % side, i / side);
        let (r, d, rd) = (i + 1, i + side, i + side + 1);
        if x + 1 < side && rd < n {
            triangles.extend([i as u32, r as u32, rd as u32, i as u32, rd as u32, d as u32]);
        }
        let _ = y;
    }
    let n_u = 2 * n;
    let k = n_components.clamp(1, GAZE_LEN);
    let u = orthonormal_columns(n_u, k, seed);
    let w = Matrix::from_fn(k, GAZE_LEN, |r, c| 3.0 * hash_unit(seed ^ 0x57, (r * GAZE_LEN + c) as u64));
    let u0: Vec<f32> = rest_u.clone();
    let n_l = 4 * n_control_points * 2;
    let l = Matrix::from_fn(n_l, GAZE_LEN, |r, c| hash_unit(seed ^ 0x11, (r * GAZE_LEN + c) as u64));
    let l0 = (0..n_l).map(|i| 10.0 * hash_unit(seed ^ 0x12, i as u64)).collect();
    let n_in = n_l + crate::model::SKIN_AU_INPUTS;
    let m = Matrix::from_fn(n_u, n_in, |r, c| 0.1 * hash_unit(seed ^ 0x13, (r * n_in + c) as u64));
    let u_c = (0..n_u).map(|i| rest_u[i] + hash_unit(seed ^ 0x14, i as u64)).collect();
    let aperture = ApertureModel {
        eyes: [0, 1].map(|e| {
            Matrix::from_fn(2, APERTURE_INPUTS, |r, c| hash_unit(seed ^ 0x21 ^ e, (r * APERTURE_INPUTS + c) as u64))
        }),
    };
    let eye = |x: f32| EyeGeometry { center_mm: [x, 0.0, -2.0], globe: GlobeShape::ADULT, closed_plane_y_mm: -1.5 };
    SubjectModel {
        name: format!("synthetic-{n}"),
        gaze_layout_version: GAZE_LAYOUT_VERSION,
        camera: ModelingCamera::facing_head(600.0),
        skin: SkinMesh { n_vertices: n as u32, rest_u, rest_x_mm: rest_x, atlas_uv: uv, triangles },
        eyes: [eye(31.5), eye(-31.5)],
        lid_skin_thickness_mm: 0.5,
        aperture,
        reduced: ReducedModel { u0, u, w },
        full: Some(FullModel {
            lids: LidShapeModel { n_control_points: n_control_points as u32, l0, l },
            skin_motion: SkinMotionModel { u_c, m },
            skull: TriMesh {
                positions_mm: vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0, 0.0],
                triangles: vec![0, 1, 2],
            },
        }),
        report: FitReport::default(),
    }
}

/// `k` orthonormal columns of length `n` (Gram-Schmidt on hashed vectors, in f64).
fn orthonormal_columns(n: usize, k: usize, seed: u64) -> Matrix {
    let mut cols: Vec<Vec<f64>> = Vec::with_capacity(k);
    for c in 0..k {
        let mut v: Vec<f64> = (0..n).map(|r| hash_unit(seed ^ 0x33, (c * n + r) as u64) as f64).collect();
        for prev in &cols {
            let d: f64 = v.iter().zip(prev).map(|(a, b)| a * b).sum();
            v.iter_mut().zip(prev).for_each(|(a, b)| *a -= d * b);
        }
        let norm = v.iter().map(|a| a * a).sum::<f64>().sqrt();
        v.iter_mut().for_each(|a| *a /= norm);
        cols.push(v);
    }
    Matrix::from_fn(n, k, |r, c| cols[c][r] as f32)
}

/// A small synthetic target with every vertex role and its maps (no quantization), for tests of the pose
/// and of the renderer: an `n_side x n_side` skin grid over the modeling-camera plane in front of two adult
/// globes, with a skull that dips over the eyes, `n_components` components, and two eyeball parts.
pub fn target(n_side: usize, n_components: usize) -> (TargetModel, PoseMaps) {
    let camera = ModelingCamera::facing_head(600.0);
    let centers = [Vec3::new(32.0, 0.0, 0.0), Vec3::new(-32.0, 0.0, 0.0)];
    let globe = GlobeShape::ADULT;
    let maps = target_maps(&camera, &centers, globe);
    let mut mesh = TargetMeshBuilder::new();
    mesh.add_skin_grid(n_side.max(3), &camera, &centers, &maps);
    mesh.add_eyeball_parts(&camera, &centers, globe);
    let reduced = target_reduced_model(&mesh.rest_u, &mesh.roles, n_components);
    let n = mesh.roles.len();
    let lid_margins = mesh.margins(&camera, &centers);
    let eye = EyeGeometry { center_mm: [0.0; 3], globe, closed_plane_y_mm: 0.0 };
    let target = TargetModel {
        name: "synthetic".into(),
        subject_id: "synthetic".into(),
        gaze_layout_version: GAZE_LAYOUT_VERSION,
        camera,
        mesh: TargetRestMesh {
            n_vertices: n as u32,
            positions_mm: mesh.positions_mm,
            normals: mesh.normals,
            uvs: mesh.uvs,
            triangles: mesh.triangles,
            shell_triangles: Vec::new(),
            file_to_head: glam::Mat4::IDENTITY.to_cols_array(),
        },
        roles: mesh.roles,
        rest_u: mesh.rest_u,
        depth_offset_mm: mesh.depth_offset_mm,
        reduced,
        binding: SparseRows { row_start: vec![0; n + 1], cols: Vec::new(), weights: Vec::new() },
        extrapolation: mesh.extrapolation,
        lashes: Default::default(),
        lid_margins,
        eyes: centers.map(|c| EyeGeometry { center_mm: c.to_array(), ..eye }),
        report: TransferReport::default(),
    };
    (target, maps)
}

/// The synthetic skull's depth (mm) under modeling-plane point `u`: a shallow bowl that dips 3 mm over the
/// projections of the globe `centers`.
fn target_skull_depth_mm(camera: &ModelingCamera, centers: &[Vec3; 2], u: Vec2) -> f32 {
    let dip = |c: Vec3| 3.0 * (-(u - camera.project(c).0).length_squared() / 200.0).exp();
    17.0 - 0.002 * u.length_squared() - dip(centers[0]) - dip(centers[1])
}

/// A `w x h` grid map over `[min, max]` (rows from `max.y` down) of the first `channels` values of `f` at the
/// cell centres.
fn grid_map(w: u32, h: u32, min: Vec2, max: Vec2, channels: u32, f: &dyn Fn(Vec2) -> [f32; 4]) -> GridMap {
    let mut values = Vec::new();
    for j in 0..h {
        for i in 0..w {
            let p = Vec2::new(
                min.x + (i as f32 + 0.5) / w as f32 * (max.x - min.x),
                max.y - (j as f32 + 0.5) / h as f32 * (max.y - min.y),
            );
            values.extend_from_slice(&f(p)[..channels as usize]);
        }
    }
    GridMap { width: w, height: h, channels, domain_min: min, domain_max: max, values }
}

/// [`target`]'s pose maps: the skull's depth and normals over the skin's extent, and the globe's depth for
/// both eyes.
fn target_maps(camera: &ModelingCamera, centers: &[Vec3; 2], globe: GlobeShape) -> PoseMaps {
    let skull = |u: Vec2| target_skull_depth_mm(camera, centers, u);
    let (smin, smax) = (Vec2::new(-70.0, -45.0), Vec2::new(70.0, 45.0));
    let skull_depth = grid_map(96, 64, smin, smax, 1, &|p| [skull(p), 0.0, 0.0, 0.0]);
    let skull_normal = grid_map(96, 64, smin, smax, 4, &|p| {
        let e = 0.05;
        let dx = (skull(p + Vec2::X * e) - skull(p - Vec2::X * e)) / (2.0 * e);
        let dy = (skull(p + Vec2::Y * e) - skull(p - Vec2::Y * e)) / (2.0 * e);
        let n = Vec3::new(-dx, -dy, 1.0).normalize();
        [n.x, n.y, n.z, 0.0]
    });
    let half_pi = std::f32::consts::FRAC_PI_2;
    let globe_map = grid_map(64, 64, Vec2::splat(-half_pi), Vec2::splat(half_pi), 1, &|p| {
        let d = crate::fick::gaze_direction(p.x, p.y);
        [globe.radius_mm_at(d.z.clamp(-1.0, 1.0).acos()), 0.0, 0.0, 0.0]
    });
    PoseMaps { skull_depth, skull_normal, globe_depth: [globe_map.clone(), globe_map] }
}

/// [`target`]'s rest mesh as it is built, vertex by vertex, with the extrapolation of its vertices near
/// the eyes.
struct TargetMeshBuilder {
    positions_mm: Vec<f32>,
    normals: Vec<f32>,
    uvs: Vec<f32>,
    rest_u: Vec<f32>,
    depth_offset_mm: Vec<f32>,
    roles: Vec<u8>,
    triangles: Vec<u32>,
    extrapolation: Extrapolation,
}

impl TargetMeshBuilder {
    /// No vertices yet; one neighbour per extrapolated vertex.
    fn new() -> TargetMeshBuilder {
        TargetMeshBuilder {
            positions_mm: Vec::new(),
            normals: Vec::new(),
            uvs: Vec::new(),
            rest_u: Vec::new(),
            depth_offset_mm: Vec::new(),
            roles: Vec::new(),
            triangles: Vec::new(),
            extrapolation: Extrapolation::empty(1),
        }
    }

    /// The number of vertices so far.
    fn n_vertices(&self) -> usize {
        self.positions_mm.len() / 3
    }

    /// Appends a vertex at `p_mm` with normal `normal`, texture coordinate `uv`, modeling-plane point `u`,
    /// depth offset and role.
    fn push(&mut self, p_mm: Vec3, normal: Vec3, uv: Vec2, u: Vec2, depth_offset_mm: f32, role: VertexRole) {
        self.positions_mm.extend(p_mm.to_array());
        self.normals.extend(normal.to_array());
        self.uvs.extend(uv.to_array());
        self.rest_u.extend(u.to_array());
        self.depth_offset_mm.push(depth_offset_mm);
        self.roles.push(role as u8);
    }

    /// The `n_side x n_side` skin grid on the skull (hashed depth offsets up to 0.3 mm) and its triangles:
    /// still beyond 45 mm to the side, extrapolated within 9 mm of a corneal apex's projection (towards
    /// its globe, blended down to 0 at 9 mm), covered elsewhere.
    fn add_skin_grid(&mut self, n_side: usize, camera: &ModelingCamera, centers: &[Vec3; 2], maps: &PoseMaps) {
        for j in 0..n_side {
            for i in 0..n_side {
                let t = Vec2::new(i as f32, j as f32) / (n_side - 1) as f32;
                let u = Vec2::new(-55.0 + 110.0 * t.x, -30.0 + 60.0 * t.y);
                let idx = self.n_vertices() as u32;
                let delta = 0.3 * hash_unit(0x7A, idx as u64);
                let p = camera.unproject(u, maps.skull_depth.sample(u).x + delta);
                let near = if p.distance(centers[0]) <= p.distance(centers[1]) { 0 } else { 1 };
                let role = if u.x.abs() > 45.0 {
                    VertexRole::Still
                } else if u.distance(camera.project(centers[near]).0) < 9.0 {
                    let q = p - centers[near];
                    let ex = &mut self.extrapolation;
                    ex.vertices.push(idx);
                    ex.neighbors.push(0);
                    ex.weights.push(1.0);
                    ex.blend.push(1.0 - u.distance(camera.project(centers[near]).0) / 9.0);
                    ex.globe_offset_mm.push(q.length() - globe_radius(&maps.globe_depth[near], q.normalize()));
                    ex.globe.push(near as u8);
                    VertexRole::Extrapolated
                } else {
                    VertexRole::Covered
                };
                let n = maps.skull_normal.sample(u).truncate().normalize();
                self.push(p, n, t, u, delta, role);
            }
        }
        for j in 0..n_side - 1 {
            for i in 0..n_side - 1 {
                let a = (j * n_side + i) as u32;
                let s = n_side as u32;
                self.triangles.extend([a, a + 1, a + s + 1, a, a + s + 1, a + s]);
            }
        }
    }

    /// Lid margins on the skin grid: per eye, in each grid column within 10 of the globe's projection, the
    /// covered vertex nearest above (upper lid) and below (lower lid) the extrapolated disc, inner first.
    fn margins(&self, camera: &ModelingCamera, centers: &[Vec3; 2]) -> LidMarginLists {
        let mut lids: [Vec<u32>; 4] = Default::default();
        for (g, c) in centers.iter().enumerate() {
            let cu = camera.project(*c).0;
            for (side, sign) in [(0, 1.0f32), (1, -1.0)] {
                let mut best: Vec<(i32, f32, u32)> = Vec::new();
                for (v, role) in self.roles.iter().enumerate() {
                    let u = Vec2::new(self.rest_u[2 * v], self.rest_u[2 * v + 1]) - cu;
                    let height = u.y * sign;
                    if *role != VertexRole::Covered as u8 || u.x.abs() > 10.0 || height < 9.0 {
                        continue;
                    }
                    let column = u.x.round() as i32;
                    match best.iter_mut().find(|b| b.0 == column) {
                        Some(b) if b.1 > height => *b = (column, height, v as u32),
                        Some(_) => {}
                        None => best.push((column, height, v as u32)),
                    }
                }
                // Inner corner first: nearest the midline.
                best.sort_by(|a, b| (cu.x + a.0 as f32).abs().total_cmp(&(cu.x + b.0 as f32).abs()));
                lids[2 * g + side] = best.into_iter().map(|b| b.2).collect();
            }
        }
        LidMarginLists { lids }
    }

    /// The eyeball parts: a ring of eight points on each globe around its corneal apex, fanned.
    fn add_eyeball_parts(&mut self, camera: &ModelingCamera, centers: &[Vec3; 2], globe: GlobeShape) {
        for (g, c) in centers.iter().enumerate() {
            let base = self.n_vertices() as u32;
            for s in 0..9 {
                let dir = if s == 0 {
                    Vec3::Z
                } else {
                    let a = std::f32::consts::TAU * s as f32 / 8.0;
                    Vec3::new(0.5 * a.cos(), 0.5 * a.sin(), 0.8)
                };
                let p = *c + globe.surface_point(dir);
                let role = if g == 0 { VertexRole::LeftGlobe } else { VertexRole::RightGlobe };
                self.push(p, dir.normalize(), Vec2::splat(0.5), camera.project(p).0, 0.0, role);
            }
            for s in 1..9u32 {
                self.triangles.extend([base, base + s, base + s % 8 + 1]);
            }
        }
    }
}

/// [`target`]'s reduced model: `n_components` hashed components that move only the covered and
/// extrapolated vertices, with u0 such that the rest gaze ([`target_rest_gaze`]) gives `rest_u`.
fn target_reduced_model(rest_u: &[f32], roles: &[u8], n_components: usize) -> ReducedModel {
    let n = roles.len();
    let k = n_components.clamp(1, crate::pose::MAX_COMPONENTS);
    let moving = |i: usize| roles[i] == VertexRole::Covered as u8 || roles[i] == VertexRole::Extrapolated as u8;
    let u =
        Matrix::from_fn(2 * n, k, |r, c| if moving(r / 2) { 0.4 * hash_unit(0x7B, (r * k + c) as u64) } else { 0.0 });
    let w = Matrix::from_fn(k, GAZE_LEN, |r, c| hash_unit(0x7C, (r * GAZE_LEN + c) as u64));
    let rest_g = target_rest_gaze_of(&w);
    let mut u0 = rest_u.to_vec();
    for (c, e) in (0..k).map(|c| (c, (0..GAZE_LEN).map(|j| w.get(c, j) * rest_g.0[j]).sum::<f32>())) {
        for (r, v) in u0.iter_mut().enumerate() {
            *v -= u.get(r, c) * e;
        }
    }
    ReducedModel { u0, u, w }
}

/// The gaze at which [`target`]'s rest mesh was made: primary gaze with 5 mm apertures.
pub fn target_rest_gaze(target: &crate::target::TargetModel) -> crate::gaze::Gaze {
    target_rest_gaze_of(&target.reduced.w)
}

fn target_rest_gaze_of(_w: &Matrix) -> crate::gaze::Gaze {
    let mut g = crate::gaze::Gaze::ZERO;
    for eye in crate::gaze::Eye::BOTH {
        g.set_apertures_mm(eye, 5.0, 5.0);
    }
    g
}

/// Gazes of a parity sweep from `rest`: primary, left, right, up, down, oblique (each with Listing's torsion),
/// closed lids, and two action units at full strength.
pub fn gaze_sweep(rest: &crate::gaze::Gaze) -> Vec<crate::gaze::Gaze> {
    use crate::gaze::{ActionUnit, Eye};
    let mut out = vec![*rest];
    for (h, v) in [(0.4f32, 0.0f32), (-0.4, 0.0), (0.0, 0.35), (0.0, -0.45), (0.3, 0.3)] {
        let mut g = *rest;
        for eye in Eye::BOTH {
            g.set_fick_radians(eye, h, v, crate::fick::listing_torsion(h, v));
        }
        out.push(g);
    }
    let mut closed = *rest;
    for eye in Eye::BOTH {
        closed.set_apertures_mm(eye, -1.0, 0.5);
    }
    let mut au = *rest;
    au.set_au(ActionUnit::BrowLowerer, 1.0);
    au.set_au(ActionUnit::UpperLidRaiser, 1.0);
    out.extend([closed, au]);
    out
}
