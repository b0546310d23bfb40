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

/// One extreme state of the model that [`untangle`] checks.
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct Probe {
    /// Reduced weights relative to the neutral ones (`e - e_rest`).
    pub(crate) weights: Vec<f32>,
    /// Whether the lids are shut in it (closing factor 0, or AU43): what lies inside a fissure is covered.
    pub(crate) closed: bool,
}

impl Probe {
    /// A state with the eyes open.
    #[cfg(test)]
    fn open(weights: Vec<f32>) -> Probe {
        Probe { weights, closed: false }
    }
}

/// Extreme states of the model the target must animate without folding (`e - e_rest`): primary gaze and gaze at 25 degrees each way (the four sides and the four
/// diagonals, inside the capture's gaze grid), each open and fully closed; at primary gaze, a wink of each eye
/// after the blink; wide open; each action unit at full strength, looking ahead and 10 degrees up.
pub(crate) fn probe_weights(subject: &SubjectModel, e_rest: &[f32]) -> Result<Vec<Probe>, TransferError> {
    let ev = subject.reduced_evaluator();
    let mut gazes = Vec::new();
    let state = |h: f32, v: f32, c: [f32; 2], au: Option<gazeskin_shared::ActionUnit>| {
        let mut g = Gaze::ZERO;
        for eye in Eye::BOTH {
            g.set_fick_radians(eye, h.to_radians(), v.to_radians(), 0.0);
        }
        if let Some(au) = au {
            g.set_au(au, 1.0);
        }
        subject.aperture.apply(&mut g, c);
        g
    };
    let mut directions = vec![(0.0, 0.0)];
    for (h, v) in [(1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (1.0, -1.0)] {
        directions.extend([(25.0 * h, 25.0 * v), (-25.0 * h, -25.0 * v)]);
    }
    for (h, v) in directions {
        gazes.push((state(h, v, [1.0; 2], None), false));
        gazes.push((state(h, v, [0.0; 2], None), true));
        if (h, v) == (0.0, 0.0) {
            // Each eye shut alone: with the blink, what released margin rows keep ([`blink_directions`]).
            gazes.push((state(h, v, [0.0, 1.0], None), true));
            gazes.push((state(h, v, [1.0, 0.0], None), true));
        }
    }
    gazes.push((state(0.0, 0.0, [1.2; 2], None), false));
    for au in gazeskin_shared::ActionUnit::ALL {
        let closed = au == gazeskin_shared::ActionUnit::EyesClosed;
        gazes.push((state(0.0, 0.0, [1.0; 2], Some(au)), closed));
        gazes.push((state(0.0, 10.0, [1.0; 2], Some(au)), closed));
    }
    gazes
        .iter()
        .map(|(g, closed)| {
            let mut e = vec![0.0f32; e_rest.len()];
            ev.weights_into(g, &mut e).map_err(|x| err(TransferErrorKind::BadSubject, x.to_string()))?;
            Ok(Probe { weights: e.iter().zip(e_rest).map(|(a, b)| a - b).collect(), closed: *closed })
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
    /// Of those, the ones that fold only with the lids shut (where the closed lids meet: the fold repair does
    /// not open a shut eye to remove them).
    pub folds_left_shut: usize,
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

/// Per triangle of `triangles`, whether shut lids cover it: its centroid in the rest camera plane (`rest_u`,
/// two per vertex) lies inside a fissure (the polygon from one eye corner along the upper margin to the
/// other and back along the lower one: the caruncle, the inner corner's conjunctiva) or within
/// [`CANTHUS_MM`] of an eye corner, where the lids of a shut eye overlap.
pub fn inside_fissures(triangles: &[[u32; 3]], rest_u: &[f32], margins: &LidMargins, corners: [u32; 4]) -> Vec<bool> {
    let at = |v: u32| Vec2::new(rest_u[2 * v as usize], rest_u[2 * v as usize + 1]);
    let lists = margins.lists();
    let polygons: Vec<Vec<Vec2>> = [(corners[0], corners[1], 0), (corners[2], corners[3], 2)]
        .into_iter()
        .map(|(a, b, lid)| {
            let points = [lists[lid].2, lists[lid + 1].2].map(|l| l.iter().map(|&v| at(v)).collect());
            fissure_polygon(at(a), at(b), points)
        })
        .collect();
    let corners = corners.map(at);
    triangles
        .iter()
        .map(|t| {
            let c = t.iter().map(|&v| at(v)).sum::<Vec2>() / 3.0;
            polygons.iter().any(|p| contains(p, c)) || corners.iter().any(|k| k.distance(c) < CANTHUS_MM)
        })
        .collect()
}

/// How far (mm, in the camera plane) from an eye corner the lids of a shut eye overlap: what folds there in a
/// closed state lies under the other lid. The lids' overlap at closure (the subject's margins cross by up to
/// 0.4 mm) squeezes the skin within about a lid margin's thickness of the canthus.
const CANTHUS_MM: f32 = 2.0;

/// The fissure between corners `a` and `b` with its upper and lower margin points, as a closed polygon: `a`,
/// the upper points in order from `a` to `b`, `b`, the lower points back.
fn fissure_polygon(a: Vec2, b: Vec2, [mut upper, mut lower]: [Vec<Vec2>; 2]) -> Vec<Vec2> {
    let along = |p: &Vec2| (*p - a).dot(b - a);
    upper.sort_by(|p, q| along(p).total_cmp(&along(q)));
    lower.sort_by(|p, q| along(q).total_cmp(&along(p)));
    std::iter::once(a).chain(upper).chain(std::iter::once(b)).chain(lower).collect()
}

/// Whether `p` lies inside the closed polygon `poly` (even-odd rule).
fn contains(poly: &[Vec2], p: Vec2) -> bool {
    let mut inside = false;
    for (i, &a) in poly.iter().enumerate() {
        let b = poly[(i + 1) % poly.len()];
        if (a.y > p.y) != (b.y > p.y) && p.x < a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x) {
            inside = !inside;
        }
    }
    inside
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
    /// Per triangle of `triangles`, whether it lies inside a fissure (the caruncle, the inner corner's folds
    /// of conjunctiva): shut lids cover it, so a fold it makes in a closed state cannot be seen. Empty: none.
    pub(crate) in_fissure: &'a [bool],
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
/// both, in a state with the eyes open, draw them in, for at most [`RELEASED_PASSES`] more, and only in what
/// leaves the blink and each eye's own closing (the first shut states) where they were: drawn in there, ICT's
/// margins stopped 1.5 mm apart (in a wink, the shut eye's 1.3 mm).
/// Triangles inside a fissure or at a canthus are not looked at in the shut states, where the closed lids
/// cover them ([`inside_fissures`]). [`Untangled::folds_left`] counts what is left.
pub(crate) fn untangle(u_t: &mut Matrix, skin: &FoldSkin, probes: &[Probe], smoothing_passes: usize) -> Untangled {
    let mut state = FoldState::new(u_t, skin, probes);
    let mut report = Untangled { folds_before: state.n_folded(), ..Untangled::default() };
    while state.any_folded() && report.passes < smoothing_passes {
        state.smooth_pass(u_t, report.passes);
        report.passes += 1;
    }
    tracing::debug!(folds = state.n_folded(), passes = report.passes, "after smoothing");
    // Fixed rows hold for the first [`CONTRACT_PASSES`]; what still folds then has its fixed rows drawn in
    // as well, for at most [`RELEASED_PASSES`].
    for (hold, max_passes) in [(true, CONTRACT_PASSES), (false, RELEASED_PASSES)] {
        if !hold {
            // Folds left with the lids shut lie where the closed lids meet: drawing the margins in for them
            // opened a shut eye by a millimetre (ICT), so only what folds with the eyes open releases them.
            state.watch_shut(false);
        }
        let mut contract_passes = 0;
        while state.any_folded() && contract_passes < max_passes {
            state.contract_pass(u_t, report.passes, hold);
            report.passes += 1;
            contract_passes += 1;
        }
        tracing::debug!(hold, folds = state.n_folded(), passes = report.passes, "after contraction");
    }
    report.vertices_smoothed = state.smoothed.iter().filter(|s| **s).count();
    let folds_open = state.n_folded();
    state.watch_shut(true);
    report.folds_left = state.n_folded();
    report.folds_left_shut = report.folds_left - folds_open;
    report
}

/// The camera-facing triangles of moving skin that [`untangle`] watches, each vertex's position in each probe
/// state (kept up to date as rows change), and which triangles fold.
struct FoldState<'a> {
    skin: &'a FoldSkin<'a>,
    probes: &'a [Probe],
    /// Reduced components (columns of U~).
    k: usize,
    tris: Vec<[u32; 3]>,
    /// Per watched triangle, whether it lies inside a fissure ([`FoldSkin::in_fissure`]).
    hidden: Vec<bool>,
    /// Whether the probe states with the lids shut count.
    shut: bool,
    /// An orthonormal basis of the first shut probes' weights: the blink and each eye's own closing, which
    /// released margin rows keep.
    blink: Vec<Vec<f32>>,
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

/// An orthonormal basis (Gram-Schmidt) of the weights of the first three probe states with the lids shut
/// ([`probe_weights`]: the blink, then a wink of each eye), the closing of each eye; empty without any. A
/// direction that the ones before it nearly span (under a thousandth of its length left) is dropped.
fn blink_directions(probes: &[Probe]) -> Vec<Vec<f32>> {
    let dot = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| x * y).sum::<f32>();
    let mut basis: Vec<Vec<f32>> = Vec::new();
    for p in probes.iter().filter(|p| p.closed).take(3) {
        let mut w = p.weights.clone();
        let norm = dot(&w, &w).sqrt();
        for b in &basis {
            let along = dot(&w, b);
            w.iter_mut().zip(b).for_each(|(x, y)| *x -= along * y);
        }
        let left = dot(&w, &w).sqrt();
        if left > 1e-3 * norm && left > 0.0 {
            basis.push(w.iter().map(|x| x / left).collect());
        }
    }
    basis
}

/// Twice the signed area of a triangle in the plane.
fn area(p: [Vec2; 3]) -> f32 {
    (p[1] - p[0]).perp_dot(p[2] - p[0])
}

impl<'a> FoldState<'a> {
    fn new(u_t: &Matrix, skin: &'a FoldSkin<'a>, probes: &'a [Probe]) -> FoldState<'a> {
        let n = skin.moving.len();
        // Skin that faces the camera: the orientation of a triangle seen edge-on (a crease, the rolled edge of
        // a lid) or from behind (the underside of a fold) says nothing about a fold one could see.
        let facing = |t: &[u32; 3]| {
            let p = t.map(|v| skin.positions[v as usize]);
            area(t.map(|v| rest_at(skin, v))) > FACING_COS * (p[1] - p[0]).cross(p[2] - p[0]).length()
        };
        let (tris, hidden): (Vec<[u32; 3]>, Vec<bool>) = skin
            .triangles
            .iter()
            .enumerate()
            .filter(|(_, t)| {
                t.iter().any(|&v| skin.moving[v as usize]) && t.iter().all(|&v| !skin.excluded[v as usize]) && facing(t)
            })
            .map(|(i, t)| (*t, skin.in_fissure.get(i).copied().unwrap_or(false)))
            .unzip();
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
            hidden,
            shut: true,
            blink: blink_directions(probes),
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

    /// Counts the probe states with the lids shut (`true`) or not, and finds the folds again.
    fn watch_shut(&mut self, shut: bool) {
        self.shut = shut;
        self.folded = (0..self.tris.len()).map(|ti| self.folds(ti)).collect();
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
        for (e, o) in self.probes.iter().map(|p| &p.weights).zip(self.at[i * n_p..(i + 1) * n_p].iter_mut()) {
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

    /// Whether watched triangle `ti` is turned over in some probe state (rest orientation is positive) where
    /// it can be seen: one inside a fissure is not looked at in the states that shut the lids over it, and
    /// none in those states while [`FoldState::shut`] is off.
    fn folds(&self, ti: usize) -> bool {
        let n_p = self.probes.len();
        let t = self.tris[ti].map(|v| v as usize * n_p);
        (0..n_p)
            .filter(|&q| !(self.hidden[ti] && self.probes[q].closed))
            .any(|q| area([self.at[t[0] + q], self.at[t[1] + q], self.at[t[2] + q]]) <= 0.0)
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
            let mut step: Vec<f32> = sum
                .iter()
                .enumerate()
                .map(|(rc, x)| 0.5 * (x / count as f32 - u_t.get(2 * v + rc / k, rc % k)))
                .collect();
            if fixed[v] {
                // A released margin row gives way only in what leaves the blink and each eye's closing alone.
                for row in step.chunks_exact_mut(k) {
                    for blink in &self.blink {
                        let along: f32 = row.iter().zip(blink).map(|(a, b)| a * b).sum();
                        row.iter_mut().zip(blink).for_each(|(a, b)| *a -= along * b);
                    }
                }
            }
            for (rc, d) in step.iter().enumerate() {
                let (r, c) = (2 * v + rc / k, rc % k);
                u_t.set(r, c, u_t.get(r, c) + d);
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
                in_fissure: &[],
            }
        }
    }

    #[test]
    fn untangle_removes_a_fold_and_leaves_smooth_motion_alone() {
        let n = 9;
        let grid = Grid::new(n);
        let (positions, skin) = (&grid.positions, grid.skin());
        let probes = vec![Probe::open(vec![1.0]), Probe::open(vec![-1.0])];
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
        let probes = vec![Probe::open(vec![1.0]), Probe::open(vec![-1.0])];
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
        let probes = vec![Probe::open(vec![1.0]), Probe::open(vec![-1.0])];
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
