#define_import_path caustic::texture

#import caustic::scene::{texels, texture_slots, TextureSlot}

// Texture lookups from the texel buffer (no binding arrays: lavapipe and
// WebGPU's defaults have none). Bilinear filtering of mip level 0, with the
// sampler's wrap modes; sRGB slots are decoded before filtering. UV (0, 0)
// is the image's top-left corner, as glTF defines it.

fn wrap_index(i: i32, n: i32, mode: u32) -> i32 {
    if (mode == 1u) {
        return clamp(i, 0, n - 1);
    }
    if (mode == 2u) {
        let period = 2 * n;
        let p = ((i % period) + period) % period;
        return select(p, period - 1 - p, p >= n);
    }
    return ((i % n) + n) % n;
}

fn srgb_to_linear(c: vec3f) -> vec3f {
    let low = c / 12.92;
    let high = pow((c + 0.055) / 1.055, vec3f(2.4));
    return select(high, low, c <= vec3f(0.04045));
}

fn fetch(s: TextureSlot, x: i32, y: i32) -> vec4f {
    let wx = wrap_index(x, i32(s.width), s.flags & 3u);
    let wy = wrap_index(y, i32(s.height), (s.flags >> 2u) & 3u);
    let t = unpack4x8unorm(texels[s.offset + u32(wy) * s.width + u32(wx)]);
    if (((s.flags >> 5u) & 1u) == 1u) {
        return vec4f(srgb_to_linear(t.rgb), t.a);
    }
    return t;
}

// The slot's UV after its texture transform.
fn slot_uv(s: TextureSlot, uv_main: vec2f, uv_second: vec2f) -> vec2f {
    let uv = vec3f(select(uv_main, uv_second, ((s.flags >> 4u) & 1u) == 1u), 1.0);
    return vec2f(dot(s.row_u.xyz, uv), dot(s.row_v.xyz, uv));
}

fn sample_texture(slot: u32, uv_main: vec2f, uv_second: vec2f) -> vec4f {
    let s = texture_slots[slot];
    let p = slot_uv(s, uv_main, uv_second) * vec2f(f32(s.width), f32(s.height)) - 0.5;
    let f = floor(p);
    let t = p - f;
    let x = i32(f.x);
    let y = i32(f.y);
    let top = mix(fetch(s, x, y), fetch(s, x + 1, y), t.x);
    let bottom = mix(fetch(s, x, y + 1), fetch(s, x + 1, y + 1), t.x);
    return mix(top, bottom, t.y);
}
