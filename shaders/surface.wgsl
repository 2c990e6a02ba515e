#define_import_path caustic::surface

#import caustic::scene::{prim_geometry, prim_info, vertex_normals, PRIM_TRIANGLE, NO_VERTEX_NORMALS}
#import caustic::bvh::Hit
#import caustic::geometry::triangle::{triangle_edge_cross, triangle_point}
#import caustic::geometry::sphere::{Affine, affine_inverse_point, sphere_normal_unnormalized, sphere_object_point}

// Everything shading needs about a ray's hit.
struct SurfaceHit {
    p: vec3f,
    // Unit geometric normal, pointing to the front (emitting) side.
    ng: vec3f,
    // Unit shading normal (interpolated vertex normals, or ng).
    ns: vec3f,
    material: u32,
    // Object-space point of a sphere hit (for its light pdf).
    p_obj: vec3f,
}

fn surface_at(hit: Hit, o: vec3f, d: vec3f) -> SurfaceHit {
    let info = prim_info[hit.prim];
    let g0 = prim_geometry[3u * hit.prim];
    let g1 = prim_geometry[3u * hit.prim + 1u];
    let g2 = prim_geometry[3u * hit.prim + 2u];
    if (info.kind == PRIM_TRIANGLE) {
        // Barycentric interpolation is more accurate than o + t d far from o.
        let p = triangle_point(g0.xyz, g1.xyz, g2.xyz, hit.bary);
        let ng = normalize(triangle_edge_cross(g0.xyz, g1.xyz, g2.xyz));
        var ns = ng;
        if (info.normals != NO_VERTEX_NORMALS) {
            let n0 = vertex_normals[info.normals].xyz;
            let n1 = vertex_normals[info.normals + 1u].xyz;
            let n2 = vertex_normals[info.normals + 2u].xyz;
            let n = triangle_point(n0, n1, n2, hit.bary);
            if (dot(n, n) > 0.0) {
                ns = normalize(n);
            }
        }
        return SurfaceHit(p, ng, ns, info.material, vec3f(0.0));
    }
    let m = Affine(g0, g1, g2);
    let p_obj = sphere_object_point(o, d, m, hit.t);
    let n = normalize(sphere_normal_unnormalized(m, p_obj));
    return SurfaceHit(affine_inverse_point(m, p_obj), n, n, info.material, p_obj);
}
