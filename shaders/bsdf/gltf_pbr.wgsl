#define_import_path caustic::bsdf::gltf_pbr

#import caustic::math::{INV_PI, F32_MAX, luminance, max_component}
#import caustic::material::Material
#import caustic::sampling::cosine_hemisphere
#import caustic::bsdf::ggx::{ggx_d, ggx_visibility, ggx_sample_visible_normal, ggx_reflection_pdf}

// The glTF 2.0 metallic-roughness BRDF exactly as the specification's
// appendix B writes it (with KHR_materials_ior and KHR_materials_specular):
//   metal      = V D (base + (1 - base)(1 - v.h)^5)
//   dielectric = (1 - specular max(Fr)) base / pi + specular Fr V D,
//                Fr = F0 + (1 - F0)(1 - v.h)^5, F0 = min(((ior-1)/(ior+1))^2 specular_color, 1)
//   f          = mix(dielectric, metal, metallic)
// KHR_materials_transmission replaces the share `transmission` of the
// diffuse base by thin-walled transmission: the specular lobe mirrored
// through the surface (wi -> (wi.x, wi.y, -wi.z)), tinted by the base colour,
// under the same Fresnel weight, with no bending.
// All directions are in the local frame of the shading normal (z up), wo
// above the surface. Below DELTA_ALPHA the specular lobes are deltas.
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

fn gltf_is_delta(m: Material) -> bool {
    return m.alpha < DELTA_ALPHA && (m.metallic >= 1.0 || m.transmission >= 1.0);
}

// (f * |cos|, pdf) of the non-delta lobes; wi below the surface is
// transmission.
fn gltf_eval(m: Material, wo: vec3f, wi: vec3f) -> vec4f {
    if (wo.z <= 0.0 || wi.z == 0.0) {
        return vec4f(0.0);
    }
    let p = lobe_probabilities(m, wo.z);
    if (wi.z < 0.0) {
        if (m.alpha < DELTA_ALPHA || m.transmission <= 0.0) {
            return vec4f(0.0);
        }
        let mirrored = vec3f(wi.xy, -wi.z);
        let h = normalize(wo + mirrored);
        let fr = fresnel(m, dot(wo, h));
        let f = m.transmission * base_part(m, fr) * (ggx_d(h, m.alpha) * ggx_visibility(wo, mirrored, m.alpha));
        return vec4f(f * mirrored.z, p.transmission * ggx_reflection_pdf(wo, h, m.alpha));
    }
    let h = normalize(wo + wi);
    let fr = fresnel(m, dot(wo, h));
    var f = (1.0 - m.transmission) * base_part(m, fr) * INV_PI;
    var pdf = (1.0 - p.specular - p.transmission) * wi.z * INV_PI;
    if (m.alpha >= DELTA_ALPHA) {
        f += specular_part(m, fr) * (ggx_d(h, m.alpha) * ggx_visibility(wo, wi, m.alpha));
        pdf += p.specular * ggx_reflection_pdf(wo, h, m.alpha);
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

fn gltf_sample(m: Material, wo: vec3f, u: vec2f, u_lobe: f32) -> LocalSample {
    let fail = LocalSample(vec3f(0.0, 0.0, 1.0), vec3f(0.0), 0.0);
    if (wo.z <= 0.0) {
        return fail;
    }
    let p = lobe_probabilities(m, wo.z);
    let transmitted = u_lobe >= p.specular && u_lobe < p.specular + p.transmission;
    if (m.alpha < DELTA_ALPHA) {
        if (u_lobe < p.specular) {
            let wi = vec3f(-wo.x, -wo.y, wo.z);
            return LocalSample(wi, specular_part(m, fresnel(m, wo.z)) / p.specular, F32_MAX);
        }
        if (transmitted) {
            // Straight through a smooth thin wall.
            let weight = m.transmission * base_part(m, fresnel(m, wo.z)) / p.transmission;
            return LocalSample(-wo, weight, F32_MAX);
        }
    }
    var wi: vec3f;
    if (u_lobe < p.specular || transmitted) {
        let h = ggx_sample_visible_normal(wo, m.alpha, u);
        wi = reflect(-wo, h);
        // A reflection below the surface is a failed sample (its mirror
        // image is not a transmission this lobe could have produced).
        if (wi.z <= 0.0) {
            return fail;
        }
        if (transmitted) {
            wi.z = -wi.z;
        }
    } else {
        wi = cosine_hemisphere(u);
    }
    let e = gltf_eval(m, wo, wi);
    if (e.w <= 0.0) {
        return fail;
    }
    return LocalSample(wi, e.xyz / e.w, e.w);
}
