//! The wgpu renderer, the same on native and in the browser: uploads a posed target once (vertices, data
//! textures, albedo), then per frame computes `e = W g` on the CPU, writes the uniform block and draws.

use gazeskin_shared::lid_lines::{LidLine, lid_lines};
use gazeskin_shared::pose::{GridMap, PoseMaps, PoseMesh};
use gazeskin_shared::target::VertexRole;
use gazeskin_shared::{ActionUnit, Gaze};
use glam::{Mat4, Quat, Vec3};
use wgpu::util::DeviceExt;

use crate::gpu::{
    FLAG_ALBEDO, FLAG_CUTOUT, FLAG_DEFORMATION, FLAG_DETAIL, FLAG_ROLES, GpuFrame, texture_entry, vertex_layout,
    vertices,
};
pub use crate::passes::DEPTH_FORMAT;
pub use crate::passes::SurfaceFormats;
use crate::passes::{MSAA_SAMPLES, Material, Pipelines, TargetLayout, Targets};
pub use crate::sss::ScatterSettings;
use crate::sss::{Scatter, ScatterGroups};

/// The WGSL source of the surface and capture passes.
pub const SKIN_WGSL: &str = include_str!("../../shaders/skin.wgsl");

/// Format of the capture targets (posed positions and normals, one texel per vertex).
pub const CAPTURE_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba32Float;

/// Where the viewer stands and how the head is turned.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct View {
    /// Point the camera looks at (head frame at rest, mm).
    pub look_at_mm: Vec3,
    /// Distance of the camera from that point (mm), along +Z of the head at rest.
    pub distance_mm: f32,
    /// Vertical field of view (radians).
    pub fov_y_radians: f32,
    /// Rotation of the head about its neck pivot (world frame).
    pub head_rotation: Quat,
    /// Width over height of the image.
    pub aspect: f32,
}

/// How the camera frames the head.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Framing {
    /// The eye region close up ([`View::eye_region`]).
    #[default]
    Eyes,
    /// The whole face, forehead to chin ([`View::face`]).
    Face,
}

impl View {
    /// The view of `framing` for images of `aspect` (width over height).
    pub fn framed(framing: Framing, aspect: f32) -> View {
        match framing {
            Framing::Eyes => View::eye_region(aspect),
            Framing::Face => View::face(aspect),
        }
    }
}

/// Pivot of head rotations (head frame, mm): behind and below the eyes, where the neck turns the head.
pub const NECK_PIVOT_MM: Vec3 = Vec3::new(0.0, -70.0, -80.0);

impl View {
    /// A view of the eye region from the front.
    pub fn eye_region(aspect: f32) -> View {
        View {
            look_at_mm: Vec3::new(0.0, 0.0, 10.0),
            distance_mm: 330.0,
            fov_y_radians: 30f32.to_radians(),
            head_rotation: Quat::IDENTITY,
            aspect,
        }
    }

    /// The whole face from the front, forehead to chin (the page's first view).
    pub fn face(aspect: f32) -> View {
        View {
            look_at_mm: Vec3::new(0.0, -15.0, 10.0),
            distance_mm: 480.0,
            fov_y_radians: 30f32.to_radians(),
            head_rotation: Quat::IDENTITY,
            aspect,
        }
    }

    /// A close view of both eyes from the front: centred between the globe centres `centres`, framing the
    /// brows and the upper cheeks.
    pub fn eyes(centres: [Vec3; 2], aspect: f32) -> View {
        let mid = (centres[0] + centres[1]) * 0.5;
        let separation = centres[0].distance(centres[1]).max(10.0);
        let fov_y_radians = 20f32.to_radians();
        // Two separations wide fill the image's width.
        let width = 2.0 * separation;
        let distance_mm = width / (2.0 * (fov_y_radians * 0.5).tan() * aspect.max(1e-3));
        View {
            look_at_mm: mid + Vec3::new(0.0, 2.0, 10.0),
            distance_mm,
            fov_y_radians,
            head_rotation: Quat::IDENTITY,
            aspect,
        }
    }

