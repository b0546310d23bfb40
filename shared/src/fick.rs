//! Fick rotations of the globe and Listing's law (paper section 4.1, Fig. 4; `FACTS.md`).
//!
//! Head coordinates: +X toward the subject's left, +Y up, +Z out of the face (the primary line of sight).
//! A Fick rotation turns first about the head's vertical axis by the horizontal angle (+ toward +X), then
//! about the new horizontal axis by the vertical angle (+ up), then about the new line of sight by the
//! torsion (right-handed about the line of sight). As intrinsic rotations:
//! `R = R_y(horizontal) * R_x(-vertical) * R_z(torsion)`, applied to globe-frame vectors.

use glam::{Quat, Vec3};

/// The globe's rotation for Fick angles (radians), as a unit quaternion from globe frame to head frame.
pub fn fick_to_quat(horizontal: f32, vertical: f32, torsion: f32) -> Quat {
    Quat::from_rotation_y(horizontal) * Quat::from_rotation_x(-vertical) * Quat::from_rotation_z(torsion)
}

/// Fick angles `(horizontal, vertical, torsion)` in radians of a rotation; the inverse of
/// [`fick_to_quat`] for vertical angles inside (-pi/2, pi/2) and the other two inside (-pi, pi].
pub fn quat_to_fick(rotation: Quat) -> (f32, f32, f32) {
    let q = rotation.normalize();
    let d = q * Vec3::Z;
    let horizontal = d.x.atan2(d.z);
    let vertical = d.y.clamp(-1.0, 1.0).asin();
    let base = Quat::from_rotation_y(horizontal) * Quat::from_rotation_x(-vertical);
    let x = (base.inverse() * q) * Vec3::X;
    let torsion = x.y.atan2(x.x);
    (horizontal, vertical, torsion)
}

/// The line of sight (unit vector in head coordinates) for Fick horizontal and vertical angles.
pub fn gaze_direction(horizontal: f32, vertical: f32) -> Vec3 {
    let (sh, ch) = horizontal.sin_cos();
    let (sv, cv) = vertical.sin_cos();
    Vec3::new(sh * cv, sv, ch * cv)
}

/// Fick horizontal and vertical angles (radians) that point the line of sight along `direction`
/// (head coordinates, any length > 0); `None` for a zero or non-finite direction.
pub fn try_direction_to_fick(direction: Vec3) -> Option<(f32, f32)> {
    let d = direction.try_normalize()?;
    Some((d.x.atan2(d.z), d.y.clamp(-1.0, 1.0).asin()))
}

/// Torsion (radians) that Listing's law gives for a Fick gaze direction: the rotation from primary gaze
/// then has its axis in Listing's plane (the head's XY plane). In Fick angles
/// `tan(psi/2) = -tan(h/2) tan(v/2)`; the minus sign belongs to this module's conventions (`FACTS.md`:
/// "sign depends on the convention"); oblique gaze of 10/20/30/40 degrees gives 0.88/3.56/8.21/15.09 degrees.
pub fn listing_torsion(horizontal: f32, vertical: f32) -> f32 {
    -2.0 * ((horizontal * 0.5).tan() * (vertical * 0.5).tan()).atan()
}

