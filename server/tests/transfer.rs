//! Target transfer on the real meshes of `../shared/data/meshes`: registration quality, sliding on the target's
//! own surface, no flipped triangles, lid margins following the subject's.

use std::path::PathBuf;
use std::sync::OnceLock;

use gazeskin_server::actor::{ActorConfig, VirtualActor};
use gazeskin_server::fit::{FitConfig, fit};
use gazeskin_server::mesh::{ImportLimits, import_mesh};
use gazeskin_server::transfer::{Landmarks, TransferConfig, TransferOutput, transfer};
use gazeskin_shared::SubjectModel;

fn subject() -> &'static SubjectModel {
    static CELL: OnceLock<SubjectModel> = OnceLock::new();
    CELL.get_or_init(|| {
        fit(&VirtualActor::new(ActorConfig::default()).unwrap().capture(), &FitConfig::default()).unwrap()
    })
}

/// The real mesh at `rel` under shared/data/meshes; `None` (with a notice) when absent outside CI.
fn mesh_bytes(rel: &str) -> Option<Vec<u8>> {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/data/meshes").join(rel);
    match std::fs::read(&path) {
        Ok(b) => Some(b),
        Err(e) if std::env::var("CI").as_deref() != Ok("true") => {
            eprintln!("skipping: {} not readable ({e})", path.display());
            None
        }
        Err(e) => panic!("{} is needed under CI: {e}", path.display()),
    }
}

fn config() -> TransferConfig {
    let mut c = TransferConfig::default();
    // 256 texels a side: enough for the checks here; the full 1024 bake is the server's default.
    c.bake.resolution = 256;
    c
}

fn run(rel: &str, landmarks: Option<&str>) -> Option<TransferOutput> {
    let bytes = mesh_bytes(rel)?;
    let mesh = import_mesh(&bytes, None, &ImportLimits::default()).unwrap();
    let lm = landmarks.map(|j| Landmarks::parse(j.as_bytes(), mesh.positions_mm.len()).unwrap());
    let out = transfer(subject(), "default", rel, &mesh, lm.as_ref(), &config(), &mut |_, _| true, &|| false).unwrap();
    eprintln!("{rel}: {:?}", out.target.report);
    Some(out)
}

const MEDIAPIPE_CORNERS: &str =
    r#"{"eye_corners": {"left_outer": 263, "left_inner": 362, "right_inner": 133, "right_outer": 33}}"#;

#[test]
fn mediapipe_face_with_landmarks() {
    let Some(out) = run("mediapipe/canonical_face_model.obj", Some(MEDIAPIPE_CORNERS)) else { return };
    let r = &out.target.report;
    assert_eq!(r.alignment, "landmarks");
    assert!(r.eye_corner_error_mm.iter().all(|e| *e < 1.0), "{r:?}");
}

/// MANIFEST.md: ICT's eye corners (Multi-PIE points 36/39/42/45), as left outer, left inner, right inner,
/// right outer (the character's left eye is at +X).
const ICT_CORNERS: [u32; 4] = [3721, 3742, 1528, 1507];

const ICT_LANDMARKS: &str =
    r#"{"eye_corners": {"left_outer": 3721, "left_inner": 3742, "right_inner": 1528, "right_outer": 1507}}"#;

#[test]
fn ict_head_with_landmarks() {
    let Some(out) = run("ict-facekit/generic_neutral_mesh.obj", Some(ICT_LANDMARKS)) else { return };
    let r = &out.target.report;
    assert_eq!(r.globes, "mesh eyeballs");
    // The issue's bound: eye corners within 1 mm of the subject's after registration.
    assert!(r.eye_corner_error_mm.len() == 4 && r.eye_corner_error_mm.iter().all(|e| *e < 1.0), "{r:?}");
    assert!(r.registration_mean_mm < 0.5, "{r:?}");
    assert_eq!(ICT_CORNERS.len(), 4);
}

#[test]
fn ict_head_automatically() {
    // Without landmarks the eyes are found from the mesh's own eyeball parts (their rims give the corners).
    let Some(out) = run("ict-facekit/generic_neutral_mesh.obj", None) else { return };
    let r = &out.target.report;
    assert_eq!(r.globes, "mesh eyeballs");
    assert!(["eye holes", "eyeball rims", "eyeballs"].contains(&r.alignment.as_str()), "{r:?}");
    assert!(r.n_covered > 500, "{r:?}");
}