    /// The camera's position in the world (the head frame at rest).
    pub fn camera_position_mm(&self) -> Vec3 {
        self.look_at_mm + Vec3::Z * self.distance_mm
    }

    /// The head's model matrix: rotation about [`NECK_PIVOT_MM`].
    pub fn model(&self) -> Mat4 {
        Mat4::from_translation(NECK_PIVOT_MM)
            * Mat4::from_quat(self.head_rotation)
            * Mat4::from_translation(-NECK_PIVOT_MM)
    }

    /// Clip coordinates from head-frame coordinates (wgpu's depth range 0..1).
    pub fn view_proj(&self) -> Mat4 {
        let view = Mat4::look_at_rh(self.camera_position_mm(), self.look_at_mm, Vec3::Y);
        let near = (self.distance_mm * 0.2).max(1.0);
        let proj = Mat4::perspective_rh(self.fov_y_radians, self.aspect.max(1e-3), near, self.distance_mm * 4.0);
        proj * view * self.model()
    }
}

/// Per-frame inputs.
#[derive(Clone, Copy, Debug)]
pub struct FrameInput<'a> {
    /// The gaze vector (apertures already set by the aperture model).
    pub gaze: &'a Gaze,
    /// Skin deformation on (the paper's method) or off (only the globes move; Figure 11's comparison).
    pub deformation: bool,
    /// Camera and head.
    pub view: View,
}

/// How the surface pass colours pixels.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Shading {
    /// Lit skin and eyes on a dark background.
    #[default]
    Lit,
    /// Unlit flat colours per part on black, for tests and for checking a transfer ([`crate::roles`]).
    Roles,
}

impl Shading {
    /// The background the surface pass clears to.
    fn background(self) -> wgpu::Color {
        match self {
            Shading::Lit => wgpu::Color { r: 0.035, g: 0.04, b: 0.05, a: 1.0 },
            Shading::Roles => wgpu::Color::BLACK,
        }
    }
}

/// Which parts the surface pass draws (all by default; the benchmarks time the eyes by leaving them out).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Parts {
    /// The eyeballs (their own or generated globes).
    pub globes: bool,
    /// The eyelashes (grown on the lid margins, else the mesh's own lash parts).
    pub lashes: bool,
}

impl Default for Parts {
    fn default() -> Self {
        Parts { globes: true, lashes: true }
    }
}

/// Pupil diameter (mm) that the scene's light sets when the user sets none: Moon and Spencer's formula
/// `D = 4.9 - 3 tanh(0.4 log10 L)` (Moon and Spencer 1944, as reviewed by Watson and Yellott 2012), with the
/// key light's intensity 1 taken as 40 cd/m^2 of adapting luminance (an indoor scene), clamped to the 2 to
/// 8 mm a pupil spans.
pub fn pupil_for_light_mm(key_intensity: f32) -> f32 {
    let luminance = (40.0 * key_intensity).max(1e-4);
    (4.9 - 3.0 * (0.4 * luminance.log10()).tanh()).clamp(2.0, 8.0)
}

/// Index ranges of an uploaded mesh's parts in its index buffer.
#[derive(Clone, Debug)]
struct Ranges {
    skin: std::ops::Range<u32>,
    globes: std::ops::Range<u32>,
    lashes: std::ops::Range<u32>,
}

/// A decoded target ready for upload: its pose inputs, maps and optional albedo (RGBA8, sRGB).
#[derive(Clone, Debug)]
pub struct SceneAssets {
    /// Per-vertex inputs.
    pub mesh: PoseMesh,
    /// Data textures.
    pub maps: PoseMaps,
    /// Albedo: width, height and RGBA8 sRGB texels.
    pub albedo: Option<(u32, u32, Vec<u8>)>,
    /// Skin detail (pore height, roughness, specular strength): width, height and RGBA8 linear texels.
    pub detail: Option<(u32, u32, Vec<u8>)>,
}

