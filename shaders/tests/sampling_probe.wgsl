// Test kernels: run the renderer's own sampling routines many times and write
// the samples out, so that src/gpu/probe.rs (and the chi-square tests in
// tests/) can check their distributions on the CPU.

#import caustic::rng::{rng_init, next_f32, next_2d}
#import caustic::material::Material
#import caustic::bsdf::{bsdf_sample, bsdf_eval}
#import caustic::lights::{pick_light_entry, sample_area_light}
#import caustic::environment::{Environment, sample_environment, environment_pdf}

struct ProbeParams {
    material: Material,
    wo: vec3f,
    count: u32,
    ng: vec3f,
    seed: u32,
    ns: vec3f,
    light_count: u32,
    environment: Environment,
}

@group(1) @binding(0) var<uniform> probe: ProbeParams;
// Two vec4 per sample.
@group(1) @binding(1) var<storage, read_write> probe_out: array<vec4f>;

// (wi, pdf) and (weight, eta_scale) of one BSDF sample.
@compute @workgroup_size(64, 1, 1)
fn probe_bsdf(@builtin(global_invocation_id) id: vec3u) {
    let i = id.x;
    if (i >= probe.count) {
        return;
    }
    var rng = rng_init(i, 0u, probe.seed);
    let u_lobe = next_f32(&rng);
    let s = bsdf_sample(probe.material, probe.wo, probe.ng, probe.ns, next_2d(&rng), u_lobe);
    probe_out[2u * i] = vec4f(s.wi, s.pdf);
    probe_out[2u * i + 1u] = vec4f(s.weight, s.eta_scale);
}

// (p, pdf_area) and (n, 0) of one light sample.
@compute @workgroup_size(64, 1, 1)
fn probe_lights(@builtin(global_invocation_id) id: vec3u) {
    let i = id.x;
    if (i >= probe.count) {
        return;
    }
    var rng = rng_init(i, 0u, probe.seed);
    let u_pick = next_f32(&rng);
    let ls = sample_area_light(pick_light_entry(u_pick, probe.light_count), next_2d(&rng));
    probe_out[2u * i] = vec4f(ls.p, ls.pdf_area);
    probe_out[2u * i + 1u] = vec4f(ls.n, 0.0);
}

// bsdf_eval at the direction written in probe_out[2i]: (f * cos, pdf) into probe_out[2i + 1].
@compute @workgroup_size(64, 1, 1)
fn probe_bsdf_eval(@builtin(global_invocation_id) id: vec3u) {
    let i = id.x;
    if (i >= probe.count) {
        return;
    }
    let wi = probe_out[2u * i].xyz;
    probe_out[2u * i + 1u] = bsdf_eval(probe.material, probe.wo, wi, probe.ng, probe.ns);
}

// (dir, pdf) and (radiance, environment_pdf(dir)) of one environment sample.
@compute @workgroup_size(64, 1, 1)
fn probe_environment(@builtin(global_invocation_id) id: vec3u) {
    let i = id.x;
    if (i >= probe.count) {
        return;
    }
    var rng = rng_init(i, 0u, probe.seed);
    let es = sample_environment(probe.environment, next_2d(&rng));
    probe_out[2u * i] = vec4f(es.dir, es.pdf);
    probe_out[2u * i + 1u] = vec4f(es.radiance, environment_pdf(probe.environment, es.dir));
}
