#define_import_path caustic::bsdf::mirror

fn reflect_about(wo: vec3f, n: vec3f) -> vec3f {
    return 2.0 * dot(wo, n) * n - wo;
}

// Schlick's approximation for a conductor-like mirror with reflectance F0.
fn fresnel_schlick(f0: vec3f, cos_i: f32) -> vec3f {
    let m = clamp(1.0 - cos_i, 0.0, 1.0);
    let m2 = m * m;
    return f0 + (vec3f(1.0) - f0) * (m2 * m2 * m);
}
