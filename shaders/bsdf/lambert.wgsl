#define_import_path caustic::bsdf::lambert

#import caustic::math::{INV_PI, Frame, frame_from_normal, frame_to_world}
#import caustic::sampling::cosine_hemisphere
#import caustic::bsdf::sample::{BsdfSample, failed_sample}

// Lambertian reflection. `n` is the shading normal on the side of wo, `ng`
// the geometric normal.

// (f * cos, pdf) with f = albedo / pi and pdf = cos / pi.
fn lambert_eval(albedo: vec3f, n: vec3f, wi: vec3f) -> vec4f {
    let cos_i = dot(n, wi);
    if (cos_i <= 0.0) {
        return vec4f(0.0);
    }
    return vec4f(albedo * (cos_i * INV_PI), cos_i * INV_PI);
}

// Cosine-weighted about n; a direction that would leave through the
// geometry's other side fails.
fn lambert_sample(albedo: vec3f, wo: vec3f, ng: vec3f, n: vec3f, u: vec2f) -> BsdfSample {
    let wi = frame_to_world(frame_from_normal(n), cosine_hemisphere(u));
    let e = lambert_eval(albedo, n, wi);
    if (e.w <= 0.0 || dot(wo, ng) * dot(wi, ng) <= 0.0) {
        return failed_sample(wi);
    }
    return BsdfSample(wi, e.xyz / e.w, e.w, 1.0);
}
