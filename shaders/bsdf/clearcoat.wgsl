#define_import_path caustic::bsdf::clearcoat

#import caustic::math::{F32_MAX, frame_from_normal, frame_to_local, frame_to_world}
#import caustic::material::Material
#import caustic::bsdf::ggx::{ggx_d, ggx_visibility, ggx_sample_visible_normal, ggx_reflection_pdf}
#import caustic::bsdf::gltf_pbr::{DELTA_ALPHA, schlick_weight, gltf_pbr_eval, gltf_pbr_sample, gltf_is_delta, gltf_reflectance_estimate}
#import caustic::bsdf::sample::{BsdfSample, failed_sample}

// KHR_materials_clearcoat as the extension writes it: a GGX dielectric
// layer of index 1.5 over the glTF BRDF (bsdf/gltf_pbr.wgsl),
//   f = (1 - c Fc) f_base + c Fc D_c V_c,   Fc = 0.04 + 0.96 (1 - |wo.nc|)^5,
// with the coat's own alpha and normal nc (its normal map, else the
// geometry's shading normal rather than the base's normal map). The coat
// only reflects; the base's transmission passes under the same 1 - c Fc.
// Sampling picks the coat with probability c Fc against the base's
// estimated reflectance under it, and every sample carries the mixture's
// pdf. Directions in world space; `n` is the base's shading normal on wo's
// side, `ng` the stored geometric normal.
const COAT_F0: f32 = 0.04;

// The coat's normal on wo's side (the base's where the coat follows it).
fn coat_normal(m: Material, wo: vec3f, ng: vec3f, n: vec3f) -> vec3f {
    if (dot(m.coat_normal, m.coat_normal) == 0.0) {
        return n;
    }
    let side = select(-1.0, 1.0, dot(wo, ng) >= 0.0);
    let nc = m.coat_normal * side;
    // A coat normal on the wrong side of the geometry falls back to n.
    return select(n, nc, dot(nc, ng * side) > 0.0);
}

// c Fc: the share of the view's light the coat takes.
fn coat_weight(m: Material, wo: vec3f, nc: vec3f) -> f32 {
    return m.clearcoat * (COAT_F0 + (1.0 - COAT_F0) * schlick_weight(abs(dot(wo, nc))));
}

fn coat_probability(m: Material, wo: vec3f, n: vec3f, weight: f32) -> f32 {
    let under = (1.0 - weight) * gltf_reflectance_estimate(m, dot(wo, n));
    return select(0.0, weight / (weight + under), weight + under > 0.0);
}

// (D V |cos|, pdf) of the rough coat at wi (zero for a smooth one).
fn coat_lobe(m: Material, wo: vec3f, wi: vec3f, nc: vec3f) -> vec2f {
    let f = frame_from_normal(nc);
    let lo = frame_to_local(f, wo);
    let li = frame_to_local(f, wi);
    if (m.clearcoat_alpha < DELTA_ALPHA || lo.z <= 0.0 || li.z <= 0.0) {
        return vec2f(0.0);
    }
    let h = normalize(lo + li);
    let a = m.clearcoat_alpha;
    return vec2f(ggx_d(h, a) * ggx_visibility(lo, li, a) * li.z, ggx_reflection_pdf(lo, h, a));
}

fn clearcoat_is_delta(m: Material) -> bool {
    return gltf_is_delta(m) && m.clearcoat_alpha < DELTA_ALPHA;
}

fn clearcoat_eval(m: Material, wo: vec3f, wi: vec3f, ng: vec3f, n: vec3f) -> vec4f {
    let base = gltf_pbr_eval(m, wo, wi, ng, n);
    let nc = coat_normal(m, wo, ng, n);
    let w = coat_weight(m, wo, nc);
    let p = coat_probability(m, wo, n, w);
    // The coat reflects only: nothing of it below the base's surface.
    let coat = select(vec2f(0.0), coat_lobe(m, wo, wi, nc), dot(wi, n) > 0.0);
    return vec4f((1.0 - w) * base.xyz + vec3f(w * coat.x), (1.0 - p) * base.w + p * coat.y);
}

fn clearcoat_sample(m: Material, wo: vec3f, ng: vec3f, n: vec3f, u: vec2f, u_lobe: f32) -> BsdfSample {
    let nc = coat_normal(m, wo, ng, n);
    let w = coat_weight(m, wo, nc);
    let p = coat_probability(m, wo, n, w);
    if (u_lobe >= p) {
        let bs = gltf_pbr_sample(m, wo, ng, n, u, (u_lobe - p) / (1.0 - p));
        if (bs.pdf <= 0.0) {
            return bs;
        }
        if (bs.pdf == F32_MAX) {
            // A delta lobe of the base, under the coat.
            return BsdfSample(bs.wi, bs.weight * ((1.0 - w) / (1.0 - p)), F32_MAX, bs.eta_scale);
        }
        let e = clearcoat_eval(m, wo, bs.wi, ng, n);
        if (e.w <= 0.0) {
            return failed_sample(bs.wi);
        }
        return BsdfSample(bs.wi, e.xyz / e.w, e.w, bs.eta_scale);
    }
    var wi: vec3f;
    if (m.clearcoat_alpha < DELTA_ALPHA) {
        wi = reflect(-wo, nc);
    } else {
        let f = frame_from_normal(nc);
        let lo = frame_to_local(f, wo);
        let li = reflect(-lo, ggx_sample_visible_normal(lo, m.clearcoat_alpha, u));
        if (lo.z <= 0.0 || li.z <= 0.0) {
            return failed_sample(vec3f(0.0, 0.0, 1.0));
        }
        wi = frame_to_world(f, li);
    }
    // The coat reflects: wi stays on wo's side of the geometry, and of the
    // base's normal (where bsdf_eval looks for it).
    if (dot(wo, ng) * dot(wi, ng) <= 0.0 || dot(wi, n) <= 0.0) {
        return failed_sample(wi);
    }
    if (m.clearcoat_alpha < DELTA_ALPHA) {
        return BsdfSample(wi, vec3f(w / p), F32_MAX, 1.0);
    }
    let e = clearcoat_eval(m, wo, wi, ng, n);
    if (e.w <= 0.0) {
        return failed_sample(wi);
    }
    return BsdfSample(wi, e.xyz / e.w, e.w, 1.0);
}
