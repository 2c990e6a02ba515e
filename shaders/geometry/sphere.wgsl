#define_import_path caustic::geometry::sphere

#import caustic::math::INV_FOUR_PI

// A sphere is the unit sphere in object space, placed by an affine map. The GPU
// stores the world-to-object map as three rows (r.xyz = linear part, r.w =
// translation), so ellipsoids from non-uniform scale come for free.
struct Affine {
    row_x: vec4f,
    row_y: vec4f,
    row_z: vec4f,
}

fn affine_point(m: Affine, p: vec3f) -> vec3f {
    return vec3f(dot(m.row_x.xyz, p) + m.row_x.w, dot(m.row_y.xyz, p) + m.row_y.w, dot(m.row_z.xyz, p) + m.row_z.w);
}

fn affine_vector(m: Affine, v: vec3f) -> vec3f {
    return vec3f(dot(m.row_x.xyz, v), dot(m.row_y.xyz, v), dot(m.row_z.xyz, v));
}

// Inverse of the world-to-object map applied to a point: object -> world.
fn affine_inverse_point(m: Affine, p_obj: vec3f) -> vec3f {
    let a = m.row_x.xyz;
    let b = m.row_y.xyz;
    let c = m.row_z.xyz;
    let bc = cross(b, c);
    let det = dot(a, bc);
    let q = p_obj - vec3f(m.row_x.w, m.row_y.w, m.row_z.w);
    return (bc * q.x + cross(c, a) * q.y + cross(a, b) * q.z) / det;
}

// World-space normal (unnormalised) at object point p_obj: the inverse
// transpose of object->world is the transpose of world->object.
fn sphere_normal_unnormalized(m: Affine, p_obj: vec3f) -> vec3f {
    return m.row_x.xyz * p_obj.x + m.row_y.xyz * p_obj.y + m.row_z.xyz * p_obj.z;
}

// Returns t of the nearest hit in (0, t_max), or -1. The discriminant is
// computed from the closest-approach vector (Haines et al., Ray Tracing Gems
// ch. 7) which keeps precision for rays far from the sphere.
fn intersect_sphere(o: vec3f, d: vec3f, m: Affine, t_max: f32) -> f32 {
    let oo = affine_point(m, o);
    let dd = affine_vector(m, d);
    let a = dot(dd, dd);
    let b = dot(oo, dd);
    let c = dot(oo, oo) - 1.0;
    let l = oo - (b / a) * dd;
    let disc = a * (1.0 - dot(l, l));
    if (disc < 0.0) {
        return -1.0;
    }
    let q = -b - select(-1.0, 1.0, b >= 0.0) * sqrt(disc);
    var t0 = c / q;
    var t1 = q / a;
    if (t0 > t1) {
        let tmp = t0;
        t0 = t1;
        t1 = tmp;
    }
    if (t0 > 0.0 && t0 < t_max) {
        return t0;
    }
    if (t1 > 0.0 && t1 < t_max) {
        return t1;
    }
    return -1.0;
}

// The hit point re-projected onto the surface in object space, which removes
// the error of o + t d that grows with t.
fn sphere_object_point(o: vec3f, d: vec3f, m: Affine, t: f32) -> vec3f {
    return normalize(affine_point(m, o) + t * affine_vector(m, d));
}

// Area-measure pdf, in world space, of sampling the object-space sphere
// uniformly: 1 / (4 pi) divided by the area scale |det M| |M^-T n| (Nanson).
fn sphere_pdf_area(m: Affine, p_obj: vec3f) -> f32 {
    let det_inv = abs(dot(m.row_x.xyz, cross(m.row_y.xyz, m.row_z.xyz)));
    return INV_FOUR_PI * det_inv / length(sphere_normal_unnormalized(m, p_obj));
}
