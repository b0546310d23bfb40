//! Optimal-step non-rigid ICP (Amberg, Romdhani and Vetter 2007, "Optimal Step Nonrigid ICP Algorithms for
//! Surface Registration"): registers a region of a moving mesh (the target character) onto a fixed template
//! surface (the captured subject's skin mesh), the registration step of paper section 5 "Target Transfer".
//!
//! Every active vertex `i` of the moving mesh carries an affine transform `X_i` (4 x 3, the transpose of a
//! 3 x 4 matrix), and for each stiffness `alpha` of a decreasing schedule the method alternates closest-point
//! correspondences with the linear least-squares problem of Amberg's eq. 12:
//!
//! `|| [alpha M (x) G; W D; beta D_L] X - [0; W U; U_L] ||^2`
//!
//! `M` is the node-arc incidence matrix of the edges between active vertices, `G = diag(1, 1, 1, gamma)`,
//! `D` holds `[x_i^T, 1]` in block `i`, `U` the closest template points, `W` the per-vertex weights (0 for
//! rejected matches: on the template's boundary, too far, normals too different, non-finite) and `D_L`,
//! `U_L` the landmarks. `alpha`, `W` and `beta` multiply residuals, so they enter the normal equations
//! squared.
//!
//! **Solver.** The normal equations `(A^T A) X = A^T B` are solved in f64 with a sparse Cholesky
//! factorization (faer). The sparsity pattern of `A^T A` (dense 4 x 4 blocks on the diagonal, diagonal 4 x 4
//! blocks per edge) is the same for every `alpha`, `W` and `beta` because every structural entry is kept,
//! zero-weighted ones included; so the fill-reducing order (approximate minimum degree on the vertex graph,
//! each vertex's 4 unknowns kept together) and the symbolic factorization are computed once per call, and
//! only the numeric factorization is redone, into the same buffers. An iteration whose stiffness, landmark
//! weight and set of accepted matches equal those of the one before has the same `A^T A` (the closest
//! points only enter `A^T B`) and reuses its factor outright. The x, y and z right-hand sides are solved
//! together.
//!
//! **Units.** The system is set up in units of the mean edge length `h` of the active region, centred on the
//! region's centroid: `x' = (x - centroid) / h`. So the stiffness weights do not depend on the mesh's
//! resolution or size: `alpha` is the price of a jump of one edge length in the translation column (times
//! `gamma`) or of a unit jump in the linear part between neighbours, against a data residual of one edge
//! length. Results, distances and tolerances are in mm.
//!
//! **Landmarks.** With landmarks, a first solve at the first stiffness uses the landmarks alone (no data
//! term), so the first closest points come from a mesh already placed by them (with 4 non-coplanar
//! landmarks that places an affinely moved mesh exactly). Their weight then decays as
//! `beta_k = landmark_weight * sqrt(alpha_k / alpha_0)`: slower than `alpha` itself, which left the corner
//! landmarks of the bent-grid test 0.28 mm off where the square root leaves them 0.004 mm off.
//!
//! **Proximal term.** A tiny multiple (`1e-10` of the largest diagonal entry) of `||X - X_prev||^2` is added
//! to the normal equations: it vanishes at a fixed point, and it keeps the system positive definite when a
//! connected part of the region has no accepted match and no landmark (that part keeps its transform).

use std::num::NonZeroUsize;
use std::time::Instant;

use faer::dyn_stack::{MemBuffer, MemStack};
use faer::perm::PermRef;
use faer::sparse::linalg::amd;
use faer::sparse::linalg::cholesky::{
    CholeskySymbolicParams, LltRef, SymbolicCholesky, SymmetricOrdering, factorize_symbolic_cholesky,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, Par, Side};
use glam::{DVec3, Vec3};
use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::progress::Progress;

/// A closest point closer than this (mm) to a boundary edge or vertex counts as on the boundary.
const BOUNDARY_TOLERANCE_MM: f64 = 1e-4;

/// Triangle candidates fetched first per closest-point query (nearest centroids); the query widens the set
/// until the kd-tree's distance bound proves that no other triangle can be closer.
const FIRST_CANDIDATES: usize = 16;

/// Regions with fewer active vertices match their closest points on one thread.
const PARALLEL_MIN_VERTICES: usize = 2000;

/// Most threads the closest-point search uses.
const MAX_THREADS: usize = 8;

/// Weight of the proximal term relative to the largest diagonal entry of `A^T A` (see the module docs).
const PROXIMAL_WEIGHT: f64 = 1e-10;

/// A triangle mesh used as the fixed template of a registration (the captured subject's skin mesh, mm).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Surface {
    /// Vertex positions (mm).
    pub positions: Vec<Vec3>,
    /// Triangles as indices into `positions`, counter-clockwise seen from the outside.
    pub triangles: Vec<[u32; 3]>,
}

/// Closest-point queries on a [`Surface`], with its normals and boundary: built once per template.
///
/// Queries use a kd-tree over triangle centroids and the exact point-triangle distance (Ericson 2005,
/// "Real-Time Collision Detection" 5.1.5, in f64) over the nearest candidates; candidates are added until the
/// centroid distance minus the largest centroid-to-vertex radius exceeds the best distance found, so the
/// answer is exact, not approximate.
#[derive(Debug)]
pub struct SurfaceIndex {
    positions: Vec<DVec3>,
    triangles: Vec<[u32; 3]>,
    tree: ImmutableKdTree<f32, 3>,
    max_radius: f64,
    vertex_normals: Vec<Vec3>,
    face_normals: Vec<Vec3>,
    boundary_edges: Vec<[bool; 3]>,
    boundary_vertices: Vec<bool>,
}

/// The closest point of a [`SurfaceIndex`] to a query point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Closest {
    /// The closest point on the surface (mm).
    pub point: Vec3,
    /// Index of the triangle that holds it.
    pub triangle: u32,
    /// Barycentric coordinates of `point` in `triangle`, in the order of its vertices; they sum to 1.
    pub barycentric: [f32; 3],
    /// Distance from the query point to `point` (mm).
    pub distance: f32,
    /// The closest point lies on a boundary edge or boundary vertex of the surface (within 1e-4 mm).
    pub on_boundary: bool,
    /// The vertex normals of `triangle` interpolated at `point` and normalized (the face normal where they
    /// cancel; zero for a degenerate triangle without normals).
    pub normal: Vec3,
}

/// Settings of a registration; [`Default`] gives the values below.
#[derive(Clone, Debug, PartialEq)]
pub struct NicpConfig {
    /// Stiffness weights `alpha`, one outer step each, decreasing; default `[100, 50, 20, 10, 5, 2, 1, 0.5]`.
    /// They are relative to the mean edge length of the active region (see the module docs), so the same
    /// schedule suits meshes of any resolution and size.
    pub stiffness: Vec<f32>,
    /// Most inner ICP iterations (correspondences, then one solve) per stiffness; default 3.
    pub iterations_per_stiffness: usize,
    /// A stiffness step ends early when no vertex moved more than this in its last iteration (mm); default
    /// 1e-3.
    pub tolerance_mm: f32,
    /// Weight of the translation column against the linear part in the stiffness term; default 1.
    pub gamma: f32,
    /// Landmark weight `beta` at the first stiffness; it decreases with the stiffness as in Amberg et al.,
    /// here as `beta_k = landmark_weight * sqrt(alpha_k / alpha_0)`; default 10 (against a data weight of 1
    /// per vertex). Like `alpha` and the data weights it multiplies the residual, so it enters the normal
    /// equations squared. 0 turns the landmarks off.
    pub landmark_weight: f32,
    /// Matches whose template normal differs from the deformed vertex normal by more than this are rejected
    /// (degrees); default 60.
    pub max_normal_angle_deg: f32,
    /// Matches farther than this are rejected (mm); default 10.
    pub max_distance_mm: f32,
    /// Reject matches on the template's boundary edges and vertices, so the part of the region that lies
    /// beyond the template follows by stiffness instead of collapsing onto the border; default true.
    pub reject_boundary: bool,
}

impl Default for NicpConfig {
    fn default() -> NicpConfig {
        NicpConfig {
            stiffness: vec![100.0, 50.0, 20.0, 10.0, 5.0, 2.0, 1.0, 0.5],
            iterations_per_stiffness: 3,
            tolerance_mm: 1e-3,
            gamma: 1.0,
            landmark_weight: 10.0,
            max_normal_angle_deg: 60.0,
            max_distance_mm: 10.0,
            reject_boundary: true,
        }
    }
}

/// A vertex of the moving mesh and the place where it must go.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Landmark {
    /// Index into the moving mesh's positions; the vertex must be active.
    pub vertex: u32,
    /// Where it must go (mm, template space).
    pub target: Vec3,
}

