//! The target's own maps: its skull depth and normal maps baked from the skin the modeling camera sees, cut to
//! what its moving skin reaches and sized by a lift error bound, its globe depth maps, and the per-vertex depth
//! offsets that keep every moving vertex where it is at rest.

use glam::{Vec2, Vec3};

use gazeskin_shared::gaze::Eye;
use gazeskin_shared::lift::DepthMap;
use gazeskin_shared::model::{EyeGeometry, TriMesh};
use gazeskin_shared::target::VertexRole;
use gazeskin_shared::texture::{TextureInfo, TextureKind};
use gazeskin_shared::{Matrix, ModelingCamera};

use super::{TransferConfig, TransferError, TransferErrorKind, err};
use crate::bake::{
    BakeError, BakedTexture, MAX_NORMAL_RESOLUTION, RawMap, bake_globe_depth, bake_skull_depth_and_normal, crop_texels,
    encode_map_png, rasterize_surface_depth_over, texels_covering, to_stored_precision,
};
use crate::geometry::{CellGrid, PlaneTriangle};

/// Cells of the visibility buffer (mm).
const VISIBILITY_CELL_MM: f32 = 0.5;

/// A skin vertex this far (mm) behind the front-most surface at its u is hidden.
const HIDDEN_BEHIND_MM: f32 = 1.0;

/// The largest lift error (mm) the target's skull depth map may have against the full map it is cut from:
/// the 3D distance between a point lifted from it (`DepthMap::lift`) and the same u lifted from a map of the
/// whole skull domain at the bake's resolution (the map targets had before), at every u the moving skin
/// reaches ([`reach`]). A tenth of the client form's 0.01 mm bound would be lost in the lid skin's 0.5 mm;
/// 0.05 mm is a tenth of that thickness and a third of the reference map's own texel.
pub const LIFT_ERROR_BOUND_MM: f32 = 0.05;

/// The crop holds the moving skin's displacement at the transfer's probe states (gaze 25 degrees each way,
/// the lids shut and wide, each action unit) times this, so gaze to about 37 degrees and lids past the probes
/// stay on the map.
const REACH_SCALE: f32 = 1.5;

/// Margin (mm in u) of the crop around what the moving skin reaches.
const CROP_MARGIN_MM: f32 = 2.0;

/// Depth map texel sizes tried, as multiples of the full map's texel, coarsest first; the first whose lift
/// error is within [`LIFT_ERROR_BOUND_MM`] is kept (1 is the full map's own texels, cut out).
const TEXEL_FACTORS: [f32; 6] = [4.0, 3.0, 2.5, 2.0, 1.5, 1.0];

/// How the target's skull maps were cut and sized, and what it cost.
#[derive(Clone, Debug, PartialEq)]
pub struct SkullMapSizing {
    /// The rectangle (mm in u) the full maps cover: the subject's skull domain.
    pub full_domain: ([f32; 2], [f32; 2]),
    /// Width and height (texels) of the full depth map (the bake's resolution).
    pub full_size: [u32; 2],
    /// The depth map's rectangle (mm in u): what the moving skin reaches, widened by a margin, in the full
    /// domain.
    pub depth_domain: ([f32; 2], [f32; 2]),
    /// Width and height (texels) of the depth map.
    pub depth_size: [u32; 2],
    /// Width and height (texels) of the normal map: the full normal map's texels over the same rectangle.
    pub normal_size: [u32; 2],
    /// The texel sizes tried, coarsest first, up to the one kept.
    pub tried: Vec<TexelTrial>,
    /// The kept depth map's largest lift error (mm) against the full map over the reached points.
    pub lift_error_mm: f32,
    /// Largest angle (degrees) between the stored normal map's normal (8-bit, cropped) and the full 16-bit
    /// map's over the same points.
    pub normal_error_degrees: f32,
    /// Largest angle (degrees) between a normal transported from rest to a reached point with the stored map
    /// and with the full 16-bit map (what the pose does with them, `pose::transport`).
    pub transported_normal_error_degrees: f32,
    /// Points the errors were measured at: per moving vertex its rest u~ and every u~ it reaches.
    pub n_points: usize,
}

/// One depth map texel size tried and its lift errors against the full map over the reached points.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TexelTrial {
    /// Texel width (mm along u_x).
    pub texel_mm: f32,
    /// Largest lift error (mm).
    pub max_mm: f32,
    /// The 99.9th percentile of the lift error (mm).
    pub p999_mm: f32,
    /// Fraction of the points whose lift error exceeds [`LIFT_ERROR_BOUND_MM`].
    pub over_bound: f32,
}

