//! gazeskin's model pipeline, with no HTTP: the capture studio (virtual actor), the capture-set format and
//! tracking, model fitting and PCA, texture baking, mesh import, non-rigid ICP, target transfer and the
//! default character. The server runs these as jobs; nothing here knows a request, a socket or a runtime.

#![deny(missing_docs)]

pub mod bake;
pub mod capture;
pub mod character;
pub mod fit;
pub mod geometry;
pub mod mesh;
pub mod nicp;
pub mod progress;
pub mod transfer;
