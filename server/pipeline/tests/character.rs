//! The default character (`character.rs`): the head is deterministic and a valid mesh, its eyeballs are found
//! at the actor's globes, and it transfers onto the default subject almost without error (the server's own
//! tests check that it binds the head on first start).

use std::sync::OnceLock;

use gazeskin_pipeline::capture::actor::{ActorConfig, VirtualActor};
use gazeskin_pipeline::character::{CharacterHead, HeadConfig, default_head};
use gazeskin_pipeline::fit::{FitConfig, fit};
use gazeskin_pipeline::mesh::{ImportLimits, MeshFormat, TargetMesh, detect_eyeballs, import_mesh};
use gazeskin_pipeline::progress::Progress;
use gazeskin_pipeline::transfer::{TransferConfig, TransferOutput, TransferRequest, transfer};
use gazeskin_shared::SubjectModel;
use gazeskin_shared::target::VertexRole;

fn actor() -> &'static VirtualActor {
    static CELL: OnceLock<VirtualActor> = OnceLock::new();
    CELL.get_or_init(|| VirtualActor::new(ActorConfig::default()).unwrap())
}

/// The head at the server's default settings, built once for this binary.
fn head() -> &'static CharacterHead {
    static CELL: OnceLock<CharacterHead> = OnceLock::new();
    CELL.get_or_init(|| {
        let t = std::time::Instant::now();
        let h = default_head(actor(), &HeadConfig::default()).unwrap();
        eprintln!("default head: {} vertices in {:.2} s", h.mesh.n_vertices(), t.elapsed().as_secs_f32());
        h
    })
}

/// A coarse head with a small albedo, for the checks that do not need the full resolution.
fn small_config() -> HeadConfig {
    HeadConfig { fine_spacing_mm: 2.0, medium_spacing_mm: 3.0, coarse_spacing_mm: 5.0, albedo_width: 256, seed: 1 }
}

fn subject() -> &'static SubjectModel {
    static CELL: OnceLock<SubjectModel> = OnceLock::new();
    CELL.get_or_init(|| fit(&actor().capture(), &FitConfig::default()).unwrap())
}

fn transferred() -> &'static TransferOutput {
    static CELL: OnceLock<TransferOutput> = OnceLock::new();
    CELL.get_or_init(|| {
        let mut config = TransferConfig::default();
        // 256 texels keep the test quick; the registration and the binding do not depend on the maps.
        config.bake.resolution = 256;
        let h = head();
        let out = transfer(
            &TransferRequest {
                subject: subject(),
                subject_id: "default",
                name: "default head",
                mesh: &h.mesh,
                landmarks: Some(&h.landmarks),
                config: &config,
            },
            &mut Progress::silent(),
        )
        .unwrap();
        eprintln!("default head transfer: {:?}", out.target.report);
        out
    })
}

fn as_obj(mesh: &TargetMesh) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    for p in &mesh.positions_mm {
        writeln!(s, "v {} {} {}", p.x, p.y, p.z).unwrap();
    }
    for uv in mesh.uvs.as_ref().unwrap() {
        writeln!(s, "vt {} {}", uv.x, uv.y).unwrap();
    }
    for n in &mesh.normals {
        writeln!(s, "vn {} {} {}", n.x, n.y, n.z).unwrap();
    }
    for part in &mesh.parts {
        writeln!(s, "o {}", part.name).unwrap();
        for t in mesh.part_triangles(mesh.parts.iter().position(|p| p == part).unwrap()) {
            let [a, b, c] = t.map(|v| v + 1);
            writeln!(s, "f {a}/{a}/{a} {b}/{b}/{b} {c}/{c}/{c}").unwrap();
        }
    }
    s
}

