//! Behaviour of the whole saliency pipeline on synthetic frames: where the maximum lands, what motion does,
//! what inhibition of return does, and that a frame allocates nothing.

use glam::Vec2;

use super::*;

const GREY: [u8; 3] = [128, 128, 128];

/// An RGB frame of `w x h` grey pixels with filled discs (centre px, radius px, colour) drawn in order.
fn frame(w: usize, h: usize, discs: &[(Vec2, f32, [u8; 3])], squares: &[(Vec2, f32, [u8; 3])]) -> Vec<u8> {
    let mut px = Vec::with_capacity(w * h * 3);
    for y in 0..h {
        for x in 0..w {
            let p = Vec2::new(x as f32 + 0.5, y as f32 + 0.5);
            let mut c = GREY;
            for &(centre, r, colour) in discs {
                if p.distance(centre) <= r {
                    c = colour;
                }
            }
            for &(centre, half, colour) in squares {
                let d = (p - centre).abs();
                if d.x <= half && d.y <= half {
                    c = colour;
                }
            }
            px.extend_from_slice(&c);
        }
    }
    px
}

/// The map's argmax as a point in frame pixels.
fn argmax_px(map: &SaliencyMap) -> Vec2 {
    let (x, y) = map.argmax();
    map.cell_center_norm(x as f32, y as f32) * Vec2::new(map.frame_width() as f32, map.frame_height() as f32)
}

#[test]
fn a_red_disc_on_grey_is_the_saliency_maximum() {
    let (w, h) = (320, 240);
    let red = Vec2::new(230.0, 80.0);
    // Distractors: two low-contrast grey squares, which have intensity and orientation contrast but no hue.
    let squares = [(Vec2::new(70.0, 170.0), 12.0, [150, 150, 150]), (Vec2::new(160.0, 200.0), 12.0, [110, 110, 110])];
    let px = frame(w, h, &[(red, 14.0, [220, 30, 30])], &squares);
    let mut engine = SaliencyEngine::new(w, h, SaliencyConfig::STILL).unwrap();
    let map = engine.process(&px, PixelFormat::Rgb8).unwrap();
    let at = argmax_px(map);
    // One cell (16 px) beyond the disc's radius: the map's resolution.
    assert!(at.distance(red) <= 14.0 + 16.0, "maximum at {at}, disc at {red}");
    // The colour channel alone must single it out too.
    let colour = engine.conspicuity(Channel::Colour).unwrap();
    let (cw, values) = (colour.width(), colour.values());
    let best = (0..values.len()).max_by(|&a, &b| values[a].total_cmp(&values[b])).unwrap();
    let cell_px = Vec2::new((best % cw) as f32 + 0.5, (best / cw) as f32 + 0.5) * 16.0;
    assert!(cell_px.distance(red) <= 30.0, "colour maximum at {cell_px}");
}

#[test]
fn rgba_and_rgb_give_the_same_map() {
    let (w, h) = (96, 64);
    let rgb = frame(w, h, &[(Vec2::new(30.0, 30.0), 8.0, [20, 200, 40])], &[]);
    let rgba: Vec<u8> = rgb.chunks_exact(3).flat_map(|p| [p[0], p[1], p[2], 7]).collect();
    let mut engine = SaliencyEngine::new(w, h, SaliencyConfig::STILL).unwrap();
    let a = engine.process(&rgb, PixelFormat::Rgb8).unwrap().values().to_vec();
    let b = engine.process(&rgba, PixelFormat::Rgba8).unwrap().values().to_vec();
    assert_eq!(a, b);
    assert!(a.iter().any(|&v| v > 0.0));
}

