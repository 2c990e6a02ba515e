#define_import_path caustic::environment

#import caustic::math::{PI, TWO_PI, max_component}
#import caustic::scene::{env_texels, env_cdf}

// Radiance arriving from directions that leave the scene: a constant colour,
// or an equirectangular map (src/scene/environment.rs states its convention)
// sampled by a piecewise-constant 2D distribution over its texels weighted by
// radiance * sin(theta), laid out by src/layout/environment.rs in `env_cdf`: the
// marginal CDF over rows (`height` entries), then each row's conditional CDF
// (`width` entries), all inclusive.
const ENV_CONSTANT: u32 = 0u;
const ENV_MAP: u32 = 1u;

struct Environment {
    // Constant radiance, or the map's intensity multiplier.
    color: vec3f,
    kind: u32,
    // Turn of the map about +y, radians.
    rotation: f32,
    width: u32,
    height: u32,
    // 1 when the map takes part in next-event estimation.
    sampled: u32,
}

struct EnvironmentSample {
    dir: vec3f,
    // Solid-angle pdf.
    pdf: f32,
    radiance: vec3f,
}

fn texel_index(env: Environment, dir: vec3f) -> u32 {
    let phi = atan2(dir.x, -dir.z) - env.rotation;
    let u = fract(phi / TWO_PI + 0.5);
    let v = acos(clamp(dir.y, -1.0, 1.0)) / PI;
    let x = min(u32(u * f32(env.width)), env.width - 1u);
    let y = min(u32(v * f32(env.height)), env.height - 1u);
    return y * env.width + x;
}

fn environment_radiance(env: Environment, dir: vec3f) -> vec3f {
    if (env.kind == ENV_CONSTANT) {
        return env.color;
    }
    return env_texels[texel_index(env, dir)].xyz * env.color;
}

// First index in [start, start + n) whose inclusive CDF exceeds u.
fn search_cdf(start: u32, n: u32, u: f32) -> u32 {
    var lo = 0u;
    var hi = n - 1u;
    while (lo < hi) {
        let mid = (lo + hi) / 2u;
        if (env_cdf[start + mid] > u) {
            hi = mid;
        } else {
            lo = mid + 1u;
        }
    }
    return lo;
}

fn cdf_step(start: u32, i: u32) -> f32 {
    let prev = select(0.0, env_cdf[start + i - 1u], i > 0u);
    return env_cdf[start + i] - prev;
}

// Probability of texel (x, y) under the sampling distribution.
fn texel_probability(env: Environment, x: u32, y: u32) -> f32 {
    return cdf_step(0u, y) * cdf_step(env.height + y * env.width, x);
}

fn pdf_from_texel(env: Environment, probability: f32, v: f32) -> f32 {
    let sin_theta = sin(PI * v);
    if (sin_theta <= 0.0) {
        return 0.0;
    }
    // (u, v) density is probability * w * h; d omega = 2 pi^2 sin(theta) du dv.
    return probability * f32(env.width * env.height) / (2.0 * PI * PI * sin_theta);
}

fn sample_environment(env: Environment, u: vec2f) -> EnvironmentSample {
    let y = search_cdf(0u, env.height, u.y);
    let row = env.height + y * env.width;
    let x = search_cdf(row, env.width, u.x);
    let py = cdf_step(0u, y);
    let px = cdf_step(row, x);
    // Reuse each random number's position inside its step for the position inside the texel.
    let fy = clamp((u.y - (env_cdf[y] - py)) / max(py, 1e-30), 0.0, 1.0);
    let fx = clamp((u.x - (env_cdf[row + x] - px)) / max(px, 1e-30), 0.0, 1.0);
    let tu = (f32(x) + fx) / f32(env.width);
    let tv = (f32(y) + fy) / f32(env.height);
    let phi = TWO_PI * (tu - 0.5) + env.rotation;
    let theta = PI * tv;
    let dir = vec3f(sin(theta) * sin(phi), cos(theta), -sin(theta) * cos(phi));
    let radiance = env_texels[y * env.width + x].xyz * env.color;
    return EnvironmentSample(dir, pdf_from_texel(env, py * px, tv), radiance);
}

// Solid-angle pdf with which sample_environment produces `dir`.
fn environment_pdf(env: Environment, dir: vec3f) -> f32 {
    let i = texel_index(env, dir);
    let x = i % env.width;
    let y = i / env.width;
    let v = acos(clamp(dir.y, -1.0, 1.0)) / PI;
    return pdf_from_texel(env, texel_probability(env, x, y), v);
}
