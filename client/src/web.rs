//! The browser entry point (wasm32): `App` owns the canvas surface and the renderer; `static/app.js`
//! downloads the model, the target and its textures once, hands the bytes over, and calls `frame` on every
//! animation frame. Nothing here touches the network, so the page keeps animating when the server is gone.

use gazeskin_shared::model::{ApertureModel, EyeGeometry};
use gazeskin_shared::texture::TextureInfo;
use gazeskin_shared::{ActionUnit, Expression, decode_model};
use glam::{Quat, Vec3};
use wasm_bindgen::prelude::*;

use crate::assets::decode_target_files;
use crate::controls::{self, Controls};
use crate::drive::Drive;
use crate::renderer::{FrameInput, Framing, Parts, Renderer, ScatterSettings, Shading, SurfaceFormats, View};
use crate::sss::SOFTWARE_SAMPLES;

fn js_err(e: impl std::fmt::Display) -> JsValue {
    JsValue::from_str(&e.to_string())
}

/// The interactive app on one canvas.
#[wasm_bindgen]
pub struct App {
    surface: wgpu::Surface<'static>,
    config: wgpu::SurfaceConfiguration,
    view_format: wgpu::TextureFormat,
    software: bool,
    renderer: Renderer,
    backend: String,
    adapter_name: String,
    controls: Controls,
    deformation: bool,
    aperture: Option<ApertureModel>,
    eyes: [EyeGeometry; 2],
    view: View,
    drive: Drive,
    /// Page time (ms) the current driver started at; `None` until the first frame after a change.
    drive_start_ms: Option<f64>,
    now_ms: f64,
    gaze: gazeskin_shared::Gaze,
}

#[wasm_bindgen]
impl App {
    /// Opens the canvas with WebGPU where the browser offers an adapter, else WebGL2; `backend` "webgl2"
    /// forces WebGL2.
    pub async fn create(canvas: web_sys::HtmlCanvasElement, backend: String) -> Result<App, JsValue> {
        let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
        let instance = if backend == "webgl2" {
            desc.backends = wgpu::Backends::GL;
            wgpu::Instance::new(desc)
        } else {
            desc.backends = wgpu::Backends::BROWSER_WEBGPU | wgpu::Backends::GL;
            wgpu::util::new_instance_with_webgpu_detection(desc).await
        };
        let (width, height) = (canvas.width().max(1), canvas.height().max(1));
        let surface = instance.create_surface(wgpu::SurfaceTarget::Canvas(canvas)).map_err(js_err)?;
        let adapter = instance
            .request_adapter(&wgpu::RequestAdapterOptions { compatible_surface: Some(&surface), ..Default::default() })
            .await
            .map_err(|e| js_err(format!("no WebGPU or WebGL2 adapter: {e}")))?;
        let info = adapter.get_info();
        let backend = format!("{:?}", info.backend);
        // Software adapters (SwiftShader, llvmpipe) draw 4x MSAA at a fraction of the frame rate: one sample
        // there, with the lashes dithered.
        let software = info.device_type == wgpu::DeviceType::Cpu
            || ["swiftshader", "llvmpipe", "lavapipe", "software"].iter().any(|s| info.name.to_lowercase().contains(s));
        let (device, queue) = adapter
            .request_device(&wgpu::DeviceDescriptor {
                label: Some("gazeskin"),
                required_limits: wgpu::Limits::downlevel_webgl2_defaults().using_resolution(adapter.limits()),
                ..Default::default()
            })
            .await
            .map_err(js_err)?;
        let caps = surface.get_capabilities(&adapter);
        let format = caps.formats.first().copied().ok_or_else(|| js_err("the canvas offers no format"))?;
        // WebGPU canvases come as Rgba8Unorm/Bgra8Unorm: render through an sRGB view, as WebGL2 and native do.
        let view_format = format.add_srgb_suffix();
        let config = wgpu::SurfaceConfiguration {
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            format,
            width,
            height,
            present_mode: wgpu::PresentMode::Fifo,
            desired_maximum_frame_latency: 2,
            alpha_mode: caps.alpha_modes.first().copied().unwrap_or(wgpu::CompositeAlphaMode::Auto),
            view_formats: if view_format != format { vec![view_format] } else { vec![] },
            color_space: wgpu::SurfaceColorSpace::Auto,
        };
        surface.configure(&device, &config);
        let mut renderer = Renderer::new(device, queue, view_format, SurfaceFormats::for_adapter(&adapter));
        if software {
            renderer.set_lit_samples(1);
            renderer.set_scatter(ScatterSettings {
                samples: SOFTWARE_SAMPLES,
                half_resolution: true,
                ..ScatterSettings::default()
            });
        }
        let eye = EyeGeometry {
            center_mm: [0.0; 3],
            globe: gazeskin_shared::globe::GlobeShape::ADULT,
            closed_plane_y_mm: 0.0,
        };
        Ok(App {
            surface,
            config,
            view_format,
            renderer,
            backend,
            adapter_name: format!("{}{}", info.name, if software { " (1 sample per pixel)" } else { "" }),
            software,
            controls: Controls::default(),
            deformation: true,
            aperture: None,
            eyes: [eye; 2],
            view: View::framed(Framing::Face, width as f32 / height as f32),
            drive: Drive::new([Vec3::new(32.0, 0.0, 0.0), Vec3::new(-32.0, 0.0, 0.0)], 1),
            drive_start_ms: None,
            now_ms: 0.0,
            gaze: gazeskin_shared::Gaze::ZERO,
        })
    }

