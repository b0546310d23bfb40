//! The target's own maps: its skull depth and normal maps baked from the skin the modeling camera sees, its
//! globe depth maps, and the per-vertex depth offsets that keep every moving vertex where it is at rest.

use glam::{Vec2, Vec3};

use gazeskin_shared::ModelingCamera;
use gazeskin_shared::gaze::Eye;
use gazeskin_shared::lift::DepthMap;
use gazeskin_shared::model::{EyeGeometry, TriMesh};
use gazeskin_shared::target::VertexRole;

use super::{TransferConfig, TransferError, TransferErrorKind, err};
use crate::bake::{
    BakeError, BakedTexture, MAX_NORMAL_RESOLUTION, RawMap, bake_globe_depth, bake_skull_depth_and_normal,
    encode_png16, rasterize_surface_depth,
};
use crate::geometry::{CellGrid, PlaneTriangle};

/// Cells of the visibility buffer (mm).
const VISIBILITY_CELL_MM: f32 = 0.5;

/// A skin vertex this far (mm) behind the front-most surface at its u is hidden.
const HIDDEN_BEHIND_MM: f32 = 1.0;

/// The target's baked maps and depth offsets.
pub(crate) struct TargetMaps {
    /// Skull depth, skull normal, then the left and right globe depth maps, as PNG.
    pub textures: Vec<BakedTexture>,
    /// Per vertex: what the depth map misses at a moving vertex's rest u (0 for the others).
    pub depth_offset_mm: Vec<f32>,
    /// The same maps as the client decodes them, for the figures of the transfer report.
    pub pose_maps: gazeskin_shared::pose::PoseMaps,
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
pub(crate) fn visible_skull(
    camera: &ModelingCamera,
    aligned: &[Vec3],
    triangles: &[[u32; 3]],
    skin: &[bool],
    eyeball: &[bool],
    domain: ([f32; 2], [f32; 2]),
) -> TriMesh {
    let visible = visible_vertices(camera, aligned, triangles, skin, eyeball, domain);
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

/// Bakes the target's maps from its `skull` (see [`visible_skull`]) and globes, and the depth offsets of its
/// moving vertices.
///
/// Natural-neighbour maps at the normal map's resolution give the normals (they only shade) and the depth's
/// extension over holes and beyond the mesh. The depth map itself is then rasterized from the target's own
/// triangles at the full resolution, so skin lifted from it stays on the target's surface.
pub(crate) fn bake_target_maps(
    camera: &ModelingCamera,
    skull: &TriMesh,
    domain: ([f32; 2], [f32; 2]),
    eyes: &[EyeGeometry; 2],
    aligned: &[Vec3],
    roles: &[VertexRole],
    config: &TransferConfig,
) -> Result<TargetMaps, TransferError> {
    let coarse = config.bake.resolution.min(MAX_NORMAL_RESOLUTION);
    let (fill, (normal_info, normal)) =
        bake_skull_depth_and_normal(camera, skull, domain.0, domain.1, coarse, config.bake.threads)
            .map_err(bake_err)?;
    let (depth_info, depth) = rasterize_surface_depth(camera, skull, fill, config.bake.resolution);
    let map = DepthMap::try_new(depth_info.clone(), depth.clone())
        .ok_or_else(|| err(TransferErrorKind::Internal, "baked depth map has the wrong size"))?;
    let depth_offset_mm = depth_offsets(camera, &map, aligned, roles);
    let mut maps = vec![(depth_info, depth), (normal_info, normal)];
    for (eye, geometry) in Eye::BOTH.iter().zip(eyes) {
        maps.push(bake_globe_depth(*eye, &geometry.globe, config.bake.globe_resolution).map_err(bake_err)?);
    }
    let pose_maps = gazeskin_shared::pose::PoseMaps::from_textures(maps.iter().map(|(i, t)| (i, t.as_slice())))
        .map_err(|e| err(TransferErrorKind::Internal, format!("baked maps: {e}")))?;
    Ok(TargetMaps { textures: encode_maps(&maps)?, depth_offset_mm, pose_maps })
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
        encode_png16(info.width, info.height, info.channels, texels)
            .map(|png| BakedTexture { info: info.clone(), png })
            .map_err(bake_err)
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
