//! The saliency model against real people: AUC-Judd, shuffled AUC and NSS of its maps for the two Lund 2013
//! stimuli, with fixations found by I-VT in the 500 Hz recordings (Larsson et al. 2013, Andersson et al.
//! 2017; `tests/data/gaze/lund2013`, see MANIFEST.md there).
//!
//! Each image was viewed by one person for about 10 s, so each score rests on a few dozen fixations; the
//! assertions only claim "better than chance", by a margin sized to that count.

use gazeskin_shared::saliency::{
    self, FixationPlanner, GazeSample, IvtConfig, MapView, PixelFormat, PlannerConfig, SaliencyConfig, SaliencyEngine,
    auc_judd, auc_shuffled, nss,
};
use glam::Vec2;

/// The stimulus screen: 1024 x 768 px (MANIFEST.md), the stimuli are 1024 x 768 and fill it.
const SCREEN_PX: Vec2 = Vec2::new(1024.0, 768.0);

/// A file of the Lund 2013 recordings in the repository's test data.
fn read_data(name: &str) -> Vec<u8> {
    gazeskin_test_data::read(&format!("gaze/lund2013/{name}"))
}

/// One recording: the samples (x = y = 0 marks tracking loss) and the manual labels (1 = fixation).
struct Recording {
    samples: Vec<GazeSample>,
    labels: Vec<u8>,
}

fn parse_recording(text: &str) -> Recording {
    let mut lines = text.lines().filter(|l| !l.starts_with('#'));
    let header: Vec<&str> = lines.next().expect("header").split(',').collect();
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap_or_else(|| panic!("no column {name}"));
    let (t, x, y, xd, yd, label) = (col("t_ms"), col("x_px"), col("y_px"), col("x_deg"), col("y_deg"), col("label"));
    let (mut samples, mut labels) = (Vec::new(), Vec::new());
    for line in lines {
        let f: Vec<&str> = line.split(',').collect();
        let num = |i: usize| f[i].parse::<f64>().unwrap_or_else(|e| panic!("'{}': {e}", f[i]));
        let px = Vec2::new(num(x) as f32, num(y) as f32);
        samples.push(GazeSample {
            t_s: num(t) / 1000.0,
            position_deg: Vec2::new(num(xd) as f32, num(yd) as f32),
            position_norm: px / SCREEN_PX,
            valid: px != Vec2::ZERO,
        });
        labels.push(num(label) as u8);
    }
    Recording { samples, labels }
}

struct Stimulus {
    name: &'static str,
    fixations: Vec<Vec2>,
    /// The model's map upsampled to the image's size.
    map: Vec<f32>,
    first_model_fixations: Vec<Vec2>,
}

fn load(image: &'static str, recording: &str) -> Stimulus {
    let png = read_data(image);
    let csv = read_data(recording);
    let rgb = image::load_from_memory(&png).expect("decodable PNG").to_rgb8();
    let (w, h) = (rgb.width() as usize, rgb.height() as usize);
    assert_eq!((w as f32, h as f32), (SCREEN_PX.x, SCREEN_PX.y), "{image} should fill the 1024 x 768 screen");
    let rec = parse_recording(std::str::from_utf8(&csv).expect("utf-8"));
    let fix = saliency::detect_fixations_ivt(&rec.samples, &IvtConfig::default());
    // How I-VT agrees with the human coder sample by sample (label 1 = fixation), for the record.
    let ivt = saliency::fixations::classify_ivt(&rec.samples, &IvtConfig::default());
    let agree = ivt.iter().zip(&rec.labels).filter(|(a, l)| **a == (**l == 1)).count();
    let durations: Vec<f64> = fix.iter().map(|f| f.duration_s).collect();
    println!(
        "{image}: {} samples, I-VT finds {} fixations (mean {:.0} ms), agreeing with the coder on {:.1} % of samples",
        rec.samples.len(),
        fix.len(),
        1000.0 * durations.iter().sum::<f64>() / durations.len().max(1) as f64,
        100.0 * agree as f64 / rec.samples.len() as f64
    );
    let fixations: Vec<Vec2> = fix
        .iter()
        .map(|f| f.position_norm)
        .filter(|p| (0.0..1.0).contains(&p.x) && (0.0..1.0).contains(&p.y))
        .collect();
    let mut engine = SaliencyEngine::new(w, h, SaliencyConfig::STILL).unwrap();
    let s = engine.process(rgb.as_raw(), PixelFormat::Rgb8).unwrap();
    let mut map = vec![0.0; w * h];
    s.upsample_into(w, h, &mut map).unwrap();
    let mut planner = FixationPlanner::new(PlannerConfig::default());
    let mut t_s = 0.0;
    let first_model_fixations = (0..5)
        .map(|_| {
            let f = planner.next_fixation(s, t_s);
            t_s += f.dwell_s;
            f.position_norm
        })
        .collect();
    Stimulus { name: image, fixations, map, first_model_fixations }
}

