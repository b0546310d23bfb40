//! Winks: one eye shut and the other open, on the default subject (full and reduced path), on the `face` target
//! (the ICT-FaceKit face bound to it as the server binds it) and through the Live Link importer
//! (`EyeBlinkLeft` 1, `EyeBlinkRight` 0). The shut eye's margins meet as a blink's do, and the open eye keeps
//! its open fissure.
//!
//! `cargo test --release -p gazeskin-pipeline --test pipeline -- --nocapture wink` prints the figures.

use std::sync::OnceLock;

use gazeskin_pipeline::capture::actor::{ActorConfig, VirtualActor};
use gazeskin_pipeline::character::ict::{FaceConfig, ict_face};
use gazeskin_pipeline::fit::closure::{ClosedPose, Fissure, closed_poses, fissures, max_gap_mm};
use gazeskin_pipeline::fit::{FitConfig, fit};
use gazeskin_pipeline::progress::Progress;
use gazeskin_pipeline::transfer::{TransferConfig, TransferRequest, transfer};
use gazeskin_shared::anim::arkit::{LiveLinkOptions, parse_live_link_csv};
use gazeskin_shared::gaze::{Eye, Gaze};
use gazeskin_shared::target::TargetModel;
use gazeskin_shared::{ReducedEvaluator, SubjectModel};
use glam::Vec3;

fn subject() -> &'static SubjectModel {
    static CELL: OnceLock<SubjectModel> = OnceLock::new();
    CELL.get_or_init(|| {
        let t = std::time::Instant::now();
        let model = fit(&VirtualActor::new(ActorConfig::default()).unwrap().capture(), &FitConfig::default()).unwrap();
        eprintln!(
            "default subject: {} components, fitted in {:.2} s",
            model.reduced.n_components(),
            t.elapsed().as_secs_f32()
        );
        model
    })
}

/// The `face` target: the ICT-FaceKit face with its corner landmarks, bound to the default subject.
fn face() -> &'static TargetModel {
    static CELL: OnceLock<TargetModel> = OnceLock::new();
    CELL.get_or_init(|| {
        // The albedo's size does not change the mesh; 256 texels a side keeps the test quick, and so do the
        // baked maps' (the lid gaps below are measured in u, before any map is sampled).
        let face = ict_face(&FaceConfig { albedo_size: 256, seed: 1 }).unwrap();
        let mut config = TransferConfig::default();
        config.bake.resolution = 256;
        let request = TransferRequest {
            subject: subject(),
            subject_id: "default",
            name: "face",
            mesh: &face.mesh,
            landmarks: Some(&face.landmarks),
            config: &config,
        };
        transfer(&request, &mut Progress::silent()).unwrap().target
    })
}

/// Where a model's lid gaps are measured: each eye's fissure and mm per unit of u at its globe.
struct Lids {
    fissures: [Fissure; 2],
    mm_per_u: [f32; 2],
}

impl Lids {
    fn of_subject(model: &SubjectModel) -> Lids {
        let fissures = fissures(model).expect("the default subject's skin has a fissure loop around each eye");
        let mm_per_u = Eye::BOTH.map(|e| model.camera.mm_per_u_at(Vec3::from(model.eyes[e.idx()].center_mm)));
        Lids { fissures, mm_per_u }
    }

    fn of_target(target: &TargetModel) -> Lids {
        let lists = &target.lid_margins.lids;
        assert!(lists.iter().all(|l| l.len() >= 4), "the face's lid margins are known");
        let fissures =
            Eye::BOTH.map(|e| Fissure { upper: lists[2 * e.idx()].clone(), lower: lists[2 * e.idx() + 1].clone() });
        let mm_per_u = Eye::BOTH.map(|e| target.camera.mm_per_u_at(Vec3::from(target.eyes[e.idx()].center_mm)));
        Lids { fissures, mm_per_u }
    }

    /// Each eye's largest lid gap (mm) in positions `u`, left first.
    fn gaps(&self, u: &[f32]) -> [f32; 2] {
        Eye::BOTH.map(|e| max_gap_mm(&self.fissures[e.idx()], u, self.mm_per_u[e.idx()]))
    }
}

/// The gaze of `pose`'s fixation with closing factors `closing` (left, right).
fn gaze(model: &SubjectModel, pose: &ClosedPose, closing: [f32; 2]) -> Gaze {
    let mut g = pose.open_gaze(model);
    model.aperture.apply(&mut g, closing);
    g
}

/// Closing factors of a wink of `shut`.
fn wink(shut: Eye) -> [f32; 2] {
    if shut == Eye::Left { [0.0, 1.0] } else { [1.0, 0.0] }
}

/// The closed poses that fixate with closing factor 0 (AU43 closes both eyes by definition).
fn fixations() -> Vec<ClosedPose> {
    closed_poses().into_iter().filter(|p| !p.by_au43).collect()
}

/// Per eye: the gap open, the gap in a blink (both shut), in a wink of that eye and while the other one winks.
#[derive(Debug)]
struct WinkGaps {
    open: [f32; 2],
    blink: [f32; 2],
    shut: [f32; 2],
    other_shut: [f32; 2],
}

fn wink_gaps(lids: &Lids, pose_u: impl Fn([f32; 2]) -> Vec<f32>) -> WinkGaps {
    let open = lids.gaps(&pose_u([1.0, 1.0]));
    let blink = lids.gaps(&pose_u([0.0, 0.0]));
    let (left, right) = (lids.gaps(&pose_u(wink(Eye::Left))), lids.gaps(&pose_u(wink(Eye::Right))));
    WinkGaps { open, blink, shut: [left[0], right[1]], other_shut: [right[0], left[1]] }
}

