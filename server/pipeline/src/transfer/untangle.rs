//! The fold repair: where B carries the subject's motion onto a target so that a camera-facing triangle turns
//! over at one of the model's extreme states, the target's rows of U~ are smoothed, then contracted, until none
//! does.

use glam::{Vec2, Vec3};

use gazeskin_shared::Matrix;
use gazeskin_shared::gaze::{Eye, Gaze};
use gazeskin_shared::model::SubjectModel;

use super::landmarks::LidMargins;
use super::{TransferError, TransferErrorKind, err};
use std::collections::HashSet;

/// Extreme states of the model the target must animate without folding, as reduced weights relative to the
/// neutral ones (`e - e_rest`): primary gaze and gaze at 25 degrees each way (the four sides and the four
/// diagonals, inside the capture's gaze grid), each open and fully closed; wide open; each action unit at full
/// strength, looking ahead and 10 degrees up.
pub(crate) fn probe_weights(subject: &SubjectModel, e_rest: &[f32]) -> Result<Vec<Vec<f32>>, TransferError> {
    let ev = subject.reduced_evaluator();
    let mut gazes = Vec::new();
    let state = |h: f32, v: f32, c: f32, au: Option<gazeskin_shared::ActionUnit>| {
        let mut g = Gaze::ZERO;
        for eye in Eye::BOTH {
            g.set_fick_radians(eye, h.to_radians(), v.to_radians(), 0.0);
        }
        if let Some(au) = au {
            g.set_au(au, 1.0);
        }
        subject.aperture.apply(&mut g, [c, c]);
        g
    };
    let mut directions = vec![(0.0, 0.0)];
    for (h, v) in [(1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, -1.0)] {
        directions.extend([(25.0 * h, 25.0 * v), (-25.0 * h, -25.0 * v)]);
    }
    for (h, v) in directions {
        gazes.push(state(h, v, 1.0, None));
        gazes.push(state(h, v, 0.0, None));
    }
    gazes.push(state(0.0, 0.0, 1.2, None));
    for au in gazeskin_shared::ActionUnit::ALL {
        gazes.push(state(0.0, 0.0, 1.0, Some(au)));
        gazes.push(state(0.0, 10.0, 1.0, Some(au)));
    }
    gazes
        .iter()
        .map(|g| {
            let mut e = vec![0.0f32; e_rest.len()];
            ev.weights_into(g, &mut e).map_err(|x| err(TransferErrorKind::BadSubject, x.to_string()))?;
            Ok(e.iter().zip(e_rest).map(|(a, b)| a - b).collect())
        })
        .collect()
}

/// What [`untangle`] did.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Untangled {
    /// Triangles that folded in some probe state before.
    pub folds_before: usize,
    /// Vertices whose rows of U~ were smoothed or contracted.
    pub vertices_smoothed: usize,
    /// Smoothing and contraction passes run.
    pub passes: usize,
    /// Triangles that still fold in some probe state.
    pub folds_left: usize,
}

/// [`untangle`] looks at triangles whose camera-plane area is at least this fraction of their area (facing the
/// camera within about 80 degrees).
const FACING_COS: f32 = 0.15;

/// Most smoothing passes of [`untangle`] in a transfer.
pub(crate) const UNTANGLE_PASSES: usize = 150;

/// Rings of neighbours around the vertices of folded triangles that [`untangle`] smooths with them.
const UNTANGLE_RINGS: usize = 2;

/// Most passes of [`untangle`]'s contraction of the triangles smoothing leaves folded (each halves the
/// relative motion of their vertices).
const CONTRACT_PASSES: usize = 60;

/// Most passes of the contraction once fixed rows are drawn in too. ICT's head needs more than 60 (4
/// triangles were left after 60 with its corner landmarks, 42 with the corners it finds itself): its margin
/// rows, held first, have spread their motion to the skin about them, which then draws in slowly.
const RELEASED_PASSES: usize = 240;

