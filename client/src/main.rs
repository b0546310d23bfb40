//! Native entry of the client: `gazeskin-client render` downloads a target from a gazeskin server and renders
//! stills or frame sequences offscreen (lavapipe or llvmpipe where there is no GPU); `sheet` renders the
//! standard poses of a target into one contact sheet and prints their roles figures.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::{Args, Parser, Subcommand, ValueEnum};
use gazeskin_client::assets::decode_target_files;
use gazeskin_client::controls::Controls;
use gazeskin_client::drive::Drive;
use gazeskin_client::headless::Headless;
use gazeskin_client::passes::MSAA_SAMPLES;
use gazeskin_client::renderer::{
    FrameInput, Framing, NECK_PIVOT_MM, Parts, ScatterSettings, SceneAssets, Shading, View,
};
use gazeskin_client::sequence::{SaliencyFrames, SequenceConfig, render_sequence};
use gazeskin_client::sheet::{STANDARD_POSES, SheetScene, figures_table, lid_edge_deviation_mm, render_sheet};
use gazeskin_shared::anim::tracker::ScreenGeometry;
use gazeskin_shared::anim::{BlinkContext, LiveLinkOptions};
use gazeskin_shared::model::{ApertureModel, EyeGeometry};
use gazeskin_shared::texture::TextureInfo;
use gazeskin_shared::{ActionUnit, Expression, decode_model};

#[derive(Parser)]
#[command(name = "gazeskin-client", about = "Render gaze-driven eye-region animation from a gazeskin server")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Render a still, a horizontal gaze sweep (--frames) or a driver (--driver) as a PNG sequence.
    Render(Box<RenderArgs>),
    /// Render the standard poses (rest, gaze +-25 horizontal and +-20 vertical, closing 0.5 and 0, surprise,
    /// AU4) zoomed on the eyes into one contact sheet, and print each pose's roles figures.
    Sheet(SheetArgs),
}

/// How pixels are coloured.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum ShadingArg {
    /// Lit skin and eyes.
    Lit,
    /// Unlit flat colours per part: skin red, globes green, lashes blue, anything else white, background black.
    Roles,
}

/// How the camera frames the head.
#[derive(Clone, Copy, Debug, ValueEnum)]
enum FramingArg {
    /// The eye region close up.
    Eyes,
    /// The whole face, forehead to chin.
    Face,
}

impl From<FramingArg> for Framing {
    fn from(f: FramingArg) -> Framing {
        match f {
            FramingArg::Eyes => Framing::Eyes,
            FramingArg::Face => Framing::Face,
        }
    }
}

impl From<ShadingArg> for Shading {
    fn from(s: ShadingArg) -> Shading {
        match s {
            ShadingArg::Lit => Shading::Lit,
            ShadingArg::Roles => Shading::Roles,
        }
    }
}

// Where a target comes from, as both commands take it.
#[derive(Args)]
struct SourceArgs {
    /// Server base URL.
    #[arg(long, default_value = "http://127.0.0.1:8080", env = "GAZESKIN_SERVER")]
    server: String,
    /// Subject id.
    #[arg(long, default_value = "default")]
    subject: String,
    /// Target id (a character bound to the subject): `face` the ICT-FaceKit face, `head` the procedural head.
    #[arg(long, default_value = "face")]
    target: String,
}

impl From<SourceArgs> for Source {
    fn from(a: SourceArgs) -> Source {
        Source { base: a.server.trim_end_matches('/').to_string(), subject: a.subject, target: a.target }
    }
}

/// On or off.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
enum Switch {
    On,
    Off,
}

// How the eyes and edges look, as both commands take it.
#[derive(Args, Clone, Copy)]
struct LookArgs {
    /// Eyelashes (the mesh's own, else grown on its lid margins).
    #[arg(long, value_enum, default_value_t = Switch::On)]
    lashes: Switch,
    /// Pupil diameter (mm, 2 to 8); default: set by the scene's light.
    #[arg(long)]
    pupil_mm: Option<f32>,
    /// Anti-aliasing of lit frames: 4x MSAA, or off (one sample per pixel).
    #[arg(long, value_enum, default_value_t = Switch::On)]
    msaa: Switch,
    /// Subsurface scattering of the skin (separable SSS).
    #[arg(long, value_enum, default_value_t = Switch::On)]
    sss: Switch,
    /// Wrinkles where the action units fold the skin.
    #[arg(long, value_enum, default_value_t = Switch::On)]
    wrinkles: Switch,
}

