#define_import_path caustic::sampling

#import caustic::math::{PI, INV_PI, INV_FOUR_PI}

// Shirley-Chiu concentric map from [0,1)^2 to the unit disk: area-preserving
// with low distortion, used by cosine sampling and the thin lens.
fn concentric_disk(u: vec2f) -> vec2f {
    let o = 2.0 * u - vec2f(1.0);
    if (o.x == 0.0 && o.y == 0.0) {
        return vec2f(0.0);
    }
    var r: f32;
    var theta: f32;
    if (abs(o.x) > abs(o.y)) {
        r = o.x;
        theta = (PI / 4.0) * (o.y / o.x);
    } else {
        r = o.y;
        theta = (PI / 2.0) - (PI / 4.0) * (o.x / o.y);
    }
    return r * vec2f(cos(theta), sin(theta));
}

// Cosine-weighted direction around +z (Malley's method); pdf = cos(theta) / pi.
fn cosine_hemisphere(u: vec2f) -> vec3f {
    let d = concentric_disk(u);
    let z = sqrt(max(0.0, 1.0 - dot(d, d)));
    return vec3f(d.x, d.y, z);
}

fn cosine_hemisphere_pdf(cos_theta: f32) -> f32 {
    return max(cos_theta, 0.0) * INV_PI;
}

// Uniform direction on the unit sphere; pdf = 1 / (4 pi).
fn uniform_sphere(u: vec2f) -> vec3f {
    let z = 1.0 - 2.0 * u.x;
    let r = sqrt(max(0.0, 1.0 - z * z));
    let phi = 2.0 * PI * u.y;
    return vec3f(r * cos(phi), r * sin(phi), z);
}

fn uniform_sphere_pdf() -> f32 {
    return INV_FOUR_PI;
}

// Uniform barycentrics on a triangle (Heitz 2019, "A Low-Distortion Map Between
// Triangle and Square"): returns (b1, b2) with b0 = 1 - b1 - b2.
fn uniform_triangle(u: vec2f) -> vec2f {
    if (u.y > u.x) {
        let b0 = u.x / 2.0;
        let b1 = u.y - b0;
        return vec2f(b1, 1.0 - b0 - b1);
    }
    let b1 = u.y / 2.0;
    let b0 = u.x - b1;
    return vec2f(b1, 1.0 - b0 - b1);
}