    /// The graphics backend in use ("BrowserWebGpu" or "Gl").
    pub fn backend(&self) -> String {
        self.backend.clone()
    }

    /// True on a software adapter (SwiftShader, llvmpipe), which draws one sample per pixel, scatters at half
    /// size and, at the page's automatic quality, half the canvas's pixels.
    pub fn software(&self) -> bool {
        self.software
    }

    /// The adapter's name, and "(1 sample per pixel)" where it is a software adapter drawn without MSAA.
    pub fn adapter_name(&self) -> String {
        self.adapter_name.clone()
    }

    /// Loads a subject model, a target of it and the target's files: `infos_json` is the `textures` array of
    /// the target's description, `names` and `files` the downloaded PNG files (maps and albedo) by name.
    pub fn load(
        &mut self,
        subject_model: &[u8],
        target_model: &[u8],
        infos_json: &str,
        names: Vec<String>,
        files: js_sys::Array,
    ) -> Result<(), JsValue> {
        let subject = decode_model(subject_model).map_err(|e| js_err(format!("the subject model: {e}")))?;
        let infos: Vec<TextureInfo> =
            serde_json::from_str(infos_json).map_err(|e| js_err(format!("texture infos: {e}")))?;
        if names.len() != files.length() as usize {
            return Err(js_err("one name per file is needed"));
        }
        let files: Vec<(String, Vec<u8>)> =
            names.into_iter().zip(files.iter()).map(|(n, b)| (n, js_sys::Uint8Array::new(&b).to_vec())).collect();
        let scene = decode_target_files(target_model, &infos, &files).map_err(js_err)?;
        self.eyes = std::array::from_fn(|i| EyeGeometry {
            center_mm: scene.mesh.globe_centers_mm[i].to_array(),
            globe: scene.mesh.globe_shapes[i],
            closed_plane_y_mm: 0.0,
        });
        self.aperture = Some(subject.aperture);
        self.drive = Drive::new(scene.mesh.globe_centers_mm, 1);
        self.drive_start_ms = None;
        self.renderer.upload(scene);
        Ok(())
    }

    /// Number of vertices drawn (generated globes included).
    pub fn n_vertices(&self) -> u32 {
        self.renderer.mesh().map_or(0, |m| m.n_vertices() as u32)
    }

    /// Both eyes fixate the point (mm, world frame).
    pub fn set_fixation(&mut self, x: f32, y: f32, z: f32) {
        self.controls.fixation_mm = Vec3::new(x, y, z);
    }

    /// Fixate `distance_mm` away in the direction of Fick angles (degrees).
    pub fn set_gaze_angles(&mut self, horizontal_deg: f32, vertical_deg: f32, distance_mm: f32) {
        self.controls.fixation_mm =
            Controls::look_at_angles(horizontal_deg.to_radians(), vertical_deg.to_radians(), distance_mm);
    }

