//! gazeskin's client: downloads a target once, then animates and renders it offline with wgpu, natively and
//! in the browser (WebGPU where the browser has it, WebGL2 otherwise).
//!
//! - [`renderer`]: the one renderer (pipelines, uploads, per-frame uniforms, the surface and capture passes);
//! - [`passes`]: the surface pass's pipelines (lit surface, lashes; 1 or 4 samples) and render targets;
//! - [`sss`]: separable subsurface scattering of the skin's diffuse light, and the composite into the output;
//! - [`gpu`]: the vertex and uniform layouts shared with `shaders/skin.wgsl`;
//! - [`controls`]: the user's controls (fixation, closing, action units, head) turned into g;
//! - [`drive`]: the animation drivers (interactive, cut-scene, eye tracker, Live Link, saliency);
//! - [`roles`]: reading a roles render (which part each pixel shows; globe left visible, see-through pixels);
//! - [`assets`]: decoding the downloaded target document and its PNG maps;
//! - `headless` (native): offscreen frames and vertex readback on any adapter, lavapipe included;
//! - `sequence` (native): a driver rendered to a PNG sequence;
//! - `sheet` (native): the contact sheet of the standard poses and its roles figures;
//! - `web` (wasm32): the browser entry point driven by `static/app.js`.

#![deny(missing_docs)]

pub mod assets;
pub mod controls;
pub mod drive;
pub mod gpu;
#[cfg(not(target_arch = "wasm32"))]
pub mod headless;
pub mod passes;
pub mod renderer;
pub mod roles;
#[cfg(not(target_arch = "wasm32"))]
pub mod sequence;
#[cfg(not(target_arch = "wasm32"))]
pub mod sheet;
pub mod sss;
#[cfg(target_arch = "wasm32")]
pub mod web;