struct Uploaded {
    vertex_buffer: wgpu::Buffer,
    index_buffer: wgpu::Buffer,
    ranges: Ranges,
    n_vertices: u32,
    bind_group: wgpu::BindGroup,
    mesh: PoseMesh,
    /// The maps on the CPU too: the lid lines of each frame are posed here.
    maps: PoseMaps,
    has_albedo: bool,
    /// [`FLAG_DETAIL`] when the target has a skin detail map.
    detail_flag: u32,
    domains: [[f32; 4]; 3],
}

/// The mip levels of an RGBA8 image, level 0 first: each the 2x2 box average of the one before, halved with
/// the floor as wgpu sizes mip levels (an odd side's last texel is left out; a side of 1 stays 1), down to 1x1.
pub fn mip_chain(w: u32, h: u32, texels: Vec<u8>) -> Vec<(u32, u32, Vec<u8>)> {
    let mut levels = vec![(w, h, texels)];
    while let Some(&(lw, lh, ref prev)) = levels.last()
        && (lw > 1 || lh > 1)
    {
        let (nw, nh) = ((lw / 2).max(1), (lh / 2).max(1));
        let mut next = vec![0u8; (4 * nw * nh) as usize];
        for y in 0..nh {
            for x in 0..nw {
                for c in 0..4 {
                    let at = |xx: u32, yy: u32| prev[(4 * (yy.min(lh - 1) * lw + xx.min(lw - 1)) + c) as usize] as u32;
                    let sum = at(2 * x, 2 * y) + at(2 * x + 1, 2 * y) + at(2 * x, 2 * y + 1) + at(2 * x + 1, 2 * y + 1);
                    next[(4 * (y * nw + x) + c) as usize] = ((sum + 2) / 4) as u8;
                }
            }
        }
        levels.push((nw, nh, next));
    }
    levels
}

/// The renderer: pipelines, the uniform buffer and the uploaded target.
pub struct Renderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    layout: wgpu::BindGroupLayout,
    pipelines: Pipelines,
    /// Made on the first capture: a device that cannot render [`CAPTURE_FORMAT`] (WebGL2, GL without float
    /// colour buffers) still draws frames.
    capture_pipeline: std::cell::OnceCell<wgpu::RenderPipeline>,
    targets: Option<Targets>,
    scatter: Scatter,
    /// The scattering's bind groups over `targets`, made with them.
    scatter_groups: Option<ScatterGroups>,
    scatter_settings: ScatterSettings,
    wrinkles: bool,
    fov_y_radians: f32,
    uniforms: wgpu::Buffer,
    sampler: wgpu::Sampler,
    scene: Option<Uploaded>,
    frame: GpuFrame,
    shading: Shading,
    lit_samples: u32,
    parts: Parts,
    pupil_mm: Option<f32>,
}

fn data_texture_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    texture_entry(binding, wgpu::ShaderStages::VERTEX, false)
}

