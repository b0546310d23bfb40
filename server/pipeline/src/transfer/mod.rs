//! Target transfer (paper section 5): bind any character mesh to a subject model.
//!
//! 1. Alignment: a similarity transform from the target's eye corners to the subject's (landmarks when given;
//!    else found from the mesh's eye holes, or from its eyeball parts), into the subject's head frame (mm).
//! 2. Non-rigid ICP (`nicp`, Amberg et al. 2007) of the target's eye region onto the subject's skin mesh.
//! 3. Snap: each registered vertex on the subject's skin gets the barycentric weights of its nearest subject
//!    triangle, the rows of B.
//! 4. Movement extrapolation for the target's vertices near the eyes that the model does not cover (inner lid
//!    margins, canthi, lashes): inverse-distance weights over the 10 nearest covered vertices in the rest
//!    frame, a blend weight that fades to zero toward the still head (no seam), and the radial offset o to
//!    the globe.
//! 5. The target's own skull depth and normal maps, baked from its own surface, so its skin slides on its own
//!    head; globes from its own eyeballs when it has them, else the subject's (the target is aligned to it).
//!
//! The result folds B and the extrapolation into a reduced model of the target (`gazeskin_shared::target`).
//!
//! Failure modes of the automatic alignment (without landmarks): a mesh with neither separate eyeball parts
//! nor eye holes (for example a face whose eyes are covered by triangles) cannot be aligned and gets
//! [`TransferErrorKind::EyeRegionNotFound`], whose message says how to send landmarks.
//!
//! Each stage is a module with a typed result: `analysis` (what the mesh is made of, found once), `align`,
//! `region`, `bind` (registration and B), `motion` (globes, extrapolation, U~), `untangle` (the fold repair)
//! and `maps`; [`transfer`] runs them in that order.

mod align;
mod analysis;
mod bind;
mod fissure;
mod landmarks;
mod lashes;
mod maps;
mod motion;
mod quality;
mod region;
mod subject;
mod untangle;

use std::collections::HashSet;
use std::time::Instant;

use glam::{Mat4, Vec2, Vec3};

use gazeskin_shared::model::{ReducedModel, SubjectModel};
use gazeskin_shared::target::{LidMarginLists, TargetModel, TargetRestMesh, TransferReport, VertexRole};

pub use align::{AlignedMesh, Alignment, check_alignable};
pub use analysis::MeshAnalysis;
pub use landmarks::{EyeCorners, LANDMARKS_HINT, LandmarkSpec, Landmarks, LidMargins, MAX_MARGIN_VERTICES};
pub use maps::{LIFT_ERROR_BOUND_MM, SkullMapSizing, TexelTrial};
pub use quality::{ClosureFigures, closure_figures};
pub use subject::{neutral_gaze, subject_eye_corners, subject_lid_margins};
pub use untangle::Untangled;
pub use untangle::{inside_fissures, without_fissure_spans};

use crate::bake::{BakeConfig, BakedTexture, skull_domain};
use crate::mesh::TargetMesh;
use crate::nicp::NicpConfig;
use crate::progress::{Cancelled, Progress};

/// Settings of a transfer.
#[derive(Clone, Debug)]
pub struct TransferConfig {
    /// Registration.
    pub nicp: NicpConfig,
    /// Baking of the target's own maps.
    pub bake: BakeConfig,
    /// Neighbours of an extrapolated vertex (the paper uses 10).
    pub n_neighbors: usize,
    /// Margin (mm) around the subject's skin in the modeling-camera plane that counts as eye region.
    pub region_margin_mm: f32,
    /// Distance (mm) over which extrapolated motion fades to zero away from covered skin.
    pub blend_mm: f32,
    /// A registered vertex within this distance (mm) of the subject's skin, off its boundary, is covered.
    pub cover_distance_mm: f32,
}

