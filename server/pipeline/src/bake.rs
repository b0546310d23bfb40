//! Texture baking at model build time (paper section 6, "Reconstructing 3D Geometry" and "GPU Computations"):
//! the skull map, the skull normal map and the two globe depth maps D(g1, g2), as PNGs (16-bit; the normal map
//! 8-bit, [`stored_bits`]).
//!
//! The skull maps follow the paper: every skull vertex is projected with the modeling camera P to
//! `(u, depth)`, and each texel centre of the u-plane domain gets the natural-neighbour (Sibson)
//! interpolation of the vertices' values, computed with `spade`. Outside the convex hull of the projected
//! vertices a texel takes its nearest vertex's value. Texel layout and value mapping are those of
//! [`gazeskin_shared::texture`]: row 0 at the top (largest y), raw `p` stands for
//! `value_min + (value_max - value_min) * p / 65535`.
//!
//! Rows are split into contiguous bands, one per thread; each thread owns a copy of the triangulation, so its
//! last-used-vertex hint (which every `locate` updates) follows its own scan, and each band is scanned in a
//! serpentine order so consecutive queries are neighbours.

use std::collections::HashMap;
use std::ops::RangeInclusive;

use glam::{DVec3, Vec2, Vec3};
use image::codecs::png::{CompressionType, FilterType, PngEncoder};
use image::{ExtendedColorType, ImageEncoder};
use spade::handles::FixedVertexHandle;
use spade::{DelaunayTriangulation, HasPosition, Point2, Triangulation};

use gazeskin_shared::camera::ModelingCamera;
use gazeskin_shared::fick::gaze_direction;
use gazeskin_shared::gaze::Eye;
use gazeskin_shared::globe::GlobeShape;
use gazeskin_shared::model::{SubjectModel, TriMesh};
use gazeskin_shared::texture::{TextureInfo, TextureKind};

use crate::geometry::{CellGrid, PlaneTriangle, face_normal_sums};
use crate::progress::Progress;

/// Allowed texture widths and heights (texels) of every map.
pub const RESOLUTION_RANGE: RangeInclusive<u32> = 16..=4096;

/// Most threads a bake may use (a cap against a mistyped setting, far above the cores of a server).
pub const MAX_THREADS: usize = 256;

/// How far (mm in u) the skull maps reach beyond the skin's rest positions on every side: skin slides up to
/// about 10 mm over the skull, and the lifted vertices must stay inside the map.
pub const SKULL_DOMAIN_MARGIN_MM: f32 = 12.0;

/// Projected skull vertices closer than this (mm in u) are one vertex for the triangulation.
const MERGE_GRID_MM: f64 = 1e-4;

/// Unit string of the skull depth map.
const SKULL_DEPTH_UNIT: &str =
    "modeling-camera depth (mm near the face) over u (mm); lift with ModelingCamera::unproject(u, depth)";
/// Unit string of the skull normal map.
const SKULL_NORMAL_UNIT: &str =
    "unit skull normal (x, y, z) in physical space, toward the camera side (+Z), over u (mm)";
/// Unit string of the globe depth maps.
const GLOBE_DEPTH_UNIT: &str =
    "globe radius (mm from the centre of rotation) over Fick longitude (x) and latitude (y) in radians, globe frame";

/// Settings of a bake.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct BakeConfig {
    /// Width and height (texels) of the skull depth and normal maps, in [`RESOLUTION_RANGE`].
    pub resolution: u32,
    /// Width and height (texels) of each globe depth map, in [`RESOLUTION_RANGE`].
    pub globe_resolution: u32,
    /// Worker threads for the skull maps, at most [`MAX_THREADS`]; 0 uses `std::thread::available_parallelism`.
    pub threads: usize,
}

impl Default for BakeConfig {
    /// 1024 x 1024 skull maps (about 0.15 mm per texel over the eye region), 256 x 256 globe maps (0.7 degrees
    /// per texel), all cores.
    fn default() -> Self {
        BakeConfig { resolution: 1024, globe_resolution: 256, threads: 0 }
    }
}

impl BakeConfig {
    /// Checks every setting; the error says which one is out of range.
    pub fn validate(&self) -> Result<(), BakeError> {
        check_resolution("resolution", self.resolution)?;
        check_resolution("globe_resolution", self.globe_resolution)?;
        check_threads(self.threads)
    }
}

/// One baked texture: its metadata and its 16-bit PNG.
#[derive(Clone, Debug, PartialEq)]
pub struct BakedTexture {
    /// Shape, domain and value mapping.
    pub info: TextureInfo,
    /// The encoded PNG (grey or RGB, row 0 at the top; 16 bits a channel, 8 for the normal map:
    /// [`stored_bits`]).
    pub png: Vec<u8>,
}

/// What went wrong in a bake.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum BakeErrorKind {
    /// The model carries no skull (no `full` part), or the skull mesh has no vertices.
    MissingSkull,
    /// The skull mesh, the skin's rest positions, the camera or a globe shape cannot be baked.
    BadMesh,
    /// A setting or a domain is out of range.
    BadConfig,
    /// PNG encoding failed or its input does not fit together.
    Encode,
    /// The caller's progress asked to stop (a cancelled job); nothing was baked.
    Cancelled,
}

/// An error from baking; the message is lower case and says what to fix.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct BakeError {
    /// What kind of problem.
    pub kind: BakeErrorKind,
    /// Lower-case message with a hint.
    pub message: String,
}

impl BakeError {
    fn new(kind: BakeErrorKind, message: String) -> BakeError {
        BakeError { kind, message }
    }
}

fn check_resolution(name: &str, resolution: u32) -> Result<(), BakeError> {
    if RESOLUTION_RANGE.contains(&resolution) {
        return Ok(());
    }
    Err(BakeError::new(
        BakeErrorKind::BadConfig,
        format!(
            "{name} is {resolution}; it must be in {}..={} texels (1024 suits the skull maps, 256 the globe maps)",
            RESOLUTION_RANGE.start(),
            RESOLUTION_RANGE.end()
        ),
    ))
}

fn check_threads(threads: usize) -> Result<(), BakeError> {
    if threads <= MAX_THREADS {
        return Ok(());
    }
    Err(BakeError::new(
        BakeErrorKind::BadConfig,
        format!("threads is {threads}; use at most {MAX_THREADS}, or 0 for one per available core"),
    ))
}

fn check_domain(domain_min: [f32; 2], domain_max: [f32; 2]) -> Result<(), BakeError> {
    let ok = (0..2).all(|k| domain_min[k].is_finite() && domain_max[k].is_finite() && domain_min[k] < domain_max[k]);
    if ok {
        return Ok(());
    }
    Err(BakeError::new(
        BakeErrorKind::BadConfig,
        format!(
            "skull map domain {domain_min:?}..{domain_max:?} is empty or not finite; pass finite corners with \
             domain_min < domain_max on both axes (skull_domain gives the one a model needs)"
        ),
    ))
}

fn resolve_threads(threads: usize) -> usize {
    if threads == 0 { std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1) } else { threads }
}

/// Bakes every texture of a model, in this order: skull depth, skull normal, left globe depth, right globe
/// depth. Needs the model's `full` part (the skull).
pub fn bake_textures(model: &SubjectModel, config: &BakeConfig) -> Result<Vec<BakedTexture>, BakeError> {
    bake_textures_with_progress(model, config, &mut Progress::silent())
}

/// [`bake_textures`], reporting stage `"bake"` with fractions of the bake to `progress` after each map and
/// stopping with [`BakeErrorKind::Cancelled`] once `progress` is cancelled: the texel scan checks between
/// rows, and the calling thread checks every [`STOP_POLL`] while a PNG is encoded, so a cancel lands within
/// a fraction of a second.
pub fn bake_textures_with_progress(
    model: &SubjectModel,
    config: &BakeConfig,
    progress: &mut Progress,
) -> Result<Vec<BakedTexture>, BakeError> {
    config.validate()?;
    let full = model.full.as_ref().ok_or_else(|| {
        BakeError::new(
            BakeErrorKind::MissingSkull,
            "the model has no skull (its `full` part is absent, as in the client download); bake from the \
             server's full model"
                .to_string(),
        )
    })?;
    check_rest_u(&model.skin.rest_u)?;
    let (domain_min, domain_max) = skull_domain(model);
    let (depth, normal) = bake_skull_maps(
        &model.camera,
        &full.skull,
        domain_min,
        domain_max,
        config.resolution,
        config.threads,
        Maps { depth: true, normal: true, stop: &|| progress.is_cancelled() },
    )?;
    let mut maps: Vec<RawMap> = depth.into_iter().chain(normal).collect();
    for eye in Eye::BOTH {
        stop_if_cancelled(progress)?;
        maps.push(bake_globe_depth(eye, &model.eyes[eye.idx()].globe, config.globe_resolution)?);
    }
    let n_maps = maps.len();
    let mut out = Vec::with_capacity(n_maps);
    for (i, (info, texels)) in maps.into_iter().enumerate() {
        progress.report("bake", 0.5 + 0.5 * i as f32 / n_maps as f32);
        let png = encode_png16_or_stop(&info, texels, &|| progress.is_cancelled())?;
        out.push(BakedTexture { info, png });
    }
    Ok(out)
}

/// How often a thread waiting on a bake's worker checks whether it should stop.
const STOP_POLL: std::time::Duration = std::time::Duration::from_millis(20);

fn cancelled() -> BakeError {
    BakeError::new(BakeErrorKind::Cancelled, "bake cancelled: the caller asked to stop; nothing was baked".into())
}

