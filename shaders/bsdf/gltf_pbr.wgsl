#define_import_path caustic::bsdf::gltf_pbr

#import caustic::math::{INV_PI, F32_MAX, luminance, max_component, frame_from_normal, frame_to_world, frame_to_local}
#import caustic::material::Material
#import caustic::sampling::cosine_hemisphere
#import caustic::bsdf::ggx::{ggx_d, ggx_g1, ggx_visibility, ggx_sample_visible_normal, ggx_reflection_pdf}
#import caustic::bsdf::dielectric::refract_direction
#import caustic::bsdf::sample::{BsdfSample, failed_sample}

// The glTF 2.0 metallic-roughness BRDF exactly as the specification's
// appendix B writes it (with KHR_materials_ior and KHR_materials_specular):
//   metal      = V D (base + (1 - base)(1 - v.h)^5)
//   dielectric = (1 - specular max(Fr)) base / pi + specular Fr V D,
//                Fr = F0 + (1 - F0)(1 - v.h)^5, F0 = min(((ior-1)/(ior+1))^2 specular_color, 1)
//   f          = mix(dielectric, metal, metallic)
// KHR_materials_transmission replaces the share `transmission` of the
// diffuse base by transmission, tinted by the base colour, under the same
// Fresnel weight. A thin wall mirrors the specular lobe through the surface
// (wi -> (wi.x, wi.y, -wi.z)), with no bending; the boundary of a solid
// (KHR_materials_volume) refracts through the same GGX microfacets (Walter
// et al. 2007). Inside a solid, Fresnel is taken at the angle on the outside
// of the interface (1 under total internal reflection), so that both sides
// see the same interface. There, reflection and refraction share each
// microfacet in proportion to their weights at it (as pbrt's rough
// dielectric shares it by F), so that sampling follows the Fresnel of the
// facet actually hit and beyond the macroscopic critical angle refraction
// is still sampled through tilted facets.
// All directions are in the local frame of the shading normal (z up), wo
// above the surface; `front` says wo is on the outside (the stored normal's
// side). Below DELTA_ALPHA the specular lobes are deltas.
const DELTA_ALPHA: f32 = 1e-3;

fn schlick_weight(cos_theta: f32) -> f32 {
    let m = clamp(1.0 - cos_theta, 0.0, 1.0);
    let m2 = m * m;
    return m2 * m2 * m;
}

fn dielectric_f0(m: Material) -> vec3f {
    let r = (m.ior - 1.0) / (m.ior + 1.0);
    return min(vec3f(r * r) * m.specular_color, vec3f(1.0));
}

// The reflectance estimated at normal-to-view incidence (what lobe
// selection weighs; a coat over this BRDF weighs it too).
fn gltf_reflectance_estimate(m: Material, cos_o: f32) -> f32 {
    let fr = fresnel(m, cos_o);
    return luminance(specular_part(m, fr) + base_part(m, fr));
}

// (metal Fresnel, dielectric Fresnel) at v.h.
struct Fresnel {
    metal: vec3f,
    dielectric: vec3f,
}

fn fresnel(m: Material, v_dot_h: f32) -> Fresnel {
    let s = schlick_weight(v_dot_h);
    let f0 = dielectric_f0(m);
    return Fresnel(m.base + (vec3f(1.0) - m.base) * s, f0 + (vec3f(1.0) - f0) * s);
}

// The dielectric base under the specular layer (times 1/pi for the
// diffuse share, times V D for the transmitted one).
fn base_part(m: Material, fr: Fresnel) -> vec3f {
    return (1.0 - m.metallic) * (1.0 - m.specular * max_component(fr.dielectric)) * m.base;
}

// The factor multiplying V D in f (or the delta lobe's reflectance).
fn specular_part(m: Material, fr: Fresnel) -> vec3f {
    return mix(m.specular * fr.dielectric, fr.metal, m.metallic);
}

// Probabilities of sampling the specular reflection and the transmission:
// their shares of the reflectance estimated at normal-to-view incidence
// (the diffuse lobe gets the rest).
struct LobeProbabilities {
    specular: f32,
    transmission: f32,
}

fn lobe_probabilities(m: Material, cos_o: f32) -> LobeProbabilities {
    let fr = fresnel(m, cos_o);
    let spec = luminance(specular_part(m, fr));
    let base = luminance(base_part(m, fr));
    let p_spec = select(0.5, clamp(spec / (spec + base), 0.0, 1.0), spec + base > 0.0);
    return LobeProbabilities(p_spec, (1.0 - p_spec) * m.transmission);
}

// Relative index n(wi side) / n(wo side) across the boundary of a solid.
fn transmitted_eta(m: Material, front: bool) -> f32 {
    return select(1.0 / m.ior, m.ior, front);
}

// The cosine Schlick's Fresnel is evaluated at, from wo's cosine to the
// microfacet: from inside a solid, that of the refracted direction (0 under
// total internal reflection).
fn outside_cos(m: Material, cos_wo_h: f32, front: bool) -> f32 {
    if (front || m.volume == 0u) {
        return cos_wo_h;
    }
    let sin2_t = (1.0 - cos_wo_h * cos_wo_h) * m.ior * m.ior;
    return sqrt(max(1.0 - sin2_t, 0.0));
}

