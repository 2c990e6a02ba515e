#define_import_path caustic::bsdf

#import caustic::material::{Material, MAT_DIFFUSE, MAT_MIRROR, MAT_MIRROR_SCHLICK, MAT_DIELECTRIC, MAT_GLTF_PBR}
#import caustic::bsdf::sample::{BsdfSample, failed_sample}
#import caustic::bsdf::gltf_pbr::{gltf_pbr_eval, gltf_pbr_sample, gltf_is_delta}
#import caustic::bsdf::lambert::{lambert_eval, lambert_sample}
#import caustic::bsdf::mirror::{mirror_sample, mirror_schlick_sample}
#import caustic::bsdf::dielectric::dielectric_sample
#import caustic::bsdf::clearcoat::{clearcoat_eval, clearcoat_sample, clearcoat_is_delta}

// The BSDF interface both integrators use: a switch over the material kind
// to one file per BSDF (each holding its eval and sample; the pdf is eval's
// w); a clear coat layers over the glTF BRDF (compiled in with CLEARCOAT). Directions point away from the surface; `ng` is the unit geometric
// normal as stored (front = outside) and `ns` the unit shading normal.

// True when every lobe is a delta: next-event estimation cannot help.
fn bsdf_is_delta(m: Material) -> bool {
    if (m.kind == MAT_GLTF_PBR) {
#ifdef CLEARCOAT
        if (m.clearcoat > 0.0) {
            return clearcoat_is_delta(m);
        }
#endif
        return gltf_is_delta(m);
    }
    return m.kind != MAT_DIFFUSE;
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
#ifdef CLEARCOAT
        if (m.clearcoat > 0.0) {
            return clearcoat_eval(m, wo, wi, ng, n);
        }
#endif
        return gltf_pbr_eval(m, wo, wi, ng, n);
    }
    // Lambert reflects only: a transmitted wi is below n, where it is zero.
    return lambert_eval(m.base, n, wi);
}

fn bsdf_sample(m: Material, wo: vec3f, ng: vec3f, ns: vec3f, u: vec2f, u_lobe: f32) -> BsdfSample {
    let n = oriented_normal(wo, ng, ns);
    switch (m.kind) {
        case MAT_DIFFUSE: {
            return lambert_sample(m.base, wo, ng, n, u);
        }
        case MAT_GLTF_PBR: {
#ifdef CLEARCOAT
            if (m.clearcoat > 0.0) {
                return clearcoat_sample(m, wo, ng, n, u, u_lobe);
            }
#endif
            return gltf_pbr_sample(m, wo, ng, n, u, u_lobe);
        }
        case MAT_MIRROR: {
            return mirror_sample(m.base, wo, n);
        }
        case MAT_MIRROR_SCHLICK: {
            return mirror_schlick_sample(m.base, wo, n);
        }
        case MAT_DIELECTRIC: {
            return dielectric_sample(m, wo, ng, n, u_lobe);
        }
        default: {
            return failed_sample(vec3f(0.0));
        }
    }
}