#[test]
fn a_moving_square_wins_with_motion_on() {
    let (w, h) = (256, 192);
    let fixed = Vec2::new(64.0, 96.0);
    let start = Vec2::new(170.0, 96.0);
    // Two identical white squares; the right one moves 4 px a frame to the right.
    let frames: Vec<Vec<u8>> = (0..4)
        .map(|k| {
            let moving = start + Vec2::new(4.0 * k as f32, 0.0);
            frame(w, h, &[], &[(fixed, 10.0, [240, 240, 240]), (moving, 10.0, [240, 240, 240])])
        })
        .collect();
    let config = SaliencyConfig { flicker: false, motion: true };
    let mut engine = SaliencyEngine::new(w, h, config).unwrap();
    for f in &frames {
        engine.process(f, PixelFormat::Rgb8).unwrap();
    }
    let moving = start + Vec2::new(12.0, 0.0);
    let at = argmax_px(engine.map());
    // The square's half side plus one cell.
    assert!(at.distance(moving) <= 10.0 + 16.0, "maximum at {at}, moving square at {moving}");
    let motion = engine.conspicuity(Channel::Motion).unwrap();
    let at_norm = |p: Vec2| motion.value_at_norm(p / Vec2::new(w as f32, h as f32)).unwrap();
    // The still square moves nothing; what motion it gets leaks in from the coarse levels (a level-8 pixel
    // covers the frame), through the surround of the moving square.
    assert!(
        at_norm(moving) > 5.0 * at_norm(fixed),
        "motion {} at the moving, {} at the still square",
        at_norm(moving),
        at_norm(fixed)
    );
    // Without motion the two squares tie: neither the colourless intensity channel nor orientation can
    // tell them apart, so N(.) suppresses both and the moving one gets no advantage.
    let mut still = SaliencyEngine::new(w, h, SaliencyConfig::STILL).unwrap();
    let map = still.process(&frames[3], PixelFormat::Rgb8).unwrap();
    let ratio = map.sample_norm(moving / Vec2::new(w as f32, h as f32))
        / map.sample_norm(fixed / Vec2::new(w as f32, h as f32));
    // 0.5 to 2: the moving square sits 12 px off the first frame's place, a fraction of a 16 px cell.
    assert!(ratio > 0.5 && ratio < 2.0, "still ratio {ratio}");
}

#[test]
fn flicker_marks_a_square_that_appears() {
    let (w, h) = (128, 96);
    let at = Vec2::new(90.0, 40.0);
    let empty = frame(w, h, &[], &[]);
    let shown = frame(w, h, &[], &[(at, 8.0, [30, 30, 30])]);
    let mut engine = SaliencyEngine::new(w, h, SaliencyConfig { flicker: true, motion: false }).unwrap();
    engine.process(&empty, PixelFormat::Rgb8).unwrap();
    assert!(engine.conspicuity(Channel::Flicker).unwrap().values().iter().all(|&v| v == 0.0));
    engine.process(&shown, PixelFormat::Rgb8).unwrap();
    let f = engine.conspicuity(Channel::Flicker).unwrap();
    let (fw, vals) = (f.width(), f.values());
    let best = (0..vals.len()).max_by(|&a, &b| vals[a].total_cmp(&vals[b])).unwrap();
    let cell_px = Vec2::new((best % fw) as f32 + 0.5, (best / fw) as f32 + 0.5) * 16.0;
    assert!(cell_px.distance(at) <= 8.0 + 16.0, "flicker maximum at {cell_px}");
    // reset_history forgets the previous frame.
    engine.reset_history();
    engine.process(&shown, PixelFormat::Rgb8).unwrap();
    assert!(engine.conspicuity(Channel::Flicker).unwrap().values().iter().all(|&v| v == 0.0));
}

#[test]
fn inhibition_of_return_moves_the_next_fixation_away() {
    let (w, h) = (320, 240);
    let red = Vec2::new(240.0, 70.0);
    let blue = Vec2::new(80.0, 170.0);
    let px = frame(w, h, &[(red, 16.0, [230, 20, 20]), (blue, 10.0, [30, 60, 220])], &[]);
    let mut engine = SaliencyEngine::new(w, h, SaliencyConfig::STILL).unwrap();
    let map = engine.process(&px, PixelFormat::Rgb8).unwrap();
    let config = PlannerConfig::winner_take_all();
    let mut planner = FixationPlanner::new(config);
    let frame_px = Vec2::new(w as f32, h as f32);
    let first = planner.next_fixation(map, 0.0);
    let second = planner.next_fixation(map, first.dwell_s);
    let (p1, p2) = (first.position_norm * frame_px, second.position_norm * frame_px);
    assert!(p1.distance(red) <= 16.0 + 16.0, "first at {p1}");
    assert!(p2.distance(blue) <= 10.0 + 16.0, "second at {p2}, blue disc at {blue}");
    assert!((first.relative_saliency - 1.0).abs() < 1e-6 && second.relative_saliency < 1.0);
    assert!(first.dwell_s >= config.dwell_range_s[0] && first.dwell_s <= config.dwell_range_s[1]);
    // Ten time constants later the inhibition has decayed (to e^-10) and the red disc wins again.
    let later = planner.next_fixation(map, second.onset_s + 10.0 * config.ior_time_constant_s);
    assert!((later.position_norm * frame_px).distance(p1) < 1.0, "{later:?}");
}

/// A map of `w x h` cells, zero but for equal peaks at `cells`.
fn peaks(w: usize, h: usize, cells: &[(usize, usize)]) -> SaliencyMap {
    let mut values = vec![0.0; w * h];
    for &(x, y) in cells {
        values[y * w + x] = 1.0;
    }
    SaliencyMap::try_from_values(values, w, h, 4).unwrap()
}

