//! The render pipelines of the surface pass and the render targets they draw into: the skin, the eye and the
//! lash materials, each at one sample per pixel (the roles render) or with 4x MSAA (lit
//! frames), made on first use, drawing light and the skin's diffuse light into two targets; those targets, the
//! depth buffer and their resolves, remade when the size changes.

use std::cell::OnceCell;

use crate::gpu::vertex_layout;
use crate::sss::ScatterInputs;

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
    /// Skin with wrinkles (`fs_main` with the `WRINKLES` override on).
    WrinkledSkin,
    /// The globes (`fs_eye`: cornea, iris, sclera), opaque.
    Eye,
    /// Eyelashes (`fs_lash`): strands as coverage (alpha-to-coverage with MSAA, a cut-out without).
    Lash,
}

/// The surface-pass pipelines, made on first use: [`Material`] by samples (1 or [`MSAA_SAMPLES`]).
pub struct Pipelines {
    shader: wgpu::ShaderModule,
    layout: wgpu::PipelineLayout,
    formats: SurfaceFormats,
    made: [[OnceCell<wgpu::RenderPipeline>; 2]; 4],
}

impl Pipelines {
    /// Pipelines of `shader` with `layout`, drawing into targets of `formats`.
    pub fn new(shader: wgpu::ShaderModule, layout: wgpu::PipelineLayout, formats: SurfaceFormats) -> Self {
        Pipelines { shader, layout, formats, made: Default::default() }
    }

    /// The formats of the targets they draw into.
    pub fn formats(&self) -> SurfaceFormats {
        self.formats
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
            Material::WrinkledSkin => ("wrinkled skin", "fs_main"),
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
                compilation_options: wgpu::PipelineCompilationOptions {
                    constants: if material == Material::WrinkledSkin { &[("WRINKLES", 1.0)] } else { &[] },
                    ..Default::default()
                },
                // One write mask for both targets (WebGL2 has no independent blend state): lashes write their
                // coverage into the light's alpha, which nothing reads, and clear the diffuse light under
                // them, so no skin scatters through a strand.
                targets: &[Some(self.formats.light.into()), Some(self.formats.diffuse.into())],
            }),
            multiview_mask: None,
            cache: None,
        })
    }
}

/// The surface pass's two outputs: light that does not scatter (the skin's specular, the eyes, the lashes, the
/// background) and the skin's diffuse light, whose alpha carries the skin's distance for the scattering pass.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SurfaceFormats {
    /// Light that does not scatter.
    pub light: wgpu::TextureFormat,
    /// The skin's diffuse light: [`wgpu::TextureFormat::Rgba16Float`] where the adapter renders, resolves and
    /// filters it, else sRGB 8-bit (the scattering then cannot tell depth steps apart).
    pub diffuse: wgpu::TextureFormat,
}

impl SurfaceFormats {
    /// The formats `adapter` offers: float diffuse light where it can.
    pub fn for_adapter(adapter: &wgpu::Adapter) -> SurfaceFormats {
        let float = wgpu::TextureFormat::Rgba16Float;
        let f = adapter.get_texture_format_features(float);
        let usages = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::TEXTURE_BINDING;
        let flags = wgpu::TextureFormatFeatureFlags::FILTERABLE
            | wgpu::TextureFormatFeatureFlags::MULTISAMPLE_X4
            | wgpu::TextureFormatFeatureFlags::MULTISAMPLE_RESOLVE;
        let diffuse = if f.allowed_usages.contains(usages) && f.flags.contains(flags) {
            float
        } else {
            wgpu::TextureFormat::Rgba8UnormSrgb
        };
        SurfaceFormats { light: wgpu::TextureFormat::Rgba8UnormSrgb, diffuse }
    }

    /// True when the diffuse light is float, so the scattering can follow the surface's depth.
    pub fn float_diffuse(&self) -> bool {
        self.diffuse == wgpu::TextureFormat::Rgba16Float
    }
}

