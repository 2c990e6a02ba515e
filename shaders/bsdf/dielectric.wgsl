#define_import_path caustic::bsdf::dielectric

#import caustic::math::F32_MAX
#import caustic::material::Material
#import caustic::bsdf::sample::BsdfSample
#import caustic::bsdf::mirror::reflect_about

// A smooth dielectric interface (MAT_DIELECTRIC): a delta reflection and a
// delta refraction, so its eval and pdf are zero (bsdf_eval returns zero
// for it) and sampling picks one of the two by its Fresnel weight.

// Exact unpolarised Fresnel reflectance of a smooth dielectric interface.
// `cos_i` is measured against the normal on the incident side, `eta` is the
// relative index n_transmitted / n_incident. Total internal reflection gives 1.
fn fresnel_dielectric(cos_i_in: f32, eta: f32) -> f32 {
    let cos_i = clamp(cos_i_in, 0.0, 1.0);
    let sin2_t = (1.0 - cos_i * cos_i) / (eta * eta);
    if (sin2_t >= 1.0) {
        return 1.0;
    }
    let cos_t = sqrt(1.0 - sin2_t);
    let r_parallel = (eta * cos_i - cos_t) / (eta * cos_i + cos_t);
    let r_perpendicular = (cos_i - eta * cos_t) / (cos_i + eta * cos_t);
    return 0.5 * (r_parallel * r_parallel + r_perpendicular * r_perpendicular);
}

// Refraction of wo (pointing away from the surface, on the side of n) through
// the interface with relative index eta; the caller has ruled out TIR.
fn refract_direction(wo: vec3f, n: vec3f, eta: f32) -> vec3f {
    let cos_i = dot(wo, n);
    let sin2_t = (1.0 - cos_i * cos_i) / (eta * eta);
    let cos_t = sqrt(max(0.0, 1.0 - sin2_t));
    return -wo / eta + (cos_i / eta - cos_t) * n;
}

// `n` is the shading normal on the side of wo, `ng` the stored geometric
// normal (its front is the outside of the solid of index m.ior).
fn dielectric_sample(m: Material, wo: vec3f, ng: vec3f, n: vec3f, u_lobe: f32) -> BsdfSample {
    let entering = dot(wo, ng) > 0.0;
    let eta = select(1.0 / m.ior, m.ior, entering);
    let f = fresnel_dielectric(dot(wo, n), eta);
    // Reflect or refract with probability F: the estimator's F / F cancels.
    if (u_lobe < f) {
        return BsdfSample(reflect_about(wo, n), m.base, F32_MAX, 1.0);
    }
    // Radiance is scaled by 1/eta^2 across the interface (pbrt-v4,
    // TransportMode::Radiance); it cancels on paths that leave again.
    let wi = refract_direction(wo, n, eta);
    return BsdfSample(wi, m.base / (eta * eta), F32_MAX, eta * eta);
}
