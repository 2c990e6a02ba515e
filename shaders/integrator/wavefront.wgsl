// Wavefront path tracer (Laine, Karras & Aila 2013, "Megakernels Considered
// Harmful"): path state lives in a pool of structure-of-arrays buffers and
// each stage of a bounce is its own kernel, fed by queues that kernels fill
// with atomic appends and that the next kernel consumes through an indirect
// dispatch written by a one-thread `prepare_*` kernel. Appending only live
// paths is the stream compaction; one queue and one shade kernel per material
// class is the material sorting. src/integrator/wavefront.rs records, per wave:
//
//   begin_wave, generate,
//   (extend, prepare_shade, shade per class, prepare_next, connect) per bounce,
//   finish (the few paths left after `tail_bounce` bounces), accumulate
//
// The per-vertex work is integrator/path.wgsl's, shared with the megakernel,
// and draws the same random numbers, so both estimate the same image.
//
// Shader defs: NEXT_EVENT_ESTIMATION (as the megakernel); SORT_MATERIALS
// (extend routes hits to per-class queues); NO_COMPACTION (extend runs over
// the whole wave and skips dead paths, for the ablation); SHADE_DIFFUSE,
// SHADE_SPECULAR, SHADE_PBR (the shade kernel of one class; none: all).

#import caustic::math::F32_MAX
#import caustic::rng::{Rng, rng_init, next_2d}
#import caustic::scene::{materials, prim_info}
#import caustic::material::{Material, MAT_DIFFUSE, MAT_GLTF_PBR}
#import caustic::bvh::{Hit, trace_closest, trace_occluded, NO_HIT}
#import caustic::surface::{hit_material, surface_at}
#import caustic::shading::material_at
#import caustic::film::{Aov, accumulator_new, accumulator_add, film_commit, film_count_rays}
#import caustic::frame::{frame, pass_pixel}
#import caustic::path::{PathState, path_start, path_miss, path_hit, path_bounce, path_trace}

// Paths per workgroup: shader def WAVEFRONT_GROUP (src/integrator/wavefront.rs).
const GROUP: u32 = #{WAVEFRONT_GROUP}u;

// Wave layout, written per pass by src/integrator/wavefront.rs (`GpuWaveParams`).
struct WaveParams {
    // Paths the state buffers hold.
    pool: u32,
    // A wave is `pixels_per_wave` consecutive pixels of the band times
    // `samples_per_wave` samples of each.
    pixels_per_wave: u32,
    samples_per_wave: u32,
    // Waves needed to cover the band's pixels once.
    chunks_per_round: u32,
}

@group(3) @binding(0) var<uniform> wave: WaveParams;
// Field f of path i is state[f * pool + i].
@group(3) @binding(1) var<storage, read_write> state: array<vec4f>;
// Queue q holds path indices at [q * pool, (q + 1) * pool).
@group(3) @binding(2) var<storage, read_write> queues: array<u32>;
// Queue lengths and the wave's parameters (CTRL_*).
@group(3) @binding(3) var<storage, read_write> control: array<atomic<u32>>;
// The INDIRECT buffer (ARGS_*), bound only to the one-thread kernels that
// write it: a dispatch may not read it as arguments while it is bound as storage.
@group(3) @binding(4) var<storage, read_write> dispatch_args: array<u32>;

// State fields (vec4 each).
// The AOV fields are read and written only while the path's AOVs are open
// (usually its first hit); later bounces move four vec4s, not seven.
const F_ORIGIN: u32 = 0u;       // o, prev_pdf
const F_DIRECTION: u32 = 1u;    // d, eta_scale
const F_THROUGHPUT: u32 = 2u;   // throughput, rng state
const F_RADIANCE: u32 = 3u;     // radiance, status (depth and flags)
const F_AOV_ALBEDO: u32 = 4u;   // albedo, depth
const F_AOV_NORMAL: u32 = 5u;   // normal
const F_AOV_TINT: u32 = 6u;     // tint
const F_HIT: u32 = 7u;          // t, prim, barycentrics
const F_SHADOW_ORIGIN: u32 = 8u;     // o, t_max
const F_SHADOW_DIRECTION: u32 = 9u;  // d
const F_SHADOW_CONTRIBUTION: u32 = 10u;
const F_HIT_INSTANCE: u32 = 11u;     // x: the hit's instance (Hit.instance)
const F_MEDIUM: u32 = 12u;           // absorption of the path's medium (ABSORBING_MEDIA)
// Status word: the scattering depth in the low 16 bits (Wavefront::new
// checks max_depth fits), then the flags.
const DEPTH_MASK: u32 = 0xffffu;
const FLAG_ALIVE: u32 = 0x10000u;
const FLAG_AOV_OPEN: u32 = 0x20000u;

