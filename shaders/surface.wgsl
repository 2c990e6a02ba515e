#define_import_path caustic::surface

#import caustic::scene::{prim_geometry, prim_info, prim_affine, PRIM_TRIANGLE, PRIM_KIND_MASK, NO_INSTANCE}
#import caustic::geometry::vertex::vertex_data
#import caustic::bvh::Hit
#import caustic::geometry::triangle::{triangle_edge_cross, triangle_point}
#import caustic::geometry::affine::{Affine, affine_point, affine_vector, affine_inverse_point, affine_inverse_vector, affine_normal}
#import caustic::geometry::sphere::sphere_object_point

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
    uv_main: vec2f,
    uv_second: vec2f,
    // COLOR_0 (white without).
    color: vec4f,
    // Position derivatives along TEXCOORD_0's u and v (zero without UVs).
    dpdu: vec3f,
    dpdv: vec3f,
    // The vertices' tangent (xyz, zero without) and handedness (w).
    tangent: vec4f,
}

// The material of the hit: an instance's own, else its primitive's.
fn hit_material(hit: Hit) -> u32 {
    return prim_info[select(hit.prim, hit.instance, hit.instance != NO_INSTANCE)].material;
}

fn surface_at(hit: Hit, o: vec3f, d: vec3f) -> SurfaceHit {
#ifndef INSTANCES
    return primitive_surface(hit, o, d);
#else
    if (hit.instance == NO_INSTANCE) {
        return primitive_surface(hit, o, d);
    }
    // Found in the instance's object space; brought back to the world.
    let m = prim_affine(hit.instance);
    var s = primitive_surface(hit, affine_point(m, o), affine_vector(m, d));
    s.p = affine_inverse_point(m, s.p);
    s.ng = normalize(affine_normal(m, s.ng));
    s.ns = normalize(affine_normal(m, s.ns));
    s.dpdu = affine_inverse_vector(m, s.dpdu);
    s.dpdv = affine_inverse_vector(m, s.dpdv);
    // A mirroring map flips the bitangent that cross(n, t) rebuilds.
    let mirrored = dot(m.row_x.xyz, cross(m.row_y.xyz, m.row_z.xyz)) < 0.0;
    s.tangent = vec4f(affine_inverse_vector(m, s.tangent.xyz), s.tangent.w * select(1.0, -1.0, mirrored));
    s.material = prim_info[hit.instance].material;
    return s;
#endif
}

// The surface of a hit on the primitive, in the primitive's own frame.
fn primitive_surface(hit: Hit, o: vec3f, d: vec3f) -> SurfaceHit {
    let info = prim_info[hit.prim];
    let g0 = prim_geometry[3u * hit.prim];
    let g1 = prim_geometry[3u * hit.prim + 1u];
    let g2 = prim_geometry[3u * hit.prim + 2u];
    if ((info.kind & PRIM_KIND_MASK) == PRIM_TRIANGLE) {
        // Barycentric interpolation is more accurate than o + t d far from o.
        let p = triangle_point(g0.xyz, g1.xyz, g2.xyz, hit.bary);
        let ng = normalize(triangle_edge_cross(g0.xyz, g1.xyz, g2.xyz));
        let v = vertex_data(hit.prim, hit.bary);
        var ns = ng;
        if (dot(v.n, v.n) > 0.0) {
            ns = normalize(v.n);
        }
        // dp/du and dp/dv from the triangle's edges in position and UV.
        let e1 = g1.xyz - g0.xyz;
        let e2 = g2.xyz - g0.xyz;
        let d1 = v.uv_b - v.uv_a;
        let d2 = v.uv_c - v.uv_a;
        let det = d1.x * d2.y - d1.y * d2.x;
        var dpdu = vec3f(0.0);
        var dpdv = vec3f(0.0);
        if (abs(det) > 1e-20) {
            dpdu = (e1 * d2.y - e2 * d1.y) / det;
            dpdv = (e2 * d1.x - e1 * d2.x) / det;
        }
        return SurfaceHit(p, ng, ns, info.material, vec3f(0.0), v.uv_main, v.uv_second, v.color, dpdu, dpdv, v.tangent);
    }
    let m = Affine(g0, g1, g2);
    let p_obj = sphere_object_point(o, d, m, hit.t);
    let n = normalize(affine_normal(m, p_obj));
    return SurfaceHit(affine_inverse_point(m, p_obj), n, n, info.material, p_obj, vec2f(0.0), vec2f(0.0), vec4f(1.0), vec3f(0.0), vec3f(0.0), vec4f(0.0));
}
