#define_import_path caustic::bsdf::lambert

#import caustic::math::{INV_PI, Frame, frame_from_normal, frame_to_world}
#import caustic::sampling::cosine_hemisphere

// Lambertian reflection. `n` is the shading normal on the side of wo.
fn lambert_eval(albedo: vec3f, n: vec3f, wi: vec3f) -> vec4f {
    let cos_i = dot(n, wi);
    if (cos_i <= 0.0) {
        return vec4f(0.0);
    }
    // (f * cos, pdf) with f = albedo / pi and pdf = cos / pi.
    return vec4f(albedo * (cos_i * INV_PI), cos_i * INV_PI);
}

fn lambert_sample_direction(n: vec3f, u: vec2f) -> vec3f {
    return frame_to_world(frame_from_normal(n), cosine_hemisphere(u));
}