impl LookArgs {
    /// Checks the values.
    fn check(self) -> Result<LookArgs> {
        if let Some(d) = self.pupil_mm
            && !(2.0..=8.0).contains(&d)
        {
            bail!("--pupil-mm {d}: a pupil is 2 to 8 mm across");
        }
        Ok(self)
    }

    /// Sets them on the renderer.
    fn apply(self, renderer: &mut gazeskin_client::renderer::Renderer) {
        renderer.set_parts(Parts { lashes: self.lashes == Switch::On, ..Parts::default() });
        renderer.set_pupil_mm(self.pupil_mm);
        renderer.set_lit_samples(if self.msaa == Switch::On { MSAA_SAMPLES } else { 1 });
        renderer.set_scatter(ScatterSettings { on: self.sss == Switch::On, ..renderer.scatter() });
        renderer.set_wrinkles(self.wrinkles == Switch::On);
    }
}

// The arguments of `sheet`.
#[derive(Args)]
struct SheetArgs {
    #[command(flatten)]
    source: SourceArgs,
    #[command(flatten)]
    look: LookArgs,
    /// Width of one cell.
    #[arg(long, default_value_t = 640)]
    cell_width: u32,
    /// Height of one cell.
    #[arg(long, default_value_t = 320)]
    cell_height: u32,
    /// Shading of the sheet's cells.
    #[arg(long, value_enum, default_value_t = ShadingArg::Lit)]
    shading: ShadingArg,
    /// Output PNG.
    #[arg(short, long, default_value = "sheet.png")]
    output: PathBuf,
}

// The arguments of `render` as clap reads them; `RenderConfig::try_from_args` checks and types them.
#[derive(Args)]
struct RenderArgs {
    #[command(flatten)]
    source: SourceArgs,
    #[command(flatten)]
    look: LookArgs,
    /// Horizontal gaze (degrees, positive to the character's left).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    horizontal_deg: f32,
    /// Vertical gaze (degrees, positive up).
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    vertical_deg: f32,
    /// Closing factor c: 1 open, 0 closed.
    #[arg(long, default_value_t = 1.0)]
    closing: f32,
    /// The left eye's (the character's own) closing factor, in place of --closing for it: a wink is
    /// --closing-left 0.
    #[arg(long)]
    closing_left: Option<f32>,
    /// The right eye's closing factor alone, in place of --closing for it.
    #[arg(long)]
    closing_right: Option<f32>,
    /// Action units as NUMBER=STRENGTH (e.g. 4=0.8), repeatable.
    #[arg(long = "au")]
    action_units: Vec<String>,
    /// Expression preset (surprise, anger, fear, ...), at --intensity.
    #[arg(long)]
    expression: Option<String>,
    /// Expression intensity in [0, 1].
    #[arg(long, default_value_t = 1.0)]
    intensity: f32,
    /// Head yaw (degrees); the eyes keep fixating.
    #[arg(long, default_value_t = 0.0, allow_negative_numbers = true)]
    head_yaw_deg: f32,
    /// Skin deformation off (only the globes move).
    #[arg(long)]
    no_deformation: bool,
    /// Shading: lit, or roles (flat colours per part, no anti-aliasing).
    #[arg(long, value_enum, default_value_t = ShadingArg::Lit)]
    shading: ShadingArg,
    /// Framing: the eye region close up, or the whole face.
    #[arg(long, value_enum, default_value_t = FramingArg::Eyes)]
    framing: FramingArg,
    /// Image width.
    #[arg(long, default_value_t = 1280)]
    width: u32,
    /// Image height.
    #[arg(long, default_value_t = 720)]
    height: u32,
    /// Frames of a sweep from -30 to +30 degrees horizontal; 0 renders one still.
    #[arg(long, default_value_t = 0)]
    frames: u32,
    /// Render a driver as a PNG sequence instead: interactive (procedural eyes looking at the gaze angles),
    /// cutscene, tracker, livelink or saliency; --input names its file.
    #[arg(long)]
    driver: Option<String>,
    /// The driver's input: keyframe JSON, tracker CSV/TSV, Live Link CSV, or for saliency an image or a
    /// directory of frames (PNG or JPEG).
    #[arg(long)]
    input: Option<PathBuf>,
    /// Frames per second of a saliency frame directory: it plays at its own rate, whatever --fps renders at.
    #[arg(long, default_value_t = 30.0)]
    input_fps: f64,
    /// Frames per second of a Live Link take's timecodes; default: detected from them.
    #[arg(long)]
    timecode_fps: Option<f64>,
    /// Live Link: the EyeBlink value of an open eye (the lids start closing above it).
    #[arg(long, default_value_t = LiveLinkOptions::default().blink_open_at)]
    blink_open_at: f32,
    /// Live Link: the EyeBlink value of a closed eye (ARKit rarely reports 1).
    #[arg(long, default_value_t = LiveLinkOptions::default().blink_closed_at)]
    blink_closed_at: f32,
    /// The screen an eye-tracker recording in pixels was made on, e.g. "1024x768 px, 0.38x0.30 m, viewing
    /// distance 0.67 m" (default: the file's "# screen ..." comment line).
    #[arg(long)]
    screen_geometry: Option<String>,
    /// What the character is doing, which sets its blink rate: rest, conversation, reading or screen-work.
    #[arg(long, default_value = "rest")]
    blink_context: String,
    /// Frames per second of a driver sequence.
    #[arg(long, default_value_t = 30.0)]
    fps: f64,
    /// Length (s) of a driver sequence; default: the recording's or clip's length, else 5 s.
    #[arg(long)]
    duration_s: Option<f64>,
    /// Output PNG (a still) or directory (a sequence, frame_0000.png ...).
    #[arg(short, long, default_value = "frame.png")]
    output: PathBuf,
}

