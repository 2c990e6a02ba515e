#define_import_path caustic::geometry::ray_key

// The sort key of ray reordering (Garanzha and Loop 2010; Meister et al.
// 2020, "On Ray Reordering Techniques for Faster GPU Ray Tracing"): the
// direction's cell (8x8 of the octahedral map) above the origin's Morton
// cell (8x8x8 of the scene's box), so rays sorted by key that share a
// workgroup leave nearby points in similar directions and walk the same
// nodes. A counting sort over RAY_KEY_BINS bins sorts by it in one pass.
const RAY_KEY_BINS: u32 = 32768u;

// Bits 0-2 of v at bits 0, 3 and 6.
fn spread_3_bits(v: u32) -> u32 {
    return (v & 1u) | ((v & 2u) << 2u) | ((v & 4u) << 4u);
}

fn ray_key(o: vec3f, d: vec3f, box_lo: vec3f, box_hi: vec3f) -> u32 {
    let unit = (o - box_lo) / max(box_hi - box_lo, vec3f(1e-30));
    let cell = vec3u(clamp(unit * 8.0, vec3f(0.0), vec3f(7.0)));
    let morton = spread_3_bits(cell.x) | (spread_3_bits(cell.y) << 1u) | (spread_3_bits(cell.z) << 2u);
    let p = d.xy / max(abs(d.x) + abs(d.y) + abs(d.z), 1e-30);
    let sign = select(vec2f(-1.0), vec2f(1.0), p >= vec2f(0.0));
    let folded = select(p, (1.0 - abs(p.yx)) * sign, d.z < 0.0);
    let dir = vec2u(clamp((folded * 0.5 + 0.5) * 8.0, vec2f(0.0), vec2f(7.0)));
    // The mask keeps a NaN's key, whatever the conversion made of it, a bin.
    return (((dir.y * 8u + dir.x) << 9u) | morton) & (RAY_KEY_BINS - 1u);
}
