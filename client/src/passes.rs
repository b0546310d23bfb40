//! The render pipelines of the surface pass and the render targets they draw into: the skin, the eye and the
//! lash materials, each at one sample per pixel (the roles render) or with 4x MSAA (lit
//! frames), made on first use; the multisampled colour and the depth buffer, remade when the size changes.

use std::cell::OnceCell;

use crate::gpu::vertex_layout;

/// Depth buffer format of the surface pass.
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

/// Samples per pixel of lit frames: 4x MSAA, which WebGPU, WebGL2 and Vulkan all offer for the colour and
/// depth formats used here.
pub const MSAA_SAMPLES: u32 = 4;

/// What a pipeline draws.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Material {
    /// Skin (`fs_main`), opaque.
    Surface,
    /// The globes (`fs_eye`: cornea, iris, sclera), opaque.
    Eye,
    /// Eyelashes (`fs_lash`): strands as coverage (alpha-to-coverage with MSAA, a cut-out without).
    Lash,
}

/// The surface-pass pipelines, made on first use: [`Material`] by samples (1 or [`MSAA_SAMPLES`]).
pub struct Pipelines {
    shader: wgpu::ShaderModule,
    layout: wgpu::PipelineLayout,
    color_format: wgpu::TextureFormat,
    made: [[OnceCell<wgpu::RenderPipeline>; 2]; 3],
}

impl Pipelines {
    /// Pipelines of `shader` with `layout`, drawing into `color_format`.
    pub fn new(shader: wgpu::ShaderModule, layout: wgpu::PipelineLayout, color_format: wgpu::TextureFormat) -> Self {
        Pipelines { shader, layout, color_format, made: Default::default() }
    }

    /// The shader module.
    pub fn shader(&self) -> &wgpu::ShaderModule {
        &self.shader
    }

    /// The pipeline layout.
    pub fn layout(&self) -> &wgpu::PipelineLayout {
        &self.layout
    }

    /// The pipeline of `material` at `samples` per pixel (1 or [`MSAA_SAMPLES`]).
    pub fn get(&self, device: &wgpu::Device, material: Material, samples: u32) -> &wgpu::RenderPipeline {
        let m = material as usize;
        let s = usize::from(samples > 1);
        self.made[m][s].get_or_init(|| self.make(device, material, samples))
    }

    fn make(&self, device: &wgpu::Device, material: Material, samples: u32) -> wgpu::RenderPipeline {
        let (label, entry) = match material {
            Material::Surface => ("surface", "fs_main"),
            Material::Eye => ("eyes", "fs_eye"),
            Material::Lash => ("lashes", "fs_lash"),
        };
        device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some(label),
            layout: Some(&self.layout),
            vertex: wgpu::VertexState {
                module: &self.shader,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(vertex_layout())],
            },
            primitive: wgpu::PrimitiveState { cull_mode: None, ..Default::default() },
            depth_stencil: Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(true),
                depth_compare: Some(wgpu::CompareFunction::Less),
                stencil: Default::default(),
                bias: Default::default(),
            }),
            multisample: wgpu::MultisampleState {
                count: samples,
                mask: !0,
                alpha_to_coverage_enabled: material == Material::Lash && samples > 1,
            },
            fragment: Some(wgpu::FragmentState {
                module: &self.shader,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                // Lashes leave the target's alpha alone: alpha-to-coverage reads their alpha as coverage.
                targets: &[Some(wgpu::ColorTargetState {
                    format: self.color_format,
                    blend: None,
                    write_mask: match material {
                        Material::Surface | Material::Eye => wgpu::ColorWrites::ALL,
                        Material::Lash => wgpu::ColorWrites::COLOR,
                    },
                })],
            }),
            multiview_mask: None,
            cache: None,
        })
    }
}

/// The surface pass's own targets at one size and sample count: depth, and the multisampled colour that
/// resolves into the caller's view.
pub struct Targets {
    size: (u32, u32),
    samples: u32,
    depth: wgpu::TextureView,
    msaa: Option<wgpu::TextureView>,
}

impl Targets {
    /// Targets of `size` (pixels) at `samples` per pixel for colour format `color_format`.
    pub fn new(device: &wgpu::Device, size: (u32, u32), samples: u32, color_format: wgpu::TextureFormat) -> Targets {
        let texture = |format, label| {
            device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d { width: size.0.max(1), height: size.1.max(1), depth_or_array_layers: 1 },
                    mip_level_count: 1,
                    sample_count: samples,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
                    view_formats: &[],
                })
                .create_view(&Default::default())
        };
        let msaa = (samples > 1).then(|| texture(color_format, "multisampled colour"));
        Targets { size, samples, depth: texture(DEPTH_FORMAT, "depth"), msaa }
    }

    /// True when these targets have `size` and `samples`.
    pub fn fits(&self, size: (u32, u32), samples: u32) -> bool {
        self.size == size && self.samples == samples
    }

    /// The depth buffer.
    pub fn depth(&self) -> &wgpu::TextureView {
        &self.depth
    }

    /// The colour attachment drawing into `color`: through the multisampled colour, resolved into `color`,
    /// when there is one.
    pub fn color_attachment<'a>(
        &'a self,
        color: &'a wgpu::TextureView,
        clear: wgpu::Color,
    ) -> wgpu::RenderPassColorAttachment<'a> {
        let (view, resolve_target, store) = match &self.msaa {
            Some(msaa) => (msaa, Some(color), wgpu::StoreOp::Discard),
            None => (color, None, wgpu::StoreOp::Store),
        };
        wgpu::RenderPassColorAttachment {
            view,
            depth_slice: None,
            resolve_target,
            ops: wgpu::Operations { load: wgpu::LoadOp::Clear(clear), store },
        }
    }
}
