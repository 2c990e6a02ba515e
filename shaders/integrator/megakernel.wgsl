// Megakernel path tracer: one invocation traces whole paths for one pixel,
// `samples_per_pass` of them, and adds them to the film.
// Shader defs: NEXT_EVENT_ESTIMATION (light sampling + MIS; off when the scene
// has no area lights or for the BSDF-sampling-only reference).

#import caustic::math::{F32_MAX, max_component, power_heuristic}
#import caustic::rng::{Rng, rng_init, next_f32, next_2d}
#import caustic::camera::camera_ray
#import caustic::environment::{environment_radiance, sample_environment, environment_pdf}
#import caustic::scene::materials
#import caustic::material::Material
#import caustic::bvh::{trace_closest, trace_occluded, NO_HIT}
#import caustic::surface::{SurfaceHit, surface_at}
#import caustic::shading::material_at
#import caustic::bsdf::{bsdf_eval, bsdf_sample, bsdf_is_delta}
#import caustic::lights::{sample_light, light_pdf_area}
#import caustic::geometry::offset::offset_ray_origin
#import caustic::film::{Aov, PixelAccumulator, accumulator_new, accumulator_add, film_commit}
#import caustic::material::{MAT_DIFFUSE, MAT_GLTF_PBR}
#import caustic::frame::frame

var<private> rays_traced: u32;
// The current path's auxiliary values, filled in by trace_path.
var<private> path_aov: Aov;

// Geometric normal turned towards direction w, for spawning rays along w.
fn towards(ng: vec3f, w: vec3f) -> vec3f {
    return select(-ng, ng, dot(ng, w) >= 0.0);
}

// Probability that next-event estimation samples the environment map rather
// than an area light: all of it without area lights, half with both.
fn environment_pick_probability() -> f32 {
    if (frame.environment.sampled == 0u) {
        return 0.0;
    }
    return select(0.5, 1.0, frame.light_count == 0u);
}

#ifdef NEXT_EVENT_ESTIMATION
// Direct light from one light sample (an area light or the environment
// map), MIS-weighted against BSDF sampling.
fn direct_light(s: SurfaceHit, m: Material, wo: vec3f, rng: ptr<function, Rng>) -> vec3f {
    let p_env = environment_pick_probability();
    let u_pick = next_f32(rng);
    let u = next_2d(rng);
    if (u_pick < p_env) {
        let es = sample_environment(frame.environment, u);
        let pdf_env = p_env * es.pdf;
        if (pdf_env <= 0.0) {
            return vec3f(0.0);
        }
        let fe = bsdf_eval(m, wo, es.dir, s.ng, s.ns);
        if (fe.w <= 0.0) {
            return vec3f(0.0);
        }
        rays_traced += 1u;
        if (trace_occluded(offset_ray_origin(s.p, towards(s.ng, es.dir)), es.dir, F32_MAX)) {
            return vec3f(0.0);
        }
        return fe.xyz * es.radiance * (power_heuristic(pdf_env, fe.w) / pdf_env);
    }
    let ls = sample_light((u_pick - p_env) / (1.0 - p_env), u, frame.light_count);
    let to_light = ls.p - s.p;
    let dist2 = dot(to_light, to_light);
    if (dist2 <= 0.0) {
        return vec3f(0.0);
    }
    let wi = to_light * inverseSqrt(dist2);
    let cos_light = -dot(ls.n, wi);
    if (cos_light <= 0.0) {
        return vec3f(0.0);
    }
    let fe = bsdf_eval(m, wo, wi, s.ng, s.ns);
    if (fe.w <= 0.0) {
        return vec3f(0.0);
    }
    let origin = offset_ray_origin(s.p, towards(s.ng, wi));
    let target_point = offset_ray_origin(ls.p, ls.n);
    rays_traced += 1u;
    if (trace_occluded(origin, target_point - origin, 1.0)) {
        return vec3f(0.0);
    }
    let pdf_light = (1.0 - p_env) * ls.pdf_area * dist2 / cos_light;
    return fe.xyz * ls.radiance * (power_heuristic(pdf_light, fe.w) / pdf_light);
}
#endif

