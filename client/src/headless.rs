//! Native headless rendering (no window): a device on any adapter (lavapipe or llvmpipe where there is no
//! GPU), frames rendered offscreen and read back as RGBA8 or PNG, and posed vertices read back from the
//! capture pass (the GPU side of the GPU-CPU parity check).

use glam::Vec3;

use crate::renderer::{CAPTURE_FORMAT, FrameInput, Renderer, SceneAssets, SurfaceFormats, capture_size};

/// Colour format of offscreen frames (sRGB, as the browser's canvas).
pub const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;

/// Why no headless device could be made or a frame read back.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct HeadlessError(String);

/// A renderer on a headless device.
pub struct Headless {
    renderer: Renderer,
    adapter_name: String,
    /// Whether the adapter renders to [`CAPTURE_FORMAT`] (Vulkan does; GL needs float colour buffers).
    can_capture: bool,
}

fn wait(device: &wgpu::Device) -> Result<(), HeadlessError> {
    device
        .poll(wgpu::PollType::Wait { submission_index: None, timeout: None })
        .map(|_| ())
        .map_err(|e| HeadlessError(format!("waiting for the GPU failed: {e}")))
}

impl Headless {
    /// A device on the first adapter Vulkan or GL offers (set `WGPU_BACKEND` to choose).
    pub fn new() -> Result<Headless, HeadlessError> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        if std::env::var_os("WGPU_BACKEND").is_none() {
            desc.backends = wgpu::Backends::VULKAN | wgpu::Backends::GL;
        }
        Headless::on(desc)
    }

    /// A device on the first adapter of `backends` (for example GL alone, as a machine without Vulkan has).
    pub fn with_backends(backends: wgpu::Backends) -> Result<Headless, HeadlessError> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle_from_env();
        desc.backends = backends;
        Headless::on(desc)
    }

    fn on(desc: wgpu::InstanceDescriptor) -> Result<Headless, HeadlessError> {
        let instance = wgpu::Instance::new(desc);
        let adapter =
            pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default())).map_err(|e| {
                HeadlessError(format!(
                    "no GPU adapter ({e}); on a machine without a GPU install Mesa's lavapipe: \
                     apt-get install mesa-vulkan-drivers libvulkan1"
                ))
            })?;
        let adapter_name = adapter.get_info().name;
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("gazeskin headless"),
            required_limits: wgpu::Limits::downlevel_webgl2_defaults().using_resolution(adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| HeadlessError(format!("the adapter {adapter_name} refused a device: {e}")))?;
        let can_capture = adapter
            .get_texture_format_features(CAPTURE_FORMAT)
            .allowed_usages
            .contains(wgpu::TextureUsages::RENDER_ATTACHMENT);
        let formats = SurfaceFormats::for_adapter(&adapter);
        Ok(Headless { renderer: Renderer::new(device, queue, COLOR_FORMAT, formats), adapter_name, can_capture })
    }

    /// The adapter's name (for example "llvmpipe (LLVM 15.0.6, 256 bits)").
    pub fn adapter_name(&self) -> &str {
        &self.adapter_name
    }

    /// The renderer.
    pub fn renderer(&mut self) -> &mut Renderer {
        &mut self.renderer
    }

    /// Uploads a target.
    pub fn upload(&mut self, assets: SceneAssets) {
        self.renderer.upload(assets);
    }

    fn target(&self, width: u32, height: u32, format: wgpu::TextureFormat, label: &str) -> wgpu::Texture {
        self.renderer.device().create_texture(&wgpu::TextureDescriptor {
            label: Some(label),
            size: wgpu::Extent3d { width, height, depth_or_array_layers: 1 },
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC,
            view_formats: &[],
        })
    }

    /// Reads a whole texture back (rows of `bytes_per_texel * width`, padding removed).
    fn read_back(
        &self,
        encoder: wgpu::CommandEncoder,
        textures: &[&wgpu::Texture],
        bytes_per_texel: u32,
    ) -> Result<Vec<Vec<u8>>, HeadlessError> {
        let device = self.renderer.device();
        let mut encoder = encoder;
        let mut buffers = Vec::new();
        for t in textures {
            let (w, h) = (t.width(), t.height());
            let row =
                (w * bytes_per_texel).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT) * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
            let buffer = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("read back"),
                size: (row * h) as u64,
                usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
                mapped_at_creation: false,
            });
            encoder.copy_texture_to_buffer(
                t.as_image_copy(),
                wgpu::TexelCopyBufferInfo {
                    buffer: &buffer,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(row),
                        rows_per_image: Some(h),
                    },
                },
                t.size(),
            );
            buffers.push((buffer, row, w * bytes_per_texel, h));
        }
        self.renderer.queue().submit([encoder.finish()]);
        let mut out = Vec::new();
        for (buffer, row, used, h) in buffers {
            let slice = buffer.slice(..);
            slice.map_async(wgpu::MapMode::Read, |_| {});
            wait(device)?;
            let data =
                slice.get_mapped_range().map_err(|e| HeadlessError(format!("cannot map the read-back buffer: {e}")))?;
            let mut bytes = Vec::with_capacity((used * h) as usize);
            for r in 0..h as usize {
                bytes.extend_from_slice(&data[r * row as usize..r * row as usize + used as usize]);
            }
            drop(data);
            buffer.unmap();
            out.push(bytes);
        }
        Ok(out)
    }

    /// Renders one frame of `width x height` and returns its RGBA8 (sRGB) pixels, row 0 at the top.
    pub fn render(&mut self, input: &FrameInput<'_>, width: u32, height: u32) -> Result<Vec<u8>, HeadlessError> {
        self.renderer.update(input);
        let color = self.target(width, height, COLOR_FORMAT, "color");
        let mut encoder = self.renderer.device().create_command_encoder(&Default::default());
        self.renderer.draw(&mut encoder, &color.create_view(&Default::default()), (width, height));
        Ok(self.read_back(encoder, &[&color], 4)?.remove(0))
    }

    /// Frame times of `n` frames of `width x height` (offscreen, no readback): each one the per-frame CPU work,
    /// the surface pass and a wait until the GPU is done, as a presented frame costs.
    pub fn frame_times(
        &mut self,
        input: &FrameInput<'_>,
        width: u32,
        height: u32,
        n: usize,
    ) -> Result<Vec<std::time::Duration>, HeadlessError> {
        let color = self.target(width, height, COLOR_FORMAT, "color").create_view(&Default::default());
        let mut times = Vec::with_capacity(n);
        for _ in 0..n {
            let t0 = std::time::Instant::now();
            self.renderer.update(input);
            let mut encoder = self.renderer.device().create_command_encoder(&Default::default());
            self.renderer.draw(&mut encoder, &color, (width, height));
            self.renderer.queue().submit([encoder.finish()]);
            wait(self.renderer.device())?;
            times.push(t0.elapsed());
        }
        Ok(times)
    }

    /// Renders one frame and encodes it as PNG.
    pub fn render_png(&mut self, input: &FrameInput<'_>, width: u32, height: u32) -> Result<Vec<u8>, HeadlessError> {
        let rgba = self.render(input, width, height)?;
        encode_png(width, height, &rgba)
    }

    /// The posed positions and normals of every vertex at `input`, as the vertex shader computes them.
    pub fn capture(&mut self, input: &FrameInput<'_>) -> Result<(Vec<Vec3>, Vec<Vec3>), HeadlessError> {
        if !self.can_capture {
            return Err(HeadlessError(format!(
                "the adapter {} cannot render to {CAPTURE_FORMAT:?}, which the capture pass writes; use Vulkan \
                 (Mesa's lavapipe: apt-get install mesa-vulkan-drivers libvulkan1)",
                self.adapter_name
            )));
        }
        self.renderer.update(input);
        let n = self.renderer.mesh().map_or(0, |m| m.n_vertices());
        let size = capture_size(n as u32);
        let (w, h) = (size[0] as u32, size[1] as u32);
        let positions = self.target(w, h, CAPTURE_FORMAT, "captured positions");
        let normals = self.target(w, h, CAPTURE_FORMAT, "captured normals");
        let device = self.renderer.device();
        let mut encoder = device.create_command_encoder(&Default::default());
        self.renderer.draw_capture(
            &mut encoder,
            &positions.create_view(&Default::default()),
            &normals.create_view(&Default::default()),
        );
        let data = self.read_back(encoder, &[&positions, &normals], 16)?;
        let texels = |bytes: &[u8]| -> Vec<Vec3> {
            let floats: &[f32] = bytemuck::cast_slice(bytes);
            floats.chunks_exact(4).take(n).map(|c| Vec3::new(c[0], c[1], c[2])).collect()
        };
        Ok((texels(&data[0]), texels(&data[1])))
    }
}

/// Encodes RGBA8 pixels as PNG.
pub fn encode_png(width: u32, height: u32, rgba: &[u8]) -> Result<Vec<u8>, HeadlessError> {
    use image::ImageEncoder;
    let mut png = Vec::new();
    image::codecs::png::PngEncoder::new(&mut png)
        .write_image(rgba, width, height, image::ExtendedColorType::Rgba8)
        .map_err(|e| HeadlessError(format!("cannot encode the frame as PNG: {e}")))?;
    Ok(png)
}