fn stop_if_cancelled(progress: &Progress) -> Result<(), BakeError> {
    progress.check().map_err(|_| cancelled())
}

/// [`encode_map_png`] on a worker thread while this one checks `stop` every [`STOP_POLL`]: PNG encoding at the
/// best compression takes most of a second for a 1024^2 map and cannot be interrupted, so on a stop this
/// returns at once and leaves the worker to finish and drop its result.
fn encode_png16_or_stop(info: &TextureInfo, texels: Vec<u16>, stop: &dyn Fn() -> bool) -> Result<Vec<u8>, BakeError> {
    let info = info.clone();
    let (tx, rx) = std::sync::mpsc::channel();
    let worker = std::thread::Builder::new()
        .name("bake-png".into())
        .spawn(move || {
            let _ = tx.send(encode_map_png(&info, &texels));
        })
        .map_err(|e| BakeError::new(BakeErrorKind::Encode, format!("cannot start a png encoding thread: {e}")))?;
    loop {
        match rx.recv_timeout(STOP_POLL) {
            Ok(result) => {
                let _ = worker.join();
                return result;
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) if stop() => return Err(cancelled()),
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                return Err(BakeError::new(BakeErrorKind::Encode, "the png encoding thread failed".into()));
            }
        }
    }
}

fn check_rest_u(rest_u: &[f32]) -> Result<(), BakeError> {
    if rest_u.len() < 2 || !rest_u.len().is_multiple_of(2) {
        return Err(BakeError::new(
            BakeErrorKind::BadMesh,
            format!(
                "skin.rest_u has {} numbers; it needs two (u_x, u_y) per skin vertex and at least one vertex, \
                 to place the skull maps",
                rest_u.len()
            ),
        ));
    }
    if let Some(i) = rest_u.iter().position(|v| !v.is_finite()) {
        return Err(BakeError::new(
            BakeErrorKind::BadMesh,
            format!("skin.rest_u[{i}] is {}; every rest position must be finite (refit the model)", rest_u[i]),
        ));
    }
    Ok(())
}

/// The u-plane rectangle (mm) the skull maps cover: the bounding box of the skin's rest positions
/// (`model.skin.rest_u`), widened by [`SKULL_DOMAIN_MARGIN_MM`] on every side. Non-finite rest positions are
/// skipped; with none left it is the margin alone around the origin ([`bake_textures`] refuses such a model).
pub fn skull_domain(model: &SubjectModel) -> ([f32; 2], [f32; 2]) {
    let mut lo = Vec2::splat(f32::INFINITY);
    let mut hi = Vec2::splat(f32::NEG_INFINITY);
    for uv in model.skin.rest_u.chunks_exact(2) {
        let u = Vec2::new(uv[0], uv[1]);
        if u.is_finite() {
            lo = lo.min(u);
            hi = hi.max(u);
        }
    }
    if !(lo.is_finite() && hi.is_finite()) {
        lo = Vec2::ZERO;
        hi = Vec2::ZERO;
    }
    let m = Vec2::splat(SKULL_DOMAIN_MARGIN_MM);
    ((lo - m).to_array(), (hi + m).to_array())
}

/// The skull depth map (the paper's skull map): over the u-plane rectangle `domain_min..domain_max` (mm), the
/// natural-neighbour interpolation of the projected skull vertices' modeling-camera depths, nearest vertex
/// outside their convex hull. Returns the metadata and the raw texels, row-major with row 0 at the top
/// (largest u_y); `value_min`/`value_max` are the texels' extremes padded by 1 % of their span (at least
/// 0.01 mm). `threads` 0 uses every available core.
pub fn bake_skull_depth(
    camera: &ModelingCamera,
    skull: &TriMesh,
    domain_min: [f32; 2],
    domain_max: [f32; 2],
    resolution: u32,
    threads: usize,
) -> Result<(TextureInfo, Vec<u16>), BakeError> {
    let (depth, _) = bake_skull_maps(
        camera,
        skull,
        domain_min,
        domain_max,
        resolution,
        threads,
        Maps { depth: true, normal: false, stop: &|| false },
    )?;
    depth.ok_or_else(|| BakeError::new(BakeErrorKind::BadMesh, "the skull depth map could not be baked".to_string()))
}

/// The skull normal map: over the same rectangle as [`bake_skull_depth`], the skull's area-weighted vertex
/// normals in physical space (each face normal turned toward the camera side, +Z), interpolated per
/// component with the same natural-neighbour weights and renormalized. Three channels (x, y, z) interleaved,
/// value range [-1, 1]. Needs at least one triangle.
pub fn bake_skull_normal(
    camera: &ModelingCamera,
    skull: &TriMesh,
    domain_min: [f32; 2],
    domain_max: [f32; 2],
    resolution: u32,
    threads: usize,
) -> Result<(TextureInfo, Vec<u16>), BakeError> {
    let (_, normal) = bake_skull_maps(
        camera,
        skull,
        domain_min,
        domain_max,
        resolution,
        threads,
        Maps { depth: false, normal: true, stop: &|| false },
    )?;
    normal.ok_or_else(|| BakeError::new(BakeErrorKind::BadMesh, "the skull normal map could not be baked".to_string()))
}

/// Both skull maps from one triangulation and one scan (what [`bake_textures`] does): the depth map of
/// [`bake_skull_depth`] and the normal map of [`bake_skull_normal`], for the same inputs.
pub fn bake_skull_depth_and_normal(
    camera: &ModelingCamera,
    skull: &TriMesh,
    domain_min: [f32; 2],
    domain_max: [f32; 2],
    resolution: u32,
    threads: usize,
) -> Result<(RawMap, RawMap), BakeError> {
    let (depth, normal) = bake_skull_maps(
        camera,
        skull,
        domain_min,
        domain_max,
        resolution,
        threads,
        Maps { depth: true, normal: true, stop: &|| false },
    )?;
    match (depth, normal) {
        (Some(d), Some(n)) => Ok((d, n)),
        _ => Err(BakeError::new(
            BakeErrorKind::BadMesh,
            "the skull maps could not be baked; check the skull mesh".to_string(),
        )),
    }
}

/// The globe depth map D(g1, g2) of one eye: over Fick longitude and latitude in [-pi/2, pi/2]^2 (radians,
/// globe frame), the radius of the globe surface in that direction, `globe.radius_mm_at` of the angle
/// between `fick::gaze_direction(longitude, latitude)` and +Z. Value range: the scleral radius minus 0.01 mm
/// to the corneal apex plus 0.01 mm.
pub fn bake_globe_depth(eye: Eye, globe: &GlobeShape, resolution: u32) -> Result<(TextureInfo, Vec<u16>), BakeError> {
    check_resolution("globe_resolution", resolution)?;
    if !globe.is_valid() {
        return Err(BakeError::new(
            BakeErrorKind::BadMesh,
            format!(
                "the {eye:?} globe shape {globe:?} is not valid; radii must be finite and positive with \
                 limbus < cornea < sclera"
            ),
        ));
    }
    let half_pi = std::f32::consts::FRAC_PI_2;
    let info = TextureInfo {
        kind: TextureKind::GlobeDepth { eye },
        width: resolution,
        height: resolution,
        channels: 1,
        domain_min: [-half_pi, -half_pi],
        domain_max: [half_pi, half_pi],
        value_min: globe.sclera_radius_mm - 0.01,
        value_max: globe.radius_mm_at(0.0) + 0.01,
        unit: GLOBE_DEPTH_UNIT.to_string(),
    };
    let mut texels = Vec::with_capacity(resolution as usize * resolution as usize);
    for j in 0..resolution {
        for i in 0..resolution {
            let [lon, lat] = info.texel_center(i, j);
            texels.push(info.raw_of(globe.radius_mm_at(angle_from_z(gaze_direction(lon, lat)))));
        }
    }
    Ok((info, texels))
}

/// Angle (radians) between a unit vector and +Z; atan2 keeps it accurate near the axis, where acos is not.
fn angle_from_z(d: Vec3) -> f32 {
    (d.x * d.x + d.y * d.y).sqrt().atan2(d.z)
}

/// Encodes raw 16-bit texels (row-major, row 0 at the top, channels interleaved) as a PNG; `channels` is 1
/// (grey) or 3 (RGB).
pub fn encode_png16(width: u32, height: u32, channels: u8, texels: &[u16]) -> Result<Vec<u8>, BakeError> {
    let color = match channels {
        1 => ExtendedColorType::L16,
        3 => ExtendedColorType::Rgb16,
        _ => {
            return Err(BakeError::new(
                BakeErrorKind::Encode,
                format!("cannot encode {channels} channels; baked textures have 1 (grey) or 3 (RGB)"),
            ));
        }
    };
    let expected = width as u64 * height as u64 * channels as u64;
    if width == 0 || height == 0 || texels.len() as u64 != expected {
        return Err(BakeError::new(
            BakeErrorKind::Encode,
            format!(
                "{} texel values do not fill a {width} x {height} image of {channels} channels ({expected} \
                 values); pass width * height * channels values, width and height at least 1",
                texels.len()
            ),
        ));
    }
    // `ImageEncoder::write_image` takes 16-bit samples in native byte order and writes PNG's big endian.
    let bytes: Vec<u8> = texels.iter().flat_map(|v| v.to_ne_bytes()).collect();
    let mut png = Vec::new();
    // Best compression with adaptive filters: baked once, downloaded by every client (the default
    // `Fast` setting left the 1024^2 depth map at 1.4 MB, half of which brotli could still remove).
    PngEncoder::new_with_quality(&mut png, CompressionType::Best, FilterType::Adaptive)
        .write_image(&bytes, width, height, color)
        .map_err(|e| BakeError::new(BakeErrorKind::Encode, format!("png encoding failed: {e}")))?;
    Ok(png)
}

