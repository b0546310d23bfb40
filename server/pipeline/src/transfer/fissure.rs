//! Eye corners and lid margins found in a mesh without landmarks: from a symmetric pair of eye holes, or
//! from the palpebral fissure seen in front of each eyeball part.

use glam::{Vec2, Vec3};

use super::landmarks::LidMargins;
use crate::geometry::{CellGrid, PlaneTriangle, boundary_loops, component_sizes};
use crate::mesh::{EyeballFit, TargetMesh, lid_shells};

/// Eye corners from the mesh's eye holes: a symmetric pair of boundary loops the size of a palpebral fissure;
/// corners are each loop's extreme vertices along x. Optionally near known eyeball centres.
pub(crate) fn corners_from_eye_holes(mesh: &TargetMesh, near: Option<[Vec3; 2]>) -> Option<[u32; 4]> {
    let p = &mesh.positions_mm;
    // Only holes in the skin: the mesh's large components (a head's separate lashes, lacrimal or occlusion
    // meshes have fissure-sized holes of their own).
    let size_of = component_sizes(p.len(), &mesh.triangles);
    let large = p.len() / 5;
    let mut holes: Vec<(Vec3, f32, u32, u32)> = Vec::new(); // centroid, width, min-x vertex, max-x vertex
    for cycle in boundary_loops(p.len(), &mesh.triangles) {
        if size_of[cycle[0] as usize] < large.min(2000) {
            continue;
        }
        let c = cycle.iter().fold(Vec3::ZERO, |a, &v| a + p[v as usize]) / cycle.len() as f32;
        let (mut lo, mut hi) = (cycle[0], cycle[0]);
        let (mut y_lo, mut y_hi) = (f32::INFINITY, f32::NEG_INFINITY);
        for &v in &cycle {
            if p[v as usize].x < p[lo as usize].x {
                lo = v;
            }
            if p[v as usize].x > p[hi as usize].x {
                hi = v;
            }
            y_lo = y_lo.min(p[v as usize].y);
            y_hi = y_hi.max(p[v as usize].y);
        }
        let width = p[hi as usize].x - p[lo as usize].x;
        let height = y_hi - y_lo;
        // A palpebral fissure is 28 to 30 mm wide and about 10 mm high (FACTS.md); allow wide margins.
        if (18.0..=45.0).contains(&width) && (2.0..=25.0).contains(&height) {
            if let Some(eyes) = near
                && !eyes.iter().any(|e| Vec2::new(e.x - c.x, e.y - c.y).length() < 15.0)
            {
                continue;
            }
            holes.push((c, width, lo, hi));
        }
    }
    let mut best: Option<(f32, [u32; 4])> = None;
    for (i, a) in holes.iter().enumerate() {
        for b in &holes[i + 1..] {
            let (l, r) = if a.0.x > b.0.x { (a, b) } else { (b, a) };
            let dx = l.0.x - r.0.x;
            if !(40.0..=90.0).contains(&dx) || (l.0.y - r.0.y).abs() > 10.0 {
                continue;
            }
            let score = (l.1 - r.1).abs() + (l.0.y - r.0.y).abs() + (l.0.z - r.0.z).abs();
            // Left eye at +X: its outer corner is its max-x vertex, its inner corner the min-x one.
            let corners = [l.3, l.2, r.3, r.2];
            if best.is_none_or(|(s, _)| score < s) {
                best = Some((score, corners));
            }
        }
    }
    best.map(|(_, c)| c)
}

