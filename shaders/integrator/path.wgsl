#define_import_path caustic::path

// One path vertex at a time: what both integrators do with a ray's result.
// The megakernel calls these in a loop; the wavefront integrator calls them
// from separate kernels with the state stored between them. They draw the
// same random numbers in the same order, so both estimate the same image.

#import caustic::math::{F32_MAX, max_component, power_heuristic}
#import caustic::rng::{Rng, next_f32, next_2d}
#import caustic::camera::camera_ray
#import caustic::environment::{environment_radiance, sample_environment, environment_pdf}
#import caustic::material::{Material, MAT_DIFFUSE, MAT_GLTF_PBR}
#import caustic::bvh::{Hit, trace_closest, trace_occluded, NO_HIT}
#import caustic::surface::{SurfaceHit, surface_at}
#import caustic::shading::material_at
#import caustic::bsdf::{bsdf_eval, bsdf_sample, bsdf_is_delta}
#import caustic::lights::{pick_light_entry, is_punctual, sample_punctual, sample_area_light, light_pdf_area}
#import caustic::geometry::offset::offset_ray_origin
#import caustic::film::Aov
#import caustic::frame::frame

struct PathState {
    // The ray to trace next.
    o: vec3f,
    d: vec3f,
    // Solid-angle pdf d was sampled with (F32_MAX: a delta lobe or the camera).
    prev_pdf: f32,
    throughput: vec3f,
    // Product of the eta^2 factors crossed, for Russian roulette.
    eta_scale: f32,
    radiance: vec3f,
    // Scattering events so far.
    depth: u32,
    alive: bool,
    // The AOVs are taken at the first non-delta vertex, tinted by the delta
    // chain before it; `aov_open` until then.
    aov: Aov,
    aov_open: bool,
    aov_tint: vec3f,
    // Absorption coefficient of the medium the ray travels through (0 in
    // the air; set when it refracts into a solid, cleared when it leaves:
    // solids nested in solids are not tracked).
    medium: vec3f,
}

// A next-event estimation shadow ray; `contribution` is added to the path's
// radiance when nothing blocks [o, o + t_max d).
struct ShadowRay {
    o: vec3f,
    t_max: f32,
    d: vec3f,
    traced: bool,
    contribution: vec3f,
}

fn no_shadow_ray() -> ShadowRay {
    return ShadowRay(vec3f(0.0), 0.0, vec3f(0.0), false, vec3f(0.0));
}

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

// A camera path through film position `film` (in [0, 1)^2).
fn path_start(film: vec2f, rng: ptr<function, Rng>) -> PathState {
    let ray = camera_ray(frame.camera, film, next_2d(rng));
    return PathState(
        ray.o, ray.d, F32_MAX, vec3f(1.0), 1.0, vec3f(0.0), 0u, true,
        Aov(vec3f(0.0), 0.0, vec3f(0.0)), true, vec3f(1.0), vec3f(0.0)
    );
}

// Beer-Lambert: the fraction of light kept over distance t. A clear channel
// keeps all of it even at t = F32_MAX, where compilers that fold exp into
// exp2(x log2 e) would compute 0 * inf.
fn transmittance(medium: vec3f, t: f32) -> vec3f {
    return select(exp(-medium * t), vec3f(1.0), medium == vec3f(0.0));
}

// The medium on wi's side of the surface, for a path in `medium` arriving
// from wo: crossing a solid's boundary enters or leaves the solid.
fn medium_towards(medium: vec3f, m: Material, ng: vec3f, wo: vec3f, wi: vec3f) -> vec3f {
    let from_outside = dot(wo, ng) > 0.0;
    if (m.volume == 0u || from_outside == (dot(wi, ng) > 0.0)) {
        return medium;
    }
    return select(vec3f(0.0), m.absorption, from_outside);
}

// The ray left the scene: add the environment (MIS-weighted against its
// light sampling) and end the path.
fn path_miss(p: ptr<function, PathState>) {
    let d = (*p).d;
#ifdef ABSORBING_MEDIA
    (*p).throughput *= transmittance((*p).medium, F32_MAX);
#endif
    let env = environment_radiance(frame.environment, d);
    if ((*p).aov_open) {
        (*p).aov.albedo = (*p).aov_tint * min(env, vec3f(1.0));
    }
    var w = 1.0;
#ifdef NEXT_EVENT_ESTIMATION
    let p_env = environment_pick_probability();
    if (p_env > 0.0 && (*p).prev_pdf < F32_MAX) {
        w = power_heuristic((*p).prev_pdf, p_env * environment_pdf(frame.environment, d));
    }
#endif
    (*p).radiance += (*p).throughput * env * w;
    (*p).alive = false;
}

