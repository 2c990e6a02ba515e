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
    _pad_a: u32,
    _pad_b: u32,
}

@group(2) @binding(0) var<uniform> frame: FrameParams;