/// What a registration did and how well it fits.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct NicpStats {
    /// Inner iterations run in all (each one correspondence search and one solve).
    pub iterations: usize,
    /// Number of active vertices (the unknowns are 4 times as many rows of `X`).
    pub n_active: usize,
    /// Mean distance of the accepted matches after the last solve (mm; 0 when none is accepted).
    pub final_mean_distance_mm: f32,
    /// Largest distance of the accepted matches after the last solve (mm; 0 when none is accepted).
    pub final_max_distance_mm: f32,
    /// Fraction of active vertices whose final match is accepted (not rejected as boundary, too far, normals
    /// too different or non-finite).
    pub matched_fraction: f32,
    /// Root mean square distance of the landmark vertices from their targets after the last solve (mm; 0
    /// without landmarks).
    pub landmark_rms_mm: f32,
    /// Symbolic factorizations computed: 1 per call, since the sparsity pattern never changes.
    pub symbolic_factorizations: usize,
    /// Numeric factorizations computed: one per iteration, except where an iteration keeps the stiffness,
    /// the landmark weight and the set of accepted matches of the one before (its factor is used again).
    pub numeric_factorizations: usize,
    /// Stored entries of the Cholesky factor (a measure of its fill-in).
    pub factor_nonzeros: usize,
    /// Time spent in closest-point queries and deformed normals (s).
    pub seconds_closest: f64,
    /// Time spent filling `A^T A` and `A^T B` (s).
    pub seconds_assemble: f64,
    /// Time spent in the symbolic and the numeric factorizations (s).
    pub seconds_factorize: f64,
    /// Time spent in the triangular solves (s).
    pub seconds_solve: f64,
    /// Wall time of the whole call (s).
    pub seconds_total: f64,
}

/// What went wrong in a registration.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum NicpErrorKind {
    /// No vertex of the moving mesh is active.
    EmptyRegion,
    /// A mesh, a landmark or a setting cannot be used (out of range, non-finite, mismatched lengths).
    BadInput,
    /// The normal equations are not numerically positive definite.
    NotPositiveDefinite,
    /// The caller's cancel check returned true.
    Cancelled,
}

/// An error from a registration; the message is lower case and says what to fix.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct NicpError {
    /// What kind of problem.
    pub kind: NicpErrorKind,
    /// Lower-case message with a hint.
    pub message: String,
}

impl NicpError {
    fn new(kind: NicpErrorKind, message: String) -> NicpError {
        NicpError { kind, message }
    }

    fn bad_input(message: String) -> NicpError {
        NicpError::new(NicpErrorKind::BadInput, message)
    }
}

/// Mean length of the mesh's distinct edges (each edge counted once however many triangles share it), in
/// the units of `positions`; 0 without triangles. Triangles with an index out of range are skipped.
pub fn mean_edge_length(positions: &[Vec3], triangles: &[[u32; 3]]) -> f32 {
    let n = positions.len();
    let valid: Vec<[u32; 3]> = triangles.iter().copied().filter(|t| t.iter().all(|&v| (v as usize) < n)).collect();
    let edges = unique_edges(&valid);
    if edges.is_empty() {
        return 0.0;
    }
    let sum: f64 =
        edges.iter().map(|&(a, b)| positions[a as usize].as_dvec3().distance(positions[b as usize].as_dvec3())).sum();
    (sum / edges.len() as f64) as f32
}

/// The distinct edges `(a, b)` with `a < b` of the triangles, sorted; self-loops of degenerate triangles
/// are dropped.
fn unique_edges(triangles: &[[u32; 3]]) -> Vec<(u32, u32)> {
    let mut edges = Vec::with_capacity(triangles.len() * 3);
    for t in triangles {
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if a != b {
                edges.push((a.min(b), a.max(b)));
            }
        }
    }
    edges.sort_unstable();
    edges.dedup();
    edges
}

/// Area-weighted vertex normals (normalized; zero for vertices without a non-degenerate triangle).
fn vertex_normals_of(positions: &[DVec3], triangles: &[[u32; 3]]) -> Vec<Vec3> {
    let sums = crate::geometry::face_normal_sums(positions, triangles, None, |n| n);
    sums.into_iter().map(|n| n.normalize_or_zero().as_vec3()).collect()
}

impl SurfaceIndex {
    /// Builds the index of a template: kd-tree, vertex and face normals, boundary edges.
    ///
    /// Errors (kind `BadInput`) when the surface has no triangle, a triangle index is out of range or a
    /// position is not finite.
    pub fn new(s: &Surface) -> Result<SurfaceIndex, NicpError> {
        if s.triangles.is_empty() {
            return Err(NicpError::bad_input(
                "template surface has no triangles; pass the captured subject's skin mesh with its faces".into(),
            ));
        }
        if let Some(i) = s.positions.iter().position(|p| !p.is_finite()) {
            return Err(NicpError::bad_input(format!(
                "template vertex {i} is not finite ({}); remove or fix non-finite positions",
                s.positions[i]
            )));
        }
        let n = s.positions.len();
        if let Some((t, tri)) = s.triangles.iter().enumerate().find(|(_, t)| t.iter().any(|&v| v as usize >= n)) {
            return Err(NicpError::bad_input(format!(
                "template triangle {t} ({tri:?}) indexes past the {n} vertices; check the face indices"
            )));
        }
        let positions: Vec<DVec3> = s.positions.iter().map(|p| p.as_dvec3()).collect();
        let mut centroids = Vec::with_capacity(s.triangles.len());
        let mut max_radius = 0.0f64;
        let mut face_normals = Vec::with_capacity(s.triangles.len());
        for t in &s.triangles {
            let [a, b, c] = t.map(|v| positions[v as usize]);
            let centroid = (a + b + c) / 3.0;
            let stored = centroid.as_vec3().as_dvec3();
            for v in [a, b, c] {
                max_radius = max_radius.max(v.distance(stored));
            }
            centroids.push(centroid.as_vec3().to_array());
            face_normals.push((b - a).cross(c - a).normalize_or_zero().as_vec3());
        }
        let tree = ImmutableKdTree::<f32, 3>::new_from_slice(&centroids).map_err(|e| {
            NicpError::bad_input(format!("cannot build the kd-tree of triangle centroids ({e:?}); check the mesh"))
        })?;
        let vertex_normals = vertex_normals_of(&positions, &s.triangles);

        // Boundary edges: used by exactly one triangle.
        let mut edge_uses: Vec<(u32, u32, u32, u8)> = Vec::with_capacity(s.triangles.len() * 3);
        for (ti, t) in s.triangles.iter().enumerate() {
            for k in 0..3u8 {
                let (a, b) = (t[k as usize], t[(k as usize + 1) % 3]);
                edge_uses.push((a.min(b), a.max(b), ti as u32, k));
            }
        }
        edge_uses.sort_unstable();
        let mut boundary_edges = vec![[false; 3]; s.triangles.len()];
        let mut boundary_vertices = vec![false; n];
        let mut start = 0;
        while start < edge_uses.len() {
            let (a, b, _, _) = edge_uses[start];
            let mut end = start + 1;
            while end < edge_uses.len() && edge_uses[end].0 == a && edge_uses[end].1 == b {
                end += 1;
            }
            if end - start == 1 && a != b {
                let (_, _, ti, k) = edge_uses[start];
                boundary_edges[ti as usize][k as usize] = true;
                boundary_vertices[a as usize] = true;
                boundary_vertices[b as usize] = true;
            }
            start = end;
        }
        Ok(SurfaceIndex {
            positions,
            triangles: s.triangles.clone(),
            tree,
            max_radius,
            vertex_normals,
            face_normals,
            boundary_edges,
            boundary_vertices,
        })
    }

    /// The closest point of the surface to `p` (NaN point, distance, barycentric coordinates and normal for a
    /// non-finite `p`).
    pub fn closest(&self, p: Vec3) -> Closest {
        // An infinite limit always finds a triangle for a finite point (the surface has at least one).
        self.closest_within(p, f32::INFINITY).unwrap_or(Closest {
            point: Vec3::NAN,
            triangle: 0,
            barycentric: [f32::NAN; 3],
            distance: f32::NAN,
            on_boundary: false,
            normal: Vec3::NAN,
        })
    }

