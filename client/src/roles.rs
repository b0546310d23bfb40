//! Reading a roles render ([`crate::renderer::Shading::Roles`]): which part each pixel shows, how much of each
//! globe is visible, and where the background shows through the face.
//!
//! The colours are exact (unlit, no anti-aliasing): skin (255, 0, 0), globes and the parts that ride on them
//! (0, 255, 0), lashes (0, 0, 255), any other part (255, 255, 255), background (0, 0, 0).

/// What one pixel of a roles render shows.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Part {
    /// Nothing: the background.
    Background,
    /// Skin (still, bound or extrapolated vertices).
    Skin,
    /// A globe or a part riding on it (iris, cornea).
    Globe,
    /// Eyelashes.
    Lash,
    /// Any other part.
    Other,
}

impl Part {
    /// The part an RGBA8 pixel of a roles render shows (the nearest of the five colours).
    pub fn of_pixel(p: [u8; 4]) -> Part {
        let on = |c: u8| c >= 128;
        match (on(p[0]), on(p[1]), on(p[2])) {
            (false, false, false) => Part::Background,
            (true, false, false) => Part::Skin,
            (false, true, false) => Part::Globe,
            (false, false, true) => Part::Lash,
            _ => Part::Other,
        }
    }
}

/// A roles render, one [`Part`] per pixel, row 0 at the top.
#[derive(Clone, Debug)]
pub struct RoleImage {
    width: usize,
    height: usize,
    parts: Vec<Part>,
}

impl RoleImage {
    /// Classifies the RGBA8 pixels of a `width x height` roles render (as `Headless::render` returns them).
    pub fn from_rgba(width: u32, height: u32, rgba: &[u8]) -> RoleImage {
        let parts = rgba.chunks_exact(4).map(|p| Part::of_pixel([p[0], p[1], p[2], p[3]])).collect();
        RoleImage { width: width as usize, height: height as usize, parts }
    }

    /// Width in pixels.
    pub fn width(&self) -> usize {
        self.width
    }

    /// The part at column `x`, row `y`.
    pub fn at(&self, x: usize, y: usize) -> Part {
        self.parts[y * self.width + x]
    }

    /// Pixels showing `part` in the columns `x0..x1` (clamped to the image).
    pub fn count_in_columns(&self, part: Part, x0: usize, x1: usize) -> usize {
        let x1 = x1.min(self.width);
        (0..self.height).map(|y| (x0.min(x1)..x1).filter(|&x| self.at(x, y) == part).count()).sum()
    }

    /// Background pixels that the background around the image cannot reach (4-connected through background
    /// pixels from the image border): places where one sees through the face, e.g. between a globe and the
    /// rim of an eye hole.
    pub fn see_through_pixels(&self) -> usize {
        let (w, h) = (self.width, self.height);
        let mut reached = vec![false; w * h];
        let mut stack: Vec<usize> = Vec::new();
        let visit = |i: usize, reached: &mut [bool], stack: &mut Vec<usize>| {
            if !reached[i] && self.parts[i] == Part::Background {
                reached[i] = true;
                stack.push(i);
            }
        };
        for x in 0..w {
            visit(x, &mut reached, &mut stack);
            visit((h.max(1) - 1) * w + x, &mut reached, &mut stack);
        }
        for y in 0..h {
            visit(y * w, &mut reached, &mut stack);
            visit(y * w + w.max(1) - 1, &mut reached, &mut stack);
        }
        while let Some(i) = stack.pop() {
            let (x, y) = (i % w, i / w);
            if x > 0 {
                visit(i - 1, &mut reached, &mut stack);
            }
            if x + 1 < w {
                visit(i + 1, &mut reached, &mut stack);
            }
            if y > 0 {
                visit(i - w, &mut reached, &mut stack);
            }
            if y + 1 < h {
                visit(i + w, &mut reached, &mut stack);
            }
        }
        self.parts.iter().zip(&reached).filter(|&(&p, &r)| p == Part::Background && !r).count()
    }
}

/// The share of each globe's visible pixels at rest that is still visible in a pose, per half of the image
/// (the image's left half shows the character's right eye): `[left half, right half]`, 0 when the lids hide
/// the globes, `None` for a half without globe pixels at rest.
pub fn visible_globe_fraction(rest: &RoleImage, pose: &RoleImage) -> [Option<f32>; 2] {
    let mid = rest.width() / 2;
    let halves = [(0, mid), (mid, rest.width())];
    halves.map(|(x0, x1)| {
        let at_rest = rest.count_in_columns(Part::Globe, x0, x1);
        (at_rest > 0).then(|| pose.count_in_columns(Part::Globe, x0, x1) as f32 / at_rest as f32)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn image(rows: &[&str]) -> RoleImage {
        let parts = rows
            .iter()
            .flat_map(|r| {
                r.chars().map(|c| match c {
                    '.' => Part::Background,
                    's' => Part::Skin,
                    'g' => Part::Globe,
                    _ => Part::Other,
                })
            })
            .collect();
        RoleImage { width: rows[0].len(), height: rows.len(), parts }
    }

    #[test]
    fn pixels_classify_by_their_nearest_role_colour() {
        assert_eq!(Part::of_pixel([0, 0, 0, 255]), Part::Background);
        assert_eq!(Part::of_pixel([255, 0, 0, 255]), Part::Skin);
        assert_eq!(Part::of_pixel([0, 255, 0, 255]), Part::Globe);
        assert_eq!(Part::of_pixel([0, 0, 255, 255]), Part::Lash);
        assert_eq!(Part::of_pixel([255, 255, 255, 255]), Part::Other);
    }

    #[test]
    fn background_enclosed_by_the_face_is_see_through_and_outside_is_not() {
        let closed = image(&["......", ".ssss.", ".sgss.", ".ssss.", "......"]);
        assert_eq!(closed.see_through_pixels(), 0);
        let holed = image(&["......", ".ssss.", ".s..s.", ".ssss.", "......"]);
        assert_eq!(holed.see_through_pixels(), 2);
        // A gap open to the border is outside the face.
        let notched = image(&["......", ".ssss.", ".s....", ".ssss.", "......"]);
        assert_eq!(notched.see_through_pixels(), 0);
    }

    #[test]
    fn globe_fraction_is_per_half_and_none_without_globe_at_rest() {
        let rest = image(&["gg..", "gg.."]);
        let half = image(&["gs..", "ss.."]);
        assert_eq!(visible_globe_fraction(&rest, &half), [Some(0.25), None]);
    }
}