/// The target's baked maps and depth offsets.
pub(crate) struct TargetMaps {
    /// Skull depth, skull normal, then the left and right globe depth maps, as PNG.
    pub textures: Vec<BakedTexture>,
    /// Per vertex: what the depth map misses at a moving vertex's rest u (0 for the others).
    pub depth_offset_mm: Vec<f32>,
    /// The same maps as the client decodes them, for the figures of the transfer report.
    pub pose_maps: gazeskin_shared::pose::PoseMaps,
    /// How the skull maps were cut and sized.
    pub sizing: SkullMapSizing,
}

fn bake_err(e: BakeError) -> TransferError {
    err(TransferErrorKind::Internal, format!("bake: {e}"))
}

/// The target's skull: its `skin` triangles that face the modeling camera and whose vertices it sees.
///
/// Only the skin the modeling camera sees: surfaces hidden behind others (the underside of a lid fold, the
/// sides of the nose, sockets) project onto the same u with other depths and would fold the depth map, and
/// surfaces that turn their back to it (the inside of the back of the head, seen through the eye openings)
/// would put the map over the fissures 170 mm behind the face, where closing lids would follow it. The
/// eyeballs hide the socket behind them (ICT's, 30 mm back), so that the map spans each fissure from its
/// margins.
///
/// A mesh without eyeball parts gets the globes it is given (`generated`: the subject's, seated in its
/// fissures) as occluders instead: skin that folds into a socket behind its lids (ICT-FaceKit's face without
/// its eyeballs) would otherwise put the map over each fissure at the socket's depth, and closing lids would
/// sink into it behind the globe.
pub(crate) fn visible_skull(
    camera: &ModelingCamera,
    aligned: &[Vec3],
    triangles: &[[u32; 3]],
    skin: &[bool],
    (eyeball, generated): (&[bool], Option<&[EyeGeometry; 2]>),
    domain: ([f32; 2], [f32; 2]),
) -> TriMesh {
    let (mut occluding, mut with_globes) = (eyeball.to_vec(), triangles.to_vec());
    let mut positions = aligned.to_vec();
    if let Some(eyes) = generated {
        for eye in eyes {
            let (points, tris) = globe_surface(eye, positions.len() as u32);
            positions.extend(points);
            with_globes.extend(tris);
        }
        occluding.resize(positions.len(), true);
    }
    let mut skin_ext = skin.to_vec();
    skin_ext.resize(positions.len(), false);
    let mut visible = visible_vertices(camera, &positions, &with_globes, &skin_ext, &occluding, domain);
    visible.truncate(aligned.len());
    let keep: Vec<bool> = (0..aligned.len()).map(|i| skin[i] && visible[i]).collect();
    let mut remap = vec![u32::MAX; aligned.len()];
    let mut positions = Vec::new();
    for (i, p) in aligned.iter().enumerate() {
        if keep[i] {
            remap[i] = (positions.len() / 3) as u32;
            positions.extend(p.to_array());
        }
    }
    let tri: Vec<u32> = triangles
        .iter()
        .filter(|t| t.iter().all(|&v| keep[v as usize]) && faces_camera(camera, aligned, t))
        .flat_map(|t| t.map(|v| remap[v as usize]))
        .collect();
    TriMesh { positions_mm: positions, triangles: tri }
}

/// Where the moving skin goes: per moving vertex (`moving`) its rest u~ (`rest_u`) paired with itself and
/// with `rest + s U~ w` for every probe's weights `w` (relative to the neutral ones) and s in 1 and
/// [`REACH_SCALE`].
pub(crate) fn reach(rest_u: &[f32], u_t: &Matrix, probes: &[Vec<f32>], moving: &[bool]) -> Vec<(Vec2, Vec2)> {
    let mut out = Vec::new();
    for (i, _) in moving.iter().enumerate().filter(|(_, m)| **m) {
        let rest = Vec2::new(rest_u[2 * i], rest_u[2 * i + 1]);
        out.push((rest, rest));
        for w in probes {
            let mut d = Vec2::ZERO;
            for (c, wc) in w.iter().enumerate().take(u_t.n_cols()) {
                d += Vec2::new(u_t.get(2 * i, c), u_t.get(2 * i + 1, c)) * *wc;
            }
            out.extend([(rest, rest + d), (rest, rest + REACH_SCALE * d)]);
        }
    }
    out
}