/// Eye corners from eyeball parts, found the way an artist picks them in a front view: each eyeball and the
/// skin of the mesh's large components around it are rasterized into a depth buffer looking down -z (cells
/// of about 0.2 mm over the eyeball's silhouette); the cells where the eyeball is the front-most surface,
/// connected to the one nearest its front pole, are the palpebral fissure, and the fissure's extreme cells
/// along x are the canthi. Each corner is the skin vertex nearest to the eyeball's surface point there. The
/// caruncle hides the eyeball over the last millimetres before the inner canthus, so where a lid-attached
/// shell ([`lid_shells`]: tear film, ICT-FaceKit's lacrimal fluid) runs along most of the fissure and on past
/// its inner end (by at most [`MAX_CARUNCLE_MM`]), the inner corner is the skin vertex nearest the shell's
/// medial end instead (on ICT 0.6 mm from the true corner; the fissure's own end lies 2.8 mm lateral of it).
/// Skin that wraps into the socket behind the lids (ICT-FaceKit models the socket) is hidden by the lids,
/// so it does not pull a corner inward. The fissure's top and bottom edges, in columns spread between the
/// canthi, give the lid margins: the skin vertex nearest to the skin seen just above (below) the fissure;
/// `None` for them when any lid gets fewer than [`MIN_FOUND_MARGIN_VERTICES`] (a lid known by its corners
/// alone would read as closed). `None` when a fissure shows fewer than 20 cells.
pub(crate) fn corners_from_eyeballs(
    mesh: &TargetMesh,
    eyeballs: &[EyeballFit; 2],
) -> Option<([u32; 4], Option<LidMargins>)> {
    let is_skin = skin_around(mesh, eyeballs)?;
    let skin = |v: u32| is_skin[v as usize];
    let mut out = [0u32; 4];
    let mut margins = LidMargins::default();
    for (k, e) in eyeballs.iter().enumerate() {
        let view = FrontView::of(mesh, &EyeSurface::Part(e), &skin);
        let fissure = view.fissure()?;
        let nearest_skin = |target: Vec3| nearest_vertex_where(mesh, &skin, target);
        // The skin vertex nearest to the front-most surface seen in cell (x, y).
        let skin_at = |x: usize, y: usize| view.surface_at(x, y).and_then(nearest_skin);
        let (mut lo, mut hi) = (fissure.corner(fissure.c0, &skin_at)?, fissure.corner(fissure.c1, &skin_at)?);
        // Left eye (+X): inner = min x; right eye: inner = max x. The caruncle hides the eyeball over the
        // last millimetres before the inner canthus, so where a lid-attached shell runs along this fissure and
        // on past its inner end, the canthus is where the shell ends.
        if let Some(q) = past_caruncle(mesh, e, &view, &fissure, k == 0).and_then(nearest_skin) {
            if k == 0 {
                lo = q;
            } else {
                hi = q;
            }
        }
        // Left eye (+X): outer = max x, inner = min x; right eye: inner = max x, outer = min x.
        let (upper, lower) = fissure.margins(&skin_at);
        if k == 0 {
            (out[0], out[1]) = (hi, lo);
            (margins.left_upper, margins.left_lower) = (upper, lower);
        } else {
            (out[2], out[3]) = (hi, lo);
            (margins.right_upper, margins.right_lower) = (upper, lower);
        }
    }
    let enough = margins.lists().iter().all(|(_, _, list)| list.len() >= MIN_FOUND_MARGIN_VERTICES);
    Some((out, enough.then_some(margins)))
}

/// The lid margins of a mesh without eyeball parts, seen from the front over the globes placed where its eyes
/// go (`globes`: centre and sclera radius in the file's coordinates, mm, left eye first), as
/// [`corners_from_eyeballs`] finds them over eyeball parts: an eye hole shows the globe through it, and skin
/// that folds into a socket behind the lids (ICT-FaceKit's face without its eyeballs, a pocket) lies behind
/// the globe's front there. The skin is the mesh's large components. `widths` are the distances (mm, along
/// x) between each eye's corners. `None` when [`fissure_over_globe`] finds no fissure for an eye or a lid gets
/// fewer than [`MIN_FOUND_MARGIN_VERTICES`]. With the margins, the globes as they were settled in the fissures.
pub(crate) fn margins_over_globes(
    mesh: &TargetMesh,
    globes: [(Vec3, f32); 2],
    widths: [f32; 2],
) -> Option<(LidMargins, [(Vec3, f32); 2])> {
    let n = mesh.positions_mm.len();
    let size_of = component_sizes(n, &mesh.triangles);
    let large = (n / 5).min(2000);
    let skin = |v: u32| size_of[v as usize] >= large;
    let mut margins = LidMargins::default();
    let mut settled = globes;
    for (k, globe) in globes.into_iter().enumerate() {
        let FissureOverGlobe { upper, lower, globe } = fissure_over_globe(mesh, &skin, globe, widths[k])?;
        settled[k] = globe;
        if k == 0 {
            (margins.left_upper, margins.left_lower) = (upper, lower);
        } else {
            (margins.right_upper, margins.right_lower) = (upper, lower);
        }
    }
    let enough = margins.lists().iter().all(|(_, _, list)| list.len() >= MIN_FOUND_MARGIN_VERTICES);
    enough.then_some((margins, settled))
}