// The boundary of a solid bends light unless its index matches the outside.
fn refracts(m: Material) -> bool {
    return m.volume != 0u && m.ior != 1.0;
}

// Smooth surfaces transmit along one direction, and so does the boundary of
// a solid whose index matches its outside (no bending, whatever the roughness).
fn transmission_is_delta(m: Material) -> bool {
    return m.alpha < DELTA_ALPHA || (m.volume != 0u && m.ior == 1.0);
}

// At a solid's boundary: the probability of reflecting off a microfacet at
// cosine `cos_wo_h` to wo rather than refracting through it (1 under total
// internal reflection).
fn reflect_share(m: Material, cos_wo_h: f32, front: bool) -> f32 {
    let eta = transmitted_eta(m, front);
    if ((1.0 - cos_wo_h * cos_wo_h) >= eta * eta) {
        return 1.0;
    }
    let fr = fresnel(m, outside_cos(m, cos_wo_h, front));
    let r = luminance(specular_part(m, fr));
    let t = m.transmission * luminance(base_part(m, fr));
    return select(1.0, r / (r + t), r + t > 0.0);
}

fn gltf_is_delta(m: Material) -> bool {
    return m.alpha < DELTA_ALPHA && (m.metallic >= 1.0 || m.transmission >= 1.0);
}

// (f * |cos|, pdf) of rough refraction through a solid's boundary; the
// facets are sampled with probability `p_facets`.
fn refraction_eval(m: Material, wo: vec3f, wi: vec3f, front: bool, p_facets: f32) -> vec4f {
    let eta = transmitted_eta(m, front);
    // The generalised half vector, on wo's side.
    let hv = wo + eta * wi;
    if (dot(hv, hv) < 1e-12) {
        return vec4f(0.0);
    }
    let h = normalize(hv) * select(1.0, -1.0, hv.z < 0.0);
    let cos_o = dot(wo, h);
    let cos_i = dot(wi, h);
    // Both directions must see the front of the microfacet.
    if (cos_o <= 0.0 || cos_i >= 0.0) {
        return vec4f(0.0);
    }
    let fr = fresnel(m, outside_cos(m, cos_o, front));
    let denom = cos_i + cos_o / eta;
    // d h / d wi.
    let jacobian = -cos_i / (denom * denom);
    let d = ggx_d(h, m.alpha);
    // f |wi.z| = T base D G2 |wi.h| (wo.h) / (wo.z denom^2 eta^2) with
    // G2 = 4 V |wi.z| wo.z; the 1/eta^2 is radiance's compression across
    // the interface.
    let vis = ggx_visibility(wo, vec3f(wi.xy, -wi.z), m.alpha);
    let f = m.transmission * base_part(m, fr) * (d * vis * 4.0 * -wi.z * cos_o * jacobian / (eta * eta));
    let p_refract = p_facets * (1.0 - reflect_share(m, cos_o, front));
    let pdf = p_refract * ggx_g1(wo, m.alpha) * d * cos_o / wo.z * jacobian;
    return vec4f(f, pdf);
}

// (f * |cos|, pdf) of the non-delta lobes; wi below the surface is
// transmission.
fn gltf_eval(m: Material, wo: vec3f, wi: vec3f, front: bool) -> vec4f {
    if (wo.z <= 0.0 || wi.z == 0.0) {
        return vec4f(0.0);
    }
    let p = lobe_probabilities(m, wo.z);
    let p_facets = p.specular + p.transmission;
    if (wi.z < 0.0) {
        if (transmission_is_delta(m) || m.transmission <= 0.0) {
            return vec4f(0.0);
        }
        if (refracts(m)) {
            return refraction_eval(m, wo, wi, front, p_facets);
        }
        let mirrored = vec3f(wi.xy, -wi.z);
        let h = normalize(wo + mirrored);
        let fr = fresnel(m, dot(wo, h));
        let f = m.transmission * base_part(m, fr) * (ggx_d(h, m.alpha) * ggx_visibility(wo, mirrored, m.alpha));
        return vec4f(f * mirrored.z, p.transmission * ggx_reflection_pdf(wo, h, m.alpha));
    }
    let h = normalize(wo + wi);
    let cos_h = dot(wo, h);
    let fr = fresnel(m, outside_cos(m, cos_h, front));
    var f = (1.0 - m.transmission) * base_part(m, fr) * INV_PI;
    var pdf = (1.0 - p_facets) * wi.z * INV_PI;
    if (m.alpha >= DELTA_ALPHA) {
        f += specular_part(m, fr) * (ggx_d(h, m.alpha) * ggx_visibility(wo, wi, m.alpha));
        let p_reflect = select(p.specular, p_facets * reflect_share(m, cos_h, front), refracts(m));
        pdf += p_reflect * ggx_reflection_pdf(wo, h, m.alpha);
    }
    return vec4f(f * wi.z, pdf);
}