    /// The closest point of the surface to `p` if it is at most `max_distance` away (mm); cheaper than
    /// [`SurfaceIndex::closest`] for far points. `None` also for a non-finite `p`.
    pub fn closest_within(&self, p: Vec3, max_distance: f32) -> Option<Closest> {
        if !p.is_finite() {
            return None;
        }
        let n_tri = self.triangles.len();
        let pd = p.as_dvec3();
        let limit = f64::from(max_distance);
        let query = p.to_array();
        let k = FIRST_CANDIDATES.min(n_tri);
        let mut best: Option<(f64, u32, DVec3, [f64; 3])> = None;
        let consider = |ti: u32, best: &mut Option<(f64, u32, DVec3, [f64; 3])>| {
            let [a, b, c] = self.triangles[ti as usize].map(|v| self.positions[v as usize]);
            let (q, bary) = closest_on_triangle(pd, a, b, c);
            let d = pd.distance(q);
            let better = match *best {
                None => true,
                Some((bd, bt, _, _)) => d < bd || (d == bd && ti < bt),
            };
            if better {
                *best = Some((d, ti, q, bary));
            }
        };
        let found = self.tree.query(&query).nearest_n::<SquaredEuclidean<f32>>(NonZeroUsize::new(k)?).execute();
        for item in &found {
            consider(item.item, &mut best);
        }
        if found.len() == k && k < n_tri {
            // Every triangle not fetched has its centroid at least `d_k` away, so its distance is at least
            // `d_k - max_radius`; the slack covers the f32 rounding of the tree's coordinates and distances.
            let best_d = best.map_or(f64::INFINITY, |b| b.0).min(limit);
            let d_k = f64::from(found[found.len() - 1].distance).sqrt();
            let slack = 1e-5 * (1.0 + d_k + pd.length());
            if d_k - self.max_radius - slack <= best_d {
                // A triangle closer than `best_d` has its centroid within `best_d + max_radius`: one radius
                // query fetches them all (the first ones again, which cannot change the answer).
                let r = best_d + self.max_radius + slack;
                let near = self.tree.query(&query).within::<SquaredEuclidean<f32>>((r * r) as f32).unsorted().execute();
                for item in &near {
                    consider(item.item, &mut best);
                }
            }
        }
        let (d, ti, q, bary) = best?;
        if d > limit {
            return None;
        }
        Some(Closest {
            point: q.as_vec3(),
            triangle: ti,
            barycentric: bary.map(|b| b as f32),
            distance: d as f32,
            on_boundary: self.is_on_boundary(ti, q),
            normal: self.interpolated_normal(ti, bary),
        })
    }

    fn is_on_boundary(&self, ti: u32, q: DVec3) -> bool {
        let t = self.triangles[ti as usize];
        for k in 0..3 {
            let (a, b) = (t[k], t[(k + 1) % 3]);
            if self.boundary_edges[ti as usize][k] {
                let (pa, pb) = (self.positions[a as usize], self.positions[b as usize]);
                let (on_edge, _) = closest_on_segment(q, pa, pb);
                if on_edge.distance(q) <= BOUNDARY_TOLERANCE_MM {
                    return true;
                }
            }
            if self.boundary_vertices[a as usize] && self.positions[a as usize].distance(q) <= BOUNDARY_TOLERANCE_MM {
                return true;
            }
        }
        false
    }

    fn interpolated_normal(&self, ti: u32, bary: [f64; 3]) -> Vec3 {
        let t = self.triangles[ti as usize];
        let n: Vec3 = (0..3).map(|k| self.vertex_normals[t[k] as usize] * bary[k] as f32).sum();
        let n = n.normalize_or_zero();
        if n == Vec3::ZERO { self.face_normals[ti as usize] } else { n }
    }

    /// The template's vertex positions (mm).
    pub fn positions(&self) -> Vec<Vec3> {
        self.positions.iter().map(|p| p.as_vec3()).collect()
    }

    /// The template's triangles.
    pub fn triangles(&self) -> &[[u32; 3]] {
        &self.triangles
    }

    /// Area-weighted unit vertex normals (zero for a vertex without a non-degenerate triangle).
    pub fn vertex_normals(&self) -> &[Vec3] {
        &self.vertex_normals
    }

    /// Unit face normals, counter-clockwise (zero for a degenerate triangle).
    pub fn face_normals(&self) -> &[Vec3] {
        &self.face_normals
    }

    /// Whether edge `k` of `triangle` (from its vertex `k` to vertex `(k + 1) % 3`) is used by exactly one
    /// triangle.
    pub fn is_boundary_edge(&self, triangle: u32, k: usize) -> bool {
        self.boundary_edges[triangle as usize][k % 3]
    }

    /// Whether each vertex lies on a boundary edge.
    pub fn boundary_vertices(&self) -> &[bool] {
        &self.boundary_vertices
    }
}

/// Closest point to `p` on segment `a b` and its parameter (0 at `a`).
fn closest_on_segment(p: DVec3, a: DVec3, b: DVec3) -> (DVec3, f64) {
    let ab = b - a;
    let len2 = ab.length_squared();
    if len2 <= 0.0 {
        return (a, 0.0);
    }
    let t = ((p - a).dot(ab) / len2).clamp(0.0, 1.0);
    (a + ab * t, t)
}

/// Closest point to `p` on triangle `a b c` and its barycentric coordinates (Ericson 2005, "Real-Time
/// Collision Detection" 5.1.5); a degenerate (zero-area) triangle is treated as its three edges.
fn closest_on_triangle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> (DVec3, [f64; 3]) {
    let ab = b - a;
    let ac = c - a;
    let area2 = ab.cross(ac).length_squared();
    if area2 <= 1e-24 * ab.length_squared() * ac.length_squared() || area2 == 0.0 {
        return closest_on_degenerate(p, a, b, c);
    }
    let ap = p - a;
    let d1 = ab.dot(ap);
    let d2 = ac.dot(ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (a, [1.0, 0.0, 0.0]);
    }
    let bp = p - b;
    let d3 = ab.dot(bp);
    let d4 = ac.dot(bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (b, [0.0, 1.0, 0.0]);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (a + ab * v, [1.0 - v, v, 0.0]);
    }
    let cp = p - c;
    let d5 = ab.dot(cp);
    let d6 = ac.dot(cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (c, [0.0, 0.0, 1.0]);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (a + ac * w, [1.0 - w, 0.0, w]);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + (c - b) * w, [0.0, 1.0 - w, w]);
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    (a + ab * v + ac * w, [1.0 - v - w, v, w])
}

fn closest_on_degenerate(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> (DVec3, [f64; 3]) {
    let (qab, tab) = closest_on_segment(p, a, b);
    let (qbc, tbc) = closest_on_segment(p, b, c);
    let (qca, tca) = closest_on_segment(p, c, a);
    let candidates = [(qab, [1.0 - tab, tab, 0.0]), (qbc, [0.0, 1.0 - tbc, tbc]), (qca, [tca, 0.0, 1.0 - tca])];
    let mut best = candidates[0];
    for cand in &candidates[1..] {
        if p.distance_squared(cand.0) < p.distance_squared(best.0) {
            best = *cand;
        }
    }
    best
}

/// The lower triangle of `A^T A` in compressed-column form, with the positions of its entries.
///
/// Column `4 i + k` (vertex `i`, component `k` of `[x, y, z, 1]`) holds the rows `4 i + k .. 4 i + 4` of the
/// diagonal block, then `4 j + k` for every neighbour `j > i` in increasing order (the stiffness term
/// `alpha^2 (M^T M) (x) G^2` couples only equal components).
struct Pattern {
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
    /// Neighbours `j > i` of every local vertex, sorted.
    upper: Vec<Vec<u32>>,
    /// Number of neighbours of every local vertex.
    degree: Vec<u32>,
}

impl Pattern {
    fn new(n: usize, edges: &[(u32, u32)]) -> Pattern {
        let mut upper = vec![Vec::new(); n];
        let mut degree = vec![0u32; n];
        for &(i, j) in edges {
            upper[i as usize].push(j);
            degree[i as usize] += 1;
            degree[j as usize] += 1;
        }
        for u in &mut upper {
            u.sort_unstable();
        }
        let mut col_ptr = Vec::with_capacity(4 * n + 1);
        let mut row_idx = Vec::new();
        col_ptr.push(0);
        for (i, up) in upper.iter().enumerate() {
            for k in 0..4 {
                for k2 in k..4 {
                    row_idx.push(4 * i + k2);
                }
                for &j in up {
                    row_idx.push(4 * j as usize + k);
                }
                col_ptr.push(row_idx.len());
            }
        }
        Pattern { col_ptr, row_idx, upper, degree }
    }

    fn symbolic(&self) -> SymbolicSparseColMatRef<'_, usize> {
        let dim = self.col_ptr.len() - 1;
        SymbolicSparseColMatRef::new_checked(dim, dim, &self.col_ptr, None, &self.row_idx)
    }

    /// Index in the values of entry `(4 i + k2, 4 i + k)`, `k2 >= k`.
    fn diag(&self, i: usize, k: usize, k2: usize) -> usize {
        self.col_ptr[4 * i + k] + (k2 - k)
    }
}

