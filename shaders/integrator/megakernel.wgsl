// Megakernel path tracer: one invocation traces whole paths for one pixel,
// `samples_per_pass` of them, and adds them to the film. The per-vertex work
// is integrator/path.wgsl's, shared with the wavefront integrator.
// Shader defs: NEXT_EVENT_ESTIMATION (light sampling + MIS; off when the scene
// has no lights or for the BSDF-sampling-only reference); ADAPTIVE (the
// pass's pixels come from the active-pixel list, frame.wgsl's pass_pixel).

#import caustic::rng::{rng_init, next_2d}
#import caustic::film::{accumulator_new, accumulator_add, film_commit}
#import caustic::frame::{frame, pass_pixel, NO_PIXEL}
#import caustic::path::{path_start, path_trace}

var<private> rays_traced: u32;
var<private> shadow_rays_traced: u32;

@compute @workgroup_size(#{TILE_WIDTH}, #{TILE_HEIGHT}, 1)
fn render(@builtin(global_invocation_id) id: vec3u) {
#ifdef ADAPTIVE
    if (id.x >= frame.width || id.y >= frame.band_rows) {
        return;
    }
    let pixel = pass_pixel(id.y * frame.width + id.x);
    if (pixel == NO_PIXEL) {
        return;
    }
    let x = pixel % frame.width;
    let y = pixel / frame.width;
#else
    let x = id.x;
    let y = frame.band_start + id.y;
    if (x >= frame.width || id.y >= frame.band_rows || y >= frame.height) {
        return;
    }
    let pixel = y * frame.width + x;
#endif
    rays_traced = 0u;
    shadow_rays_traced = 0u;
    var acc = accumulator_new();
    for (var i = 0u; i < frame.samples_per_pass; i++) {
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
    film_commit(pixel, acc, rays_traced, shadow_rays_traced);
}
