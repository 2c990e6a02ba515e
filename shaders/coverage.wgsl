#define_import_path caustic::coverage

#import caustic::scene::{prim_info, materials, NO_INSTANCE}
#import caustic::material::NO_TEXTURE
#import caustic::geometry::vertex::vertex_data
#import caustic::texture::sample_texture
#import caustic::rng::pcg_hash

// Whether a ray (o, d) that hit the alpha-tested triangle `prim` at `bary`
// finds a surface there: where the coverage is at least the material's
// cutoff. BLEND compares with a hash of the ray and the primitive, uniform
// in [0, 1): stochastic transparency that keeps one seed's image
// deterministic and is the same in both integrators.
fn surface_present(prim: u32, instance: u32, bary: vec2f, o: vec3f, d: vec3f) -> bool {
    let m = materials[prim_info[select(prim, instance, instance != NO_INSTANCE)].material];
    let v = vertex_data(prim, bary);
    var alpha = m.opacity * v.color.a;
    if (m.textures.x != NO_TEXTURE) {
        alpha *= sample_texture(m.textures.x, v.uv_main, v.uv_second).a;
    }
    var threshold = m.alpha_cutoff;
    if (threshold < 0.0) {
        let h = pcg_hash(prim ^ pcg_hash(bitcast<u32>(o.x) ^ pcg_hash(bitcast<u32>(o.y) ^ pcg_hash(bitcast<u32>(o.z)
            ^ pcg_hash(bitcast<u32>(d.x) ^ pcg_hash(bitcast<u32>(d.y) ^ pcg_hash(bitcast<u32>(d.z))))))));
        threshold = f32(h >> 8u) * (1.0 / 16777216.0);
    }
    return alpha >= threshold;
}
