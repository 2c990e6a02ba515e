//! The parameters every kernel reads per pass (group 2): the camera, the
//! environment, the image, the pass's rows and samples, the path settings.

use super::camera::GpuCamera;
use super::environment::GpuEnvironment;
use bytemuck::{Pod, Zeroable};

/// `FrameParams` in shaders/integrator/frame.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
pub struct GpuFrameParams {
    pub camera: GpuCamera,
    pub environment: GpuEnvironment,
    pub width: u32,
    pub height: u32,
    pub band_start: u32,
    pub band_rows: u32,
    pub sample_offset: u32,
    pub samples_per_pass: u32,
    pub seed: u32,
    pub max_depth: u32,
    pub light_count: u32,
    pub rr_start: u32,
    /// Adaptive sampling (shader def ADAPTIVE): the passes render pixels
    /// `active_pixels[band_start * width ..]` of the active-pixel list
    /// (group 2, binding 1), this many in all.
    pub active_pixels: u32,
    /// Under adaptive sampling, the megakernel's invocations per pixel
    /// (`Integrator::sample_lanes`).
    pub sample_lanes: u32,
}
