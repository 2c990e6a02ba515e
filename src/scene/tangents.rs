//! Tangents for normal maps where the file gives none: MikkTSpace, the
//! convention glTF normal maps are baked in (bevy_mikktspace, a Rust port of
//! Mikkelsen's reference code).

use super::Mesh;
use glam::{DVec3, Vec2, Vec4};
use std::collections::HashMap;

struct Corners<'a> {
    mesh: &'a Mesh,
    uvs: &'a [Vec2],
    normals: &'a [DVec3],
    /// One tangent per triangle corner.
    out: Vec<Vec4>,
}

impl bevy_mikktspace::Geometry for Corners<'_> {
    fn num_faces(&self) -> usize {
        self.mesh.triangles.len()
    }

    fn num_vertices_of_face(&self, _face: usize) -> usize {
        3
    }

    fn position(&self, face: usize, vert: usize) -> [f32; 3] {
        let i = self.mesh.triangles[face][vert] as usize;
        self.mesh.positions[i].as_vec3().to_array()
    }

    fn normal(&self, face: usize, vert: usize) -> [f32; 3] {
        let i = self.mesh.triangles[face][vert] as usize;
        self.normals[i].as_vec3().to_array()
    }

    fn tex_coord(&self, face: usize, vert: usize) -> [f32; 2] {
        let i = self.mesh.triangles[face][vert] as usize;
        self.uvs[i].to_array()
    }

    fn set_tangent(
        &mut self,
        tangent_space: Option<bevy_mikktspace::TangentSpace>,
        face: usize,
        vert: usize,
    ) {
        if let Some(t) = tangent_space {
            // MikkTSpace's bitangent follows increasing v, which runs down a
            // glTF image, while the map's green points up it: the sign flips
            // (three.js negates it for glTF the same way).
            let [x, y, z, w] = t.tangent_encoded();
            self.out[3 * face + vert] = Vec4::new(x, y, z, -w);
        }
    }
}

/// Gives `mesh` MikkTSpace tangents from its normals and UV set `uv_set`
/// (the normal map's). A vertex whose corners get different tangents is
/// split, one copy per tangent. Meshes without normals or those UVs keep
/// none (shading then takes the triangle's UV gradients).
pub fn generate(mesh: &mut Mesh, uv_set: usize) {
    let (Some(normals), Some(uvs)) = (&mesh.normals, &mesh.uvs[uv_set]) else {
        return;
    };
    let mut corners = Corners {
        mesh,
        uvs,
        normals,
        out: vec![Vec4::ZERO; 3 * mesh.triangles.len()],
    };
    // The error type has no variants: generation cannot fail.
    let _ = bevy_mikktspace::generate_tangents(&mut corners);
    let per_corner = corners.out;
    let mut split: HashMap<(u32, [u32; 4]), u32> = HashMap::new();
    let mut order: Vec<(u32, Vec4)> = Vec::new();
    let mut triangles = mesh.triangles.clone();
    for (corner, index) in triangles.iter_mut().flatten().enumerate() {
        let t = per_corner[corner];
        let key = (*index, t.to_array().map(f32::to_bits));
        *index = *split.entry(key).or_insert_with(|| {
            order.push((*index, t));
            order.len() as u32 - 1
        });
    }
    let sources: Vec<u32> = order.iter().map(|&(i, _)| i).collect();
    mesh.positions = pick(&sources, &mesh.positions);
    mesh.normals = mesh.normals.as_deref().map(|n| pick(&sources, n));
    mesh.uvs = mesh.uvs.clone().map(|uv| uv.map(|uv| pick(&sources, &uv)));
    mesh.colors = mesh.colors.as_deref().map(|c| pick(&sources, c));
    mesh.tangents = Some(order.iter().map(|&(_, t)| t).collect());
    mesh.triangles = triangles;
}

/// `from` re-indexed: element i of the result is `from[sources[i]]`.
fn pick<T: Copy>(sources: &[u32], from: &[T]) -> Vec<T> {
    sources.iter().map(|&i| from[i as usize]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two triangles (0, 1, 2) and (0, 2, 3) in the xy plane, facing +z,
    /// with the given positions (x, y) and TEXCOORD_0.
    fn two_triangles(xy: [[f64; 2]; 4], uv: [[f32; 2]; 4]) -> Mesh {
        Mesh {
            positions: xy.iter().map(|p| DVec3::new(p[0], p[1], 0.0)).collect(),
            normals: Some(vec![DVec3::Z; 4]),
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            uvs: [Some(uv.iter().map(|&t| Vec2::from(t)).collect()), None],
            ..Default::default()
        }
    }

    /// A unit quad in the xy plane with u along +x and v along -y (glTF's v
    /// runs down the image): the tangent is +x, and the bitangent
    /// cross(n, t) * w, the normal map's green, must point up the image:
    /// along decreasing v, +y.
    #[test]
    fn a_flat_quad_gets_its_u_direction_and_handedness() {
        let mut mesh = two_triangles(
            [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]],
            [[0.0, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]],
        );
        generate(&mut mesh, 0);
        let tangents = mesh.tangents.as_ref().unwrap();
        assert_eq!(mesh.positions.len(), 4, "one tangent per vertex: no split");
        for t in tangents {
            assert!((t.truncate() - glam::Vec3::X).length() < 1e-5, "{t}");
            let bitangent = glam::Vec3::Z.cross(t.truncate()) * t.w;
            assert!((bitangent - glam::Vec3::Y).length() < 1e-5, "{bitangent}");
        }
    }

    #[test]
    fn a_uv_seam_splits_the_vertex_it_runs_through() {
        // Two triangles sharing an edge, the second's u mirrored: their
        // tangents point opposite ways, so the shared vertices split.
        let mut mesh = two_triangles(
            [[0.0, 0.0], [1.0, 0.0], [0.0, 1.0], [-1.0, 0.0]],
            [[0.0, 1.0], [1.0, 1.0], [0.0, 0.0], [1.0, 1.0]],
        );
        generate(&mut mesh, 0);
        assert_eq!(mesh.positions.len(), 6, "vertices 0 and 2 split");
        let tangents = mesh.tangents.as_ref().unwrap();
        for (tri, want) in mesh.triangles.iter().zip([1.0f32, -1.0]) {
            for &i in tri {
                let t = tangents[i as usize];
                assert!((t.x - want).abs() < 1e-4, "{t} in {tri:?}");
            }
        }
    }
}