/// One eye's upper and lower margin vertices seen over a globe placed where the alignment puts the subject's
/// (`(centre, radius)`, file coordinates, mm), and the globe as settled: centred behind the fissure seen over
/// it and grown to reach its corners (`width` apart), as an eyeball fills its fissure (a smaller sphere leaves
/// the lid's inner surface, curling into the socket, in front of it), at the depth where the fissure's outline
/// holds still ([`settled_globe`]). `None` when no fissure shows, or it spans less than [`MIN_FISSURE_SPAN`]
/// of `width`, or is less than [`MIN_OPEN_SHARE`] open (a globe poking through skin that covers the eye, as
/// MediaPipe's does, is no fissure).
fn fissure_over_globe(
    mesh: &TargetMesh,
    skin: &dyn Fn(u32) -> bool,
    (center_mm, radius_mm): (Vec3, f32),
    width: f32,
) -> Option<FissureOverGlobe> {
    let first = FrontView::of(mesh, &EyeSurface::Globe { center_mm, radius_mm }, skin);
    let mid = first.fissure()?.middle(&first.grid);
    let grown = radius_mm.max(0.5 * width + 0.5);
    let center_mm = settled_globe(mesh, skin, mid.extend(center_mm.z + radius_mm - grown), grown);
    let view = FrontView::of(mesh, &EyeSurface::Globe { center_mm, radius_mm: grown }, skin);
    let fissure = view.fissure()?;
    let cell_mm = (view.grid.max.x - view.grid.min.x) / view.grid.width as f32;
    let span = (fissure.c1 - fissure.c0 + 1) as f32 * cell_mm;
    if span < MIN_FISSURE_SPAN * width || view.open_share(&fissure) < MIN_OPEN_SHARE {
        return None;
    }
    let skin_at = |x: usize, y: usize| view.surface_at(x, y).and_then(|q| nearest_vertex_where(mesh, skin, q));
    let (upper, lower) = fissure.margins(&skin_at);
    Some(FissureOverGlobe { upper, lower, globe: (center_mm, grown) })
}

/// What [`fissure_over_globe`] finds for one eye.
struct FissureOverGlobe {
    /// Upper margin vertices.
    upper: Vec<u32>,
    /// Lower margin vertices.
    lower: Vec<u32>,
    /// The globe as settled: centre and radius (file coordinates, mm).
    globe: (Vec3, f32),
}

/// Depth steps (mm) over which [`settled_globe`] moves a placed globe, each way.
const SETTLE_STEPS: i32 = 12;

/// Step (mm) of [`settled_globe`].
const SETTLE_STEP_MM: f32 = 0.5;

/// A globe placed near where an eye goes (`center`, `radius`, mm), moved along z to where the fissure seen over
/// it holds still: too far forward it pokes through the lids and the fissure grows with every step, too far back
/// the lids' inner surfaces or a socket hide it and it shrinks, while between the two the fissure is the opening
/// the lids' rims bound. The least relative change of the fissure's area between neighbouring depths wins.
fn settled_globe(mesh: &TargetMesh, skin: &dyn Fn(u32) -> bool, center: Vec3, radius: f32) -> Vec3 {
    let at = |step: i32| center + Vec3::Z * (step as f32 * SETTLE_STEP_MM);
    let area: Vec<f32> = (-SETTLE_STEPS..=SETTLE_STEPS)
        .map(|step| {
            let view = FrontView::of(mesh, &EyeSurface::Globe { center_mm: at(step), radius_mm: radius }, skin);
            view.fissure().map_or(0.0, |f| f.cells.len() as f32)
        })
        .collect();
    let change = |i: usize| {
        let d = (area[i + 1] - area[i - 1]).abs();
        if area[i] > 0.0 { d / area[i] } else { f32::INFINITY }
    };
    let best = (1..area.len() - 1).min_by(|&a, &b| change(a).total_cmp(&change(b)));
    best.map_or(center, |i| at(i as i32 - SETTLE_STEPS))
}