impl Renderer {
    /// Pipelines drawing frames into `output_format` (an sRGB format, so lighting stays linear) through
    /// surface targets of `formats` ([`SurfaceFormats::for_adapter`]).
    pub fn new(
        device: wgpu::Device,
        queue: wgpu::Queue,
        output_format: wgpu::TextureFormat,
        formats: SurfaceFormats,
    ) -> Renderer {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("skin.wgsl"),
            source: wgpu::ShaderSource::Wgsl(SKIN_WGSL.into()),
        });
        let mut entries = vec![wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: wgpu::BufferSize::new(std::mem::size_of::<GpuFrame>() as u64),
            },
            count: None,
        }];
        entries.extend((1..=4).map(data_texture_entry));
        entries.push(texture_entry(5, wgpu::ShaderStages::FRAGMENT, true));
        entries.push(texture_entry(7, wgpu::ShaderStages::FRAGMENT, true));
        entries.push(wgpu::BindGroupLayoutEntry {
            binding: 6,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
            count: None,
        });
        let layout = device
            .create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor { label: Some("frame"), entries: &entries });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("skin"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let uniforms = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("frame"),
            size: std::mem::size_of::<GpuFrame>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("albedo"),
            address_mode_u: wgpu::AddressMode::ClampToEdge,
            address_mode_v: wgpu::AddressMode::ClampToEdge,
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            mipmap_filter: wgpu::MipmapFilterMode::Linear,
            ..Default::default()
        });
        let scatter = Scatter::new(&device, formats.diffuse, output_format);
        Renderer {
            device,
            queue,
            layout,
            pipelines: Pipelines::new(shader, pipeline_layout, formats),
            capture_pipeline: std::cell::OnceCell::new(),
            targets: None,
            scatter,
            scatter_groups: None,
            scatter_settings: ScatterSettings::default(),
            wrinkles: true,
            fov_y_radians: 0.5,
            uniforms,
            sampler,
            scene: None,
            frame: GpuFrame::default(),
            shading: Shading::Lit,
            lit_samples: MSAA_SAMPLES,
            parts: Parts::default(),
            pupil_mm: None,
        }
    }

    /// The device.
    pub fn device(&self) -> &wgpu::Device {
        &self.device
    }

    /// The queue.
    pub fn queue(&self) -> &wgpu::Queue {
        &self.queue
    }

    /// How the next frames are shaded (from the next [`Renderer::update`]).
    pub fn set_shading(&mut self, shading: Shading) {
        self.shading = shading;
    }

    /// Samples per pixel of lit frames: [`MSAA_SAMPLES`] (the default) or 1 (no anti-aliasing). The roles
    /// render always takes one, so its flat colours stay exact.
    pub fn set_lit_samples(&mut self, samples: u32) {
        self.lit_samples = if samples > 1 { MSAA_SAMPLES } else { 1 };
    }

    /// Which parts the next frames draw.
    pub fn set_parts(&mut self, parts: Parts) {
        self.parts = parts;
    }

    /// The pupil's diameter (mm, clamped to 2 to 8), or `None` to let the scene's light set it
    /// ([`pupil_for_light_mm`]); from the next [`Renderer::update`].
    pub fn set_pupil_mm(&mut self, diameter_mm: Option<f32>) {
        self.pupil_mm = diameter_mm.filter(|d| d.is_finite()).map(|d| d.clamp(2.0, 8.0));
    }

    /// How the skin's light scatters under it (on, at the measured profile, by default).
    pub fn set_scatter(&mut self, settings: ScatterSettings) {
        self.scatter_settings = settings;
    }

    /// The scattering settings.
    pub fn scatter(&self) -> ScatterSettings {
        self.scatter_settings
    }

    /// Wrinkles where the action units fold the skin (on by default).
    pub fn set_wrinkles(&mut self, on: bool) {
        self.wrinkles = on;
    }

    fn samples(&self) -> u32 {
        match self.shading {
            Shading::Lit => self.lit_samples,
            Shading::Roles => 1,
        }
    }

    /// The uploaded pose mesh, if any.
    pub fn mesh(&self) -> Option<&PoseMesh> {
        self.scene.as_ref().map(|s| &s.mesh)
    }

    fn data_texture(&self, label: &str, map: &GridMap) -> wgpu::TextureView {
        let format = if map.channels == 1 { wgpu::TextureFormat::R32Float } else { wgpu::TextureFormat::Rgba32Float };
        let texture = self.device.create_texture_with_data(
            &self.queue,
            &wgpu::TextureDescriptor {
                label: Some(label),
                size: wgpu::Extent3d { width: map.width, height: map.height, depth_or_array_layers: 1 },
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage: wgpu::TextureUsages::TEXTURE_BINDING,
                view_formats: &[],
            },
            wgpu::util::TextureDataOrder::LayerMajor,
            bytemuck::cast_slice(&map.values),
        );
        texture.create_view(&Default::default())
    }

    /// An RGBA8 texture of `format` with its full mip chain (box-filtered on the CPU), sampled in the fragment
    /// shader: minified, the albedo and the pores' detail would otherwise alias.
    fn colour_texture(
        &self,
        label: &str,
        format: wgpu::TextureFormat,
        (w, h, texels): (u32, u32, Vec<u8>),
    ) -> wgpu::TextureView {
        let levels = mip_chain(w, h, texels);
        let texture = self.device.create_texture(&wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d { width: w, height: h, depth_or_array_layers: 1 },
            mip_level_count: levels.len() as u32,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
            view_formats: &[],
        });
        for (level, (lw, lh, data)) in levels.iter().enumerate() {
            self.queue.write_texture(
                wgpu::TexelCopyTextureInfo {
                    texture: &texture,
                    mip_level: level as u32,
                    origin: wgpu::Origin3d::ZERO,
                    aspect: wgpu::TextureAspect::All,
                },
                data,
                wgpu::TexelCopyBufferLayout { offset: 0, bytes_per_row: Some(4 * lw), rows_per_image: Some(*lh) },
                wgpu::Extent3d { width: *lw, height: *lh, depth_or_array_layers: 1 },
            );
        }
        texture.create_view(&Default::default())
    }

    /// Uploads a target (replacing the previous one).
    pub fn upload(&mut self, assets: SceneAssets) {
        let SceneAssets { mesh, maps, albedo, detail } = assets;
        let verts = vertices(&mesh);
        let vertex_buffer = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("vertices"),
            contents: bytemuck::cast_slice(&verts),
            usage: wgpu::BufferUsages::VERTEX,
        });
        let (indices, ranges) = part_indices(&mesh);
        let index_buffer = self.device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("indices"),
            contents: bytemuck::cast_slice(&indices),
            usage: wgpu::BufferUsages::INDEX,
        });
        let depth = self.data_texture("skull depth", &maps.skull_depth);
        let normal = self.data_texture("skull normal", &maps.skull_normal);
        let left = self.data_texture("globe left", &maps.globe_depth[0]);
        let right = self.data_texture("globe right", &maps.globe_depth[1]);
        let has_albedo = albedo.is_some();
        let albedo =
            self.colour_texture("albedo", wgpu::TextureFormat::Rgba8UnormSrgb, albedo.unwrap_or((1, 1, vec![255; 4])));
        let detail_flag = if detail.is_some() { FLAG_DETAIL } else { 0 };
        let detail = self.colour_texture(
            "skin detail",
            wgpu::TextureFormat::Rgba8Unorm,
            detail.unwrap_or((1, 1, vec![128, 158, 255, 255])),
        );
        let bind_group = self.device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("frame"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: self.uniforms.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::TextureView(&depth) },
                wgpu::BindGroupEntry { binding: 2, resource: wgpu::BindingResource::TextureView(&normal) },
                wgpu::BindGroupEntry { binding: 3, resource: wgpu::BindingResource::TextureView(&left) },
                wgpu::BindGroupEntry { binding: 4, resource: wgpu::BindingResource::TextureView(&right) },
                wgpu::BindGroupEntry { binding: 5, resource: wgpu::BindingResource::TextureView(&albedo) },
                wgpu::BindGroupEntry { binding: 6, resource: wgpu::BindingResource::Sampler(&self.sampler) },
                wgpu::BindGroupEntry { binding: 7, resource: wgpu::BindingResource::TextureView(&detail) },
            ],
        });
        let domain = |m: &GridMap| [m.domain_min.x, m.domain_min.y, m.domain_max.x, m.domain_max.y];
        let domains = [domain(&maps.skull_depth), domain(&maps.skull_normal), domain(&maps.globe_depth[0])];
        self.scene = Some(Uploaded {
            vertex_buffer,
            index_buffer,
            ranges,
            n_vertices: mesh.n_vertices() as u32,
            bind_group,
            mesh,
            maps,
            has_albedo,
            detail_flag,
            domains,
        });
    }

    /// Computes the frame's uniforms on the CPU (`e = W g`, globe rotations, camera) and uploads them. Does
    /// nothing before a target is uploaded.
    pub fn update(&mut self, input: &FrameInput<'_>) {
        let Some(scene) = &self.scene else { return };
        self.frame = frame_uniforms((&scene.mesh, &scene.maps), scene.domains, scene.has_albedo, input);
        self.frame.flags |= scene.detail_flag;
        if self.shading == Shading::Roles {
            self.frame.flags |= FLAG_ROLES;
        }
        if self.samples() == 1 {
            self.frame.flags |= FLAG_CUTOUT;
        }
        self.fov_y_radians = input.view.fov_y_radians;
        if let Some(d) = self.pupil_mm {
            self.frame.pupil_mm = d;
        }
        self.frame.capture_size = capture_size(scene.n_vertices);
        self.queue.write_buffer(&self.uniforms, 0, bytemuck::bytes_of(&self.frame));
    }

    /// The uniforms of the last [`Renderer::update`].
    pub fn frame_uniforms(&self) -> &GpuFrame {
        &self.frame
    }

    /// Records a frame into `color` (`size` pixels): the surface pass (through 4x MSAA for lit frames, one
    /// sample for the roles render), then the skin's subsurface scattering and the composite into `color`.
    pub fn draw(&mut self, encoder: &mut wgpu::CommandEncoder, color: &wgpu::TextureView, size: (u32, u32)) {
        let samples = self.samples();
        let settings = self.scatter_settings;
        let layout = TargetLayout { size, samples, half_temp: settings.half_resolution };
        if !self.targets.as_ref().is_some_and(|t| t.layout() == layout) {
            self.targets = Some(Targets::new(&self.device, layout, self.pipelines.formats()));
            self.scatter_groups = None;
        }
        let Some(targets) = &self.targets else { return };
        self.draw_surface(encoder, targets);
        let focal_px = 0.5 * size.1 as f32 / (0.5 * self.fov_y_radians).tan().max(1e-3);
        self.scatter.update(&self.queue, &settings, (size, focal_px), self.pipelines.formats().float_diffuse());
        let inputs = targets.scatter_inputs();
        let groups = self.scatter_groups.get_or_insert_with(|| self.scatter.groups(&self.device, &inputs));
        let on = settings.on && settings.width > 0.0 && self.shading == Shading::Lit;
        self.scatter.draw(encoder, (&inputs, groups), color, on);
    }

    /// The skin's material this frame: wrinkled while the wrinkles are on and an action unit folds the skin.
    fn skin_material(&self) -> Material {
        let folding = self.frame.action_units.iter().flatten().any(|&a| a > 0.0);
        if self.wrinkles && folding && self.shading == Shading::Lit {
            Material::WrinkledSkin
        } else {
            Material::Surface
        }
    }

    /// The surface pass: skin, lashes and globes into the light and diffuse targets.
    fn draw_surface(&self, encoder: &mut wgpu::CommandEncoder, targets: &Targets) {
        let samples = self.samples();
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("surface"),
            color_attachments: &targets.color_attachments(self.shading.background()),
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: targets.depth(),
                depth_ops: Some(wgpu::Operations { load: wgpu::LoadOp::Clear(1.0), store: wgpu::StoreOp::Discard }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        let Some(scene) = &self.scene else { return };
        pass.set_bind_group(0, &scene.bind_group, &[]);
        pass.set_vertex_buffer(0, scene.vertex_buffer.slice(..));
        pass.set_index_buffer(scene.index_buffer.slice(..), wgpu::IndexFormat::Uint32);
        // Lashes before the globes (coverage per sample does not depend on the order).
        pass.set_pipeline(self.pipelines.get(&self.device, self.skin_material(), samples));
        pass.draw_indexed(scene.ranges.skin.clone(), 0, 0..1);
        if self.parts.lashes && !scene.ranges.lashes.is_empty() {
            pass.set_pipeline(self.pipelines.get(&self.device, Material::Lash, samples));
            pass.draw_indexed(scene.ranges.lashes.clone(), 0, 0..1);
        }
        if self.parts.globes {
            pass.set_pipeline(self.pipelines.get(&self.device, Material::Eye, samples));
            pass.draw_indexed(scene.ranges.globes.clone(), 0, 0..1);
        }
    }

    fn capture_pipeline(&self) -> &wgpu::RenderPipeline {
        self.capture_pipeline.get_or_init(|| {
            self.device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some("capture"),
                layout: Some(self.pipelines.layout()),
                vertex: wgpu::VertexState {
                    module: self.pipelines.shader(),
                    entry_point: Some("vs_capture"),
                    compilation_options: Default::default(),
                    buffers: &[Some(vertex_layout())],
                },
                primitive: wgpu::PrimitiveState { topology: wgpu::PrimitiveTopology::PointList, ..Default::default() },
                depth_stencil: None,
                multisample: Default::default(),
                fragment: Some(wgpu::FragmentState {
                    module: self.pipelines.shader(),
                    entry_point: Some("fs_capture"),
                    compilation_options: Default::default(),
                    targets: &[Some(CAPTURE_FORMAT.into()), Some(CAPTURE_FORMAT.into())],
                }),
                multiview_mask: None,
                cache: None,
            })
        })
    }

    /// Records the capture pass: vertex i's posed position and normal into texel i of `positions` and
    /// `normals` (both [`CAPTURE_FORMAT`], sized by [`capture_size`]).
    pub fn draw_capture(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        positions: &wgpu::TextureView,
        normals: &wgpu::TextureView,
    ) {
        let attachment = |view| {
            Some(wgpu::RenderPassColorAttachment {
                view,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                    store: wgpu::StoreOp::Store,
                },
            })
        };
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("capture"),
            color_attachments: &[attachment(positions), attachment(normals)],
            depth_stencil_attachment: None,
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        let Some(scene) = &self.scene else { return };
        pass.set_pipeline(self.capture_pipeline());
        pass.set_bind_group(0, &scene.bind_group, &[]);
        pass.set_vertex_buffer(0, scene.vertex_buffer.slice(..));
        pass.draw(0..scene.n_vertices, 0..1);
    }
}