/// The shut eye's lids meet as in a blink (within `shut_mm` of the blink's gap, or under `closed_mm`), and the
/// open eye keeps its open fissure within `open_mm`.
fn check(what: &str, w: &WinkGaps, (shut_mm, closed_mm, open_mm): (f32, f32, f32)) {
    eprintln!(
        "{what}: open {:.2} / {:.2}, blink {:.2} / {:.2}, wink shut {:.2} / {:.2}, wink open {:.2} / {:.2} mm",
        w.open[0], w.open[1], w.blink[0], w.blink[1], w.shut[0], w.shut[1], w.other_shut[0], w.other_shut[1]
    );
    for e in 0..2 {
        assert!(w.shut[e] <= (w.blink[e] + shut_mm).max(closed_mm), "{what}, eye {e}: shut {w:?}");
        assert!((w.other_shut[e] - w.open[e]).abs() <= open_mm, "{what}, eye {e}: open {w:?}");
    }
}

#[test]
fn a_wink_shuts_one_eye_of_the_subject_and_leaves_the_other_open() {
    let model = subject();
    let lids = Lids::of_subject(model);
    let reduced = model.reduced_evaluator();
    let full = model.full_evaluator().unwrap();
    for pose in fixations() {
        // The reduced path (what the client draws): the shut eye as a blink's within 0.05 mm (a blink leaves
        // under 0.2 mm, `closure.rs`), the open eye within 0.3 mm of its 10 mm fissure (3 %).
        let w = wink_gaps(&lids, |c| reduced.positions(&gaze(model, &pose, c)));
        check(&format!("subject, reduced, {}", pose.name), &w, (0.05, 0.2, 0.3));
        let w = wink_gaps(&lids, |c| full.positions(&gaze(model, &pose, c)));
        check(&format!("subject, full, {}", pose.name), &w, (0.05, 0.45, 0.3));
    }
}

#[test]
fn a_wink_shuts_one_eye_of_the_face_and_leaves_the_other_open() {
    let (model, target) = (subject(), face());
    let lids = Lids::of_target(target);
    let reduced = ReducedEvaluator::new(&target.reduced);
    for pose in fixations() {
        // The face's blink leaves under 0.5 mm (`transfer.rs`); a wink's shut eye as much, the open eye within
        // 0.3 mm of its opening.
        let w = wink_gaps(&lids, |c| reduced.positions(&gaze(model, &pose, c)));
        check(&format!("face, {}", pose.name), &w, (0.05, 0.5, 0.3));
    }
}

/// A Live Link take of two frames at 60 fps with these `EyeBlink` values (left, right), eyes ahead.
fn live_link_take(blink: [f32; 2]) -> String {
    let head = "Timecode,BlendShapeCount,EyeBlinkLeft,EyeBlinkRight,LeftEyeYaw,LeftEyePitch,RightEyeYaw,RightEyePitch";
    let row = |f: u32| format!("00:00:01:{f:02}.000,2,{},{},0,0,0,0\n", blink[0], blink[1]);
    format!("{head}\n{}{}", row(0), row(1))
}

#[test]
fn a_live_link_wink_shuts_one_eye() {
    let (model, target) = (subject(), face());
    let (subject_lids, face_lids) = (Lids::of_subject(model), Lids::of_target(target));
    let (subject_path, face_path) = (model.reduced_evaluator(), ReducedEvaluator::new(&target.reduced));
    let take = |blink: [f32; 2]| {
        let rec = parse_live_link_csv(&live_link_take(blink), &LiveLinkOptions::default()).unwrap();
        rec.frame_at(0.0).to_gaze(&model.aperture)
    };
    let open = take([0.0, 0.0]);
    let (open_subject, open_face) =
        (subject_lids.gaps(&subject_path.positions(&open)), face_lids.gaps(&face_path.positions(&open)));
    let (blink_subject, blink_face) = {
        let g = take([1.0, 1.0]);
        (subject_lids.gaps(&subject_path.positions(&g)), face_lids.gaps(&face_path.positions(&g)))
    };
    for (values, shut) in [([1.0, 0.0], Eye::Left), ([0.0, 1.0], Eye::Right)] {
        let g = take(values);
        // EyeBlinkLeft is the face's own left eye (ARKit), closed at 1 (over `blink_closed_at`), open at 0.
        let (s, o) = (shut.idx(), 1 - shut.idx());
        assert!(g.upper_aperture_mm(shut).abs() + g.lower_aperture_mm(shut).abs() < 1e-6, "{g:?}");
        let other = Eye::BOTH[o];
        assert!(g.upper_aperture_mm(other) + g.lower_aperture_mm(other) > 8.0, "{g:?}");
        for (what, gaps, open, blink) in [
            ("subject", subject_lids.gaps(&subject_path.positions(&g)), open_subject, blink_subject),
            ("face", face_lids.gaps(&face_path.positions(&g)), open_face, blink_face),
        ] {
            eprintln!(
                "Live Link EyeBlinkLeft {} EyeBlinkRight {}, {what}: gaps {:.2} / {:.2} mm (open {:.2} / {:.2}, \
                 blink {:.2} / {:.2})",
                values[0], values[1], gaps[0], gaps[1], open[0], open[1], blink[0], blink[1]
            );
            // The bounds of the two tests above.
            let closed = if what == "subject" { 0.2 } else { 0.5 };
            assert!(gaps[s] <= (blink[s] + 0.05).max(closed), "{what}: shut {gaps:?}, blink {blink:?}");
            assert!((gaps[o] - open[o]).abs() <= 0.3, "{what}: open {gaps:?} against {open:?}");
        }
    }
}
