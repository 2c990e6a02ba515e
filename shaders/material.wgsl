#define_import_path caustic::material

// One definition shared by the BSDFs, the lights and src/layout/materials.rs.
const MAT_DIFFUSE: u32 = 0u;
// Perfect mirror tinted by `base`.
const MAT_MIRROR: u32 = 1u;
// Perfect mirror with Schlick Fresnel, F0 = `base` (glTF metallic 1, roughness 0).
const MAT_MIRROR_SCHLICK: u32 = 2u;
// Smooth dielectric with exact Fresnel; `base` tints both lobes.
const MAT_DIELECTRIC: u32 = 3u;
// The glTF 2.0 metallic-roughness BRDF (bsdf/gltf_pbr.wgsl).
const MAT_GLTF_PBR: u32 = 4u;

// A material as the scene stores it (src/layout/materials.rs's GpuMaterial):
// what every kind reads, and what the hit tests (coverage) and the lights
// (emission) read without shading.
struct MaterialRecord {
    base: vec3f,
    kind: u32,
    emission: vec3f,
    ior: f32,
    // KHR_materials_specular: colour and weight of the dielectric layer.
    specular_color: vec3f,
    specular: f32,
    metallic: f32,
    // GGX alpha = perceptual roughness squared.
    alpha: f32,
    // Coverage factor, and the coverage at or above which the surface is
    // there: alphaCutoff for MASK, 0 opaque, negative for BLEND (a random
    // threshold per ray).
    opacity: f32,
    alpha_cutoff: f32,
    // Transmission factor of the glTF BRDF, and the texture slot whose R
    // multiplies it.
    transmission: f32,
    transmission_texture: u32,
    // MATERIAL_* bits.
    flags: u32,
    _pad: u32,
    // Texture slots: base colour (its alpha is coverage), metallic-roughness,
    // normal, emission (NO_TEXTURE when absent).
    textures: vec4u,
    // Beer-Lambert absorption coefficient per world unit inside the solid.
    absorption: vec3f,
    // 1 when the surface bounds a solid of index `ior`: glTF transmission
    // refracts into it (0: a thin wall).
    volume: u32,
}

// The glTF BRDF's rarer layers (GpuMaterialLayers), one per material in a
// second array, read only when shading a glTF material: kept out of the
// record so that the record, and the megakernel's registers, stay small.
struct MaterialLayers {
    // KHR_materials_clearcoat: factor (0: no coat; bsdf/clearcoat.wgsl),
    // GGX alpha, and the texture slots of factor (R), roughness (G) and the
    // coat's normal map.
    clearcoat: f32,
    clearcoat_alpha: f32,
    clearcoat_texture: u32,
    clearcoat_roughness_texture: u32,
    clearcoat_normal_texture: u32,
    // KHR_materials_specular's texture slots: weight (A), colour (RGB).
    specular_texture: u32,
    specular_color_texture: u32,
    _pad: u32,
}

// A material at a surface point (shading.wgsl's material_at): what the
// BSDFs, the media and the emitted radiance read, textures applied.
struct Material {
    base: vec3f,
    kind: u32,
    emission: vec3f,
    ior: f32,
    specular_color: vec3f,
    specular: f32,
    metallic: f32,
    alpha: f32,
    transmission: f32,
    // The coat's factor (0: none), its GGX alpha below, and its shading
    // normal in world space (zero: the shading normal).
    clearcoat: f32,
    absorption: vec3f,
    volume: u32,
    coat_normal: vec3f,
    clearcoat_alpha: f32,
}

const NO_TEXTURE: u32 = 0xffffffffu;

// The vertex colours multiply the emission (an unlit glTF surface's base colour).
const MATERIAL_EMISSION_VERTEX_COLORED: u32 = 1u;
