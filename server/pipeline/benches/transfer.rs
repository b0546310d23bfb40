//! Benchmark of the whole target transfer (import, alignment, NICP, binding, extrapolation, baking at 1024)
//! on the real meshes, beside trimesh's `nricp_amberg` on the same registration problem when Python has it.
//!
//! Run: `cargo bench -p gazeskin-pipeline --bench transfer` (reads tests/data/meshes). For the peer:
//! `pip install "trimesh==5.2.*" scipy rtree`; the bench writes the aligned eye region, the subject's skin
//! and the landmarks under bench/out/ and runs `python3 bench/nricp_peer.py` on them.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use gazeskin_pipeline::capture::actor::{ActorConfig, VirtualActor};
use gazeskin_pipeline::fit::{FitConfig, fit};
use gazeskin_pipeline::mesh::{ImportLimits, import_mesh};
use gazeskin_pipeline::progress::Progress;
use gazeskin_pipeline::transfer::{Landmarks, TransferConfig, TransferRequest, subject_eye_corners, transfer};

fn write_obj(path: &PathBuf, positions: &[f32], triangles: &[[u32; 3]]) {
    let mut s = String::new();
    for p in positions.chunks_exact(3) {
        s.push_str(&format!("v {} {} {}\n", p[0], p[1], p[2]));
    }
    for t in triangles {
        s.push_str(&format!("f {} {} {}\n", t[0] + 1, t[1] + 1, t[2] + 1));
    }
    std::fs::write(path, s).expect("bench/out is writable");
}