// Queues: rays to extend (two, swapped every bounce), one per material class,
// shadow rays.
const Q_RAYS: u32 = 0u;
const Q_SHADE: u32 = 2u;
const Q_SHADOW: u32 = 5u;
const CLASS_DIFFUSE: u32 = 0u;
const CLASS_SPECULAR: u32 = 1u;
const CLASS_PBR: u32 = 2u;

// Indirect dispatch arguments (x, y, z), twins of src/integrator/wavefront.rs.
const ARGS_GENERATE: u32 = 0u;
const ARGS_EXTEND: u32 = 3u;
const ARGS_SHADE: u32 = 6u;
const ARGS_CONNECT: u32 = 15u;
const ARGS_ACCUMULATE: u32 = 18u;
// Control words.
const CTRL_RAYS_IN: u32 = 0u;
const CTRL_RAYS_OUT: u32 = 1u;
const CTRL_SHADE: u32 = 2u;
const CTRL_SHADOW: u32 = 5u;
const CTRL_PARITY: u32 = 6u;
const CTRL_WAVE_INDEX: u32 = 7u;
const CTRL_WAVE_FIRST_PIXEL: u32 = 8u;
const CTRL_WAVE_PIXELS: u32 = 9u;
const CTRL_WAVE_SAMPLE: u32 = 10u;
const CTRL_WAVE_SAMPLES: u32 = 11u;
const CTRL_WAVE_PATHS: u32 = 12u;
const CTRL_BOUNCE: u32 = 13u;
// Paths extended at bounce b, summed over waves: LIVE_PER_BOUNCE + b.
const CTRL_LIVE_PER_BOUNCE: u32 = 16u;
const LIVE_BOUNCES: u32 = 64u;

fn slot(field: u32, path: u32) -> u32 {
    return field * wave.pool + path;
}

fn ctrl(i: u32) -> u32 {
    return atomicLoad(&control[i]);
}

fn set_dispatch(args: u32, invocations: u32) {
    dispatch_args[args] = (invocations + GROUP - 1u) / GROUP;
    dispatch_args[args + 1u] = 1u;
    dispatch_args[args + 2u] = 1u;
}

fn load_path(i: u32) -> PathState {
    let a = state[slot(F_ORIGIN, i)];
    let b = state[slot(F_DIRECTION, i)];
    let c = state[slot(F_THROUGHPUT, i)];
    let r = state[slot(F_RADIANCE, i)];
    let status = bitcast<u32>(r.w);
    let aov_open = (status & FLAG_AOV_OPEN) != 0u;
    var aov = Aov(vec3f(0.0), 0.0, vec3f(0.0));
    var tint = vec3f(0.0);
    if (aov_open) {
        let albedo = state[slot(F_AOV_ALBEDO, i)];
        aov = Aov(albedo.xyz, albedo.w, state[slot(F_AOV_NORMAL, i)].xyz);
        tint = state[slot(F_AOV_TINT, i)].xyz;
    }
    var medium = vec3f(0.0);
#ifdef ABSORBING_MEDIA
    medium = state[slot(F_MEDIUM, i)].xyz;
#endif
    return PathState(
        a.xyz, b.xyz, a.w, c.xyz, b.w, r.xyz, status & DEPTH_MASK, (status & FLAG_ALIVE) != 0u,
        aov, aov_open, tint, medium
    );
}