    /// The viewer's position (world frame, mm), for "look at the camera".
    pub fn camera_position(&self) -> Vec<f32> {
        self.view.camera_position_mm().to_array().to_vec()
    }

    /// Closing factors (1 open, 0 closed).
    pub fn set_closing(&mut self, left: f32, right: f32) {
        self.controls.closing = [left, right];
    }

    /// One action unit's strength by FACS number (1, 2, 4, 5, 43, 44); false for another number.
    pub fn set_au(&mut self, facs_number: u32, strength: f32) -> bool {
        match ActionUnit::try_from_facs_number(facs_number) {
            Some(au) => {
                self.controls.action_units[au.idx()] = strength;
                true
            }
            None => false,
        }
    }

    /// An expression preset by name with an intensity; an unknown name or "none" clears it.
    pub fn set_expression(&mut self, name: &str, intensity: f32) {
        self.controls.expression = Expression::try_from_name(name).map(|e| (e, intensity));
    }

    /// Head rotation (degrees): yaw about the vertical axis, then pitch.
    pub fn set_head(&mut self, yaw_deg: f32, pitch_deg: f32) {
        self.controls.head_rotation =
            Quat::from_rotation_y(yaw_deg.to_radians()) * Quat::from_rotation_x(-pitch_deg.to_radians());
    }

    /// Skin deformation on (the paper) or off (only the globes move).
    pub fn set_deformation(&mut self, on: bool) {
        self.deformation = on;
    }

    /// Eyelashes on or off.
    pub fn set_lashes(&mut self, on: bool) {
        self.renderer.set_parts(Parts { lashes: on, ..Parts::default() });
    }

    /// The pupil's diameter (mm, 2 to 8); anything outside (0, say) lets the scene's light set it.
    pub fn set_pupil_mm(&mut self, diameter_mm: f32) {
        self.renderer.set_pupil_mm((2.0..=8.0).contains(&diameter_mm).then_some(diameter_mm));
    }

    /// The camera's framing: "face" (the whole face, the first view) or "eyes" (the eye region close up).
    pub fn set_framing(&mut self, name: &str) {
        let (aspect, head) = (self.view.aspect, self.view.head_rotation);
        self.view = View::framed(if name == "eyes" { Framing::Eyes } else { Framing::Face }, aspect);
        self.view.head_rotation = head;
    }

    /// Subsurface scattering of the skin on or off.
    pub fn set_sss(&mut self, on: bool) {
        self.renderer.set_scatter(ScatterSettings { on, ..self.renderer.scatter() });
    }

    /// Wrinkles where the action units fold the skin on or off.
    pub fn set_wrinkles(&mut self, on: bool) {
        self.renderer.set_wrinkles(on);
    }

    /// "roles" draws flat colours per part (skin red, globes green, lashes blue), anything else lit frames.
    pub fn set_shading(&mut self, name: &str) {
        self.renderer.set_shading(if name == "roles" { Shading::Roles } else { Shading::Lit });
    }

    /// Resizes the drawing buffer.
    pub fn resize(&mut self, width: u32, height: u32) {
        let (width, height) = (width.max(1), height.max(1));
        self.config.width = width;
        self.config.height = height;
        self.surface.configure(self.renderer.device(), &self.config);
        self.view.aspect = width as f32 / height as f32;
    }

    /// Where the eyes are on the canvas (pixels from the top left: left x, left y, right x, right y), for the
    /// page's overlays and tests.
    pub fn eye_pixels(&self) -> Vec<f32> {
        let m = self.view.view_proj();
        let mut out = Vec::new();
        for e in &self.eyes {
            let clip = m * Vec3::from(e.center_mm).extend(1.0);
            let ndc = clip.truncate() / clip.w;
            out.push((ndc.x * 0.5 + 0.5) * self.config.width as f32);
            out.push((0.5 - ndc.y * 0.5) * self.config.height as f32);
        }
        out
    }

    /// Back to the interactive driver (pointer or controls).
    pub fn drive_interactive(&mut self) {
        self.drive.interactive();
        self.drive_start_ms = None;
    }

