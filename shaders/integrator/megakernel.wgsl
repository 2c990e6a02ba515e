// Megakernel path tracer: one invocation traces whole paths for one pixel,
// `samples_per_pass` of them, and adds them to the film. The per-vertex work
// is integrator/path.wgsl's, shared with the wavefront integrator.
// Shader defs: NEXT_EVENT_ESTIMATION (light sampling + MIS; off when the scene
// has no lights or for the BSDF-sampling-only reference); ADAPTIVE (the
// pass's pixels come from the active-pixel list, frame.wgsl's pass_pixel).

#import caustic::rng::{rng_init, next_2d}
#import caustic::film::{PixelAccumulator, accumulator_new, accumulator_add, accumulator_merge, film_commit, film_count_rays}
#import caustic::frame::{frame, pass_pixel, NO_PIXEL}
#import caustic::path::{path_start, path_trace}

var<private> rays_traced: u32;
var<private> shadow_rays_traced: u32;

// Samples first, first + step, ... of the pass for one pixel.
fn trace_samples(pixel: u32, first: u32, step: u32) -> PixelAccumulator {
    let x = pixel % frame.width;
    let y = pixel / frame.width;
    var acc = accumulator_new();
    for (var i = first; i < frame.samples_per_pass; i += step) {
        var rng = rng_init(pixel, frame.sample_offset + i, frame.seed);
        // Box filter: uniform jitter inside the pixel.
        let jitter = next_2d(&rng);
        let film = (vec2f(f32(x), f32(y)) + jitter) / vec2f(f32(frame.width), f32(frame.height));
        var p = path_start(film, &rng);
        let rays = path_trace(&p, &rng);
        rays_traced += rays.x + rays.y;
        shadow_rays_traced += rays.y;
        accumulator_add(&acc, p.radiance, p.aov);
    }
    return acc;
}

#ifdef ADAPTIVE
// Under adaptive sampling a pass may list few pixels: `frame.sample_lanes`
// invocations of a workgroup share each pixel's samples (lane l takes the
// pass's samples l, l + lanes, ...) and add them up here, so the GPU stays
// busy as tiles stop (src/integrator/megakernel.rs chooses the lanes).
const GROUP_SIZE: u32 = #{TILE_WIDTH}u * #{TILE_HEIGHT}u;
var<workgroup> lane_sums: array<PixelAccumulator, GROUP_SIZE>;

// A workgroup covers 1/lanes of a tile of the pass's pixel slots (the
// dispatch has lanes times the tiles across), each slot `lanes` invocations.
@compute @workgroup_size(#{TILE_WIDTH}, #{TILE_HEIGHT}, 1)
fn render(@builtin(workgroup_id) group: vec3u, @builtin(local_invocation_index) local: u32) {
    let lanes = frame.sample_lanes;
    let lane = local % lanes;
    let slot = (group.x % lanes) * (GROUP_SIZE / lanes) + local / lanes;
    let sx = (group.x / lanes) * #{TILE_WIDTH}u + slot % #{TILE_WIDTH}u;
    let sy = group.y * #{TILE_HEIGHT}u + slot / #{TILE_WIDTH}u;
    var pixel = NO_PIXEL;
    if (sx < frame.width && sy < frame.band_rows) {
        pixel = pass_pixel(sy * frame.width + sx);
    }
    rays_traced = 0u;
    shadow_rays_traced = 0u;
    var acc = accumulator_new();
    if (pixel != NO_PIXEL) {
        acc = trace_samples(pixel, lane, lanes);
    }
    lane_sums[local] = acc;
    workgroupBarrier();
    for (var stride = lanes / 2u; stride > 0u; stride /= 2u) {
        if (lane < stride) {
            lane_sums[local] = accumulator_merge(lane_sums[local], lane_sums[local + stride]);
        }
        workgroupBarrier();
    }
    if (lane == 0u && pixel != NO_PIXEL) {
        film_commit(pixel, lane_sums[local], rays_traced, shadow_rays_traced);
    } else {
        film_count_rays(rays_traced, shadow_rays_traced);
    }
}
#else
@compute @workgroup_size(#{TILE_WIDTH}, #{TILE_HEIGHT}, 1)
fn render(@builtin(global_invocation_id) id: vec3u) {
    let x = id.x;
    let y = frame.band_start + id.y;
    if (x >= frame.width || id.y >= frame.band_rows || y >= frame.height) {
        return;
    }
    rays_traced = 0u;
    shadow_rays_traced = 0u;
    let pixel = y * frame.width + x;
    film_commit(pixel, trace_samples(pixel, 0u, 1u), rays_traced, shadow_rays_traced);
}
#endif