/// The vertex of `mesh` nearest to `target` of those `keep` takes.
fn nearest_vertex_where(mesh: &TargetMesh, keep: &dyn Fn(u32) -> bool, target: Vec3) -> Option<u32> {
    let p = &mesh.positions_mm;
    (0..p.len() as u32)
        .filter(|&v| keep(v))
        .min_by(|&a, &b| p[a as usize].distance_squared(target).total_cmp(&p[b as usize].distance_squared(target)))
}

/// Per vertex, whether it is skin that can hide an eyeball: of the mesh's large components, not an eyeball.
/// `None` when an eyeball names a part the mesh does not have.
fn skin_around(mesh: &TargetMesh, eyeballs: &[EyeballFit; 2]) -> Option<Vec<bool>> {
    let n = mesh.positions_mm.len();
    let size_of = component_sizes(n, &mesh.triangles);
    let large = (n / 5).min(2000);
    let mut skin: Vec<bool> = size_of.iter().map(|&s| s >= large).collect();
    for e in eyeballs {
        let part = mesh.parts.get(e.part)?;
        for v in part.first_vertex..part.first_vertex + part.n_vertices {
            skin[v as usize] = false;
        }
    }
    Some(skin)
}

/// A fissure less open than this (mm) half-way between its corners is shut: lids that press on the globe leave
/// a band of a few tenths of a millimetre where the globe's and the lids' depths meet.
const MIN_OPEN_MM: f32 = 1.5;

/// Whether a mesh with eyeball parts has its eyes shut in its rest pose: in front of one of its eyeballs no
/// fissure shows (see [`corners_from_eyeballs`]), or it is less than [`MIN_OPEN_MM`] high half-way between its
/// corners.
pub(crate) fn eyes_shut(mesh: &TargetMesh, eyeballs: &[EyeballFit; 2]) -> bool {
    let Some(is_skin) = skin_around(mesh, eyeballs) else { return false };
    let skin = |v: u32| is_skin[v as usize];
    eyeballs.iter().any(|e| {
        let view = FrontView::of(mesh, &EyeSurface::Part(e), &skin);
        let cell_mm = (view.grid.max.y - view.grid.min.y) / view.grid.height as f32;
        view.fissure().is_none_or(|f| (f.rows_in((f.c0 + f.c1) / 2).len() as f32) * cell_mm < MIN_OPEN_MM)
    })
}

/// What a [`FrontView`] sees as the eye: an eyeball part of the mesh, or, in a mesh without eyeball parts, a
/// sphere where its globe goes (centre and radius in the file's coordinates, mm).
pub(crate) enum EyeSurface<'a> {
    /// An eyeball part.
    Part(&'a EyeballFit),
    /// A globe's sclera sphere.
    Globe { center_mm: Vec3, radius_mm: f32 },
}

impl EyeSurface<'_> {
    /// Its centre and radius (mm).
    fn sphere(&self) -> (Vec3, f32) {
        match self {
            EyeSurface::Part(e) => (e.center_mm, e.radius_mm),
            EyeSurface::Globe { center_mm, radius_mm } => (*center_mm, *radius_mm),
        }
    }
}

/// One eyeball and the skin around it seen from the front (looking down -z): the front-most depth (z) per
/// cell of about 0.2 mm over the eyeball's silhouette, and whether the eyeball is what is seen there.
struct FrontView {
    grid: CellGrid,
    front: Vec<(f32, bool)>,
    /// The front-most skin depth per cell, the eye left out.
    skin_front: Vec<f32>,
}