impl Default for TransferConfig {
    fn default() -> Self {
        TransferConfig {
            // The eye corners must land on the subject's (the target's canthi drive where its lids open): a
            // landmark weight that stays strong after Amberg's decay with stiffness (1000 * 0.5 / 100 = 5 at
            // the last step, against data weights of 1).
            nicp: NicpConfig { landmark_weight: 1000.0, ..NicpConfig::default() },
            bake: BakeConfig::default(),
            n_neighbors: 10,
            region_margin_mm: 12.0,
            blend_mm: 10.0,
            cover_distance_mm: 1.0,
        }
    }
}

/// What went wrong.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[non_exhaustive]
pub enum TransferErrorKind {
    /// The landmarks file is malformed or names vertices that do not exist.
    BadLandmarks,
    /// No landmarks and no eyeballs or eye holes to find the eyes by.
    EyeRegionNotFound,
    /// The mesh has eyeballs and nothing else: no skin in front of the eyes to animate.
    NoSkin,
    /// The mesh's eyes are shut in its rest pose: the model needs an open neutral pose.
    EyesClosed,
    /// The mesh does not reach the subject's eye region after alignment, or registration failed.
    RegistrationFailed,
    /// Stopped on request.
    Cancelled,
    /// The subject model lacks what a transfer needs (its full part).
    BadSubject,
    /// Baking the target's maps failed.
    Internal,
}

/// A failed transfer; the message says what to do.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct TransferError {
    /// What kind.
    pub kind: TransferErrorKind,
    /// Lower-case message with a hint.
    pub message: String,
}

fn err(kind: TransferErrorKind, message: impl Into<String>) -> TransferError {
    TransferError { kind, message: message.into() }
}

impl From<Cancelled> for TransferError {
    fn from(_: Cancelled) -> TransferError {
        cancelled()
    }
}

pub(crate) fn cancelled() -> TransferError {
    err(TransferErrorKind::Cancelled, "transfer cancelled")
}

/// What to transfer onto what.
#[derive(Clone, Copy, Debug)]
pub struct TransferRequest<'a> {
    /// The subject whose model the target gets.
    pub subject: &'a SubjectModel,
    /// Its id, recorded in the target document.
    pub subject_id: &'a str,
    /// The target's display name.
    pub name: &'a str,
    /// The character mesh.
    pub mesh: &'a TargetMesh,
    /// The user's landmarks, if sent.
    pub landmarks: Option<&'a Landmarks>,
    /// Settings.
    pub config: &'a TransferConfig,
}

/// What a transfer produces: the target document's content and its baked maps.
#[derive(Clone, Debug)]
pub struct TransferOutput {
    /// The bound target.
    pub target: TargetModel,
    /// Its skull depth and normal maps and globe depth maps.
    pub textures: Vec<BakedTexture>,
    /// Per vertex, whether it took part in the registration (the eye region's skin; `report.n_registered` of
    /// them): what a peer registration must be given to solve the same problem.
    pub registered: Vec<bool>,
    /// The maps of `textures` decoded as the client decodes them.
    pub pose_maps: gazeskin_shared::pose::PoseMaps,
    /// How the skull maps were cut to the moving skin's reach and sized, with their errors.
    pub skull_maps: SkullMapSizing,
}