/// `triangles` without those spanning a fissure: every corner on a lid margin of `margins` or an eye corner
/// (`corners`), at least one on an upper and one on a lower lid.
pub fn without_fissure_spans(triangles: &[[u32; 3]], margins: &LidMargins, corners: [u32; 4]) -> Vec<[u32; 3]> {
    let lists = margins.lists();
    let upper: HashSet<u32> = [0, 2].iter().flat_map(|&l| lists[l].2.iter().copied()).collect();
    let lower: HashSet<u32> = [1, 3].iter().flat_map(|&l| lists[l].2.iter().copied()).collect();
    let spans = |t: &[u32; 3]| {
        t.iter().all(|v| upper.contains(v) || lower.contains(v) || corners.contains(v))
            && t.iter().any(|v| upper.contains(v))
            && t.iter().any(|v| lower.contains(v))
    };
    triangles.iter().filter(|t| !spans(t)).copied().collect()
}

/// The target's mesh as [`untangle`] sees it.
pub(crate) struct FoldSkin<'a> {
    /// Rest positions (mm, head frame).
    pub(crate) positions: &'a [Vec3],
    /// Rest positions in the modeling-camera plane, two per vertex.
    pub(crate) rest_u: &'a [f32],
    pub(crate) triangles: &'a [[u32; 3]],
    /// Vertices with rows in U~ (covered or extrapolated); the others stay still.
    pub(crate) moving: &'a [bool],
    /// Vertices whose triangles are not looked at (the globes').
    pub(crate) excluded: &'a [bool],
    /// Moving vertices whose rows stay as they are (the lid margins, bound to the subject's margins): their
    /// neighbours give way around them.
    pub(crate) fixed: &'a [bool],
}

/// Removes folds from a target's motion. B carries the subject's displacement field onto the target through
/// the registration's correspondence, and where the two heads differ that correspondence can map a small
/// target triangle across the tip of the subject's fissure (ICT's lateral canthi, which sit 4 mm in front of
/// the subject's) or span the target's lids over the subject's taller opening (MediaPipe's triangles across
/// its eyes): at the model's extremes the triangle turns over. Extrapolated shells along the lids (ICT's
/// lacrimal fluid) mix the lids' motions and fold the same way.
///
/// Each pass finds the triangles of moving skin whose orientation in the camera plane differs from rest in any
/// probe state (`probes`, reduced weights relative to rest; the field is linear in them). First, for at most
/// `smoothing_passes` passes, the U~ rows of their vertices and those vertices' moving neighbours move halfway
/// to the mean of their neighbours' rows (still neighbours count as zero motion): a discrete Laplacian
/// smoothing of the displacement there, which leaves a translation alone (and an affine motion, where a vertex
/// is the centroid of its neighbours) and the field away from folds untouched. That removes small folds; a wide
/// one (lids that cross by millimetres) or a tiny triangle at a canthus can outlast it. Then, for at most
/// [`CONTRACT_PASSES`] passes, the rows of each triangle still folded draw halfway to the triangle's mean,
/// which ends every fold at the cost of its vertices' relative motion. Rows marked fixed (the lid margins,
/// bound to the subject's) are left alone by the smoothing and the first contraction; only folds that outlast
/// both draw them in, for at most [`RELEASED_PASSES`] more. [`Untangled::folds_left`] counts what is left.
pub(crate) fn untangle(u_t: &mut Matrix, skin: &FoldSkin, probes: &[Vec<f32>], smoothing_passes: usize) -> Untangled {
    let mut state = FoldState::new(u_t, skin, probes);
    let mut report = Untangled { folds_before: state.n_folded(), ..Untangled::default() };
    while state.any_folded() && report.passes < smoothing_passes {
        state.smooth_pass(u_t, report.passes);
        report.passes += 1;
    }
    // Fixed rows hold for the first [`CONTRACT_PASSES`]; what still folds then has its fixed rows drawn in
    // as well, for at most [`RELEASED_PASSES`].
    for (hold, max_passes) in [(true, CONTRACT_PASSES), (false, RELEASED_PASSES)] {
        let mut contract_passes = 0;
        while state.any_folded() && contract_passes < max_passes {
            state.contract_pass(u_t, report.passes, hold);
            report.passes += 1;
            contract_passes += 1;
        }
    }
    report.vertices_smoothed = state.smoothed.iter().filter(|s| **s).count();
    report.folds_left = state.n_folded();
    report
}