    /// Plays a keyframe document (JSON) as a cut-scene.
    pub fn drive_cutscene(&mut self, json: &str) -> Result<(), JsValue> {
        self.drive.cutscene(json).map_err(js_err)?;
        self.drive_start_ms = None;
        Ok(())
    }

    /// Plays an eye-tracker recording (CSV/TSV).
    pub fn drive_tracker(&mut self, text: &str) -> Result<(), JsValue> {
        self.drive.tracker(text).map_err(js_err)?;
        self.drive_start_ms = None;
        Ok(())
    }

    /// Plays a Live Link Face CSV recording.
    pub fn drive_live_link(&mut self, text: &str) -> Result<(), JsValue> {
        self.drive.live_link(text).map_err(js_err)?;
        self.drive_start_ms = None;
        Ok(())
    }

    /// Starts the saliency driver for frames of `width x height` (`video`: flicker and motion channels).
    pub fn drive_saliency(&mut self, width: u32, height: u32, video: bool) -> Result<(), JsValue> {
        self.drive.saliency(width, height, video).map_err(js_err)?;
        self.drive_start_ms = None;
        Ok(())
    }

    /// Feeds one RGBA8 frame of the video or image to the saliency driver.
    pub fn saliency_frame(&mut self, rgba: &[u8]) -> Result<(), JsValue> {
        let t = self.driver_time_s();
        self.drive.saliency_frame(rgba, t).map_err(js_err)
    }

    /// The saliency map as 8-bit grey, row-major; empty when the saliency driver is not active.
    pub fn saliency_map(&self) -> Vec<u8> {
        self.drive.saliency_map().map_or(Vec::new(), |(_, _, v)| v.iter().map(|x| (x * 255.0) as u8).collect())
    }

    /// Width and height of the saliency map; empty when inactive.
    pub fn saliency_map_size(&self) -> Vec<u32> {
        self.drive.saliency_map().map_or(Vec::new(), |(w, h, _)| vec![w as u32, h as u32])
    }

    /// The current saliency fixation (normalized image coordinates, x right, y down); empty when inactive.
    pub fn saliency_fixation(&self) -> Vec<f32> {
        self.drive.saliency_fixation().map_or(Vec::new(), |p| vec![p.x, p.y])
    }

    /// The eye-tracker gaze now, in the recording's screen pixels; empty when no recording plays.
    pub fn tracker_pixel(&self) -> Vec<f32> {
        self.drive.tracker_pixel(self.driver_time_s()).map_or(Vec::new(), |p| vec![p.x, p.y])
    }

    /// The cut-scene's curves for drawing, as JSON: `{"duration_s", "time_s", "curves": [{"name", "points":
    /// [[t, v], ...]}]}` (200 samples per curve); "null" when no cut-scene plays.
    pub fn cutscene_curves(&self) -> String {
        let Some(clip) = self.drive.clip() else { return "null".into() };
        let curves: Vec<(String, Vec<[f64; 2]>)> = clip
            .channels
            .iter()
            .map(|(channel, curve)| {
                let points = (0..=200)
                    .map(|i| {
                        let t = clip.duration_s * i as f64 / 200.0;
                        [t, curve.value_at(t) as f64]
                    })
                    .collect();
                (channel.name().to_string(), points)
            })
            .collect();
        curves_json(clip.duration_s, clip.clip_time_s(self.driver_time_s()), curves)
    }

    /// The Live Link take's eye and blink channels for drawing, in the form of [`App::cutscene_curves`]:
    /// each eye's horizontal and vertical gaze (degrees, Fick) and each eye's blink (1 - c, 0 open, 1
    /// shut), at most 400 points per curve (a blink keeps its peak); "null" when no Live Link take plays.
    pub fn live_link_curves(&self) -> String {
        let Some(rec) = self.drive.face_recording() else { return "null".into() };
        let stride = rec.frames.len().div_ceil(400).max(1);
        let windows = || rec.frames.chunks(stride);
        let angle = |eye: usize, axis: usize| -> Vec<[f64; 2]> {
            windows().map(|w| [w[0].t_s, w[0].fick_radians[eye][axis].to_degrees() as f64]).collect()
        };
        let blink = |eye: usize| -> Vec<[f64; 2]> {
            windows().map(|w| [w[0].t_s, w.iter().map(|f| 1.0 - f.closing[eye] as f64).fold(0.0, f64::max)]).collect()
        };
        let curves = vec![
            ("left eye horizontal".to_string(), angle(0, 0)),
            ("left eye vertical".to_string(), angle(0, 1)),
            ("right eye horizontal".to_string(), angle(1, 0)),
            ("right eye vertical".to_string(), angle(1, 1)),
            ("left blink".to_string(), blink(0)),
            ("right blink".to_string(), blink(1)),
        ];
        let duration_s = rec.duration_s();
        curves_json(duration_s, self.driver_time_s().rem_euclid(duration_s.max(1e-3)), curves)
    }

