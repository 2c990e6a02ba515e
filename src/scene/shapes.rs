//! Analytic shapes that loaders turn into meshes or spheres.

use super::Mesh;
use glam::{DMat4, DVec3};

/// The unit cube [-0.5, 0.5]^3, 12 triangles wound counter-clockwise seen
/// from outside.
pub fn unit_cube() -> Mesh {
    let corners: Vec<DVec3> = (0..8)
        .map(|i| {
            DVec3::new(
                if i & 1 != 0 { 0.5 } else { -0.5 },
                if i & 2 != 0 { 0.5 } else { -0.5 },
                if i & 4 != 0 { 0.5 } else { -0.5 },
            )
        })
        .collect();
    // Each face as a quad of corner indices, counter-clockwise from outside.
    const FACES: [[u32; 4]; 6] = [
        [0, 4, 6, 2], // -x
        [1, 3, 7, 5], // +x
        [0, 1, 5, 4], // -y
        [2, 6, 7, 3], // +y
        [0, 2, 3, 1], // -z
        [4, 5, 7, 6], // +z
    ];
    let triangles = FACES
        .iter()
        .flat_map(|f| [[f[0], f[1], f[2]], [f[0], f[2], f[3]]])
        .collect();
    Mesh {
        positions: corners,
        triangles,
        ..Default::default()
    }
}

/// The eight corners of the axis-aligned box from `lo` to `hi`.
pub fn box_corners(lo: DVec3, hi: DVec3) -> [DVec3; 8] {
    std::array::from_fn(|k| {
        DVec3::new(
            if k & 1 == 0 { lo.x } else { hi.x },
            if k & 2 == 0 { lo.y } else { hi.y },
            if k & 4 == 0 { lo.z } else { hi.z },
        )
    })
}

/// A parallelogram `corner + s*edge_u + t*edge_v`, s,t in [0,1]; its front side
/// faces `edge_u x edge_v`.
pub fn quad(corner: DVec3, edge_u: DVec3, edge_v: DVec3) -> Mesh {
    Mesh {
        positions: vec![
            corner,
            corner + edge_u,
            corner + edge_u + edge_v,
            corner + edge_v,
        ],
        normals: None,
        triangles: vec![[0, 1, 2], [0, 2, 3]],
        ..Default::default()
    }
}

/// Axis-aligned bounds of the unit sphere under an affine map: for each axis the
/// half-extent is the length of the corresponding row of the linear part.
pub fn sphere_bounds(object_to_world: &DMat4) -> (DVec3, DVec3) {
    let m = object_to_world;
    let center = m.w_axis.truncate();
    let row = |i: usize| DVec3::new(m.x_axis[i], m.y_axis[i], m.z_axis[i]).length();
    let half = DVec3::new(row(0), row(1), row(2));
    (center - half, center + half)
}

/// Transform from translation, rotation (degrees about x, y, z) and scale,
/// composed as T * Rx * Ry * Rz * S: the rotation about z applies first.
pub fn trs_degrees(translate: DVec3, rotate_degrees: DVec3, scale: DVec3) -> DMat4 {
    let r = rotate_degrees * (std::f64::consts::PI / 180.0);
    DMat4::from_translation(translate)
        * DMat4::from_rotation_x(r.x)
        * DMat4::from_rotation_y(r.y)
        * DMat4::from_rotation_z(r.z)
        * DMat4::from_scale(scale)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cube_faces_point_outwards_even_when_mirrored() {
        for m in [
            DMat4::IDENTITY,
            DMat4::from_scale(DVec3::new(-1.0, 2.0, 1.0)),
        ] {
            let mesh = unit_cube().transformed(&m);
            let center = m.transform_point3(DVec3::ZERO);
            for t in &mesh.triangles {
                let [a, b, c] = t.map(|i| mesh.positions[i as usize]);
                let n = (b - a).cross(c - a);
                assert!(n.dot((a + b + c) / 3.0 - center) > 0.0, "{m:?}");
            }
        }
    }

    #[test]
    fn sphere_bounds_of_scaled_rotated_sphere() {
        let m = trs_degrees(
            DVec3::new(1.0, 2.0, 3.0),
            DVec3::new(0.0, 0.0, 90.0),
            DVec3::new(2.0, 1.0, 1.0),
        );
        let (lo, hi) = sphere_bounds(&m);
        assert!((lo - DVec3::new(0.0, 0.0, 2.0)).length() < 1e-12, "{lo}");
        assert!((hi - DVec3::new(2.0, 4.0, 4.0)).length() < 1e-12, "{hi}");
    }
}
