// Adaptive sampling's check (src/render/adaptive.rs): each tile's estimated
// relMSE from the film's per-pixel sums and sums of squares, then the list
// of pixels of the tiles still above the noise threshold, tile by tile, for
// the integrators' next passes (frame.wgsl's pass_pixel).

// Tile side in pixels: shader def ADAPTIVE_TILE (AdaptiveSettings::tile).
const TILE: u32 = #{ADAPTIVE_TILE}u;
const TILE_PIXELS: u32 = TILE * TILE;
// The relMSE's epsilon (REL_MSE_EPSILON in src/metrics.rs): dark pixels
// count their absolute error, as the bench's relMSE does.
const REL_MSE_EPSILON: f32 = 1e-2;
const NOT_LISTED: u32 = 0xffffffffu;

struct TileParams {
    width: u32,
    height: u32,
    tiles_x: u32,
    tiles_y: u32,
    // Tiles at or below it stop; negative lists every tile. Under the image
    // goal it is the image's target, from which the check derives the tiles'.
    threshold: f32,
    // 1: the image goal (AdaptiveGoal::Image in src/render/adaptive.rs).
    image_goal: u32,
    // Samples per pixel of the tiles still sampled, and how many of them
    // came since the last check.
    spp: u32,
    added: u32,
}

@group(0) @binding(0) var<uniform> params: TileParams;
@group(0) @binding(1) var<storage, read> film_sum: array<vec4f>;
@group(0) @binding(2) var<storage, read> film_sum_sq: array<vec4f>;
// Estimated relMSE of each tile's mean (the mean over its pixels and channels).
@group(0) @binding(3) var<storage, read_write> tile_error: array<f32>;
// Where each listed tile's pixels start in active_pixels (NOT_LISTED: stopped).
@group(0) @binding(4) var<storage, read_write> tile_base: array<u32>;
// [0]: pixels listed, [1]: tiles listed, [2]: the tiles' threshold (f32 bits).
@group(0) @binding(5) var<storage, read_write> listed: array<u32, 4>;
@group(0) @binding(6) var<storage, read_write> active_pixels: array<u32>;
// Samples each tile's pixels have.
@group(0) @binding(7) var<storage, read_write> tile_samples: array<u32>;

var<workgroup> partial: array<f32, TILE_PIXELS>;

fn pixel_mean(p: u32) -> vec3f {
    let s = film_sum[p];
    return s.xyz / max(s.w, 1.0);
}

// The mean of the pixel's neighbours (4-connected, those in the image).
fn neighbour_mean(x: u32, y: u32) -> vec3f {
    var sum = vec3f(0.0);
    var n = 0.0;
    if (x > 0u) { sum += pixel_mean(y * params.width + x - 1u); n += 1.0; }
    if (x + 1u < params.width) { sum += pixel_mean(y * params.width + x + 1u); n += 1.0; }
    if (y > 0u) { sum += pixel_mean((y - 1u) * params.width + x); n += 1.0; }
    if (y + 1u < params.height) { sum += pixel_mean((y + 1u) * params.width + x); n += 1.0; }
    return sum / max(n, 1.0);
}

// The estimated relMSE of a pixel's mean: per channel the variance of the
// mean (sample variance / n) over value^2 + eps, where the value is the
// smaller of the pixel's mean and its neighbours': a rare bright sample
// inflates the pixel's own mean as much as its variance, which would hide
// it (the error it adds is relative to what the pixel converges to). A
// pixel with fewer than two samples has no estimate and counts as
// unconverged.
fn pixel_error(x: u32, y: u32) -> f32 {
    let p = y * params.width + x;
    let s = film_sum[p];
    let n = s.w;
    if (n < 2.0) {
        return 3.4e38;
    }
    let mean = s.xyz / n;
    let variance = max((film_sum_sq[p].xyz - n * mean * mean) / (n - 1.0), vec3f(0.0));
    let value = min(mean, neighbour_mean(x, y));
    let e = variance / n / (value * value + vec3f(REL_MSE_EPSILON));
    return (e.x + e.y + e.z) / 3.0;
}

fn tile_extent(tile: u32) -> vec4u {
    let x0 = (tile % params.tiles_x) * TILE;
    let y0 = (tile / params.tiles_x) * TILE;
    return vec4u(x0, y0, min(TILE, params.width - x0), min(TILE, params.height - y0));
}

// One workgroup per tile: the mean of its pixels' estimates.
@compute @workgroup_size(TILE, TILE, 1)
fn tile_errors(@builtin(workgroup_id) group: vec3u, @builtin(local_invocation_index) lid: u32, @builtin(local_invocation_id) local: vec3u) {
    let tile = group.y * params.tiles_x + group.x;
    let t = tile_extent(tile);
    var e = 0.0;
    if (local.x < t.z && local.y < t.w) {
        e = min(pixel_error(t.x + local.x, t.y + local.y), 1e30);
    }
    partial[lid] = e;
    workgroupBarrier();
    for (var stride = TILE_PIXELS / 2u; stride > 0u; stride /= 2u) {
        if (lid < stride) {
            partial[lid] += partial[lid + stride];
        }
        workgroupBarrier();
    }
    if (lid == 0u) {
        tile_error[tile] = partial[0] / f32(t.z * t.w);
    }
}