/// Binds `request.mesh` to `request.subject`; reports its stages (align, register, bind, untangle, bake) to
/// `progress` and stops with [`TransferErrorKind::Cancelled`] when it is cancelled.
pub fn transfer(request: &TransferRequest, progress: &mut Progress) -> Result<TransferOutput, TransferError> {
    let started = Instant::now();
    let TransferRequest { subject, mesh, landmarks, config, .. } = *request;
    progress.step("align", 0.0)?;
    let subject_corners = subject_eye_corners(subject)?;
    let mut analysis = MeshAnalysis::of(mesh, landmarks);
    let alignment = align::align(subject, &subject_corners, mesh, &analysis, landmarks)?;

    let aligned = alignment.apply(mesh);
    progress.step("align", 1.0)?;

    let region = region::eye_region(subject, &analysis, &alignment, &aligned.positions)?;
    progress.step("register", 0.0)?;
    let rest_u = motion::project_rest(&subject.camera, &aligned.positions);
    let tu = |v: u32| Vec2::new(rest_u[2 * v as usize], rest_u[2 * v as usize + 1]);
    let skin = bind::SubjectSkin::of(subject)?;
    // Each margin vertex is bound to the subject's margin (the edge of its skin) at the same fraction of the
    // way between the corners, so B binds lid margin to lid margin and the target's lids move as the
    // subject's do rather than as the skin above or below them. Only B: made registration landmarks, they
    // would squeeze the target's lids onto the subject's and move the hidden skin of its lid crease with them.
    let placed = subject_globes_in_file(subject, &alignment);
    let over_globes = margins_over_subject_globes(mesh, &analysis, (placed, alignment.corner_vertices), landmarks);
    if analysis.eyeballs.is_none() {
        // Shells over the globes as placed and as settled in the fissures: their bands differ.
        analysis.mark_shells_over(mesh, placed);
        if let Some((_, settled)) = &over_globes {
            analysis.mark_shells_over(mesh, *settled);
        }
    }
    let margins = landmarks
        .and_then(|l| l.lid_margins.as_ref())
        .or(analysis.fissures.as_ref().and_then(|(_, m)| m.as_ref()))
        .or(over_globes.as_ref().map(|(m, _)| m));
    let pins = bind::margin_pins(subject, margins, alignment.corner_vertices, &region, &tu)?;
    let corners = alignment.corner_vertices.map(|c| (c, subject_corners));
    let registered =
        bind::register_region(&aligned.positions, &mesh.triangles, &region, &skin, corners, config, progress)?;
    progress.step("register", 1.0)?;

    progress.step("bind", 0.0)?;
    let mut binding = bind::snap(&registered, &region, &analysis, &skin, &pins, config)?;
    let lashes = lashes::bind_lashes(
        &aligned.positions,
        &analysis,
        &region,
        (margins, alignment.corner_vertices),
        &pins,
        &mut binding.roles,
    );
    let (eyes, globes) = globes_of(subject, mesh, (&analysis, &alignment, &region), &aligned.positions, margins);
    let extrapolation = motion::extrapolate(&aligned.positions, &mut binding.roles, &eyes, config)?;
    progress.step("bind", 1.0)?;

    let mut u_t = motion::reduced_rows(subject, aligned.positions.len(), &binding.b, &extrapolation);
    if let (Some(m), Some(cv)) = (margins, alignment.corner_vertices) {
        motion::scale_to_opening(&mut u_t, subject, m, cv, &tu, &binding.roles)?;
    }
    let e_rest = motion::rest_weights(subject)?;
    progress.step("untangle", 0.0)?;
    let fixed: Vec<bool> = pins.iter().map(Option::is_some).collect();
    let moving: Vec<bool> =
        binding.roles.iter().map(|r| matches!(r, VertexRole::Covered | VertexRole::Extrapolated)).collect();
    // Triangles spanning a fissure from lid to lid (MediaPipe covers its eyes with them) shut with the eye:
    // not folds to repair, and no link between the two lids' motions.
    let spans = fissure_spans(mesh, margins, alignment.corner_vertices);
    let fold_triangles: Vec<[u32; 3]> = mesh.triangles.iter().copied().filter(|t| !spans.contains(t)).collect();
    let in_fissure = match (margins, alignment.corner_vertices) {
        (Some(m), Some(c)) => untangle::inside_fissures(&fold_triangles, &rest_u, m, c),
        _ => Vec::new(),
    };
    let fold_skin = untangle::FoldSkin {
        positions: &aligned.positions,
        rest_u: &rest_u,
        triangles: &fold_triangles,
        moving: &moving,
        excluded: &analysis.is_eyeball,
        fixed: &fixed,
        in_fissure: &in_fissure,
    };
    let untangled = repair_folds(&mut u_t, subject, &e_rest, &fold_skin)?;
    progress.step("untangle", 1.0)?;
    let u0 = motion::rest_offset(&rest_u, &u_t, &e_rest);

    progress.step("bake", 0.0)?;
    let probes: Vec<Vec<f32>> = untangle::probe_weights(subject, &e_rest)?.into_iter().map(|p| p.weights).collect();
    let reach = maps::reach(&rest_u, &u_t, &probes, &moving);
    let maps = bake(subject, mesh, (&analysis, &region), &aligned.positions, (&eyes, &binding.roles), &reach, config)?;
    progress.step("bake", 1.0)?;

    let report = TransferReport {
        n_registered: region.n_active as u32,
        n_covered: binding.n_covered as u32,
        n_extrapolated: extrapolation.vertices.len() as u32,
        registration_mean_mm: binding.registration_mean_mm,
        registration_max_mm: binding.registration_max_mm,
        eye_corner_error_mm: corners
            .map(|(c, q)| c.iter().zip(q).map(|(&v, q)| registered[v as usize].distance(q)).collect())
            .unwrap_or_default(),
        eye_corner_vertices: alignment.corner_vertices.map(|c| c.to_vec()).unwrap_or_default(),
        lid_margin_vertices: (0..fixed.len() as u32).filter(|&v| fixed[v as usize]).collect(),
        alignment: alignment.how.to_string(),
        globes: globes.to_string(),
        seconds: started.elapsed().as_secs_f32(),
        n_folding_before: untangled.folds_before as u32,
        n_untangled: untangled.vertices_smoothed as u32,
        n_folding: untangled.folds_left as u32,
        n_folding_shut: untangled.folds_left_shut as u32,
        n_lash_vertices: lashes.vertices.len() as u32,
        ..TransferReport::default()
    };
    let mut target = TargetModel {
        name: request.name.to_string(),
        subject_id: request.subject_id.to_string(),
        gaze_layout_version: subject.gaze_layout_version,
        camera: subject.camera,
        mesh: rest_mesh(mesh, &aligned, &alignment, &analysis, &spans),
        roles: binding.roles.iter().map(|r| *r as u8).collect(),
        rest_u,
        depth_offset_mm: maps.depth_offset_mm,
        reduced: ReducedModel { u0, u: u_t, w: subject.reduced.w.clone() },
        binding: binding.b,
        extrapolation,
        lashes,
        lid_margins: lid_margin_lists(margins, &binding.roles, &aligned.positions),
        eyes,
        report,
    };
    target
        .validate(Some(subject.n_vertices()))
        .map_err(|e| err(TransferErrorKind::Internal, e.message().to_string()))?;
    let closure = quality::closure_figures(&target, &maps.pose_maps, subject, (margins, &fixed))
        .map_err(|e| err(TransferErrorKind::Internal, format!("closure figures: {e}")))?;
    (target.report.closure_visible_globe_fraction, target.report.closure_lid_gap_mm) =
        (closure.visible_globe_fraction, closure.lid_gap_mm);
    Ok(TransferOutput {
        target,
        textures: maps.textures,
        registered: region.active,
        pose_maps: maps.pose_maps,
        skull_maps: maps.sizing,
    })
}

