#define_import_path caustic::film

#import caustic::math::any_non_finite

// Progressive accumulation, read back by src/film.rs: per pixel the running sum
// of radiance (w = number of samples) and of its square (for variance).
const STAT_NON_FINITE: u32 = 0u;
const STAT_RAYS: u32 = 1u;
// The part of STAT_RAYS that were next-event estimation shadow rays.
const STAT_SHADOW_RAYS: u32 = 2u;

@group(1) @binding(0) var<storage, read_write> film_sum: array<vec4f>;
@group(1) @binding(1) var<storage, read_write> film_sum_sq: array<vec4f>;
@group(1) @binding(2) var<storage, read_write> film_stats: array<atomic<u32>, 4>;
// Auxiliary images for the denoisers, two vec4 per pixel: (albedo, depth)
// and (normal, 0), summed over the same samples as film_sum.
@group(1) @binding(3) var<storage, read_write> film_aov: array<vec4f>;

// What a path saw first: the albedo and world-space normal of its first
// non-delta hit (through mirror and glass chains, tinted by them), and the
// distance along the camera ray to its first hit (0 on a miss).
struct Aov {
    albedo: vec3f,
    depth: f32,
    normal: vec3f,
}

struct PixelAccumulator {
    sum: vec3f,
    sum_sq: vec3f,
    count: u32,
    non_finite: u32,
    albedo_depth: vec4f,
    normal: vec3f,
}

fn accumulator_new() -> PixelAccumulator {
    return PixelAccumulator(vec3f(0.0), vec3f(0.0), 0u, 0u, vec4f(0.0), vec3f(0.0));
}

// A NaN or Inf sample is dropped and counted: one is a bug, and the tests fail on it.
fn accumulator_add(acc: ptr<function, PixelAccumulator>, radiance: vec3f, aov: Aov) {
    if (any_non_finite(radiance)) {
        (*acc).non_finite += 1u;
        return;
    }
    (*acc).sum += radiance;
    (*acc).sum_sq += radiance * radiance;
    (*acc).count += 1u;
    (*acc).albedo_depth += vec4f(aov.albedo, aov.depth);
    (*acc).normal += aov.normal;
}

// The accumulator of both sets of samples.
fn accumulator_merge(a: PixelAccumulator, b: PixelAccumulator) -> PixelAccumulator {
    return PixelAccumulator(
        a.sum + b.sum,
        a.sum_sq + b.sum_sq,
        a.count + b.count,
        a.non_finite + b.non_finite,
        a.albedo_depth + b.albedo_depth,
        a.normal + b.normal,
    );
}

// Adds a pixel's samples; `rays` and `shadow_rays` are counted once per invocation.
fn film_commit(pixel: u32, acc: PixelAccumulator, rays: u32, shadow_rays: u32) {
    film_sum[pixel] += vec4f(acc.sum, f32(acc.count));
    film_sum_sq[pixel] += vec4f(acc.sum_sq, 0.0);
    film_aov[2u * pixel] += acc.albedo_depth;
    film_aov[2u * pixel + 1u] += vec4f(acc.normal, 0.0);
    if (acc.non_finite > 0u) {
        atomicAdd(&film_stats[STAT_NON_FINITE], acc.non_finite);
    }
    film_count_rays(rays, shadow_rays);
}

fn film_count_rays(rays: u32, shadow_rays: u32) {
    if (rays > 0u) {
        atomicAdd(&film_stats[STAT_RAYS], rays);
    }
    if (shadow_rays > 0u) {
        atomicAdd(&film_stats[STAT_SHADOW_RAYS], shadow_rays);
    }
}
