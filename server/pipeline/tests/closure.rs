//! The default subject's lids close: at closing factor 0 (and AU43) the fitted margins of its skin meet along
//! the whole fissure, on the full and on the reduced path, as they do in the virtual actor's ground truth, at
//! every gaze and fixation distance of the closed poses.

use std::sync::OnceLock;

use gazeskin_pipeline::capture::actor::{ActorConfig, ActorState, VirtualActor};
use gazeskin_pipeline::fit::closure::{ClosedPose, closed_poses, fissures, max_gap_mm};
use gazeskin_pipeline::fit::{FitConfig, fit};
use gazeskin_shared::SubjectModel;
use gazeskin_shared::gaze::{ActionUnit, Eye, Gaze};

fn subject() -> &'static (VirtualActor, SubjectModel) {
    static CELL: OnceLock<(VirtualActor, SubjectModel)> = OnceLock::new();
    CELL.get_or_init(|| {
        let actor = VirtualActor::new(ActorConfig::default()).unwrap();
        let model = fit(&actor.capture(), &FitConfig::default()).unwrap();
        (actor, model)
    })
}

/// The actor's state for a closed pose: the same fixation, closing 0 or AU43.
fn actor_state(actor: &VirtualActor, pose: &ClosedPose) -> ActorState {
    let mut s = ActorState { gaze: actor.fixate(pose.fixation_mm), closing: [0.0; 2], ..ActorState::REST };
    if pose.by_au43 {
        s.closing = [1.0; 2];
        s.aus[ActionUnit::EyesClosed.idx()] = 1.0;
    }
    s
}

/// The largest gap over both eyes in positions `u`.
fn gap(model: &SubjectModel, u: &[f32]) -> f32 {
    let fissures = fissures(model).expect("the default subject's skin has a fissure loop around each eye");
    Eye::BOTH
        .iter()
        .map(|&eye| {
            let scale = model.camera.mm_per_u_at(glam::Vec3::from(model.eyes[eye.idx()].center_mm));
            max_gap_mm(&fissures[eye.idx()], u, scale)
        })
        .fold(f32::NEG_INFINITY, f32::max)
}

#[test]
fn fitted_lid_margins_meet_at_closure_along_the_whole_fissure() {
    let (actor, model) = subject();
    let full = model.full_evaluator().unwrap();
    let reduced = model.reduced_evaluator();
    for pose in closed_poses() {
        let g = pose.gaze(model);
        let truth: Vec<f32> = actor
            .truth(&actor_state(actor, &pose))
            .skin_mm
            .iter()
            .flat_map(|&x| model.camera.project(x).0.to_array())
            .collect();
        // The measure itself: the actor's closed lids meet (they press together; AU43 leaves 0.24 mm).
        assert!(gap(model, &truth) < 0.3, "{}: truth {}", pose.name, gap(model, &truth));
        // 0.2 mm on the reduced path (what the client draws): under a pixel of a close-up, and what a linear
        // model of a multiplicative closing leaves at 20 degrees of gaze; it was 2 to 4.6 mm before the
        // per-eye lid model and the weighted closed frames (BENCHMARKS.md, "Lid closure").
        assert!(
            gap(model, &reduced.positions(&g)) < 0.2,
            "{}: reduced {}",
            pose.name,
            gap(model, &reduced.positions(&g))
        );
        assert!(gap(model, &full.positions(&g)) < 0.45, "{}: full {}", pose.name, gap(model, &full.positions(&g)));
    }
    let closure = &model.report.closure;
    assert!(closure.reduced_max_gap_mm.is_some_and(|g| g < 0.2), "{closure:?}");
}

#[test]
fn the_gap_figure_sees_open_lids() {
    let (_, model) = subject();
    // The same figure on open eyes at rest: the fissure's height, about 10 mm.
    let mut g = Gaze::ZERO;
    model.aperture.apply(&mut g, [1.0, 1.0]);
    let open = gap(model, &model.reduced_evaluator().positions(&g));
    assert!((7.0..14.0).contains(&open), "open fissure {open} mm");
    // Half closed: about half of it.
    model.aperture.apply(&mut g, [0.5, 0.5]);
    let half = gap(model, &model.reduced_evaluator().positions(&g));
    assert!(half > 0.3 * open && half < 0.7 * open, "half closed {half} of {open} mm");
}
