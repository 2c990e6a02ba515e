#define_import_path caustic::bsdf::mirror

#import caustic::math::F32_MAX
#import caustic::bsdf::sample::BsdfSample

// Perfect mirrors: a single delta lobe, so their eval and pdf are zero for
// every pair of directions (bsdf_eval returns zero for them) and sampling
// is all there is. `n` is the shading normal on the side of wo.

fn reflect_about(wo: vec3f, n: vec3f) -> vec3f {
    return 2.0 * dot(wo, n) * n - wo;
}

// Schlick's approximation for a conductor-like mirror with reflectance F0.
fn fresnel_schlick(f0: vec3f, cos_i: f32) -> vec3f {
    let m = clamp(1.0 - cos_i, 0.0, 1.0);
    let m2 = m * m;
    return f0 + (vec3f(1.0) - f0) * (m2 * m2 * m);
}

// A mirror of constant reflectance `tint` (MAT_MIRROR).
fn mirror_sample(tint: vec3f, wo: vec3f, n: vec3f) -> BsdfSample {
    return BsdfSample(reflect_about(wo, n), tint, F32_MAX, 1.0);
}

// A mirror whose reflectance rises from F0 to 1 at grazing angles
// (MAT_MIRROR_SCHLICK).
fn mirror_schlick_sample(f0: vec3f, wo: vec3f, n: vec3f) -> BsdfSample {
    return BsdfSample(reflect_about(wo, n), fresnel_schlick(f0, dot(wo, n)), F32_MAX, 1.0);
}
