//! The generalized gaze vector g (paper section 4.1), action units and the expression table.
//!
//! Layout of g (0-based index, the paper's 1-based `g_i` in brackets), fixed by [`GAZE_LAYOUT_VERSION`]:
//!
//! | index | paper | meaning | unit |
//! | --- | --- | --- | --- |
//! | 0 | g1 | left eye Fick horizontal, + toward the subject's left (+X) | rad |
//! | 1 | g2 | left eye Fick vertical, + up (+Y) | rad |
//! | 2 | g3 | left eye Fick torsion, right-handed about the line of sight | rad |
//! | 3 | g4 | left upper-lid aperture: lid-margin midpoint above the closed-lid plane | mm |
//! | 4 | g5 | left lower-lid aperture: lid-margin midpoint below the closed-lid plane | mm |
//! | 5..10 | g6..g10 | the same five for the right eye | |
//! | 10..16 | g11..g16 | strengths of AU1, AU2, AU4, AU5, AU43, AU44 | [0, 1] |
//!
//! "Left" and "right" are the subject's own: the left eye sits at +X in head coordinates (+Y up, +Z out of
//! the face toward the viewer), the convention of the meshes in `shared/data`.

use serde::{Deserialize, Serialize};

/// Number of entries in the generalized gaze vector.
pub const GAZE_LEN: usize = 16;

/// Version of the layout documented at the top of this module; stored in every model.
pub const GAZE_LAYOUT_VERSION: u32 = 1;

/// Entries per eye (horizontal, vertical, torsion, upper aperture, lower aperture).
pub const PER_EYE: usize = 5;

/// Index of the first action-unit strength.
pub const AU_OFFSET: usize = 2 * PER_EYE;

/// One of the subject's eyes (the subject's own left and right).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Eye {
    /// The subject's left eye, at +X in head coordinates.
    Left,
    /// The subject's right eye, at -X in head coordinates.
    Right,
}

impl Eye {
    /// Both eyes, left first (the order of the gaze vector and of every per-eye array).
    pub const BOTH: [Eye; 2] = [Eye::Left, Eye::Right];

    /// 0 for the left eye, 1 for the right: the index into per-eye arrays.
    pub fn idx(self) -> usize {
        match self {
            Eye::Left => 0,
            Eye::Right => 1,
        }
    }

    /// +1 for the left eye (at +X), -1 for the right.
    pub fn side_sign(self) -> f32 {
        match self {
            Eye::Left => 1.0,
            Eye::Right => -1.0,
        }
    }
}

/// The FACS action units the model uses (paper Table 1, left).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum ActionUnit {
    /// AU1, inner brow raiser.
    InnerBrowRaiser,
    /// AU2, outer brow raiser.
    OuterBrowRaiser,
    /// AU4, brow lowerer.
    BrowLowerer,
    /// AU5, upper lid raiser.
    UpperLidRaiser,
    /// AU43, eyes closed.
    EyesClosed,
    /// AU44, squint.
    Squint,
}

impl ActionUnit {
    /// All action units in gaze-vector order.
    pub const ALL: [ActionUnit; 6] = [
        ActionUnit::InnerBrowRaiser,
        ActionUnit::OuterBrowRaiser,
        ActionUnit::BrowLowerer,
        ActionUnit::UpperLidRaiser,
        ActionUnit::EyesClosed,
        ActionUnit::Squint,
    ];

    /// Number of action units in g.
    pub const COUNT: usize = 6;

    /// The FACS number (1, 2, 4, 5, 43, 44).
    pub fn facs_number(self) -> u32 {
        match self {
            ActionUnit::InnerBrowRaiser => 1,
            ActionUnit::OuterBrowRaiser => 2,
            ActionUnit::BrowLowerer => 4,
            ActionUnit::UpperLidRaiser => 5,
            ActionUnit::EyesClosed => 43,
            ActionUnit::Squint => 44,
        }
    }

    /// The action unit with FACS number `n`, if the model uses it.
    pub fn try_from_facs_number(n: u32) -> Option<ActionUnit> {
        ActionUnit::ALL.into_iter().find(|au| au.facs_number() == n)
    }

