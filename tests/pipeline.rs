//! The whole offline pipeline on the default subject: virtual actor -> capture set -> fit -> model document
//! -> reference evaluator, checked against the bounds stated in README.md ("Model quality").

use std::sync::OnceLock;

use gazeskin_pipeline::capture::actor::{ActorConfig, VirtualActor};
use gazeskin_pipeline::capture::{decode_capture, encode_capture, encode_capture_json};
use gazeskin_pipeline::fit::{FitConfig, fit};
use gazeskin_shared::{Gaze, SubjectModel, decode_model, encode_model};

/// The default subject (seed 1) fitted once for all tests of this module.
fn default_subject() -> &'static (gazeskin_pipeline::capture::CaptureSet, SubjectModel) {
    static CELL: OnceLock<(gazeskin_pipeline::capture::CaptureSet, SubjectModel)> = OnceLock::new();
    CELL.get_or_init(|| {
        let capture = VirtualActor::new(ActorConfig::default()).expect("default settings are valid").capture();
        let model = fit(&capture, &FitConfig::default()).expect("the default subject fits");
        (capture, model)
    })
}

#[test]
fn held_out_error_stays_under_the_stated_bound() {
    let (_, model) = default_subject();
    let r = &model.report;
    // Bounds and their reasons (README.md, "Model quality"): the tracking noise alone gives 0.071 mm RMS per
    // 2D point (0.05 mm per coordinate); estimating about 160 coefficients per coordinate from about 350 frames
    // adds about 0.05 mm; the rest is the linear model missing the actor's non-linear ground truth (lids on a
    // sphere, saturating skin, multiplicative closing). 0.25 mm RMS is 2.5 % of the 10 mm fissure height.
    assert!(r.reduced_path.rms_mm < 0.25, "{:?}", r.reduced_path);
    assert!(r.full_path.rms_mm < 0.25, "{:?}", r.full_path);
    // 1.5 mm max: the largest single-vertex miss, in action-unit poses far from the linear regime.
    assert!(r.reduced_path.max_mm < 1.5, "{:?}", r.reduced_path);
    // Gaze frames, the paper's core case, do better: 0.2 mm.
    let gaze = r.reduced_path_by_kind.iter().find(|k| k.kind == "Gaze").expect("gaze frames are held out");
    assert!(gaze.reduced_path.rms_mm < 0.2, "{gaze:?}");
    // And no model beats the noise floor, which would mean the held-out frames leaked into the fit.
    assert!(r.skin_motion.rms_mm > 0.07, "{:?}", r.skin_motion);
    // Eyelid control points and apertures.
    assert!(r.lid_shape.rms_mm < 0.25, "{:?}", r.lid_shape);
    assert!(r.aperture.rms_mm < 0.5, "{:?}", r.aperture);
}

#[test]
fn pca_keeps_few_components_and_the_papers_four_for_gaze_and_aperture() {
    let (_, model) = default_subject();
    let p = &model.report.pca;
    // Few: the renderer takes at most 12 (`MAX_COMPONENTS`). The default subject keeps 10 (7 before its
    // capture had winks; with 8 a wink is lost, BENCHMARKS.md "Winks").
    assert!((4..=gazeskin_shared::pose::MAX_COMPONENTS as u32).contains(&p.n_components), "{p:?}");
    assert_eq!(model.reduced.n_components(), p.n_components as usize);
    // The paper: 4 components are enough for gaze and aperture alone.
    assert!(p.gaze_aperture_only_explained_at_4 > 0.995, "{p:?}");
    assert!(p.cumulative_explained_variance[p.n_components as usize - 1] >= 0.995);
}

#[test]
fn reduced_path_reproduces_the_full_model_within_its_reported_error() {
    let (capture, model) = default_subject();
    let full = model.full_evaluator().expect("fitted models carry the full part");
    let reduced = model.reduced_evaluator();
    let scale = model.camera.mm_per_u_at(glam::Vec3::ZERO) as f64;
    let (mut sum_sq, mut n) = (0.0f64, 0usize);
    for frame in &capture.frames {
        let g = Gaze::try_from_slice(&frame.g).expect("16 entries");
        let a = full.positions(&g);
        let b = reduced.positions(&g);
        for (p, q) in a.chunks_exact(2).zip(b.chunks_exact(2)) {
            sum_sq += ((p[0] - q[0]) as f64).powi(2) + ((p[1] - q[1]) as f64).powi(2);
            n += 1;
        }
    }
    let rms = (sum_sq / n as f64).sqrt() * scale;
    let reported = model.report.pca.truncation_rms_mm as f64;
    // The reported truncation error is computed from the same frames' covariance; the two agree up to the
    // camera scale varying over the face (about 3 %) and f32 rounding: 10 % either way.
    assert!((rms - reported).abs() < 0.1 * reported + 1e-4, "measured {rms} mm, reported {reported} mm");
}