    /// The active driver's name.
    pub fn driver_name(&self) -> String {
        self.drive.name().to_string()
    }

    /// Seconds since the active driver started.
    pub fn driver_time_s(&self) -> f64 {
        self.drive_start_ms.map_or(0.0, |s| (self.now_ms - s) / 1000.0)
    }

    /// The gaze vector g of the last frame (16 values, radians and mm; the layout of `gazeskin_shared::gaze`).
    pub fn current_gaze(&self) -> Vec<f32> {
        self.gaze.0.to_vec()
    }

    /// Draws one frame at page time `now_ms`: the driver's g, `e = W g` on the CPU, the uniform upload, the
    /// surface pass, present.
    pub fn frame(&mut self, now_ms: f64) -> Result<(), JsValue> {
        let Some(aperture) = &self.aperture else { return Ok(()) };
        self.now_ms = now_ms;
        let start = *self.drive_start_ms.get_or_insert(now_ms);
        let (g, head) = self.drive.gaze((now_ms - start) / 1000.0, &self.controls, aperture);
        self.gaze = g;
        let driven_head = matches!(self.drive.name(), "cutscene" | "livelink" | "tracker");
        self.view.head_rotation =
            if driven_head { head * self.controls.head_rotation } else { self.controls.head_rotation };
        self.renderer.update(&FrameInput { gaze: &g, deformation: self.deformation, view: self.view });
        let frame = match self.surface.get_current_texture() {
            wgpu::CurrentSurfaceTexture::Success(f) | wgpu::CurrentSurfaceTexture::Suboptimal(f) => f,
            other => {
                self.surface.configure(self.renderer.device(), &self.config);
                return Err(js_err(format!("no surface texture this frame: {other:?}")));
            }
        };
        let view = frame
            .texture
            .create_view(&wgpu::TextureViewDescriptor { format: Some(self.view_format), ..Default::default() });
        let mut encoder = self.renderer.device().create_command_encoder(&Default::default());
        self.renderer.draw(&mut encoder, &view, (self.config.width, self.config.height));
        self.renderer.queue().submit([encoder.finish()]);
        self.renderer.queue().present(frame);
        Ok(())
    }
}

/// Curves for the page's overlay as JSON: `{"duration_s", "time_s", "curves": [{"name", "points": [[t, v],
/// ...]}]}`.
fn curves_json(duration_s: f64, time_s: f64, curves: Vec<(String, Vec<[f64; 2]>)>) -> String {
    let curves: Vec<serde_json::Value> =
        curves.into_iter().map(|(name, points)| serde_json::json!({ "name": name, "points": points })).collect();
    serde_json::json!({ "duration_s": duration_s, "time_s": time_s, "curves": curves }).to_string()
}

/// The action units [`App::set_au`] takes, as JSON: `[{"idx", "facs_number", "name", "label"}, ...]` (see
/// [`controls::action_units_json`]).
#[wasm_bindgen]
pub fn action_units_json() -> String {
    controls::action_units_json()
}

/// The expression presets [`App::set_expression`] takes, as JSON: `[{"name", "action_units"}, ...]` (see
/// [`controls::expressions_json`]).
#[wasm_bindgen]
pub fn expressions_json() -> String {
    controls::expressions_json()
}

/// Sets up panic messages on the console.
#[wasm_bindgen(start)]
pub fn start() {
    std::panic::set_hook(Box::new(|info| web_sys::console::error_1(&JsValue::from_str(&info.to_string()))));
}