impl FrontView {
    fn of(mesh: &TargetMesh, eye: &EyeSurface, skin: &dyn Fn(u32) -> bool) -> FrontView {
        let p = &mesh.positions_mm;
        let (centre, radius) = eye.sphere();
        let half = 1.6 * radius;
        let n = ((2.0 * half / 0.2).ceil() as usize).clamp(16, 512);
        let min = Vec2::new(centre.x - half, centre.y - half);
        let grid = CellGrid { min, max: min + Vec2::splat(2.0 * half), width: n, height: n, rows_down: false };
        let mut front = vec![(f32::NEG_INFINITY, false); n * n];
        if let EyeSurface::Globe { .. } = eye {
            for (k, cell) in front.iter_mut().enumerate() {
                let rho = grid.center(k % n, k / n).distance(centre.truncate());
                if rho < radius {
                    *cell = (centre.z + (radius * radius - rho * rho).sqrt(), true);
                }
            }
        }
        let mut skin_front = vec![f32::NEG_INFINITY; n * n];
        let mut raster = |t: &[u32; 3], is_eye: bool| {
            let Some(tri) = PlaneTriangle::new(t.map(|v| (p[v as usize].truncate(), p[v as usize].z))) else { return };
            grid.rasterize(&tri, 1e-4, |k, z| {
                if z > front[k].0 {
                    front[k] = (z, is_eye);
                }
                if !is_eye {
                    skin_front[k] = skin_front[k].max(z);
                }
            });
        };
        if let EyeSurface::Part(e) = eye {
            for t in mesh.part_triangles(e.part) {
                raster(t, true);
            }
        }
        let near = |v: u32| {
            let d = p[v as usize].truncate() - centre.truncate();
            d.x.abs() <= half + 5.0 && d.y.abs() <= half + 5.0
        };
        for t in &mesh.triangles {
            if t.iter().all(|&v| skin(v)) && t.iter().any(|&v| near(v)) {
                raster(t, false);
            }
        }
        FrontView { grid, front, skin_front }
    }

    /// The share of `fissure`'s cells where the skin seen with the eye left out lies more than
    /// [`OPENING_DEPTH_MM`] behind the skin just past the fissure's top and bottom in its column (the lids'
    /// rims), or is absent: an opening (an eye hole, a socket) rather than skin an eye pokes through.
    fn open_share(&self, fissure: &Fissure) -> f32 {
        let n = self.grid.width;
        let mut open = 0usize;
        for col in fissure.c0..=fissure.c1 {
            let rows = fissure.rows_in(col);
            let (Some(&bottom), Some(&top)) = (rows.first(), rows.last()) else { continue };
            let rim = |row: usize| (row < n).then(|| self.skin_front[row * n + col]).filter(|z| z.is_finite());
            let Some(reference) = [rim(top + 1), rim(bottom.wrapping_sub(1))].into_iter().flatten().reduce(f32::min)
            else {
                continue;
            };
            open += rows.iter().filter(|&&row| reference - self.skin_front[row * n + col] > OPENING_DEPTH_MM).count();
        }
        open as f32 / fissure.cells.len().max(1) as f32
    }

    /// The front-most surface point seen in cell (x, y), if any.
    fn surface_at(&self, x: usize, y: usize) -> Option<Vec3> {
        let z = self.front[y * self.grid.width + x].0;
        z.is_finite().then(|| self.grid.center(x, y).extend(z))
    }

