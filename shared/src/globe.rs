//! The non-spherical globe: a scleral sphere with a corneal cap (paper section 3, Fig. 3; `FACTS.md`).
//!
//! Globe frame: origin at the globe's centre of rotation, +Z along the optical axis (out of the face at
//! primary gaze), +Y up, +X toward the subject's left; a Fick rotation (`fick`) turns it into head
//! coordinates. The surface is radial: every direction from the centre meets it once, at
//! [`GlobeShape::radius_mm_at`], which is what the globe depth map D(g1, g2) of the client samples.

use glam::Vec3;
use serde::{Deserialize, Serialize};

/// Shape of one globe in its own frame.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct GlobeShape {
    /// Radius of the scleral sphere (mm); `FACTS.md`: axial length about 24 mm, radius about 12 mm.
    pub sclera_radius_mm: f32,
    /// Radius of curvature of the cornea (mm); `FACTS.md`: about 7.8 mm.
    pub cornea_radius_mm: f32,
    /// Radius of the limbus, where cornea meets sclera (mm); `FACTS.md`: iris diameter 11.5 to 12 mm.
    pub limbus_radius_mm: f32,
}

impl GlobeShape {
    /// An adult globe with the typical figures of `FACTS.md`: sclera 12 mm, cornea 7.8 mm, limbus 5.9 mm.
    /// With these the corneal apex stands 2.6 mm above the limbus plane (the corneal sagittal height,
    /// `FACTS.md`'s "2.5 to 3 mm") and 1.1 mm beyond the scleral sphere.
    pub const ADULT: GlobeShape = GlobeShape { sclera_radius_mm: 12.0, cornea_radius_mm: 7.8, limbus_radius_mm: 5.9 };

    /// True when the numbers describe a globe with a cornea that bulges out of the sclera.
    pub fn is_valid(&self) -> bool {
        let finite = [self.sclera_radius_mm, self.cornea_radius_mm, self.limbus_radius_mm]
            .iter()
            .all(|v| v.is_finite() && *v > 0.0);
        finite
            && self.limbus_radius_mm < self.cornea_radius_mm
            && self.limbus_radius_mm < self.sclera_radius_mm
            && self.cornea_radius_mm < self.sclera_radius_mm
    }

    /// Distance (mm) from the globe centre to the centre of the corneal sphere, along +Z.
    pub fn cornea_center_offset_mm(&self) -> f32 {
        let rho2 = self.limbus_radius_mm * self.limbus_radius_mm;
        let limbus_z = (self.sclera_radius_mm * self.sclera_radius_mm - rho2).sqrt();
        limbus_z - (self.cornea_radius_mm * self.cornea_radius_mm - rho2).sqrt()
    }

    /// Height of the corneal apex above the scleral sphere (mm).
    pub fn cornea_apex_protrusion_mm(&self) -> f32 {
        self.cornea_center_offset_mm() + self.cornea_radius_mm - self.sclera_radius_mm
    }

    /// Angle (radians) between the optical axis and the limbus, seen from the globe centre.
    pub fn limbus_angle_radians(&self) -> f32 {
        (self.limbus_radius_mm / self.sclera_radius_mm).asin()
    }

    /// Distance (mm) from the globe centre to the surface in a direction `angle` radians off the optical
    /// axis: the corneal sphere inside the limbus, the scleral sphere outside, joined by a smooth maximum
    /// 0.3 mm wide so the lid skin that slides over the limbus has no crease.
    pub fn radius_mm_at(&self, angle_from_axis_radians: f32) -> f32 {
        let a = angle_from_axis_radians.abs();
        let c = self.cornea_center_offset_mm();
        let rc = self.cornea_radius_mm;
        let (s, co) = a.sin_cos();
        let disc = rc * rc - c * c * s * s;
        let cornea = if disc > 0.0 && co > 0.0 { c * co + disc.sqrt() } else { 0.0 };
        smooth_max(self.sclera_radius_mm, cornea, 0.3)
    }

    /// The surface point (globe frame, mm) in the direction `dir` (any non-zero length).
    pub fn surface_point(&self, dir: Vec3) -> Vec3 {
        let d = dir.normalize_or(Vec3::Z);
        let angle = d.z.clamp(-1.0, 1.0).acos();
        d * self.radius_mm_at(angle)
    }
}

/// Polynomial smooth maximum of `a` and `b` over a blend width `k` (Quilez): equal to `max(a, b)` when they
/// differ by more than `k`, C1 in between.
fn smooth_max(a: f32, b: f32, k: f32) -> f32 {
    let h = (0.5 + 0.5 * (b - a) / k).clamp(0.0, 1.0);
    a + (b - a) * h + k * h * (1.0 - h)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adult_globe_has_the_anatomical_proportions() {
        let g = GlobeShape::ADULT;
        assert!(g.is_valid());
        // Apex: radius at the axis is the sclera plus the protrusion; FACTS.md: axial length about 24 mm.
        let apex = g.radius_mm_at(0.0);
        assert!((apex - (12.0 + g.cornea_apex_protrusion_mm())).abs() < 1e-4);
        assert!(apex + 12.0 > 24.0 && apex + 12.0 < 26.0, "axial length {}", apex + 12.0);
        // Corneal sagittal height above the limbus plane: 2.5 to 3 mm (FACTS.md).
        let limbus_z = (12.0f32 * 12.0 - 5.9 * 5.9).sqrt();
        let sag = apex - limbus_z;
        assert!((2.5..=3.0).contains(&sag), "sagittal height {sag}");
        // Far from the cornea the surface is the sclera.
        assert_eq!(g.radius_mm_at(1.2), 12.0);
        assert_eq!(g.radius_mm_at(3.0), 12.0);
    }

    #[test]
    fn radius_is_continuous_and_decreasing_across_the_limbus() {
        let g = GlobeShape::ADULT;
        let mut prev = g.radius_mm_at(0.0);
        for i in 1..=400 {
            let a = i as f32 * 0.002;
            let r = g.radius_mm_at(a);
            assert!(r <= prev + 1e-5, "radius grows at {a}");
            assert!((prev - r) < 0.02, "jump at {a}: {prev} -> {r}");
            prev = r;
        }
    }

    #[test]
    fn invalid_shapes_are_rejected() {
        let mut g = GlobeShape::ADULT;
        g.limbus_radius_mm = 9.0;
        assert!(!g.is_valid());
        g = GlobeShape::ADULT;
        g.sclera_radius_mm = f32::NAN;
        assert!(!g.is_valid());
    }
}
