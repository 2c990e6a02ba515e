// Edge-avoiding a-trous wavelet filter (Dammertz et al. 2010) with SVGF's
// variance-scaled luminance weights (Schied et al. 2017, without the temporal
// part). One dispatch is one level: a 5x5 B3-spline kernel with holes of
// `step` pixels. The colour is demodulated irradiance (radiance / albedo);
// src/denoise/atrous.rs remodulates after the last level.

#import caustic::math::luminance

struct AtrousParams {
    width: u32,
    height: u32,
    step: u32,
    // 0: plain B3 wavelets (a Gaussian-like blur of the same footprint).
    edge_stopping: u32,
    sigma_luminance: f32,
    sigma_normal: f32,
    sigma_depth: f32,
    _pad: f32,
}

@group(0) @binding(0) var<uniform> params: AtrousParams;
// rgb: irradiance, w: variance of its luminance.
@group(0) @binding(1) var<storage, read> src: array<vec4f>;
// Two per pixel: (albedo, depth), (normal, 0).
@group(0) @binding(2) var<storage, read> guide: array<vec4f>;
@group(0) @binding(3) var<storage, read_write> dst: array<vec4f>;

const KERNEL = array<f32, 3>(0.375, 0.25, 0.0625);

@compute @workgroup_size(8, 8, 1)
fn atrous(@builtin(global_invocation_id) id: vec3u) {
    if (id.x >= params.width || id.y >= params.height) {
        return;
    }
    let p = id.y * params.width + id.x;
    let c = src[p];
    let n_p = guide[2u * p + 1u].xyz;
    let z_p = guide[2u * p].w;
    let l_p = luminance(c.rgb);
    let sigma_l = params.sigma_luminance * sqrt(max(c.w, 0.0)) + 1e-6;
    var sum = vec3f(0.0);
    var variance = 0.0;
    var weights = 0.0;
    for (var dy = -2; dy <= 2; dy++) {
        for (var dx = -2; dx <= 2; dx++) {
            let x = i32(id.x) + dx * i32(params.step);
            let y = i32(id.y) + dy * i32(params.step);
            if (x < 0 || y < 0 || x >= i32(params.width) || y >= i32(params.height)) {
                continue;
            }
            let q = u32(y) * params.width + u32(x);
            let cq = src[q];
            var w = KERNEL[abs(dx)] * KERNEL[abs(dy)];
            if (params.edge_stopping == 1u && q != p) {
                let n_q = guide[2u * q + 1u].xyz;
                let z_q = guide[2u * q].w;
                // Normals: a crease between walls stops the filter.
                let both_missed = dot(n_p, n_p) == 0.0 && dot(n_q, n_q) == 0.0;
                let w_n = select(pow(max(dot(n_p, n_q), 0.0), params.sigma_normal), 1.0, both_missed);
                // Depth, relative to the centre's and to the distance in pixels.
                let distance = f32(params.step) * f32(max(abs(dx), abs(dy)));
                let w_z = exp(-abs(z_p - z_q) / (params.sigma_depth * max(z_p, 1e-3) * distance + 1e-6));
                // Luminance, in units of the noise the renderer measured.
                let w_l = exp(-abs(l_p - luminance(cq.rgb)) / sigma_l);
                w *= w_n * w_z * w_l;
            }
            sum += w * cq.rgb;
            variance += w * w * cq.w;
            weights += w;
        }
    }
    dst[p] = vec4f(sum / weights, variance / (weights * weights));
}