#[test]
fn documents_round_trip_and_the_client_download_evaluates_the_same() {
    let (capture, model) = default_subject();
    let decoded = decode_model(&encode_model(model).unwrap()).unwrap();
    assert_eq!(&decoded, model);
    let reduced_doc = encode_model(&model.to_reduced()).unwrap();
    let client = decode_model(&reduced_doc).unwrap();
    assert!(client.full.is_none());
    let g = Gaze::try_from_slice(&capture.frames[17].g).unwrap();
    assert_eq!(client.reduced_evaluator().positions(&g), model.reduced_evaluator().positions(&g));
    // The paper's whole download overhead was 1.6 MB; the reduced model is far below the 0.5 MB target.
    assert!(reduced_doc.len() < 200_000, "{} bytes", reduced_doc.len());
    // The capture set round-trips through both of its encodings.
    assert_eq!(&decode_capture(&encode_capture(capture).unwrap()).unwrap(), capture);
    let json = encode_capture_json(capture).unwrap();
    assert_eq!(decode_capture(&json).unwrap().frames.len(), capture.frames.len());
}

/// The built-in face's client form (target format version 2: 16-bit columns, no B, only the moving vertices'
/// model arrays) poses within 0.01 mm of its full f32 document, and is what moves the download.
#[test]
fn the_faces_client_form_poses_within_a_hundredth_of_a_millimetre_of_its_full_document() {
    use gazeskin_pipeline::character::ict::{FaceConfig, ict_face};
    use gazeskin_pipeline::progress::Progress;
    use gazeskin_pipeline::transfer::{TransferConfig, TransferRequest, transfer};
    use gazeskin_shared::Eye;
    use gazeskin_shared::target::{client_form_error_mm, encode_client_target, encode_target};
    let (_, model) = default_subject();
    let face = ict_face(&FaceConfig { albedo_size: 256, seed: 1 }).expect("the face builds");
    let request = TransferRequest {
        subject: model,
        subject_id: "default",
        name: "face",
        mesh: &face.mesh,
        landmarks: Some(&face.landmarks),
        config: &TransferConfig::default(),
    };
    let out = transfer(&request, &mut Progress::silent()).expect("the face transfers");
    // The skull maps cut to the moving skin's reach and sized by the lift error bound.
    let sizing = &out.skull_maps;
    eprintln!("face: skull maps {sizing:?}");
    for t in &out.textures {
        eprintln!("face: {} {}x{} {} bytes", t.info.kind.file_name(), t.info.width, t.info.height, t.png.len());
    }
    assert!(sizing.lift_error_mm <= gazeskin_pipeline::transfer::LIFT_ERROR_BOUND_MM, "{sizing:?}");
    // The sweep from primary gaze with 5 mm apertures, every action unit at full strength too.
    let mut rest = Gaze::ZERO;
    for eye in Eye::BOTH {
        rest.set_apertures_mm(eye, 5.0, 5.0);
    }
    let mut gazes = gazeskin_shared::synthetic::gaze_sweep(&rest);
    let mut all_aus = rest;
    for a in gazeskin_shared::ActionUnit::ALL {
        all_aus.set_au(a, 1.0);
    }
    gazes.push(all_aus);
    // 0.01 mm: the bound the format's documentation states for the client form.
    let err = client_form_error_mm(&out.target, &out.pose_maps, &gazes).unwrap();
    assert!(err < 0.01, "the client form poses {err} mm from the full document");
    let brotli = |b: &[u8]| {
        let mut out = Vec::new();
        let params = brotli::enc::BrotliEncoderParams { quality: 9, ..Default::default() };
        brotli::BrotliCompress(&mut std::io::Cursor::new(b), &mut out, &params).unwrap();
        out.len()
    };
    let (full, client) = (encode_target(&out.target).unwrap(), encode_client_target(&out.target).unwrap());
    let (full_br, client_br) = (brotli(&full), brotli(&client));
    // The client form's mesh part: the same target with every vertex still (no model arrays, lashes, margins
    // or extrapolation).
    let mut stilled = out.target.clone();
    stilled.roles.fill(gazeskin_shared::target::VertexRole::Still as u8);
    stilled.extrapolation = gazeskin_shared::target::Extrapolation::empty(out.target.extrapolation.n_neighbors);
    stilled.lashes = Default::default();
    stilled.lid_margins = Default::default();
    let mesh_br = brotli(&encode_client_target(&stilled).unwrap());
    eprintln!("face: client form by part (brotli q9): mesh and framing {mesh_br}, model {}", client_br - mesh_br);
    eprintln!(
        "face: full document {} bytes (brotli q9 {full_br}), client form {} bytes (brotli q9 {client_br}); \
         largest posed difference {err:.5} mm",
        full.len(),
        client.len()
    );
    assert!(client_br < full_br / 2, "{client_br} vs {full_br}");
}