/// A centred Gaussian of sigma a quarter of each side: the centre-bias baseline every benchmark reports.
fn centre_map(w: usize, h: usize) -> Vec<f32> {
    (0..w * h)
        .map(|i| {
            let p = Vec2::new(((i % w) as f32 + 0.5) / w as f32, ((i / w) as f32 + 0.5) / h as f32) - 0.5;
            (-(p / 0.25).length_squared() / 2.0).exp()
        })
        .collect()
}

#[test]
fn saliency_predicts_human_fixations_better_than_chance() {
    let a = load("Rome1024x768.png", "UH21_img_Rome_labelled_RA.csv");
    let b = load("konijntjes1024x768.png", "TL20_img_konijntjes_labelled_RA.csv");
    let (w, h) = (SCREEN_PX.x as usize, SCREEN_PX.y as usize);
    let centre = centre_map(w, h);
    println!("| stimulus | fixations | AUC-Judd | shuffled AUC | NSS | centre AUC-Judd | centre sAUC | centre NSS |");
    println!("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |");
    let mut scores = Vec::new();
    for (s, other) in [(&a, &b), (&b, &a)] {
        let view = MapView::new(&s.map, w, h).unwrap();
        let cview = MapView::new(&centre, w, h).unwrap();
        let judd = auc_judd(view, &s.fixations).unwrap();
        let shuffled = auc_shuffled(view, &s.fixations, &other.fixations).unwrap();
        let score = nss(view, &s.fixations).unwrap();
        println!(
            "| {} | {} | {judd:.3} | {shuffled:.3} | {score:.2} | {:.3} | {:.3} | {:.2} |",
            s.name,
            s.fixations.len(),
            auc_judd(cview, &s.fixations).unwrap(),
            auc_shuffled(cview, &s.fixations, &other.fixations).unwrap(),
            nss(cview, &s.fixations).unwrap()
        );
        scores.push((s.fixations.len() as f64, judd, score));
    }
    for s in [&a, &b] {
        let px: Vec<[f32; 2]> = s.first_model_fixations.iter().map(|p| (*p * SCREEN_PX).round().to_array()).collect();
        println!("{}: the model's first 5 fixations (px): {px:?}", s.name);
    }
    for (&(n, judd, score), s) in scores.iter().zip([&a, &b]) {
        assert!(n >= 20.0, "{}: only {n} fixations; I-VT or the data changed", s.name);
        // Each image on its own only has to lean the right way: with one viewer and about 30 fixations
        // the standard error of a random map's AUC is 0.05, and the Rome viewer looked mostly at the
        // people in the crowd, which bottom-up saliency does not single out (0.55, 0.9 standard errors).
        assert!(judd > 0.5 && score > 0.0, "{}: AUC-Judd {judd:.3}, NSS {score:.2} are not above chance", s.name);
    }
    // Both images together must beat chance by two standard errors of a random map's scores: for AUC
    // sqrt(1 / (12 n)) per image (n fixations against the ~786,000 other pixels; Hanley and McNeil 1982),
    // for NSS 1 / sqrt(n) (unit-variance values averaged over n fixations), halved and added in quadrature
    // for the mean of two: 0.073 and 0.25 for 32 and 31 fixations.
    let mean = |f: fn(&(f64, f64, f64)) -> f64| scores.iter().map(f).sum::<f64>() / scores.len() as f64;
    let se = |var_one: fn(f64) -> f64| scores.iter().map(|s| var_one(s.0)).sum::<f64>().sqrt() / scores.len() as f64;
    let (judd, judd_margin) = (mean(|s| s.1), 2.0 * se(|n| 1.0 / (12.0 * n)));
    let (score, nss_margin) = (mean(|s| s.2), 2.0 * se(|n| 1.0 / n));
    println!("mean of both: AUC-Judd {judd:.3} (chance + {judd_margin:.3}), NSS {score:.2} (chance + {nss_margin:.2})");
    assert!(judd > 0.5 + judd_margin, "mean AUC-Judd {judd:.3} is within {judd_margin:.3} of chance");
    assert!(score > nss_margin, "mean NSS {score:.2} is within {nss_margin:.2} of chance");
    println!("reference: Itti-Koch on the MIT saliency benchmark, AUC-Judd about 0.75 (FACTS, recalled)");
}