    /// Position among the action units (0..6).
    pub fn idx(self) -> usize {
        self as usize
    }

    /// Index of this action unit's strength in g.
    pub fn gaze_idx(self) -> usize {
        AU_OFFSET + self.idx()
    }

    /// The FACS name.
    pub fn facs_name(self) -> &'static str {
        match self {
            ActionUnit::InnerBrowRaiser => "inner brow raiser",
            ActionUnit::OuterBrowRaiser => "outer brow raiser",
            ActionUnit::BrowLowerer => "brow lowerer",
            ActionUnit::UpperLidRaiser => "upper lid raiser",
            ActionUnit::EyesClosed => "eyes closed",
            ActionUnit::Squint => "squint",
        }
    }
}

/// The generalized gaze vector g; see the module documentation for the layout.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Gaze(pub [f32; GAZE_LEN]);

impl Default for Gaze {
    fn default() -> Self {
        Gaze::ZERO
    }
}

impl Gaze {
    /// All zeros: primary gaze, both lids on the closed-lid plane, no action units.
    pub const ZERO: Gaze = Gaze([0.0; GAZE_LEN]);

    /// The raw entries, in the documented layout.
    pub fn as_array(&self) -> &[f32; GAZE_LEN] {
        &self.0
    }

    /// From raw entries in the documented layout.
    pub fn from_array(values: [f32; GAZE_LEN]) -> Gaze {
        Gaze(values)
    }

    /// From a slice of exactly [`GAZE_LEN`] entries.
    pub fn try_from_slice(values: &[f32]) -> Option<Gaze> {
        <[f32; GAZE_LEN]>::try_from(values).ok().map(Gaze)
    }

    fn eye_base(eye: Eye) -> usize {
        eye.idx() * PER_EYE
    }

    /// Index of `eye`'s Fick horizontal angle in g.
    pub fn horizontal_idx(eye: Eye) -> usize {
        Self::eye_base(eye)
    }

    /// Index of `eye`'s Fick vertical angle in g.
    pub fn vertical_idx(eye: Eye) -> usize {
        Self::eye_base(eye) + 1
    }

    /// Index of `eye`'s Fick torsion in g.
    pub fn torsion_idx(eye: Eye) -> usize {
        Self::eye_base(eye) + 2
    }

    /// Index of `eye`'s upper-lid aperture in g.
    pub fn upper_aperture_idx(eye: Eye) -> usize {
        Self::eye_base(eye) + 3
    }

    /// Index of `eye`'s lower-lid aperture in g.
    pub fn lower_aperture_idx(eye: Eye) -> usize {
        Self::eye_base(eye) + 4
    }

    /// Fick horizontal angle of `eye` in radians, + toward the subject's left.
    pub fn horizontal_radians(&self, eye: Eye) -> f32 {
        self.0[Self::horizontal_idx(eye)]
    }

    /// Fick vertical angle of `eye` in radians, + up.
    pub fn vertical_radians(&self, eye: Eye) -> f32 {
        self.0[Self::vertical_idx(eye)]
    }

    /// Fick torsion of `eye` in radians.
    pub fn torsion_radians(&self, eye: Eye) -> f32 {
        self.0[Self::torsion_idx(eye)]
    }

    /// Upper-lid aperture of `eye` in mm above the closed-lid plane.
    pub fn upper_aperture_mm(&self, eye: Eye) -> f32 {
        self.0[Self::upper_aperture_idx(eye)]
    }

    /// Lower-lid aperture of `eye` in mm below the closed-lid plane.
    pub fn lower_aperture_mm(&self, eye: Eye) -> f32 {
        self.0[Self::lower_aperture_idx(eye)]
    }

    /// Strength of `au` in [0, 1].
    pub fn au(&self, au: ActionUnit) -> f32 {
        self.0[au.gaze_idx()]
    }

    /// Sets `eye`'s Fick angles (horizontal, vertical, torsion) in radians.
    pub fn set_fick_radians(&mut self, eye: Eye, horizontal: f32, vertical: f32, torsion: f32) {
        self.0[Self::horizontal_idx(eye)] = horizontal;
        self.0[Self::vertical_idx(eye)] = vertical;
        self.0[Self::torsion_idx(eye)] = torsion;
    }

