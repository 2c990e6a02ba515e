#define_import_path caustic::lights

#import caustic::scene::{lights, prim_geometry, prim_info, materials, prim_affine, punctual_lights, PRIM_TRIANGLE, PRIM_KIND_MASK, PUNCTUAL_LIGHT, PUNCTUAL_SPOT, PUNCTUAL_DIRECTIONAL}
#import caustic::math::F32_MAX
#import caustic::material::{NO_TEXTURE, MATERIAL_EMISSION_VERTEX_COLORED}
#import caustic::geometry::vertex::vertex_data
#import caustic::texture::sample_texture
#import caustic::sampling::{uniform_sphere, uniform_triangle}
#import caustic::geometry::triangle::{triangle_edge_cross, triangle_point}
#import caustic::geometry::affine::{affine_inverse_point, affine_normal}
#import caustic::geometry::sphere::sphere_pdf_area

// Lights: every emissive triangle or sphere, sampled uniformly by area, and
// the punctual lights, all picked by emitted power from the CDF built in
// src/layout/lights.rs.
struct LightSample {
    p: vec3f,
    // Unit normal on the emitting side.
    n: vec3f,
    // Area-measure pdf including the probability of picking this light.
    pdf_area: f32,
    radiance: vec3f,
}

// Index of the first light whose inclusive CDF exceeds u.
fn pick_light(u: f32, count: u32) -> u32 {
    var lo = 0u;
    var hi = count - 1u;
    while (lo < hi) {
        let mid = (lo + hi) / 2u;
        if (lights[mid].cdf > u) {
            hi = mid;
        } else {
            lo = mid + 1u;
        }
    }
    return lo;
}


// The light entry for u: an emissive primitive, or PUNCTUAL_LIGHT | index.
fn pick_light_entry(u_pick: f32, count: u32) -> u32 {
    return lights[pick_light(u_pick, count)].prim;
}

fn is_punctual(entry: u32) -> bool {
    return (entry & PUNCTUAL_LIGHT) != 0u;
}

// What a punctual light sends to point p: the unit direction to it, the
// distance (F32_MAX for a directional light), and the irradiance it gives a
// surface facing it there, divided by the probability of picking it.
struct PunctualSample {
    wi: vec3f,
    distance: f32,
    irradiance: vec3f,
}

fn sample_punctual(entry: u32, p: vec3f) -> PunctualSample {
    let l = punctual_lights[entry & ~PUNCTUAL_LIGHT];
    if (l.kind == PUNCTUAL_DIRECTIONAL) {
        return PunctualSample(-l.direction, F32_MAX, l.intensity / l.pmf);
    }
    let to_light = l.position - p;
    let dist2 = dot(to_light, to_light);
    let distance = sqrt(dist2);
    let wi = to_light / distance;
    var falloff = 1.0 / dist2;
    if (l.range > 0.0) {
        // The extension's recommended window: smooth, zero at the range.
        let x = distance / l.range;
        let window = saturate(1.0 - x * x * x * x);
        falloff *= window * window;
    }
    if (l.kind == PUNCTUAL_SPOT) {
        let cone = saturate(dot(l.direction, -wi) * l.cone_scale + l.cone_offset);
        falloff *= cone * cone;
    }
    return PunctualSample(wi, distance, l.intensity * (falloff / l.pmf));
}

// A point on the emissive primitive `prim`, uniformly by area.
fn sample_area_light(prim: u32, u: vec2f) -> LightSample {
    let info = prim_info[prim];
    let radiance = materials[info.material].emission;
    if ((info.kind & PRIM_KIND_MASK) == PRIM_TRIANGLE) {
        let p0 = prim_geometry[3u * prim].xyz;
        let p1 = prim_geometry[3u * prim + 1u].xyz;
        let p2 = prim_geometry[3u * prim + 2u].xyz;
        let na = triangle_edge_cross(p0, p1, p2);
        let area2 = length(na);
        let bary = uniform_triangle(u);
        let p = triangle_point(p0, p1, p2, bary);
        var emitted = radiance;
#ifdef VARYING_EMISSION
        let material = materials[info.material];
        if (material.textures.w != NO_TEXTURE || (material.flags & MATERIAL_EMISSION_VERTEX_COLORED) != 0u) {
            let v = vertex_data(prim, bary);
            if (material.textures.w != NO_TEXTURE) {
                emitted *= sample_texture(material.textures.w, v.uv_main, v.uv_second).rgb;
            }
            if ((material.flags & MATERIAL_EMISSION_VERTEX_COLORED) != 0u) {
                emitted *= v.color.rgb;
            }
        }
#endif
        return LightSample(p, na / area2, info.light_pmf * 2.0 / area2, emitted);
    }
    let m = prim_affine(prim);
    let p_obj = uniform_sphere(u);
    let p = affine_inverse_point(m, p_obj);
    let n = normalize(affine_normal(m, p_obj));
    return LightSample(p, n, info.light_pmf * sphere_pdf_area(m, p_obj), radiance);
}

// Area-measure pdf with which sample_area_light would have produced point p of
// `prim` (for MIS when a BSDF-sampled ray hits an emitter). `p_obj` is the
// object-space point for spheres and ignored for triangles.
fn light_pdf_area(prim: u32, p_obj: vec3f) -> f32 {
    let info = prim_info[prim];
    if ((info.kind & PRIM_KIND_MASK) == PRIM_TRIANGLE) {
        let p0 = prim_geometry[3u * prim].xyz;
        let p1 = prim_geometry[3u * prim + 1u].xyz;
        let p2 = prim_geometry[3u * prim + 2u].xyz;
        return info.light_pmf * 2.0 / length(triangle_edge_cross(p0, p1, p2));
    }
    return info.light_pmf * sphere_pdf_area(prim_affine(prim), p_obj);
}
