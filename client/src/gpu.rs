//! The GPU-side data layouts: vertex attributes and the per-frame uniform block of `shaders/skin.wgsl`.

use bytemuck::{Pod, Zeroable};
use gazeskin_shared::pose::{MAX_COMPONENTS, PoseMesh};

/// [`GpuFrame::flags`] bit: skin deformation on (off: only the globes move); `FLAG_DEFORMATION` in `skin.wgsl`.
pub const FLAG_DEFORMATION: u32 = 1;
/// [`GpuFrame::flags`] bit: the target has an albedo texture (without one the globes get a procedural eye);
/// `FLAG_ALBEDO` in `skin.wgsl`.
pub const FLAG_ALBEDO: u32 = 2;
/// [`GpuFrame::flags`] bit: unlit flat colours per part ([`crate::roles`]); `FLAG_ROLES` in `skin.wgsl`.
pub const FLAG_ROLES: u32 = 4;
/// [`GpuFrame::flags`] bit: one sample per pixel, so the lash material cuts its strands out at half
/// coverage instead of handing coverage to the multisampling; `FLAG_CUTOUT` in `skin.wgsl`.
pub const FLAG_CUTOUT: u32 = 8;
/// [`GpuFrame::flags`] bit: the target has a skin detail map (pores bump the normal, roughness and specular
/// strength from it; without one they come from regions placed by the globes); `FLAG_DETAIL` in `skin.wgsl`.
pub const FLAG_DETAIL: u32 = 16;

/// One vertex as `skin.wgsl`'s `VertexIn` reads it (keep in sync with `skin.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuVertex {
    /// Rest position (head frame, mm).
    pub position: [f32; 3],
    /// Rest unit normal.
    pub normal: [f32; 3],
    /// Texture coordinates.
    pub uv: [f32; 2],
    /// `u~0` (xy) and `u~` at rest (zw).
    pub u: [f32; 4],
    /// delta (mm), kappa or o (mm), blend b, unused.
    pub params: [f32; 4],
    /// Role (`VertexRole as u32`, the `ROLE_*` consts of `skin.wgsl`) and globe index.
    pub ids: [u32; 2],
    /// The vertex's row of `U~`: eight (x, y) pairs.
    pub basis: [f32; 2 * MAX_COMPONENTS],
}

/// The per-frame uniform block `Frame` of `skin.wgsl` (keep in sync with `skin.wgsl`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct GpuFrame {
    /// Clip from head frame.
    pub view_proj: [[f32; 4]; 4],
    /// `P^-1` of the modeling camera.
    pub camera_inv: [[f32; 4]; 4],
    /// Globe rotations (left, right), as 4x4 with the rotation in the upper 3x3.
    pub globe_rot: [[[f32; 4]; 4]; 2],
    /// Globe centres (xyz, mm).
    pub globe_center: [[f32; 4]; 2],
    /// `e = W g`, [`MAX_COMPONENTS`] values.
    pub e: [[f32; 4]; MAX_COMPONENTS / 4],
    /// Viewer position (xyz, mm, head frame).
    pub eye_pos: [f32; 4],
    /// Direction towards the key light (xyz) and its intensity (w).
    pub key_light: [f32; 4],
    /// Direction towards the fill light (xyz) and its intensity (w).
    pub fill_light: [f32; 4],
    /// Skull depth map domain (min.xy, max.xy).
    pub depth_domain: [f32; 4],
    /// Skull normal map domain.
    pub normal_domain: [f32; 4],
    /// Globe map domain.
    pub globe_domain: [f32; 4],
    /// `FLAG_*` bits.
    pub flags: u32,
    /// The limbus's angle from the optical axis (radians), for the procedural eye.
    pub limbus_angle_radians: f32,
    /// Pupil diameter (mm).
    pub pupil_mm: f32,
    /// Padding to the next 16-byte member.
    pub pad1: u32,
    /// Capture target width and height (texels), unused, unused.
    pub capture_size: [f32; 4],
    /// Per eye: the lid lines' longitude spans (upper min, max, lower min, max; radians; zero where unknown).
    pub lid_span: [[f32; 4]; 2],
    /// The lid lines' latitudes (radians), eight per lid in two vec4, eye-major, upper lid first.
    pub lid_lat: [[f32; 4]; 8],
    /// Per globe (left, right): sclera radius, cornea radius, limbus radius, the corneal sphere's centre
    /// along +Z (mm; [`gazeskin_shared::GlobeShape`]).
    pub globe_shape: [[f32; 4]; 2],
    /// Action-unit strengths for the wrinkle maps: AU1, AU2, AU4, AU5 and AU43, AU44, 0, 0.
    pub action_units: [[f32; 4]; 2],
}

/// A bind group layout entry for a 2D float texture at `binding`, seen by `visibility`.
pub fn texture_entry(binding: u32, visibility: wgpu::ShaderStages, filterable: bool) -> wgpu::BindGroupLayoutEntry {
    wgpu::BindGroupLayoutEntry {
        binding,
        visibility,
        ty: wgpu::BindingType::Texture {
            sample_type: wgpu::TextureSampleType::Float { filterable },
            view_dimension: wgpu::TextureViewDimension::D2,
            multisampled: false,
        },
        count: None,
    }
}