// A direction (local frame), its f * cos / pdf weight, and pdf (F32_MAX for
// the delta lobe, 0 on failure).
struct LocalSample {
    wi: vec3f,
    weight: vec3f,
    pdf: f32,
}

const FAILED_SAMPLE: LocalSample = LocalSample(vec3f(0.0, 0.0, 1.0), vec3f(0.0), 0.0);

fn gltf_sample(m: Material, wo: vec3f, u: vec2f, u_lobe: f32, front: bool) -> LocalSample {
    if (wo.z <= 0.0) {
        return FAILED_SAMPLE;
    }
    let p = lobe_probabilities(m, wo.z);
    let p_facets = p.specular + p.transmission;
    if (refracts(m) && u_lobe < p_facets) {
        return facet_sample(m, wo, u, u_lobe / p_facets, p_facets, front);
    }
    let transmitted = u_lobe >= p.specular && u_lobe < p_facets;
    if (m.alpha < DELTA_ALPHA && u_lobe < p.specular) {
        let wi = vec3f(-wo.x, -wo.y, wo.z);
        return LocalSample(wi, specular_part(m, fresnel(m, wo.z)) / p.specular, F32_MAX);
    }
    if (transmitted && transmission_is_delta(m)) {
        // Straight through a smooth thin wall or an index-matched solid.
        let weight = m.transmission * base_part(m, fresnel(m, wo.z)) / p.transmission;
        return LocalSample(-wo, weight, F32_MAX);
    }
    var wi: vec3f;
    if (u_lobe < p_facets) {
        let h = ggx_sample_visible_normal(wo, m.alpha, u);
        wi = reflect(-wo, h);
        // A reflection below the surface is a failed sample (its mirror
        // image is not a transmission this lobe could have produced).
        if (wi.z <= 0.0) {
            return FAILED_SAMPLE;
        }
        if (transmitted) {
            wi.z = -wi.z;
        }
    } else {
        wi = cosine_hemisphere(u);
    }
    let e = gltf_eval(m, wo, wi, front);
    if (e.w <= 0.0) {
        return FAILED_SAMPLE;
    }
    return LocalSample(wi, e.xyz / e.w, e.w);
}

// Reflection or refraction at a microfacet of a solid's boundary (the
// normal itself on a smooth one), chosen by `reflect_share` with u_split.
fn facet_sample(m: Material, wo: vec3f, u: vec2f, u_split: f32, p_facets: f32, front: bool) -> LocalSample {
    let eta = transmitted_eta(m, front);
    if (m.alpha < DELTA_ALPHA) {
        let p_reflect = reflect_share(m, wo.z, front);
        let fr = fresnel(m, outside_cos(m, wo.z, front));
        if (u_split < p_reflect) {
            let wi = vec3f(-wo.x, -wo.y, wo.z);
            return LocalSample(wi, specular_part(m, fr) / (p_facets * p_reflect), F32_MAX);
        }
        let weight = m.transmission * base_part(m, fr) / (p_facets * (1.0 - p_reflect) * eta * eta);
        return LocalSample(refract_direction(wo, vec3f(0.0, 0.0, 1.0), eta), weight, F32_MAX);
    }
    let h = ggx_sample_visible_normal(wo, m.alpha, u);
    var wi: vec3f;
    // reflect_share is 1 under total internal reflection.
    if (u_split < reflect_share(m, dot(wo, h), front)) {
        wi = reflect(-wo, h);
        if (wi.z <= 0.0) {
            return FAILED_SAMPLE;
        }
    } else {
        wi = refract_direction(wo, h, eta);
        if (wi.z >= 0.0) {
            return FAILED_SAMPLE;
        }
    }
    let e = gltf_eval(m, wo, wi, front);
    if (e.w <= 0.0) {
        return FAILED_SAMPLE;
    }
    return LocalSample(wi, e.xyz / e.w, e.w);
}

// The BSDF in world space, as bsdf.wgsl dispatches to it: `n` is the
// shading normal on the side of wo, `ng` the stored geometric normal (the
// caller has checked that both agree on whether wi is transmitted).
fn gltf_pbr_eval(m: Material, wo: vec3f, wi: vec3f, ng: vec3f, n: vec3f) -> vec4f {
    let f = frame_from_normal(n);
    return gltf_eval(m, frame_to_local(f, wo), frame_to_local(f, wi), dot(wo, ng) >= 0.0);
}

fn gltf_pbr_sample(m: Material, wo: vec3f, ng: vec3f, n: vec3f, u: vec2f, u_lobe: f32) -> BsdfSample {
    let f = frame_from_normal(n);
    let front = dot(wo, ng) >= 0.0;
    let ls = gltf_sample(m, frame_to_local(f, wo), u, u_lobe, front);
    let wi = frame_to_world(f, ls.wi);
    let transmits = dot(wo, ng) * dot(wi, ng) <= 0.0;
    if (ls.pdf <= 0.0 || transmits != (ls.wi.z < 0.0)) {
        return failed_sample(wi);
    }
    let eta = select(1.0, transmitted_eta(m, front), transmits && m.volume != 0u);
    return BsdfSample(wi, ls.weight, ls.pdf, eta * eta);
}