fn trace_path(film: vec2f, rng: ptr<function, Rng>) -> vec3f {
    let lens_u = next_2d(rng);
    let ray = camera_ray(frame.camera, film, lens_u);
    var o = ray.o;
    var d = ray.d;
    var radiance = vec3f(0.0);
    var throughput = vec3f(1.0);
    var eta_scale = 1.0;
    // Solid-angle pdf of the direction d was sampled with (F32_MAX: delta/camera).
    var prev_pdf = F32_MAX;
    var depth = 0u;
    path_aov = Aov(vec3f(0.0), 0.0, vec3f(0.0));
    // The AOVs are taken at the first non-delta vertex, tinted by the delta chain before it.
    var aov_open = true;
    var aov_tint = vec3f(1.0);
    loop {
        let hit = trace_closest(o, d, F32_MAX);
        rays_traced += 1u;
        if (depth == 0u && hit.prim != NO_HIT) {
            path_aov.depth = hit.t;
        }
        if (hit.prim == NO_HIT) {
            if (aov_open) {
                path_aov.albedo = aov_tint * min(environment_radiance(frame.environment, d), vec3f(1.0));
            }
            var w = 1.0;
#ifdef NEXT_EVENT_ESTIMATION
            let p_env = environment_pick_probability();
            if (p_env > 0.0 && prev_pdf < F32_MAX) {
                w = power_heuristic(prev_pdf, p_env * environment_pdf(frame.environment, d));
            }
#endif
            radiance += throughput * environment_radiance(frame.environment, d) * w;
            break;
        }
        var s = surface_at(hit, o, d);
        let m = material_at(materials[s.material], &s);
        let wo = -d;
        if (aov_open && !bsdf_is_delta(m)) {
            aov_open = false;
            let albedo = select(vec3f(0.0), m.base, m.kind == MAT_DIFFUSE || m.kind == MAT_GLTF_PBR);
            path_aov.albedo = aov_tint * albedo;
            path_aov.normal = select(-s.ns, s.ns, dot(s.ns, wo) >= 0.0);
        }
        // Emitters are one-sided: they emit towards their front (ng) side only.
        let cos_emit = dot(s.ng, wo);
        if (cos_emit > 0.0 && max_component(m.emission) > 0.0) {
            var w = 1.0;
#ifdef NEXT_EVENT_ESTIMATION
            if (prev_pdf < F32_MAX) {
                let dist = hit.t;
                let pdf_light = (1.0 - environment_pick_probability()) * light_pdf_area(hit.prim, s.p_obj) * dist * dist / cos_emit;
                w = power_heuristic(prev_pdf, pdf_light);
            }
#endif
            radiance += throughput * m.emission * w;
        }
        if (depth >= frame.max_depth) {
            break;
        }
#ifdef NEXT_EVENT_ESTIMATION
        if (!bsdf_is_delta(m)) {
            radiance += throughput * direct_light(s, m, wo, rng);
        }
#endif
        let u_lobe = next_f32(rng);
        let bs = bsdf_sample(m, wo, s.ng, s.ns, next_2d(rng), u_lobe);
        if (bs.pdf <= 0.0) {
            break;
        }
        throughput *= bs.weight;
        if (aov_open) {
            aov_tint *= bs.weight * bs.eta_scale;
        }
        eta_scale *= bs.eta_scale;
        prev_pdf = bs.pdf;
        depth += 1u;
        // Unbiased Russian roulette on the throughput without the 1/eta^2 factor.
        if (depth >= frame.rr_start) {
            let survive = min(max_component(throughput * eta_scale), 1.0);
            let u_rr = next_f32(rng);
            if (survive < 1.0) {
                if (u_rr >= max(survive, 0.05)) {
                    break;
                }
                throughput /= max(survive, 0.05);
            }
        }
        if (max_component(throughput) <= 0.0) {
            break;
        }
        o = offset_ray_origin(s.p, towards(s.ng, bs.wi));
        d = bs.wi;
    }
    return radiance;
}

@compute @workgroup_size(8, 8, 1)
fn render(@builtin(global_invocation_id) id: vec3u) {
    let x = id.x;
    let y = frame.band_start + id.y;
    if (x >= frame.width || id.y >= frame.band_rows || y >= frame.height) {
        return;
    }
    let pixel = y * frame.width + x;
    rays_traced = 0u;
    var acc = accumulator_new();
    for (var i = 0u; i < frame.samples_per_pass; i++) {
        var rng = rng_init(pixel, frame.sample_offset + i, frame.seed);
        // Box filter: uniform jitter inside the pixel.
        let jitter = next_2d(&rng);
        let film = (vec2f(f32(x), f32(y)) + jitter) / vec2f(f32(frame.width), f32(frame.height));
        let radiance = trace_path(film, &rng);
        accumulator_add(&acc, radiance, path_aov);
    }
    film_commit(pixel, acc, rays_traced);
}