/// Checks the inputs of [`register`]; returns the local index of every vertex (`u32::MAX` when inactive).
fn validate(
    moving_positions: &[Vec3],
    moving_triangles: &[[u32; 3]],
    active: &[bool],
    landmarks: &[Landmark],
    config: &NicpConfig,
) -> Result<Vec<u32>, NicpError> {
    let n = moving_positions.len();
    if active.len() != n {
        return Err(NicpError::bad_input(format!(
            "the active mask has {} entries but the moving mesh has {n} vertices; pass one flag per vertex",
            active.len()
        )));
    }
    if let Some(i) = moving_positions.iter().position(|p| !p.is_finite()) {
        return Err(NicpError::bad_input(format!(
            "moving vertex {i} is not finite ({}); remove or fix non-finite positions",
            moving_positions[i]
        )));
    }
    if let Some((t, tri)) = moving_triangles.iter().enumerate().find(|(_, t)| t.iter().any(|&v| v as usize >= n)) {
        return Err(NicpError::bad_input(format!(
            "moving triangle {t} ({tri:?}) indexes past the {n} vertices; check the face indices"
        )));
    }
    let mut local = vec![u32::MAX; n];
    let mut n_active = 0u32;
    for (i, &a) in active.iter().enumerate() {
        if a {
            local[i] = n_active;
            n_active += 1;
        }
    }
    if n_active == 0 {
        return Err(NicpError::new(
            NicpErrorKind::EmptyRegion,
            format!("no vertex of the {n}-vertex moving mesh is active; mark the region to register as active"),
        ));
    }
    for (l, lm) in landmarks.iter().enumerate() {
        if lm.vertex as usize >= n {
            return Err(NicpError::bad_input(format!(
                "landmark {l} names vertex {} but the moving mesh has {n} vertices; use 0-based vertex indices",
                lm.vertex
            )));
        }
        if !active[lm.vertex as usize] {
            return Err(NicpError::bad_input(format!(
                "landmark {l} names vertex {}, which is not active; mark it active or drop the landmark",
                lm.vertex
            )));
        }
        if !lm.target.is_finite() {
            return Err(NicpError::bad_input(format!(
                "landmark {l} has a non-finite target ({}); give finite template coordinates",
                lm.target
            )));
        }
    }
    let c = config;
    if c.stiffness.is_empty() || c.stiffness.iter().any(|a| !(a.is_finite() && *a > 0.0)) {
        return Err(NicpError::bad_input(format!(
            "stiffness schedule {:?} must be non-empty, finite and positive; e.g. [100, 50, 20, 10, 5, 2, 1, 0.5]",
            c.stiffness
        )));
    }
    if c.iterations_per_stiffness == 0 {
        return Err(NicpError::bad_input("iterations_per_stiffness is 0; use at least 1 (default 3)".into()));
    }
    let checks: [(&str, f32, bool, &str); 5] = [
        ("tolerance_mm", c.tolerance_mm, c.tolerance_mm >= 0.0, "default 1e-3"),
        ("gamma", c.gamma, c.gamma > 0.0, "default 1"),
        ("landmark_weight", c.landmark_weight, c.landmark_weight >= 0.0, "default 10"),
        (
            "max_normal_angle_deg",
            c.max_normal_angle_deg,
            c.max_normal_angle_deg > 0.0 && c.max_normal_angle_deg <= 180.0,
            "use (0, 180], default 60",
        ),
        ("max_distance_mm", c.max_distance_mm, c.max_distance_mm > 0.0, "default 10"),
    ];
    for (name, value, ok, hint) in checks {
        if !(ok && value.is_finite()) {
            return Err(NicpError::bad_input(format!("{name} = {value} is out of range; {hint}")));
        }
    }
    Ok(local)
}

/// Per-vertex correspondences of one iteration, for the active vertices in local order.
struct Matches {
    /// Target point in normalized units, meaningful where `weight > 0`.
    target: Vec<DVec3>,
    /// 1 for an accepted match, 0 for a rejected one.
    weight: Vec<f64>,
    /// Distance to the match (mm), meaningful where `weight > 0`.
    distance: Vec<f64>,
}

/// Everything [`register`] keeps between iterations.
struct Registration<'a> {
    template: &'a SurfaceIndex,
    config: &'a NicpConfig,
    /// Global index of every active vertex.
    active_idx: Vec<u32>,
    /// Local index of every vertex (`u32::MAX` when inactive).
    local: Vec<u32>,
    /// Triangles with at least one active vertex (their normals feed the active vertices).
    touching: Vec<[u32; 3]>,
    centroid: DVec3,
    h: f64,
    /// `[x', y', z', 1]` of every active vertex in normalized units (the rows of `D`).
    v: Vec<[f64; 4]>,
    /// Current positions of every vertex (mm): inactive ones as given, active ones deformed.
    positions: Vec<Vec3>,
}

impl Registration<'_> {
    fn to_mm(&self, p: DVec3) -> DVec3 {
        p * self.h + self.centroid
    }

    fn to_normalized(&self, p: DVec3) -> DVec3 {
        (p - self.centroid) / self.h
    }

    /// Closest-point matches of the current positions, with the rejection rules of the config.
    fn matches(&self) -> Matches {
        let n = self.active_idx.len();
        // Deformed normals of the active vertices.
        let mut normals = vec![DVec3::ZERO; n];
        for t in &self.touching {
            let [a, b, c] = t.map(|v| self.positions[v as usize].as_dvec3());
            let nrm = (b - a).cross(c - a);
            for &v in t {
                let l = self.local[v as usize];
                if l != u32::MAX {
                    normals[l as usize] += nrm;
                }
            }
        }
        let cos_max = f64::from(self.config.max_normal_angle_deg).to_radians().cos();
        let mut m = Matches { target: vec![DVec3::ZERO; n], weight: vec![0.0; n], distance: vec![0.0; n] };
        let match_range = |first: usize, target: &mut [DVec3], weight: &mut [f64], distance: &mut [f64]| {
            for (o, l) in (first..first + target.len()).enumerate() {
                let p = self.positions[self.active_idx[l] as usize];
                let Some(c) = self.template.closest_within(p, self.config.max_distance_mm) else { continue };
                if !(c.point.is_finite() && c.distance.is_finite()) {
                    continue;
                }
                if self.config.reject_boundary && c.on_boundary {
                    continue;
                }
                let nv = normals[l].normalize_or_zero();
                if nv != DVec3::ZERO && c.normal != Vec3::ZERO && nv.dot(c.normal.as_dvec3()) < cos_max - 1e-12 {
                    continue;
                }
                target[o] = self.to_normalized(c.point.as_dvec3());
                weight[o] = 1.0;
                distance[o] = f64::from(c.distance);
            }
        };
        // The queries are independent: split them over the cores for large regions.
        let threads = std::thread::available_parallelism().map_or(1, |t| t.get()).clamp(1, MAX_THREADS);
        if n < PARALLEL_MIN_VERTICES || threads == 1 {
            match_range(0, &mut m.target, &mut m.weight, &mut m.distance);
        } else {
            let chunk = n.div_ceil(threads);
            std::thread::scope(|scope| {
                let parts =
                    m.target.chunks_mut(chunk).zip(m.weight.chunks_mut(chunk)).zip(m.distance.chunks_mut(chunk));
                for (t, ((target, weight), distance)) in parts.enumerate() {
                    let match_range = &match_range;
                    scope.spawn(move || match_range(t * chunk, target, weight, distance));
                }
            });
        }
        m
    }
}

