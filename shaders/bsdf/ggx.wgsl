#define_import_path caustic::bsdf::ggx

#import caustic::math::{PI, TWO_PI}

// Isotropic GGX (Trowbridge-Reitz) microfacets in the local frame (z = normal).

fn ggx_d(h: vec3f, alpha: f32) -> f32 {
    let a2 = alpha * alpha;
    let t = h.z * h.z * (a2 - 1.0) + 1.0;
    return a2 / (PI * t * t);
}

// Smith's Lambda for direction w.
fn ggx_lambda(w: vec3f, alpha: f32) -> f32 {
    let z2 = w.z * w.z;
    let tan2 = max(1.0 - z2, 0.0) / max(z2, 1e-12);
    return 0.5 * (sqrt(1.0 + alpha * alpha * tan2) - 1.0);
}

fn ggx_g1(w: vec3f, alpha: f32) -> f32 {
    return 1.0 / (1.0 + ggx_lambda(w, alpha));
}

// Height-correlated Smith visibility V = G2 / (4 |n.l| |n.v|), written as
// in the glTF specification so no cosine is divided by.
fn ggx_visibility(wo: vec3f, wi: vec3f, alpha: f32) -> f32 {
    let a2 = alpha * alpha;
    let gv = wi.z * sqrt(wo.z * wo.z * (1.0 - a2) + a2);
    let gl = wo.z * sqrt(wi.z * wi.z * (1.0 - a2) + a2);
    let s = gv + gl;
    return select(0.0, 0.5 / s, s > 0.0);
}

// A microfacet normal from the distribution of normals visible from wo
// (Heitz 2018), sampled with spherical caps (Dupuy & Benyoub 2023).
fn ggx_sample_visible_normal(wo: vec3f, alpha: f32, u: vec2f) -> vec3f {
    let v = normalize(vec3f(wo.x * alpha, wo.y * alpha, wo.z));
    let phi = TWO_PI * u.x;
    let z = (1.0 - u.y) * (1.0 + v.z) - v.z;
    let sin_theta = sqrt(clamp(1.0 - z * z, 0.0, 1.0));
    let h = vec3f(sin_theta * cos(phi), sin_theta * sin(phi), z) + v;
    return normalize(vec3f(h.x * alpha, h.y * alpha, max(h.z, 0.0)));
}

// Solid-angle pdf of the reflected direction when h is sampled from the
// visible normals: D_wo(h) / (4 wo.h) = G1(wo) D(h) / (4 wo.z).
fn ggx_reflection_pdf(wo: vec3f, h: vec3f, alpha: f32) -> f32 {
    return ggx_g1(wo, alpha) * ggx_d(h, alpha) / (4.0 * wo.z);
}
