//! The `gazeskin` command: run the model server, record a capture set with the virtual actor, fit a model from
//! a capture set, and inspect a model.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};

use gazeskin_pipeline::capture::actor::{ActorConfig, VirtualActor};
use gazeskin_pipeline::capture::{decode_capture, encode_capture, encode_capture_json};
use gazeskin_pipeline::fit::{FitConfig, Ridge, fit_with_progress};
use gazeskin_pipeline::progress::Progress;
use gazeskin_server::http::{ServerConfig, serve};
use gazeskin_server::store::fsutil::write_atomic;
use gazeskin_shared::format::size_report;
use gazeskin_shared::model::{ErrorStat, FitReport};
use gazeskin_shared::{SubjectModel, decode_model, encode_model};

#[derive(Parser, Debug)]
#[command(name = "gazeskin", version, about = "Gaze-driven animation of the eye region: capture, fit, inspect")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Run the model server (REST API and the browser client), with the built-in default subject.
    Serve(ServeArgs),
    /// Record a capture session of the virtual actor and write it as a capture set.
    Capture {
        /// Output file: `.json` writes JSON, anything else MessagePack.
        #[arg(long, short)]
        out: PathBuf,
        /// Seed of the subject, its targets and its noise.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Tracking noise, standard deviation per coordinate (mm).
        #[arg(long, default_value_t = 0.05)]
        noise_mm: f32,
        /// Spline control points per lid (the paper uses 17 to 22).
        #[arg(long, default_value_t = 19)]
        control_points: usize,
        /// Skin mesh grid spacing (mm); 2.9 gives about 1000 vertices.
        #[arg(long, default_value_t = 2.9)]
        spacing_mm: f32,
    },
    /// Fit a model (aperture, eyelid shape, skin motion, PCA) from a capture set and print the fit report.
    Fit {
        /// Capture set (MessagePack or JSON, as `gazeskin capture` writes).
        #[arg(long, short)]
        capture: PathBuf,
        /// Output model document (`.gzm`).
        #[arg(long, short)]
        out: PathBuf,
        /// Also write the reduced model (what the browser client downloads) here.
        #[arg(long)]
        reduced_out: Option<PathBuf>,
        /// Fraction of the variance of M L g the principal components must explain.
        #[arg(long, default_value_t = FitConfig::default().variance_threshold)]
        variance: f64,
        /// Ridge weight on standardized inputs, or `auto` for cross-validation.
        #[arg(long, default_value = "auto")]
        ridge: String,
        /// Hold out every n-th frame for the report.
        #[arg(long, default_value_t = 5)]
        held_out_every: usize,
    },
    /// Print a model's fit report and sizes.
    Report {
        /// Model document (`.gzm`).
        model: PathBuf,
    },
}

/// The options of `gazeskin serve`.
#[derive(clap::Args, Debug)]
struct ServeArgs {
    /// Address to listen on.
    #[arg(long, env = "GAZESKIN_ADDR", default_value = "127.0.0.1:8080")]
    addr: std::net::SocketAddr,
    /// Data directory (subjects, artifacts, jobs); created when missing.
    #[arg(long, env = "GAZESKIN_DATA_DIR", default_value = "data")]
    data_dir: PathBuf,
    /// Store subjects, targets, jobs and blobs in an S3-compatible bucket, `s3://BUCKET/PREFIX`, instead of
    /// the data directory (which then holds only staged uploads); configured by the standard AWS variables
    /// (AWS_ENDPOINT_URL, AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY, AWS_REGION, AWS_ALLOW_HTTP). Several
    /// servers may share one bucket.
    #[arg(long, env = "GAZESKIN_STORE", value_parser = parse_store)]
    store: Option<gazeskin_server::store::s3::S3Config>,
    /// Directory of the browser client's files served at `/`.
    #[arg(long, env = "GAZESKIN_STATIC_DIR")]
    static_dir: Option<PathBuf>,
    /// Build jobs that may run at once.
    #[arg(long, default_value_t = 2)]
    max_jobs: usize,
    /// Resolution of the baked skull and normal maps (texels per side).
    #[arg(long, default_value_t = 1024)]
    texture_resolution: u32,
    /// Largest upload in MiB: a capture set, or a character mesh with its landmarks.
    #[arg(long, default_value_t = 64)]
    max_upload_mib: usize,
    /// Most vertices of an uploaded character mesh.
    #[arg(long, default_value_t = 500_000)]
    max_mesh_vertices: usize,
    /// Most faces of an uploaded character mesh.
    #[arg(long, default_value_t = 1_000_000)]
    max_mesh_faces: usize,
    /// Most MiB of upload bodies in flight across requests (503 with Retry-After beyond).
    #[arg(long, default_value_t = 256)]
    max_uploads_in_flight_mib: usize,
    /// Most connections served at once (a few more get 503; the rest are closed).
    #[arg(long, default_value_t = 1024)]
    max_connections: usize,
    /// Seconds a connection may take to send a request head; idle keep-alive connections close after it.
    #[arg(long, default_value_t = 10)]
    header_timeout_s: u64,
    /// Seconds a connection with a request in progress may move no bytes before it is dropped.
    #[arg(long, default_value_t = 60)]
    idle_timeout_s: u64,
    /// Do not build the default subject from the virtual actor.
    #[arg(long)]
    no_default_subject: bool,
    /// Do not bind the default head (target `head`) to the default subject.
    #[arg(long)]
    no_default_head: bool,
    /// Do not bind the ICT-FaceKit face (target `face`) to the default subject.
    #[arg(long)]
    no_default_face: bool,
}

