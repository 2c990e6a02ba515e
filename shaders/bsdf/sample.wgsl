#define_import_path caustic::bsdf::sample

// What sampling a BSDF returns, whichever BSDF it is. Directions point away
// from the surface.
struct BsdfSample {
    wi: vec3f,
    // f * |cos| / pdf: the throughput factor of the sampled direction.
    weight: vec3f,
    // Solid-angle pdf; F32_MAX marks a delta lobe, 0 a failed sample.
    pdf: f32,
    // Square of the relative index crossed (1 for reflection): lets Russian
    // roulette ignore the 1/eta^2 radiance scaling of refraction.
    eta_scale: f32,
}

// A sample that carries nothing: the path ends.
fn failed_sample(wi: vec3f) -> BsdfSample {
    return BsdfSample(wi, vec3f(0.0), 0.0, 1.0);
}
