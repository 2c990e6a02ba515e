//! caustic: a GPU path tracer on wgpu. The library holds everything; the
//! `caustic` binary is a thin CLI over it. Data flows
//! scene (load) -> layout (rebase, BVH) -> gpu::scene (buffers) ->
//! integrator (passes) -> film (accumulation) -> output (PNG/EXR);
//! docs/ARCHITECTURE.md walks through it.

pub mod bench;
pub mod bvh;
pub mod client;
pub mod cluster;
pub mod denoise;
pub mod film;
pub mod fuzzing;
pub mod gpu;
pub mod integrator;
pub mod layout;
pub mod metrics;
pub mod mitsuba;
pub mod output;
pub mod render;
pub mod scene;
pub mod server;
pub mod suggest;

/// The message of a caught panic (`std::panic::catch_unwind`'s payload):
/// the text of `panic!` with or without format arguments.
pub fn panic_message(payload: &(dyn std::any::Any + Send)) -> &str {
    payload
        .downcast_ref::<String>()
        .map(String::as_str)
        .or_else(|| payload.downcast_ref::<&str>().copied())
        .unwrap_or("no message")
}