// `aov_was_open`: the AOVs were open when the path was loaded, so they may
// have changed; closed ones are final and already stored.
fn store_path(i: u32, p: PathState, rng: Rng, aov_was_open: bool) {
    let status = p.depth | select(0u, FLAG_ALIVE, p.alive) | select(0u, FLAG_AOV_OPEN, p.aov_open);
    state[slot(F_ORIGIN, i)] = vec4f(p.o, p.prev_pdf);
    state[slot(F_DIRECTION, i)] = vec4f(p.d, p.eta_scale);
    state[slot(F_THROUGHPUT, i)] = vec4f(p.throughput, bitcast<f32>(rng.state));
    state[slot(F_RADIANCE, i)] = vec4f(p.radiance, bitcast<f32>(status));
#ifdef ABSORBING_MEDIA
    state[slot(F_MEDIUM, i)] = vec4f(p.medium, 0.0);
#endif
    if (aov_was_open) {
        state[slot(F_AOV_ALBEDO, i)] = vec4f(p.aov.albedo, p.aov.depth);
        state[slot(F_AOV_NORMAL, i)] = vec4f(p.aov.normal, 0.0);
        state[slot(F_AOV_TINT, i)] = vec4f(p.aov_tint, 0.0);
    }
}

fn load_rng(i: u32) -> Rng {
    return Rng(bitcast<u32>(state[slot(F_THROUGHPUT, i)].w));
}

fn ray_queue(parity: u32) -> u32 {
    return (Q_RAYS + parity) * wave.pool;
}

// Which shade kernel a material goes to.
fn material_class(kind: u32) -> u32 {
#ifdef SORT_MATERIALS
    if (kind == MAT_DIFFUSE) {
        return CLASS_DIFFUSE;
    }
    if (kind == MAT_GLTF_PBR) {
        return CLASS_PBR;
    }
    return CLASS_SPECULAR;
#else
    return CLASS_DIFFUSE;
#endif
}

// The queue this shade kernel consumes, and its material kind when the class
// has one, as a constant the compiler can fold through the BSDF code.
#ifdef SHADE_SPECULAR
const SHADE_CLASS: u32 = CLASS_SPECULAR;
#else
#ifdef SHADE_PBR
const SHADE_CLASS: u32 = CLASS_PBR;
#else
const SHADE_CLASS: u32 = CLASS_DIFFUSE;
#endif
#endif

fn specialised(m_in: Material) -> Material {
    var m = m_in;
#ifdef SHADE_DIFFUSE
    m.kind = MAT_DIFFUSE;
#endif
#ifdef SHADE_PBR
    m.kind = MAT_GLTF_PBR;
#endif
    return m;
}

// One thread: lays out wave number CTRL_WAVE_INDEX of the pass and resets the queues.
@compute @workgroup_size(1, 1, 1)
fn begin_wave() {
    let w = ctrl(CTRL_WAVE_INDEX);
    atomicStore(&control[CTRL_WAVE_INDEX], w + 1u);
#ifdef ADAPTIVE
    // The band's last row of the active-pixel list may be partly filled.
    let band_pixels = min(frame.width * frame.band_rows, frame.active_pixels - frame.band_start * frame.width);
#else
    let band_pixels = frame.width * frame.band_rows;
#endif
    let round = w / wave.chunks_per_round;
    let first = (w % wave.chunks_per_round) * wave.pixels_per_wave;
    let pixels = min(wave.pixels_per_wave, band_pixels - first);
    let first_sample = round * wave.samples_per_wave;
    let samples = min(wave.samples_per_wave, frame.samples_per_pass - first_sample);
    let paths = pixels * samples;
    atomicStore(&control[CTRL_WAVE_FIRST_PIXEL], first);
    atomicStore(&control[CTRL_WAVE_PIXELS], pixels);
    atomicStore(&control[CTRL_WAVE_SAMPLE], frame.sample_offset + first_sample);
    atomicStore(&control[CTRL_WAVE_SAMPLES], samples);
    atomicStore(&control[CTRL_WAVE_PATHS], paths);
    atomicStore(&control[CTRL_PARITY], 0u);
    atomicStore(&control[CTRL_BOUNCE], 0u);
    atomicStore(&control[CTRL_RAYS_IN], paths);
    atomicStore(&control[CTRL_RAYS_OUT], 0u);
    for (var c = 0u; c < 3u; c++) {
        atomicStore(&control[CTRL_SHADE + c], 0u);
    }
    atomicStore(&control[CTRL_SHADOW], 0u);
    set_dispatch(ARGS_GENERATE, paths);
    set_dispatch(ARGS_EXTEND, paths);
    set_dispatch(ARGS_ACCUMULATE, pixels);
}

