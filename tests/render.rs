//! The renderer on the real default character (the virtual actor's fitted model, the procedural head,
//! the transfer, as the server builds them): the vertex shader's pose against the CPU reference, and golden
//! images of the head on lavapipe/llvmpipe.

use std::path::PathBuf;
use std::sync::OnceLock;

use gazeskin_client::assets::{MapFile, decode_scene};
use gazeskin_client::controls::Controls;
use gazeskin_client::headless::{Headless, encode_png};
use gazeskin_client::renderer::{FrameInput, NECK_PIVOT_MM, ScatterSettings, SceneAssets, Shading, View};
use gazeskin_client::roles::{Part, RoleImage};
use gazeskin_client::sss::SOFTWARE_SAMPLES;
use gazeskin_pipeline::capture::actor::{ActorConfig, VirtualActor};
use gazeskin_pipeline::character::{HeadConfig, default_head};
use gazeskin_pipeline::fit::{FitConfig, fit};
use gazeskin_pipeline::progress::Progress;
use gazeskin_pipeline::transfer::{TransferConfig, TransferRequest, transfer};
use gazeskin_shared::model::EyeGeometry;
use gazeskin_shared::target::encode_target;
use gazeskin_shared::{ActionUnit, SubjectModel};

struct Character {
    subject: SubjectModel,
    scene: SceneAssets,
}

/// The default subject and head, built once for this binary. The maps are baked at 512 texels (the server
/// uses 1024) to keep the test quick; the comparison is GPU against CPU on the same maps either way.
fn character() -> &'static Character {
    static CELL: OnceLock<Character> = OnceLock::new();
    CELL.get_or_init(|| {
        let actor = VirtualActor::new(ActorConfig::default()).unwrap();
        let subject = fit(&actor.capture(), &FitConfig::default()).unwrap();
        let head = default_head(&actor, &HeadConfig::default()).unwrap();
        let mut config = TransferConfig::default();
        config.bake.resolution = 512;
        let out = transfer(
            &TransferRequest {
                subject: &subject,
                subject_id: "default",
                name: "default head",
                mesh: &head.mesh,
                landmarks: Some(&head.landmarks),
                config: &config,
            },
            &mut Progress::silent(),
        )
        .unwrap();
        let maps: Vec<MapFile> =
            out.textures.iter().map(|t| MapFile { info: t.info.clone(), png: t.png.clone() }).collect();
        let scene = decode_scene(&encode_target(&out.target).unwrap(), &maps, Some(&head.albedo_jpeg)).unwrap();
        Character { subject, scene }
    })
}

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

fn eyes(scene: &SceneAssets) -> [EyeGeometry; 2] {
    std::array::from_fn(|i| EyeGeometry {
        center_mm: scene.mesh.globe_centers_mm[i].to_array(),
        globe: scene.mesh.globe_shapes[i],
        closed_plane_y_mm: 0.0,
    })
}

/// Controls of the sweep: straight, far left, up, down and oblique, half closed, brows lowered, surprise,
/// closed.
fn sweep() -> Vec<Controls> {
    let at = |h: f32, v: f32| Controls::look_at_angles(h.to_radians(), v.to_radians(), 600.0);
    let mut out: Vec<Controls> = [(0.0, 0.0), (-30.0, 0.0), (0.0, 25.0), (0.0, -30.0), (20.0, 15.0)]
        .iter()
        .map(|&(h, v)| Controls { fixation_mm: at(h, v), ..Default::default() })
        .collect();
    out.push(Controls { closing: [0.4, 0.4], ..Default::default() });
    let mut brows = Controls::default();
    brows.action_units[ActionUnit::BrowLowerer.idx()] = 1.0;
    out.push(brows);
    out.push(Controls { expression: Some((gazeskin_shared::Expression::Surprise, 1.0)), ..Default::default() });
    out.push(Controls { closing: [0.0, 0.0], ..Default::default() });
    out
}