/// The bounding box of every reached point, widened by [`CROP_MARGIN_MM`], inside `domain`; all of `domain`
/// when nothing moves.
fn reach_box(reach: &[(Vec2, Vec2)], (lo, hi): ([f32; 2], [f32; 2])) -> (Vec2, Vec2) {
    let (dlo, dhi) = (Vec2::from(lo), Vec2::from(hi));
    let (mut min, mut max) = (Vec2::splat(f32::INFINITY), Vec2::splat(f32::NEG_INFINITY));
    for p in reach.iter().flat_map(|(a, b)| [*a, *b]).filter(|p| p.is_finite()) {
        (min, max) = (min.min(p), max.max(p));
    }
    if !(min.is_finite() && max.is_finite()) {
        return (dlo, dhi);
    }
    let m = Vec2::splat(CROP_MARGIN_MM);
    ((min - m).clamp(dlo, dhi), (max + m).clamp(dlo, dhi))
}

/// Latitude and longitude steps of the globe surfaces [`visible_skull`] rasterizes as occluders.
const OCCLUDER_GLOBE_STEPS: (u32, u32) = (16, 32);

/// A globe's surface (sclera and cornea, head frame) as triangles whose vertices are numbered from `base`.
fn globe_surface(eye: &EyeGeometry, base: u32) -> (Vec<Vec3>, Vec<[u32; 3]>) {
    let (n_lat, n_lon) = OCCLUDER_GLOBE_STEPS;
    let c = Vec3::from(eye.center_mm);
    let mut points = Vec::new();
    for a in 0..=n_lat {
        let theta = std::f32::consts::PI * a as f32 / n_lat as f32;
        for b in 0..=n_lon {
            let phi = std::f32::consts::TAU * b as f32 / n_lon as f32;
            let dir = Vec3::new(theta.sin() * phi.cos(), theta.sin() * phi.sin(), theta.cos());
            points.push(c + eye.globe.surface_point(dir));
        }
    }
    let row = n_lon + 1;
    let tris = (0..n_lat)
        .flat_map(|a| (0..n_lon).map(move |b| base + a * row + b))
        .flat_map(|i| [[i, i + 1, i + row], [i + 1, i + row + 1, i + row]])
        .collect();
    (points, tris)
}

/// Bakes the target's maps from its `skull` (see [`visible_skull`]) and globes, and the depth offsets of its
/// moving vertices.
///
/// Natural-neighbour maps at the normal map's resolution give the normals (they only shade) and the depth's
/// extension over holes and beyond the mesh. The depth map itself is rasterized from the target's own
/// triangles, so skin lifted from it stays on the target's surface. Both skull maps cover only what the moving
/// skin reaches (`reach`, see [`reach`]): the normal map is the full one's texels there, stored at 8 bits; the
/// depth map is rasterized there at the coarsest texel whose lift error against the full map at the bake's
/// resolution stays within [`LIFT_ERROR_BOUND_MM`].
#[allow(clippy::too_many_arguments)]
pub(crate) fn bake_target_maps(
    camera: &ModelingCamera,
    skull: &TriMesh,
    domain: ([f32; 2], [f32; 2]),
    eyes: &[EyeGeometry; 2],
    aligned: &[Vec3],
    roles: &[VertexRole],
    reach: &[(Vec2, Vec2)],
    config: &TransferConfig,
) -> Result<TargetMaps, TransferError> {
    let coarse = config.bake.resolution.min(MAX_NORMAL_RESOLUTION);
    let (fill, full_normal) =
        bake_skull_depth_and_normal(camera, skull, domain.0, domain.1, coarse, config.bake.threads)
            .map_err(bake_err)?;
    let reference = rasterize_surface_depth_over(camera, skull, &fill, domain, [config.bake.resolution; 2]);
    let (lo, hi) = reach_box(reach, domain);
    let (depth_info, depth, mut sizing) = sized_depth(camera, skull, &fill, &reference, (lo, hi), reach)?;
    let (nlo, nhi) = texels_covering(&full_normal.0, lo, hi);
    let (normal_info, mut normal) = crop_texels(&full_normal, nlo, nhi);
    to_stored_precision(TextureKind::SkullNormal, &mut normal);
    (sizing.normal_error_degrees, sizing.transported_normal_error_degrees) =
        normal_errors(&full_normal, (&normal_info, &normal), reach)?;
    sizing.normal_size = [normal_info.width, normal_info.height];
    tracing::debug!(?sizing, "target skull maps");
    let map = DepthMap::try_new(depth_info.clone(), depth.clone())
        .ok_or_else(|| err(TransferErrorKind::Internal, "baked depth map has the wrong size"))?;
    let depth_offset_mm = depth_offsets(camera, &map, aligned, roles);
    let mut maps = vec![(depth_info, depth), (normal_info, normal)];
    for (eye, geometry) in Eye::BOTH.iter().zip(eyes) {
        maps.push(bake_globe_depth(*eye, &geometry.globe, config.bake.globe_resolution).map_err(bake_err)?);
    }
    let pose_maps = gazeskin_shared::pose::PoseMaps::from_textures(maps.iter().map(|(i, t)| (i, t.as_slice())))
        .map_err(|e| err(TransferErrorKind::Internal, format!("baked maps: {e}")))?;
    Ok(TargetMaps { textures: encode_maps(&maps)?, depth_offset_mm, pose_maps, sizing })
}

