#define_import_path caustic::bsdf::dielectric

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