    /// Sets `eye`'s upper and lower apertures in mm.
    pub fn set_apertures_mm(&mut self, eye: Eye, upper: f32, lower: f32) {
        self.0[Self::upper_aperture_idx(eye)] = upper;
        self.0[Self::lower_aperture_idx(eye)] = lower;
    }

    /// Sets the strength of `au` (not clamped; see [`Gaze::clamp_action_units`]).
    pub fn set_au(&mut self, au: ActionUnit, strength: f32) {
        self.0[au.gaze_idx()] = strength;
    }

    /// All action-unit strengths in gaze-vector order.
    pub fn action_units(&self) -> [f32; ActionUnit::COUNT] {
        let mut out = [0.0; ActionUnit::COUNT];
        out.copy_from_slice(&self.0[AU_OFFSET..]);
        out
    }

    /// Clamps every action-unit strength to [0, 1].
    pub fn clamp_action_units(&mut self) {
        for v in &mut self.0[AU_OFFSET..] {
            *v = v.clamp(0.0, 1.0);
        }
    }

    /// True when every entry is finite.
    pub fn is_finite(&self) -> bool {
        self.0.iter().all(|v| v.is_finite())
    }
}

/// The expressions of the paper's Table 1 (right), each built from action units.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub enum Expression {
    /// AU1 + AU2 + AU5.
    Surprise,
    /// AU4 + AU5.
    Anger,
    /// AU1 + AU2 + AU4 + AU5.
    Fear,
    /// AU1 + AU4.
    Sadness,
    /// AU44.
    Squint,
    /// AU5 + AU43.
    Blink,
}

/// The paper's Table 1 (right) as data: each expression with the action units it is made of.
pub const EXPRESSION_TABLE: [(Expression, &[ActionUnit]); 6] = [
    (Expression::Surprise, &[ActionUnit::InnerBrowRaiser, ActionUnit::OuterBrowRaiser, ActionUnit::UpperLidRaiser]),
    (Expression::Anger, &[ActionUnit::BrowLowerer, ActionUnit::UpperLidRaiser]),
    (
        Expression::Fear,
        &[
            ActionUnit::InnerBrowRaiser,
            ActionUnit::OuterBrowRaiser,
            ActionUnit::BrowLowerer,
            ActionUnit::UpperLidRaiser,
        ],
    ),
    (Expression::Sadness, &[ActionUnit::InnerBrowRaiser, ActionUnit::BrowLowerer]),
    (Expression::Squint, &[ActionUnit::Squint]),
    (Expression::Blink, &[ActionUnit::UpperLidRaiser, ActionUnit::EyesClosed]),
];

impl Expression {
    /// All expressions in table order.
    pub const ALL: [Expression; 6] = [
        Expression::Surprise,
        Expression::Anger,
        Expression::Fear,
        Expression::Sadness,
        Expression::Squint,
        Expression::Blink,
    ];

