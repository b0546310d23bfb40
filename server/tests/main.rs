//! The server crate's integration tests: one binary, one module per area. They run the real `gazeskin`
//! binary or the real server on an ephemeral loopback port and talk HTTP to it.

mod cli;
mod crash;
mod default_head;
mod hardening;
mod http;
mod readme;
mod s3;
mod support;