    /// The palpebral fissure: the cells where the eyeball is seen, connected to the one nearest its front pole;
    /// `None` when it has fewer than 20 cells.
    fn fissure(&self) -> Option<Fissure> {
        let n = self.grid.width;
        let centre = (n / 2, n / 2);
        let seen = |x: usize, y: usize| self.front[y * n + x].1;
        let start = (0..n * n)
            .filter(|&i| self.front[i].1)
            .min_by_key(|&i| (i % n).abs_diff(centre.0).pow(2) + (i / n).abs_diff(centre.1).pow(2))?;
        let mut in_fissure = vec![false; n * n];
        let mut queue = std::collections::VecDeque::from([start]);
        in_fissure[start] = true;
        let mut cells = Vec::new();
        while let Some(i) = queue.pop_front() {
            cells.push(i);
            let (x, y) = (i % n, i / n);
            let neighbours = [(x.wrapping_sub(1), y), (x + 1, y), (x, y.wrapping_sub(1)), (x, y + 1)];
            for (x, y) in neighbours {
                if x < n && y < n && seen(x, y) && !in_fissure[y * n + x] {
                    in_fissure[y * n + x] = true;
                    queue.push_back(y * n + x);
                }
            }
        }
        if cells.len() < 20 {
            return None;
        }
        let cols = cells.iter().map(|i| i % n);
        let (c0, c1) = (cols.clone().min()?, cols.max()?);
        Some(Fissure { cells, n, c0, c1 })
    }
}

/// The fissure's cells in a [`FrontView`] of `n` x `n` cells and its extreme columns.
struct Fissure {
    cells: Vec<usize>,
    n: usize,
    c0: usize,
    c1: usize,
}

impl Fissure {
    /// The rows of the fissure in column `col`, ascending.
    fn rows_in(&self, col: usize) -> Vec<usize> {
        let mut rows: Vec<usize> = self.cells.iter().filter(|&&i| i % self.n == col).map(|i| i / self.n).collect();
        rows.sort_unstable();
        rows
    }

    /// The middle of the fissure's extent in x and y (mm).
    fn middle(&self, grid: &CellGrid) -> Vec2 {
        let rows = self.cells.iter().map(|i| i / self.n);
        let (r0, r1) = (rows.clone().min().unwrap_or(0), rows.max().unwrap_or(0));
        0.5 * (grid.center(self.c0, r0) + grid.center(self.c1, r1))
    }

    /// A canthus: the skin at the middle of the fissure's cells in an extreme column.
    fn corner(&self, col: usize, skin_at: &dyn Fn(usize, usize) -> Option<u32>) -> Option<u32> {
        let rows = self.rows_in(col);
        skin_at(col, rows[rows.len() / 2])
    }

    /// The lid margins: in columns spread over the fissure, the skin seen just past its top (upper lid) and
    /// bottom (lower lid) cells.
    fn margins(&self, skin_at: &dyn Fn(usize, usize) -> Option<u32>) -> (Vec<u32>, Vec<u32>) {
        let (mut upper, mut lower) = (Vec::new(), Vec::new());
        for j in 1..FISSURE_MARGIN_SAMPLES {
            let col = self.c0 + (self.c1 - self.c0) * j / FISSURE_MARGIN_SAMPLES;
            let rows = self.rows_in(col);
            let (Some(&bottom), Some(&top)) = (rows.first(), rows.last()) else { continue };
            for (row, list) in [(top + 1, &mut upper), (bottom.wrapping_sub(1), &mut lower)] {
                if row < self.n
                    && let Some(v) = skin_at(col, row)
                    && !list.contains(&v)
                {
                    list.push(v);
                }
            }
        }
        (upper, lower)
    }
}

