#define_import_path caustic::geometry::vertex

#import caustic::scene::{prim_info, vertex_attributes, ATTR_NORMAL, ATTR_UV, ATTR_COLOR, ATTR_TANGENT, NO_ATTRIBUTES}

// Interpolated vertex attributes of a triangle at barycentrics (b1, b2).
struct VertexData {
    // Not normalised; zero when the primitive has no normals.
    n: vec3f,
    uv_main: vec2f,
    uv_second: vec2f,
    color: vec4f,
    // TEXCOORD_0 of the three vertices, for tangents.
    uv_a: vec2f,
    uv_b: vec2f,
    uv_c: vec2f,
    // Interpolated tangent (xyz, not normalised) and its handedness (w =
    // +-1); zero when the primitive has none.
    tangent: vec4f,
}

fn interpolate(a: vec4f, b: vec4f, c: vec4f, bary: vec2f) -> vec4f {
    return a * (1.0 - bary.x - bary.y) + b * bary.x + c * bary.y;
}

fn vertex_data(prim: u32, bary: vec2f) -> VertexData {
    var v = VertexData(vec3f(0.0), vec2f(0.0), vec2f(0.0), vec4f(1.0), vec2f(0.0), vec2f(0.0), vec2f(0.0), vec4f(0.0));
    let info = prim_info[prim];
    if (info.attributes == NO_ATTRIBUTES) {
        return v;
    }
    let has_n = (info.kind & ATTR_NORMAL) != 0u;
    let has_uv = (info.kind & ATTR_UV) != 0u;
    let has_c = (info.kind & ATTR_COLOR) != 0u;
    let has_t = (info.kind & ATTR_TANGENT) != 0u;
    let stride = u32(has_n) + u32(has_uv) + u32(has_c) + u32(has_t);
    let base = info.attributes;
    var k = 0u;
    if (has_n) {
        v.n = interpolate(vertex_attributes[base], vertex_attributes[base + stride], vertex_attributes[base + 2u * stride], bary).xyz;
        k += 1u;
    }
    if (has_uv) {
        let a = vertex_attributes[base + k];
        let b = vertex_attributes[base + stride + k];
        let c = vertex_attributes[base + 2u * stride + k];
        let uv = interpolate(a, b, c, bary);
        v.uv_main = uv.xy;
        v.uv_second = uv.zw;
        v.uv_a = a.xy;
        v.uv_b = b.xy;
        v.uv_c = c.xy;
        k += 1u;
    }
    if (has_c) {
        v.color = interpolate(vertex_attributes[base + k], vertex_attributes[base + stride + k], vertex_attributes[base + 2u * stride + k], bary);
        k += 1u;
    }
    if (has_t) {
        let t = interpolate(vertex_attributes[base + k], vertex_attributes[base + stride + k], vertex_attributes[base + 2u * stride + k], bary);
        v.tangent = vec4f(t.xyz, select(-1.0, 1.0, t.w >= 0.0));
    }
    return v;
}