/// The lid lines as the uniform block holds them: per eye the longitude spans (upper min, max, lower min,
/// max; all zero where the lid is unknown), and the latitudes, two vec4 per lid, eye-major.
fn lid_line_uniforms(lines: &[[LidLine; 2]; 2]) -> ([[f32; 4]; 2], [[f32; 4]; 8]) {
    let mut span = [[0.0; 4]; 2];
    let mut lat = [[0.0; 4]; 8];
    for (eye, lids) in lines.iter().enumerate() {
        for (side, line) in lids.iter().enumerate().filter(|(_, l)| l.known) {
            span[eye][2 * side] = line.lon_min;
            span[eye][2 * side + 1] = line.lon_max;
            let row = 4 * eye + 2 * side;
            lat[row].copy_from_slice(&line.lat[..4]);
            lat[row + 1].copy_from_slice(&line.lat[4..]);
        }
    }
    (span, lat)
}

/// The index buffer of a pose mesh, its parts one after the other: skin (and anything else that is neither
/// globe nor lash), globes, lashes.
fn part_indices(mesh: &PoseMesh) -> (Vec<u32>, Ranges) {
    let is_globe =
        |t: &[u32]| t.iter().all(|&v| matches!(mesh.roles[v as usize], VertexRole::LeftGlobe | VertexRole::RightGlobe));
    let (globes, skin): (Vec<&[u32]>, Vec<&[u32]>) = mesh.triangles.chunks_exact(3).partition(|t| is_globe(t));
    let mut indices: Vec<u32> = skin.concat();
    let n_skin = indices.len() as u32;
    indices.extend(globes.concat());
    let n_globes = indices.len() as u32;
    indices.extend(&mesh.lash_triangles);
    let ranges = Ranges { skin: 0..n_skin, globes: n_skin..n_globes, lashes: n_globes..indices.len() as u32 };
    (indices, ranges)
}