/// Where the target comes from.
struct Source {
    /// Server base URL, without a trailing slash.
    base: String,
    subject: String,
    target: String,
}

/// A driver and its input file.
enum DriverKind {
    /// Procedural eyes looking at the gaze angles.
    Interactive,
    Cutscene(PathBuf),
    Tracker(PathBuf),
    LiveLink(PathBuf),
    /// An image, or a directory of PNG frames.
    Saliency(PathBuf),
}

/// A driver rendered at a frame rate.
struct DriverJob {
    kind: DriverKind,
    fps: f64,
    /// Default: the recording's or clip's length, else 5 s.
    duration_s: Option<f64>,
    /// Frame rate of a saliency frame directory.
    input_fps: f64,
    /// How a Live Link take is read (timecode rate, blink thresholds).
    live_link: LiveLinkOptions,
    /// The screen of an eye-tracker recording (`None`: from the file).
    screen: Option<ScreenGeometry>,
    /// The procedural eyes' blink rate.
    blink_context: BlinkContext,
}

/// What `render` draws.
enum Job {
    /// One still at the gaze angles, written to the output PNG.
    Still,
    /// `n_frames` of a horizontal sweep from -30 to +30 degrees, into the output directory.
    Sweep { n_frames: u32 },
    /// A driver, into the output directory.
    Driver(DriverJob),
}

/// A checked `render` command.
struct RenderConfig {
    source: Source,
    /// Closing, head rotation, action units and expression; the fixation is set per job.
    controls: Controls,
    horizontal_deg: f32,
    vertical_deg: f32,
    deformation: bool,
    shading: Shading,
    framing: Framing,
    look: LookArgs,
    width: u32,
    height: u32,
    output: PathBuf,
    job: Job,
}

impl DriverKind {
    /// The driver named `name`, with its input (all but interactive need one).
    fn try_from_args(name: &str, input: Option<PathBuf>) -> Result<DriverKind> {
        let needs_input = |input: Option<PathBuf>| input.with_context(|| format!("--driver {name} needs --input FILE"));
        Ok(match name {
            "interactive" => DriverKind::Interactive,
            "cutscene" => DriverKind::Cutscene(needs_input(input)?),
            "tracker" => DriverKind::Tracker(needs_input(input)?),
            "livelink" => DriverKind::LiveLink(needs_input(input)?),
            "saliency" => DriverKind::Saliency(input.context("--driver saliency needs --input IMAGE or DIRECTORY")?),
            other => bail!("unknown driver {other}; use interactive, cutscene, tracker, livelink or saliency"),
        })
    }