/// Which skull maps one scan produces, and when it should stop (see [`scan`]).
#[derive(Clone, Copy)]
struct Maps<'a> {
    depth: bool,
    normal: bool,
    stop: &'a dyn Fn() -> bool,
}

/// A projected skull vertex: its u, its depth and its (unit, camera-side) physical normal.
#[derive(Clone, Copy, Debug)]
struct SkullSample {
    position: Point2<f64>,
    depth: f64,
    normal: DVec3,
}

impl HasPosition for SkullSample {
    type Scalar = f64;

    fn position(&self) -> Point2<f64> {
        self.position
    }
}

type SkullTriangulation = DelaunayTriangulation<SkullSample>;

fn bad_mesh(message: String) -> BakeError {
    BakeError::new(BakeErrorKind::BadMesh, message)
}

/// Checks the skull mesh's shape and numbers; returns the number of vertices.
fn check_skull(skull: &TriMesh, need_triangles: bool) -> Result<usize, BakeError> {
    let p = &skull.positions_mm;
    if p.is_empty() {
        return Err(BakeError::new(
            BakeErrorKind::MissingSkull,
            "the skull mesh has no vertices; the skull maps need the skull surface of the eye region (check the \
             capture set's skull)"
                .to_string(),
        ));
    }
    if !p.len().is_multiple_of(3) {
        return Err(bad_mesh(format!(
            "skull positions_mm has {} numbers, not a multiple of 3; store x, y, z per vertex",
            p.len()
        )));
    }
    if let Some(i) = p.iter().position(|v| !v.is_finite()) {
        return Err(bad_mesh(format!(
            "skull vertex {} has a non-finite coordinate ({}); every skull position must be finite mm",
            i / 3,
            p[i]
        )));
    }
    let n = p.len() / 3;
    let t = &skull.triangles;
    if !t.len().is_multiple_of(3) {
        return Err(bad_mesh(format!(
            "skull triangles has {} indices, not a multiple of 3; store three vertex indices per triangle",
            t.len()
        )));
    }
    if let Some(k) = t.iter().position(|&v| v as usize >= n) {
        return Err(bad_mesh(format!(
            "skull triangle {} refers to vertex {}, but the skull has {n} vertices; indices must be below {n}",
            k / 3,
            t[k]
        )));
    }
    if need_triangles && t.is_empty() {
        return Err(bad_mesh(
            "the skull mesh has no triangles; the normal map needs faces to compute vertex normals".to_string(),
        ));
    }
    Ok(n)
}

/// Area-weighted vertex normals (physical space): each face's cross product, turned toward +Z, summed over
/// its corners; a vertex on no face of positive area gets +Z.
fn vertex_normals(skull: &TriMesh, n: usize) -> Vec<DVec3> {
    let positions: Vec<DVec3> =
        skull.positions_mm.chunks_exact(3).take(n).map(|p| Vec3::from_slice(p).as_dvec3()).collect();
    let triangles: Vec<[u32; 3]> = skull.triangles.chunks_exact(3).map(|t| [t[0], t[1], t[2]]).collect();
    let toward_camera = |face: DVec3| if face.z < 0.0 { -face } else { face };
    face_normal_sums(&positions, &triangles, None, toward_camera)
        .into_iter()
        .map(|nrm| nrm.try_normalize().unwrap_or(DVec3::Z))
        .collect()
}

/// Projects the skull's vertices and triangulates them in the u-plane. Vertices that land on the same u (to
/// [`MERGE_GRID_MM`]) become one: the one nearest the camera (largest depth) is kept, as the skin lies on the
/// front surface.
fn skull_triangulation(
    camera: &ModelingCamera,
    skull: &TriMesh,
    normals: bool,
) -> Result<SkullTriangulation, BakeError> {
    let n = check_skull(skull, normals)?;
    if !camera.is_valid() {
        return Err(bad_mesh(
            "the modeling camera P is not finite and invertible, so the skull cannot be projected; check the \
             model's camera.matrix"
                .to_string(),
        ));
    }
    let vertex_normals = if normals { vertex_normals(skull, n) } else { vec![DVec3::Z; n] };
    let mut samples: Vec<SkullSample> = Vec::with_capacity(n);
    let mut slot_of: HashMap<(u64, u64), usize> = HashMap::with_capacity(n);
    for (i, x) in skull.positions_mm.chunks_exact(3).enumerate() {
        let x = Vec3::new(x[0], x[1], x[2]);
        let (u, depth) = camera.project(x);
        if !(u.is_finite() && depth.is_finite()) {
            return Err(bad_mesh(format!(
                "skull vertex {i} at {x} mm projects to u {u}, depth {depth}; it lies on the modeling camera's \
                 focal plane, so trim the skull mesh to the face"
            )));
        }
        let position = Point2::new(u.x as f64, u.y as f64);
        let snap = |v: f64| ((v / MERGE_GRID_MM).round() + 0.0).to_bits();
        let sample = SkullSample { position, depth: depth as f64, normal: vertex_normals[i] };
        match slot_of.entry((snap(position.x), snap(position.y))) {
            std::collections::hash_map::Entry::Occupied(e) => {
                let kept = &mut samples[*e.get()];
                if sample.depth > kept.depth {
                    *kept = SkullSample { position: kept.position, ..sample };
                }
            }
            std::collections::hash_map::Entry::Vacant(e) => {
                e.insert(samples.len());
                samples.push(sample);
            }
        }
    }
    let n_distinct = samples.len();
    let tri = SkullTriangulation::bulk_load(samples)
        .map_err(|e| bad_mesh(format!("the projected skull cannot be triangulated ({e:?}); check its coordinates")))?;
    if tri.num_inner_faces() == 0 {
        return Err(bad_mesh(format!(
            "the skull's {n_distinct} distinct projected vertices span no area in the u-plane (fewer than three, \
             or all on one line); natural-neighbour interpolation needs a surface seen from the camera"
        )));
    }
    Ok(tri)
}

/// One texel of a combined scan.
#[derive(Clone, Copy, Debug, Default)]
struct SkullTexel {
    depth: f32,
    normal: [u16; 3],
}

/// A baked map: its metadata and raw texels.
pub type RawMap = (TextureInfo, Vec<u16>);

/// Largest side (texels) of a target's skull normal map, baked at this resolution. The normals only shade
/// (the pose reads positions from the depth map), and the skull under the skin is smooth at the scale of
/// 256 texels over the face (about 0.6 mm per texel): the 1024^2 16-bit RGB map was 3.4 MB of a 4.9 MB
/// model download.
pub const MAX_NORMAL_RESOLUTION: u32 = 256;

/// A skull depth map at `resolution` texels a side made exact on a triangle mesh: every texel whose centre
/// lies on a triangle of `surface` (in the u-plane) takes the depth of the front-most such triangle there,
/// the others the bilinear sample of `fill` (a natural-neighbour map of the same domain, which may be
/// coarser: it only extends the surface over holes and beyond the mesh). Within a triangle the depth is the
/// linear interpolation of its corners' `(u, depth)`, which is exact: the modeling camera is a projective
/// map, and it maps planes to planes. A point lifted from the map then lies on the mesh itself, up to the
/// bilinear blend of texels across an edge, where natural-neighbour interpolation of the vertices alone
/// leaves a flat triangle's interior off by its sag (0.3 mm on the 10 mm triangles of a coarse face). The
/// value range is set the way [`bake_skull_depth`] sets it.
pub fn rasterize_surface_depth(camera: &ModelingCamera, surface: &TriMesh, fill: RawMap, resolution: u32) -> RawMap {
    let domain = (fill.0.domain_min, fill.0.domain_max);
    rasterize_surface_depth_over(camera, surface, &fill, domain, [resolution; 2])
}

/// [`rasterize_surface_depth`] over another rectangle `domain` (mm in u, inside `fill`'s or not: the fill is
/// clamped at its border) at `size` = (width, height) texels.
pub fn rasterize_surface_depth_over(
    camera: &ModelingCamera,
    surface: &TriMesh,
    fill: &RawMap,
    (domain_min, domain_max): ([f32; 2], [f32; 2]),
    size: [u32; 2],
) -> RawMap {
    let (width, height) = (size[0].max(1), size[1].max(1));
    let mut info = TextureInfo { width, height, domain_min, domain_max, ..fill.0.clone() };
    let (w, h) = (info.width as usize, info.height as usize);
    let fill = gazeskin_shared::lift::DepthMap::try_new(fill.0.clone(), fill.1.clone());
    let mut depth: Vec<f32> = (0..w * h)
        .map(|k| {
            let c = info.texel_center((k % w) as u32, (k / w) as u32);
            fill.as_ref().map_or(0.0, |m| m.sample(Vec2::new(c[0], c[1])))
        })
        .collect();
    let mut front = vec![f32::NEG_INFINITY; w * h];
    let projected: Vec<(Vec2, f32)> =
        surface.positions_mm.chunks_exact(3).map(|p| camera.project(Vec3::new(p[0], p[1], p[2]))).collect();
    // Texel (i, j) has its centre at domain_min.x + (i + 0.5) dx, domain_max.y - (j + 0.5) dy.
    let grid = CellGrid {
        min: Vec2::from(info.domain_min),
        max: Vec2::from(info.domain_max),
        width: w,
        height: h,
        rows_down: true,
    };
    for t in surface.triangles.chunks_exact(3) {
        let Some(corners) = t.iter().map(|&v| projected.get(v as usize).copied()).collect::<Option<Vec<_>>>() else {
            continue;
        };
        let Some(tri) = PlaneTriangle::new([corners[0], corners[1], corners[2]]) else { continue };
        grid.rasterize(&tri, 1e-5, |k, d| front[k] = front[k].max(d));
    }
    for (d, f) in depth.iter_mut().zip(&front) {
        if f.is_finite() {
            *d = *f;
        }
    }
    let (lo, hi) = depth.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), &d| (lo.min(d), hi.max(d)));
    let pad = (0.01 * (hi - lo)).max(0.01);
    info.value_min = lo - pad;
    info.value_max = hi + pad;
    let raw = depth.iter().map(|&d| info.raw_of(d)).collect();
    (info, raw)
}