/// A headless renderer with the default head uploaded (None where no adapter exists outside CI).
fn head_on_gpu() -> Option<(Headless, &'static Character)> {
    let mut h = headless()?;
    let c = character();
    h.upload(c.scene.clone());
    Some((h, c))
}

/// The default head at `controls`, in the eye-region view, as RGBA8.
fn render(h: &mut Headless, c: &Character, controls: &Controls, w: u32, hgt: u32) -> Vec<u8> {
    let g = controls.gaze(&eyes(&c.scene), &c.subject.aperture, NECK_PIVOT_MM);
    let view = View::eye_region(w as f32 / hgt as f32);
    h.render(&FrameInput { gaze: &g, deformation: true, view }, w, hgt).unwrap()
}

#[test]
fn gpu_pose_of_the_default_head_matches_the_cpu_reference() {
    let Some((mut h, c)) = head_on_gpu() else { return };
    let (mesh, maps) = (&c.scene.mesh, &c.scene.maps);
    let mut worst = 0.0f32;
    for controls in sweep() {
        let g = controls.gaze(&eyes(&c.scene), &c.subject.aperture, NECK_PIVOT_MM);
        let (gpu, _) = h.capture(&FrameInput { gaze: &g, deformation: true, view: View::eye_region(1.0) }).unwrap();
        let frame = mesh.frame(&g);
        for (i, p) in gpu.iter().enumerate() {
            worst = worst.max(mesh.vertex(maps, &frame, i).0.distance(*p));
        }
    }
    eprintln!(
        "default head, {} vertices x {} gazes: GPU vs CPU worst {worst:.2e} mm",
        mesh.n_vertices(),
        sweep().len()
    );
    // The bound: 1e-3 mm (the same f32 operations on both sides; see client/tests/render.rs).
    assert!(worst < 1e-3, "GPU and CPU poses of the default head differ by {worst} mm");
}

#[test]
fn default_head_matches_its_golden_images() {
    let Some((mut h, c)) = head_on_gpu() else { return };
    let (w, hgt) = (320u32, 180u32);
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden");
    // Looking far left, the surprise preset (AU1 + AU2 + AU5), and closed.
    for (name, k) in [("head_left", 1usize), ("head_surprise", 7), ("head_closed", 8)] {
        let rgba = render(&mut h, c, &sweep()[k], w, hgt);
        let path = dir.join(format!("{name}.png"));
        if std::env::var("GAZESKIN_BLESS").as_deref() == Ok("1") {
            std::fs::write(&path, encode_png(w, hgt, &rgba).unwrap()).unwrap();
            continue;
        }
        let golden = image::load_from_memory(
            &std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e} (bless with GAZESKIN_BLESS=1)", path.display())),
        )
        .unwrap()
        .into_rgba8()
        .into_raw();
        let diff: Vec<u32> = golden.iter().zip(&rgba).map(|(a, b)| a.abs_diff(*b) as u32).collect();
        let mean = diff.iter().sum::<u32>() as f64 / diff.len() as f64 / 255.0;
        let off = diff.chunks_exact(4).filter(|px| px.iter().any(|d| *d > 8)).count();
        // Mean 0.004 and 0.5 % of the pixels off by more than 8/255: the same bounds and reason as the
        // synthetic goldens (client/tests/render.rs): only edge rasterization may differ between Mesa builds;
        // a change of the fit, the transfer, the pose or the lighting moves far more.
        if mean > 0.004 || off * 200 > diff.len() / 4 {
            let actual = dir.join(format!("{name}.actual.png"));
            std::fs::write(&actual, encode_png(w, hgt, &rgba).unwrap()).unwrap();
            panic!("{name}: mean difference {mean:.4}, {off} pixels off; see {}", actual.display());
        }
    }
}