fn main() {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../..");
    let data = gazeskin_test_data::path("meshes");
    let out = root.join("bench/out");
    std::fs::create_dir_all(&out).expect("bench/out");
    let subject = fit(&VirtualActor::new(ActorConfig::default()).unwrap().capture(), &FitConfig::default()).unwrap();
    let cases = [
        (
            "MediaPipe face (landmarks)",
            "mediapipe/canonical_face_model.obj",
            Some(r#"{"eye_corners": {"left_outer": 263, "left_inner": 362, "right_inner": 133, "right_outer": 33}}"#),
            [263u32, 362, 133, 33],
        ),
        (
            "ICT head (landmarks)",
            "ict-facekit/generic_neutral_mesh.obj",
            Some(
                r#"{"eye_corners": {"left_outer": 3721, "left_inner": 3742, "right_inner": 1528, "right_outer": 1507}}"#,
            ),
            [3721, 3742, 1528, 1507],
        ),
        ("ICT head (automatic)", "ict-facekit/generic_neutral_mesh.obj", None, [3721, 3742, 1528, 1507]),
    ];
    println!(
        "| mesh | vertices | registered | covered | extrapolated | median s (3 runs) | registration mean / max mm | eye-corner max mm |"
    );
    println!("| --- | --- | --- | --- | --- | --- | --- | --- |");
    let mut peer_inputs = Vec::new();
    let mut stage_splits = Vec::new();
    for (label, rel, landmarks, corners) in cases {
        let Ok(bytes) = std::fs::read(data.join(rel)) else {
            println!("| {label} | missing {rel} | | | | | | |");
            continue;
        };
        let mut times = Vec::new();
        let mut last = None;
        let mut stage_runs: Vec<Vec<(String, f64)>> = Vec::new();
        for _ in 0..3 {
            let t = Instant::now();
            let mesh = import_mesh(&bytes, None, &ImportLimits::default()).unwrap();
            let lm = landmarks.map(|j| Landmarks::parse(j.as_bytes(), mesh.positions_mm.len()).unwrap());
            // Each stage from its first progress call to its last.
            let mut marks: Vec<(String, Instant, Instant)> = vec![("import".into(), t, Instant::now())];
            let mut mark = |stage: &str, _: f32| {
                let now = Instant::now();
                match marks.last_mut() {
                    Some(m) if m.0 == stage => m.2 = now,
                    _ => marks.push((stage.to_string(), now, now)),
                }
            };
            let request = TransferRequest {
                subject: &subject,
                subject_id: "default",
                name: label,
                mesh: &mesh,
                landmarks: lm.as_ref(),
                config: &TransferConfig::default(),
            };
            let r = transfer(&request, &mut Progress::new(&mut mark, &|| false)).expect("transfer succeeds");
            times.push(t.elapsed().as_secs_f64());
            stage_runs.push(marks.iter().map(|(s, a, b)| (s.clone(), (*b - *a).as_secs_f64())).collect());
            last = Some(r);
        }
        let median_run = {
            let mut order: Vec<usize> = (0..times.len()).collect();
            order.sort_by(|&a, &b| times[a].total_cmp(&times[b]));
            order[order.len() / 2]
        };
        stage_splits.push((label, stage_runs.swap_remove(median_run)));
        times.sort_by(f64::total_cmp);
        let r = last.unwrap();
        let rep = &r.target.report;
        let corner_max = rep.eye_corner_error_mm.iter().copied().fold(0.0f32, f32::max);
        println!(
            "| {label} | {} | {} | {} | {} | {:.2} | {:.3} / {:.3} | {:.4} |",
            r.target.n_vertices(),
            rep.n_registered,
            rep.n_covered,
            rep.n_extrapolated,
            times[1],
            rep.registration_mean_mm,
            rep.registration_max_mm,
            corner_max
        );
        if landmarks.is_some() {
            // The same registration problem for the peer: the aligned mesh, the vertices our registration moved
            // as the active set, the subject's skin as the template, the corners as landmarks.
            let stem = rel.split('/').next().unwrap_or("mesh");
            let moving = out.join(format!("{stem}-aligned.obj"));
            let tris: Vec<[u32; 3]> = r.target.mesh.triangles.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
            write_obj(&moving, &r.target.mesh.positions_mm, &tris);
            let active: Vec<u32> = (0..r.target.n_vertices() as u32).filter(|&i| r.registered[i as usize]).collect();
            std::fs::write(out.join(format!("{stem}-active.json")), serde_json::to_vec(&active).unwrap()).unwrap();
            let q = subject_eye_corners(&subject).unwrap();
            let lms: Vec<[f32; 4]> = corners.iter().zip(q).map(|(&v, p)| [v as f32, p.x, p.y, p.z]).collect();
            std::fs::write(out.join(format!("{stem}-landmarks.json")), serde_json::to_vec(&lms).unwrap()).unwrap();
            peer_inputs.push((label, moving, stem.to_string(), times[1]));
        }
    }
    println!();
    println!("Stage split of each mesh's median run (s):");
    println!();
    for (label, stages) in &stage_splits {
        let cells: Vec<String> = stages.iter().map(|(s, d)| format!("{s} {d:.3}")).collect();
        println!("| {label} | {} |", cells.join(" | "));
    }
    let template = out.join("subject-skin.obj");
    let st: Vec<[u32; 3]> = subject.skin.triangles.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
    write_obj(&template, &subject.skin.rest_x_mm, &st);
    let has_trimesh = Command::new("python3").args(["-c", "import trimesh"]).output().is_ok_and(|o| o.status.success());
    println!();
    if !has_trimesh {
        println!("trimesh is not installed (pip install \"trimesh==5.2.*\" scipy rtree): peer skipped");
        return;
    }
    println!("trimesh.registration.nricp_amberg on the same problems (bench/nricp_peer.py):");
    println!();
    let mut header = true;
    for (label, moving, stem, ours) in peer_inputs {
        let mut cmd = Command::new("python3");
        cmd.arg(root.join("bench/nricp_peer.py")).arg(&moving).arg(&template);
        cmd.arg("--landmarks").arg(out.join(format!("{stem}-landmarks.json")));
        cmd.arg("--active").arg(out.join(format!("{stem}-active.json")));
        cmd.arg("--out").arg(out.join(format!("{stem}-trimesh.obj")));
        if header {
            cmd.arg("--header");
            header = false;
        }
        match cmd.output() {
            Ok(o) => {
                print!("{}", String::from_utf8_lossy(&o.stdout));
                println!("(ours, whole transfer: {ours:.2} s for {label})");
            }
            Err(e) => println!("peer failed to start: {e}"),
        }
    }
}
