//! GPU tests of the renderer on a real wgpu device (lavapipe or llvmpipe here): the vertex shader's pose
//! against the CPU reference, golden images, and that gaze moves pixels only around the eyes.

use std::path::PathBuf;

use gazeskin_client::headless::{Headless, encode_png};
use gazeskin_client::renderer::{FrameInput, SceneAssets, View};
use gazeskin_shared::pose::PoseMesh;
use gazeskin_shared::{Gaze, synthetic};

/// A headless renderer; `None` (with a notice) when this machine has no adapter and this is not CI.
fn headless() -> Option<Headless> {
    match Headless::new() {
        Ok(h) => Some(h),
        Err(e) if std::env::var("CI").as_deref() != Ok("true") => {
            eprintln!("skipping: {e}");
            None
        }
        Err(e) => panic!("CI installs Mesa's lavapipe, so an adapter must exist: {e}"),
    }
}

fn synthetic_scene() -> SceneAssets {
    let (target, maps) = synthetic::target(41, 6);
    let mesh = PoseMesh::new(&target, &maps).unwrap();
    SceneAssets { mesh, maps, albedo: None, detail: None }
}

/// Gazes of the sweep: primary, left/right/up/down, oblique with torsion, closed, action units.
fn sweep(rest: &Gaze) -> Vec<Gaze> {
    synthetic::gaze_sweep(rest)
}

#[test]
fn gpu_pose_matches_the_cpu_reference() {
    let Some(mut h) = headless() else { return };
    let scene = synthetic_scene();
    let (mesh, maps) = (scene.mesh.clone(), scene.maps.clone());
    h.upload(scene);
    let rest = synthetic::target_rest_gaze(&synthetic::target(41, 6).0);
    let mut worst = 0.0f32;
    for g in sweep(&rest) {
        let (gpu, gpu_normals) =
            h.capture(&FrameInput { gaze: &g, deformation: true, view: View::eye_region(1.0) }).unwrap();
        let frame = mesh.frame(&g);
        assert_eq!(gpu.len(), mesh.n_vertices());
        for i in 0..mesh.n_vertices() {
            let (p, n) = mesh.vertex(&maps, &frame, i);
            worst = worst.max(p.distance(gpu[i]));
            // Normals only shade; 1e-3 (about 0.06 degrees) is far below what lighting shows.
            assert!(n.distance(gpu_normals[i]) < 1e-3, "normal {i}: cpu {n}, gpu {}", gpu_normals[i]);
        }
    }
    eprintln!(
        "GPU vs CPU pose, {} vertices x {} gazes on {}: worst {worst:.2e} mm",
        mesh.n_vertices(),
        sweep(&rest).len(),
        h.adapter_name()
    );
    // The bound: 1e-3 mm. Both sides run the same f32 operations; what is left is the GPU's freedom
    // to fuse multiply-adds and its own atan2/asin (measured about 1e-5 mm).
    assert!(worst < 1e-3, "GPU and CPU poses differ by {worst} mm");
}

/// The synthetic grid (110 x 60 mm) filling most of the frame.
fn close_view(aspect: f32) -> View {
    View { distance_mm: 150.0, ..View::eye_region(aspect) }
}

fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

fn decode(png: &[u8]) -> Vec<u8> {
    image::load_from_memory(png).unwrap().into_rgba8().into_raw()
}

/// Compares a frame with its golden PNG; with `GAZESKIN_BLESS=1` writes the golden instead. On failure the
/// frame is saved beside the golden as `NAME.actual.png`.
fn check_golden(name: &str, width: u32, height: u32, rgba: &[u8]) {
    let path = golden_dir().join(format!("{name}.png"));
    if std::env::var("GAZESKIN_BLESS").as_deref() == Ok("1") {
        std::fs::write(&path, encode_png(width, height, rgba).unwrap()).unwrap();
        return;
    }
    let golden = decode(
        &std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e} (bless with GAZESKIN_BLESS=1)", path.display())),
    );
    assert_eq!(golden.len(), rgba.len(), "{name}: size changed");
    let diff: Vec<u32> = golden.iter().zip(rgba).map(|(a, b)| a.abs_diff(*b) as u32).collect();
    let mean = diff.iter().sum::<u32>() as f64 / diff.len() as f64 / 255.0;
    let off = diff.chunks_exact(4).filter(|px| px.iter().any(|d| *d > 8)).count();
    // Mean 0.004 and 0.5 % of pixels off by more than 8/255: lavapipe and llvmpipe render the same bytes for
    // the same input (PLATFORM.md), so this only absorbs rasterization differences on edges between LLVM
    // versions; a change in the pose or the lighting moves far more pixels than that.
    if mean > 0.004 || off * 200 > diff.len() / 4 {
        let actual = golden_dir().join(format!("{name}.actual.png"));
        std::fs::write(&actual, encode_png(width, height, rgba).unwrap()).unwrap();
        panic!("{name}: mean difference {mean:.4}, {off} pixels off; see {}", actual.display());
    }
}

#[test]
fn synthetic_target_matches_its_golden_images() {
    let Some(mut h) = headless() else { return };
    h.upload(synthetic_scene());
    let rest = synthetic::target_rest_gaze(&synthetic::target(41, 6).0);
    let (w, hgt) = (320, 180);
    let view = close_view(w as f32 / hgt as f32);
    for (name, g) in [("synthetic_rest", rest), ("synthetic_left_up", sweep(&rest)[5])] {
        let rgba = h.render(&FrameInput { gaze: &g, deformation: true, view }, w, hgt).unwrap();
        check_golden(name, w, hgt, &rgba);
    }
}