/// The texels of `map` in columns `lo[0]..hi[0]` and rows `lo[1]..hi[1]` (row 0 at the top), with the domain
/// of their cells: the same values at the same points, over less of the plane. Ranges are clamped to the map
/// and hold at least one texel.
pub fn crop_texels((info, texels): &RawMap, lo: [u32; 2], hi: [u32; 2]) -> RawMap {
    let (i0, j0) = (lo[0].min(info.width - 1), lo[1].min(info.height - 1));
    let (i1, j1) = (hi[0].clamp(i0 + 1, info.width), hi[1].clamp(j0 + 1, info.height));
    let (c, w) = (info.channels as usize, info.width as usize);
    let dx = (info.domain_max[0] - info.domain_min[0]) / info.width as f32;
    let dy = (info.domain_max[1] - info.domain_min[1]) / info.height as f32;
    let out = TextureInfo {
        width: i1 - i0,
        height: j1 - j0,
        domain_min: [info.domain_min[0] + i0 as f32 * dx, info.domain_max[1] - j1 as f32 * dy],
        domain_max: [info.domain_min[0] + i1 as f32 * dx, info.domain_max[1] - j0 as f32 * dy],
        ..info.clone()
    };
    let rows = (j0 as usize..j1 as usize).flat_map(|j| &texels[c * (j * w + i0 as usize)..c * (j * w + i1 as usize)]);
    (out, rows.copied().collect())
}

/// The columns and rows (`lo..hi`, as [`crop_texels`] takes them) of the texels of a map of `info` whose
/// cells meet the u-plane rectangle `min..max` (mm), clamped to the map.
pub fn texels_covering(info: &TextureInfo, min: Vec2, max: Vec2) -> ([u32; 2], [u32; 2]) {
    let (w, h) = (info.width as f32, info.height as f32);
    let fx = |x: f32| (x - info.domain_min[0]) / (info.domain_max[0] - info.domain_min[0]) * w;
    let fy = |y: f32| (info.domain_max[1] - y) / (info.domain_max[1] - info.domain_min[1]) * h;
    let lo = [fx(min.x).floor().clamp(0.0, w - 1.0) as u32, fy(max.y).floor().clamp(0.0, h - 1.0) as u32];
    let hi = [fx(max.x).ceil().clamp(1.0, w) as u32, fy(min.y).ceil().clamp(1.0, h) as u32];
    (lo, hi)
}

/// Bits per channel of the PNG a baked map of `kind` is stored as: 8 for the skull normal map (it only turns
/// normals: 8 bits are within half a degree, and its 16-bit PNG was the larger part of its download), 16 for
/// the depth maps. Decoders widen 8-bit samples to 16 bits (`v * 257`, as the image crate's `into_rgb16`
/// does), so the raw scale of [`gazeskin_shared::texture`] reads both; maps stored before are 16-bit.
pub fn stored_bits(kind: TextureKind) -> u8 {
    if kind == TextureKind::SkullNormal { 8 } else { 16 }
}

/// Rounds raw 16-bit texels of `kind` to what its stored PNG keeps ([`stored_bits`]): for 8 bits the nearest
/// multiple of 257, which is what a decoder widens the 8-bit sample back to.
pub fn to_stored_precision(kind: TextureKind, texels: &mut [u16]) {
    if stored_bits(kind) == 8 {
        for t in texels {
            *t = (((*t as u32 + 128) / 257) * 257) as u16;
        }
    }
}

/// A baked map as the PNG it is stored as: [`encode_png16`], or for the kinds [`stored_bits`] keeps at 8 bits
/// an 8-bit PNG of the texels rounded to the nearest 8-bit sample.
pub fn encode_map_png(info: &TextureInfo, texels: &[u16]) -> Result<Vec<u8>, BakeError> {
    if stored_bits(info.kind) == 16 {
        return encode_png16(info.width, info.height, info.channels, texels);
    }
    let color = match info.channels {
        1 => ExtendedColorType::L8,
        3 => ExtendedColorType::Rgb8,
        c => {
            return Err(BakeError::new(
                BakeErrorKind::Encode,
                format!("cannot encode {c} channels; baked textures have 1 (grey) or 3 (RGB)"),
            ));
        }
    };
    let expected = info.width as u64 * info.height as u64 * info.channels as u64;
    if info.width == 0 || info.height == 0 || texels.len() as u64 != expected {
        return Err(BakeError::new(
            BakeErrorKind::Encode,
            format!(
                "{} texel values do not fill a {} x {} image of {} channels",
                texels.len(),
                info.width,
                info.height,
                info.channels
            ),
        ));
    }
    let bytes: Vec<u8> = texels.iter().map(|&t| ((t as u32 + 128) / 257) as u8).collect();
    let mut png = Vec::new();
    PngEncoder::new_with_quality(&mut png, CompressionType::Best, FilterType::Adaptive)
        .write_image(&bytes, info.width, info.height, color)
        .map_err(|e| BakeError::new(BakeErrorKind::Encode, format!("png encoding failed: {e}")))?;
    Ok(png)
}

/// Projects and triangulates the skull once and scans the texels once for the maps asked for.
fn bake_skull_maps(
    camera: &ModelingCamera,
    skull: &TriMesh,
    domain_min: [f32; 2],
    domain_max: [f32; 2],
    resolution: u32,
    threads: usize,
    maps: Maps<'_>,
) -> Result<(Option<RawMap>, Option<RawMap>), BakeError> {
    check_resolution("resolution", resolution)?;
    check_threads(threads)?;
    check_domain(domain_min, domain_max)?;
    let tri = skull_triangulation(camera, skull, maps.normal)?;
    let mut info = TextureInfo {
        kind: TextureKind::SkullDepth,
        width: resolution,
        height: resolution,
        channels: 1,
        domain_min,
        domain_max,
        value_min: 0.0,
        value_max: 0.0,
        unit: SKULL_DEPTH_UNIT.to_string(),
    };
    let normal_info = TextureInfo {
        kind: TextureKind::SkullNormal,
        channels: 3,
        value_min: -1.0,
        value_max: 1.0,
        unit: SKULL_NORMAL_UNIT.to_string(),
        ..info.clone()
    };
    let texels = scan(&tri, &info, resolution_threads(threads, resolution), maps.stop, |tri, weights| {
        let mut depth = 0.0f64;
        let mut normal = DVec3::ZERO;
        for &(v, w) in weights {
            let s = tri.vertex(v);
            let s = s.data();
            if maps.depth {
                depth += w * s.depth;
            }
            if maps.normal {
                normal += w * s.normal;
            }
        }
        let normal = normal.try_normalize().unwrap_or(DVec3::Z);
        let normal =
            if maps.normal { [normal.x, normal.y, normal.z].map(|c| normal_info.raw_of(c as f32)) } else { [0; 3] };
        SkullTexel { depth: depth as f32, normal }
    })
    .ok_or_else(cancelled)?;
    let depth = maps.depth.then(|| {
        let (lo, hi) =
            texels.iter().fold((f32::INFINITY, f32::NEG_INFINITY), |(lo, hi), t| (lo.min(t.depth), hi.max(t.depth)));
        let pad = (0.01 * (hi - lo)).max(0.01);
        info.value_min = lo - pad;
        info.value_max = hi + pad;
        let raw = texels.iter().map(|t| info.raw_of(t.depth)).collect();
        (info, raw)
    });
    let normal = maps.normal.then(|| (normal_info, texels.iter().flat_map(|t| t.normal).collect()));
    Ok((depth, normal))
}

fn resolution_threads(threads: usize, rows: u32) -> usize {
    resolve_threads(threads).clamp(1, rows as usize)
}