#[test]
fn the_last_five_places_stay_inhibited() {
    // Six equal peaks far apart (the grid spans 43.6 degrees, the peaks 8 or more apart, four sigmas).
    let cells = [(2, 2), (8, 2), (14, 2), (2, 8), (8, 8), (14, 8)];
    let map = peaks(17, 11, &cells);
    let visit = |memory: usize, n: usize| -> Vec<(usize, usize)> {
        let config =
            PlannerConfig { ior_memory: memory, ior_time_constant_s: 100.0, ..PlannerConfig::winner_take_all() };
        let mut planner = FixationPlanner::new(config);
        (0..n)
            .map(|k| {
                let c = map.norm_to_cell(planner.next_fixation(&map, k as f64 * 0.3).position_norm).round();
                (c.x as usize, c.y as usize)
            })
            .collect()
    };
    // Memory of five (Snyder and Kingstone 2000): six different places, then back to the first, whose tag
    // the sixth pushed out.
    let five = visit(5, 7);
    let mut distinct = five[..6].to_vec();
    distinct.sort();
    distinct.dedup();
    assert_eq!(distinct.len(), 6, "{five:?}");
    assert_eq!(five[6], five[0], "{five:?}");
    // Itti's single tag cycles between two places.
    let one = visit(1, 6);
    assert_eq!((one[0], one[1]), (one[2], one[3]), "{one:?}");
}

#[test]
fn short_saccades_are_preferred() {
    // A flat map: only the amplitude prior, the inhibition and the centre bias shape the path.
    let map = SaliencyMap::try_from_values(vec![1.0; 40 * 30], 40, 30, 4).unwrap();
    let median_amplitude = |scale: f32| -> f32 {
        let config =
            PlannerConfig { amplitude_scale_deg: scale, centre_bias_sigma_deg: 0.0, ..PlannerConfig::default() };
        let mut planner = FixationPlanner::new(config);
        let deg = Vec2::new(config.frame_width_deg, config.frame_width_deg * 0.75);
        let path: Vec<Vec2> = (0..400).map(|k| planner.next_fixation(&map, k as f64 * 0.3).position_norm).collect();
        let mut a: Vec<f32> = path.windows(2).map(|p| ((p[1] - p[0]) * deg).length()).collect();
        a.sort_by(f32::total_cmp);
        a[a.len() / 2]
    };
    let (with, without) = (median_amplitude(3.0), median_amplitude(0.0));
    // Drawn with priority^3, the prior is exp(-3 A / 3) over the ring area 2 pi A dA: gamma of shape 2 and
    // scale 1 degree, median 1.7; the inhibition of the place just left (sigma 2 degrees) removes most of
    // what lies within 2 to 3 degrees, which leaves a median of 3 to 5.
    assert!((3.0..=5.0).contains(&with), "median {with} degrees with the prior");
    assert!(without > 1.5 * with, "median {without} degrees without the prior, {with} with");
}

#[test]
fn the_map_fades_to_zero_at_the_border() {
    // A red disc on the left edge and one in the middle: the edge one is faded out, the middle one not.
    let (w, h) = (320, 240);
    let edge = Vec2::new(6.0, 120.0);
    let middle = Vec2::new(200.0, 120.0);
    let px = frame(w, h, &[(edge, 14.0, [220, 30, 30]), (middle, 14.0, [220, 30, 30])], &[]);
    let mut engine = SaliencyEngine::new(w, h, SaliencyConfig::STILL).unwrap();
    let faded = engine.process(&px, PixelFormat::Rgb8).unwrap().clone();
    engine.set_border_frac(0.0);
    let plain = engine.process(&px, PixelFormat::Rgb8).unwrap().clone();
    let at = |m: &SaliencyMap, p: Vec2| m.sample_norm(p / Vec2::new(w as f32, h as f32));
    // Without the fade the edge disc stands out as much as the middle one (within a factor of 2).
    assert!(at(&plain, edge) > 0.5 * at(&plain, middle), "{} {}", at(&plain, edge), at(&plain, middle));
    // With it the first column of cells (centres 8 px in, 0.025 of the width) keeps the smoothstep at a
    // quarter of the fade's width, 0.16.
    assert!(at(&faded, edge) < 0.2 * at(&faded, middle), "{} {}", at(&faded, edge), at(&faded, middle));
    let row = faded.height() / 2;
    assert!(faded.values()[row * faded.width()] < 0.17 * faded.values().iter().copied().fold(0.0, f32::max));
    // The winner is the middle disc (within its radius plus a cell).
    assert!(argmax_px(&faded).distance(middle) < 30.0, "winner at {}", argmax_px(&faded));
}