#[test]
fn gaze_changes_pixels_around_the_eyes_only() {
    let Some(mut h) = headless() else { return };
    h.upload(synthetic_scene());
    let rest = synthetic::target_rest_gaze(&synthetic::target(41, 6).0);
    let (w, hgt) = (320u32, 180u32);
    let view = close_view(w as f32 / hgt as f32);
    let a = h.render(&FrameInput { gaze: &rest, deformation: true, view }, w, hgt).unwrap();
    let b = h.render(&FrameInput { gaze: &sweep(&rest)[1], deformation: true, view }, w, hgt).unwrap();
    let off = h.render(&FrameInput { gaze: &sweep(&rest)[1], deformation: false, view }, w, hgt).unwrap();
    let changed = |x: &[u8], y: &[u8]| -> Vec<(u32, u32)> {
        x.chunks_exact(4)
            .zip(y.chunks_exact(4))
            .enumerate()
            .filter(|(_, (p, q))| p.iter().zip(q.iter()).any(|(s, t)| s.abs_diff(*t) > 2))
            .map(|(i, _)| (i as u32 % w, i as u32 / w))
            .collect()
    };
    let moved = changed(&a, &b);
    assert!(moved.len() > 100, "turning the eyes changed only {} pixels", moved.len());
    // The still border (|u| > 45 mm of the synthetic grid) projects outside the middle 70 % of the width.
    let border = moved.iter().filter(|(x, _)| (*x as f32) < 0.12 * w as f32 || (*x as f32) > 0.88 * w as f32).count();
    assert_eq!(border, 0, "pixels of the still skin changed");
    // With deformation off only the globes move: fewer pixels change than with the skin moving too.
    let globes_only = changed(&a, &off);
    assert!(
        globes_only.len() < moved.len(),
        "skin deformation changed nothing ({} vs {})",
        globes_only.len(),
        moved.len()
    );
}

#[test]
fn drivers_render_to_png_sequences() {
    use gazeskin_client::controls::Controls;
    use gazeskin_client::drive::Drive;
    use gazeskin_client::sequence::{SaliencyFrames, SequenceConfig, render_sequence};
    let Some(mut h) = headless() else { return };
    let scene = synthetic_scene();
    let centres = scene.mesh.globe_centers_mm;
    h.upload(scene);
    let aperture = synthetic::model(50, 3, 7, 1).aperture;
    let dir = std::env::temp_dir().join(format!("gazeskin-seq-{}", std::process::id()));
    let config = SequenceConfig {
        fps: 10.0,
        duration_s: 1.0,
        width: 96,
        height: 54,
        deformation: true,
        framing: Default::default(),
    };
    // A cut-scene from the repository's sample.
    let mut drive = Drive::new(centres, 1);
    drive.cutscene(include_str!("../../static/samples/cutscene.json")).unwrap();
    let n =
        render_sequence(&mut h, &mut drive, None, &Controls::default(), &aperture, &config, &dir.join("cut")).unwrap();
    assert_eq!(n, 10);
    let first = std::fs::read(dir.join("cut/frame_0000.png")).unwrap();
    assert_eq!(image::load_from_memory(&first).unwrap().width(), 96);
    // Saliency of an image: a bright disc on grey draws the eyes towards it.
    let img = image::RgbaImage::from_fn(128, 96, |x, y| {
        let d = ((x as f32 - 100.0).powi(2) + (y as f32 - 30.0).powi(2)).sqrt();
        if d < 8.0 { image::Rgba([255, 30, 30, 255]) } else { image::Rgba([110, 110, 110, 255]) }
    });
    let png = dir.join("disc.png");
    std::fs::create_dir_all(&dir).unwrap();
    img.save(&png).unwrap();
    let mut frames = SaliencyFrames::open(&png, 10.0).unwrap();
    let (w, hgt) = frames.size();
    let mut drive = Drive::new(centres, 1);
    drive.saliency(w, hgt, false).unwrap();
    render_sequence(&mut h, &mut drive, Some(&mut frames), &Controls::default(), &aperture, &config, &dir.join("sal"))
        .unwrap();
    let p = drive.saliency_fixation().unwrap();
    // The disc sits at (0.78, 0.31) of the image; the first winner is within a disc radius of it.
    assert!((p - glam::Vec2::new(100.0 / 128.0, 30.0 / 96.0)).length() < 0.12, "fixation {p}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn frames_render_on_gl_and_the_capture_says_why_it_cannot() {
    // A machine without Vulkan falls back to GL (llvmpipe through EGL here), which cannot render the capture
    // pass's 32-bit float targets: frames still render, and the capture is refused with a message instead of
    // the panic wgpu's validation raised when the capture pipeline was made up front.
    let mut h = match Headless::with_backends(wgpu::Backends::GL) {
        Ok(h) => h,
        Err(e) if std::env::var("CI").as_deref() != Ok("true") => return eprintln!("skipping: {e}"),
        Err(e) => panic!("CI installs Mesa's GL (libegl1, libgl1-mesa-dri), so a GL adapter must exist: {e}"),
    };
    let scene = synthetic_scene();
    let rest = Gaze::ZERO;
    h.upload(scene);
    let input = FrameInput { gaze: &rest, deformation: true, view: View::eye_region(16.0 / 9.0) };
    let rgba = h.render(&input, 160, 90).unwrap();
    assert_eq!(rgba.len(), 160 * 90 * 4);
    // Something other than the background is drawn.
    let first = &rgba[..4];
    assert!(rgba.chunks_exact(4).any(|p| p != first), "the GL frame is one colour");
    match h.capture(&input) {
        Ok(_) => eprintln!("{} renders float targets: capture works", h.adapter_name()),
        Err(e) => assert!(e.to_string().contains("cannot render to"), "{e}"),
    }
}