/// Registers the active region of a moving mesh onto a template surface with optimal-step non-rigid ICP
/// (Amberg et al. 2007); returns the new positions of every vertex (inactive ones unchanged) and statistics.
///
/// `active` has one flag per moving vertex; only edges between active vertices tie transforms together.
/// `landmarks` must name active vertices. `progress` is checked for cancellation at every iteration; once it
/// is cancelled the call ends with kind `Cancelled`.
///
/// Errors: `EmptyRegion` when no vertex is active; `BadInput` for a mask of the wrong length, non-finite
/// positions or targets, indices out of range, a landmark on an inactive vertex or a setting out of range;
/// `NotPositiveDefinite` when the factorization fails numerically.
pub fn register(
    moving_positions: &[Vec3],
    moving_triangles: &[[u32; 3]],
    active: &[bool],
    template: &SurfaceIndex,
    landmarks: &[Landmark],
    config: &NicpConfig,
    progress: &Progress,
) -> Result<(Vec<Vec3>, NicpStats), NicpError> {
    let start = Instant::now();
    let local = validate(moving_positions, moving_triangles, active, landmarks, config)?;
    let active_idx: Vec<u32> = (0..moving_positions.len() as u32).filter(|&i| active[i as usize]).collect();
    let n = active_idx.len();

    // Edges between active vertices, in local indices.
    let touching: Vec<[u32; 3]> =
        moving_triangles.iter().filter(|t| t.iter().any(|&v| active[v as usize])).copied().collect();
    // Every edge with both ends active counts, also from triangles with an inactive third vertex.
    let mut edges: Vec<(u32, u32)> = unique_edges(&touching)
        .into_iter()
        .filter(|&(a, b)| active[a as usize] && active[b as usize])
        .map(|(a, b)| (local[a as usize], local[b as usize]))
        .collect();
    edges.sort_unstable();

    let (centroid, h, v) = normalized_frame(moving_positions, moving_triangles, &active_idx, &edges);
    let mut reg = Registration {
        template,
        config,
        active_idx,
        local,
        touching,
        centroid,
        h,
        v,
        positions: moving_positions.to_vec(),
    };
    let landmark_targets: Vec<(usize, DVec3)> = landmarks
        .iter()
        .map(|lm| (reg.local[lm.vertex as usize] as usize, reg.to_normalized(lm.target.as_dvec3())))
        .collect();

    let mut stats = NicpStats { n_active: n, ..NicpStats::default() };
    let mut solver = Solver::new(n, &edges, config.gamma, &mut stats)?;
    let alpha0 = f64::from(config.stiffness[0]);
    let cancelled = |stats: &NicpStats| {
        NicpError::new(
            NicpErrorKind::Cancelled,
            format!("registration cancelled after {} iterations; start it again to finish", stats.iterations),
        )
    };

    // Landmarks first place the region on their own (no data term) at the first stiffness, so the first
    // closest points are taken from a roughly aligned mesh.
    if !landmarks.is_empty() && config.landmark_weight > 0.0 {
        if progress.is_cancelled() {
            return Err(cancelled(&stats));
        }
        let none = Matches { target: vec![DVec3::ZERO; n], weight: vec![0.0; n], distance: vec![0.0; n] };
        let beta = f64::from(config.landmark_weight);
        solver.step(&mut reg, &none, alpha0, beta, &landmark_targets, &mut stats)?;
    }

    for &alpha in &config.stiffness {
        let alpha = f64::from(alpha);
        let beta = f64::from(config.landmark_weight) * (alpha / alpha0).sqrt();
        for _ in 0..config.iterations_per_stiffness {
            if progress.is_cancelled() {
                return Err(cancelled(&stats));
            }
            let t0 = Instant::now();
            let m = reg.matches();
            stats.seconds_closest += t0.elapsed().as_secs_f64();
            let change = solver.step(&mut reg, &m, alpha, beta, &landmark_targets, &mut stats)?;
            if change < f64::from(config.tolerance_mm) {
                break;
            }
        }
    }

    final_fit(&reg, landmarks, &mut stats);
    stats.seconds_total = start.elapsed().as_secs_f64();
    Ok((reg.positions, stats))
}

/// The frame the registration solves in: the active vertices' centroid, the mean edge length h between them
/// (the moving mesh's mean edge length when they share no edge; 1 if that is degenerate), and the active
/// positions as homogeneous rows `[(x - centroid) / h, 1]`.
fn normalized_frame(
    moving_positions: &[Vec3],
    moving_triangles: &[[u32; 3]],
    active_idx: &[u32],
    edges: &[(u32, u32)],
) -> (DVec3, f64, Vec<[f64; 4]>) {
    let n = active_idx.len();
    let mut h = if edges.is_empty() {
        f64::from(mean_edge_length(moving_positions, moving_triangles))
    } else {
        edges
            .iter()
            .map(|&(a, b)| {
                let (ga, gb) = (active_idx[a as usize] as usize, active_idx[b as usize] as usize);
                moving_positions[ga].as_dvec3().distance(moving_positions[gb].as_dvec3())
            })
            .sum::<f64>()
            / edges.len() as f64
    };
    if !(h.is_finite() && h > 0.0) {
        h = 1.0;
    }
    let centroid = active_idx.iter().map(|&g| moving_positions[g as usize].as_dvec3()).sum::<DVec3>() / n as f64;
    let v: Vec<[f64; 4]> = active_idx
        .iter()
        .map(|&g| {
            let x = (moving_positions[g as usize].as_dvec3() - centroid) / h;
            [x.x, x.y, x.z, 1.0]
        })
        .collect();
    (centroid, h, v)
}

/// The final closest points: the matched distances and landmark error of the registered positions.
fn final_fit(reg: &Registration<'_>, landmarks: &[Landmark], stats: &mut NicpStats) {
    let n = reg.active_idx.len();
    let t0 = Instant::now();
    let m = reg.matches();
    stats.seconds_closest += t0.elapsed().as_secs_f64();
    let matched: Vec<f64> = (0..n).filter(|&i| m.weight[i] > 0.0).map(|i| m.distance[i]).collect();
    if !matched.is_empty() {
        stats.final_mean_distance_mm = (matched.iter().sum::<f64>() / matched.len() as f64) as f32;
        stats.final_max_distance_mm = matched.iter().copied().fold(0.0, f64::max) as f32;
    }
    stats.matched_fraction = matched.len() as f32 / n as f32;
    if !landmarks.is_empty() {
        let sum2: f64 = landmarks
            .iter()
            .map(|lm| reg.positions[lm.vertex as usize].as_dvec3().distance_squared(lm.target.as_dvec3()))
            .sum();
        stats.landmark_rms_mm = (sum2 / landmarks.len() as f64).sqrt() as f32;
    }
}

/// The normal equations `(A^T A) X = A^T B` with their symbolic factorization, and the current `X`.
struct Solver {
    pattern: Pattern,
    symbolic: SymbolicCholesky<usize>,
    values: Vec<f64>,
    /// Storage of the numeric factor, reused by every iteration.
    factor: Vec<f64>,
    factor_mem: MemBuffer,
    solve_mem: MemBuffer,
    /// `G^2` on the diagonal.
    g2: [f64; 4],
    /// `X`, 4 rows x 3 columns per active vertex.
    x: Vec<[[f64; 3]; 4]>,
    /// The matrix the numeric factor in `factor` belongs to; `None` before the first factorization.
    factored: Option<Factored>,
}

/// Fill-reducing order of the unknowns: approximate minimum degree on the vertex graph, each vertex's 4
/// unknowns kept together (the diagonal blocks are dense, so the factor's supernodes follow the vertices; an
/// order of the 4n scalar unknowns sees a graph 4 times as large and orders it no better).
fn block_ordering(pattern: &Pattern) -> Result<(Vec<usize>, Vec<usize>), faer::sparse::FaerError> {
    let n = pattern.upper.len();
    // Lower triangle of the vertex graph with its diagonal, column by column.
    let mut col_ptr = Vec::with_capacity(n + 1);
    let mut row_idx = Vec::with_capacity(n + pattern.upper.iter().map(Vec::len).sum::<usize>());
    col_ptr.push(0);
    for (i, up) in pattern.upper.iter().enumerate() {
        row_idx.push(i);
        row_idx.extend(up.iter().map(|&j| j as usize));
        col_ptr.push(row_idx.len());
    }
    let graph = SymbolicSparseColMatRef::new_checked(n, n, &col_ptr, None, &row_idx);
    let (mut fwd, mut inv) = (vec![0usize; n], vec![0usize; n]);
    let mut mem = MemBuffer::try_new(amd::order_scratch::<usize>(n, row_idx.len()))?;
    amd::order(&mut fwd, &mut inv, graph, amd::Control::default(), MemStack::new(&mut mem))?;
    let block_fwd = fwd.iter().flat_map(|&v| (0..4).map(move |k| 4 * v + k)).collect();
    let block_inv = inv.iter().flat_map(|&v| (0..4).map(move |k| 4 * v + k)).collect();
    Ok((block_fwd, block_inv))
}