/// The lid margins of a mesh without eyeball parts whose landmarks do not list them, seen in front of the
/// subject's globes where the alignment puts them ([`fissure::margins_over_globes`]): the rim of an eye hole,
/// or where the skin turns into a socket behind the lids (`placed`: those globes in the file's coordinates,
/// centre and radius in mm; `corners`: the alignment's). With them, the globes as settled in the fissures.
fn margins_over_subject_globes(
    mesh: &TargetMesh,
    analysis: &MeshAnalysis,
    (placed, corners): ([(Vec3, f32); 2], Option<[u32; 4]>),
    landmarks: Option<&Landmarks>,
) -> Option<(LidMargins, [(Vec3, f32); 2])> {
    if analysis.eyeballs.is_some() || landmarks.is_some_and(|l| l.lid_margins.is_some()) {
        return None;
    }
    let c = corners?;
    let x = |v: u32| mesh.positions_mm[v as usize].x;
    let widths = [(x(c[0]) - x(c[1])).abs(), (x(c[2]) - x(c[3])).abs()];
    let found = fissure::margins_over_globes(mesh, placed, widths);
    tracing::debug!(found = found.is_some(), "lid margins over the subject's globes");
    found
}

/// The subject's globes where the alignment puts them in the file's coordinates: centre and sclera radius (mm).
fn subject_globes_in_file(subject: &SubjectModel, alignment: &Alignment) -> [(Vec3, f32); 2] {
    let head_to_file = alignment.file_to_head.inverse();
    [0, 1].map(|k| {
        let eye = &subject.eyes[k];
        (head_to_file.transform_point3(Vec3::from(eye.center_mm)), eye.globe.sclera_radius_mm / alignment.scale)
    })
}

