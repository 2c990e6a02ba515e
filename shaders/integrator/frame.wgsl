#define_import_path caustic::frame

#import caustic::camera::Camera
#import caustic::environment::Environment

// Per-pass parameters shared by the integrators; `GpuFrameParams` in
// src/layout/frame.rs is its twin.
struct FrameParams {
    camera: Camera,
    environment: Environment,
    width: u32,
    height: u32,
    // The pass covers rows [band_start, band_start + band_rows).
    band_start: u32,
    band_rows: u32,
    // Index of the first sample of this pass in every pixel of the band.
    sample_offset: u32,
    samples_per_pass: u32,
    seed: u32,
    // Largest number of scattering events on a path (1 = direct lighting).
    max_depth: u32,
    light_count: u32,
    // Russian roulette starts after this many scattering events.
    rr_start: u32,
    // Adaptive sampling (ADAPTIVE): a pass renders the pixels
    // active_pixel_list[band_start * width ..] of the `active_pixels` still
    // sampled, instead of image rows.
    active_pixels: u32,
    // Under ADAPTIVE, the megakernel's invocations per pixel (megakernel.wgsl).
    sample_lanes: u32,
}

@group(2) @binding(0) var<uniform> frame: FrameParams;
// The pixels adaptive sampling still samples, tile by tile (src/render/adaptive.rs).
@group(2) @binding(1) var<storage, read> active_pixel_list: array<u32>;

// The film pixel of a pass's pixel slot v (v = row of the band * width + x):
// the image's pixel itself, or under adaptive sampling the v-th active one
// (NO_PIXEL past the list's end).
const NO_PIXEL: u32 = 0xffffffffu;

fn pass_pixel(v: u32) -> u32 {
#ifdef ADAPTIVE
    let i = frame.band_start * frame.width + v;
    if (i >= frame.active_pixels) {
        return NO_PIXEL;
    }
    return active_pixel_list[i];
#else
    return frame.band_start * frame.width + v;
#endif
}