    /// The name `--driver` takes.
    fn name(&self) -> &'static str {
        match self {
            DriverKind::Interactive => "interactive",
            DriverKind::Cutscene(_) => "cutscene",
            DriverKind::Tracker(_) => "tracker",
            DriverKind::LiveLink(_) => "livelink",
            DriverKind::Saliency(_) => "saliency",
        }
    }
}

/// One `--au NUMBER=STRENGTH`.
fn parse_action_unit(arg: &str) -> Result<(ActionUnit, f32)> {
    let (n, s) = arg.split_once('=').with_context(|| format!("--au {arg}: write NUMBER=STRENGTH, e.g. 4=0.8"))?;
    let au = n
        .trim()
        .parse()
        .ok()
        .and_then(ActionUnit::try_from_facs_number)
        .with_context(|| format!("--au {arg}: the action units are 1, 2, 4, 5, 43 and 44"))?;
    Ok((au, s.trim().parse().with_context(|| format!("--au {arg}: strength not a number"))?))
}

impl RenderConfig {
    /// Checks the arguments: action units, expression, driver and output.
    fn try_from_args(args: RenderArgs) -> Result<RenderConfig> {
        let mut controls = Controls {
            closing: [args.closing_left.unwrap_or(args.closing), args.closing_right.unwrap_or(args.closing)],
            head_rotation: glam::Quat::from_rotation_y(args.head_yaw_deg.to_radians()),
            ..Default::default()
        };
        for a in &args.action_units {
            let (au, strength) = parse_action_unit(a)?;
            controls.action_units[au.idx()] = strength;
        }
        if let Some(name) = &args.expression {
            let e = Expression::try_from_name(name).with_context(|| {
                let names: Vec<_> = Expression::ALL.iter().map(|e| e.name()).collect();
                format!("unknown expression {name}; use one of {}", names.join(", "))
            })?;
            controls.expression = Some((e, args.intensity));
        }
        let job = match &args.driver {
            Some(name) => {
                if !(args.input_fps.is_finite() && args.input_fps > 0.0) {
                    bail!("--input-fps {} is not a frame rate; give the frames per second, e.g. 25", args.input_fps);
                }
                if let Some(f) = args.timecode_fps.filter(|f| !(f.is_finite() && *f > 0.0)) {
                    bail!("--timecode-fps {f} is not a frame rate; give the take's frames per second, e.g. 30");
                }
                let screen = match &args.screen_geometry {
                    None => None,
                    Some(g) => Some(ScreenGeometry::try_from_comment(&format!("screen {g}")).with_context(|| {
                        format!(
                            "--screen-geometry \"{g}\": write WxH px, AxB m (or cm, mm), viewing distance D m, e.g. \
                             \"1024x768 px, 0.38x0.30 m, viewing distance 0.67 m\""
                        )
                    })?),
                };
                let live_link = LiveLinkOptions {
                    fps: args.timecode_fps,
                    blink_open_at: args.blink_open_at,
                    blink_closed_at: args.blink_closed_at,
                    ..LiveLinkOptions::default()
                };
                let blink_context = BlinkContext::try_from_name(&args.blink_context).with_context(|| {
                    let names: Vec<_> = BlinkContext::ALL.iter().map(|c| c.name()).collect();
                    format!("unknown --blink-context {}; use one of {}", args.blink_context, names.join(", "))
                })?;
                Job::Driver(DriverJob {
                    kind: DriverKind::try_from_args(name, args.input)?,
                    fps: args.fps,
                    duration_s: args.duration_s,
                    input_fps: args.input_fps,
                    live_link,
                    screen,
                    blink_context,
                })
            }
            None if args.frames == 0 => Job::Still,
            None if args.output.extension().is_some_and(|e| e == "png") => {
                bail!("--frames writes a sequence: give a directory as --output, not {}", args.output.display())
            }
            None => Job::Sweep { n_frames: args.frames },
        };
        Ok(RenderConfig {
            source: args.source.into(),
            controls,
            horizontal_deg: args.horizontal_deg,
            vertical_deg: args.vertical_deg,
            deformation: !args.no_deformation,
            shading: args.shading.into(),
            framing: args.framing.into(),
            look: args.look.check()?,
            width: args.width,
            height: args.height,
            output: args.output,
            job,
        })
    }
}