impl Solver {
    /// The pattern of `A^T A` and its symbolic factorization (once per registration); `X` starts as the
    /// identity.
    fn new(n: usize, edges: &[(u32, u32)], gamma: f32, stats: &mut NicpStats) -> Result<Solver, NicpError> {
        let t0 = Instant::now();
        let pattern = Pattern::new(n, edges);
        let dim = 4 * n;
        let analysis_error = |e: &dyn std::fmt::Debug| {
            NicpError::bad_input(format!(
                "cannot analyse the {dim} x {dim} normal equations ({e:?}); register a smaller region"
            ))
        };
        let (fwd, inv) = block_ordering(&pattern).map_err(|e| analysis_error(&e))?;
        let symbolic_ref = pattern.symbolic();
        let symbolic = factorize_symbolic_cholesky(
            symbolic_ref,
            Side::Lower,
            SymmetricOrdering::Custom(PermRef::new_checked(&fwd, &inv, dim)),
            CholeskySymbolicParams::default(),
        )
        .map_err(|e| analysis_error(&e))?;
        let factor_mem =
            MemBuffer::try_new(symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()))
                .map_err(|e| analysis_error(&e))?;
        let solve_mem =
            MemBuffer::try_new(symbolic.solve_in_place_scratch::<f64>(3, Par::Seq)).map_err(|e| analysis_error(&e))?;
        let factor = vec![0.0; symbolic.len_val()];
        stats.symbolic_factorizations += 1;
        stats.factor_nonzeros = symbolic.len_val();
        stats.seconds_factorize += t0.elapsed().as_secs_f64();
        let gamma = f64::from(gamma);
        Ok(Solver {
            values: vec![0.0; pattern.row_idx.len()],
            pattern,
            symbolic,
            factor,
            factor_mem,
            solve_mem,
            g2: [1.0, 1.0, 1.0, gamma * gamma],
            x: vec![[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]; n],
            factored: None,
        })
    }

    /// One solve with stiffness `alpha`, landmark weight `beta` and the matches `m`; moves the active
    /// vertices of `reg` and returns the largest move (mm).
    ///
    /// `A^T A` depends on `alpha`, `beta` and the weights only (the closest points enter `A^T B`), so when
    /// they are those of the previous solve its numeric factor is used again.
    fn step(
        &mut self,
        reg: &mut Registration<'_>,
        m: &Matches,
        alpha: f64,
        beta: f64,
        landmarks: &[(usize, DVec3)],
        stats: &mut NicpStats,
    ) -> Result<f64, NicpError> {
        let n = self.x.len();
        let dim = 4 * n;
        let reuse = self.factored.as_ref().is_some_and(|f| f.alpha == alpha && f.beta == beta && f.weight == m.weight);
        if !reuse {
            self.factored = None;
            let t0 = Instant::now();
            let damping = self.assemble_matrix(reg, m, alpha, beta, landmarks);
            stats.seconds_assemble += t0.elapsed().as_secs_f64();
            let t0 = Instant::now();
            let mat = SparseColMatRef::new(self.pattern.symbolic(), &self.values);
            self.symbolic
                .factorize_numeric_llt(
                    &mut self.factor,
                    mat,
                    Side::Lower,
                    faer::linalg::cholesky::llt::factor::LltRegularization::default(),
                    Par::Seq,
                    MemStack::new(&mut self.factor_mem),
                    Default::default(),
                )
                .map_err(|e| {
                    NicpError::new(
                        NicpErrorKind::NotPositiveDefinite,
                        format!(
                            "the normal equations at stiffness {alpha} are not positive definite ({e}); \
                             check for duplicate or degenerate vertices, or add landmarks"
                        ),
                    )
                })?;
            stats.numeric_factorizations += 1;
            stats.seconds_factorize += t0.elapsed().as_secs_f64();
            self.factored = Some(Factored { alpha, beta, weight: m.weight.clone(), damping });
        }
        let damping = self.factored.as_ref().map_or(0.0, |f| f.damping);

        // A^T B: the data and landmark targets, and the proximal pull toward the current X.
        let t0 = Instant::now();
        let b2 = beta * beta;
        let mut rhs = vec![[0.0f64; 3]; dim];
        let mut add_target = |i: usize, w2: f64, u: DVec3| {
            let vi = reg.v[i];
            for k in 0..4 {
                for (c, uc) in u.to_array().into_iter().enumerate() {
                    rhs[4 * i + k][c] += w2 * vi[k] * uc;
                }
            }
        };
        for i in 0..n {
            if m.weight[i] > 0.0 {
                add_target(i, m.weight[i] * m.weight[i], m.target[i]);
            }
        }
        if b2 > 0.0 {
            for &(i, t) in landmarks {
                add_target(i, b2, t);
            }
        }
        for (row, x) in rhs.iter_mut().zip(self.x.iter().flatten()) {
            for (r, xc) in row.iter_mut().zip(x) {
                *r += damping * xc;
            }
        }
        let mut b = faer::Mat::<f64>::from_fn(dim, 3, |r, c| rhs[r][c]);
        stats.seconds_assemble += t0.elapsed().as_secs_f64();

        let t0 = Instant::now();
        LltRef::new(&self.symbolic, &self.factor).solve_in_place_with_conj(
            Conj::No,
            b.as_mut(),
            Par::Seq,
            MemStack::new(&mut self.solve_mem),
        );
        stats.seconds_solve += t0.elapsed().as_secs_f64();

        let mut change = 0.0f64;
        let mut finite = true;
        for i in 0..n {
            for k in 0..4 {
                for c in 0..3 {
                    self.x[i][k][c] = b.col_as_slice(c)[4 * i + k];
                }
            }
            let p = reg.to_mm(deform(&self.x[i], &reg.v[i]));
            finite &= p.is_finite();
            let g = reg.active_idx[i] as usize;
            change = change.max(p.distance(reg.positions[g].as_dvec3()));
            reg.positions[g] = p.as_vec3();
        }
        stats.iterations += 1;
        if !finite {
            return Err(NicpError::new(
                NicpErrorKind::NotPositiveDefinite,
                format!(
                    "the solve at stiffness {alpha} gave non-finite positions; the normal equations are too \
                     ill-conditioned: use a milder stiffness schedule or add landmarks"
                ),
            ));
        }
        Ok(change)
    }

    /// Fills the lower triangle of `A^T A` (stiffness, data and landmark terms, then the proximal term) and
    /// returns the proximal weight.
    fn assemble_matrix(
        &mut self,
        reg: &Registration<'_>,
        m: &Matches,
        alpha: f64,
        beta: f64,
        landmarks: &[(usize, DVec3)],
    ) -> f64 {
        let n = self.x.len();
        let (a2, b2, g2) = (alpha * alpha, beta * beta, self.g2);
        let pattern = &self.pattern;
        let values = &mut self.values;
        values.fill(0.0);
        let add_outer = |values: &mut [f64], i: usize, w2: f64| {
            let vi = reg.v[i];
            for k in 0..4 {
                for k2 in k..4 {
                    values[pattern.diag(i, k, k2)] += w2 * vi[k] * vi[k2];
                }
            }
        };
        for i in 0..n {
            let deg = f64::from(pattern.degree[i]);
            for k in 0..4 {
                values[pattern.diag(i, k, k)] += a2 * deg * g2[k];
            }
            for r in 0..pattern.upper[i].len() {
                for k in 0..4 {
                    values[pattern.col_ptr[4 * i + k] + (4 - k) + r] = -a2 * g2[k];
                }
            }
            if m.weight[i] > 0.0 {
                add_outer(values, i, m.weight[i] * m.weight[i]);
            }
        }
        if b2 > 0.0 {
            for &(i, _) in landmarks {
                add_outer(values, i, b2);
            }
        }
        let max_diag = (0..n)
            .flat_map(|i| (0..4).map(move |k| (i, k)))
            .map(|(i, k)| values[pattern.diag(i, k, k)])
            .fold(0.0f64, f64::max);
        let damping = PROXIMAL_WEIGHT * max_diag.max(1.0);
        for i in 0..n {
            for k in 0..4 {
                values[pattern.diag(i, k, k)] += damping;
            }
        }
        damping
    }
}

/// What the current numeric factor was computed for.
struct Factored {
    alpha: f64,
    beta: f64,
    weight: Vec<f64>,
    damping: f64,
}