/// Where a lid-attached shell that runs along most of the fissure ends past its inner end (by at most
/// [`MAX_CARUNCLE_MM`], within 3 mm of its height): the inner canthus behind the caruncle. `left` is the
/// character's left eye (+X), whose medial side is -X.
fn past_caruncle(mesh: &TargetMesh, e: &EyeballFit, view: &FrontView, fissure: &Fissure, left: bool) -> Option<Vec3> {
    let p = &mesh.positions_mm;
    let g = &view.grid;
    let (x0, x1) = (g.center(fissure.c0, 0).x, g.center(fissure.c1, 0).x);
    let medial = if left { -1.0 } else { 1.0 };
    let inner_end = if left { x0 } else { x1 };
    let rows = fissure.cells.iter().map(|i| i / fissure.n);
    let cell = (g.max.y - g.min.y) / g.height as f32;
    let (y0, y1) = (g.min.y + rows.clone().min()? as f32 * cell, g.min.y + (rows.max()? + 1) as f32 * cell);
    lid_shells(mesh, e)
        .iter()
        .filter(|shell| {
            let xs = shell.iter().map(|&v| p[v as usize].x);
            let (s0, s1) = (xs.clone().fold(f32::INFINITY, f32::min), xs.fold(f32::NEG_INFINITY, f32::max));
            s0 <= x0 + 0.25 * (x1 - x0) && s1 >= x1 - 0.25 * (x1 - x0)
        })
        .flat_map(|shell| shell.iter().map(|&v| p[v as usize]))
        .filter(|q| {
            (0.0..=MAX_CARUNCLE_MM).contains(&(medial * (q.x - inner_end))) && q.y >= y0 - 3.0 && q.y <= y1 + 3.0
        })
        .max_by(|a, b| (medial * a.x).total_cmp(&(medial * b.x)))
}

/// How far past the inner end of the fissure seen in front of an eyeball [`corners_from_eyeballs`] looks for the
/// end of a lid-attached shell (the caruncle is about 3 mm wide).
const MAX_CARUNCLE_MM: f32 = 6.0;

/// How far (mm) behind the lids' rims the skin seen in a fissure must lie for a cell to be open (see
/// [`FrontView::open_share`]).
const OPENING_DEPTH_MM: f32 = 3.0;

/// Least share of a fissure found over a placed globe that must be open: skin that covers an eye (MediaPipe's
/// face) lies right behind a globe that pokes through it.
const MIN_OPEN_SHARE: f32 = 0.5;

/// Least share of the way between an eye's corners that a fissure found over a placed globe spans.
const MIN_FISSURE_SPAN: f32 = 0.6;

/// Fewest margin vertices per lid that [`corners_from_eyeballs`] must find for its margins to be used.
const MIN_FOUND_MARGIN_VERTICES: usize = 4;

