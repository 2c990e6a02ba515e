//! A glTF camera node as caustic's camera.

use crate::scene::Camera;
use glam::DMat4;
use glam::DVec3;

/// The camera, and what it approximates (said when it is the one used).
pub(super) fn node_camera(
    cam: &gltf::Camera,
    name: &str,
    world: &DMat4,
) -> (Camera, Option<String>) {
    let (vfov, note) = match cam.projection() {
        gltf::camera::Projection::Perspective(p) => ((p.yfov() as f64).to_degrees(), None),
        gltf::camera::Projection::Orthographic(_) => (
            40.0,
            Some(format!(
                "camera `{name}` is orthographic: rendered as a 40 degree perspective camera"
            )),
        ),
    };
    // glTF cameras look down their local -Z with +Y up.
    let position = world.transform_point3(DVec3::ZERO);
    let forward = world.transform_vector3(-DVec3::Z).normalize();
    let up = world.transform_vector3(DVec3::Y).normalize();
    let camera = Camera {
        position,
        forward,
        up,
        vfov_degrees: vfov,
        aperture_radius: 0.0,
        focus_distance: 1.0,
    };
    (camera, note)
}
