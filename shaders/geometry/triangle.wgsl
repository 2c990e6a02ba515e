#define_import_path caustic::geometry::triangle

// Moller-Trumbore. Returns (t, b1, b2) with t < 0 for a miss. `d` need not be
// unit length (shadow rays use the unnormalised segment and t_max = 1).
// `cull_back` misses the back face (the side away from the counter-clockwise
// normal), whose determinant is negative.
fn intersect_triangle(o: vec3f, d: vec3f, p0: vec3f, p1: vec3f, p2: vec3f, t_max: f32, cull_back: bool) -> vec3f {
    let e1 = p1 - p0;
    let e2 = p2 - p0;
    let pv = cross(d, e2);
    let det = dot(e1, pv);
    // Exact zero only: a relative epsilon here would break tiny scenes.
    if (det == 0.0 || (cull_back && det < 0.0)) {
        return vec3f(-1.0);
    }
    let inv_det = 1.0 / det;
    let tv = o - p0;
    let b1 = dot(tv, pv) * inv_det;
    if (b1 < 0.0 || b1 > 1.0) {
        return vec3f(-1.0);
    }
    let qv = cross(tv, e1);
    let b2 = dot(d, qv) * inv_det;
    if (b2 < 0.0 || b1 + b2 > 1.0) {
        return vec3f(-1.0);
    }
    let t = dot(e2, qv) * inv_det;
    if (t <= 0.0 || t >= t_max) {
        return vec3f(-1.0);
    }
    return vec3f(t, b1, b2);
}

// Unnormalised geometric normal; its direction is the front (emitting) side,
// given by counter-clockwise winding. Its length is twice the area.
fn triangle_edge_cross(p0: vec3f, p1: vec3f, p2: vec3f) -> vec3f {
    return cross(p1 - p0, p2 - p0);
}

fn triangle_point(p0: vec3f, p1: vec3f, p2: vec3f, b: vec2f) -> vec3f {
    return p0 * (1.0 - b.x - b.y) + p1 * b.x + p2 * b.y;
}

// Area-measure pdf of uniform area sampling.
fn triangle_pdf_area(p0: vec3f, p1: vec3f, p2: vec3f) -> f32 {
    return 2.0 / length(triangle_edge_cross(p0, p1, p2));
}
