//! The one rasterizer of the pipeline: triangles with a depth at each corner, scanned over a regular grid of
//! cell centres in a plane (the target's depth map, its visibility buffer, the front view of its eyes).

use glam::Vec2;

/// A triangle in a plane with a value (a depth) at each corner: the point-in-triangle test and the linear
/// interpolation of every rasterization.
#[derive(Clone, Copy, Debug)]
pub struct PlaneTriangle {
    corners: [Vec2; 3],
    depths: [f32; 3],
    /// Twice the signed area.
    area: f32,
}

impl PlaneTriangle {
    /// `None` for a triangle of (nearly) no area or with a non-finite depth.
    pub fn new(tri: [(Vec2, f32); 3]) -> Option<PlaneTriangle> {
        let [(ua, da), (ub, db), (uc, dc)] = tri;
        let area = (ub - ua).perp_dot(uc - ua);
        (area.is_finite() && area.abs() >= 1e-9 && [da, db, dc].iter().all(|d| d.is_finite()))
            .then_some(PlaneTriangle { corners: [ua, ub, uc], depths: [da, db, dc], area })
    }

    /// The corners' bounding box (min, max).
    pub fn bounds(&self) -> (Vec2, Vec2) {
        let [a, b, c] = self.corners;
        (a.min(b).min(c), a.max(b).max(c))
    }

    /// The interpolated depth at `p` when `p` lies in the triangle, each barycentric weight at least
    /// `-tolerance` (a small tolerance gives centres on a shared edge to both triangles).
    pub fn depth_at(&self, p: Vec2, tolerance: f32) -> Option<f32> {
        let [ua, ub, uc] = self.corners;
        let wb = (p - ua).perp_dot(uc - ua) / self.area;
        let wc = (ub - ua).perp_dot(p - ua) / self.area;
        let wa = 1.0 - wb - wc;
        (wa >= -tolerance && wb >= -tolerance && wc >= -tolerance)
            .then(|| wa * self.depths[0] + wb * self.depths[1] + wc * self.depths[2])
    }
}

/// A grid of `width` x `height` cells over the rectangle `[min, max]` of a plane. Cell (i, j) has its centre
/// at `min.x + (i + 0.5) / width (max.x - min.x)` and, counted from `min.y` up, `min.y + (j + 0.5) / height
/// (max.y - min.y)`, or from `max.y` down when `rows_down` (an image's rows: the texel centres of
/// `gazeskin_shared::texture::TextureInfo::texel_center`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellGrid {
    /// Lower corner of the covered rectangle.
    pub min: Vec2,
    /// Upper corner.
    pub max: Vec2,
    /// Cells across.
    pub width: usize,
    /// Cells down.
    pub height: usize,
    /// Row 0 at `max.y` (images) rather than at `min.y`.
    pub rows_down: bool,
}

impl CellGrid {
    /// Square cells of about `cell` over `[min, max]` (at least one, at most `max_cells` a side), rows up.
    pub fn with_cell_size(min: Vec2, max: Vec2, cell: f32, max_cells: usize) -> CellGrid {
        let n = |extent: f32| ((extent / cell).ceil() as usize).clamp(1, max_cells);
        let (width, height) = (n(max.x - min.x), n(max.y - min.y));
        // The grid covers whole cells from `min`.
        let max = min + Vec2::new(width as f32, height as f32) * cell;
        CellGrid { min, max, width, height, rows_down: false }
    }

    /// The centre of cell (i, j).
    pub fn center(&self, i: usize, j: usize) -> Vec2 {
        let fx = (i as f32 + 0.5) / self.width as f32;
        let fy = (j as f32 + 0.5) / self.height as f32;
        let x = self.min.x + fx * (self.max.x - self.min.x);
        let y = if self.rows_down {
            self.max.y - fy * (self.max.y - self.min.y)
        } else {
            self.min.y + fy * (self.max.y - self.min.y)
        };
        Vec2::new(x, y)
    }

