#define_import_path caustic::bsdf

#import caustic::math::{F32_MAX, frame_from_normal, frame_to_world}
#import caustic::material::{Material, MAT_DIFFUSE, MAT_MIRROR, MAT_MIRROR_SCHLICK, MAT_DIELECTRIC, MAT_GLTF_PBR}
#import caustic::bsdf::gltf_pbr::{gltf_eval, gltf_sample, gltf_is_delta, transmitted_eta}
#import caustic::bsdf::lambert::{lambert_eval, lambert_sample_direction}
#import caustic::bsdf::mirror::{reflect_about, fresnel_schlick}
#import caustic::bsdf::dielectric::{fresnel_dielectric, refract_direction}

// The BSDF interface both integrators use. Directions point away from the
// surface; `ng` is the unit geometric normal as stored (front = outside) and
// `ns` the unit shading normal.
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

// True when every lobe is a delta: next-event estimation cannot help.
fn bsdf_is_delta(m: Material) -> bool {
    if (m.kind == MAT_GLTF_PBR) {
        return gltf_is_delta(m);
    }
    return m.kind != MAT_DIFFUSE;
}

fn to_local(n: vec3f, w: vec3f) -> vec3f {
    let f = frame_from_normal(n);
    return vec3f(dot(w, f.t), dot(w, f.b), dot(w, f.n));
}

// Shading normal flipped onto the side of wo given by the geometric normal.
fn oriented_normal(wo: vec3f, ng: vec3f, ns: vec3f) -> vec3f {
    let side = select(-1.0, 1.0, dot(wo, ng) >= 0.0);
    let n = ns * side;
    // A shading normal on the wrong side of the geometry falls back to ng.
    return select(ng * side, n, dot(n, ng * side) > 0.0);
}

// (f * |cos|, pdf) for non-delta lobes; delta lobes evaluate to zero.
fn bsdf_eval(m: Material, wo: vec3f, wi: vec3f, ng: vec3f, ns: vec3f) -> vec4f {
    if (m.kind != MAT_DIFFUSE && m.kind != MAT_GLTF_PBR) {
        return vec4f(0.0);
    }
    let n = oriented_normal(wo, ng, ns);
    // The geometric normal must agree with the shading normal on whether wi
    // is reflected or transmitted, or light would leak through the surface
    // at shading-normal seams.
    let transmits = dot(wo, ng) * dot(wi, ng) <= 0.0;
    if (transmits != (dot(wi, n) < 0.0)) {
        return vec4f(0.0);
    }
    if (m.kind == MAT_GLTF_PBR) {
        return gltf_eval(m, to_local(n, wo), to_local(n, wi), dot(wo, ng) >= 0.0);
    }
    if (transmits) {
        return vec4f(0.0);
    }
    return lambert_eval(m.base, n, wi);
}

fn bsdf_sample(m: Material, wo: vec3f, ng: vec3f, ns: vec3f, u: vec2f, u_lobe: f32) -> BsdfSample {
    let n = oriented_normal(wo, ng, ns);
    switch (m.kind) {
        case MAT_DIFFUSE: {
            let wi = lambert_sample_direction(n, u);
            let e = lambert_eval(m.base, n, wi);
            if (e.w <= 0.0 || dot(wo, ng) * dot(wi, ng) <= 0.0) {
                return BsdfSample(wi, vec3f(0.0), 0.0, 1.0);
            }
            return BsdfSample(wi, e.xyz / e.w, e.w, 1.0);
        }
        case MAT_GLTF_PBR: {
            let f = frame_from_normal(n);
            let front = dot(wo, ng) >= 0.0;
            let ls = gltf_sample(m, vec3f(dot(wo, f.t), dot(wo, f.b), dot(wo, f.n)), u, u_lobe, front);
            let wi = frame_to_world(f, ls.wi);
            let transmits = dot(wo, ng) * dot(wi, ng) <= 0.0;
            if (ls.pdf <= 0.0 || transmits != (ls.wi.z < 0.0)) {
                return BsdfSample(wi, vec3f(0.0), 0.0, 1.0);
            }
            let eta = select(1.0, transmitted_eta(m, front), transmits && m.volume != 0u);
            return BsdfSample(wi, ls.weight, ls.pdf, eta * eta);
        }
        case MAT_MIRROR: {
            return BsdfSample(reflect_about(wo, n), m.base, F32_MAX, 1.0);
        }
        case MAT_MIRROR_SCHLICK: {
            return BsdfSample(reflect_about(wo, n), fresnel_schlick(m.base, dot(wo, n)), F32_MAX, 1.0);
        }
        case MAT_DIELECTRIC: {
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
        default: {
            return BsdfSample(vec3f(0.0), vec3f(0.0), 0.0, 1.0);
        }
    }
}