/// The depth map over the full map's texels that meet `lo..hi`, rasterized at the coarsest of
/// [`TEXEL_FACTORS`] whose lift error against `reference` over the `reach` points is within
/// [`LIFT_ERROR_BOUND_MM`].
fn sized_depth(
    camera: &ModelingCamera,
    skull: &TriMesh,
    fill: &RawMap,
    reference: &RawMap,
    (lo, hi): (Vec2, Vec2),
    reach: &[(Vec2, Vec2)],
) -> Result<(TextureInfo, Vec<u16>, SkullMapSizing), TransferError> {
    let wrong_size = || err(TransferErrorKind::Internal, "baked depth map has the wrong size");
    let full = DepthMap::try_new(reference.0.clone(), reference.1.clone()).ok_or_else(wrong_size)?;
    let (rlo, rhi) = texels_covering(&reference.0, lo, hi);
    let cut = crop_texels(reference, rlo, rhi).0;
    let domain = (cut.domain_min, cut.domain_max);
    let texel_mm = (cut.domain_max[0] - cut.domain_min[0]) / cut.width as f32;
    let inverse = camera.to_mat4().inverse();
    let lift = |m: &DepthMap, u: Vec2| {
        let h = inverse * glam::Vec4::new(u.x, u.y, m.sample(u), 1.0);
        h.truncate() / h.w
    };
    let mut tried = Vec::new();
    for (k, f) in TEXEL_FACTORS.iter().enumerate() {
        let size = [(cut.width as f32 / f).ceil() as u32, (cut.height as f32 / f).ceil() as u32];
        let (info, texels) = rasterize_surface_depth_over(camera, skull, fill, domain, size);
        let map = DepthMap::try_new(info, texels).ok_or_else(wrong_size)?;
        let mut errors: Vec<f32> = reach.iter().map(|(_, u)| lift(&map, *u).distance(lift(&full, *u))).collect();
        errors.sort_by(f32::total_cmp);
        let error = errors.last().copied().unwrap_or(0.0);
        let over = errors.iter().filter(|&&e| e > LIFT_ERROR_BOUND_MM).count();
        tried.push(TexelTrial {
            texel_mm: texel_mm * cut.width as f32 / size[0] as f32,
            max_mm: error,
            p999_mm: errors.get(errors.len() * 999 / 1000).copied().unwrap_or(0.0),
            over_bound: over as f32 / errors.len().max(1) as f32,
        });
        if error <= LIFT_ERROR_BOUND_MM || k + 1 == TEXEL_FACTORS.len() {
            let sizing = SkullMapSizing {
                full_domain: (reference.0.domain_min, reference.0.domain_max),
                full_size: [reference.0.width, reference.0.height],
                depth_domain: domain,
                depth_size: size,
                normal_size: [0, 0],
                tried,
                lift_error_mm: error,
                normal_error_degrees: 0.0,
                transported_normal_error_degrees: 0.0,
                n_points: reach.len(),
            };
            return Ok((map.info, map.texels, sizing));
        }
    }
    unreachable!("the last texel factor is always kept")
}

/// The largest angles (degrees) between the `stored` normal map's normals and the `full` map's over the
/// reached points, and between normals transported from rest to each reached point with either.
fn normal_errors(
    full: &RawMap,
    (info, stored): (&TextureInfo, &[u16]),
    reach: &[(Vec2, Vec2)],
) -> Result<(f32, f32), TransferError> {
    use gazeskin_shared::pose::{GridMap, transport};
    let map = |info: &TextureInfo, raw: &[u16]| {
        GridMap::from_raw(info, raw).map_err(|e| err(TransferErrorKind::Internal, format!("baked normal map: {e}")))
    };
    let (full, stored) = (map(&full.0, &full.1)?, map(info, stored)?);
    let n = |m: &GridMap, u: Vec2| m.sample(u).truncate().normalize_or(Vec3::Z);
    let angle = |a: Vec3, b: Vec3| a.dot(b).clamp(-1.0, 1.0).acos().to_degrees();
    let (mut direct, mut transported) = (0.0f32, 0.0f32);
    for &(rest, u) in reach {
        direct = direct.max(angle(n(&stored, u), n(&full, u)));
        let n0 = n(&full, rest);
        let by_stored = transport(n(&stored, rest), n(&stored, u), n0);
        transported = transported.max(angle(by_stored.normalize_or(Vec3::Z), n(&full, u)));
    }
    Ok((direct, transported))
}

