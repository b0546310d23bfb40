//! Where the lid margins cross each globe at a pose: per eye and lid, the margin's latitude over a range of
//! longitudes in the globe's frame (the globe depth map's coordinates). The client's eye material darkens the
//! sclera and iris under the lids with it (their shadow) and lays the tear meniscus along the lower lid.

use glam::{Mat3, Vec3};

use crate::pose::{PoseFrame, PoseMaps, PoseMesh};

/// Samples of a lid line across its longitudes.
pub const LID_LINE_SAMPLES: usize = 8;

/// One lid's margin over its globe: latitude (radians, up positive) at [`LID_LINE_SAMPLES`] longitudes spread
/// evenly over `[lon_min, lon_max]` (radians, toward the subject's left positive).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct LidLine {
    /// Longitude of the margin's first sample.
    pub lon_min: f32,
    /// Longitude of its last sample.
    pub lon_max: f32,
    /// Latitudes of the samples.
    pub lat: [f32; LID_LINE_SAMPLES],
    /// False where the target has no margin for this lid (the material then leaves the globe unshadowed).
    pub known: bool,
}

/// Longitude and latitude of `p` (head frame) seen from a globe at centre `c` turned by `r`.
fn lon_lat(p: Vec3, c: Vec3, r: Mat3) -> (f32, f32) {
    let d = (r.transpose() * (p - c)).normalize_or(Vec3::Z);
    (d.x.atan2(d.z), d.y.clamp(-1.0, 1.0).asin())
}

/// The lid lines at `frame`: `[eye][0 upper, 1 lower]`, from the posed margin vertices of `mesh`.
pub fn lid_lines(mesh: &PoseMesh, maps: &PoseMaps, frame: &PoseFrame) -> [[LidLine; 2]; 2] {
    let mut out = [[LidLine::default(); 2]; 2];
    for (lid, list) in mesh.lid_margins.lids.iter().enumerate() {
        let (eye, side) = (lid / 2, lid % 2);
        if list.len() < 2 {
            continue;
        }
        let c = mesh.globe_centers_mm[eye];
        let r = Mat3::from_quat(frame.globe_rotation[eye]);
        let mut points: Vec<(f32, f32)> =
            spread(list).map(|v| lon_lat(mesh.vertex(maps, frame, v as usize).0, c, r)).collect();
        points.sort_by(|a, b| a.0.total_cmp(&b.0));
        out[eye][side] = sampled(&points);
    }
    out
}

/// Most margin vertices a lid line poses per frame: spread evenly along the margin, ends included (a line
/// of [`LID_LINE_SAMPLES`] samples needs no more, and posing every vertex of a dense margin cost the frame
/// 54 us).
pub const LID_LINE_VERTICES: usize = 16;

/// Up to [`LID_LINE_VERTICES`] of `list`, evenly spread, the first and last included.
fn spread(list: &[u32]) -> impl Iterator<Item = u32> + '_ {
    let n = list.len().min(LID_LINE_VERTICES);
    (0..n).map(move |k| list[if n > 1 { k * (list.len() - 1) / (n - 1) } else { 0 }])
}

/// A line through `points` (sorted by longitude) sampled evenly, linearly between them.
fn sampled(points: &[(f32, f32)]) -> LidLine {
    let (lon_min, lon_max) = (points[0].0, points[points.len() - 1].0);
    let mut lat = [0.0; LID_LINE_SAMPLES];
    let mut k = 0;
    for (j, l) in lat.iter_mut().enumerate() {
        let lon = lon_min + (lon_max - lon_min) * j as f32 / (LID_LINE_SAMPLES - 1) as f32;
        while k + 2 < points.len() && points[k + 1].0 < lon {
            k += 1;
        }
        let (a, b) = (points[k], points[k + 1]);
        let t = if b.0 > a.0 { ((lon - a.0) / (b.0 - a.0)).clamp(0.0, 1.0) } else { 0.0 };
        *l = a.1 + (b.1 - a.1) * t;
    }
    LidLine { lon_min, lon_max, lat, known: true }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic;

    #[test]
    fn upper_lines_lie_above_lower_ones_and_follow_the_margin_vertices() {
        let (target, maps) = synthetic::target(25, 4);
        let mesh = PoseMesh::new(&target, &maps).unwrap();
        let frame = mesh.frame(&synthetic::target_rest_gaze(&target));
        let lines = lid_lines(&mesh, &maps, &frame);
        for (eye, [upper, lower]) in lines.iter().enumerate() {
            assert!(upper.known && lower.known);
            assert!(upper.lat.iter().zip(&lower.lat).all(|(u, l)| u > l), "eye {eye}: {upper:?} {lower:?}");
            // The first sample is the margin vertex with the smallest longitude.
            let c = mesh.globe_centers_mm[eye];
            let r = Mat3::from_quat(frame.globe_rotation[eye]);
            let first = mesh.lid_margins.lids[2 * eye]
                .iter()
                .map(|&v| lon_lat(mesh.vertex(&maps, &frame, v as usize).0, c, r))
                .min_by(|a, b| a.0.total_cmp(&b.0))
                .unwrap();
            assert!((upper.lon_min - first.0).abs() < 1e-6 && (upper.lat[0] - first.1).abs() < 1e-6);
        }
    }

    #[test]
    fn a_dense_margin_is_thinned_evenly_keeping_its_ends() {
        let list: Vec<u32> = (100..141).collect();
        let kept: Vec<u32> = spread(&list).collect();
        assert_eq!(kept.len(), LID_LINE_VERTICES);
        assert_eq!((kept[0], kept[kept.len() - 1]), (100, 140));
        assert!(kept.windows(2).all(|w| w[1] > w[0] && w[1] - w[0] <= 3), "{kept:?}");
        assert_eq!(spread(&list[..5]).collect::<Vec<_>>(), list[..5]);
    }

    #[test]
    fn an_even_line_is_sampled_exactly() {
        let points: Vec<(f32, f32)> = (0..5).map(|i| (i as f32 * 0.1 - 0.2, 0.3 + 0.5 * (i as f32 * 0.1))).collect();
        let line = sampled(&points);
        for (j, lat) in line.lat.iter().enumerate() {
            let lon = -0.2 + 0.4 * j as f32 / 7.0;
            assert!((lat - (0.3 + 0.5 * (lon + 0.2))).abs() < 1e-5, "sample {j}: {lat}");
        }
    }
}