fn get(url: &str) -> Result<Vec<u8>> {
    let mut response = ureq::get(url).call().with_context(|| format!("GET {url}"))?;
    response.body_mut().with_config().limit(256 << 20).read_to_vec().with_context(|| format!("reading {url}"))
}

/// Downloads the subject's model (for its aperture model) and the target with its image files (PNG maps, JPEG
/// albedo and skin detail).
fn download(source: &Source) -> Result<(ApertureModel, SceneAssets)> {
    let Source { base, subject, target } = source;
    let subject_model = decode_model(&get(&format!("{base}/api/subjects/{subject}/model"))?)
        .context("the subject's model is not readable")?;
    let description: serde_json::Value =
        serde_json::from_slice(&get(&format!("{base}/api/subjects/{subject}/targets/{target}"))?)
            .context("the target's description is not JSON")?;
    let model = get(&format!("{base}/api/subjects/{subject}/targets/{target}/model"))?;
    let infos: Vec<TextureInfo> = serde_json::from_value(description["textures"].clone())
        .context("the target's description has no texture infos")?;
    let mut files = Vec::new();
    for a in description["artifacts"].as_array().context("the target's description lists no files")? {
        let (Some(name), Some(url)) = (a["name"].as_str(), a["immutable_url"].as_str().or(a["url"].as_str())) else {
            bail!("a file of the target's description has no name or URL: {a}");
        };
        if name.ends_with(".png") || name.ends_with(".jpg") {
            files.push((name.to_string(), get(&format!("{base}{url}"))?));
        }
    }
    Ok((subject_model.aperture, decode_target_files(&model, &infos, &files)?))
}

/// Renders the driver as a PNG sequence into `config.output`.
fn render_driver(
    headless: &mut Headless,
    config: &RenderConfig,
    job: &DriverJob,
    centres: [glam::Vec3; 2],
    aperture: &ApertureModel,
) -> Result<()> {
    let read = |path: &Path| std::fs::read_to_string(path).with_context(|| format!("cannot read {}", path.display()));
    let mut controls = config.controls.clone();
    let mut drive = Drive::new(centres, 1);
    drive.set_blink_context(job.blink_context);
    let mut frames_in = None;
    let mut warnings = Vec::new();
    match &job.kind {
        DriverKind::Interactive => {
            controls.fixation_mm =
                Controls::look_at_angles(config.horizontal_deg.to_radians(), config.vertical_deg.to_radians(), 600.0);
        }
        DriverKind::Cutscene(path) => drive.cutscene(&read(path)?)?,
        DriverKind::Tracker(path) => warnings = drive.tracker_on(&read(path)?, job.screen)?,
        DriverKind::LiveLink(path) => warnings = drive.live_link_with(&read(path)?, &job.live_link)?,
        DriverKind::Saliency(path) => {
            let f = SaliencyFrames::open(path, job.input_fps)?;
            let (w, h) = f.size();
            drive.saliency(w, h, path.is_dir())?;
            frames_in = Some(f);
        }
    }
    for w in &warnings {
        eprintln!("warning: {}: {w}", job.kind.name());
    }
    let sequence = SequenceConfig {
        fps: job.fps,
        duration_s: job.duration_s.or(drive.duration_s()).unwrap_or(5.0),
        width: config.width,
        height: config.height,
        deformation: config.deformation,
        framing: config.framing,
    };
    let n = render_sequence(headless, &mut drive, frames_in.as_mut(), &controls, aperture, &sequence, &config.output)?;
    println!("{n} frames of the {} driver in {}", job.kind.name(), config.output.display());
    Ok(())
}

/// Renders one frame at horizontal gaze `h_deg` (and the vertical angle of `config`) to the PNG `path`.
fn render_at(
    headless: &mut Headless,
    config: &RenderConfig,
    (eyes, aperture): (&[EyeGeometry; 2], &ApertureModel),
    h_deg: f32,
    path: &Path,
) -> Result<()> {
    let mut controls = config.controls.clone();
    controls.fixation_mm = Controls::look_at_angles(h_deg.to_radians(), config.vertical_deg.to_radians(), 600.0);
    let g = controls.gaze(eyes, aperture, NECK_PIVOT_MM);
    let mut view = View::framed(config.framing, config.width as f32 / config.height as f32);
    view.head_rotation = controls.head_rotation;
    let input = FrameInput { gaze: &g, deformation: config.deformation, view };
    let png = headless.render_png(&input, config.width, config.height)?;
    std::fs::write(path, png).with_context(|| format!("cannot write {}", path.display()))
}

