//! gazeskin's shared crate: the model format and the math both server and client need.
//!
//! **Architecture invariant:** this crate does no IO, no async and no GPU work; it compiles to wasm32.
//!
//! - [`gaze`]: the generalized gaze vector g, action units, the expression table;
//! - [`fick`]: Fick rotations and Listing's law;
//! - [`camera`]: the modeling camera P;
//! - [`globe`]: the non-spherical globe;
//! - [`spline`]: the cubic B-spline lid margins;
//! - [`model`] and [`format`]: the subject model and its MessagePack document;
//! - [`eval`]: the CPU reference evaluator (reduced and full paths, aperture model);
//! - [`anim`]: animation drivers (blinks, saccades, pursuit, VOR, keyframes, tracker and ARKit recordings);
//! - [`lashes`]: eyelash cards grown on a target's lid margins, and the lash material's card coordinates;
//! - [`lid_lines`]: where the lid margins cross each globe at a pose (the eye material's lid shadow and tear line);
//! - [`pose`]: a target's 3D pose at g, the CPU reference of the vertex shader;
//! - [`texture`]: what the baked textures hold and how their texels map to physical values;
//! - [`saliency`]: Itti-Koch-Niebur saliency of frames, winner-take-all fixation targets, saliency metrics;
//! - [`synthetic`]: deterministic synthetic models for tests and benchmarks.

#![deny(missing_docs)]

pub mod anim;
pub mod camera;
pub mod error;
pub mod eval;
pub mod fick;
pub mod format;
pub mod gaze;
pub mod globe;
pub mod lashes;
pub mod lid_lines;
pub mod lift;
pub mod matrix;
pub mod model;
pub mod pose;
pub mod saliency;
pub mod spline;
pub mod synthetic;
pub mod target;
pub mod texture;

pub use camera::ModelingCamera;
pub use error::{FormatError, FormatErrorKind};
pub use eval::{BufferLenError, FullEvaluator, ReducedEvaluator};
pub use format::{MODEL_FORMAT_VERSION, MODEL_MAGIC, decode_model, encode_model};
pub use gaze::{ActionUnit, Expression, Eye, GAZE_LEN, Gaze};
pub use globe::GlobeShape;
pub use matrix::Matrix;
pub use model::{Lid, SubjectModel};
