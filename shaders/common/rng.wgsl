#define_import_path caustic::rng

// Counter-based seeding + PCG32 stream (O'Neill 2014; the RXS-M-XS output of
// Jarzynski & Olano 2020, "Hash Functions for GPU Rendering"). Every
// (pixel, sample index, seed) triple gets its own decorrelated stream, so the
// image is deterministic for a seed whatever the pass/tile schedule was.
struct Rng {
    state: u32,
}

fn pcg_hash(v: u32) -> u32 {
    let state = v * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

fn rng_init(pixel: u32, sample_index: u32, seed: u32) -> Rng {
    return Rng(pcg_hash(pixel ^ pcg_hash(sample_index ^ pcg_hash(seed))));
}

fn next_u32(rng: ptr<function, Rng>) -> u32 {
    let state = (*rng).state;
    (*rng).state = state * 747796405u + 2891336453u;
    let word = ((state >> ((state >> 28u) + 4u)) ^ state) * 277803737u;
    return (word >> 22u) ^ word;
}

// Uniform in [0, 1): the top 24 bits, so 1.0 is never returned.
fn next_f32(rng: ptr<function, Rng>) -> f32 {
    return f32(next_u32(rng) >> 8u) * (1.0 / 16777216.0);
}

fn next_2d(rng: ptr<function, Rng>) -> vec2f {
    let x = next_f32(rng);
    let y = next_f32(rng);
    return vec2f(x, y);
}