#ifdef NEXT_EVENT_ESTIMATION
// One light sample (an area light or the environment map) as a shadow ray
// carrying its MIS-weighted contribution, before the path throughput.
fn sample_direct(s: SurfaceHit, m: Material, wo: vec3f, rng: ptr<function, Rng>) -> ShadowRay {
    let p_env = environment_pick_probability();
    let u_pick = next_f32(rng);
    let u = next_2d(rng);
    if (u_pick < p_env) {
        let es = sample_environment(frame.environment, u);
        let pdf_env = p_env * es.pdf;
        if (pdf_env <= 0.0) {
            return no_shadow_ray();
        }
        let fe = bsdf_eval(m, wo, es.dir, s.ng, s.ns);
        if (fe.w <= 0.0) {
            return no_shadow_ray();
        }
        let o = offset_ray_origin(s.p, towards(s.ng, es.dir));
        return ShadowRay(o, F32_MAX, es.dir, true, fe.xyz * es.radiance * (power_heuristic(pdf_env, fe.w) / pdf_env));
    }
    let entry = pick_light_entry((u_pick - p_env) / (1.0 - p_env), frame.light_count);
#ifdef PUNCTUAL_LIGHTS
    if (is_punctual(entry)) {
        // A delta light: no MIS, BSDF sampling never reaches it.
        let ps = sample_punctual(entry, s.p);
        let fe = bsdf_eval(m, wo, ps.wi, s.ng, s.ns);
        let contribution = fe.xyz * ps.irradiance / (1.0 - p_env);
        if (max_component(contribution) <= 0.0) {
            return no_shadow_ray();
        }
        let origin = offset_ray_origin(s.p, towards(s.ng, ps.wi));
        if (ps.distance == F32_MAX) {
            return ShadowRay(origin, F32_MAX, ps.wi, true, contribution);
        }
        return ShadowRay(origin, 1.0, s.p + ps.wi * ps.distance - origin, true, contribution);
    }
#endif
    let ls = sample_area_light(entry, u);
    let to_light = ls.p - s.p;
    let dist2 = dot(to_light, to_light);
    if (dist2 <= 0.0) {
        return no_shadow_ray();
    }
    let wi = to_light * inverseSqrt(dist2);
    let cos_light = -dot(ls.n, wi);
    if (cos_light <= 0.0) {
        return no_shadow_ray();
    }
    let fe = bsdf_eval(m, wo, wi, s.ng, s.ns);
    if (fe.w <= 0.0) {
        return no_shadow_ray();
    }
    let origin = offset_ray_origin(s.p, towards(s.ng, wi));
    let target_point = offset_ray_origin(ls.p, ls.n);
    let pdf_light = (1.0 - p_env) * ls.pdf_area * dist2 / cos_light;
    return ShadowRay(origin, 1.0, target_point - origin, true, fe.xyz * ls.radiance * (power_heuristic(pdf_light, fe.w) / pdf_light));
}
#endif

