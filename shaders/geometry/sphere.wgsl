#define_import_path caustic::geometry::sphere

#import caustic::math::INV_FOUR_PI

#import caustic::geometry::affine::{Affine, affine_point, affine_vector, affine_normal}

// A sphere is the unit sphere in object space, placed by an affine map, so
// ellipsoids from non-uniform scale come for free.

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
    return INV_FOUR_PI * det_inv / length(affine_normal(m, p_obj));
}