/// The camera-facing triangles of moving skin that [`untangle`] watches, each vertex's position in each probe
/// state (kept up to date as rows change), and which triangles fold.
struct FoldState<'a> {
    skin: &'a FoldSkin<'a>,
    probes: &'a [Vec<f32>],
    /// Reduced components (columns of U~).
    k: usize,
    tris: Vec<[u32; 3]>,
    neighbours: Vec<Vec<u32>>,
    /// Per vertex, the watched triangles around it.
    incident: Vec<Vec<u32>>,
    /// Position of vertex i in probe state q at `i * n_probes + q`.
    at: Vec<Vec2>,
    folded: Vec<bool>,
    /// Vertices whose rows changed.
    smoothed: Vec<bool>,
    /// The pass at which a triangle or vertex was last visited.
    tri_stamp: Vec<usize>,
    vertex_stamp: Vec<usize>,
    /// Per vertex, the contraction targets summed in this pass and their count.
    pull: Vec<(Vec<f32>, u32)>,
}

/// Twice the signed area of a triangle in the plane.
fn area(p: [Vec2; 3]) -> f32 {
    (p[1] - p[0]).perp_dot(p[2] - p[0])
}

impl<'a> FoldState<'a> {
    fn new(u_t: &Matrix, skin: &'a FoldSkin<'a>, probes: &'a [Vec<f32>]) -> FoldState<'a> {
        let n = skin.moving.len();
        // Skin that faces the camera: the orientation of a triangle seen edge-on (a crease, the rolled edge of
        // a lid) or from behind (the underside of a fold) says nothing about a fold one could see.
        let facing = |t: &[u32; 3]| {
            let p = t.map(|v| skin.positions[v as usize]);
            area(t.map(|v| rest_at(skin, v))) > FACING_COS * (p[1] - p[0]).cross(p[2] - p[0]).length()
        };
        let tris: Vec<[u32; 3]> = skin
            .triangles
            .iter()
            .copied()
            .filter(|t| {
                t.iter().any(|&v| skin.moving[v as usize]) && t.iter().all(|&v| !skin.excluded[v as usize]) && facing(t)
            })
            .collect();
        let mut neighbours: Vec<Vec<u32>> = vec![Vec::new(); n];
        let mut incident: Vec<Vec<u32>> = vec![Vec::new(); n];
        for (ti, t) in tris.iter().enumerate() {
            for a in 0..3 {
                incident[t[a] as usize].push(ti as u32);
                for b in 0..3 {
                    if a != b && !neighbours[t[a] as usize].contains(&t[b]) {
                        neighbours[t[a] as usize].push(t[b]);
                    }
                }
            }
        }
        let n_tris = tris.len();
        let mut state = FoldState {
            skin,
            probes,
            k: u_t.n_cols(),
            tris,
            neighbours,
            incident,
            at: vec![Vec2::ZERO; n * probes.len()],
            folded: Vec::new(),
            smoothed: vec![false; n],
            tri_stamp: vec![usize::MAX; n_tris],
            vertex_stamp: vec![usize::MAX; n],
            pull: vec![(Vec::new(), 0); n],
        };
        for i in 0..n {
            state.place(u_t, i);
        }
        state.folded = (0..n_tris).map(|ti| state.folds(ti)).collect();
        state
    }

    fn n_folded(&self) -> usize {
        self.folded.iter().filter(|f| **f).count()
    }

    fn any_folded(&self) -> bool {
        self.folded.iter().any(|f| *f)
    }

    /// Recomputes vertex i's position in every probe state from its rows.
    fn place(&mut self, u_t: &Matrix, i: usize) {
        let (rest_u, moving) = (self.skin.rest_u, self.skin.moving);
        let n_p = self.probes.len();
        for (e, o) in self.probes.iter().zip(self.at[i * n_p..(i + 1) * n_p].iter_mut()) {
            let (mut x, mut y) = (rest_u[2 * i], rest_u[2 * i + 1]);
            if moving[i] {
                for (c, w) in e.iter().enumerate() {
                    x += u_t.get(2 * i, c) * w;
                    y += u_t.get(2 * i + 1, c) * w;
                }
            }
            *o = Vec2::new(x, y);
        }
    }

    /// Whether watched triangle `ti` is turned over in some probe state (rest orientation is positive).
    fn folds(&self, ti: usize) -> bool {
        let n_p = self.probes.len();
        let t = self.tris[ti].map(|v| v as usize * n_p);
        (0..n_p).any(|q| area([self.at[t[0] + q], self.at[t[1] + q], self.at[t[2] + q]]) <= 0.0)
    }

    /// After the rows of `changed` were updated: their positions, then the fold state of the triangles at them
    /// (once each in this `pass`).
    fn refresh(&mut self, u_t: &Matrix, changed: &[usize], pass: usize) {
        for &v in changed {
            self.place(u_t, v);
            self.smoothed[v] = true;
        }
        for &v in changed {
            for i in 0..self.incident[v].len() {
                let ti = self.incident[v][i] as usize;
                if self.tri_stamp[ti] != pass {
                    self.tri_stamp[ti] = pass;
                    self.folded[ti] = self.folds(ti);
                }
            }
        }
    }

    /// The moving vertices of folded triangles and their moving neighbours, [`UNTANGLE_RINGS`] deep.
    fn fold_neighbourhood(&mut self, pass: usize) -> Vec<usize> {
        let moving = self.skin.moving;
        let mut set: Vec<usize> = Vec::new();
        for (ti, _) in self.folded.iter().enumerate().filter(|(_, f)| **f) {
            for &v in &self.tris[ti] {
                let v = v as usize;
                if moving[v] && self.vertex_stamp[v] != pass {
                    self.vertex_stamp[v] = pass;
                    set.push(v);
                }
            }
        }
        let mut frontier = 0;
        for _ in 0..UNTANGLE_RINGS {
            let end = set.len();
            for s_i in frontier..end {
                for &nb in &self.neighbours[set[s_i]] {
                    let nb = nb as usize;
                    if moving[nb] && self.vertex_stamp[nb] != pass {
                        self.vertex_stamp[nb] = pass;
                        set.push(nb);
                    }
                }
            }
            frontier = end;
        }
        set
    }

    /// One smoothing pass: the rows of the fold neighbourhood (fixed rows excepted) move halfway to the mean
    /// of their neighbours' rows (still neighbours count as zero motion).
    fn smooth_pass(&mut self, u_t: &mut Matrix, pass: usize) {
        let (k, moving, fixed) = (self.k, self.skin.moving, self.skin.fixed);
        let set = self.fold_neighbourhood(pass);
        let mut updates = Vec::with_capacity(set.len());
        for &v in set.iter().filter(|&&v| !self.neighbours[v].is_empty() && !fixed[v]) {
            let inv = 1.0 / self.neighbours[v].len() as f32;
            let mut rows = vec![0.0f32; 2 * k];
            for (rc, x) in rows.iter_mut().enumerate() {
                let (r, c) = (rc / k, rc % k);
                let mean: f32 = self.neighbours[v]
                    .iter()
                    .filter(|&&nb| moving[nb as usize])
                    .map(|&nb| u_t.get(2 * nb as usize + r, c))
                    .sum::<f32>()
                    * inv;
                *x = 0.5 * u_t.get(2 * v + r, c) + 0.5 * mean;
            }
            updates.push((v, rows));
        }
        for (v, rows) in &updates {
            for (rc, x) in rows.iter().enumerate() {
                u_t.set(2 * v + rc / k, rc % k, *x);
            }
        }
        let changed: Vec<usize> = updates.iter().map(|(v, _)| *v).collect();
        self.refresh(u_t, &changed, pass);
    }

    /// One contraction pass: the rows of every still-folded triangle's moving vertices (fixed ones excepted
    /// while `hold`) draw halfway to the triangle's target row (the mean of several targets for a vertex of
    /// several triangles). The target is the triangle's mean row: a triangle whose vertices share one row
    /// translates and cannot turn over, so each fold goes, at the price of the relative motion of its vertices;
    /// a fold this moves onto a neighbouring triangle is drawn in on the next pass. A vertex across from a held
    /// edge aims at the motion that carries the triangle as the edge's own rotation and scaling would (linear in
    /// the rows, so it holds in every state).
    fn contract_pass(&mut self, u_t: &mut Matrix, pass: usize, hold: bool) {
        let (k, moving, fixed) = (self.k, self.skin.moving, self.skin.fixed);
        let held = |v: u32| hold && fixed[v as usize];
        let mut touched: Vec<usize> = Vec::new();
        for ti in (0..self.tris.len()).filter(|&ti| self.folded[ti]) {
            let t = self.tris[ti];
            let row =
                |v: u32, rc: usize| if moving[v as usize] { u_t.get(2 * v as usize + rc / k, rc % k) } else { 0.0 };
            let mut mean = vec![0.0f32; 2 * k];
            for (rc, m) in mean.iter_mut().enumerate() {
                *m = t.iter().map(|&v| row(v, rc)).sum::<f32>() / 3.0;
            }
            for (a, &v) in t.iter().enumerate().filter(|(_, v)| moving[**v as usize] && !held(**v)) {
                let (e1, e2) = (t[(a + 1) % 3], t[(a + 2) % 3]);
                let target = if held(e1) && held(e2) { self.edge_carried(&row, v, e1, e2) } else { mean.clone() };
                let slot = &mut self.pull[v as usize];
                if slot.1 == 0 {
                    slot.0 = vec![0.0; 2 * k];
                    touched.push(v as usize);
                }
                for (acc, m) in slot.0.iter_mut().zip(&target) {
                    *acc += m;
                }
                slot.1 += 1;
            }
        }
        for &v in &touched {
            let (sum, count) = std::mem::take(&mut self.pull[v]);
            for (rc, x) in sum.iter().enumerate() {
                let (r, c) = (2 * v + rc / k, rc % k);
                u_t.set(r, c, 0.5 * u_t.get(r, c) + 0.5 * x / count as f32);
            }
        }
        self.refresh(u_t, &touched, pass);
    }

    /// The rows that move vertex `v` as the edge e1 -> e2 (held) carries it: v's rest offset from the edge in
    /// the edge's frame, (alpha, beta), applied to the edge's motion.
    fn edge_carried(&self, row: &dyn Fn(u32, usize) -> f32, v: u32, e1: u32, e2: u32) -> Vec<f32> {
        let k = self.k;
        let (r1, r2) = (rest_at(self.skin, e1), rest_at(self.skin, e2));
        let (e, w) = (r2 - r1, rest_at(self.skin, v) - r1);
        let l2 = e.length_squared().max(1e-12);
        let (alpha, beta) = (w.dot(e) / l2, w.dot(e.perp()) / l2);
        (0..2 * k)
            .map(|rc| {
                let (r, c) = (rc / k, rc % k);
                let d = |x: u32, r: usize| row(x, r * k + c);
                // perp of (dx, dy) is (-dy, dx).
                let perp = if r == 0 { -(d(e2, 1) - d(e1, 1)) } else { d(e2, 0) - d(e1, 0) };
                (1.0 - alpha) * d(e1, r) + alpha * d(e2, r) + beta * perp
            })
            .collect()
    }
}

/// Vertex v's rest position in the camera plane.
fn rest_at(skin: &FoldSkin, v: u32) -> Vec2 {
    Vec2::new(skin.rest_u[2 * v as usize], skin.rest_u[2 * v as usize + 1])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A grid of `n` x `n` vertices 1 mm apart, all moving, facing the camera (rest_u = x, y), one component.
    struct Grid {
        positions: Vec<Vec3>,
        rest_u: Vec<f32>,
        tris: Vec<[u32; 3]>,
        moving: Vec<bool>,
        excluded: Vec<bool>,
        fixed: Vec<bool>,
    }

    impl Grid {
        fn new(n: usize) -> Grid {
            let mut positions = Vec::new();
            for y in 0..n {
                for x in 0..n {
                    positions.push(Vec3::new(x as f32, y as f32, 0.0));
                }
            }
            let rest_u = positions.iter().flat_map(|p| [p.x, p.y]).collect();
            let mut tris = Vec::new();
            for y in 0..n - 1 {
                for x in 0..n - 1 {
                    let i = (y * n + x) as u32;
                    let n = n as u32;
                    tris.push([i, i + 1, i + n + 1]);
                    tris.push([i, i + n + 1, i + n]);
                }
            }
            Grid {
                positions,
                rest_u,
                tris,
                moving: vec![true; n * n],
                excluded: vec![false; n * n],
                fixed: vec![false; n * n],
            }
        }

        fn skin(&self) -> FoldSkin<'_> {
            FoldSkin {
                positions: &self.positions,
                rest_u: &self.rest_u,
                triangles: &self.tris,
                moving: &self.moving,
                excluded: &self.excluded,
                fixed: &self.fixed,
            }
        }
    }