/// The Listing's-law rotation for a Fick gaze direction: the shortest rotation from primary gaze (+Z)
/// to that direction. Equal to `fick_to_quat(h, v, listing_torsion(h, v))`.
pub fn listing_quat(horizontal: f32, vertical: f32) -> Quat {
    Quat::from_rotation_arc(Vec3::Z, gaze_direction(horizontal, vertical))
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::Mat3;

    const DEG: f32 = std::f32::consts::PI / 180.0;

    fn angles() -> impl Iterator<Item = (f32, f32, f32)> {
        let hs = [-40.0, -25.0, -5.0, 0.0, 7.0, 30.0, 45.0];
        let vs = [-35.0, -10.0, 0.0, 12.0, 30.0];
        let ts = [-10.0, 0.0, 3.0, 15.0];
        hs.into_iter().flat_map(move |h| {
            vs.into_iter().flat_map(move |v| ts.into_iter().map(move |t| (h * DEG, v * DEG, t * DEG)))
        })
    }

    #[test]
    fn fick_rotation_is_orthonormal() {
        for (h, v, t) in angles() {
            let m = Mat3::from_quat(fick_to_quat(h, v, t));
            let should_be_identity = m.transpose() * m;
            assert!(should_be_identity.abs_diff_eq(Mat3::IDENTITY, 1e-6));
            assert!((m.determinant() - 1.0).abs() < 1e-6);
        }
    }

    #[test]
    fn fick_order_is_horizontal_then_vertical_then_torsion() {
        // Horizontal about the head's fixed vertical axis, vertical about the already turned horizontal axis:
        // the line of sight has longitude h and latitude v.
        let (h, v) = (30.0 * DEG, 20.0 * DEG);
        let d = fick_to_quat(h, v, 0.25) * Vec3::Z;
        assert!(d.abs_diff_eq(gaze_direction(h, v), 1e-6));
        assert!((d.y - v.sin()).abs() < 1e-6, "latitude is the vertical angle");
        // The other order (vertical about the fixed X axis first, then horizontal) points elsewhere.
        let other = Quat::from_rotation_x(-v) * Quat::from_rotation_y(h) * Vec3::Z;
        assert!(other.distance(d) > 0.05);
        // Torsion turns about the line of sight and leaves it unchanged.
        let d0 = fick_to_quat(h, v, 0.0) * Vec3::Z;
        assert!(d0.abs_diff_eq(d, 1e-6));
        // Signs: + horizontal looks toward +X (subject's left), + vertical looks up.
        assert!((fick_to_quat(0.3, 0.0, 0.0) * Vec3::Z).x > 0.0);
        assert!((fick_to_quat(0.0, 0.3, 0.0) * Vec3::Z).y > 0.0);
    }

    #[test]
    fn quat_to_fick_inverts_fick_to_quat() {
        for (h, v, t) in angles() {
            let (h2, v2, t2) = quat_to_fick(fick_to_quat(h, v, t));
            assert!((h - h2).abs() < 1e-5 && (v - v2).abs() < 1e-5 && (t - t2).abs() < 1e-5, "{h} {v} {t}");
        }
    }

    #[test]
    fn direction_to_fick_inverts_gaze_direction() {
        for (h, v, _) in angles() {
            let (h2, v2) = try_direction_to_fick(3.0 * gaze_direction(h, v)).unwrap();
            assert!((h - h2).abs() < 1e-5 && (v - v2).abs() < 1e-5);
        }
        assert_eq!(try_direction_to_fick(Vec3::ZERO), None);
        assert_eq!(try_direction_to_fick(Vec3::new(f32::NAN, 0.0, 1.0)), None);
    }

    #[test]
    fn listing_torsion_matches_facts_table() {
        // FACTS.md: oblique gaze of 10/20/30/40 degrees gives 0.88/3.56/8.21/15.09 degrees of false torsion.
        for (a, expect) in [(10.0, 0.88), (20.0, 3.56), (30.0, 8.21), (40.0, 15.09)] {
            let psi = listing_torsion(a * DEG, a * DEG) / DEG;
            assert!((psi.abs() - expect).abs() < 0.01, "{a}: {psi}");
        }
        // Small angles: about h * v / 2 in magnitude.
        let psi = listing_torsion(0.02, 0.03);
        assert!((psi.abs() - 0.0003).abs() < 1e-6);
    }

    #[test]
    fn listing_torsion_puts_the_rotation_axis_in_listings_plane() {
        for (h, v, _) in angles() {
            let q = fick_to_quat(h, v, listing_torsion(h, v));
            let (axis, angle) = q.to_axis_angle();
            if angle.abs() > 1e-4 {
                assert!(axis.z.abs() < 1e-4, "axis {axis} for {h} {v}");
            }
            assert!(q.abs_diff_eq(listing_quat(h, v), 1e-5) || q.abs_diff_eq(-listing_quat(h, v), 1e-5));
        }
    }
}
