//! The camera of a glTF file that has none: glTF's front (+Z) seen from
//! slightly above, as glTF viewers open a model (model-viewer's default orbit
//! is 75 degrees from the zenith), at the distance that fits the bounds'
//! corners to the image's aspect.

use super::shapes::box_corners;
use super::{Camera, Scene};
use glam::DVec3;

const VFOV_DEGREES: f64 = 40.0;
/// The share of the image the bounds may fill along their larger extent.
const FILL: f64 = 0.9;
/// Elevation of the view above the horizontal.
const ELEVATION_DEGREES: f64 = 15.0;

/// The camera for `scene` rendered at `aspect` (width / height), looking
/// from `toward_camera` (`front`).
pub fn frame(scene: &Scene, toward_camera: DVec3, aspect: f64) -> Camera {
    let (lo, hi) = scene.bounds().unwrap_or((-DVec3::ONE, DVec3::ONE));
    fit(lo, hi, toward_camera, aspect)
}

/// The direction from the model toward the camera: +Z, raised by the
/// elevation.
pub fn front() -> DVec3 {
    let (s, c) = ELEVATION_DEGREES.to_radians().sin_cos();
    DVec3::new(0.0, s, c)
}

/// The camera looking along -`toward_camera` at the bounds' centre, as near
/// as it can be with every corner inside the frame.
fn fit(lo: DVec3, hi: DVec3, toward_camera: DVec3, aspect: f64) -> Camera {
    let center = (lo + hi) * 0.5;
    let forward = -toward_camera;
    let right = forward.cross(DVec3::Y).normalize();
    let up = right.cross(forward);
    let tan_v = (VFOV_DEGREES.to_radians() * 0.5).tan() * FILL;
    let tan_h = tan_v * aspect;
    let size = (hi - lo).length().max(1e-6);
    let mut distance: f64 = 0.0;
    for corner in box_corners(lo, hi) {
        let corner = corner - center;
        // The camera at centre + toward_camera * D sees the corner at depth
        // D - (corner . toward_camera).
        let along = corner.dot(toward_camera);
        distance = distance
            .max(along + corner.dot(right).abs() / tan_h)
            .max(along + corner.dot(up).abs() / tan_v)
            .max(along + 1e-3 * size);
    }
    let mut camera = Camera::look_at(
        center + toward_camera * distance,
        center,
        DVec3::Y,
        VFOV_DEGREES,
    );
    camera.focus_distance = distance;
    camera
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::{Bsdf, Environment, Material, Mesh, SceneSettings, Shape};
    use glam::{DMat4, Vec3};

    /// Two triangles spanning the unit cube's corners (the bounds are
    /// what framing reads).
    fn unit_box() -> Mesh {
        Mesh {
            positions: box_corners(DVec3::splat(-0.5), DVec3::splat(0.5)).to_vec(),
            triangles: vec![[0, 1, 2], [5, 6, 7]],
            ..Mesh::default()
        }
    }

    fn scene_of(placement: DMat4, double_sided: bool) -> Scene {
        Scene {
            camera: Camera::look_at(DVec3::Z, DVec3::ZERO, DVec3::Y, 40.0),
            settings: SceneSettings::default(),
            materials: vec![Material {
                double_sided,
                ..Material::new("m", Bsdf::Diffuse { albedo: Vec3::ONE }, Vec3::ZERO)
            }],
            shapes: vec![Shape::placed(unit_box(), placement, 0)],
            lights: Vec::new(),
            environment: Environment::None,
            textures: Vec::new(),
            warnings: Vec::new(),
            cameras: Vec::new(),
            auto_camera: None,
            lighting: Default::default(),
            variants: Vec::new(),
        }
    }

    /// The bounds' corners in normalized image coordinates ([-1, 1] is the
    /// frame) and their depths.
    fn project(c: &Camera, aspect: f64, lo: DVec3, hi: DVec3) -> Vec<(f64, f64, f64)> {
        let f = c.forward.normalize();
        let right = f.cross(c.up).normalize();
        let up = right.cross(f);
        let tan_v = (c.vfov_degrees.to_radians() * 0.5).tan();
        box_corners(lo, hi)
            .iter()
            .map(|corner| {
                let p = *corner - c.position;
                let z = p.dot(f);
                (
                    p.dot(right) / (z * tan_v * aspect),
                    p.dot(up) / (z * tan_v),
                    z,
                )
            })
            .collect()
    }

    /// A model anywhere, of any proportions, at three aspects: its bounds
    /// lie inside the frame and fill most of it, seen from the front (+Z)
    /// and slightly above, upright.
    #[test]
    fn models_are_framed_whole_from_the_front_and_above_at_any_aspect() {
        let shapes = [
            DVec3::new(2.0, 1.0, 0.01),
            DVec3::new(1.0, 1.0, 1.0),
            DVec3::new(0.01, 3.0, 1.0),
            DVec3::new(5.0, 0.2, 5.0),
        ];
        for size in shapes {
            let placement =
                DMat4::from_translation(DVec3::new(3.0, -2.0, 7.0)) * DMat4::from_scale(size);
            for aspect in [0.4, 1.0, 2.5] {
                let mut scene = scene_of(placement, true);
                scene.auto_camera = Some(front());
                scene.frame_for_aspect(aspect);
                let c = &scene.camera;
                let (lo, hi) = scene.bounds().unwrap();
                let corners = project(c, aspect, lo, hi);
                let what = format!("size {size}, aspect {aspect}");
                assert!(
                    corners.iter().all(|&(x, y, z)| z > 0.0
                        && x.abs() <= 1.0 + 1e-9
                        && y.abs() <= 1.0 + 1e-9),
                    "{what}: {corners:?}"
                );
                let reach = corners
                    .iter()
                    .map(|&(x, y, _)| x.abs().max(y.abs()))
                    .fold(0.0, f64::max);
                assert!(
                    reach > 0.8,
                    "{what}: the bounds fill only {reach} of the frame"
                );
                let toward_camera = (c.position - (lo + hi) * 0.5).normalize();
                assert!(
                    toward_camera.z > 0.9,
                    "{what}: not from the front: {toward_camera}"
                );
                assert!(
                    toward_camera.y > 0.1 && toward_camera.y < 0.5,
                    "{what}: not from slightly above: {toward_camera}"
                );
                assert!(c.up.y > 0.9, "{what}: not upright: {:?}", c.up);
            }
        }
    }
}