/// Width and height (texels) of the capture targets for `n_vertices` vertices: 256 wide (1 KiB rows of
/// rgba32float, a multiple of the 256-byte copy alignment).
pub fn capture_size(n_vertices: u32) -> [f32; 4] {
    let w = 256u32;
    [w as f32, n_vertices.div_ceil(w).max(1) as f32, 0.0, 0.0]
}

/// Key light: upper left in front of the face; fill: lower right, dimmer (directions in the world frame).
const KEY_LIGHT: Vec3 = Vec3::new(-0.45, 0.55, 0.7);
const FILL_LIGHT: Vec3 = Vec3::new(0.6, -0.1, 0.8);
/// Intensity of the key light (the fill's is 0.35).
const KEY_INTENSITY: f32 = 1.0;

/// The uniform block of a frame: the per-frame CPU work of the client.
pub fn frame_uniforms(
    (mesh, maps): (&PoseMesh, &PoseMaps),
    domains: [[f32; 4]; 3],
    has_albedo: bool,
    input: &FrameInput<'_>,
) -> GpuFrame {
    let pose = mesh.frame(input.gaze);
    let (lid_span, lid_lat) = lid_line_uniforms(&lid_lines(mesh, maps, &pose));
    let model_inv = input.view.model().inverse();
    let to_head = |d: Vec3| model_inv.transform_vector3(d).normalize();
    let rot = |q: Quat| Mat4::from_quat(q).to_cols_array_2d();
    let center = |c: Vec3| [c.x, c.y, c.z, 1.0];
    GpuFrame {
        view_proj: input.view.view_proj().to_cols_array_2d(),
        camera_inv: mesh.camera.to_mat4().inverse().to_cols_array_2d(),
        globe_rot: [rot(pose.globe_rotation[0]), rot(pose.globe_rotation[1])],
        globe_center: [center(mesh.globe_centers_mm[0]), center(mesh.globe_centers_mm[1])],
        e: std::array::from_fn(|i| std::array::from_fn(|j| pose.e[4 * i + j])),
        eye_pos: model_inv.transform_point3(input.view.camera_position_mm()).extend(1.0).to_array(),
        key_light: to_head(KEY_LIGHT).extend(KEY_INTENSITY).to_array(),
        fill_light: to_head(FILL_LIGHT).extend(0.35).to_array(),
        depth_domain: domains[0],
        normal_domain: domains[1],
        globe_domain: domains[2],
        flags: (if input.deformation { FLAG_DEFORMATION } else { 0 }) | (if has_albedo { FLAG_ALBEDO } else { 0 }),
        limbus_angle_radians: mesh.globe_shapes[0].limbus_angle_radians(),
        pupil_mm: pupil_for_light_mm(KEY_INTENSITY),
        pad1: 0,
        capture_size: [0.0; 4],
        lid_span,
        lid_lat,
        globe_shape: mesh
            .globe_shapes
            .map(|g| [g.sclera_radius_mm, g.cornea_radius_mm, g.limbus_radius_mm, g.cornea_center_offset_mm()]),
        action_units: action_unit_uniforms(input.gaze),
    }
}