/// Columns between the canthi at which [`corners_from_eyeballs`] samples the lid margins (one fewer samples).
const FISSURE_MARGIN_SAMPLES: usize = 16;

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::detect_eyeballs;

    /// A face plate (z = 93 mm, `spacing` mm grid) with an almond fissure 20 mm wide and 8 mm tall cut in front
    /// of each of two 12 mm eyeballs at x = +-32, y = 35, z = 80, as OBJ text.
    fn plate_with_eyes(spacing: f32) -> String {
        let (nx, ny) = ((120.0 / spacing) as usize, (50.0 / spacing) as usize);
        let at = |i: usize, j: usize| Vec2::new(-60.0 + i as f32 * spacing, 10.0 + j as f32 * spacing);
        let mut text = String::from("o skin\n");
        for j in 0..=ny {
            for i in 0..=nx {
                let p = at(i, j);
                text += &format!("v {} {} 93\n", p.x, p.y);
            }
        }
        let in_fissure = |q: Vec2| {
            [-32.0f32, 32.0].iter().any(|cx| {
                let t = (q.x - cx) / 10.0;
                t.abs() < 1.0 && (q.y - 35.0).abs() < 4.0 * (1.0 - t * t)
            })
        };
        for j in 0..ny {
            for i in 0..nx {
                if in_fissure((at(i, j) + at(i + 1, j + 1)) * 0.5) {
                    continue;
                }
                let v = |i: usize, j: usize| j * (nx + 1) + i + 1;
                text += &format!("f {} {} {} {}\n", v(i, j), v(i + 1, j), v(i + 1, j + 1), v(i, j + 1));
            }
        }
        let n_plate = (nx + 1) * (ny + 1);
        text += &crate::mesh::tests::sphere(Vec3::new(32.0, 35.0, 80.0), 12.0, "eye_l", n_plate);
        text += &crate::mesh::tests::sphere(Vec3::new(-32.0, 35.0, 80.0), 12.0, "eye_r", n_plate + 86);
        text
    }

    #[test]
    fn the_fissures_in_front_of_the_eyeballs_give_corners_and_margins() {
        use crate::mesh::{ImportLimits, import_mesh};
        let mesh = import_mesh(plate_with_eyes(1.0).as_bytes(), None, &ImportLimits::default()).unwrap();
        let eyes = detect_eyeballs(&mesh).expect("two eyeballs");
        let (corners, margins) = corners_from_eyeballs(&mesh, &eyes).expect("fissures");
        let p = |v: u32| mesh.positions_mm[v as usize];
        // Left outer, left inner, right inner, right outer: the ends of the almonds, within a grid step.
        for (v, want) in corners.iter().zip([(42.0, 35.0), (22.0, 35.0), (-22.0, 35.0), (-42.0, 35.0)]) {
            assert!(p(*v).truncate().distance(Vec2::new(want.0, want.1)) <= 1.5, "{:?} for {want:?}", p(*v));
        }
        let margins = margins.expect("margins on a fine grid");
        for (name, _, list) in margins.lists() {
            assert!(list.len() >= MIN_FOUND_MARGIN_VERTICES, "{name}: {list:?}");
            let upper = name.ends_with("upper");
            for &v in list {
                // On the almond's edge (4 (1 - t^2) above or below the axis), within a grid step.
                let q = p(v);
                let cx = if q.x > 0.0 { 32.0 } else { -32.0 };
                let t = (q.x - cx) / 10.0;
                let edge = 35.0 + if upper { 1.0 } else { -1.0 } * 4.0 * (1.0 - t * t).max(0.0);
                assert!((q.y - edge).abs() <= 1.5, "{name}: vertex {v} at {q}, the edge at y = {edge}");
            }
        }
        // A tear strip along the left fissure (1 mm wide, 0.5 mm off the globe, from 75 degrees on the medial
        // side to 60 on the lateral) reaches 2 mm past the almond's inner end: that is taken as the inner
        // canthus (ICT-FaceKit's lacrimal fluid ends there, past the caruncle).
        let mut text = plate_with_eyes(1.0);
        let first = text.lines().filter(|l| l.starts_with("v ")).count() + 1;
        text += "o tear_l\n";
        let angles: Vec<f32> = (0..=9).map(|i| -75.0 + 15.0 * i as f32).collect();
        for deg in &angles {
            let (sin, cos) = deg.to_radians().sin_cos();
            for dy in [-0.5f32, 0.5] {
                text += &format!("v {} {} {}\n", 32.0 + 12.5 * sin, 35.0 + dy, 80.0 + 12.5 * cos);
            }
        }
        for k in 0..angles.len() - 1 {
            let (a, b, c, d) = (first + 2 * k, first + 2 * k + 2, first + 2 * k + 3, first + 2 * k + 1);
            text += &format!("f {a} {b} {c} {d}\n");
        }
        let teary = import_mesh(text.as_bytes(), None, &ImportLimits::default()).unwrap();
        let eyes = detect_eyeballs(&teary).expect("two eyeballs");
        let (with_tears, _) = corners_from_eyeballs(&teary, &eyes).expect("fissures");
        let q = teary.positions_mm[with_tears[1] as usize];
        let end = 32.0 - 12.5 * 75f32.to_radians().sin();
        assert!(
            q.truncate().distance(Vec2::new(end, 35.0)) <= 1.0,
            "left inner corner at {q}, the strip ends at {end}"
        );
        assert_eq!((with_tears[0], with_tears[2], with_tears[3]), (corners[0], corners[2], corners[3]));

        // On a 6.5 mm grid the almond is a few quads: each lid has 3 vertices, fewer than 4, and the margins
        // are not used (they would read as a closed eye); the corners still are.
        let coarse = import_mesh(plate_with_eyes(6.5).as_bytes(), None, &ImportLimits::default()).unwrap();
        let eyes = detect_eyeballs(&coarse).expect("two eyeballs");
        let (_, margins) = corners_from_eyeballs(&coarse, &eyes).expect("fissures");
        assert_eq!(margins, None);
    }
}