#[test]
fn the_default_head_closes_its_eyes() {
    let Some((mut h, c)) = head_on_gpu() else { return };
    let (w, hgt) = (640u32, 360u32);
    // Iris pixels: the iris is blue, skin and sclera are not (blue well above red).
    let mut iris = |controls: &Controls| {
        render(&mut h, c, controls, w, hgt).chunks_exact(4).filter(|p| p[2] as i32 > p[0] as i32 + 40).count()
    };
    let sweep = sweep();
    let (open, half, closed) = (iris(&sweep[0]), iris(&sweep[5]), iris(&sweep[8]));
    eprintln!("iris pixels: open {open}, closing 0.4 {half}, closed {closed}");
    assert!(open > 150, "the open eyes show {open} iris pixels");
    // Closed lids cover the iris. When the lids slid behind the head instead, the closed eyes showed as much
    // iris as open ones.
    assert!(half < open && closed * 20 < open, "iris pixels: open {open}, closing 0.4 {half}, closed {closed}");
}

/// The default head lit at `controls` with `scatter` and wrinkles on or off.
fn lit(h: &mut Headless, c: &Character, controls: &Controls, (scatter, wrinkles): (ScatterSettings, bool)) -> Vec<u8> {
    h.renderer().set_scatter(scatter);
    h.renderer().set_wrinkles(wrinkles);
    let rgba = render(h, c, controls, 480, 270);
    h.renderer().set_scatter(ScatterSettings::default());
    h.renderer().set_wrinkles(true);
    rgba
}

/// Pixels of `a` and `b` differing by more than `tolerance` in a channel, as indices.
fn changed(a: &[u8], b: &[u8], tolerance: u8) -> Vec<usize> {
    let px = a.chunks_exact(4).zip(b.chunks_exact(4)).enumerate();
    px.filter(|(_, (p, q))| p.iter().zip(q.iter()).any(|(s, t)| s.abs_diff(*t) > tolerance)).map(|(i, _)| i).collect()
}

/// Mean absolute Laplacian (levels, over the channels) of a `w`-wide RGBA image at the pixels `keep` whose four
/// neighbours are in `keep` too: the image's fine detail there, which scattering under the skin softens.
fn detail_energy(rgba: &[u8], w: usize, keep: &[usize]) -> f64 {
    let set: std::collections::HashSet<usize> = keep.iter().copied().collect();
    let inner: Vec<usize> =
        keep.iter().copied().filter(|&i| [i - 1, i + 1, i - w, i + w].iter().all(|j| set.contains(j))).collect();
    let at = |i: usize, c: usize| rgba[4 * i + c] as f64;
    let sum: f64 = inner
        .iter()
        .map(|&i| {
            (0..3)
                .map(|c| (4.0 * at(i, c) - at(i - 1, c) - at(i + 1, c) - at(i - w, c) - at(i + w, c)).abs())
                .sum::<f64>()
        })
        .sum();
    sum / (3 * inner.len().max(1)) as f64
}

/// Mean absolute difference of `a` and `b` (levels) over the pixels `keep`.
fn mean_difference(a: &[u8], b: &[u8], keep: &[usize]) -> f64 {
    let sum: u32 = keep.iter().map(|&i| (0..3).map(|c| a[4 * i + c].abs_diff(b[4 * i + c]) as u32).sum::<u32>()).sum();
    sum as f64 / (3 * keep.len().max(1)) as f64
}