/// The action units' strengths as the wrinkle maps read them (`GpuFrame::action_units`).
fn action_unit_uniforms(gaze: &Gaze) -> [[f32; 4]; 2] {
    let au = ActionUnit::ALL.map(|a| gaze.au(a).clamp(0.0, 1.0));
    [[au[0], au[1], au[2], au[3]], [au[4], au[5], 0.0, 0.0]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_mip_chain_halves_to_one_texel_by_box_averages() {
        // 4 x 2 texels: the left half black, the right half white (alpha 255 throughout).
        let texels: Vec<u8> =
            (0..8).flat_map(|i| if i % 4 < 2 { [0, 0, 0, 255] } else { [255, 255, 255, 255] }).collect();
        let levels = mip_chain(4, 2, texels);
        let sizes: Vec<(u32, u32)> = levels.iter().map(|(w, h, _)| (*w, *h)).collect();
        assert_eq!(sizes, [(4, 2), (2, 1), (1, 1)]);
        assert_eq!(levels[1].2, [0, 0, 0, 255, 255, 255, 255, 255]);
        assert_eq!(levels[2].2, [128, 128, 128, 255]);
        // An odd side halves with the floor, as wgpu sizes mip levels: its last texel is left out.
        let odd = mip_chain(3, 1, vec![0, 0, 0, 0, 100, 100, 100, 100, 200, 200, 200, 200]);
        assert_eq!(odd[1].2, [50, 50, 50, 50]);
    }
}