#[test]
fn a_moving_salient_target_is_followed() {
    let (w, h) = (256, 192);
    let disc = |k: usize| Vec2::new(40.0 + 4.0 * k as f32, 96.0);
    let track = |follow: bool| -> f32 {
        let mut engine = SaliencyEngine::new(w, h, SaliencyConfig::VIDEO).unwrap();
        let mut target = SaliencyTarget::new(PlannerConfig { seed: 3, ..PlannerConfig::default() }, follow);
        let mut errors = Vec::new();
        for k in 0..40 {
            let px = frame(w, h, &[(disc(k), 12.0, [240, 240, 240])], &[]);
            let map = engine.process(&px, PixelFormat::Rgb8).unwrap();
            let p = target.update(map, k as f64 / 30.0) * Vec2::new(w as f32, h as f32);
            if k >= 5 {
                errors.push(p.distance(disc(k)));
            }
        }
        errors.iter().sum::<f32>() / errors.len() as f32
    };
    let (followed, jumped) = (track(true), track(false));
    // The disc moves 4 px (0.7 degrees) a frame, 20 deg/s at 30 fps, within pursuit's reach. Followed, the
    // target stays on it (within its radius plus a cell); picked anew only every dwell, it falls behind.
    assert!(followed < 12.0 + 16.0, "mean error {followed} px following");
    assert!(followed < 0.6 * jumped, "mean error {followed} px following, {jumped} px without");
}

#[test]
fn an_empty_map_gives_the_centre() {
    let map = SaliencyMap::try_from_values(vec![0.0; 12], 4, 3, 4).unwrap();
    let f = FixationPlanner::new(PlannerConfig::default()).next_fixation(&map, 0.0);
    assert_eq!(f.position_norm, Vec2::splat(0.5));
    assert_eq!(f.relative_saliency, 0.0);
}

#[test]
fn the_winner_is_refined_between_cells() {
    // Two equal neighbouring cells: the parabola puts the peak half-way between them.
    let mut values = vec![0.0; 5 * 3];
    values[5 + 1] = 1.0;
    values[5 + 2] = 1.0;
    let map = SaliencyMap::try_from_values(values, 5, 3, 4).unwrap();
    let f = FixationPlanner::new(PlannerConfig::winner_take_all()).next_fixation(&map, 0.0);
    let cell = map.norm_to_cell(f.position_norm);
    // 1e-5: cell arithmetic in f32.
    assert!((cell.x - 1.5).abs() < 1e-5 && (cell.y - 1.0).abs() < 1e-5, "{cell}");
}

#[test]
fn bad_sizes_are_errors_with_a_hint() {
    let check = |r: Result<SaliencyEngine, SaliencyError>, kind: SaliencyErrorKind, needle: &str| {
        let e = r.unwrap_err();
        assert_eq!(e.kind(), kind);
        assert!(e.message().contains(needle) && e.message().contains("hint:"), "{}", e.message());
        assert!(!e.message().ends_with('.'));
    };
    check(SaliencyEngine::new(31, 100, SaliencyConfig::STILL), SaliencyErrorKind::FrameTooSmall, "31 x 100");
    check(SaliencyEngine::new(100, 9000, SaliencyConfig::STILL), SaliencyErrorKind::FrameTooLarge, "9000");
    let mut engine = SaliencyEngine::new(64, 48, SaliencyConfig::STILL).unwrap();
    let e = engine.process(&[0; 100], PixelFormat::Rgba8).unwrap_err();
    assert_eq!(e.kind(), SaliencyErrorKind::BufferLength);
    assert!(e.message().contains("12288"), "{}", e.message());
    assert_eq!(MapView::new(&[0.0; 5], 2, 2).unwrap_err().kind(), SaliencyErrorKind::BufferLength);
}

#[test]
fn small_frames_clamp_the_surround_to_the_last_level() {
    // 40 x 32: levels 0..=5 (32 >> 5 = 1), so s = 7 and 8 read level 5; the map is 2 x 2 and finite.
    let px = frame(40, 32, &[(Vec2::new(10.0, 10.0), 5.0, [200, 30, 30])], &[]);
    let mut engine = SaliencyEngine::new(40, 32, SaliencyConfig::VIDEO).unwrap();
    assert_eq!(engine.n_levels(), 6);
    for _ in 0..2 {
        let map = engine.process(&px, PixelFormat::Rgb8).unwrap();
        assert_eq!((map.width(), map.height()), (2, 2));
        assert!(map.values().iter().all(|v| v.is_finite() && *v >= 0.0));
    }
    assert_eq!(SaliencyEngine::new(360, 288, SaliencyConfig::STILL).unwrap().n_levels(), 9);
}