/// Per-vertex depth offsets: what the map misses at each moving vertex's rest u (hidden vertices, the
/// interpolation between vertices, 16-bit steps), so every vertex sits exactly where it was at rest and
/// slides parallel to the map (the paper's offset o, for every moving vertex).
fn depth_offsets(camera: &ModelingCamera, map: &DepthMap, aligned: &[Vec3], roles: &[VertexRole]) -> Vec<f32> {
    aligned
        .iter()
        .zip(roles)
        .map(|(p, role)| {
            if matches!(role, VertexRole::Covered | VertexRole::Extrapolated) {
                let (u, d) = camera.project(*p);
                d - map.sample(u)
            } else {
                0.0
            }
        })
        .collect()
}

/// PNG at the best compression is most of the bake: the large depth map (first) on a thread of its own, the
/// small maps beside it.
fn encode_maps(maps: &[RawMap]) -> Result<Vec<BakedTexture>, TransferError> {
    let encode = |(info, texels): &RawMap| {
        encode_map_png(info, texels).map(|png| BakedTexture { info: info.clone(), png }).map_err(bake_err)
    };
    let (first, rest) = maps.split_at(1);
    let (depth_png, rest_png) = std::thread::scope(|scope| {
        let depth = scope.spawn(|| encode(&first[0]));
        let rest: Vec<_> = rest.iter().map(encode).collect();
        (depth.join(), rest)
    });
    let mut textures =
        vec![depth_png.map_err(|_| err(TransferErrorKind::Internal, "the depth map's encoder panicked"))??];
    for t in rest_png {
        textures.push(t?);
    }
    Ok(textures)
}

/// The `skin` vertices the modeling camera sees: a depth buffer over the u-plane domain
/// ([`VISIBILITY_CELL_MM`] cells) into which every `skin` triangle facing the camera ([`faces_camera`]) and
/// every `occluder` triangle (the eyeballs: the socket behind them is not skin one sees) is rasterized; a skin
/// vertex of a facing triangle more than [`HIDDEN_BEHIND_MM`] behind the front-most surface at its u is hidden.
fn visible_vertices(
    camera: &ModelingCamera,
    positions: &[Vec3],
    triangles: &[[u32; 3]],
    skin: &[bool],
    occluder: &[bool],
    (dmin, dmax): ([f32; 2], [f32; 2]),
) -> Vec<bool> {
    let grid = CellGrid::with_cell_size(Vec2::from(dmin), Vec2::from(dmax), VISIBILITY_CELL_MM, 4096);
    let mut front = vec![f32::NEG_INFINITY; grid.width * grid.height];
    let mut on_facing = vec![false; positions.len()];
    for t in triangles {
        let is_skin = t.iter().all(|&v| skin[v as usize]) && faces_camera(camera, positions, t);
        if is_skin {
            for &v in t {
                on_facing[v as usize] = true;
            }
        } else if !t.iter().all(|&v| occluder[v as usize]) {
            continue;
        }
        // Depth grows toward the camera (`ModelingCamera::facing_head`).
        let Some(tri) = PlaneTriangle::new(t.map(|v| camera.project(positions[v as usize]))) else { continue };
        grid.rasterize(&tri, 1e-4, |k, d| front[k] = front[k].max(d));
    }
    positions
        .iter()
        .enumerate()
        .map(|(i, p)| {
            if !skin[i] || !on_facing[i] {
                return false;
            }
            let (u, d) = camera.project(*p);
            grid.cell_of(u).is_none_or(|k| d >= front[k] - HIDDEN_BEHIND_MM)
        })
        .collect()
}

/// Whether a triangle turns its front (counter-clockwise in the modeling-camera plane, as skin wound
/// outward does) to the camera. Through an eye opening the camera sees the inside of the back of the head,
/// which turns its back.
fn faces_camera(camera: &ModelingCamera, positions: &[Vec3], t: &[u32; 3]) -> bool {
    let p = t.map(|v| camera.project(positions[v as usize]).0);
    (p[1] - p[0]).perp_dot(p[2] - p[0]) > 0.0
}