// The film pixel of the wave's pixel slot k: 8x8 tiles one after the other
// when the wave covers whole tiles of the band, so that neighbouring threads
// trace neighbouring pixels as the megakernel's 8x8 workgroups do; else rows.
// Under adaptive sampling the active-pixel list is already tile by tile.
fn wave_pixel(k: u32) -> u32 {
    let first = ctrl(CTRL_WAVE_FIRST_PIXEL);
#ifdef ADAPTIVE
    return pass_pixel(first + k);
#else
    let tiled = ctrl(CTRL_WAVE_PIXELS) == frame.width * frame.band_rows
        && frame.width % 8u == 0u && frame.band_rows % 8u == 0u;
    if (!tiled) {
        return pass_pixel(first + k);
    }
    let tile = k / 64u;
    let within = k % 64u;
    let tiles_x = frame.width / 8u;
    let x = (tile % tiles_x) * 8u + within % 8u;
    let y = (tile / tiles_x) * 8u + within / 8u;
    return pass_pixel(first + y * frame.width + x);
#endif
}

// Camera rays: path j * pixels + k is sample j of the wave's pixel slot k.
@compute @workgroup_size(GROUP, 1, 1)
fn generate(@builtin(global_invocation_id) id: vec3u) {
    let t = id.x;
    if (t >= ctrl(CTRL_WAVE_PATHS)) {
        return;
    }
    let pixels = ctrl(CTRL_WAVE_PIXELS);
    let pixel = wave_pixel(t % pixels);
    var rng = rng_init(pixel, ctrl(CTRL_WAVE_SAMPLE) + t / pixels, frame.seed);
    let jitter = next_2d(&rng);
    let xy = vec2f(f32(pixel % frame.width), f32(pixel / frame.width));
    let film = (xy + jitter) / vec2f(f32(frame.width), f32(frame.height));
    store_path(t, path_start(film, &rng), rng, true);
    queues[ray_queue(0u) + t] = t;
}

// Appends are aggregated per workgroup: each thread takes a local index with
// a workgroup atomic, one thread per list reserves the group's range with a
// single global atomic, and the entries land contiguously. Besides saving
// global atomics this keeps paths that were neighbours together in the next
// queue, so the kernels reading it gather path state from few cache lines.
var<workgroup> local_counts: array<atomic<u32>, 3>;
var<workgroup> local_bases: array<u32, 3>;
const NO_LIST: u32 = 0xffffffffu;

// Called by one thread per list between two workgroup barriers.
fn reserve_range(list: u32, counter: u32) {
    let n = atomicLoad(&local_counts[list]);
    if (n > 0u) {
        local_bases[list] = atomicAdd(&control[counter], n);
    }
}

// The extension ray of path i: a miss ends the path here; a hit returns the
// material class queue it goes to, else NO_LIST.
fn extend_path(i: u32) -> u32 {
    let o = state[slot(F_ORIGIN, i)].xyz;
    let d = state[slot(F_DIRECTION, i)].xyz;
    let depth = bitcast<u32>(state[slot(F_RADIANCE, i)].w) & DEPTH_MASK;
    let hit = trace_closest(o, d, F32_MAX, depth == 0u);
    if (hit.prim == NO_HIT) {
        var p = load_path(i);
        let aov_was_open = p.aov_open;
        path_miss(&p);
        store_path(i, p, load_rng(i), aov_was_open);
        return NO_LIST;
    }
    state[slot(F_HIT, i)] = vec4f(hit.t, bitcast<f32>(hit.prim), hit.bary);
    state[slot(F_HIT_INSTANCE, i)].x = bitcast<f32>(hit.instance);
    return material_class(materials[hit_material(hit)].kind);
}

