//! Separable subsurface scattering (Jimenez et al. 2015): the skin profile's 1D kernel, and the pass pair that
//! blurs the surface pass's diffuse light along x and then y and adds the light that does not scatter.

use wgpu::util::DeviceExt;

/// The WGSL source of the scattering and composite passes.
pub const SSS_WGSL: &str = include_str!("../../shaders/sss.wgsl");

/// Most kernel samples (the shader's array length).
pub const MAX_SAMPLES: usize = 25;

/// Samples of the kernel on a hardware adapter, and on a software rasterizer (SwiftShader, llvmpipe), which
/// gets the lighter kernel of Jimenez's demo (range 2 mm instead of 3).
pub const SAMPLES: usize = 25;
/// See [`SAMPLES`].
pub const SOFTWARE_SAMPLES: usize = 11;

/// How much of each colour channel's light scatters (Jimenez's demo: red travels furthest in skin).
pub const STRENGTH: [f32; 3] = [0.48, 0.41, 0.28];
/// How far each channel's profile reaches, relative to the measured one.
pub const FALLOFF: [f32; 3] = [1.0, 0.37, 0.3];

/// One Gaussian of the profile: variance `v` (mm^2) at distance `r` (mm), per channel scaled by `falloff`.
fn gaussian(v: f32, r: f32, falloff: [f32; 3]) -> [f32; 3] {
    falloff.map(|f| {
        let rr = r / (0.001 + f);
        (-(rr * rr) / (2.0 * v)).exp() / (2.0 * std::f32::consts::PI * v)
    })
}

/// The skin's diffusion profile at `r` mm: d'Eon and Luebke's sum of Gaussians (GPU Gems 3, ch. 14) without
/// its narrowest term, which is light that hardly travels and stays in the strength's unscattered share.
fn profile(r: f32, falloff: [f32; 3]) -> [f32; 3] {
    const TERMS: [(f32, f32); 5] = [(0.100, 0.0484), (0.118, 0.187), (0.113, 0.567), (0.358, 1.99), (0.078, 7.41)];
    let mut sum = [0.0; 3];
    for (w, v) in TERMS {
        let g = gaussian(v, r, falloff);
        for c in 0..3 {
            sum[c] += w * g[c];
        }
    }
    sum
}

/// The 1D kernel of `n` samples (odd, at most [`MAX_SAMPLES`]): per sample the rgb weight and the offset in mm
/// of skin (w), the centre first. Offsets crowd toward the centre (quadratic), over +-3 mm with more than 20
/// samples, else +-2 mm; the weights sum to 1 per channel and then lend `strength` of it to the neighbours.
pub fn kernel(n: usize, strength: [f32; 3], falloff: [f32; 3]) -> Vec<[f32; 4]> {
    let n = n.clamp(3, MAX_SAMPLES) | 1;
    let range = if n > 20 { 3.0 } else { 2.0 };
    let step = 2.0 * range / (n - 1) as f32;
    let offsets: Vec<f32> = (0..n)
        .map(|i| {
            let o = -range + i as f32 * step;
            o.signum() * o * o / range
        })
        .collect();
    let mut k: Vec<[f32; 4]> = (0..n)
        .map(|i| {
            let before = if i > 0 { (offsets[i] - offsets[i - 1]).abs() } else { 0.0 };
            let after = if i + 1 < n { (offsets[i] - offsets[i + 1]).abs() } else { 0.0 };
            let area = 0.5 * (before + after);
            let p = profile(offsets[i], falloff);
            [area * p[0], area * p[1], area * p[2], offsets[i]]
        })
        .collect();
    let centre = k.remove(n / 2);
    k.insert(0, centre);
    for c in 0..3 {
        let sum: f32 = k.iter().map(|s| s[c]).sum();
        for (i, s) in k.iter_mut().enumerate() {
            s[c] /= sum;
            s[c] = if i == 0 { 1.0 - strength[c] + strength[c] * s[c] } else { s[c] * strength[c] };
        }
    }
    k
}

