#define_import_path caustic::geometry::offset

// Spawn-point offset of Wachter & Binder, "A Fast and Robust Method for Avoiding
// Self-Intersection" (Ray Tracing Gems ch. 6): move p along the geometric normal
// n (oriented towards the side the new ray leaves from) by a fixed number of
// ulps, so the offset scales with |p| instead of being a scene-dependent epsilon.
// Near the origin, where ulps vanish, a small absolute offset takes over.
const OFFSET_ORIGIN: f32 = 1.0 / 32.0;
const OFFSET_FLOAT_SCALE: f32 = 1.0 / 65536.0;
const OFFSET_INT_SCALE: f32 = 256.0;

fn offset_component(p: f32, n: f32) -> f32 {
    let of_i = i32(OFFSET_INT_SCALE * n);
    let p_i = bitcast<f32>(bitcast<i32>(p) + select(of_i, -of_i, p < 0.0));
    return select(p_i, p + OFFSET_FLOAT_SCALE * n, abs(p) < OFFSET_ORIGIN);
}

fn offset_ray_origin(p: vec3f, n: vec3f) -> vec3f {
    return vec3f(offset_component(p.x, n.x), offset_component(p.y, n.y), offset_component(p.z, n.z));
}
