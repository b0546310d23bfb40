//! gazeskin's server library: durable storage (`store`), the job manager and the jobs it runs (`jobs`:
//! subject builds and target transfers, on top of `gazeskin_pipeline`), and the HTTP server (`http`, the
//! only module that knows HTTP).

#![deny(missing_docs)]

pub mod http;
pub mod jobs;
pub mod store;