#[test]
fn skin_light_scatters_and_folds_on_the_skin_only() {
    let Some((mut h, c)) = head_on_gpu() else { return };
    let frown = &sweep()[6];
    h.renderer().set_shading(Shading::Roles);
    let roles = RoleImage::from_rgba(480, 270, &render(&mut h, c, frown, 480, 270));
    h.renderer().set_shading(Shading::Lit);
    // Pixels well away from any skin or lash (2 pixels): globes and background, which do not scatter.
    let far_from_skin: Vec<usize> = (0..480 * 270)
        .filter(|&i| {
            let (x, y) = (i % 480, i / 480);
            let near = |dx: i64, dy: i64| {
                let (u, v) = (x as i64 + dx, y as i64 + dy);
                (0..480).contains(&u)
                    && (0..270).contains(&v)
                    && matches!(roles.at(u as usize, v as usize), Part::Skin | Part::Lash)
            };
            !(-2..=2).any(|dx| (-2..=2).any(|dy| near(dx, dy)))
        })
        .collect();
    let skin: Vec<usize> = (0..480 * 270).filter(|&i| roles.at(i % 480, i / 480) == Part::Skin).collect();
    let on = ScatterSettings::default();
    let full = lit(&mut h, c, frown, (on, true));
    let off = lit(&mut h, c, frown, (ScatterSettings { on: false, ..on }, true));
    let half =
        lit(&mut h, c, frown, (ScatterSettings { half_resolution: true, samples: SOFTWARE_SAMPLES, ..on }, true));
    if let Ok(dir) = std::env::var("GAZESKIN_SAVE") {
        for (name, rgba) in [("sss_full", &full), ("sss_off", &off), ("sss_half", &half)] {
            std::fs::write(format!("{dir}/{name}.png"), encode_png(480, 270, rgba).unwrap()).unwrap();
        }
    }
    let scattered = changed(&full, &off, 1);
    let far: std::collections::HashSet<usize> = far_from_skin.iter().copied().collect();
    let stray = scattered.iter().filter(|i| far.contains(i)).count();
    eprintln!(
        "scattering changes {} pixels ({} skin pixels, {stray} far from skin); mean difference on skin: off {:.3}, \
         half size {:.3} levels",
        scattered.len(),
        skin.len(),
        mean_difference(&full, &off, &skin),
        mean_difference(&full, &half, &skin)
    );
    // Scattering softens the skin's fine detail (lid creases, the frown's folds, brows and lips against skin):
    // by 8.6 % here (7 % at half size), none without it. Counting changed pixels instead mostly measured the
    // albedo's aliasing before it was mip-mapped (then 17 %, with twice the detail).
    let skin_interior: Vec<usize> = skin.iter().copied().filter(|&i| i > 480 && i < 480 * 269).collect();
    let (e_off, e_full, e_half) = (
        detail_energy(&off, 480, &skin_interior),
        detail_energy(&full, 480, &skin_interior),
        detail_energy(&half, 480, &skin_interior),
    );
    eprintln!(
        "fine detail on the skin (mean |Laplacian|): off {e_off:.3}, full {e_full:.3}, half size {e_half:.3} levels"
    );
    assert!(
        !scattered.is_empty() && e_full < 0.95 * e_off,
        "the scattering softens the skin's detail from {e_off:.3} to {e_full:.3} only"
    );
    assert_eq!(stray, 0, "pixels far from the skin changed with the scattering");
    // The software path (half size, 11 samples over 2 mm instead of 25 over 3) scatters too, and stays within
    // 1.5 levels of the full one on the skin (1.15 measured: softer albedo edges at brows and lips).
    assert!(e_half < 0.95 * e_off, "the half-size path softens the skin's detail from {e_off:.3} to {e_half:.3} only");
    let near = mean_difference(&full, &half, &skin);
    assert!(near < 1.5, "the half-size scattering differs from the full one by {near:.2} levels on the skin");
    // Wrinkles: the frown folds the skin (and nothing else); with no action unit active they change nothing.
    let smooth = lit(&mut h, c, frown, (on, false));
    let folds = changed(&full, &smooth, 2);
    let not_skin = folds.iter().filter(|&&i| roles.at(i % 480, i / 480) != Part::Skin).count();
    eprintln!("the frown's wrinkles change {} pixels, {not_skin} of them not skin", folds.len());
    assert!(folds.len() > 100 && not_skin * 50 <= folds.len(), "{} pixels, {not_skin} not skin", folds.len());
    let rest = &sweep()[0];
    assert_eq!(lit(&mut h, c, rest, (on, true)), lit(&mut h, c, rest, (on, false)), "wrinkles with no action unit");
}