/// The scattering passes' uniforms (`Scatter` in shaders/sss.wgsl, keep in sync).
#[repr(C)]
#[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable)]
pub struct GpuScatter {
    /// Kernel samples: rgb weight, offset (mm).
    pub kernel: [[f32; 4]; MAX_SAMPLES],
    /// Samples, focal length (pixels), width factor, follow the surface (0 or 1).
    pub params: [f32; 4],
    /// The output's width and height (pixels), 0, 0.
    pub size: [f32; 4],
}

/// What the scattering passes draw with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScatterSettings {
    /// Scatter at all (off: the diffuse light is added as it is).
    pub on: bool,
    /// Width factor: 1 is the measured profile; 0 scatters nothing.
    pub width: f32,
    /// Kernel samples ([`SAMPLES`] or [`SOFTWARE_SAMPLES`]).
    pub samples: usize,
    /// Blur at half the output's size (software adapters), the x pass writing a half-size temporary.
    pub half_resolution: bool,
}

impl Default for ScatterSettings {
    fn default() -> Self {
        ScatterSettings { on: true, width: 1.0, samples: SAMPLES, half_resolution: false }
    }
}

/// What the uniforms were computed from: settings, output size, focal length, follow.
type UniformKey = (ScatterSettings, (u32, u32), f32, bool);

/// The scattering pipelines, their uniforms and sampler.
pub struct Scatter {
    layout: wgpu::BindGroupLayout,
    blur_x: wgpu::RenderPipeline,
    blur_y: wgpu::RenderPipeline,
    blur_y_half: wgpu::RenderPipeline,
    upsample: wgpu::RenderPipeline,
    composite: wgpu::RenderPipeline,
    uniforms: wgpu::Buffer,
    sampler: wgpu::Sampler,
    uploaded: std::cell::Cell<Option<UniformKey>>,
}

/// The textures the passes read and write: the surface pass's resolved `light` and `diffuse`, `temp` (the x
/// pass's output; `diffuse`'s format, its size or half) and, at half size, `temp_y` (the y pass's output).
pub struct ScatterInputs<'a> {
    /// Light that does not scatter.
    pub light: &'a wgpu::TextureView,
    /// The skin's diffuse light; alpha `SCALE_MM / distance`.
    pub diffuse: &'a wgpu::TextureView,
    /// The x pass's target.
    pub temp: &'a wgpu::TextureView,
    /// The half-size y pass's target, when the passes scatter at half size.
    pub temp_y: Option<&'a wgpu::TextureView>,
}

fn texture_entry(binding: u32) -> wgpu::BindGroupLayoutEntry {
    crate::gpu::texture_entry(binding, wgpu::ShaderStages::FRAGMENT, true)
}

