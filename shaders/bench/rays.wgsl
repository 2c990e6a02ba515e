// Ray throughput: batches of one kind of ray, traced and nothing else, for
// the Grays/s by kind of `caustic bench` (src/render/rays.rs). Primary rays
// leave the camera through each pixel's centre; diffuse rays leave the
// primary hits in cosine-distributed directions (closest hit); occlusion
// rays are the same kind of directions as any-hit queries without a range
// (shadow rays towards a distant light, or ambient occlusion). Secondary
// rays come per pixel (one from each hit, in the image's workgroups) or as
// a full batch (`batched`: the hits listed, several rays from each, so that
// a scene that covers little of the image still fills the GPU).

#import caustic::math::F32_MAX
#import caustic::rng::{rng_init, next_2d}
#import caustic::sampling::cosine_hemisphere
#import caustic::math::{frame_from_normal, frame_to_world}
#import caustic::camera::{Camera, camera_ray}
#import caustic::bvh::{trace_closest, trace_occluded, NO_HIT}
#import caustic::surface::surface_at
#import caustic::geometry::offset::offset_ray_origin

struct RayParams {
    camera: Camera,
    width: u32,
    height: u32,
    seed: u32,
    // The full batch: the hits listed in hit_pixels, and its rays.
    hits: u32,
    rays: u32,
    _pad0: u32,
    _pad1: u32,
    _pad2: u32,
}

@group(1) @binding(0) var<uniform> params: RayParams;
// Per pixel: the primary hit's spawn point (w: 1 where there is one) and
// its geometric normal turned towards the camera.
@group(1) @binding(1) var<storage, read_write> surfaces: array<vec4f>;
// Per pixel, each kernel's result, so that no traversal is optimised away.
@group(1) @binding(2) var<storage, read_write> results: array<f32>;
// The pixels whose primary ray hit, in the order of the image's workgroups.
@group(1) @binding(3) var<storage, read> hit_pixels: array<u32>;
// Per ray of the full batch, its result.
@group(1) @binding(4) var<storage, read_write> batch_results: array<f32>;

fn pixel(id: vec3u) -> u32 {
    return id.y * params.width + id.x;
}

@compute @workgroup_size(8, 8, 1)
fn primary(@builtin(global_invocation_id) id: vec3u) {
    if (id.x >= params.width || id.y >= params.height) {
        return;
    }
    let i = pixel(id);
    let film = (vec2f(id.xy) + 0.5) / vec2f(f32(params.width), f32(params.height));
    let ray = camera_ray(params.camera, film, vec2f(0.5));
    let hit = trace_closest(ray.o, ray.d, F32_MAX, true);
    results[i] = hit.t;
    if (hit.prim == NO_HIT) {
        surfaces[2u * i] = vec4f(0.0);
        return;
    }
    let s = surface_at(hit, ray.o, ray.d);
    let n = select(-s.ng, s.ng, dot(s.ng, ray.d) < 0.0);
    surfaces[2u * i] = vec4f(offset_ray_origin(s.p, n), 1.0);
    surfaces[2u * i + 1u] = vec4f(n, 0.0);
}

// From each primary hit, a cosine-distributed direction about its normal:
// a diffuse ray (closest hit), or with shader def OCCLUSION an occlusion ray.
@compute @workgroup_size(8, 8, 1)
fn secondary(@builtin(global_invocation_id) id: vec3u) {
    if (id.x >= params.width || id.y >= params.height) {
        return;
    }
    let i = pixel(id);
    if (surfaces[2u * i].w == 0.0) {
        return;
    }
    results[i] = trace_secondary(i, 0u);
}

// The full batch has rays_per_hit = rays / hits rays from each hit, side by
// side: ray r leaves hit r / rays_per_hit with the direction of stream
// r % rays_per_hit, so stream 0 is the per-pixel kernel's ray (neighbouring
// invocations sharing an origin measured faster than neighbouring hits with
// one stream each). The dispatch is two dimensional where one row of
// workgroups cannot hold the batch.
const BATCH_GROUP: u32 = 64u;

@compute @workgroup_size(BATCH_GROUP, 1, 1)
fn batched(@builtin(global_invocation_id) id: vec3u, @builtin(num_workgroups) groups: vec3u) {
    let r = id.y * groups.x * BATCH_GROUP + id.x;
    if (r >= params.rays) {
        return;
    }
    let rays_per_hit = params.rays / params.hits;
    batch_results[r] = trace_secondary(hit_pixels[r / rays_per_hit], r % rays_per_hit);
}

fn trace_secondary(i: u32, stream: u32) -> f32 {
    var rng = rng_init(i, stream, params.seed);
    let d = frame_to_world(frame_from_normal(surfaces[2u * i + 1u].xyz), cosine_hemisphere(next_2d(&rng)));
#ifdef OCCLUSION
    return select(0.0, 1.0, trace_occluded(surfaces[2u * i].xyz, d, F32_MAX));
#else
    return trace_closest(surfaces[2u * i].xyz, d, F32_MAX, false).t;
#endif
}