    #[test]
    fn untangle_removes_a_fold_and_leaves_smooth_motion_alone() {
        let n = 9;
        let grid = Grid::new(n);
        let (positions, skin) = (&grid.positions, grid.skin());
        let probes = vec![vec![1.0], vec![-1.0]];
        // A smooth (affine) field: a shear. Nothing folds, nothing changes.
        let mut shear = Matrix::zeros(2 * n * n, 1);
        for (i, p) in positions.iter().enumerate() {
            shear.set(2 * i, 0, 0.3 * p.y);
        }
        let before = shear.clone();
        let r = untangle(&mut shear, &skin, &probes, UNTANGLE_PASSES);
        assert_eq!((r.folds_before, r.vertices_smoothed, r.folds_left), (0, 0, 0));
        assert_eq!(shear, before);
        // One vertex in the middle jumps 1.5 mm (more than the spacing) to the right: its triangles fold.
        let mut spike = Matrix::zeros(2 * n * n, 1);
        let mid = n * n / 2;
        spike.set(2 * mid, 0, 1.5);
        let r = untangle(&mut spike, &skin, &probes, UNTANGLE_PASSES);
        assert!(r.folds_before > 0 && r.folds_left == 0, "{r:?}");
        assert!(r.vertices_smoothed <= 49, "smoothing stays local: {r:?}");
        // Far from the spike the field is untouched.
        assert_eq!(spike.get(0, 0), 0.0);
    }

