//! Everything that talks to wgpu: the device, shader composition, the scene's
//! GPU buffers and the test kernels.

pub mod bindings;
pub mod context;
pub mod probe;
pub mod profiler;
pub mod readback;
#[cfg(test)]
pub mod reflect;
pub mod scene;
pub mod shaders;

pub use context::{AdapterChoice, GpuContext};