/// `X_i^T v_i`: the deformed position of a vertex in normalized units.
fn deform(x: &[[f64; 3]; 4], v: &[f64; 4]) -> DVec3 {
    let mut p = [0.0; 3];
    for (c, pc) in p.iter_mut().enumerate() {
        *pc = (0..4).map(|k| x[k][c] * v[k]).sum();
    }
    DVec3::from_array(p)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Vec2;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    /// A regular grid of `nx` x `ny` vertices, `spacing` mm apart from `origin`, lifted by `f(x, y)`;
    /// triangles counter-clockwise seen from +z.
    fn grid(nx: usize, ny: usize, spacing: f32, origin: Vec2, f: impl Fn(f32, f32) -> Vec3) -> Surface {
        let mut positions = Vec::with_capacity(nx * ny);
        for j in 0..ny {
            for i in 0..nx {
                positions.push(f(origin.x + i as f32 * spacing, origin.y + j as f32 * spacing));
            }
        }
        let mut triangles = Vec::new();
        let id = |i: usize, j: usize| (j * nx + i) as u32;
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                triangles.push([id(i, j), id(i + 1, j), id(i + 1, j + 1)]);
                triangles.push([id(i, j), id(i + 1, j + 1), id(i, j + 1)]);
            }
        }
        Surface { positions, triangles }
    }

    fn face_normal(p: &[Vec3], t: [u32; 3]) -> Vec3 {
        let [a, b, c] = t.map(|v| p[v as usize]);
        (b - a).cross(c - a).normalize_or_zero()
    }

    /// The one way these tests call `register`.
    fn run(
        moving: &Surface,
        active: Option<&[bool]>,
        template: &Surface,
        landmarks: &[Landmark],
        config: &NicpConfig,
    ) -> Result<(Vec<Vec3>, NicpStats), NicpError> {
        let index = SurfaceIndex::new(template).expect("template index");
        let all = vec![true; moving.positions.len()];
        register(
            &moving.positions,
            &moving.triangles,
            active.unwrap_or(&all),
            &index,
            landmarks,
            config,
            &Progress::silent(),
        )
    }

    /// Asserts an error of the given kind whose lower-case message contains `fragment`.
    fn check_error<T: std::fmt::Debug>(result: Result<T, NicpError>, kind: NicpErrorKind, fragment: &str) {
        let e = result.expect_err("expected an error");
        assert_eq!(e.kind, kind, "{e}");
        assert!(e.message.contains(fragment), "message {:?} lacks {fragment:?}", e.message);
        assert!(!e.message.starts_with(char::is_uppercase) && !e.message.ends_with('.'), "style: {:?}", e.message);
    }

    #[test]
    fn mean_edge_length_counts_each_edge_once() {
        // 3 x 3 unit grid: 12 axis edges of 1 mm and 4 diagonals of sqrt(2) mm.
        let g = grid(3, 3, 1.0, Vec2::ZERO, |x, y| Vec3::new(x, y, 0.0));
        let expected = (12.0 + 4.0 * 2f32.sqrt()) / 16.0;
        assert!((mean_edge_length(&g.positions, &g.triangles) - expected).abs() < 1e-6);
        assert_eq!(mean_edge_length(&g.positions, &[]), 0.0);
    }

    #[test]
    fn closest_on_triangle_regions() {
        let (a, b, c) = (DVec3::ZERO, DVec3::X, DVec3::Y);
        // Face region: straight below.
        let (q, w) = closest_on_triangle(DVec3::new(0.25, 0.25, 3.0), a, b, c);
        assert!(q.distance(DVec3::new(0.25, 0.25, 0.0)) < 1e-12 && (w[0] - 0.5).abs() < 1e-12);
        // Vertex region of a, edge region of b c, vertex region of c.
        assert_eq!(closest_on_triangle(DVec3::new(-1.0, -1.0, 0.5), a, b, c).0, a);
        let (q, w) = closest_on_triangle(DVec3::new(1.0, 1.0, 0.0), a, b, c);
        assert!(q.distance(DVec3::new(0.5, 0.5, 0.0)) < 1e-12 && w[0].abs() < 1e-12);
        assert_eq!(closest_on_triangle(DVec3::new(-0.1, 2.0, 0.0), a, b, c).0, c);
        // A degenerate (collinear) triangle is its edges, without NaN.
        let (q, w) = closest_on_triangle(DVec3::new(0.5, 1.0, 0.0), a, DVec3::X, DVec3::X * 2.0);
        assert!(q.distance(DVec3::new(0.5, 0.0, 0.0)) < 1e-12 && w.iter().all(|x| x.is_finite()));
    }

    #[test]
    fn closest_agrees_with_brute_force() {
        // An irregular bumpy template: jittered grid so triangles differ in size and shape.
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut t =
            grid(15, 12, 1.3, Vec2::new(-9.0, -7.0), |x, y| Vec3::new(x, y, 1.5 * (x / 4.0).sin() * (y / 3.0).cos()));
        for p in &mut t.positions {
            *p += Vec3::new(rng.random_range(-0.4..0.4), rng.random_range(-0.4..0.4), rng.random_range(-0.2..0.2));
        }
        let index = SurfaceIndex::new(&t).unwrap();
        let (mut n_boundary, mut n_inside) = (0, 0);
        for _ in 0..2000 {
            let p =
                Vec3::new(rng.random_range(-16.0..16.0), rng.random_range(-14.0..14.0), rng.random_range(-6.0..6.0));
            let c = index.closest(p);
            let brute = t
                .triangles
                .iter()
                .map(|tri| {
                    let [a, b, cc] = tri.map(|v| t.positions[v as usize].as_dvec3());
                    p.as_dvec3().distance(closest_on_triangle(p.as_dvec3(), a, b, cc).0)
                })
                .fold(f64::INFINITY, f64::min);
            // 1e-5 mm: both are the same f64 distance rounded to f32 (ulp about 1e-6 at 10 mm).
            assert!((f64::from(c.distance) - brute).abs() < 1e-5, "{p}: {} vs {brute}", c.distance);
            // The point is where its barycentric coordinates say (1e-4 mm: f32 rounding of ~10 mm values).
            let tri = t.triangles[c.triangle as usize];
            let rebuilt: Vec3 = (0..3).map(|k| t.positions[tri[k] as usize] * c.barycentric[k]).sum();
            assert!(rebuilt.distance(c.point) < 1e-4 && (c.point.distance(p) - c.distance).abs() < 1e-4);
            assert!((c.normal.length() - 1.0).abs() < 1e-5);
            // A limit below the distance finds nothing; one above finds the same point.
            assert_eq!(index.closest_within(p, c.distance * 0.99 - 1e-3), None);
            assert_eq!(index.closest_within(p, c.distance + 1e-3).map(|x| x.distance), Some(c.distance));
            if c.on_boundary {
                n_boundary += 1;
            } else {
                n_inside += 1;
            }
        }
        // The box reaches beyond the template on every side, so both kinds of answer occur.
        assert!(n_boundary > 100 && n_inside > 100, "{n_boundary} on the boundary, {n_inside} inside");
        // Far beyond the border in x the answer is on the boundary; straight above the middle it is not.
        assert!(index.closest(Vec3::new(40.0, 0.0, 0.0)).on_boundary);
        assert!(!index.closest(Vec3::new(0.0, 0.0, 5.0)).on_boundary);
    }

    #[test]
    fn flat_grid_registers_onto_a_bent_surface() {
        // Template: a cylinder-like bend z = 0.02 x^2 (2 mm of sag at 10 mm), 0.7 mm spacing, larger than the
        // moving grid so every match is interior. Moving: a flat 1 mm grid 1 mm above the lowest point, its 4
        // corners landmarked onto the bend straight below them.
        let bend = |x: f32, y: f32| Vec3::new(x, y, 0.02 * x * x);
        let template = grid(41, 41, 0.7, Vec2::splat(-14.0), bend);
        let moving = grid(21, 21, 1.0, Vec2::splat(-10.0), |x, y| Vec3::new(x, y, 1.0));
        let landmarks: Vec<Landmark> = [0u32, 20, 420, 440]
            .iter()
            .map(|&v| {
                let p = moving.positions[v as usize];
                Landmark { vertex: v, target: bend(p.x, p.y) }
            })
            .collect();
        let (out, stats) = run(&moving, None, &template, &landmarks, &NicpConfig::default()).unwrap();
        let index = SurfaceIndex::new(&template).unwrap();
        let d: Vec<f32> = out.iter().map(|&p| index.closest(p).distance).collect();
        let mean = d.iter().sum::<f32>() / d.len() as f32;
        // 0.05 mm: 5% of the grid spacing (seen: 2e-4 mm mean, 5e-3 mm max); the template's facets are
        // exact there, their chordal error (0.7^2 * 0.04 / 8 = 0.0025 mm) only bends the reference.
        assert!(mean < 0.05, "mean distance {mean} mm");
        assert!(stats.matched_fraction == 1.0 && (stats.final_mean_distance_mm - mean).abs() < 1e-4, "{stats:?}");
        // No triangle flips: every registered normal keeps the sign of the original (+z).
        for &t in &moving.triangles {
            assert!(face_normal(&out, t).z > 0.0, "triangle {t:?} flipped");
        }
        // 0.05 mm: a twentieth of the grid spacing (seen: 0.004 mm); the landmark weight decays with the
        // stiffness, so at the end the data term shares the say with the landmarks.
        assert!(stats.landmark_rms_mm < 0.05, "landmark rms {} mm", stats.landmark_rms_mm);
        // One symbolic factorization serves every numeric one: at least one per stiffness step (8).
        assert_eq!(stats.symbolic_factorizations, 1);
        assert!(stats.numeric_factorizations >= 8 && stats.numeric_factorizations <= stats.iterations, "{stats:?}");
    }

    /// Registers a copy of a bumpy template that is rotated by 10 degrees, scaled by 1.05 and shifted by a
    /// few mm, with its 4 corners as landmarks on their original places; returns the mean and largest
    /// distance of every registered vertex from its own template position (mm) and the stats.
    fn moved_copy_error(phase_x: f32, phase_y: f32) -> (f32, f32, NicpStats) {
        let template = grid(25, 25, 1.0, Vec2::splat(-12.0), |x, y| {
            Vec3::new(x, y, 2.0 * (x / 5.0 + phase_x).sin() * (y / 6.0 + phase_y).cos())
        });
        let rotation = glam::Quat::from_axis_angle(Vec3::new(0.3, 0.2, 1.0).normalize(), 10f32.to_radians());
        let moving = Surface {
            positions: template.positions.iter().map(|&p| rotation * (p * 1.05) + Vec3::new(2.0, -1.0, 1.5)).collect(),
            triangles: template.triangles.clone(),
        };
        let landmarks: Vec<Landmark> = [0u32, 24, 600, 624]
            .iter()
            .map(|&v| Landmark { vertex: v, target: template.positions[v as usize] })
            .collect();
        let (out, stats) = run(&moving, None, &template, &landmarks, &NicpConfig::default()).unwrap();
        let err: Vec<f32> = out.iter().zip(&template.positions).map(|(a, b)| a.distance(*b)).collect();
        (err.iter().sum::<f32>() / err.len() as f32, err.iter().copied().fold(0.0, f32::max), stats)
    }

    #[test]
    fn rigidly_moved_scaled_copy_returns_to_the_template() {
        // Corners not coplanar (z from -0.63 to 1.27 mm): the landmarks alone fix the affine map, which the
        // stiffness term does not penalize. 0.001 mm: f32 rounding of 10 mm coordinates through the solves
        // (seen: 5e-5 mm mean, 9e-5 mm max).
        let (mean, max, stats) = moved_copy_error(0.3, 0.4);
        assert!(mean < 0.001 && max < 0.001, "vertex error mean {mean} max {max} mm");
        assert!(stats.final_mean_distance_mm < 0.001 && stats.landmark_rms_mm < 0.001, "{stats:?}");
        // Coplanar corners (the surface is even in y, so z depends on x only there): the out-of-plane part
        // of the map is left to the closest points, and point-to-point ICP leaves tangential slack. 0.1 mm
        // mean and 0.25 mm max: a tenth and a quarter of the spacing (seen: 0.045 and 0.11 mm).
        let (mean, max, stats) = moved_copy_error(0.0, 0.0);
        assert!(mean < 0.1 && max < 0.25, "vertex error mean {mean} max {max} mm");
        // On the surface all the same: 0.001 mm, as above (seen: 1e-5 mm).
        assert!(stats.final_mean_distance_mm < 0.001, "{stats:?}");
    }

    /// Offsets beyond the template's border (mm) before and after registration of the vertices of the row
    /// y = 0 with x > 10.
    fn offsets_beyond_border(reject_boundary: bool) -> Vec<(f32, f32)> {
        // Template: flat 21 x 21 grid over [-10, 10]^2 at z = 0. Moving: a 31 x 17 grid over [-15, 15] x [-8, 8]
        // at z = 0.5, so 5 columns on each side lie beyond the border in x.
        let template = grid(21, 21, 1.0, Vec2::splat(-10.0), |x, y| Vec3::new(x, y, 0.0));
        let moving = grid(31, 17, 1.0, Vec2::new(-15.0, -8.0), |x, y| Vec3::new(x, y, 0.5));
        let config = NicpConfig { reject_boundary, ..NicpConfig::default() };
        let (out, _) = run(&moving, None, &template, &[], &config).unwrap();
        let row = 8 * 31;
        (26..31).map(|i| (moving.positions[row + i].x - 10.0, out[row + i].x - 10.0)).collect()
    }

    #[test]
    fn boundary_rejection_keeps_the_overhang_a_smooth_continuation() {
        let kept = offsets_beyond_border(true);
        for w in kept.windows(2) {
            assert!(w[1].1 > w[0].1, "offsets must grow with the distance from the border: {kept:?}");
        }
        for &(before, after) in &kept {
            // 10%: the overhang follows the interior's rigid drop by stiffness alone; it may stretch or shrink
            // a little but keeps its 1 mm spacing to within a tenth (seen: unchanged to 1e-4 mm).
            assert!((after - before).abs() < 0.1 * before, "with rejection {before} mm -> {after} mm: {kept:?}");
        }
        // Without rejection the overhang is pulled onto the border (and the interior with it): every vertex
        // ends at less than half its offset (seen: -2.4 to 0.0 mm for offsets 1 to 5 mm).
        let collapsed = offsets_beyond_border(false);
        for &(before, after) in &collapsed {
            assert!(after < 0.5 * before, "without rejection {before} mm -> {after} mm: {collapsed:?}");
        }
    }

    #[test]
    fn inactive_vertices_stay_untouched() {
        let template = grid(21, 21, 1.0, Vec2::splat(-10.0), |x, y| Vec3::new(x, y, 0.0));
        let moving = grid(11, 11, 1.0, Vec2::splat(-5.0), |x, y| Vec3::new(x, y, 0.5));
        let active: Vec<bool> = moving.positions.iter().map(|p| p.x < 0.5).collect();
        let (out, stats) = run(&moving, Some(&active), &template, &[], &NicpConfig::default()).unwrap();
        for (i, (&a, (&p, &q))) in active.iter().zip(out.iter().zip(&moving.positions)).enumerate() {
            if a {
                // 0.01 mm: a flat region dropped onto a flat template lands on it within a hundredth.
                assert!(p.z.abs() < 0.01, "active vertex {i} at {p}");
            } else {
                assert_eq!(p, q, "inactive vertex {i} moved");
            }
        }
        assert_eq!(stats.n_active, active.iter().filter(|&&a| a).count());
    }

    #[test]
    fn bad_inputs_are_reported() {
        let template = grid(5, 5, 1.0, Vec2::ZERO, |x, y| Vec3::new(x, y, 0.0));
        let moving = grid(3, 3, 1.0, Vec2::ZERO, |x, y| Vec3::new(x, y, 0.2));
        let config = NicpConfig::default();
        let none = vec![false; 9];
        check_error(run(&moving, Some(&none), &template, &[], &config), NicpErrorKind::EmptyRegion, "no vertex");
        let lm = [Landmark { vertex: 9, target: Vec3::ZERO }];
        check_error(run(&moving, None, &template, &lm, &config), NicpErrorKind::BadInput, "landmark 0 names vertex 9");
        let lm = [Landmark { vertex: 1, target: Vec3::new(f32::NAN, 0.0, 0.0) }];
        check_error(run(&moving, None, &template, &lm, &config), NicpErrorKind::BadInput, "non-finite target");
        let mut inactive = vec![true; 9];
        inactive[4] = false;
        let lm = [Landmark { vertex: 4, target: Vec3::ZERO }];
        check_error(run(&moving, Some(&inactive), &template, &lm, &config), NicpErrorKind::BadInput, "not active");
        let mut nan = moving.clone();
        nan.positions[3].y = f32::INFINITY;
        check_error(run(&nan, None, &template, &[], &config), NicpErrorKind::BadInput, "moving vertex 3");
        check_error(run(&moving, Some(&[true; 4]), &template, &[], &config), NicpErrorKind::BadInput, "active mask");
        let mut bad_tri = moving.clone();
        bad_tri.triangles[0][1] = 99;
        check_error(run(&bad_tri, None, &template, &[], &config), NicpErrorKind::BadInput, "moving triangle 0");
        let empty = NicpConfig { stiffness: vec![], ..NicpConfig::default() };
        check_error(run(&moving, None, &template, &[], &empty), NicpErrorKind::BadInput, "stiffness");
        let angle = NicpConfig { max_normal_angle_deg: 200.0, ..NicpConfig::default() };
        check_error(run(&moving, None, &template, &[], &angle), NicpErrorKind::BadInput, "max_normal_angle_deg");
        // Template errors.
        let e = SurfaceIndex::new(&Surface { positions: template.positions.clone(), triangles: vec![] });
        check_error(e, NicpErrorKind::BadInput, "no triangles");
        let mut t = template.clone();
        t.positions[0].x = f32::NAN;
        check_error(SurfaceIndex::new(&t), NicpErrorKind::BadInput, "template vertex 0");
    }

    #[test]
    fn cancel_stops_the_registration() {
        let template = grid(5, 5, 1.0, Vec2::ZERO, |x, y| Vec3::new(x, y, 0.0));
        let moving = grid(3, 3, 1.0, Vec2::ONE, |x, y| Vec3::new(x, y, 0.2));
        let index = SurfaceIndex::new(&template).unwrap();
        let calls = std::cell::Cell::new(0);
        // Cancel at the third check: two iterations run first.
        let cancel = || {
            calls.set(calls.get() + 1);
            calls.get() >= 3
        };
        let mut report = |_: &str, _: f32| {};
        let progress = Progress::new(&mut report, &cancel);
        let r =
            register(&moving.positions, &moving.triangles, &[true; 9], &index, &[], &NicpConfig::default(), &progress);
        check_error(r, NicpErrorKind::Cancelled, "cancelled after 2 iterations");
    }
}