    /// The action units this expression is made of (from [`EXPRESSION_TABLE`]).
    pub fn action_units(self) -> &'static [ActionUnit] {
        EXPRESSION_TABLE.iter().find(|(e, _)| *e == self).map(|(_, aus)| *aus).unwrap_or(&[])
    }

    /// Lower-case name, as used in the client and the HTTP API.
    pub fn name(self) -> &'static str {
        match self {
            Expression::Surprise => "surprise",
            Expression::Anger => "anger",
            Expression::Fear => "fear",
            Expression::Sadness => "sadness",
            Expression::Squint => "squint",
            Expression::Blink => "blink",
        }
    }

    /// The expression called `name` (see [`Expression::name`]).
    pub fn try_from_name(name: &str) -> Option<Expression> {
        Expression::ALL.into_iter().find(|e| e.name() == name)
    }

    /// Action-unit strengths (gaze-vector order) for this expression at `intensity` (clamped to [0, 1]):
    /// each of its action units gets the intensity, the others 0.
    pub fn to_action_units(self, intensity: f32) -> [f32; ActionUnit::COUNT] {
        let s = if intensity.is_finite() { intensity.clamp(0.0, 1.0) } else { 0.0 };
        let mut out = [0.0; ActionUnit::COUNT];
        for au in self.action_units() {
            out[au.idx()] = s;
        }
        out
    }

    /// Writes this expression's action units at `intensity` into `gaze`, taking the larger of the existing
    /// strength and the expression's, so expressions can be layered.
    pub fn apply(self, intensity: f32, gaze: &mut Gaze) {
        for (i, s) in self.to_action_units(intensity).into_iter().enumerate() {
            let v = &mut gaze.0[AU_OFFSET + i];
            *v = v.max(s);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_indices_are_distinct_and_cover_g() {
        let mut seen = [false; GAZE_LEN];
        for eye in Eye::BOTH {
            for idx in [
                Gaze::horizontal_idx(eye),
                Gaze::vertical_idx(eye),
                Gaze::torsion_idx(eye),
                Gaze::upper_aperture_idx(eye),
                Gaze::lower_aperture_idx(eye),
            ] {
                assert!(!seen[idx], "index {idx} used twice");
                seen[idx] = true;
            }
        }
        for au in ActionUnit::ALL {
            assert!(!seen[au.gaze_idx()]);
            seen[au.gaze_idx()] = true;
        }
        assert!(seen.iter().all(|s| *s));
        // The paper numbers AUs as g_{i+10}: AU1 is g11, i.e. index 10.
        assert_eq!(ActionUnit::InnerBrowRaiser.gaze_idx(), 10);
        assert_eq!(ActionUnit::Squint.gaze_idx(), 15);
    }

    #[test]
    fn expression_table_matches_paper_table_1() {
        let facs = |e: Expression| -> Vec<u32> { e.action_units().iter().map(|au| au.facs_number()).collect() };
        assert_eq!(facs(Expression::Surprise), [1, 2, 5]);
        assert_eq!(facs(Expression::Anger), [4, 5]);
        assert_eq!(facs(Expression::Fear), [1, 2, 4, 5]);
        assert_eq!(facs(Expression::Sadness), [1, 4]);
        assert_eq!(facs(Expression::Squint), [44]);
        assert_eq!(facs(Expression::Blink), [5, 43]);
    }

    #[test]
    fn expression_intensity_maps_to_strengths_and_clamps() {
        let aus = Expression::Anger.to_action_units(0.7);
        assert_eq!(aus, [0.0, 0.0, 0.7, 0.7, 0.0, 0.0]);
        assert_eq!(Expression::Squint.to_action_units(3.0)[5], 1.0);
        assert_eq!(Expression::Squint.to_action_units(f32::NAN), [0.0; 6]);
        let mut g = Gaze::ZERO;
        Expression::Surprise.apply(0.4, &mut g);
        Expression::Sadness.apply(0.9, &mut g);
        assert_eq!(g.au(ActionUnit::InnerBrowRaiser), 0.9);
        assert_eq!(g.au(ActionUnit::OuterBrowRaiser), 0.4);
        assert_eq!(g.au(ActionUnit::BrowLowerer), 0.9);
    }

    #[test]
    fn names_round_trip() {
        for e in Expression::ALL {
            assert_eq!(Expression::try_from_name(e.name()), Some(e));
        }
        for au in ActionUnit::ALL {
            assert_eq!(ActionUnit::try_from_facs_number(au.facs_number()), Some(au));
        }
        assert_eq!(ActionUnit::try_from_facs_number(3), None);
    }

    #[test]
    fn accessors_read_what_setters_write() {
        let mut g = Gaze::ZERO;
        g.set_fick_radians(Eye::Right, 0.1, -0.2, 0.03);
        g.set_apertures_mm(Eye::Left, 8.0, 2.0);
        g.set_au(ActionUnit::Squint, 0.5);
        assert_eq!(g.horizontal_radians(Eye::Right), 0.1);
        assert_eq!(g.vertical_radians(Eye::Right), -0.2);
        assert_eq!(g.torsion_radians(Eye::Right), 0.03);
        assert_eq!(g.upper_aperture_mm(Eye::Left), 8.0);
        assert_eq!(g.lower_aperture_mm(Eye::Left), 2.0);
        assert_eq!(g.au(ActionUnit::Squint), 0.5);
        assert_eq!(g.as_array()[5], 0.1);
    }
}
