#define_import_path caustic::shading

#import caustic::material::{Material, NO_TEXTURE, MAT_GLTF_PBR, MATERIAL_EMISSION_VERTEX_COLORED}
#import caustic::surface::SurfaceHit
#import caustic::texture::sample_texture
#import caustic::scene::{materials, material_layers, texture_slots}

// Material `index`'s parameters at a surface point: its factors times its
// textures and the vertex colour (glTF's rules), and the normal-mapped
// shading normal.
fn material_at(index: u32, s: ptr<function, SurfaceHit>) -> Material {
    let r = materials[index];
    var m = Material(r.base, r.kind, r.emission, r.ior, r.specular_color, r.specular, r.metallic,
        r.alpha, r.transmission, 0.0, r.absorption, r.volume, vec3f(0.0), 0.0);
    // Each texture read is compiled in only where some material has that
    // texture (src/integrator/mod.rs's KernelVariant): the megakernel
    // carries every branch's code and registers.
#ifdef VARYING_EMISSION
    if (r.textures.w != NO_TEXTURE) {
        m.emission *= sample_texture(r.textures.w, (*s).uv_main, (*s).uv_second).rgb;
    }
    if ((r.flags & MATERIAL_EMISSION_VERTEX_COLORED) != 0u) {
        m.emission *= (*s).color.rgb;
    }
#endif
    if (m.kind != MAT_GLTF_PBR) {
        return m;
    }
    m.base *= (*s).color.rgb;
#ifdef BASE_TEXTURES
    if (r.textures.x != NO_TEXTURE) {
        m.base *= sample_texture(r.textures.x, (*s).uv_main, (*s).uv_second).rgb;
    }
    if (r.textures.y != NO_TEXTURE) {
        let mr = sample_texture(r.textures.y, (*s).uv_main, (*s).uv_second);
        m.metallic *= mr.b;
        let roughness = sqrt(m.alpha) * mr.g;
        m.alpha = roughness * roughness;
    }
#endif
#ifdef TRANSMISSION
    if (r.transmission_texture != NO_TEXTURE) {
        m.transmission *= sample_texture(r.transmission_texture, (*s).uv_main, (*s).uv_second).r;
    }
#else
    // No surface of the scene transmits: the lobe folds away at compile time.
    m.transmission = 0.0;
#endif
#ifdef SPECULAR_TEXTURES
    let layers = material_layers[index];
    if (layers.specular_texture != NO_TEXTURE) {
        m.specular *= sample_texture(layers.specular_texture, (*s).uv_main, (*s).uv_second).a;
    }
    if (layers.specular_color_texture != NO_TEXTURE) {
        m.specular_color *= sample_texture(layers.specular_color_texture, (*s).uv_main, (*s).uv_second).rgb;
    }
#endif
#ifdef CLEARCOAT
    let coat = material_layers[index];
    m.clearcoat = coat.clearcoat;
    m.clearcoat_alpha = coat.clearcoat_alpha;
    if (m.clearcoat > 0.0) {
        if (coat.clearcoat_texture != NO_TEXTURE) {
            m.clearcoat *= sample_texture(coat.clearcoat_texture, (*s).uv_main, (*s).uv_second).r;
        }
        if (coat.clearcoat_roughness_texture != NO_TEXTURE) {
            let roughness = sqrt(m.clearcoat_alpha) * sample_texture(coat.clearcoat_roughness_texture, (*s).uv_main, (*s).uv_second).g;
            m.clearcoat_alpha = roughness * roughness;
        }
        // The coat's normal comes from the geometry (or its own map), not
        // from the base's normal map below.
        m.coat_normal = (*s).ns;
        if (coat.clearcoat_normal_texture != NO_TEXTURE) {
            m.coat_normal = normal_mapped(coat.clearcoat_normal_texture, s);
        }
    }
#endif
#ifdef NORMAL_MAPS
    if (r.textures.z != NO_TEXTURE) {
        (*s).ns = normal_mapped(r.textures.z, s);
    }
#endif
    return m;
}

// Tangent-space normal map: +x along the tangent, +y along the bitangent
// cross(n, t) * w, +z the shading normal (glTF's rule). The tangent is the
// vertices' (the file's TANGENT, else MikkTSpace from the loader); without
// one, the triangle's dp/du, with +y along -dp/dv (glTF's v runs down the
// image while the map's +y points up).
fn normal_mapped(slot: u32, s: ptr<function, SurfaceHit>) -> vec3f {
    let n = (*s).ns;
    let has_tangent = dot((*s).tangent.xyz, (*s).tangent.xyz) > 0.0;
    let along = select((*s).dpdu, (*s).tangent.xyz, has_tangent);
    let t_raw = along - n * dot(n, along);
    if (dot(t_raw, t_raw) <= 0.0) {
        return n;
    }
    let t = normalize(t_raw);
    var b = cross(n, t);
    if (has_tangent) {
        b *= (*s).tangent.w;
    } else if (dot(b, -(*s).dpdv) < 0.0) {
        b = -b;
    }
    let scale = texture_slots[slot].row_u.w;
    let c = sample_texture(slot, (*s).uv_main, (*s).uv_second).xyz * 2.0 - 1.0;
    let mapped = normalize(t * (c.x * scale) + b * (c.y * scale) + n * c.z);
    return select(n, mapped, dot(mapped, mapped) > 0.0);
}
