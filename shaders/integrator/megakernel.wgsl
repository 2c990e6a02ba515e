// Megakernel path tracer: one invocation traces whole paths for one pixel,
// `samples_per_pass` of them, and adds them to the film. The per-vertex work
// is integrator/path.wgsl's, shared with the wavefront integrator.
// Shader defs: NEXT_EVENT_ESTIMATION (light sampling + MIS; off when the scene
// has no lights or for the BSDF-sampling-only reference).

#import caustic::math::F32_MAX
#import caustic::rng::{Rng, rng_init, next_2d}
#import caustic::scene::materials
#import caustic::bvh::{trace_closest, trace_occluded, NO_HIT}
#import caustic::surface::surface_at
#import caustic::shading::material_at
#import caustic::film::{accumulator_new, accumulator_add, film_commit}
#import caustic::frame::frame
#import caustic::path::{PathState, path_start, path_miss, path_hit, path_bounce}

var<private> rays_traced: u32;
var<private> shadow_rays_traced: u32;

fn trace_path(film: vec2f, rng: ptr<function, Rng>) -> PathState {
    var p = path_start(film, rng);
    loop {
        let hit = trace_closest(p.o, p.d, F32_MAX);
        rays_traced += 1u;
        if (hit.prim == NO_HIT) {
            path_miss(&p);
            break;
        }
        var s = surface_at(hit, p.o, p.d);
        let m = material_at(materials[s.material], &s);
        let shadow = path_hit(&p, rng, hit, s, m);
        if (shadow.traced) {
            rays_traced += 1u;
            shadow_rays_traced += 1u;
            if (!trace_occluded(shadow.o, shadow.d, shadow.t_max)) {
                p.radiance += shadow.contribution;
            }
        }
        if (!p.alive) {
            break;
        }
        path_bounce(&p, rng, s, m);
        if (!p.alive) {
            break;
        }
    }
    return p;
}

// The workgroup's pixel tile: shader defs TILE_WIDTH and TILE_HEIGHT
// (src/integrator/megakernel.rs; the benchmark's tuning varies them).
@compute @workgroup_size(#{TILE_WIDTH}, #{TILE_HEIGHT}, 1)
fn render(@builtin(global_invocation_id) id: vec3u) {
    let x = id.x;
    let y = frame.band_start + id.y;
    if (x >= frame.width || id.y >= frame.band_rows || y >= frame.height) {
        return;
    }
    let pixel = y * frame.width + x;
    rays_traced = 0u;
    shadow_rays_traced = 0u;
    var acc = accumulator_new();
    for (var i = 0u; i < frame.samples_per_pass; i++) {
        var rng = rng_init(pixel, frame.sample_offset + i, frame.seed);
        // Box filter: uniform jitter inside the pixel.
        let jitter = next_2d(&rng);
        let film = (vec2f(f32(x), f32(y)) + jitter) / vec2f(f32(frame.width), f32(frame.height));
        let p = trace_path(film, &rng);
        accumulator_add(&acc, p.radiance, p.aov);
    }
    film_commit(pixel, acc, rays_traced, shadow_rays_traced);
}