fn main() -> Result<()> {
    let cli = Cli::parse();
    match cli.command {
        Command::Serve(args) => {
            tracing_subscriber::fmt()
                .with_env_filter(
                    tracing_subscriber::EnvFilter::try_from_default_env()
                        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
                )
                .init();
            let config = serve_config(args);
            let runtime = tokio::runtime::Builder::new_multi_thread().enable_all().build()?;
            runtime.block_on(serve(config))
        }
        Command::Capture { out, seed, noise_mm, control_points, spacing_mm } => {
            let config = ActorConfig {
                seed,
                tracking_noise_mm: noise_mm,
                n_control_points: control_points,
                skin_spacing_mm: spacing_mm,
                ..ActorConfig::default()
            };
            capture(&out, config)
        }
        Command::Fit { capture, out, reduced_out, variance, ridge, held_out_every } => {
            let ridge = parse_ridge(&ridge)?;
            if !(variance > 0.0 && variance <= 1.0) {
                bail!("--variance is {variance}; it must be in (0, 1], for example 0.999");
            }
            let config = FitConfig { variance_threshold: variance, ridge, held_out_every, ..FitConfig::default() };
            fit(&capture, &out, reduced_out.as_deref(), &config)
        }
        Command::Report { model } => {
            let bytes = std::fs::read(&model).with_context(|| format!("cannot read {}", model.display()))?;
            let m = decode_model(&bytes).with_context(|| format!("{} is not a usable model", model.display()))?;
            print_report(&m)
        }
    }
}

/// The server's configuration from the options of `gazeskin serve`.
fn serve_config(args: ServeArgs) -> ServerConfig {
    let mut config = ServerConfig::new();
    config.addr = args.addr;
    config.data_dir = args.data_dir;
    if let Some(s3) = args.store {
        config.store = gazeskin_server::store::StoreConfig::S3(s3);
    }
    if let Some(dir) = args.static_dir {
        config.static_dir = dir;
    }
    let limits = &mut config.limits;
    limits.max_concurrent_jobs = args.max_jobs.max(1);
    limits.max_capture_bytes = args.max_upload_mib.clamp(1, 4096) << 20;
    limits.max_mesh_vertices = args.max_mesh_vertices.max(3);
    limits.max_mesh_faces = args.max_mesh_faces.max(1);
    limits.max_upload_bytes_in_flight = args.max_uploads_in_flight_mib.clamp(1, 1 << 20) << 20;
    limits.max_connections = args.max_connections.max(1);
    limits.header_read_timeout = std::time::Duration::from_secs(args.header_timeout_s.max(1));
    limits.idle_timeout = std::time::Duration::from_secs(args.idle_timeout_s.max(1));
    config.build.bake.resolution = args.texture_resolution;
    config.default_subject = !args.no_default_subject;
    config.default_head = !args.no_default_head;
    config.default_face = !args.no_default_face;
    config
}

/// `--store`: an `s3://BUCKET/PREFIX` url.
fn parse_store(s: &str) -> Result<gazeskin_server::store::s3::S3Config, String> {
    gazeskin_server::store::s3::S3Config::from_url(s).map_err(|e| e.message)
}

fn parse_ridge(s: &str) -> Result<Ridge> {
    if s == "auto" {
        return Ok(Ridge::Auto);
    }
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(Ridge::Fixed(v)),
        _ => bail!("--ridge is {s:?}; give `auto` or a non-negative number such as 1e-3"),
    }
}