/// Evaluates `eval` at every texel centre of `info` with the natural-neighbour weights there (the nearest
/// vertex with weight 1 outside the convex hull, or where the weights come out non-finite), row bands on
/// `threads` threads. Returns the texels row-major, row 0 at the top, or `None` when `stop` (polled on
/// this thread every [`STOP_POLL`] while the workers run; they check between rows) said to stop.
fn scan<T, F>(
    tri: &SkullTriangulation,
    info: &TextureInfo,
    threads: usize,
    stop: &dyn Fn() -> bool,
    eval: F,
) -> Option<Vec<T>>
where
    T: Copy + Default + Send,
    F: Fn(&SkullTriangulation, &[(FixedVertexHandle, f64)]) -> T + Sync,
{
    let (w, h) = (info.width as usize, info.height as usize);
    let mut out = vec![T::default(); w * h];
    let rows_per_band = h.div_ceil(threads.max(1));
    let stopped = std::sync::atomic::AtomicBool::new(false);
    std::thread::scope(|scope| {
        let mut workers = Vec::new();
        for (band, chunk) in out.chunks_mut(rows_per_band * w).enumerate() {
            let (eval, stopped) = (&eval, &stopped);
            workers.push(scope.spawn(move || {
                // A copy per thread: the last-used-vertex hint then follows this thread's scan alone.
                let tri = tri.clone();
                let nn = tri.natural_neighbor();
                let mut weights = Vec::with_capacity(16);
                for (r, row) in chunk.chunks_mut(w).enumerate() {
                    if stopped.load(std::sync::atomic::Ordering::Relaxed) {
                        return;
                    }
                    let j = (band * rows_per_band + r) as u32;
                    for k in 0..w {
                        // Serpentine: odd rows right to left, so each query starts next to the last one.
                        let i = if r % 2 == 0 { k } else { w - 1 - k };
                        let c = info.texel_center(i as u32, j);
                        let p = Point2::new(c[0] as f64, c[1] as f64);
                        nn.get_weights(p, &mut weights);
                        if weights.is_empty() || weights.iter().any(|(_, wt)| !wt.is_finite()) {
                            weights.clear();
                            if let Some(v) = tri.nearest_neighbor(p) {
                                weights.push((v.fix(), 1.0));
                            }
                        }
                        row[i] = eval(&tri, &weights);
                    }
                }
            }));
        }
        while !workers.iter().all(|w| w.is_finished()) {
            if stop() {
                stopped.store(true, std::sync::atomic::Ordering::Relaxed);
                break;
            }
            std::thread::sleep(STOP_POLL);
        }
    });
    (!stopped.into_inner()).then_some(out)
}

#[cfg(test)]
mod tests {
    use std::sync::OnceLock;

    use image::{DynamicImage, ImageFormat};

    use super::*;
    use crate::capture::CaptureSet;
    use crate::capture::actor::{ActorConfig, VirtualActor};
    use crate::fit::{FitConfig, fit};

    /// Spacing of the actor's skull grid in u (mm): `VirtualActor::skull_mesh` samples every 2.5 mm in x and y,
    /// and the camera's perspective stretches that by up to 600 / (600 - 16) (the brow stands 16 mm forward).
    const SKULL_GRID_U_MM: f32 = 2.6;
    /// Largest distance from a texel centre to a natural neighbour on that grid: the far corner of a cell
    /// next to the texel's own, whose circumcircle (radius h / sqrt 2) still holds the texel.
    const NEIGHBOUR_REACH_MM: f32 = std::f32::consts::SQRT_2 * SKULL_GRID_U_MM;
    /// Radius of the cap that closes each socket in `VirtualActor::skull_z`: scleral radius 12 mm plus the
    /// actor's 0.6 mm lid thickness. Laterally the cap stands above the face at its rim, so skull_z has a
    /// step there (about 2.5 mm) that no 2.5 mm grid can carry; the tests leave that ring out.
    const CAP_RADIUS_MM: f32 = 12.6;

    struct Fixture {
        actor: VirtualActor,
        capture: CaptureSet,
        curvature: Curvature,
    }

