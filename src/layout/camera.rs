//! The camera as the shaders read it, in the frame rebased to its position.

use crate::scene::Camera;
use bytemuck::{Pod, Zeroable};
use glam::DVec3;

/// `Camera` in shaders/camera.wgsl.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, Default)]
pub struct GpuCamera {
    pub origin: [f32; 3],
    pub lens_radius: f32,
    pub right: [f32; 3],
    pub focus_distance: f32,
    pub up: [f32; 3],
    pub _pad0: f32,
    pub forward: [f32; 3],
    pub _pad1: f32,
}

impl GpuCamera {
    /// The camera for an image of the given aspect ratio (width / height), in
    /// the rebased frame where the camera sits at `origin`.
    pub fn new(camera: &Camera, origin: DVec3, aspect: f64) -> Self {
        let f = camera.forward.normalize();
        let right = f.cross(camera.up).normalize();
        let up = right.cross(f);
        let tan_half = (camera.vfov_degrees.to_radians() * 0.5).tan();
        let v = |d: DVec3| d.as_vec3().to_array();
        GpuCamera {
            origin: v(camera.position - origin),
            lens_radius: camera.aperture_radius as f32,
            right: v(right * tan_half * aspect),
            focus_distance: camera.focus_distance as f32,
            up: v(up * tan_half),
            _pad0: 0.0,
            forward: v(f),
            _pad1: 0.0,
        }
    }
}
