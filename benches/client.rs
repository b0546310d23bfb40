//! Benchmark of the client on the real default character: per-frame CPU work, frame time on the headless adapter
//! at 1280 x 720, and the first download (wasm, model, target, maps) raw and as the server stores it compressed.
//!
//! Run: `cargo bench --bench client` (run `cargo xtask wasm` first for the wasm rows). The character is built
//! in-process as the server builds it: virtual actor -> capture -> fit -> default head -> transfer, stored in a
//! `Repository` on a `LocalDirStore` in a temporary directory (which writes the gzip and brotli variants it
//! would serve), then decoded by the client's own `decode_target_files`.

use std::io::Write;
use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use gazeskin_client::assets::decode_target_files;
use gazeskin_client::controls::Controls;
use gazeskin_client::gpu::GpuFrame;
use gazeskin_client::headless::Headless;
use gazeskin_client::renderer::{FrameInput, NECK_PIVOT_MM, SceneAssets, View, frame_uniforms};
use gazeskin_pipeline::capture::actor::{ActorConfig, VirtualActor};
use gazeskin_pipeline::character::{HeadConfig, default_head};
use gazeskin_pipeline::fit::{FitConfig, fit};
use gazeskin_pipeline::progress::Progress;
use gazeskin_pipeline::transfer::{TransferConfig, TransferRequest, transfer};
use gazeskin_server::store::{BlobRef, Encoding, LocalDirStore, Repository};
use gazeskin_shared::pose::GridMap;
use gazeskin_shared::target::{
    Extrapolation, SparseRows, TargetModel, VertexRole, encode_client_target, encode_target,
};
use gazeskin_shared::texture::TextureInfo;
use gazeskin_shared::{Gaze, encode_model};

/// A 60 fps frame (ms): the budget of the per-frame work, and the paper's rate on a GTX 780.
const FRAME_BUDGET_MS: f64 = 1000.0 / 60.0;
/// Paper, Table 2: download of the animated character (MB), and what the model adds to the static one.
const PAPER_TOTAL_MB: f64 = 5.3;
const PAPER_OVERHEAD_MB: f64 = 1.6;
/// Paper, Table 2: runtime per frame (ms) of the static and the animated character, Chrome on a GTX 780.
const PAPER_STATIC_MS: f64 = 0.5450;
const PAPER_ANIMATED_MS: f64 = 0.6717;
/// Issue 5's targets (bytes, compressed): model overhead and the wasm file.
const TARGET_OVERHEAD_BYTES: u64 = 500_000;
const TARGET_WASM_BYTES: u64 = 3_000_000;

fn median(v: &[f64]) -> f64 {
    percentile(v, 0.5)
}

/// The `q` quantile (nearest rank) of `v`.
fn percentile(v: &[f64], q: f64) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s[((s.len() - 1) as f64 * q).round() as usize]
}

fn mb(bytes: u64) -> f64 {
    bytes as f64 / 1e6
}

fn gzip9(bytes: &[u8]) -> Vec<u8> {
    let mut enc = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::best());
    enc.write_all(bytes).expect("gzip into memory");
    enc.finish().expect("gzip into memory")
}

fn brotli11(bytes: &[u8]) -> Vec<u8> {
    let params = brotli::enc::BrotliEncoderParams { quality: 11, lgwin: 22, ..Default::default() };
    let mut out = Vec::new();
    brotli::enc::BrotliCompress(&mut &bytes[..], &mut out, &params).expect("brotli into memory");
    out
}