    /// The cell holding `p`, as its index `j * width + i`; `None` outside the grid.
    pub fn cell_of(&self, p: Vec2) -> Option<usize> {
        let x = ((p.x - self.min.x) / (self.max.x - self.min.x) * self.width as f32).floor();
        let f = (p.y - self.min.y) / (self.max.y - self.min.y) * self.height as f32;
        let y = if self.rows_down { (self.height as f32 - f).floor() } else { f.floor() };
        (x >= 0.0 && y >= 0.0 && (x as usize) < self.width && (y as usize) < self.height)
            .then(|| y as usize * self.width + x as usize)
    }

    /// Calls `f(cell index, depth)` for every cell whose centre lies in `tri` (barycentric weights of at
    /// least `-tolerance`), with the depth interpolated there.
    pub fn rasterize(&self, tri: &PlaneTriangle, tolerance: f32, mut f: impl FnMut(usize, f32)) {
        let (lo, hi) = tri.bounds();
        let (cols, rows) = (self.span_x(lo.x, hi.x), self.span_y(lo.y, hi.y));
        for j in rows {
            for i in cols.clone() {
                if let Some(d) = tri.depth_at(self.center(i, j), tolerance) {
                    f(j * self.width + i, d);
                }
            }
        }
    }

    /// The columns whose cells overlap `[a, b]` in x.
    fn span_x(&self, a: f32, b: f32) -> std::ops::Range<usize> {
        let per = self.width as f32 / (self.max.x - self.min.x);
        let first = ((a - self.min.x) * per).floor().clamp(0.0, self.width as f32) as usize;
        let end = ((b - self.min.x) * per).ceil().clamp(0.0, self.width as f32) as usize;
        first..end.max(first)
    }

    /// The rows whose cells overlap `[a, b]` in y.
    fn span_y(&self, a: f32, b: f32) -> std::ops::Range<usize> {
        let per = self.height as f32 / (self.max.y - self.min.y);
        let (fa, fb) = ((a - self.min.y) * per, (b - self.min.y) * per);
        let (lo, hi) = if self.rows_down { (self.height as f32 - fb, self.height as f32 - fa) } else { (fa, fb) };
        let first = lo.floor().clamp(0.0, self.height as f32) as usize;
        let end = hi.ceil().clamp(0.0, self.height as f32) as usize;
        first..end.max(first)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Scans every cell of `grid` for `tri`, the reference the bounded scan must match.
    fn brute_force(grid: &CellGrid, tri: &PlaneTriangle) -> Vec<(usize, f32)> {
        let mut out = Vec::new();
        for j in 0..grid.height {
            for i in 0..grid.width {
                if let Some(d) = tri.depth_at(grid.center(i, j), 1e-5) {
                    out.push((j * grid.width + i, d));
                }
            }
        }
        out
    }

    #[test]
    fn the_bounded_scan_finds_every_cell_a_full_scan_finds_on_both_row_orders() {
        let tri =
            PlaneTriangle::new([(Vec2::new(0.3, 0.2), 1.0), (Vec2::new(7.7, 1.1), 2.0), (Vec2::new(2.5, 6.4), 3.0)])
                .unwrap();
        for rows_down in [false, true] {
            let grid = CellGrid { min: Vec2::ZERO, max: Vec2::new(8.0, 7.0), width: 16, height: 14, rows_down };
            let mut seen = Vec::new();
            grid.rasterize(&tri, 1e-5, |k, d| seen.push((k, d)));
            let mut want = brute_force(&grid, &tri);
            seen.sort_by_key(|x| x.0);
            want.sort_by_key(|x| x.0);
            assert_eq!(seen, want, "rows_down {rows_down}");
            assert!(seen.len() > 40, "{} cells", seen.len());
            // Depth is linear: the cell holding the centroid has about the mean depth.
            let k = grid.cell_of(Vec2::new(3.5, 2.567)).unwrap();
            let d = seen.iter().find(|x| x.0 == k).unwrap().1;
            assert!((d - 2.0).abs() < 0.15, "{d}");
        }
    }

    #[test]
    fn degenerate_and_non_finite_triangles_are_refused() {
        assert!(PlaneTriangle::new([(Vec2::ZERO, 0.0), (Vec2::X, 0.0), (Vec2::X * 2.0, 0.0)]).is_none());
        assert!(PlaneTriangle::new([(Vec2::ZERO, f32::NAN), (Vec2::X, 0.0), (Vec2::Y, 0.0)]).is_none());
    }
}
