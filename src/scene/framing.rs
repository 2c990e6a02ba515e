//! The camera of a scene whose file has none: a three-quarter view (from
//! 30 degrees above, 45 degrees round) of its bounds, from the octant that
//! sees the most of its surface (single-sided faces count only from their
//! front), at the distance that fits the bounds' corners to the image's
//! aspect. A flat model is never seen edge-on this way, whichever axis it
//! faces.

use super::shapes::box_corners;
use super::{Camera, Scene, Shape};
use glam::DVec3;

const VFOV_DEGREES: f64 = 40.0;
/// The share of the image the bounds may fill along their larger extent.
const FILL: f64 = 0.9;
/// Elevation of the view above the horizontal.
const ELEVATION_DEGREES: f64 = 30.0;

/// The three-quarter camera for `scene` rendered at `aspect` (width / height),
/// looking from `toward_camera` (`best_side`'s choice).
pub fn frame(scene: &Scene, toward_camera: DVec3, aspect: f64) -> Camera {
    let (lo, hi) = scene.bounds().unwrap_or((-DVec3::ONE, DVec3::ONE));
    fit(lo, hi, toward_camera, aspect)
}

/// The eight three-quarter directions (from the centre toward the camera),
/// the one glTF viewers show first (front right, above; +Z is glTF's front)
/// first, so it wins ties.
fn candidates() -> [DVec3; 8] {
    let (s, c) = ELEVATION_DEGREES.to_radians().sin_cos();
    let h = c * std::f64::consts::FRAC_1_SQRT_2;
    let mut out = [DVec3::ZERO; 8];
    let signs = [
        (1.0, 1.0, 1.0),
        (-1.0, 1.0, 1.0),
        (1.0, 1.0, -1.0),
        (-1.0, 1.0, -1.0),
        (1.0, -1.0, 1.0),
        (-1.0, -1.0, 1.0),
        (1.0, -1.0, -1.0),
        (-1.0, -1.0, -1.0),
    ];
    for (o, (x, y, z)) in out.iter_mut().zip(signs) {
        *o = DVec3::new(x * h, y * s, z * h);
    }
    out
}

/// The candidate direction (from the bounds' centre toward the camera) that
/// sees the most visible projected area: a walk over every triangle, done
/// once per scene.
pub fn best_side(scene: &Scene) -> DVec3 {
    let directions = candidates();
    let mut seen = [0.0f64; 8];
    for shape in &scene.shapes {
        let Shape::Mesh {
            mesh,
            object_to_world,
            material,
        } = shape
        else {
            // A sphere looks the same from every side.
            continue;
        };
        let double_sided = scene.materials[*material].double_sided;
        let mirrored = object_to_world.determinant() < 0.0;
        for t in &mesh.triangles {
            let p = t.map(|i| object_to_world.transform_point3(mesh.positions[i as usize]));
            // Twice the area along the front normal (counter-clockwise).
            let mut n = (p[1] - p[0]).cross(p[2] - p[0]);
            if mirrored {
                n = -n;
            }
            for (s, d) in seen.iter_mut().zip(&directions) {
                let facing = n.dot(*d);
                *s += if double_sided {
                    facing.abs()
                } else {
                    facing.max(0.0)
                };
            }
        }
    }
    let best = seen
        .iter()
        .enumerate()
        // Clearly more (not rounding) is needed to leave the preferred view.
        .fold(0, |best, (i, &s)| {
            if s > seen[best] * (1.0 + 1e-9) {
                i
            } else {
                best
            }
        });
    directions[best]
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
    use crate::scene::{Bsdf, Environment, Material, Mesh, SceneSettings};
    use glam::{DMat4, Vec3};

    /// A 2 x 1 quad facing +Z (counter-clockwise seen from +Z).
    fn quad() -> Mesh {
        Mesh {
            positions: vec![
                DVec3::new(-1.0, -0.5, 0.0),
                DVec3::new(1.0, -0.5, 0.0),
                DVec3::new(1.0, 0.5, 0.0),
                DVec3::new(-1.0, 0.5, 0.0),
            ],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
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
            shapes: vec![Shape::placed(quad(), placement, 0)],
            lights: Vec::new(),
            environment: Environment::None,
            textures: Vec::new(),
            warnings: Vec::new(),
            cameras: Vec::new(),
            auto_camera: None,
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

    /// A flat model facing each of the six axis directions, at three aspects:
    /// its bounds lie inside the frame and fill most of it, and a
    /// single-sided one is seen from its front.
    #[test]
    fn flat_models_are_framed_whole_from_their_front_for_any_orientation_and_aspect() {
        let facing = [
            DVec3::X,
            DVec3::NEG_X,
            DVec3::Y,
            DVec3::NEG_Y,
            DVec3::Z,
            DVec3::NEG_Z,
        ];
        for normal in facing {
            let rotation = glam::DQuat::from_rotation_arc(DVec3::Z, normal);
            let placement =
                DMat4::from_translation(DVec3::new(3.0, -2.0, 7.0)) * DMat4::from_quat(rotation);
            for aspect in [0.4, 1.0, 2.5] {
                for double_sided in [false, true] {
                    let mut scene = scene_of(placement, double_sided);
                    scene.auto_camera = Some(best_side(&scene));
                    scene.frame_for_aspect(aspect);
                    let c = &scene.camera;
                    let (lo, hi) = scene.bounds().unwrap();
                    let corners = project(c, aspect, lo, hi);
                    let what = format!("facing {normal}, aspect {aspect}");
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
                    let facing = toward_camera.dot(normal);
                    // Either side of a double-sided quad is its front.
                    let seen = if double_sided { facing.abs() } else { facing };
                    assert!(
                        seen > 0.3,
                        "{what}, double-sided {double_sided}: seen from behind or edge-on ({facing})"
                    );
                }
            }
        }
    }
}