// One workgroup: the tiles above the threshold in order, and where each
// one's pixels start in the list. Each thread takes a run of consecutive
// tiles; a prefix sum of the runs' pixels places them.
const LIST_THREADS: u32 = 256u;
// Per run: (pixels, tiles) listed, then their inclusive prefix sums.
var<workgroup> runs: array<vec2u, LIST_THREADS>;
// Per run: the sums of the image goal (tile_threshold), then their total in [0].
var<workgroup> goal_sums: array<vec2f, LIST_THREADS>;

fn tile_pixels(tile: u32) -> u32 {
    let t = tile_extent(tile);
    return t.z * t.w;
}

// Under the image goal, tile j of w_j pixels and n_j samples has per-sample
// variance v_j = e_j n_j; the image's mean error sum_j w_j v_j / n_j reaches
// the target T with the fewest samples at n_j = c sqrt(v_j), c = sum_j w_j
// sqrt(v_j) / (W T). The tiles still sampled (at spp) go on while spp <
// c sqrt(v_j), that is while e_j > spp / c^2, the threshold returned; once
// the image's estimate is at T nothing goes on. `sums` holds sum_j w_j
// sqrt(v_j) and sum_j w_j e_j.
fn tile_threshold(sums: vec2f) -> f32 {
    if (params.image_goal == 0u) {
        return params.threshold;
    }
    let image_pixels = f32(params.width * params.height);
    if (sums.y <= params.threshold * image_pixels || sums.x <= 0.0) {
        return 3.4e38;
    }
    let c = sums.x / (image_pixels * params.threshold);
    return f32(params.spp) / (c * c);
}

@compute @workgroup_size(LIST_THREADS, 1, 1)
fn list_tiles(@builtin(local_invocation_index) lid: u32) {
    let tiles = params.tiles_x * params.tiles_y;
    let per_thread = (tiles + LIST_THREADS - 1u) / LIST_THREADS;
    let first = min(lid * per_thread, tiles);
    let end = min(first + per_thread, tiles);
    // The samples since the last check went to the tiles it listed.
    var sums = vec2f(0.0);
    for (var tile = first; tile < end; tile++) {
        if (tile_base[tile] != NOT_LISTED) {
            tile_samples[tile] += params.added;
        }
        let w = f32(tile_pixels(tile));
        let e = tile_error[tile];
        sums += w * vec2f(sqrt(max(e, 0.0) * f32(tile_samples[tile])), e);
    }
    goal_sums[lid] = sums;
    workgroupBarrier();
    for (var stride = LIST_THREADS / 2u; stride > 0u; stride /= 2u) {
        if (lid < stride) {
            goal_sums[lid] += goal_sums[lid + stride];
        }
        workgroupBarrier();
    }
    let threshold = tile_threshold(goal_sums[0]);
    var pixels = 0u;
    var count = 0u;
    for (var tile = first; tile < end; tile++) {
        if (tile_error[tile] > threshold) {
            pixels += tile_pixels(tile);
            count += 1u;
        }
    }
    runs[lid] = vec2u(pixels, count);
    workgroupBarrier();
    // Hillis and Steele's inclusive scan.
    for (var step = 1u; step < LIST_THREADS; step <<= 1u) {
        var earlier = vec2u(0u);
        if (lid >= step) {
            earlier = runs[lid - step];
        }
        workgroupBarrier();
        runs[lid] += earlier;
        workgroupBarrier();
    }
    var base = runs[lid].x - pixels;
    for (var tile = first; tile < end; tile++) {
        if (tile_error[tile] > threshold) {
            tile_base[tile] = base;
            base += tile_pixels(tile);
        } else {
            tile_base[tile] = NOT_LISTED;
        }
    }
    if (lid == LIST_THREADS - 1u) {
        listed[0] = runs[lid].x;
        listed[1] = runs[lid].y;
        listed[2] = bitcast<u32>(threshold);
    }
}

// One thread per pixel of the image (a workgroup per tile): a
// listed tile's pixels, row by row within it.
@compute @workgroup_size(TILE, TILE, 1)
fn list_pixels(@builtin(workgroup_id) group: vec3u, @builtin(local_invocation_id) local: vec3u) {
    let tile = group.y * params.tiles_x + group.x;
    let base = tile_base[tile];
    let t = tile_extent(tile);
    if (base == NOT_LISTED || local.x >= t.z || local.y >= t.w) {
        return;
    }
    active_pixels[base + local.y * t.z + local.x] = (t.y + local.y) * params.width + t.x + local.x;
}