    fn fixture() -> &'static Fixture {
        static F: OnceLock<Fixture> = OnceLock::new();
        F.get_or_init(|| {
            let actor = VirtualActor::new(ActorConfig::default()).unwrap();
            let capture = actor.capture();
            let curvature = Curvature::new(&actor);
            Fixture { actor, capture, curvature }
        })
    }

    fn fitted_model() -> &'static SubjectModel {
        static M: OnceLock<SubjectModel> = OnceLock::new();
        M.get_or_init(|| fit(&fixture().capture, &FitConfig::default()).unwrap())
    }

    /// The domain `skull_domain` gives the actor's fitted model, from the capture's skin alone.
    fn actor_domain() -> ([f32; 2], [f32; 2]) {
        let mut lo = Vec2::splat(f32::INFINITY);
        let mut hi = Vec2::splat(f32::NEG_INFINITY);
        for uv in fixture().capture.skin.rest_u.chunks_exact(2) {
            lo = lo.min(Vec2::new(uv[0], uv[1]));
            hi = hi.max(Vec2::new(uv[0], uv[1]));
        }
        ((lo - SKULL_DOMAIN_MARGIN_MM).to_array(), (hi + SKULL_DOMAIN_MARGIN_MM).to_array())
    }

    fn gradient(actor: &VirtualActor, x: f32, y: f32) -> Vec2 {
        // 0.01 mm central differences: far below the 0.7 mm width of the narrowest crease of skull_z, and
        // f32 round-off of z (about 1e-6 mm) stays below 1e-4 in the slope.
        let e = 0.01;
        Vec2::new(
            (actor.skull_z(x + e, y) - actor.skull_z(x - e, y)) / (2.0 * e),
            (actor.skull_z(x, y + e) - actor.skull_z(x, y - e)) / (2.0 * e),
        )
    }

    fn analytic_normal(actor: &VirtualActor, x: f32, y: f32) -> Vec3 {
        let g = gradient(actor, x, y);
        Vec3::new(-g.x, -g.y, 1.0).normalize()
    }

    /// Spectral norm of a symmetric 2 x 2 matrix from second differences of `f` with step `e`.
    fn hessian_norm(f: impl Fn(f32, f32) -> f64, e: f32) -> f64 {
        let e2 = (e * e) as f64;
        let fxx = (f(e, 0.0) - 2.0 * f(0.0, 0.0) + f(-e, 0.0)) / e2;
        let fyy = (f(0.0, e) - 2.0 * f(0.0, 0.0) + f(0.0, -e)) / e2;
        let fxy = (f(e, e) - f(e, -e) - f(-e, e) + f(-e, -e)) / (4.0 * e2);
        let half_trace = 0.5 * (fxx + fyy);
        let disc = (half_trace * half_trace - (fxx * fyy - fxy * fxy)).max(0.0).sqrt();
        half_trace.abs() + disc
    }

    /// Local bounds of the actor's skull derivatives on a 0.5 mm grid: `m2` the Hessian norm of skull_z,
    /// `m3` the larger Hessian norm of its two slopes (third derivatives).
    struct Curvature {
        origin: Vec2,
        step: f32,
        nx: usize,
        ny: usize,
        m2: Vec<f32>,
        m3: Vec<f32>,
    }

    impl Curvature {
        fn new(actor: &VirtualActor) -> Curvature {
            let (origin, step) = (Vec2::new(-72.0, -44.0), 0.5);
            let (nx, ny) = (289, 189);
            let (mut m2, mut m3) = (Vec::with_capacity(nx * ny), Vec::with_capacity(nx * ny));
            for j in 0..ny {
                for i in 0..nx {
                    let (x, y) = (origin.x + i as f32 * step, origin.y + j as f32 * step);
                    m2.push(hessian_norm(|dx, dy| actor.skull_z(x + dx, y + dy) as f64, 0.05) as f32);
                    let slope = |k: usize| move |dx, dy| gradient(actor, x + dx, y + dy)[k] as f64;
                    m3.push(hessian_norm(slope(0), 0.25).max(hessian_norm(slope(1), 0.25)) as f32);
                }
            }
            Curvature { origin, step, nx, ny, m2, m3 }
        }

        /// Largest (m2, m3) within `reach` mm (a square) of (x, y).
        fn max_near(&self, x: f32, y: f32, reach: f32) -> (f32, f32) {
            let lo = ((Vec2::new(x, y) - reach - self.origin) / self.step).floor().max(Vec2::ZERO);
            let hi = ((Vec2::new(x, y) + reach - self.origin) / self.step).ceil();
            let (i1, j1) = ((hi.x as usize).min(self.nx - 1), (hi.y as usize).min(self.ny - 1));
            let (mut m2, mut m3) = (0.0f32, 0.0f32);
            for j in lo.y as usize..=j1 {
                for i in lo.x as usize..=i1 {
                    m2 = m2.max(self.m2[j * self.nx + i]);
                    m3 = m3.max(self.m3[j * self.nx + i]);
                }
            }
            (m2, m3)
        }
    }

    /// Texels of a skull map whose lifted point lies inside the actor's skull grid (one cell in from its
    /// border, so u is inside the hull) and at least `rim_clearance` mm from the cap rims: (texel index,
    /// lifted point).
    fn checked_texels(info: &TextureInfo, depth: &[u16], rim_clearance: f32) -> Vec<(usize, Vec3)> {
        let f = fixture();
        let mut out = Vec::new();
        for j in 0..info.height {
            for i in 0..info.width {
                let k = (j * info.width + i) as usize;
                let p = f.capture.camera.unproject(Vec2::from(info.texel_center(i, j)), info.value_of(depth[k]));
                // The actor's skull grid spans x in [-70, 70], y in [-42, 48].
                if !(p.x > -67.5 && p.x < 67.5 && p.y > -39.5 && p.y < 45.5) {
                    continue;
                }
                let rim = f
                    .capture
                    .eyes
                    .iter()
                    .map(|e| {
                        ((p.truncate() - Vec2::new(e.center_mm[0], e.center_mm[1])).length() - CAP_RADIUS_MM).abs()
                    })
                    .fold(f32::INFINITY, f32::min);
                if rim >= rim_clearance {
                    out.push((k, p));
                }
            }
        }
        out
    }

    fn bake_actor_depth(resolution: u32) -> (TextureInfo, Vec<u16>) {
        let f = fixture();
        let (lo, hi) = actor_domain();
        bake_skull_depth(&f.capture.camera, &f.capture.skull, lo, hi, resolution, 2).unwrap()
    }

    #[test]
    fn skull_depth_lifts_onto_the_analytic_skull() {
        let f = fixture();
        let (info, depth) = bake_actor_depth(128);
        assert_eq!((info.kind, info.width, info.height, info.channels), (TextureKind::SkullDepth, 128, 128, 1));
        assert_eq!(depth.len(), 128 * 128);
        // A texel's natural neighbours lie within NEIGHBOUR_REACH_MM of it: leave out texels that close to
        // the step of skull_z at the cap rims.
        let texels = checked_texels(&info, &depth, NEIGHBOUR_REACH_MM);
        // Guard against a vacuous test: the checked texels cover most of the map (the grid spans about
        // 140 x 90 of the 143 x 86 mm domain, the rim rings take about 12 %).
        assert!(texels.len() > 128 * 128 * 7 / 10, "only {} texels checked", texels.len());
        let mut worst = (0.0f32, Vec3::ZERO);
        for (k, p) in texels {
            let err = (p.z - f.actor.skull_z(p.x, p.y)).abs();
            let (m2, _) = f.curvature.max_near(p.x, p.y, NEIGHBOUR_REACH_MM);
            // Sibson's coordinates are non-negative, sum to 1 and reproduce linear functions, so by Taylor
            // the error is at most m2 / 2 * sum(w_i |x_i - p|^2); inside a grid cell that sum is at most
            // h^2 / 2 (the cell centre), and neighbours just outside the cell add up to half again: 0.375 m2
            // h^2. Plus half a 16-bit step, and 1e-3 mm of f32 round-off in project / unproject (1e-7
            // relative of the 600 mm camera distance, a few operations deep).
            let tol = 0.375 * m2 * SKULL_GRID_U_MM * SKULL_GRID_U_MM + 0.5 * info.quantization_step() + 1e-3;
            assert!(err <= tol, "texel {k} lifts to {p}: {err} mm off the skull, tolerance {tol} mm");
            if err > worst.0 {
                worst = (err, p);
            }
        }
        // On this face the bound is a few tenths of a mm at the brow ridge; the lift is never worse.
        assert!(worst.0 < 0.35, "worst lift error {} mm at {}", worst.0, worst.1);
    }

    #[test]
    fn skull_normal_matches_the_analytic_normal() {
        let f = fixture();
        let (lo, hi) = actor_domain();
        let (info, depth) = bake_actor_depth(96);
        let (ninfo, normal) = bake_skull_normal(&f.capture.camera, &f.capture.skull, lo, hi, 96, 2).unwrap();
        assert_eq!(
            (ninfo.kind, ninfo.channels, ninfo.value_min, ninfo.value_max),
            (TextureKind::SkullNormal, 3, -1.0, 1.0)
        );
        assert_eq!((ninfo.domain_min, ninfo.domain_max, ninfo.width), (info.domain_min, info.domain_max, 96));
        assert_eq!(normal.len(), 3 * 96 * 96);
        // A vertex normal averages faces within sqrt 2 h of the vertex, and the texel's natural neighbours are
        // within NEIGHBOUR_REACH_MM of it: twice the reach away from the rim step.
        let texels = checked_texels(&info, &depth, 2.0 * NEIGHBOUR_REACH_MM);
        assert!(texels.len() > 96 * 96 / 2, "only {} texels checked", texels.len());
        let mut angles = Vec::with_capacity(texels.len());
        for (k, p) in texels {
            let n = Vec3::from_array(std::array::from_fn(|c| ninfo.value_of(normal[3 * k + c])));
            assert!((n.length() - 1.0).abs() < 1e-3, "texel {k}: |n| = {}", n.length());
            let angle = n.normalize().dot(analytic_normal(&f.actor, p.x, p.y)).clamp(-1.0, 1.0).acos();
            let (_, m3) = f.curvature.max_near(p.x, p.y, 2.0 * NEIGHBOUR_REACH_MM);
            // The angle between two normals (-g, 1) / |(-g, 1)| is at most the difference of their slopes g.
            // The texel's slope is a Sibson average of vertex slopes: by Taylor on g, m3 / 2 * (2 h^2) off;
            // each vertex slope (area-weighted face normals on a regular grid, a central difference) is
            // h^2 / 6 * m3 off per axis. Together 1.24 m3 h^2, plus 1e-3 rad for quantization (1 / 65535 per
            // component) and the finite differences of the reference.
            let tol = 1.24 * m3 * SKULL_GRID_U_MM * SKULL_GRID_U_MM + 1e-3;
            assert!(angle <= tol, "texel {k} at {p}: normal {n} is {angle} rad off, tolerance {tol} rad");
            angles.push(angle.to_degrees());
        }
        angles.sort_by(f32::total_cmp);
        // Most of the face is gently curved: half the texels are within a degree (0.5 degree seen).
        let median = angles[angles.len() / 2];
        assert!(median < 1.0, "median normal error {median} degrees");
    }

    /// A tilted plane, 5 mm grid over x in [-30, 30], y in [-20, 20].
    fn plane_mesh() -> TriMesh {
        let plane = |x: f32, y: f32| 0.2 * x - 0.1 * y + 3.0;
        let (nx, ny) = (13u32, 9u32);
        let mut positions_mm = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                let (x, y) = (-30.0 + 5.0 * i as f32, -20.0 + 5.0 * j as f32);
                positions_mm.extend([x, y, plane(x, y)]);
            }
        }
        let mut triangles = Vec::new();
        for j in 0..ny - 1 {
            for i in 0..nx - 1 {
                let a = j * nx + i;
                triangles.extend([a, a + 1, a + nx + 1, a, a + nx + 1, a + nx]);
            }
        }
        TriMesh { positions_mm, triangles }
    }

    #[test]
    fn a_plane_is_reproduced_exactly_and_extended_by_its_nearest_vertex() {
        let cam = ModelingCamera::facing_head(600.0);
        let mesh = plane_mesh();
        let (lo, hi) = ([-40.0, -30.0], [40.0, 30.0]);
        let (info, depth) = bake_skull_depth(&cam, &mesh, lo, hi, 64, 2).unwrap();
        let (ninfo, normal) = bake_skull_normal(&cam, &mesh, lo, hi, 64, 2).unwrap();
        // P maps planes to planes, so depth is affine in u, and Sibson's interpolation reproduces affine
        // functions: only half a 16-bit step and f32 round-off (1e-3 mm, see above) remain.
        let tol = 0.5 * info.quantization_step() + 1e-3;
        let plane_n = Vec3::new(-0.2, 0.1, 1.0).normalize();
        let corner = cam.project(Vec3::new(-30.0, 20.0, 0.2 * -30.0 - 0.1 * 20.0 + 3.0));
        let (mut inside, mut outside) = (0, 0);
        for j in 0..64 {
            for i in 0..64 {
                let k = (j * 64 + i) as usize;
                let u = Vec2::from(info.texel_center(i, j));
                let d = info.value_of(depth[k]);
                let p = cam.unproject(u, d);
                // One texel (1.25 mm) inside the grid's u outline.
                if p.x.abs() < 28.0 && p.y.abs() < 18.0 {
                    assert!((p.z - (0.2 * p.x - 0.1 * p.y + 3.0)).abs() <= tol, "texel {i}, {j} lifts to {p}");
                    inside += 1;
                }
                // Up and to the left of the hull the nearest vertex is the grid's (-30, 20) corner.
                if u.x < corner.0.x - 1.0 && u.y > corner.0.y + 1.0 {
                    assert!((d - corner.1).abs() <= tol, "texel {i}, {j}: {d} vs corner depth {}", corner.1);
                    outside += 1;
                }
                // Every vertex normal is the plane's: every texel's is too, to quantization (1 / 65535 per
                // component).
                let n = Vec3::from_array(std::array::from_fn(|c| ninfo.value_of(normal[3 * k + c])));
                assert!(n.abs_diff_eq(plane_n, 1e-4), "texel {i}, {j}: normal {n}");
            }
        }
        assert!(inside > 1500 && outside > 20, "{inside} texels inside, {outside} beyond the corner");
        // Row 0 is the top: the plane falls with y (-0.1 per mm), so the top row is shallower than the bottom.
        assert!(depth[0] < depth[63 * 64]);
    }

    #[test]
    fn rasterized_depth_lifts_onto_the_triangles_of_a_coarse_mesh() {
        // A tent: two 40 mm triangles meeting at a ridge along x = 0, 8 mm high. Sibson's interpolation of the
        // four vertices is smooth across the ridge and sags off the flat faces; the rasterized map does not.
        let cam = ModelingCamera::facing_head(600.0);
        let mesh = TriMesh {
            positions_mm: vec![-20.0, -20.0, 0.0, 20.0, -20.0, 0.0, 0.0, 20.0, 8.0, 0.0, -20.0, 8.0, -20.0, 20.0, 0.0],
            triangles: vec![0, 3, 2, 0, 2, 4, 3, 1, 2],
        };
        let (lo, hi) = ([-25.0, -25.0], [25.0, 25.0]);
        let nn = bake_skull_depth(&cam, &mesh, lo, hi, 128, 1).unwrap();
        let (info, depth) = rasterize_surface_depth(&cam, &mesh, nn.clone(), 128);
        // A coarser fill gives the same faces.
        let from_coarse =
            rasterize_surface_depth(&cam, &mesh, bake_skull_depth(&cam, &mesh, lo, hi, 32, 1).unwrap(), 128);
        let positions: Vec<Vec3> = mesh.positions_mm.chunks_exact(3).map(|p| Vec3::new(p[0], p[1], p[2])).collect();
        let off_plane = |p: Vec3| {
            mesh.triangles
                .chunks_exact(3)
                .filter_map(|t| {
                    let [a, b, c] = [0, 1, 2].map(|k| positions[t[k] as usize]);
                    let n = (b - a).cross(c - a).normalize();
                    let (ua, ub, uc) = (cam.project(a).0, cam.project(b).0, cam.project(c).0);
                    let u = cam.project(p).0;
                    let area = (ub - ua).perp_dot(uc - ua);
                    let wb = (u - ua).perp_dot(uc - ua) / area;
                    let wc = (ub - ua).perp_dot(u - ua) / area;
                    (wb > 0.01 && wc > 0.01 && 1.0 - wb - wc > 0.01).then(|| (p - a).dot(n).abs())
                })
                .next()
        };
        let (mut worst_raster, mut worst_nn, mut checked) = (0.0f32, 0.0f32, 0);
        for j in 0..128 {
            for i in 0..128 {
                let k = (j * 128 + i) as usize;
                let u = Vec2::from(info.texel_center(i, j));
                if let Some(e) = off_plane(cam.unproject(u, info.value_of(depth[k]))) {
                    let e2 = off_plane(cam.unproject(u, from_coarse.0.value_of(from_coarse.1[k]))).unwrap_or(0.0);
                    worst_raster = worst_raster.max(e).max(e2);
                    checked += 1;
                }
                if let Some(e) = off_plane(cam.unproject(u, nn.0.value_of(nn.1[k]))) {
                    worst_nn = worst_nn.max(e);
                }
            }
        }
        assert!(checked > 3000, "{checked} texels on the faces");
        assert!(worst_raster <= 0.5 * info.quantization_step() + 1e-3, "rasterized: {worst_raster} mm off a face");
        assert!(worst_nn > 0.3, "natural neighbours alone sag {worst_nn} mm (the case this map fixes)");
        // Beyond the mesh the natural-neighbour extension is kept.
        let outside = 127 * 128 + 64;
        assert!((info.value_of(depth[outside]) - nn.0.value_of(nn.1[outside])).abs() < 1e-2);
    }

    #[test]
    fn depth_range_is_padded_so_nothing_clips() {
        let (info, depth) = bake_actor_depth(32);
        let (min, max) = (*depth.iter().min().unwrap(), *depth.iter().max().unwrap());
        // The extremes sit 1 % of the span inside a range 1.02 spans wide: 0.01 / 1.02 * 65535 = 642.5 raw
        // steps from either end, give or take one step of f32 rounding.
        assert!((641..=644).contains(&min) && (65535 - 644..=65535 - 641).contains(&max), "raw {min}..{max}");
        assert!(info.value_min < info.value_max && info.unit.contains("unproject"));
        // A flat skull has no span: the 0.01 mm minimum pad keeps the range open.
        let flat = TriMesh {
            positions_mm: vec![-10.0, -10.0, 0.0, 10.0, -10.0, 0.0, 0.0, 10.0, 0.0],
            triangles: vec![0, 1, 2],
        };
        let cam = ModelingCamera::facing_head(600.0);
        let (info, depth) = bake_skull_depth(&cam, &flat, [-20.0; 2], [20.0; 2], 16, 1).unwrap();
        assert!((info.value_max - info.value_min - 0.02).abs() < 1e-5, "{info:?}");
        // Depth 0 everywhere is the middle of [-0.01, 0.01]: 32767.5, rounded either way.
        assert!(depth.iter().all(|&p| p == 32768 || p == 32767));
    }

    #[test]
    fn duplicate_vertices_do_not_break_the_triangulation() {
        let f = fixture();
        let (lo, hi) = actor_domain();
        let skull = &f.capture.skull;
        let n = (skull.positions_mm.len() / 3) as u32;
        // Every vertex twice, the second copy with its own triangles; and one vertex a third time, 5 mm farther
        // from the camera on the same ray (a fold behind the front surface, which the map must ignore).
        let mut doubled = skull.clone();
        doubled.positions_mm.extend_from_within(..);
        doubled.triangles.extend(skull.triangles.iter().map(|v| v + n));
        let k = 3 * 1000;
        let (u, depth) = f.capture.camera.project(Vec3::from_slice(&skull.positions_mm[k..k + 3]));
        doubled.positions_mm.extend(f.capture.camera.unproject(u, depth - 5.0).to_array());
        let bake = |mesh: &TriMesh| {
            let d = bake_skull_depth(&f.capture.camera, mesh, lo, hi, 48, 2).unwrap();
            let n = bake_skull_normal(&f.capture.camera, mesh, lo, hi, 48, 2).unwrap();
            (d, n)
        };
        assert!(bake(&doubled) == bake(skull), "duplicates changed the maps");
    }

    #[test]
    fn thread_count_does_not_change_the_texels() {
        let f = fixture();
        let (lo, hi) = actor_domain();
        let one = bake_skull_depth(&f.capture.camera, &f.capture.skull, lo, hi, 40, 1).unwrap();
        for threads in [0, 3, 40, MAX_THREADS] {
            let many = bake_skull_depth(&f.capture.camera, &f.capture.skull, lo, hi, 40, threads).unwrap();
            assert!(many == one, "{threads} threads changed the texels");
        }
    }

    #[test]
    fn globe_map_matches_the_globe_radius_and_shows_the_cornea() {
        let globe = GlobeShape::ADULT;
        let (info, texels) = bake_globe_depth(Eye::Right, &globe, 64).unwrap();
        assert_eq!(
            (info.kind, info.width, info.height, info.channels),
            (TextureKind::GlobeDepth { eye: Eye::Right }, 64, 64, 1)
        );
        let half_pi = std::f32::consts::FRAC_PI_2;
        assert_eq!((info.domain_min, info.domain_max), ([-half_pi; 2], [half_pi; 2]));
        assert_eq!((info.value_min, info.value_max), (12.0 - 0.01, globe.radius_mm_at(0.0) + 0.01));
        for j in 0..64 {
            for i in 0..64 {
                let [lon, lat] = info.texel_center(i, j);
                let angle = gaze_direction(lon, lat).angle_between(Vec3::Z);
                let r = info.value_of(texels[(j * 64 + i) as usize]);
                // Half a 16-bit step, plus f32 round-off of the angle and radius (1e-5 mm).
                let tol = 0.5 * info.quantization_step() + 1e-5;
                assert!((r - globe.radius_mm_at(angle)).abs() <= tol, "texel {i}, {j}: {r}");
            }
        }
        // The corneal bulge: the four centre texels (2 degrees off the axis, pi / 128 in longitude and
        // latitude) stand near the apex, 1.1 mm beyond the sclera (GlobeShape::ADULT's docs); 2 degrees off the
        // apex costs under 0.01 mm, so 1.05 mm leaves room. The corners are plain sclera.
        for (i, j) in [(31, 31), (32, 31), (31, 32), (32, 32)] {
            let r = info.value_of(texels[j * 64 + i]);
            assert!(r > 12.0 + 1.05 && r <= globe.radius_mm_at(0.0) + 1e-3, "centre texel {i}, {j}: {r}");
        }
        for k in [0, 63, 63 * 64, 64 * 64 - 1] {
            assert!((info.value_of(texels[k]) - 12.0).abs() <= info.quantization_step(), "corner {k}");
        }
    }

    fn decode(png: &[u8]) -> DynamicImage {
        image::load_from_memory_with_format(png, ImageFormat::Png).unwrap()
    }

    #[test]
    fn png_round_trips_the_raw_texels() {
        // 0 to 65534 in 15 even steps: both ends of the 16-bit range and both bytes of each value in use.
        let grey: Vec<u16> = (0..15u32).map(|k| (k * 4681) as u16).collect();
        let img = decode(&encode_png16(5, 3, 1, &grey).unwrap());
        assert_eq!((img.width(), img.height(), img.color()), (5, 3, image::ColorType::L16));
        assert_eq!(img.as_luma16().unwrap().as_raw(), &grey);
        // Byte order matters: 0x0102 and 0x0201 must stay apart.
        let rgb: Vec<u16> = vec![0x0102, 0x0201, 65535, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 65534];
        let img = decode(&encode_png16(3, 2, 3, &rgb).unwrap());
        assert_eq!((img.width(), img.height(), img.color()), (3, 2, image::ColorType::Rgb16));
        assert_eq!(img.as_rgb16().unwrap().as_raw(), &rgb);
    }

    #[test]
    fn the_normal_map_is_stored_at_8_bits_and_decodes_to_the_rounded_texels() {
        let info = TextureInfo {
            kind: TextureKind::SkullNormal,
            width: 3,
            height: 2,
            channels: 3,
            domain_min: [0.0, 0.0],
            domain_max: [1.0, 1.0],
            value_min: -1.0,
            value_max: 1.0,
            unit: String::new(),
        };
        let raw: Vec<u16> = (0..18u32).map(|k| (k * 3855 + 100) as u16).collect();
        let mut rounded = raw.clone();
        to_stored_precision(TextureKind::SkullNormal, &mut rounded);
        // Half an 8-bit step (257 / 2 raw) at most, and every value an 8-bit sample widened by 257.
        for (r, q) in raw.iter().zip(&rounded) {
            assert!((*r as i32 - *q as i32).abs() <= 128 && q % 257 == 0, "{r} -> {q}");
        }
        let img = decode(&encode_map_png(&info, &raw).unwrap());
        assert_eq!(img.color(), image::ColorType::Rgb8);
        // What the client decodes (`into_rgb16`) is the rounded texels, so the server's figures see the same.
        assert_eq!(img.into_rgb16().into_raw(), rounded);
        // The depth maps stay 16-bit.
        let depth = TextureInfo { kind: TextureKind::SkullDepth, channels: 1, ..info };
        assert_eq!(decode(&encode_map_png(&depth, &raw[..6]).unwrap()).color(), image::ColorType::L16);
    }

    #[test]
    fn a_crop_keeps_the_texels_and_the_points_they_stand_for() {
        let info = TextureInfo {
            kind: TextureKind::SkullDepth,
            width: 8,
            height: 4,
            channels: 1,
            domain_min: [-8.0, -2.0],
            domain_max: [8.0, 2.0],
            value_min: 0.0,
            value_max: 1.0,
            unit: String::new(),
        };
        let texels: Vec<u16> = (0..32).collect();
        // Texels are 2 x 1 mm: [-3, -1.5] .. [2.5, 0.2] meets columns 2..6 and rows 1..4.
        let (lo, hi) = texels_covering(&info, Vec2::new(-3.0, -1.5), Vec2::new(2.5, 0.2));
        assert_eq!((lo, hi), ([2, 1], [6, 4]));
        let (cut, values) = crop_texels(&(info.clone(), texels.clone()), lo, hi);
        assert_eq!((cut.width, cut.height, cut.domain_min, cut.domain_max), (4, 3, [-4.0, -2.0], [4.0, 1.0]));
        for j in 0..cut.height {
            for i in 0..cut.width {
                // The same texel centre, the same value.
                let c = cut.texel_center(i, j);
                assert_eq!(c, info.texel_center(i + 2, j + 1));
                assert_eq!(values[(j * cut.width + i) as usize], texels[((j + 1) * 8 + i + 2) as usize]);
            }
        }
        // Outside the map is clamped to it.
        assert_eq!(texels_covering(&info, Vec2::splat(-100.0), Vec2::splat(100.0)), ([0, 0], [8, 4]));
    }

    #[test]
    fn a_cancelled_bake_stops_with_cancelled() {
        let model = fitted_model();
        let config = BakeConfig { resolution: 256, globe_resolution: 64, threads: 2 };
        // Cancelled from the first check (in the scan), then from the third (between the globe maps).
        for n in [0, 2] {
            let checks = std::cell::Cell::new(0);
            let cancel = || {
                checks.set(checks.get() + 1);
                checks.get() > n
            };
            let mut report = |_: &str, _: f32| {};
            let got = bake_textures_with_progress(model, &config, &mut Progress::new(&mut report, &cancel));
            check_err(got, BakeErrorKind::Cancelled, "cancelled");
        }
        let mut report = |_: &str, _: f32| {};
        let all = bake_textures_with_progress(model, &config, &mut Progress::new(&mut report, &|| false)).unwrap();
        assert_eq!(all, bake_textures(model, &config).unwrap());
    }

    #[test]
    fn bake_textures_gives_the_four_maps_of_a_model_in_order() {
        let model = fitted_model();
        let config = BakeConfig { resolution: 32, globe_resolution: 16, threads: 2 };
        let textures = bake_textures(model, &config).unwrap();
        let kinds: Vec<TextureKind> = textures.iter().map(|t| t.info.kind).collect();
        let expected = [
            TextureKind::SkullDepth,
            TextureKind::SkullNormal,
            TextureKind::GlobeDepth { eye: Eye::Left },
            TextureKind::GlobeDepth { eye: Eye::Right },
        ];
        assert_eq!(kinds, expected);
        let (lo, hi) = skull_domain(model);
        assert_eq!((lo, hi), actor_domain());
        let skull = &model.full.as_ref().unwrap().skull;
        let direct = [
            bake_skull_depth(&model.camera, skull, lo, hi, 32, 1).unwrap(),
            bake_skull_normal(&model.camera, skull, lo, hi, 32, 1).unwrap(),
            bake_globe_depth(Eye::Left, &model.eyes[0].globe, 16).unwrap(),
            bake_globe_depth(Eye::Right, &model.eyes[1].globe, 16).unwrap(),
        ];
        for (t, (info, mut raw)) in textures.iter().zip(direct) {
            assert_eq!(t.info, info);
            let img = decode(&t.png);
            assert_eq!((img.width(), img.height()), (info.width, info.height));
            // As the client decodes them (`into_rgb16` widens the 8-bit normal map): the texels at the precision
            // they are stored with.
            let decoded: Vec<u16> = match info.channels {
                1 => img.into_luma16().into_raw(),
                _ => img.into_rgb16().into_raw(),
            };
            to_stored_precision(info.kind, &mut raw);
            assert_eq!(decoded, raw, "{:?}", info.kind);
        }
        assert_eq!(BakeConfig::default(), BakeConfig { resolution: 1024, globe_resolution: 256, threads: 0 });
    }

    /// Asserts an error of `kind` whose message mentions `needle` and follows the house style.
    fn check_err<T: std::fmt::Debug>(result: Result<T, BakeError>, kind: BakeErrorKind, needle: &str) {
        let e = result.unwrap_err();
        assert_eq!(e.kind, kind, "{e}");
        assert!(e.message.contains(needle), "{e:?} should mention {needle:?}");
        assert!(e.message.starts_with(|c: char| !c.is_uppercase()) && !e.message.ends_with('.'), "{e}");
        assert_eq!(e.to_string(), e.message);
    }

    #[test]
    fn bad_inputs_are_errors_that_say_what_to_fix() {
        let f = fixture();
        let cam = f.capture.camera;
        let skull = plane_mesh();
        let (lo, hi) = ([-40.0, -30.0], [40.0, 30.0]);
        let depth = |mesh: &TriMesh| bake_skull_depth(&cam, mesh, lo, hi, 16, 1);

        let mut model = fitted_model().clone();
        model.full = None;
        check_err(bake_textures(&model, &BakeConfig::default()), BakeErrorKind::MissingSkull, "full");
        let empty = TriMesh { positions_mm: vec![], triangles: vec![] };
        check_err(depth(&empty), BakeErrorKind::MissingSkull, "no vertices");

        let mut m = skull.clone();
        m.triangles.extend([0, 1, 9999]);
        check_err(depth(&m), BakeErrorKind::BadMesh, "refers to vertex 9999");
        let mut m = skull.clone();
        m.triangles.push(0);
        check_err(depth(&m), BakeErrorKind::BadMesh, "multiple of 3");
        let mut m = skull.clone();
        m.positions_mm.pop();
        check_err(depth(&m), BakeErrorKind::BadMesh, "multiple of 3");
        for bad in [f32::NAN, f32::INFINITY] {
            let mut m = skull.clone();
            m.positions_mm[31] = bad;
            check_err(depth(&m), BakeErrorKind::BadMesh, "vertex 10 has a non-finite");
        }
        // 600 mm in front of the face is the camera's focal plane (ModelingCamera::facing_head(600)).
        let mut m = skull.clone();
        m.positions_mm[2] = 600.0;
        check_err(depth(&m), BakeErrorKind::BadMesh, "focal plane");
        let line =
            TriMesh { positions_mm: (0..5).flat_map(|i| [i as f32, 2.0 * i as f32, 0.0]).collect(), triangles: vec![] };
        check_err(depth(&line), BakeErrorKind::BadMesh, "span no area");
        let no_faces = TriMesh { triangles: vec![], ..skull.clone() };
        assert!(depth(&no_faces).is_ok());
        check_err(bake_skull_normal(&cam, &no_faces, lo, hi, 16, 1), BakeErrorKind::BadMesh, "no triangles");
        let zero = ModelingCamera { matrix: [0.0; 16] };
        check_err(bake_skull_depth(&zero, &skull, lo, hi, 16, 1), BakeErrorKind::BadMesh, "camera");

        for r in [0, 15, 4097] {
            check_err(
                bake_skull_depth(&cam, &skull, lo, hi, r, 1),
                BakeErrorKind::BadConfig,
                &format!("resolution is {r}"),
            );
        }
        check_err(
            bake_skull_depth(&cam, &skull, lo, hi, 16, MAX_THREADS + 1),
            BakeErrorKind::BadConfig,
            "threads is 257",
        );
        for (a, b) in [([0.0, 0.0], [0.0, 10.0]), ([f32::NAN, 0.0], [10.0, 10.0]), ([5.0, 0.0], [1.0, 10.0])] {
            check_err(bake_skull_depth(&cam, &skull, a, b, 16, 1), BakeErrorKind::BadConfig, "domain");
        }
        let model = fitted_model();
        let bad = BakeConfig { globe_resolution: 8, ..BakeConfig::default() };
        check_err(bake_textures(model, &bad), BakeErrorKind::BadConfig, "globe_resolution is 8");
        let mut m = model.clone();
        m.skin.rest_u[3] = f32::NAN;
        check_err(
            bake_textures(&m, &BakeConfig { resolution: 16, globe_resolution: 16, threads: 1 }),
            BakeErrorKind::BadMesh,
            "rest_u[3]",
        );

        let mut globe = GlobeShape::ADULT;
        globe.limbus_radius_mm = 9.0;
        check_err(bake_globe_depth(Eye::Left, &globe, 16), BakeErrorKind::BadMesh, "limbus < cornea < sclera");

        check_err(encode_png16(2, 2, 2, &[0; 8]), BakeErrorKind::Encode, "2 channels");
        check_err(encode_png16(2, 2, 1, &[0; 5]), BakeErrorKind::Encode, "5 texel values");
        check_err(encode_png16(0, 2, 1, &[]), BakeErrorKind::Encode, "at least 1");
    }
}