// Closest hits of the queued rays; hits go to their material's shade queue.
@compute @workgroup_size(GROUP, 1, 1)
fn extend(@builtin(global_invocation_id) id: vec3u, @builtin(local_invocation_index) lid: u32) {
    let k = id.x;
    var list = NO_LIST;
    var i = 0u;
#ifdef NO_COMPACTION
    i = k;
    if (k < ctrl(CTRL_WAVE_PATHS) && (bitcast<u32>(state[slot(F_RADIANCE, i)].w) & FLAG_ALIVE) != 0u) {
        list = extend_path(i);
    }
#else
    if (k < ctrl(CTRL_RAYS_IN)) {
        i = queues[ray_queue(ctrl(CTRL_PARITY)) + k];
        list = extend_path(i);
    }
#endif
    var local = 0u;
    if (list != NO_LIST) {
        local = atomicAdd(&local_counts[list], 1u);
    }
    workgroupBarrier();
    if (lid < 3u) {
        reserve_range(lid, CTRL_SHADE + lid);
    }
    workgroupBarrier();
    if (list != NO_LIST) {
        queues[(Q_SHADE + list) * wave.pool + local_bases[list] + local] = i;
    }
}

// One thread: dispatch sizes of the shade kernels; counts the extension rays.
@compute @workgroup_size(1, 1, 1)
fn prepare_shade() {
    for (var c = 0u; c < 3u; c++) {
        set_dispatch(ARGS_SHADE + 3u * c, ctrl(CTRL_SHADE + c));
    }
    atomicStore(&control[CTRL_SHADOW], 0u);
    let extended = ctrl(CTRL_RAYS_IN);
    let bounce = ctrl(CTRL_BOUNCE);
    if (bounce < LIVE_BOUNCES) {
        atomicAdd(&control[CTRL_LIVE_PER_BOUNCE + bounce], extended);
    }
    film_count_rays(extended, 0u);
}

const LIST_SHADOW: u32 = 0u;
const LIST_RAYS: u32 = 1u;

// Emission, a light sample and the next direction for the paths of one class.
@compute @workgroup_size(GROUP, 1, 1)
fn shade(@builtin(global_invocation_id) id: vec3u, @builtin(local_invocation_index) lid: u32) {
    let k = id.x;
    var i = 0u;
    var shadow_local = NO_LIST;
    var ray_local = NO_LIST;
    if (k < ctrl(CTRL_SHADE + SHADE_CLASS)) {
        i = queues[(Q_SHADE + SHADE_CLASS) * wave.pool + k];
        var p = load_path(i);
        let aov_was_open = p.aov_open;
        var rng = load_rng(i);
        let h = state[slot(F_HIT, i)];
        let hit = Hit(h.x, bitcast<u32>(h.y), h.zw, bitcast<u32>(state[slot(F_HIT_INSTANCE, i)].x));
        var s = surface_at(hit, p.o, p.d);
        let m = specialised(material_at(s.material, &s));
        let shadow = path_hit(&p, &rng, hit, s, m);
        if (shadow.traced) {
            state[slot(F_SHADOW_ORIGIN, i)] = vec4f(shadow.o, shadow.t_max);
            state[slot(F_SHADOW_DIRECTION, i)] = vec4f(shadow.d, 0.0);
            state[slot(F_SHADOW_CONTRIBUTION, i)] = vec4f(shadow.contribution, 0.0);
            shadow_local = atomicAdd(&local_counts[LIST_SHADOW], 1u);
        }
        if (p.alive) {
            path_bounce(&p, &rng, s, m);
        }
        if (p.alive) {
            ray_local = atomicAdd(&local_counts[LIST_RAYS], 1u);
        }
        store_path(i, p, rng, aov_was_open);
    }
    workgroupBarrier();
    if (lid == LIST_SHADOW) {
        reserve_range(LIST_SHADOW, CTRL_SHADOW);
    }
    if (lid == LIST_RAYS) {
        reserve_range(LIST_RAYS, CTRL_RAYS_OUT);
    }
    workgroupBarrier();
    if (shadow_local != NO_LIST) {
        queues[Q_SHADOW * wave.pool + local_bases[LIST_SHADOW] + shadow_local] = i;
    }
    if (ray_local != NO_LIST) {
        queues[ray_queue(1u - ctrl(CTRL_PARITY)) + local_bases[LIST_RAYS] + ray_local] = i;
    }
}