impl Scatter {
    /// Pipelines writing `temp_format` (the x pass) and `output_format` (the y pass and the composite).
    pub fn new(device: &wgpu::Device, temp_format: wgpu::TextureFormat, output_format: wgpu::TextureFormat) -> Self {
        let shader = device.create_shader_module(wgpu::ShaderModuleDescriptor {
            label: Some("sss.wgsl"),
            source: wgpu::ShaderSource::Wgsl(SSS_WGSL.into()),
        });
        let uniform_entry = wgpu::BindGroupLayoutEntry {
            binding: 0,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Uniform,
                has_dynamic_offset: false,
                min_binding_size: wgpu::BufferSize::new(std::mem::size_of::<GpuScatter>() as u64),
            },
            count: None,
        };
        let sampler_entry = wgpu::BindGroupLayoutEntry {
            binding: 3,
            visibility: wgpu::ShaderStages::FRAGMENT,
            ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
            count: None,
        };
        let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("scatter"),
            entries: &[uniform_entry, texture_entry(1), texture_entry(2), sampler_entry, texture_entry(4)],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scatter"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let pipeline = |entry: &str, format: wgpu::TextureFormat| {
            fullscreen_pipeline(device, (&shader, &pipeline_layout), entry, format)
        };
        let uniforms = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("scatter"),
            contents: bytemuck::bytes_of(&GpuScatter {
                kernel: [[0.0; 4]; MAX_SAMPLES],
                params: [0.0; 4],
                size: [0.0; 4],
            }),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        });
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("scatter"),
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            ..Default::default()
        });
        Scatter {
            blur_x: pipeline("fs_blur_x", temp_format),
            blur_y: pipeline("fs_blur_y", output_format),
            blur_y_half: pipeline("fs_blur_y_half", temp_format),
            upsample: pipeline("fs_upsample", output_format),
            composite: pipeline("fs_composite", output_format),
            layout,
            uniforms,
            sampler,
            uploaded: std::cell::Cell::new(None),
        }
    }

    /// Uploads the kernel and parameters of `settings` for an output of `size` pixels and a view of focal
    /// length `focal_px` (pixels); `follow`: a depth step stops the light (the diffuse target holds float
    /// depth). Nothing is computed or written while they stay the same.
    pub fn update(
        &self,
        queue: &wgpu::Queue,
        settings: &ScatterSettings,
        (size, focal_px): ((u32, u32), f32),
        follow: bool,
    ) {
        let key = (*settings, size, focal_px, follow);
        if self.uploaded.get() == Some(key) {
            return;
        }
        self.uploaded.set(Some(key));
        let k = kernel(settings.samples, STRENGTH, FALLOFF);
        let mut gpu = GpuScatter { kernel: [[0.0; 4]; MAX_SAMPLES], params: [0.0; 4], size: [0.0; 4] };
        gpu.kernel[..k.len()].copy_from_slice(&k);
        gpu.params = [k.len() as f32, focal_px, settings.width.max(0.0), f32::from(u8::from(follow))];
        gpu.size = [size.0 as f32, size.1 as f32, 0.0, 0.0];
        queue.write_buffer(&self.uniforms, 0, bytemuck::bytes_of(&gpu));
    }

    /// The bind groups of the passes over `inputs` (made once per set of targets).
    pub fn groups(&self, device: &wgpu::Device, inputs: &ScatterInputs<'_>) -> ScatterGroups {
        ScatterGroups {
            diffuse: self.bind(device, inputs.diffuse, inputs),
            temp: self.bind(device, inputs.temp, inputs),
            temp_y: inputs.temp_y.map(|t| self.bind(device, t, inputs)),
        }
    }

    fn bind(&self, device: &wgpu::Device, src: &wgpu::TextureView, inputs: &ScatterInputs<'_>) -> wgpu::BindGroup {
        device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("scatter"),
            layout: &self.layout,
            entries: &[
                wgpu::BindGroupEntry { binding: 0, resource: self.uniforms.as_entire_binding() },
                wgpu::BindGroupEntry { binding: 1, resource: wgpu::BindingResource::TextureView(src) },
                wgpu::BindGroupEntry { binding: 2, resource: wgpu::BindingResource::TextureView(inputs.light) },
                wgpu::BindGroupEntry { binding: 3, resource: wgpu::BindingResource::Sampler(&self.sampler) },
                wgpu::BindGroupEntry { binding: 4, resource: wgpu::BindingResource::TextureView(inputs.diffuse) },
            ],
        })
    }

    /// Records the passes into `output`: the blur pair (and the upsample at half size) when `on`, else the
    /// composite alone; `groups` are [`Scatter::groups`] of `inputs`.
    pub fn draw(
        &self,
        encoder: &mut wgpu::CommandEncoder,
        (inputs, groups): (&ScatterInputs<'_>, &ScatterGroups),
        output: &wgpu::TextureView,
        on: bool,
    ) {
        if !on {
            fullscreen_pass(encoder, output, &self.composite, &groups.diffuse, "composite");
            return;
        }
        fullscreen_pass(encoder, inputs.temp, &self.blur_x, &groups.diffuse, "scatter x");
        match (inputs.temp_y, &groups.temp_y) {
            (Some(temp_y), Some(up)) => {
                fullscreen_pass(encoder, temp_y, &self.blur_y_half, &groups.temp, "scatter y (half size)");
                fullscreen_pass(encoder, output, &self.upsample, up, "scatter upsample");
            }
            _ => fullscreen_pass(encoder, output, &self.blur_y, &groups.temp, "scatter y"),
        }
    }
}