#[test]
fn the_head_is_a_valid_dense_mesh_that_imports_as_it_is() {
    let h = head();
    let m = &h.mesh;
    let n = m.n_vertices();
    // A head for a demo wants 20 to 40 thousand vertices, denser than the model's 981 in the eye region.
    assert!((20_000..=40_000).contains(&n), "{n} vertices");
    assert!(h.n_eye_region_vertices > 5 * 981, "{} eye-region vertices", h.n_eye_region_vertices);
    let uvs = m.uvs.as_ref().unwrap();
    assert_eq!((m.normals.len(), uvs.len()), (n, n));
    assert!(m.positions_mm.iter().all(|p| p.is_finite()));
    // Unit normals: normalized in f32, so within a few ulps of 1.
    assert!(m.normals.iter().all(|v| (v.length() - 1.0).abs() < 1e-4));
    assert!(uvs.iter().all(|uv| (0.0..=1.0).contains(&uv.x) && (0.0..=1.0).contains(&uv.y)));
    // No degenerate triangle: the importer's criterion (height below 1e-6 of the longest edge drops it); the
    // slimmest triangle here is far above it.
    let mut slimmest = f32::INFINITY;
    for t in &m.triangles {
        assert!(t.iter().all(|&v| (v as usize) < n) && t[0] != t[1] && t[1] != t[2] && t[0] != t[2], "{t:?}");
        let [a, b, c] = t.map(|v| m.positions_mm[v as usize]);
        let longest = (b - a).length().max((c - b).length()).max((a - c).length());
        slimmest = slimmest.min((b - a).cross(c - a).length() / (longest * longest));
    }
    assert!(slimmest > 1e-3, "slimmest triangle: height {slimmest} of its longest edge");
    // Written as OBJ and imported like an upload: the same vertices, triangles and parts come back.
    let imported = import_mesh(as_obj(m).as_bytes(), Some(MeshFormat::Obj), &ImportLimits::default()).unwrap();
    assert_eq!(imported.n_vertices(), n);
    assert_eq!(imported.triangles, m.triangles);
    let names: Vec<&str> = imported.parts.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["head", "left_eyeball", "right_eyeball"]);
    // OBJ text keeps about 7 significant digits: positions round-trip to well under a micrometre.
    let worst = imported.positions_mm.iter().zip(&m.positions_mm).map(|(a, b)| a.distance(*b)).fold(0.0, f32::max);
    assert!(worst < 1e-3, "{worst}");
    // The albedo is an 8-bit RGB JPEG of the advertised size.
    let img = image::load_from_memory_with_format(&h.albedo_jpeg, image::ImageFormat::Jpeg).unwrap();
    assert_eq!((img.width(), img.height()), (h.albedo_info.width, h.albedo_info.height));
    assert_eq!(img.color(), image::ColorType::Rgb8);
}

#[test]
fn the_head_is_deterministic() {
    let a = default_head(actor(), &small_config()).unwrap();
    let b = default_head(actor(), &small_config()).unwrap();
    assert_eq!(a.mesh, b.mesh);
    assert_eq!(a.eye_corner_vertices, b.eye_corner_vertices);
    assert_eq!(a.albedo_jpeg, b.albedo_jpeg);
    let other = default_head(actor(), &HeadConfig { seed: 2, ..small_config() }).unwrap();
    assert_eq!(other.mesh, a.mesh, "the seed only changes the texture");
    assert_ne!(other.albedo_jpeg, a.albedo_jpeg);
}

#[test]
fn eyeballs_are_detected_at_the_actor_globes() {
    let m = &head().mesh;
    let found = detect_eyeballs(m).expect("two eyeballs");
    for (fit, eye) in found.iter().zip(actor().eye_geometry()) {
        assert_eq!(m.parts[fit.part].name, if eye.center_mm[0] > 0.0 { "left_eyeball" } else { "right_eyeball" });
        let centre = glam::Vec3::from_array(eye.center_mm);
        // The sphere fit sees the corneal bulge (up to 1.1 mm over the 7 % of the vertices on the cornea), which
        // pulls its centre forward by about 0.08 mm and its radius up by about 0.03 mm (a least-squares fit of
        // the same vertex layout in numpy gives 0.075 and 0.026); 0.15 and 0.1 leave room for rounding.
        assert!(fit.center_mm.distance(centre) < 0.15, "{fit:?} vs {centre}");
        assert!((fit.radius_mm - eye.globe.sclera_radius_mm).abs() < 0.1, "{fit:?}");
    }
}