/// The vertex buffer layout matching [`GpuVertex`] and `skin.wgsl`'s locations 0 to 11.
pub const VERTEX_ATTRIBUTES: [wgpu::VertexAttribute; 12] = wgpu::vertex_attr_array![
    0 => Float32x3,
    1 => Float32x3,
    2 => Float32x2,
    3 => Float32x4,
    4 => Float32x4,
    5 => Uint32x2,
    6 => Float32x4,
    7 => Float32x4,
    8 => Float32x4,
    9 => Float32x4,
    10 => Float32x4,
    11 => Float32x4,
];

/// The vertex buffer layout.
pub fn vertex_layout() -> wgpu::VertexBufferLayout<'static> {
    wgpu::VertexBufferLayout {
        array_stride: std::mem::size_of::<GpuVertex>() as u64,
        step_mode: wgpu::VertexStepMode::Vertex,
        attributes: &VERTEX_ATTRIBUTES,
    }
}

/// The vertices of a pose mesh as the GPU receives them.
pub fn vertices(mesh: &PoseMesh) -> Vec<GpuVertex> {
    (0..mesh.n_vertices())
        .map(|i| {
            let mut basis = [0.0; 2 * MAX_COMPONENTS];
            for (c, b) in mesh.basis[i].iter().enumerate() {
                basis[2 * c] = b.x;
                basis[2 * c + 1] = b.y;
            }
            GpuVertex {
                position: mesh.positions[i].to_array(),
                normal: mesh.normals[i].to_array(),
                uv: mesh.uvs[i].to_array(),
                u: [mesh.u0[i].x, mesh.u0[i].y, mesh.rest_u[i].x, mesh.rest_u[i].y],
                params: [mesh.depth_offset_mm[i], mesh.clearance_mm[i], mesh.blend[i], 0.0],
                ids: [mesh.roles[i] as u32, mesh.globe[i] as u32],
                basis,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use std::collections::BTreeMap;

    use gazeskin_shared::target::VertexRole;

    use super::*;

    /// The WGSL file, as the renderer embeds it.
    const SKIN: &str = include_str!("../../shaders/skin.wgsl");

    fn parse(src: &str) -> naga::Module {
        let module = naga::front::wgsl::parse_str(src).unwrap_or_else(|e| panic!("{}", e.emit_to_string(src)));
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&module)
            .unwrap_or_else(|e| panic!("{e:?}"));
        module
    }

    #[test]
    fn every_shader_validates_with_naga() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../shaders");
        let mut n = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "wgsl") {
                parse(&std::fs::read_to_string(&path).unwrap());
                n += 1;
            }
        }
        assert!(n >= 1, "no shaders found in {}", dir.display());
    }

    /// The module's `u32` consts whose names start with `prefix`, by name.
    fn u32_consts(module: &naga::Module, prefix: &str) -> BTreeMap<String, u32> {
        module
            .constants
            .iter()
            .filter_map(|(_, c)| {
                let name = c.name.as_deref().filter(|n| n.starts_with(prefix))?;
                match module.global_expressions[c.init] {
                    naga::Expression::Literal(naga::Literal::U32(v)) => Some((name.to_string(), v)),
                    ref other => panic!("{name} is not a u32 literal: {other:?}"),
                }
            })
            .collect()
    }

    /// Every vertex role; `_all_roles_are_listed` stops compiling when `VertexRole` gains one.
    const ROLES: [VertexRole; 6] = [
        VertexRole::Still,
        VertexRole::Covered,
        VertexRole::Extrapolated,
        VertexRole::LeftGlobe,
        VertexRole::RightGlobe,
        VertexRole::Lash,
    ];

    fn _all_roles_are_listed(role: VertexRole) {
        match role {
            VertexRole::Still
            | VertexRole::Covered
            | VertexRole::Extrapolated
            | VertexRole::LeftGlobe
            | VertexRole::RightGlobe
            | VertexRole::Lash => {}
        }
    }

    /// The WGSL name of a role: `ROLE_` and the variant in upper snake case (`LeftGlobe`: `ROLE_LEFT_GLOBE`).
    fn wgsl_role_name(role: VertexRole) -> String {
        let mut name = String::from("ROLE");
        for c in format!("{role:?}").chars() {
            if c.is_ascii_uppercase() {
                name.push('_');
            }
            name.push(c.to_ascii_uppercase());
        }
        name
    }

    #[test]
    fn wgsl_role_and_flag_consts_match_rust() {
        let module = parse(SKIN);
        let rust_roles: BTreeMap<String, u32> = ROLES.iter().map(|&r| (wgsl_role_name(r), r as u32)).collect();
        assert_eq!(u32_consts(&module, "ROLE_"), rust_roles, "skin.wgsl's ROLE_* against VertexRole");
        let rust_flags = BTreeMap::from([
            ("FLAG_ALBEDO".to_string(), FLAG_ALBEDO),
            ("FLAG_CUTOUT".to_string(), FLAG_CUTOUT),
            ("FLAG_DEFORMATION".to_string(), FLAG_DEFORMATION),
            ("FLAG_DETAIL".to_string(), FLAG_DETAIL),
            ("FLAG_ROLES".to_string(), FLAG_ROLES),
        ]);
        assert_eq!(u32_consts(&module, "FLAG_"), rust_flags, "skin.wgsl's FLAG_* against gpu::FLAG_*");
    }

    /// `(WGSL member name, offset, size)` of the named fields of a `Gpu*` struct (named as in WGSL).
    macro_rules! fields {
        ($t:ty { $($f:ident),* $(,)? }) => {{
            let zero = <$t>::zeroed();
            vec![$((stringify!($f), std::mem::offset_of!($t, $f), std::mem::size_of_val(&zero.$f))),*]
        }};
    }

    /// The struct called `name` in the module, with its members.
    fn wgsl_struct<'m>(module: &'m naga::Module, name: &str) -> (naga::Handle<naga::Type>, &'m [naga::StructMember]) {
        let (handle, ty) = module.types.iter().find(|(_, t)| t.name.as_deref() == Some(name)).unwrap();
        match &ty.inner {
            naga::TypeInner::Struct { members, .. } => (handle, members),
            other => panic!("{name} is not a struct: {other:?}"),
        }
    }

    /// The vertex format a WGSL vector type is read with.
    fn vertex_format(inner: &naga::TypeInner) -> wgpu::VertexFormat {
        use naga::{ScalarKind as K, VectorSize as S};
        use wgpu::VertexFormat as F;
        let naga::TypeInner::Vector { size, scalar } = *inner else { panic!("not a vector: {inner:?}") };
        match (scalar.kind, scalar.width, size) {
            (K::Float, 4, S::Bi) => F::Float32x2,
            (K::Float, 4, S::Tri) => F::Float32x3,
            (K::Float, 4, S::Quad) => F::Float32x4,
            (K::Uint, 4, S::Bi) => F::Uint32x2,
            other => panic!("no vertex format for {other:?} in this test; add it"),
        }
    }

    #[test]
    fn uniform_struct_matches_naga_layout() {
        let module = parse(SKIN);
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        let (frame, members) = wgsl_struct(&module, "Frame");
        assert_eq!(layouter[frame].size as usize, std::mem::size_of::<GpuFrame>(), "Frame against GpuFrame");
        let rust = fields!(GpuFrame {
            view_proj,
            camera_inv,
            globe_rot,
            globe_center,
            e,
            eye_pos,
            key_light,
            fill_light,
            depth_domain,
            normal_domain,
            globe_domain,
            flags,
            limbus_angle_radians,
            pupil_mm,
            pad1,
            capture_size,
            lid_span,
            lid_lat,
            globe_shape,
            action_units,
        });
        let wgsl: Vec<_> = members
            .iter()
            .map(|m| (m.name.as_deref().unwrap(), m.offset as usize, layouter[m.ty].size as usize))
            .collect();
        assert_eq!(wgsl, rust, "Frame's (member, offset, size) against GpuFrame's");
    }

    #[test]
    fn vertex_attributes_match_gpu_vertex_and_vertex_in() {
        let module = parse(SKIN);
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        let (_, members) = wgsl_struct(&module, "VertexIn");
        // GpuVertex's fields by VertexIn member; `basis` holds basis0..basis5, one vec4 each.
        let mut rust = fields!(GpuVertex { position, normal, uv, u, params, ids });
        let basis = std::mem::offset_of!(GpuVertex, basis);
        let vec4 = std::mem::size_of::<[f32; 4]>();
        const NAMES: [&str; MAX_COMPONENTS / 2] = ["basis0", "basis1", "basis2", "basis3", "basis4", "basis5"];
        rust.extend(NAMES.iter().enumerate().map(|(i, name)| (*name, basis + i * vec4, vec4)));
        assert_eq!(rust.last().map(|(_, o, s)| o + s), Some(std::mem::size_of::<GpuVertex>()), "GpuVertex is packed");
        assert_eq!(vertex_layout().array_stride as usize, std::mem::size_of::<GpuVertex>());
        let located: Vec<_> = members
            .iter()
            .filter_map(|m| match m.binding {
                Some(naga::Binding::Location { location, .. }) => Some((m, location)),
                _ => None,
            })
            .collect();
        assert_eq!(located.len(), VERTEX_ATTRIBUTES.len(), "one attribute per location of VertexIn");
        for (m, location) in located {
            let name = m.name.as_deref().unwrap();
            let attribute = VERTEX_ATTRIBUTES.iter().find(|a| a.shader_location == location).unwrap();
            let (_, offset, size) =
                *rust.iter().find(|(n, ..)| *n == name).unwrap_or_else(|| panic!("no field {name}"));
            let format = vertex_format(&module.types[m.ty].inner);
            assert_eq!(attribute.format, format, "location {location} ({name})");
            assert_eq!(attribute.offset as usize, offset, "location {location} ({name})");
            assert_eq!(layouter[m.ty].size as usize, size, "location {location} ({name})");
            assert_eq!(format.size() as usize, size, "location {location} ({name})");
        }
    }
}
