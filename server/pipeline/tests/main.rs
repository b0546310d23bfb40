//! The pipeline's integration tests: one binary, one module per area. They run the default character and real
//! meshes through the transfer, with no server.

mod character;
mod closure;
mod transfer;
mod wink;