/// The covered vertices of each lid margin, inner corner (nearest the midline) first, for the client's lashes.
fn lid_margin_lists(margins: Option<&LidMargins>, roles: &[VertexRole], positions: &[Vec3]) -> LidMarginLists {
    let mut lists = LidMarginLists::default();
    let Some(m) = margins else { return lists };
    for ((_, _, list), out) in m.lists().into_iter().zip(&mut lists.lids) {
        *out = list.iter().copied().filter(|&v| roles.get(v as usize) == Some(&VertexRole::Covered)).collect();
        out.sort_by(|&a, &b| positions[a as usize].x.abs().total_cmp(&positions[b as usize].x.abs()));
    }
    lists
}

/// The target's own skull map (from its visible skin, cut to where the moving skin goes: `reach`) and globe
/// maps, and the depth offsets of its vertices.
fn bake(
    subject: &SubjectModel,
    mesh: &TargetMesh,
    (analysis, region): (&MeshAnalysis, &region::Region),
    aligned: &[Vec3],
    (eyes, roles): (&[gazeskin_shared::model::EyeGeometry; 2], &[VertexRole]),
    reach: &[(Vec2, Vec2)],
    config: &TransferConfig,
) -> Result<maps::TargetMaps, TransferError> {
    let domain = skull_domain(subject);
    let is_skin: Vec<bool> = (0..aligned.len()).map(|i| region.is_skin(analysis, i)).collect();
    let generated = analysis.eyeballs.is_none().then_some(eyes);
    let skull = maps::visible_skull(
        &subject.camera,
        aligned,
        &mesh.triangles,
        &is_skin,
        (&analysis.is_eyeball, generated),
        domain,
    );
    maps::bake_target_maps(&subject.camera, &skull, domain, eyes, aligned, roles, reach, config)
}