/// Mesa warns on every device without a runtime directory; give it a private one.
fn ensure_runtime_dir() {
    if std::env::var_os("XDG_RUNTIME_DIR").is_some() {
        return;
    }
    let dir = std::env::temp_dir().join(format!("gazeskin-bench-xdg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir is writable");
    use std::os::unix::fs::PermissionsExt;
    std::fs::set_permissions(&dir, std::fs::Permissions::from_mode(0o700)).expect("chmod 0700");
    // SAFETY: called first thing in `main`, before any thread exists, so nothing reads the environment
    // concurrently.
    #[allow(unsafe_code)]
    unsafe {
        std::env::set_var("XDG_RUNTIME_DIR", &dir)
    };
}

/// One stored file of the first download: its name, raw bytes and the stored blob (with its variants).
struct Stored {
    name: String,
    raw: Vec<u8>,
    blob: BlobRef,
}

/// Sizes of a blob as the server stores it: raw, gzip and brotli (None: no variant, it was not 10 % smaller).
fn stored_sizes(repo: &Repository, blob: &BlobRef) -> (u64, Option<u64>, Option<u64>) {
    let len = |e| {
        repo.blob_len(&blob.hash, e)
            .expect("stored blob")
            .filter(|_| e == Encoding::Identity || blob.encodings.contains(&e))
    };
    (len(Encoding::Identity).expect("identity blob"), len(Encoding::Gzip), len(Encoding::Brotli))
}

/// What a browser that sends `Accept-Encoding: gzip, br` gets: brotli when stored, else gzip, else raw.
fn served((raw, gz, br): (u64, Option<u64>, Option<u64>)) -> u64 {
    br.or(gz).unwrap_or(raw)
}

fn opt(v: Option<u64>) -> String {
    v.map_or("- (not kept)".to_string(), |b| b.to_string())
}

/// A copy of the target with `part` emptied: "mesh" (positions, normals, UVs, triangles), "model" (every model
/// part: roles, rest u~, depth offsets, u~0, U~, W, B, extrapolation) or one of those model parts by field name.
fn target_parts(t: &TargetModel, part: &str) -> TargetModel {
    let mut c = t.clone();
    let empty_rows = SparseRows { row_start: Vec::new(), cols: Vec::new(), weights: Vec::new() };
    let empty_extra = Extrapolation::empty(0);
    let model = part == "model";
    if part == "mesh" {
        c.mesh.positions_mm.clear();
        c.mesh.normals.clear();
        c.mesh.uvs.clear();
        c.mesh.triangles.clear();
    }
    if model || part == "roles" {
        c.roles.clear();
    }
    if model || part == "rest_u" {
        c.rest_u.clear();
    }
    if model || part == "depth_offset_mm" {
        c.depth_offset_mm.clear();
    }
    if model || part == "reduced.u0" {
        c.reduced.u0.clear();
    }
    if model || part == "reduced.u" {
        c.reduced.u.data.clear();
    }
    if model || part == "reduced.w" {
        c.reduced.w.data.clear();
    }
    if model || part == "binding" {
        c.binding = empty_rows;
    }
    if model || part == "extrapolation" {
        c.extrapolation = empty_extra;
    }
    c
}

/// PNG at the server's settings (best compression, adaptive filters).
fn encode_png(img: &image::DynamicImage) -> Vec<u8> {
    use image::codecs::png::{CompressionType, FilterType, PngEncoder};
    let mut png = Vec::new();
    img.write_with_encoder(PngEncoder::new_with_quality(&mut png, CompressionType::Best, FilterType::Adaptive))
        .expect("png into memory");
    png
}

/// Frame times (ms) of `n` settings of the same frame at 1280 x 720 in alternating blocks of 10, seven rounds
/// with the first dropped; `apply(renderer, k)` sets setting `k` before its block.
fn alternating_blocks(
    h: &mut Headless,
    input: &FrameInput<'_>,
    n: usize,
    mut apply: impl FnMut(&mut gazeskin_client::renderer::Renderer, usize),
) -> Vec<Vec<f64>> {
    let mut times = vec![Vec::new(); n];
    for round in 0..7 {
        for (k, t_k) in times.iter_mut().enumerate() {
            apply(h.renderer(), k);
            let t = h.frame_times(input, 1280, 720, 10).expect("frames");
            if round > 0 {
                t_k.extend(t.iter().map(|d| d.as_secs_f64() * 1e3));
            }
        }
    }
    times
}

/// Prints the table of `labels`' frame times under `title` and the head of the cost table; the medians.
fn frame_rows(title: &str, adapter: &str, labels: &[&str], times: &[Vec<f64>]) -> Vec<f64> {
    println!();
    println!("### {title} (frame-time deltas, 1280 x 720, {adapter}; alternating blocks of 10)");
    println!();
    println!("| frame | frames timed | median ms |");
    println!("| --- | ---: | ---: |");
    let m: Vec<f64> = times.iter().map(|t| median(t)).collect();
    for ((label, t), m) in labels.iter().zip(times).zip(&m) {
        println!("| {label} | {} | {m:.2} |", t.len());
    }
    println!();
    println!("| cost | median delta ms | target |");
    println!("| --- | ---: | --- |");
    m
}

/// What the eyes and the anti-aliasing cost a frame, by frame-time deltas: the same frame drawn with every
/// part, without the lashes, without globes and lashes, and without MSAA, in alternating blocks.
fn eye_pass_rows(h: &mut Headless, input: &FrameInput<'_>) {
    use gazeskin_client::passes::MSAA_SAMPLES;
    use gazeskin_client::renderer::Parts;
    let configs = [
        ("everything (skin, globes, lashes; 4x MSAA)", Parts::default(), MSAA_SAMPLES),
        ("no lashes", Parts { lashes: false, ..Parts::default() }, MSAA_SAMPLES),
        ("skin only (no globes, no lashes)", Parts { globes: false, lashes: false }, MSAA_SAMPLES),
        ("everything, 1 sample per pixel", Parts::default(), 1),
    ];
    let times = alternating_blocks(h, input, configs.len(), |r, k| {
        r.set_parts(configs[k].1);
        r.set_lit_samples(configs[k].2);
    });
    h.renderer().set_parts(Parts::default());
    h.renderer().set_lit_samples(MSAA_SAMPLES);
    let labels: Vec<&str> = configs.iter().map(|c| c.0).collect();
    let m = frame_rows("The eyes' passes", h.adapter_name(), &labels, &times);
    println!(
        "| the eyes together (globes + lashes) | {:.2} | under 0.3 ms on a GPU; paper: whole animation 0.127 ms |",
        m[0] - m[2]
    );
    println!("| lashes | {:.2} | |", m[0] - m[1]);
    println!("| globes (eye material) | {:.2} | |", m[1] - m[2]);
    println!("| 4x MSAA | {:.2} | |", m[0] - m[3]);
}

/// What the skin's passes cost a frame, by frame-time deltas: a frown (AU4, so the wrinkles draw) with
/// everything, without wrinkles, without scattering, and with the software adapters' scattering (half size, 11
/// samples), in alternating blocks.
fn skin_pass_rows(h: &mut Headless, input: &FrameInput<'_>) {
    use gazeskin_client::renderer::ScatterSettings;
    use gazeskin_client::sss::SOFTWARE_SAMPLES;
    let mut frown = *input.gaze;
    frown.set_au(gazeskin_shared::ActionUnit::BrowLowerer, 1.0);
    let input = FrameInput { gaze: &frown, ..*input };
    let on = ScatterSettings::default();
    let half = ScatterSettings { half_resolution: true, samples: SOFTWARE_SAMPLES, ..on };
    let configs = [
        ("everything (SSS 25 samples, wrinkles; 4x MSAA)", on, true),
        ("no wrinkles", on, false),
        ("no wrinkles, no SSS", ScatterSettings { on: false, ..on }, false),
        ("no wrinkles, SSS at half size, 11 samples", half, false),
    ];
    let times = alternating_blocks(h, &input, configs.len(), |r, k| {
        r.set_scatter(configs[k].1);
        r.set_wrinkles(configs[k].2);
    });
    h.renderer().set_scatter(on);
    h.renderer().set_wrinkles(true);
    let labels: Vec<&str> = configs.iter().map(|c| c.0).collect();
    let m = frame_rows("The skin's passes", h.adapter_name(), &labels, &times);
    println!(
        "| SSS + wrinkles | {:.2} | under 0.5 ms on a GPU at 1080p; Jimenez 2015: SSS 0.49 ms at 1080p (GTX 580) |",
        m[0] - m[2]
    );
    println!("| wrinkles | {:.2} | |", m[0] - m[1]);
    println!("| SSS (x and y passes, 25 samples) | {:.2} | |", m[1] - m[2]);
    println!("| SSS at half size, 11 samples | {:.2} | |", m[3] - m[2]);
}

fn main() {
    ensure_runtime_dir();
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR"));

    // ---- The default character, built as the server builds it. ----
    let t0 = Instant::now();
    let actor = VirtualActor::new(ActorConfig::default()).expect("default actor settings");
    let mut subject = fit(&actor.capture(), &FitConfig::default()).expect("the default capture fits");
    subject.name = "virtual actor (default subject)".to_string();
    let fit_s = t0.elapsed().as_secs_f64();
    let t0 = Instant::now();
    let head = default_head(&actor, &HeadConfig::default()).expect("default head");
    let out = transfer(
        &TransferRequest {
            subject: &subject,
            subject_id: "default",
            name: gazeskin_pipeline::character::DEFAULT_HEAD_NAME,
            mesh: &head.mesh,
            landmarks: Some(&head.landmarks),
            config: &TransferConfig::default(),
        },
        &mut Progress::silent(),
    )
    .expect("the default head transfers");
    let transfer_s = t0.elapsed().as_secs_f64();
    let target = out.target;
    let store_dir = std::env::temp_dir().join(format!("gazeskin-bench-client-{}", std::process::id()));
    let store = LocalDirStore::open(&store_dir).expect("temp store");
    let (repo, _) = Repository::open(Arc::new(store)).expect("temp repository");
    let put = |name: &str, raw: Vec<u8>, media: &str| Stored {
        name: name.to_string(),
        blob: repo.put_blob(&raw, media).expect("put blob"),
        raw,
    };
    let model_gzm = put("model.gzm", encode_model(&subject.to_reduced()).expect("encode model"), "application/x");
    let target_gzt = put("target.gzt", encode_target(&target).expect("encode target"), "application/x");
    // What the page downloads: the client form (format version 3).
    let client_gzt = put("client.gzt", encode_client_target(&target).expect("encode client form"), "application/x");
    let mut infos: Vec<TextureInfo> = Vec::new();
    let mut pngs = Vec::new();
    for t in &out.textures {
        infos.push(t.info.clone());
        pngs.push(put(t.info.kind.file_name(), t.png.clone(), "image/png"));
    }
    infos.push(head.albedo_info.clone());
    pngs.push(put(head.albedo_info.kind.file_name(), head.albedo_jpeg.clone(), head.albedo_info.kind.media_type()));
    println!(
        "default character: subject {} skin vertices, k = {}; target {} vertices, {} triangles \
         (fit {fit_s:.1} s, transfer {transfer_s:.1} s)",
        subject.skin.n_vertices,
        subject.reduced.n_components(),
        target.n_vertices(),
        target.mesh.triangles.len() / 3
    );
    let count = |r: VertexRole| target.roles.iter().filter(|&&x| x == r as u8).count();
    println!(
        "target roles: {} still, {} covered, {} extrapolated, {} globe",
        count(VertexRole::Still),
        count(VertexRole::Covered),
        count(VertexRole::Extrapolated),
        count(VertexRole::LeftGlobe) + count(VertexRole::RightGlobe)
    );

    let files: Vec<(String, Vec<u8>)> = pngs.iter().map(|p| (p.name.clone(), p.raw.clone())).collect();
    let mut decode_s = Vec::new();
    let mut scene: Option<SceneAssets> = None;
    for _ in 0..3 {
        let t0 = Instant::now();
        scene = Some(decode_target_files(&client_gzt.raw, &infos, &files).expect("the client decodes the target"));
        decode_s.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let scene = scene.expect("decoded");
    println!("client decode of the first download (decode_target_files, median of 3): {:.0} ms", median(&decode_s));

    // ---- 1. Per-frame CPU work. ----
    let aspect = 1280.0 / 720.0;
    let view = View::eye_region(aspect);
    let domain = |m: &GridMap| [m.domain_min.x, m.domain_min.y, m.domain_max.x, m.domain_max.y];
    let domains =
        [domain(&scene.maps.skull_depth), domain(&scene.maps.skull_normal), domain(&scene.maps.globe_depth[0])];
    let has_albedo = scene.albedo.is_some();
    // A sweep of fixations (+-30 degrees horizontally, +-20 vertically, 600 mm), so no two frames are alike.
    let fixations: Vec<_> = (0..64)
        .map(|i| {
            let h = ((i % 8) as f32 / 7.0 - 0.5) * 60f32.to_radians();
            let v = ((i / 8) as f32 / 7.0 - 0.5) * 40f32.to_radians();
            Controls::look_at_angles(h, v, 600.0)
        })
        .collect();
    let mut controls = Controls::default();
    let eyes = target.eyes;
    let gazes: Vec<Gaze> = fixations
        .iter()
        .map(|&f| {
            controls.fixation_mm = f;
            controls.gaze(&eyes, &subject.aperture, NECK_PIVOT_MM)
        })
        .collect();
    let (runs, iters) = (21usize, 20_000usize);
    let time_runs = |f: &mut dyn FnMut(usize)| -> Vec<f64> {
        for i in 0..iters {
            f(i); // warm-up
        }
        (0..runs)
            .map(|_| {
                let t0 = Instant::now();
                for i in 0..iters {
                    f(i);
                }
                t0.elapsed().as_nanos() as f64 / iters as f64
            })
            .collect()
    };
    let gaze_ns = time_runs(&mut |i| {
        controls.fixation_mm = fixations[i % 64];
        std::hint::black_box(controls.gaze(&eyes, &subject.aperture, NECK_PIVOT_MM));
    });
    let uniforms_ns = time_runs(&mut |i| {
        let input = FrameInput { gaze: &gazes[i % 64], deformation: true, view };
        std::hint::black_box(frame_uniforms((&scene.mesh, &scene.maps), domains, has_albedo, &input));
    });
    let both_ns = time_runs(&mut |i| {
        controls.fixation_mm = fixations[i % 64];
        let g = controls.gaze(&eyes, &subject.aperture, NECK_PIVOT_MM);
        let input = FrameInput { gaze: &g, deformation: true, view };
        std::hint::black_box(frame_uniforms((&scene.mesh, &scene.maps), domains, has_albedo, &input));
    });

    let mut headless = match Headless::new() {
        Ok(h) => Some(h),
        Err(e) => {
            println!("no headless device ({e}); the GPU rows are skipped");
            None
        }
    };
    let mut update_ns = None;
    if let Some(h) = headless.as_mut() {
        h.upload(scene.clone());
        let n_updates = 1_000usize;
        let mut per_run = Vec::new();
        for run in 0..=runs {
            let r = h.renderer();
            let t0 = Instant::now();
            for i in 0..n_updates {
                controls.fixation_mm = fixations[i % 64];
                let g = controls.gaze(&eyes, &subject.aperture, NECK_PIVOT_MM);
                r.update(&FrameInput { gaze: &g, deformation: true, view });
            }
            let ns = t0.elapsed().as_nanos() as f64 / n_updates as f64;
            // The writes are staged until a submission; flush them outside the timing.
            r.queue().submit([]);
            r.device().poll(wgpu::PollType::wait_indefinitely()).expect("device poll");
            if run > 0 {
                per_run.push(ns);
            }
        }
        update_ns = Some((per_run, n_updates));
    }

    println!();
    println!(
        "## 1. Per-frame CPU work (one core; median of {runs} runs, each the mean over a batch; budget: a 60 fps \
         frame, {FRAME_BUDGET_MS:.1} ms)"
    );
    println!();
    println!("| work | runs x frames | median ns/frame | min ns | max ns | share of 16.7 ms | x under budget |");
    println!("| --- | ---: | ---: | ---: | ---: | ---: | ---: |");
    let row = |label: &str, v: &[f64], n: usize| {
        let m = median(v);
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(0.0, f64::max);
        let budget_ns = FRAME_BUDGET_MS * 1e6;
        println!(
            "| {label} | {} x {n} | {m:.0} | {lo:.0} | {hi:.0} | {:.4} % | {:.0} |",
            v.len(),
            100.0 * m / budget_ns,
            budget_ns / m
        );
    };
    row("`Controls::gaze` (fixation -> g)", &gaze_ns, iters);
    row("`frame_uniforms` (e = W g, globes, lid lines, camera)", &uniforms_ns, iters);
    row("`Controls::gaze` + `frame_uniforms`", &both_ns, iters);
    match &update_ns {
        Some((v, n)) => {
            row(&format!("`Controls::gaze` + `Renderer::update` ({} B upload)", std::mem::size_of::<GpuFrame>()), v, *n)
        }
        None => println!("| `Controls::gaze` + `Renderer::update` | skipped: no device | | | | | |"),
    }
    println!("paper, Table 2: whole animation overhead 0.127 ms/frame (CPU e = W g and GPU U e, Chrome, GTX 780)");

    // ---- 2. Frames on the headless adapter. ----
    println!();
    println!(
        "## 2. Frame time, 1280 x 720, offscreen (`Headless::frame_times`: update, surface pass, wait for the GPU)"
    );
    println!();
    if let Some(h) = headless.as_mut() {
        println!("adapter: {}", h.adapter_name());
        println!();
        let gaze = gazes[20];
        let mut times = [Vec::new(), Vec::new()]; // [animated, static]
        for deformation in [true, false] {
            let input = FrameInput { gaze: &gaze, deformation, view };
            h.frame_times(&input, 1280, 720, 5).expect("warm-up frames");
        }
        // Alternating blocks of 10 so both modes see the same machine load.
        for _ in 0..6 {
            for (k, deformation) in [true, false].into_iter().enumerate() {
                let input = FrameInput { gaze: &gaze, deformation, view };
                let t = h.frame_times(&input, 1280, 720, 10).expect("frames");
                times[k].extend(t.iter().map(|d| d.as_secs_f64() * 1e3));
            }
        }
        println!("| frames | device | frames timed | median ms | p90 ms | fps (median) | x 60 fps budget |");
        println!("| --- | --- | ---: | ---: | ---: | ---: | ---: |");
        for (k, label) in ["animated (deformation on)", "static (deformation off)"].iter().enumerate() {
            let (m, p90) = (median(&times[k]), percentile(&times[k], 0.9));
            println!(
                "| {label} | {} | {} | {m:.2} | {p90:.2} | {:.1} | {:.2} |",
                h.adapter_name(),
                times[k].len(),
                1000.0 / m,
                m / FRAME_BUDGET_MS
            );
        }
        println!(
            "| paper: animated Digital Emily | GTX 780, Chrome | - | {PAPER_ANIMATED_MS:.3} (runtime) | - | 60 (vsync) | {:.2} |",
            PAPER_ANIMATED_MS / FRAME_BUDGET_MS
        );
        println!(
            "| paper: static Digital Emily | GTX 780, Chrome | - | {PAPER_STATIC_MS:.3} (runtime) | - | 60 (vsync) | {:.2} |",
            PAPER_STATIC_MS / FRAME_BUDGET_MS
        );
        let overhead = median(&times[0]) - median(&times[1]);
        println!();
        println!(
            "animation overhead here (median animated - median static): {overhead:.2} ms; paper: {:.3} ms",
            PAPER_ANIMATED_MS - PAPER_STATIC_MS
        );
        eye_pass_rows(h, &FrameInput { gaze: &gaze, deformation: true, view });
        skin_pass_rows(h, &FrameInput { gaze: &gaze, deformation: true, view });
    } else {
        println!("skipped: no adapter");
    }

    // ---- 3. Sizes. ----
    println!();
    println!(
        "## 3. First download (the server's stored variants: gzip -9 and brotli q9, kept when at least 10 % smaller; \
         wasm and js: gzip -9 and brotli q11)"
    );
    println!();
    println!("| file | part | raw bytes | gzip | brotli | served (br > gzip > raw) |");
    println!("| --- | --- | ---: | ---: | ---: | ---: |");
    let pkg = root.join("static/pkg");
    let mut code_raw = 0u64;
    let mut code_br = 0u64;
    let mut wasm_br = None;
    for (name, label) in [("gazeskin_client_bg.wasm", "code"), ("gazeskin_client.js", "code")] {
        match std::fs::read(pkg.join(name)) {
            Ok(bytes) => {
                let (gz, br) = (gzip9(&bytes).len() as u64, brotli11(&bytes).len() as u64);
                code_raw += bytes.len() as u64;
                code_br += br;
                if name.ends_with(".wasm") {
                    wasm_br = Some((bytes.len() as u64, gz, br));
                }
                // `cargo xtask wasm` writes NAME.br beside the file; ServeDir sends it to browsers that accept br.
                let served = match std::fs::metadata(pkg.join(format!("{name}.br"))) {
                    Ok(m) => format!("{} (ServeDir, precompressed .br)", m.len()),
                    Err(_) => format!("{} (no .br copy: run `cargo xtask wasm`)", bytes.len()),
                };
                println!("| static/pkg/{name} | {label} | {} | {gz} | {br} | {served} |", bytes.len());
            }
            Err(_) => println!("| static/pkg/{name} | {label} | missing: run `cargo xtask wasm` | | | |"),
        }
    }
    let mut overhead = 0u64; // served bytes of what the model adds
    let mut ordinary = 0u64; // served bytes of mesh and albedo
    let mut data_raw = 0u64;
    let mut data_served = 0u64;
    let mut print_stored = |s: &Stored, part: &str| {
        let sizes = stored_sizes(&repo, &s.blob);
        let (raw, gz, br) = sizes;
        data_raw += raw;
        data_served += served(sizes);
        println!("| {} | {part} | {raw} | {} | {} | {} |", s.name, opt(gz), opt(br), served(sizes));
        sizes
    };
    let model_sizes = print_stored(&model_gzm, "model");
    overhead += served(model_sizes);
    let full_sizes = stored_sizes(&repo, &target_gzt.blob);
    println!(
        "| target.gzt | not downloaded (the full document, format version 1: the server's) | {} | {} | {} | - |",
        full_sizes.0,
        opt(full_sizes.1),
        opt(full_sizes.2)
    );
    let target_sizes = print_stored(&client_gzt, "mesh + model (client form, split below)");
    for p in &pngs {
        let part = if p.name == "albedo.jpg" { "texture" } else { "model (maps)" };
        let s = print_stored(p, part);
        if p.name == "albedo.jpg" {
            ordinary += served(s);
        } else {
            overhead += served(s);
        }
    }

    // The target document split into its mesh and its model parts.
    let doc = |t: &TargetModel| encode_target(t).expect("encode target");
    let full = doc(&target);
    let (full_gz, full_br) = (gzip9(&full).len() as i64, brotli11(&full).len() as i64);
    let mesh_only = doc(&target_parts(&target, "model"));
    let (mesh_gz, mesh_br) = (gzip9(&mesh_only).len() as i64, brotli11(&mesh_only).len() as i64);
    let model_raw = full.len() as i64 - mesh_only.len() as i64;
    let (model_gz, model_br) = (full_gz - mesh_gz, full_br - mesh_br);
    println!();
    println!(
        "target.gzt by part (bytes a part adds to the document: the whole document minus one without it; the \
         compressed columns are the same differences of gzip -9 / brotli q11 sizes, so they are approximate)"
    );
    println!();
    println!("| part | what | raw bytes | gzip | brotli |");
    println!("| --- | --- | ---: | ---: | ---: |");
    println!(
        "| mesh + framing | positions, normals, UVs, triangles, names, camera, eyes, report | {} | {mesh_gz} | {mesh_br} |",
        mesh_only.len()
    );
    println!("| **model parts** | everything below | {model_raw} | {model_gz} | {model_br} |");
    let parts = [
        ("roles", "vertex roles (u8)"),
        ("rest_u", "rest u~, 2n f32"),
        ("depth_offset_mm", "depth offsets, n f32"),
        ("reduced.u0", "u~0, 2n f32"),
        ("reduced.u", "U~, 2n x k f32"),
        ("reduced.w", "W, k x 16 f32"),
        ("binding", "B (row starts, columns, weights)"),
        ("extrapolation", "neighbours, weights, blend, globe offsets"),
    ];
    for (part, what) in parts {
        let without = doc(&target_parts(&target, part));
        println!(
            "| {part} | {what} | {} | {} | {} |",
            full.len() - without.len(),
            full_gz - gzip9(&without).len() as i64,
            full_br - brotli11(&without).len() as i64
        );
    }
    // Split the client form's served bytes in proportion to the brotli split of the client form: its mesh part
    // is the client form of the same target with every vertex still (no model arrays, lashes, margins or
    // extrapolation).
    let mut stilled = target.clone();
    stilled.roles.fill(VertexRole::Still as u8);
    stilled.extrapolation = Extrapolation::empty(target.extrapolation.n_neighbors);
    stilled.lashes = Default::default();
    stilled.lid_margins = Default::default();
    let client_br = brotli11(&client_gzt.raw).len() as i64;
    let client_mesh_br = brotli11(&encode_client_target(&stilled).expect("encode stilled client form")).len() as i64;
    println!();
    println!(
        "client.gzt (format version 3) by part: mesh and framing {client_mesh_br}, model parts {} (brotli q11 of \
         the whole and of the same target with every vertex still); the full document's model parts above: {model_br}",
        client_br - client_mesh_br
    );
    let target_served = served(target_sizes) as f64;
    let model_share = (client_br - client_mesh_br) as f64 / client_br as f64;
    let target_model_served = (target_served * model_share).round() as u64;
    overhead += target_model_served;
    ordinary += served(target_sizes) - target_model_served;

    println!();
    println!("| total | served bytes | MB | paper MB | target | met |");
    println!("| --- | ---: | ---: | ---: | --- | --- |");
    println!(
        "| model overhead (model.gzm + client.gzt model parts + skull and globe maps) | {overhead} | {:.2} | {PAPER_OVERHEAD_MB} | < 0.5 MB compressed | {} ({:.1}x the target) |",
        mb(overhead),
        if overhead < TARGET_OVERHEAD_BYTES { "yes" } else { "no" },
        overhead as f64 / TARGET_OVERHEAD_BYTES as f64
    );
    println!(
        "| mesh and albedo (client.gzt mesh part + albedo.jpg) | {ordinary} | {:.2} | {:.1} | - | - |",
        mb(ordinary),
        PAPER_TOTAL_MB - PAPER_OVERHEAD_MB
    );
    println!(
        "| data, first download (raw {:.2} MB) | {data_served} | {:.2} | {PAPER_TOTAL_MB} | - | {:.2}x the paper |",
        mb(data_raw),
        mb(data_served),
        mb(data_served) / PAPER_TOTAL_MB
    );
    if let Some((raw, gz, br)) = wasm_br {
        println!(
            "| wasm, brotli q11 (gzip -9 {gz}; raw {raw}; served as the .br copy) | {br} | {:.2} | - | < 3 MB compressed | {} ({:.2}x the target; raw {:.2}x) |",
            mb(br),
            if br < TARGET_WASM_BYTES { "yes" } else { "no" },
            br as f64 / TARGET_WASM_BYTES as f64,
            raw as f64 / TARGET_WASM_BYTES as f64
        );
        println!(
            "| everything (data served + wasm and js brotli; raw {:.2} MB) | {} | {:.2} | {PAPER_TOTAL_MB} | - | - |",
            mb(data_raw + code_raw),
            data_served + code_br,
            mb(data_served + code_br)
        );
    }

    // What would bring the model overhead down further (estimates; the maps' formats are unchanged).
    println!();
    println!(
        "what would shrink the model overhead (estimates: re-encoded here with the server's PNG settings; brotli q9 as the server stores it)"
    );
    println!();
    println!("| change | now (served) | after (brotli of the new bytes, or PNG) | saved |");
    println!("| --- | ---: | ---: | ---: |");
    let br9 = |b: &[u8]| {
        let params = brotli::enc::BrotliEncoderParams { quality: 9, lgwin: 22, ..Default::default() };
        let mut o = Vec::new();
        brotli::enc::BrotliCompress(&mut &b[..], &mut o, &params).expect("brotli");
        (o.len() as u64).min(b.len() as u64)
    };
    let served_of = |name: &str| served(stored_sizes(&repo, &pngs.iter().find(|p| p.name == name).expect("map").blob));
    let decode = |name: &str| {
        image::load_from_memory_with_format(
            &pngs.iter().find(|p| p.name == name).expect("map").raw,
            image::ImageFormat::Png,
        )
        .expect("baked png")
    };
    let mut after_total = served(model_sizes) + served_of("globe_depth_left.png") + served_of("globe_depth_right.png");
    let normal = decode("skull_normal.png");
    let depth = decode("skull_depth.png");
    let resize =
        |img: &image::DynamicImage, side: u32| img.resize_exact(side, side, image::imageops::FilterType::Triangle);
    let normal8 = encode_png(&image::DynamicImage::ImageRgb8(normal.to_rgb8()));
    // The target's normal map is stored at 8 bits already (bake::stored_bits): re-encoding it changes nothing.
    let normal8_side = format!("{}x{}", normal.width(), normal.height());
    let depth_512 = encode_png(&resize(&depth, 512));
    let (n_now, d_now) = (served_of("skull_normal.png"), served_of("skull_depth.png"));
    let est =
        |label: &str, now: u64, after: u64| println!("| {label} | {now} | {after} | {} |", now as i64 - after as i64);
    est(&format!("skull normal map 8-bit RGB, {normal8_side} (as stored)"), n_now, br9(&normal8));
    // For scale only: coarser depth maps miss the transfer's 0.05 mm lift error bound on the face
    // (transfer::SkullMapSizing), so the transfer keeps the full map's texels.
    est("skull depth map 16-bit resized to 512^2 (over the lift error bound)", d_now, br9(&depth_512));
    after_total += br9(&normal8) + br9(&depth_512);
    println!(
        "| both (model.gzm, client.gzt and the globe maps as now) | {overhead} | {} | {} |",
        after_total + target_model_served,
        overhead as i64 - (after_total + target_model_served) as i64
    );
    println!();
    println!(
        "targets: model overhead < {:.1} MB compressed: {:.2} MB now, {:.2} MB with all of these; \
         wasm < {:.1} MB compressed",
        mb(TARGET_OVERHEAD_BYTES),
        mb(overhead),
        mb(after_total + target_model_served),
        mb(TARGET_WASM_BYTES)
    );
    println!();
    println!("cargo bench --bench client");
    let _ = std::fs::remove_dir_all(&store_dir);
}