fn capture(out: &Path, config: ActorConfig) -> Result<()> {
    let t = Instant::now();
    let actor = VirtualActor::new(config).map_err(anyhow::Error::msg).context("bad capture settings")?;
    let set = actor.capture();
    let json = out.extension().is_some_and(|e| e == "json");
    let bytes = if json { encode_capture_json(&set)? } else { encode_capture(&set)? };
    write_atomic(out, &bytes).with_context(|| format!("cannot write {}", out.display()))?;
    println!(
        "wrote {}: subject {}, {} frames, {} skin vertices, {} control points per lid, noise {} mm, {} bytes, {:.2} s",
        out.display(),
        set.subject,
        set.frames.len(),
        set.skin.n_vertices,
        set.n_control_points,
        set.tracking_noise_mm,
        bytes.len(),
        t.elapsed().as_secs_f64()
    );
    Ok(())
}

fn fit(capture: &Path, out: &Path, reduced_out: Option<&Path>, config: &FitConfig) -> Result<()> {
    let bytes = std::fs::read(capture).with_context(|| format!("cannot read {}", capture.display()))?;
    let set = decode_capture(&bytes).with_context(|| format!("{} is not a usable capture set", capture.display()))?;
    let t = Instant::now();
    let mut last = String::new();
    let mut report = |stage: &str, _fraction: f32| {
        if last != stage {
            eprintln!("fit: {stage} ({:.2} s)", t.elapsed().as_secs_f64());
            last = stage.to_string();
        }
    };
    let model = fit_with_progress(&set, config, &mut Progress::new(&mut report, &|| false))?;
    eprintln!("fit: done ({:.2} s)", t.elapsed().as_secs_f64());
    let doc = encode_model(&model)?;
    write_atomic(out, &doc).with_context(|| format!("cannot write {}", out.display()))?;
    println!("wrote {} ({} bytes)", out.display(), doc.len());
    if let Some(path) = reduced_out {
        let reduced = encode_model(&model.to_reduced())?;
        write_atomic(path, &reduced).with_context(|| format!("cannot write {}", path.display()))?;
        println!("wrote {} ({} bytes, reduced)", path.display(), reduced.len());
    }
    print_report(&model)
}

fn print_report(model: &SubjectModel) -> Result<()> {
    let r: &FitReport = &model.report;
    println!("subject {}: {} skin vertices", model.name, model.n_vertices());
    println!(
        "frames: {} fitted, {} held out; declared tracking noise {} mm; ridge lambda lids {:.0e}, skin {:.0e}",
        r.n_train_frames, r.n_held_out_frames, r.declared_tracking_noise_mm, r.ridge_lambda_lids, r.ridge_lambda_skin
    );
    println!();
    println!("| held-out error | RMS (mm) | max (mm) |");
    println!("| --- | --- | --- |");
    let row = |name: &str, e: &ErrorStat| println!("| {name} | {:.3} | {:.3} |", e.rms_mm, e.max_mm);
    row("aperture A (g4, g5)", &r.aperture);
    row("eyelid shape L (control points)", &r.lid_shape);
    row("skin motion M (from measured l)", &r.skin_motion);
    row("full path g -> l -> u", &r.full_path);
    row("reduced path u0 + U W g", &r.reduced_path);
    for k in &r.reduced_path_by_kind {
        row(&format!("  reduced path, {} frames ({})", k.kind, k.n_frames), &k.reduced_path);
    }
    println!();
    let p = &r.pca;
    println!(
        "PCA: k = {} components for {:.2} % of the variance of M L g; truncation RMS {:.3} mm",
        p.n_components,
        100.0 * p.variance_threshold,
        p.truncation_rms_mm
    );
    let cumulative: Vec<String> = p.cumulative_explained_variance.iter().take(8).map(|v| format!("{:.4}", v)).collect();
    println!("cumulative explained variance (1..8 components): {}", cumulative.join(" "));
    println!(
        "gaze and aperture only (the paper's case), 4 components explain {:.4}",
        p.gaze_aperture_only_explained_at_4
    );
    let c = &r.closure;
    match (c.reduced_max_gap_mm, c.full_max_gap_mm) {
        (Some(reduced), Some(full)) => println!(
            "lid closure: largest gap between the margins at closing 0 and AU43 {reduced:.3} mm reduced path \
             ({}), {full:.3} mm full path (negative: the lids press together)",
            c.worst_pose
        ),
        _ => println!("lid closure: not measured (the skin has no fissure loop around each eye)"),
    }
    let full = size_report(model)?;
    let reduced = size_report(&model.to_reduced())?;
    println!();
    println!(
        "sizes: full document {} bytes, reduced (client) {} bytes; f16 storage would save {} and {} bytes",
        full.encoded_bytes,
        reduced.encoded_bytes,
        full.f16_saving_bytes(),
        reduced.f16_saving_bytes()
    );
    Ok(())
}
