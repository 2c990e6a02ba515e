//! caustic: a GPU path tracer on wgpu. The library holds everything; the
//! `caustic` binary is a thin CLI over it. Data flows
//! scene (load) -> gpu::layout (rebase, BVH) -> gpu::scene (buffers) ->
//! integrator (passes) -> film (accumulation) -> output (PNG/EXR);
//! docs/ARCHITECTURE.md walks through it.

pub mod bench;
pub mod bvh;
pub mod denoise;
pub mod film;
pub mod gpu;
pub mod integrator;
pub mod metrics;
pub mod output;
pub mod render;
pub mod scene;
pub mod server;