#[test]
fn transfer_onto_the_default_subject_is_nearly_exact_in_the_eye_region() {
    let out = transferred();
    let r = &out.target.report;
    assert_eq!(r.alignment, "landmarks");
    assert_eq!(r.globes, "mesh eyeballs");
    // The bound for eye corners is 1 mm; the head's corners are the actor's canthi themselves, so the
    // only error left is the subject's fitted corner snapping to its own skin vertex: a hundredth of that.
    assert_eq!(r.eye_corner_error_mm.len(), 4);
    assert!(r.eye_corner_error_mm.iter().all(|e| *e < 0.05), "{r:?}");
    // The eye region is the actor's smooth skin and the subject's skin its 2.9 mm triangulation: the chord
    // error of that triangulation (at most about 0.1 mm over the lids, the most curved skin) bounds what the
    // registration leaves; "well under 0.1 mm" is the aim.
    assert!(r.registration_mean_mm < 0.03, "{r:?}");
    assert!(r.registration_max_mm < 0.5, "{r:?}");
    // Most fine eye-region vertices land on the subject's skin (the rest sit on its border or beyond).
    assert!(r.n_covered as usize > head().n_eye_region_vertices / 2, "{r:?}");
    assert!(r.n_extrapolated > 0, "{r:?}");
    // Alignment by the canthi is the identity up to rounding: the head is built in the actor's frame.
    let m = glam::Mat4::from_cols_array(&out.target.mesh.file_to_head);
    let probe = glam::Vec3::new(31.75, 0.0, 0.0);
    assert!(m.transform_point3(probe).distance(probe) < 0.05, "{m}");
    // Each eyeball part rotates with its globe.
    let t = &out.target;
    for (k, part) in head().mesh.parts.iter().enumerate().skip(1) {
        let role = if k == 1 { VertexRole::LeftGlobe } else { VertexRole::RightGlobe } as u8;
        let range = part.first_vertex as usize..(part.first_vertex + part.n_vertices) as usize;
        assert!(t.roles[range].iter().all(|r| *r == role), "{}", part.name);
    }
}

#[test]
fn the_default_heads_lids_stay_on_the_face_when_they_close() {
    // The map over each fissure spans it from the margins. When the inside of the back of the head, seen
    // through the eye openings, was baked into it, closing lids went 170 mm back.
    let travel = crate::transfer::largest_lifted_travel(transferred());
    eprintln!("default head: largest lifted travel {travel:.2} mm");
    assert!(travel < 12.0, "a vertex travels {travel} mm from rest");
}

#[test]
fn the_target_lists_its_lid_margins_inner_corner_first_for_the_lashes() {
    let target = &transferred().target;
    for (lid, list) in target.lid_margins.lids.iter().enumerate() {
        assert!(list.len() >= 10, "lid {lid}: {} margin vertices", list.len());
        assert!(list.iter().all(|&v| target.roles[v as usize] == VertexRole::Covered as u8), "lid {lid}");
        let x = |v: u32| target.mesh.positions_mm[3 * v as usize].abs();
        assert!(list.windows(2).all(|w| x(w[0]) <= x(w[1])), "lid {lid} is not ordered from the inner corner");
    }
    // Lashes grow on all four lids of the pose inputs the client builds.
    let mesh = gazeskin_shared::pose::PoseMesh::new(target, &transferred().pose_maps).unwrap();
    let grown = mesh.lash_triangles.len() / 3;
    let columns: usize = target.lid_margins.lids.iter().enumerate().map(|(l, m)| (m.len() - 1) * (2 - l % 2)).sum();
    assert_eq!(grown, columns * gazeskin_shared::lashes::CARD_ROWS as usize * 2, "lash triangles");
}