    #[test]
    fn untangle_contracts_the_folds_smoothing_leaves() {
        let n = 13;
        let grid = Grid::new(n);
        let (positions, skin) = (&grid.positions, grid.skin());
        let probes = vec![vec![1.0], vec![-1.0]];
        // "Lids that cross": the upper half (rows 7 and up) moves 3 mm (three rows) down, the lower half
        // stays. A fold three triangles wide; with no smoothing passes the contraction alone must end it.
        let crossing = || {
            let mut m = Matrix::zeros(2 * n * n, 1);
            for (i, p) in positions.iter().enumerate() {
                if p.y >= 7.0 {
                    m.set(2 * i + 1, 0, -3.0);
                }
            }
            m
        };
        let mut u = crossing();
        let r = untangle(&mut u, &skin, &probes, 0);
        assert!(r.folds_before > 0 && r.folds_left == 0, "{r:?}");
        // Only the fold's band moves less: the top row keeps most of its motion.
        let top = (n - 1) * n + n / 2;
        assert!(u.get(2 * top + 1, 0) < -2.0, "top row moves {}", u.get(2 * top + 1, 0));
        // The spike, contracted without smoothing.
        let mut spike = Matrix::zeros(2 * n * n, 1);
        spike.set(2 * (n * n / 2), 0, 1.5);
        let r = untangle(&mut spike, &skin, &probes, 0);
        assert!(r.folds_before > 0 && r.folds_left == 0, "{r:?}");
        assert_eq!(spike.get(0, 0), 0.0);
        // With smoothing first, as a transfer runs it: no fold left either.
        let mut u = crossing();
        let r = untangle(&mut u, &skin, &probes, UNTANGLE_PASSES);
        assert!(r.folds_left == 0, "{r:?}");
    }

    #[test]
    fn untangle_gives_way_around_fixed_rows() {
        let n = 13;
        let mut grid = Grid::new(n);
        // A lid margin's edge, fixed, turning a quarter turn about its first vertex and back; the skin about
        // it stays still, so the triangles at its far end turn over.
        let (a, b) = (6 * n + 6, 6 * n + 7);
        grid.fixed[a] = true;
        grid.fixed[b] = true;
        let skin = grid.skin();
        let probes = vec![vec![1.0], vec![-1.0]];
        let mut u = Matrix::zeros(2 * n * n, 1);
        u.set(2 * b, 0, -1.0);
        u.set(2 * b + 1, 0, 1.0);
        let before = u.clone();
        let r = untangle(&mut u, &skin, &probes, UNTANGLE_PASSES);
        assert!(r.folds_before > 0 && r.folds_left == 0, "{r:?}");
        // The fixed rows are as they were; their neighbours moved.
        for v in [a, b] {
            assert_eq!((u.get(2 * v, 0), u.get(2 * v + 1, 0)), (before.get(2 * v, 0), before.get(2 * v + 1, 0)));
        }
        assert!(r.vertices_smoothed > 0, "{r:?}");
    }
}