/// The scattering passes' bind groups over one set of targets: each reading the diffuse target, the x pass's
/// temporary or the half-size y pass's temporary as `src`.
pub struct ScatterGroups {
    diffuse: wgpu::BindGroup,
    temp: wgpu::BindGroup,
    temp_y: Option<wgpu::BindGroup>,
}

fn fullscreen_pipeline(
    device: &wgpu::Device,
    (shader, layout): (&wgpu::ShaderModule, &wgpu::PipelineLayout),
    entry: &str,
    format: wgpu::TextureFormat,
) -> wgpu::RenderPipeline {
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some(entry),
        layout: Some(layout),
        vertex: wgpu::VertexState {
            module: shader,
            entry_point: Some("vs_fullscreen"),
            compilation_options: Default::default(),
            buffers: &[],
        },
        primitive: Default::default(),
        depth_stencil: None,
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: shader,
            entry_point: Some(entry),
            compilation_options: Default::default(),
            targets: &[Some(format.into())],
        }),
        multiview_mask: None,
        cache: None,
    })
}

fn fullscreen_pass(
    encoder: &mut wgpu::CommandEncoder,
    target: &wgpu::TextureView,
    pipeline: &wgpu::RenderPipeline,
    group: &wgpu::BindGroup,
    label: &str,
) {
    let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
        label: Some(label),
        color_attachments: &[Some(wgpu::RenderPassColorAttachment {
            view: target,
            depth_slice: None,
            resolve_target: None,
            ops: wgpu::Operations { load: wgpu::LoadOp::Clear(wgpu::Color::BLACK), store: wgpu::StoreOp::Store },
        })],
        depth_stencil_attachment: None,
        timestamp_writes: None,
        occlusion_query_set: None,
        multiview_mask: None,
    });
    pass.set_pipeline(pipeline);
    pass.set_bind_group(0, group, &[]);
    pass.draw(0..3, 0..1);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn kernel_weights_sum_to_one_per_channel_and_the_centre_comes_first() {
        for n in [SAMPLES, SOFTWARE_SAMPLES] {
            let k = kernel(n, STRENGTH, FALLOFF);
            assert_eq!(k.len(), n);
            assert_eq!(k[0][3], 0.0, "the centre sample first");
            for c in 0..3 {
                let sum: f32 = k.iter().map(|s| s[c]).sum();
                assert!((sum - 1.0).abs() < 1e-5, "channel {c}: {sum}");
            }
            // Red reaches furthest: its weight at the widest offset beats blue's.
            let widest = k.iter().max_by(|a, b| a[3].total_cmp(&b[3])).unwrap();
            assert!(widest[0] > widest[2], "{widest:?}");
            // Symmetric about the centre.
            let mut offsets: Vec<f32> = k[1..].iter().map(|s| s[3]).collect();
            offsets.sort_by(f32::total_cmp);
            assert!(offsets.iter().zip(offsets.iter().rev()).all(|(a, b)| (a + b).abs() < 1e-6));
        }
    }

    #[test]
    fn no_strength_leaves_the_centre_alone() {
        let k = kernel(SAMPLES, [0.0; 3], FALLOFF);
        assert_eq!(&k[0][..3], &[1.0, 1.0, 1.0]);
        assert!(k[1..].iter().all(|s| s[..3] == [0.0, 0.0, 0.0]));
    }

    #[test]
    fn the_uniform_block_matches_the_shader() {
        let module = naga::front::wgsl::parse_str(SSS_WGSL).expect("sss.wgsl parses");
        naga::valid::Validator::new(naga::valid::ValidationFlags::all(), naga::valid::Capabilities::all())
            .validate(&module)
            .expect("sss.wgsl validates");
        let scatter = module.types.iter().find(|(_, t)| t.name.as_deref() == Some("Scatter")).unwrap().1;
        let naga::TypeInner::Struct { span, .. } = &scatter.inner else { panic!("Scatter is a struct") };
        assert_eq!(*span as usize, std::mem::size_of::<GpuScatter>());
    }
}