#[test]
fn the_closure_figures_tell_closing_lids_from_still_ones() {
    let out = transferred();
    let r = &out.target.report;
    // The default head's lids close over its globes: nothing of them stays visible, the margins meet.
    assert_eq!(r.closure_visible_globe_fraction.len(), 2, "{r:?}");
    assert!(r.closure_visible_globe_fraction.iter().all(|&f| f < 0.01), "{r:?}");
    assert!(r.closure_lid_gap_mm.is_some_and(|g| g < 0.1), "{r:?}");
    // The same target with its skin motion taken away: the figures must see lids that do not move.
    let mut still = out.target.clone();
    still.reduced.u.data.iter_mut().for_each(|x| *x = 0.0);
    still.reduced.u0 = still.rest_u.clone();
    let margins = head().landmarks.lid_margins.as_ref();
    let bound: Vec<bool> = (0..still.n_vertices() as u32).map(|v| r.lid_margin_vertices.contains(&v)).collect();
    let f = gazeskin_pipeline::transfer::closure_figures(&still, &out.pose_maps, subject(), (margins, &bound)).unwrap();
    assert!(f.visible_globe_fraction.iter().all(|&x| x > 0.9), "{f:?}");
    assert!(f.lid_gap_mm.is_some_and(|g| g > 5.0), "{f:?}");
}

#[test]
fn a_head_with_its_eyes_closed_is_refused_before_a_job() {
    use gazeskin_pipeline::transfer::{TransferErrorKind, check_alignable};
    let h = head();
    assert_eq!(check_alignable(&h.mesh, Some(&h.landmarks)), Ok(()));
    // The same head with each fissure shut by a dome of skin over the eyeball (a scan of closed eyes).
    let mut shut: TargetMesh = h.mesh.clone();
    let margins = h.landmarks.lid_margins.as_ref().unwrap();
    let c = h.eye_corner_vertices; // left outer, left inner, right inner, right outer
    let rings = [
        [vec![c[1]], margins.left_upper.clone(), vec![c[0]], margins.left_lower.clone()].concat(),
        [vec![c[2]], margins.right_upper.clone(), vec![c[3]], margins.right_lower.clone()].concat(),
    ];
    for ring in &rings {
        let centre = ring.iter().map(|&v| shut.positions_mm[v as usize]).sum::<glam::Vec3>() / ring.len() as f32;
        let front = ring.iter().map(|&v| shut.positions_mm[v as usize].z).fold(f32::NEG_INFINITY, f32::max);
        let apex = shut.positions_mm.len() as u32;
        // A steep cone, in front of the globe out to the corners (the cornea stands 2 to 3 mm out of the margins).
        shut.positions_mm.push(glam::Vec3::new(centre.x, centre.y, front + 25.0));
        shut.normals.push(glam::Vec3::Z);
        if let Some(uv) = shut.uvs.as_mut() {
            uv.push(glam::Vec2::ZERO);
        }
        for k in 0..ring.len() {
            shut.triangles.push([ring[k], ring[(k + 1) % ring.len()], apex]);
        }
    }
    // The new triangles join the head's part (they follow its triangles; the eyeballs come after it).
    let n_new = rings.iter().map(Vec::len).sum::<usize>();
    let tail = shut.triangles.split_off(shut.triangles.len() - n_new);
    let head_end = shut.parts[0].n_triangles as usize;
    shut.triangles.splice(head_end..head_end, tail);
    shut.parts[0].n_triangles += n_new as u32;
    for p in shut.parts.iter_mut().skip(1) {
        p.first_triangle += n_new as u32;
    }
    assert!(detect_eyeballs(&shut).is_some(), "the eyeballs are still found");
    let e = check_alignable(&shut, Some(&h.landmarks)).unwrap_err();
    assert_eq!(e.kind, TransferErrorKind::EyesClosed, "{e}");
    assert!(e.message.contains("eyes are closed") && e.message.contains("open"), "{e}");
}