// The ray hit surface `s` with material `m`: record the AOVs, add its
// emission, and pick a light sample, returned as a shadow ray for the caller
// to trace before `path_bounce` (so that the shadow ray is not kept live in
// registers through BSDF sampling). Ends the path at max_depth.
fn path_hit(p: ptr<function, PathState>, rng: ptr<function, Rng>, hit: Hit, s: SurfaceHit, m: Material) -> ShadowRay {
    let wo = -(*p).d;
#ifdef ABSORBING_MEDIA
    (*p).throughput *= transmittance((*p).medium, hit.t);
#endif
    if ((*p).depth == 0u) {
        (*p).aov.depth = hit.t;
    }
    if ((*p).aov_open && !bsdf_is_delta(m)) {
        (*p).aov_open = false;
        let albedo = select(vec3f(0.0), m.base, m.kind == MAT_DIFFUSE || m.kind == MAT_GLTF_PBR);
        (*p).aov.albedo = (*p).aov_tint * albedo;
        (*p).aov.normal = select(-s.ns, s.ns, dot(s.ns, wo) >= 0.0);
    }
    // Emitters are one-sided: they emit towards their front (ng) side only.
    let cos_emit = dot(s.ng, wo);
    if (cos_emit > 0.0 && max_component(m.emission) > 0.0) {
        var w = 1.0;
#ifdef NEXT_EVENT_ESTIMATION
        if ((*p).prev_pdf < F32_MAX) {
            let pdf_light = (1.0 - environment_pick_probability()) * light_pdf_area(hit.prim, s.p_obj) * hit.t * hit.t / cos_emit;
            w = power_heuristic((*p).prev_pdf, pdf_light);
        }
#endif
        (*p).radiance += (*p).throughput * m.emission * w;
    }
    if ((*p).depth >= frame.max_depth) {
        (*p).alive = false;
        return no_shadow_ray();
    }
    var shadow = no_shadow_ray();
#ifdef NEXT_EVENT_ESTIMATION
    if (!bsdf_is_delta(m)) {
        shadow = sample_direct(s, m, wo, rng);
        shadow.contribution *= (*p).throughput;
#ifdef ABSORBING_MEDIA
        // Direction times t_max is the whole segment (unit direction for
        // distant lights, which t_max = F32_MAX puts at infinity).
        let medium = medium_towards((*p).medium, m, s.ng, wo, shadow.d);
        shadow.contribution *= transmittance(medium, shadow.t_max * length(shadow.d));
#endif
    }
#endif
    return shadow;
}

// After `path_hit` (for a path it left alive): sample the BSDF for the next
// ray and apply Russian roulette, or end the path.
fn path_bounce(p: ptr<function, PathState>, rng: ptr<function, Rng>, s: SurfaceHit, m: Material) {
    let wo = -(*p).d;
    let u_lobe = next_f32(rng);
    let bs = bsdf_sample(m, wo, s.ng, s.ns, next_2d(rng), u_lobe);
    if (bs.pdf <= 0.0) {
        (*p).alive = false;
        return;
    }
    (*p).throughput *= bs.weight;
    if ((*p).aov_open) {
        (*p).aov_tint *= bs.weight * bs.eta_scale;
    }
    (*p).eta_scale *= bs.eta_scale;
    (*p).prev_pdf = bs.pdf;
    (*p).depth += 1u;
    // Unbiased Russian roulette on the throughput without the 1/eta^2 factor.
    if ((*p).depth >= frame.rr_start) {
        let survive = min(max_component((*p).throughput * (*p).eta_scale), 1.0);
        let u_rr = next_f32(rng);
        if (survive < 1.0) {
            if (u_rr >= max(survive, 0.05)) {
                (*p).alive = false;
                return;
            }
            (*p).throughput /= max(survive, 0.05);
        }
    }
    if (max_component((*p).throughput) <= 0.0) {
        (*p).alive = false;
        return;
    }
    (*p).o = offset_ray_origin(s.p, towards(s.ng, bs.wi));
    (*p).d = bs.wi;
#ifdef ABSORBING_MEDIA
    (*p).medium = medium_towards((*p).medium, m, s.ng, wo, bs.wi);
#endif
}

// Traces path p to its end, one vertex after another, each shadow ray right
// after its light sample: the megakernel's loop and the wavefront's tail.
// Returns (extension rays, shadow rays) traced.
fn path_trace(p: ptr<function, PathState>, rng: ptr<function, Rng>) -> vec2u {
    var rays = vec2u(0u);
    loop {
        let hit = trace_closest((*p).o, (*p).d, F32_MAX, (*p).depth == 0u);
        rays.x += 1u;
        if (hit.prim == NO_HIT) {
            path_miss(p);
            break;
        }
        var s = surface_at(hit, (*p).o, (*p).d);
        let m = material_at(s.material, &s);
        let shadow = path_hit(p, rng, hit, s, m);
        if (shadow.traced) {
            rays.y += 1u;
            if (!trace_occluded(shadow.o, shadow.d, shadow.t_max)) {
                (*p).radiance += shadow.contribution;
            }
        }
        if (!(*p).alive) {
            break;
        }
        path_bounce(p, rng, s, m);
        if (!(*p).alive) {
            break;
        }
    }
    return rays;
}