// One thread: the surviving paths become the next bounce's rays.
@compute @workgroup_size(1, 1, 1)
fn prepare_next() {
    let shadow = ctrl(CTRL_SHADOW);
    set_dispatch(ARGS_CONNECT, shadow);
    film_count_rays(shadow, shadow);
    let next = ctrl(CTRL_RAYS_OUT);
    atomicStore(&control[CTRL_RAYS_IN], next);
    atomicStore(&control[CTRL_RAYS_OUT], 0u);
    atomicStore(&control[CTRL_PARITY], 1u - ctrl(CTRL_PARITY));
    atomicStore(&control[CTRL_BOUNCE], ctrl(CTRL_BOUNCE) + 1u);
    for (var c = 0u; c < 3u; c++) {
        atomicStore(&control[CTRL_SHADE + c], 0u);
    }
#ifdef NO_COMPACTION
    set_dispatch(ARGS_EXTEND, ctrl(CTRL_WAVE_PATHS));
#else
    set_dispatch(ARGS_EXTEND, next);
#endif
}

// The paths still alive after the last wavefront bounce, traced to the end
// one path per thread as the megakernel does: by then few paths remain
// (Russian roulette), too few to fill the GPU, and each further bounce would
// cost seven dispatches. Counts its rays per workgroup.
var<workgroup> tail_rays: atomic<u32>;
var<workgroup> tail_shadow_rays: atomic<u32>;

fn finish_path(i: u32) {
    var p = load_path(i);
    let aov_was_open = p.aov_open;
    var rng = load_rng(i);
    let first_depth = p.depth;
    let rays = path_trace(&p, &rng);
    store_path(i, p, rng, aov_was_open);
    // Its extension rays were at consecutive depths from first_depth on.
    for (var j = 0u; j < rays.x && first_depth + j < LIVE_BOUNCES; j++) {
        atomicAdd(&control[CTRL_LIVE_PER_BOUNCE + first_depth + j], 1u);
    }
    atomicAdd(&tail_rays, rays.x + rays.y);
    atomicAdd(&tail_shadow_rays, rays.y);
}

@compute @workgroup_size(GROUP, 1, 1)
fn finish(@builtin(global_invocation_id) id: vec3u, @builtin(local_invocation_index) lid: u32) {
    let k = id.x;
#ifdef NO_COMPACTION
    if (k < ctrl(CTRL_WAVE_PATHS) && (bitcast<u32>(state[slot(F_RADIANCE, k)].w) & FLAG_ALIVE) != 0u) {
        finish_path(k);
    }
#else
    if (k < ctrl(CTRL_RAYS_IN)) {
        finish_path(queues[ray_queue(ctrl(CTRL_PARITY)) + k]);
    }
#endif
    workgroupBarrier();
    if (lid == 0u) {
        film_count_rays(atomicLoad(&tail_rays), atomicLoad(&tail_shadow_rays));
    }
}

// Shadow rays: an unblocked one adds its contribution.
@compute @workgroup_size(GROUP, 1, 1)
fn connect(@builtin(global_invocation_id) id: vec3u) {
    let k = id.x;
    if (k >= ctrl(CTRL_SHADOW)) {
        return;
    }
    let i = queues[Q_SHADOW * wave.pool + k];
    let o = state[slot(F_SHADOW_ORIGIN, i)];
    let d = state[slot(F_SHADOW_DIRECTION, i)].xyz;
    if (!trace_occluded(o.xyz, d, o.w)) {
        let r = state[slot(F_RADIANCE, i)];
        state[slot(F_RADIANCE, i)] = vec4f(r.xyz + state[slot(F_SHADOW_CONTRIBUTION, i)].xyz, r.w);
    }
}

// Adds each pixel's finished samples to the film, in sample order.
@compute @workgroup_size(GROUP, 1, 1)
fn accumulate(@builtin(global_invocation_id) id: vec3u) {
    let k = id.x;
    let pixels = ctrl(CTRL_WAVE_PIXELS);
    if (k >= pixels) {
        return;
    }
    var acc = accumulator_new();
    for (var j = 0u; j < ctrl(CTRL_WAVE_SAMPLES); j++) {
        let i = j * pixels + k;
        let albedo = state[slot(F_AOV_ALBEDO, i)];
        let aov = Aov(albedo.xyz, albedo.w, state[slot(F_AOV_NORMAL, i)].xyz);
        accumulator_add(&acc, state[slot(F_RADIANCE, i)].xyz, aov);
    }
    film_commit(wave_pixel(k), acc, 0u, 0u);
}