/// What the targets are made for: the output's size, samples per pixel, and whether the scattering pass's
/// temporary is half the size.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TargetLayout {
    /// Pixels.
    pub size: (u32, u32),
    /// Samples per pixel of the surface pass.
    pub samples: u32,
    /// The scattering's temporary at half the size.
    pub half_temp: bool,
}

/// The surface pass's own targets at one [`TargetLayout`]: depth, the (multisampled) light and diffuse
/// targets, their one-sample resolves that the scattering passes read, and the scattering passes' temporaries.
pub struct Targets {
    layout: TargetLayout,
    depth: wgpu::TextureView,
    msaa: Option<[wgpu::TextureView; 2]>,
    light: wgpu::TextureView,
    diffuse: wgpu::TextureView,
    temp: wgpu::TextureView,
    temp_y: Option<wgpu::TextureView>,
}

impl Targets {
    /// Targets of `layout` in `formats`.
    pub fn new(device: &wgpu::Device, layout: TargetLayout, formats: SurfaceFormats) -> Targets {
        let TargetLayout { size, samples, half_temp } = layout;
        let temp_size = if half_temp { (size.0.div_ceil(2), size.1.div_ceil(2)) } else { size };
        let sized = |size: (u32, u32), format, samples, usage, label| {
            device
                .create_texture(&wgpu::TextureDescriptor {
                    label: Some(label),
                    size: wgpu::Extent3d { width: size.0.max(1), height: size.1.max(1), depth_or_array_layers: 1 },
                    mip_level_count: 1,
                    sample_count: samples,
                    dimension: wgpu::TextureDimension::D2,
                    format,
                    usage,
                    view_formats: &[],
                })
                .create_view(&Default::default())
        };
        let texture = |format, samples, usage, label| sized(size, format, samples, usage, label);
        let attach = wgpu::TextureUsages::RENDER_ATTACHMENT;
        let read = attach | wgpu::TextureUsages::TEXTURE_BINDING;
        let msaa = (samples > 1).then(|| {
            [
                texture(formats.light, samples, attach, "multisampled light"),
                texture(formats.diffuse, samples, attach, "multisampled diffuse"),
            ]
        });
        Targets {
            layout,
            depth: texture(DEPTH_FORMAT, samples, attach, "depth"),
            msaa,
            light: texture(formats.light, 1, read, "light"),
            diffuse: texture(formats.diffuse, 1, read, "diffuse"),
            temp: sized(temp_size, formats.diffuse, 1, read, "scatter temporary"),
            temp_y: half_temp.then(|| sized(temp_size, formats.diffuse, 1, read, "scatter temporary (y)")),
        }
    }

    /// What they were made for.
    pub fn layout(&self) -> TargetLayout {
        self.layout
    }

    /// The depth buffer.
    pub fn depth(&self) -> &wgpu::TextureView {
        &self.depth
    }

    /// The scattering passes' inputs and temporaries.
    pub fn scatter_inputs(&self) -> ScatterInputs<'_> {
        ScatterInputs { light: &self.light, diffuse: &self.diffuse, temp: &self.temp, temp_y: self.temp_y.as_ref() }
    }

    /// The surface pass's two colour attachments (light cleared to `clear`, diffuse to zero): through the
    /// multisampled targets, resolved into the one-sample ones, when there are any.
    pub fn color_attachments(&self, clear: wgpu::Color) -> [Option<wgpu::RenderPassColorAttachment<'_>>; 2] {
        let one = [&self.light, &self.diffuse];
        let clears = [clear, wgpu::Color::TRANSPARENT];
        std::array::from_fn(|i| {
            let (view, resolve_target, store) = match &self.msaa {
                Some(msaa) => (&msaa[i], Some(one[i]), wgpu::StoreOp::Discard),
                None => (one[i], None, wgpu::StoreOp::Store),
            };
            Some(wgpu::RenderPassColorAttachment {
                view,
                depth_slice: None,
                resolve_target,
                ops: wgpu::Operations { load: wgpu::LoadOp::Clear(clears[i]), store },
            })
        })
    }
}