/// The target's globes and where they come from: its own eyeballs, or the subject's seated behind its skin
/// and scaled to fill its fissures ([`motion::seat_globes`]).
fn globes_of(
    subject: &SubjectModel,
    mesh: &TargetMesh,
    (analysis, alignment, region): (&MeshAnalysis, &align::Alignment, &region::Region),
    aligned: &[Vec3],
    margins: Option<&LidMargins>,
) -> ([gazeskin_shared::model::EyeGeometry; 2], &'static str) {
    let (mut eyes, globes) = motion::target_globes(subject, analysis, alignment);
    // Without lid margins nothing tells where the fissures are (ICT's face without its eyeballs folds into its
    // sockets, and its margins are found in front of the subject's globes): the globes stay where they are.
    let (Some(m), Some(c), None) = (margins, alignment.corner_vertices, &analysis.eyeballs) else {
        return (eyes, globes);
    };
    // Skin in front of a generated globe: the region's skin, less the triangles across a fissure, as seen from
    // the front (not the socket behind the lids).
    let mut skin = vec![false; aligned.len()];
    let spans = fissure_spans(mesh, margins, alignment.corner_vertices);
    let kept: Vec<[u32; 3]> = mesh.triangles.iter().copied().filter(|t| !spans.contains(t)).collect();
    for t in &kept {
        for &v in t {
            skin[v as usize] = region.is_skin(analysis, v as usize);
        }
    }
    let in_front = motion::seen_from_front(&eyes, aligned, &kept, &skin);
    let rims: [Vec<u32>; 2] = [
        [c[0], c[1]].iter().chain(&m.left_upper).chain(&m.left_lower).copied().collect(),
        [c[2], c[3]].iter().chain(&m.right_upper).chain(&m.right_lower).copied().collect(),
    ];
    let moved = motion::seat_globes(&mut eyes, aligned, &in_front, [&rims[0], &rims[1]]);
    tracing::debug!(?moved, "generated globes seated behind the skin");
    (eyes, globes)
}

/// The fold repair of the target's rows of U~ over the model's extreme states ([`untangle::untangle`]); the
/// lid margins' rows (`skin.fixed`) hold while the skin about them gives way.
fn repair_folds(
    u_t: &mut gazeskin_shared::Matrix,
    subject: &SubjectModel,
    e_rest: &[f32],
    skin: &untangle::FoldSkin,
) -> Result<Untangled, TransferError> {
    let probes = untangle::probe_weights(subject, e_rest)?;
    let untangled = untangle::untangle(u_t, skin, &probes, untangle::UNTANGLE_PASSES);
    if untangled.folds_left > 0 {
        tracing::warn!(?untangled, "triangles still fold at the extremes of the model after untangling");
    } else {
        tracing::debug!(?untangled, "untangled");
    }
    Ok(untangled)
}

/// The triangles of `mesh` that span a fissure from lid to lid (see [`untangle::without_fissure_spans`]).
fn fissure_spans(mesh: &TargetMesh, margins: Option<&LidMargins>, corners: Option<[u32; 4]>) -> HashSet<[u32; 3]> {
    let (Some(m), Some(c)) = (margins, corners) else { return HashSet::new() };
    let kept: HashSet<[u32; 3]> = untangle::without_fissure_spans(&mesh.triangles, m, c).into_iter().collect();
    mesh.triangles.iter().copied().filter(|t| !kept.contains(t)).collect()
}

/// The target's rest mesh in the head frame; lid shells and the triangles across a fissure (`spans`: a mask
/// over the eye, as MediaPipe's) come apart from the skin's triangles: the globe shows there and the lids close
/// over it.
fn rest_mesh(
    mesh: &TargetMesh,
    aligned: &AlignedMesh,
    alignment: &Alignment,
    analysis: &MeshAnalysis,
    spans: &HashSet<[u32; 3]>,
) -> TargetRestMesh {
    let (shell_triangles, skin_triangles): (Vec<[u32; 3]>, Vec<[u32; 3]>) =
        mesh.triangles.iter().partition(|t| t.iter().all(|&v| analysis.is_shell[v as usize]) || spans.contains(*t));
    TargetRestMesh {
        n_vertices: aligned.positions.len() as u32,
        positions_mm: aligned.positions.iter().flat_map(|p| p.to_array()).collect(),
        normals: aligned.normals.iter().flat_map(|p| p.to_array()).collect(),
        uvs: mesh.uvs.as_ref().map(|uv| uv.iter().flat_map(|p| p.to_array()).collect()).unwrap_or_default(),
        triangles: skin_triangles.into_iter().flatten().collect(),
        shell_triangles: shell_triangles.into_iter().flatten().collect(),
        file_to_head: (alignment.file_to_head * Mat4::from_scale(Vec3::splat(mesh.source_units.to_mm())))
            .to_cols_array(),
    }
}
