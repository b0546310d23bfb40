//! gazeskin's server library: the capture studio (virtual actor), the capture-set format, model fitting and
//! PCA. The HTTP server (a later issue) calls into these; none of this knows HTTP.

#![deny(missing_docs)]

pub mod actor;
pub mod capture;
pub mod fit;
pub mod fsutil;
mod linalg;
pub mod tracking;
