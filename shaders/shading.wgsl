#define_import_path caustic::shading

#import caustic::material::{Material, NO_TEXTURE, MAT_GLTF_PBR, MATERIAL_EMISSION_VERTEX_COLORED}
#import caustic::surface::SurfaceHit
#import caustic::texture::sample_texture
#import caustic::scene::texture_slots

// A material's parameters at a surface point: its factors times its textures
// and the vertex colour (glTF's rules), and the normal-mapped shading normal.
fn material_at(m_in: Material, s: ptr<function, SurfaceHit>) -> Material {
    var m = m_in;
    if (m.textures.w != NO_TEXTURE) {
        m.emission *= sample_texture(m.textures.w, (*s).uv_main, (*s).uv_second).rgb;
    }
    if ((m.flags & MATERIAL_EMISSION_VERTEX_COLORED) != 0u) {
        m.emission *= (*s).color.rgb;
    }
    if (m.kind != MAT_GLTF_PBR) {
        return m;
    }
    m.base *= (*s).color.rgb;
    if (m.textures.x != NO_TEXTURE) {
        m.base *= sample_texture(m.textures.x, (*s).uv_main, (*s).uv_second).rgb;
    }
    if (m.textures.y != NO_TEXTURE) {
        let mr = sample_texture(m.textures.y, (*s).uv_main, (*s).uv_second);
        m.metallic *= mr.b;
        let roughness = sqrt(m.alpha) * mr.g;
        m.alpha = roughness * roughness;
    }
#ifdef TRANSMISSION
    if (m.transmission_texture != NO_TEXTURE) {
        m.transmission *= sample_texture(m.transmission_texture, (*s).uv_main, (*s).uv_second).r;
    }
#else
    // No surface of the scene transmits: the lobe folds away at compile time.
    m.transmission = 0.0;
#endif
    if (m.specular_texture != NO_TEXTURE) {
        m.specular *= sample_texture(m.specular_texture, (*s).uv_main, (*s).uv_second).a;
    }
    if (m.specular_color_texture != NO_TEXTURE) {
        m.specular_color *= sample_texture(m.specular_color_texture, (*s).uv_main, (*s).uv_second).rgb;
    }
#ifdef CLEARCOAT
    if (m.clearcoat > 0.0) {
        if (m.clearcoat_texture != NO_TEXTURE) {
            m.clearcoat *= sample_texture(m.clearcoat_texture, (*s).uv_main, (*s).uv_second).r;
        }
        if (m.clearcoat_roughness_texture != NO_TEXTURE) {
            let roughness = sqrt(m.clearcoat_alpha) * sample_texture(m.clearcoat_roughness_texture, (*s).uv_main, (*s).uv_second).g;
            m.clearcoat_alpha = roughness * roughness;
        }
        // The coat's normal comes from the geometry (or its own map), not
        // from the base's normal map below.
        m.coat_normal = (*s).ns;
        if (m.clearcoat_normal_texture != NO_TEXTURE) {
            m.coat_normal = normal_mapped(m.clearcoat_normal_texture, s);
        }
    }
#else
    m.clearcoat = 0.0;
#endif
    if (m.textures.z != NO_TEXTURE) {
        (*s).ns = normal_mapped(m.textures.z, s);
    }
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