/// Renders `n_frames` of a horizontal sweep from -30 to +30 degrees into the directory `config.output`.
fn render_sweep(
    headless: &mut Headless,
    config: &RenderConfig,
    subject: (&[EyeGeometry; 2], &ApertureModel),
    n_frames: u32,
) -> Result<()> {
    let output = &config.output;
    std::fs::create_dir_all(output).with_context(|| format!("cannot create {}", output.display()))?;
    for f in 0..n_frames {
        let t = if n_frames > 1 { f as f32 / (n_frames - 1) as f32 } else { 0.5 };
        render_at(headless, config, subject, -30.0 + 60.0 * t, &output.join(format!("frame_{f:04}.png")))?;
    }
    println!("{} frames in {}", n_frames, output.display());
    Ok(())
}

/// The target's eyes as the controls need them (centres and globe shapes).
fn target_eyes(scene: &SceneAssets) -> [EyeGeometry; 2] {
    scene.mesh.globe_centers_mm.map(|c| EyeGeometry {
        center_mm: c.to_array(),
        globe: scene.mesh.globe_shapes[0],
        closed_plane_y_mm: 0.0,
    })
}

/// An offscreen renderer with `scene` uploaded.
fn headless_with(scene: SceneAssets) -> Result<Headless> {
    let mut headless = Headless::new()?;
    eprintln!("rendering on {}", headless.adapter_name());
    headless.upload(scene);
    Ok(headless)
}

/// Downloads the target, sets up an offscreen renderer and runs the job.
fn render(config: &RenderConfig) -> Result<()> {
    let (aperture, scene) = download(&config.source)?;
    let eyes = target_eyes(&scene);
    let centres = scene.mesh.globe_centers_mm;
    let mut headless = headless_with(scene)?;
    headless.renderer().set_shading(config.shading);
    config.look.apply(headless.renderer());
    match &config.job {
        Job::Driver(job) => render_driver(&mut headless, config, job, centres, &aperture),
        Job::Still => {
            render_at(&mut headless, config, (&eyes, &aperture), config.horizontal_deg, &config.output)?;
            println!("{}", config.output.display());
            Ok(())
        }
        Job::Sweep { n_frames } => render_sweep(&mut headless, config, (&eyes, &aperture), *n_frames),
    }
}

/// Downloads the target, renders its sheet to `args.output` and prints the figures.
fn sheet(args: SheetArgs) -> Result<()> {
    if args.cell_width < 16 || args.cell_height < 16 || args.cell_width > 4096 || args.cell_height > 4096 {
        bail!("--cell-width and --cell-height must be between 16 and 4096 pixels");
    }
    let look = args.look.check()?;
    let (aperture, scene) = download(&args.source.into())?;
    let eyes = target_eyes(&scene);
    let edges: Vec<Option<f32>> = STANDARD_POSES
        .iter()
        .map(|pose| lid_edge_deviation_mm(&scene.mesh, &scene.maps, &pose.gaze(&eyes, &aperture)))
        .collect();
    let mut headless = headless_with(scene)?;
    look.apply(headless.renderer());
    let scene = SheetScene { eyes: &eyes, aperture: &aperture };
    let mut sheet = render_sheet(&mut headless, &scene, (args.cell_width, args.cell_height), args.shading.into())?;
    for (figures, edge) in sheet.figures.iter_mut().zip(edges) {
        figures.lid_edge_mm = edge;
    }
    let png = gazeskin_client::headless::encode_png(sheet.width, sheet.height, &sheet.rgba)?;
    std::fs::write(&args.output, png).with_context(|| format!("cannot write {}", args.output.display()))?;
    print!("{}", figures_table(&sheet.figures));
    println!("{}", args.output.display());
    Ok(())
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Render(args) => render(&RenderConfig::try_from_args(*args)?),
        Command::Sheet(args) => sheet(args),
    }
}
