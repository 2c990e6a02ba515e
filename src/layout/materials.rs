//! Materials: one `GpuMaterial` per scene material (its BSDF's parameters,
//! emission, coverage and texture slots), the emitted luminance lights are
//! picked by, and the surface flags the traversal checks at a hit.

use super::lights::luminance;
use super::textures::{GpuTextureSlot, NO_TEXTURE, PackedTextures, TextureSlots};
use crate::scene::{AlphaMode, Bsdf, Material, Scene};
use bytemuck::{Pod, Zeroable};
use glam::Vec3;

use super::geometry::{SURFACE_ALPHA_TESTED, SURFACE_SINGLE_SIDED};

pub const MAT_DIFFUSE: u32 = 0;
pub const MAT_MIRROR: u32 = 1;
pub const MAT_MIRROR_SCHLICK: u32 = 2;
pub const MAT_DIELECTRIC: u32 = 3;
pub const MAT_GLTF_PBR: u32 = 4;

/// `GpuMaterial::flags`: the vertex colours multiply the emission.
pub const MATERIAL_EMISSION_VERTEX_COLORED: u32 = 1;

/// `MaterialRecord` in shaders/material.wgsl: what every kind reads, and
/// what coverage tests and lights read without shading.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct GpuMaterial {
    pub base: [f32; 3],
    pub kind: u32,
    pub emission: [f32; 3],
    pub ior: f32,
    pub specular_color: [f32; 3],
    pub specular: f32,
    pub metallic: f32,
    pub alpha: f32,
    /// Coverage factor (glTF base colour alpha).
    pub opacity: f32,
    /// Coverage at or above which the surface is there: alphaCutoff for
    /// MASK, 0 for opaque, negative for BLEND (a random threshold per ray).
    pub alpha_cutoff: f32,
    /// Thin-walled transmission factor (glTF BRDF), and the texture slot
    /// whose R multiplies it.
    pub transmission: f32,
    pub transmission_texture: u32,
    /// MATERIAL_* bits.
    pub flags: u32,
    pub _pad: u32,
    /// Indices into the texture slots: base colour (whose alpha is the
    /// coverage texture's), metallic-roughness, normal, emission
    /// (NO_TEXTURE when absent).
    pub textures: [u32; 4],
    /// Beer-Lambert absorption coefficient per world unit inside the solid.
    pub absorption: [f32; 3],
    /// 1 when the surface bounds a solid of index `ior` (glTF transmission
    /// refracts instead of passing a thin wall).
    pub volume: u32,
}

/// `MaterialLayers` in shaders/material.wgsl: the glTF BRDF's rarer
/// layers, in their own array so that `GpuMaterial` (which every hit
/// loads) stays small.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct GpuMaterialLayers {
    /// KHR_materials_clearcoat's factor (0: no coat) and GGX alpha, and the
    /// texture slots of factor (R), roughness (G) and the coat's normal map.
    pub clearcoat: f32,
    pub clearcoat_alpha: f32,
    pub clearcoat_texture: u32,
    pub clearcoat_roughness_texture: u32,
    pub clearcoat_normal_texture: u32,
    /// KHR_materials_specular's texture slots: weight (A), colour (RGB).
    pub specular_texture: u32,
    pub specular_color_texture: u32,
    pub _pad: u32,
}

impl GpuMaterialLayers {
    const NONE: GpuMaterialLayers = GpuMaterialLayers {
        clearcoat: 0.0,
        clearcoat_alpha: 0.0,
        clearcoat_texture: NO_TEXTURE,
        clearcoat_roughness_texture: NO_TEXTURE,
        clearcoat_normal_texture: NO_TEXTURE,
        specular_texture: NO_TEXTURE,
        specular_color_texture: NO_TEXTURE,
        _pad: 0,
    };
}

/// `Material` in shaders/material.wgsl: a material at a surface point, as
/// the BSDFs read it (the sampling probe's input).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, PartialEq)]
pub struct GpuShadedMaterial {
    pub base: [f32; 3],
    pub kind: u32,
    pub emission: [f32; 3],
    pub ior: f32,
    pub specular_color: [f32; 3],
    pub specular: f32,
    pub metallic: f32,
    pub alpha: f32,
    pub transmission: f32,
    pub clearcoat: f32,
    pub absorption: [f32; 3],
    pub volume: u32,
    /// The coat's shading normal in world space (zero: the shading normal).
    pub coat_normal: [f32; 3],
    pub clearcoat_alpha: f32,
}

impl GpuShadedMaterial {
    /// What shaders/shading.wgsl's `material_at` makes of a material
    /// without textures, under a white vertex colour.
    pub fn untextured(m: &GpuMaterial, layers: &GpuMaterialLayers) -> Self {
        GpuShadedMaterial {
            base: m.base,
            kind: m.kind,
            emission: m.emission,
            ior: m.ior,
            specular_color: m.specular_color,
            specular: m.specular,
            metallic: m.metallic,
            alpha: m.alpha,
            transmission: m.transmission,
            clearcoat: layers.clearcoat,
            absorption: m.absorption,
            volume: m.volume,
            coat_normal: [0.0; 3],
            clearcoat_alpha: layers.clearcoat_alpha,
        }
    }
}

/// The BSDF of `bsdf` with `emission`, as a shader shading it sees it.
pub fn shaded_material(bsdf: &Bsdf, emission: Vec3) -> GpuShadedMaterial {
    GpuShadedMaterial::untextured(&gpu_material(bsdf, emission), &material_layers(bsdf))
}

/// The scene's materials as the GPU reads them, with what the rest of the
/// layout needs to know of each.
pub(super) struct MaterialTable {
    pub materials: Vec<GpuMaterial>,
    /// One per material, parallel to `materials`.
    pub layers: Vec<GpuMaterialLayers>,
    pub texture_slots: Vec<GpuTextureSlot>,
    /// Luminance of each material's emission, textures averaged in.
    pub emitted: Vec<f64>,
    /// SURFACE_* flags of each material's surfaces.
    pub surface_flags: Vec<u32>,
}

pub(super) fn lay_out(scene: &Scene, textures: &PackedTextures) -> MaterialTable {
    let mut slots = TextureSlots::new(textures);
    let mut materials = Vec::with_capacity(scene.materials.len());
    let mut layers = Vec::with_capacity(scene.materials.len());
    let mut emitted = Vec::with_capacity(scene.materials.len());
    for m in &scene.materials {
        let mut g = gpu_material(&m.bsdf, m.emission);
        let mut l = material_layers(&m.bsdf);
        (g.opacity, g.alpha_cutoff) = match m.coverage.mode {
            AlphaMode::Opaque => (1.0, 0.0),
            AlphaMode::Mask { cutoff } => (m.coverage.factor, cutoff.max(0.0)),
            AlphaMode::Blend => (m.coverage.factor, -1.0),
        };
        if m.coverage.mode != AlphaMode::Opaque {
            g.textures[0] = slots.add(&m.coverage.texture, true, 1.0);
        }
        if let Bsdf::GltfPbr(p) = &m.bsdf {
            g.textures[0] = slots.add(&p.base_color_texture, true, 1.0);
            g.textures[1] = slots.add(&p.metallic_roughness_texture, false, 1.0);
            g.transmission_texture = slots.add(&p.transmission_texture, false, 1.0);
            g.textures[2] = match &p.normal_texture {
                Some((r, scale)) => slots.add(&Some(*r), false, *scale),
                None => NO_TEXTURE,
            };
            l.specular_texture = slots.add(&p.specular_texture, false, 1.0);
            l.specular_color_texture = slots.add(&p.specular_color_texture, true, 1.0);
            if let Some(c) = &p.clearcoat {
                l.clearcoat_texture = slots.add(&c.texture, false, 1.0);
                l.clearcoat_roughness_texture = slots.add(&c.roughness_texture, false, 1.0);
                l.clearcoat_normal_texture = match &c.normal_texture {
                    Some((r, scale)) => slots.add(&Some(*r), false, *scale),
                    None => NO_TEXTURE,
                };
            }
        }
        g.textures[3] = slots.add(&m.emission_texture, true, 1.0);
        if m.emission_vertex_colored {
            g.flags |= MATERIAL_EMISSION_VERTEX_COLORED;
        }
        let mut e = m.emission;
        if let Some(r) = &m.emission_texture {
            e *= textures.mean_srgb[r.texture];
        }
        emitted.push(luminance(e));
        materials.push(g);
        layers.push(l);
    }
    if materials.is_empty() {
        materials.push(GpuMaterial::zeroed());
        layers.push(GpuMaterialLayers::NONE);
    }
    MaterialTable {
        materials,
        layers,
        texture_slots: slots.finish(),
        emitted,
        surface_flags: scene.materials.iter().map(surface_flags).collect(),
    }
}

/// The material of a BSDF and emission, without textures or coverage.
pub fn gpu_material(bsdf: &Bsdf, emission: Vec3) -> GpuMaterial {
    let simple = |base: Vec3, kind: u32, ior: f32| GpuMaterial {
        base: base.to_array(),
        kind,
        emission: emission.to_array(),
        ior,
        specular_color: [1.0; 3],
        specular: 1.0,
        metallic: 0.0,
        alpha: 1.0,
        opacity: 1.0,
        alpha_cutoff: 0.0,
        transmission: 0.0,
        transmission_texture: NO_TEXTURE,
        flags: 0,
        _pad: 0,
        textures: [NO_TEXTURE; 4],
        absorption: [0.0; 3],
        volume: 0,
    };
    match *bsdf {
        Bsdf::Diffuse { albedo } => simple(albedo, MAT_DIFFUSE, 1.0),
        Bsdf::Mirror { tint } => simple(tint, MAT_MIRROR, 1.0),
        Bsdf::MirrorSchlick { f0 } => simple(f0, MAT_MIRROR_SCHLICK, 1.0),
        Bsdf::Dielectric {
            ior,
            tint,
            attenuation,
        } => GpuMaterial {
            absorption: attenuation.coefficient().to_array(),
            volume: 1,
            ..simple(tint, MAT_DIELECTRIC, ior)
        },
        Bsdf::GltfPbr(p) => GpuMaterial {
            specular_color: p.specular_color.to_array(),
            specular: p.specular,
            metallic: p.metallic,
            alpha: p.roughness * p.roughness,
            transmission: p.transmission,
            absorption: p.volume.map_or(Vec3::ZERO, |a| a.coefficient()).to_array(),
            volume: p.volume.is_some() as u32,
            ..simple(p.base_color, MAT_GLTF_PBR, p.ior)
        },
    }
}

/// The glTF BRDF's clear coat, textures left to `lay_out`.
pub fn material_layers(bsdf: &Bsdf) -> GpuMaterialLayers {
    match bsdf {
        Bsdf::GltfPbr(p) => GpuMaterialLayers {
            clearcoat: p.clearcoat.map_or(0.0, |c| c.factor),
            clearcoat_alpha: p.clearcoat.map_or(0.0, |c| c.roughness * c.roughness),
            ..GpuMaterialLayers::NONE
        },
        _ => GpuMaterialLayers::NONE,
    }
}

/// What the traversal must check at a hit on a material's surfaces.
pub(super) fn surface_flags(m: &Material) -> u32 {
    let mut flags = 0;
    if m.coverage.mode != AlphaMode::Opaque {
        flags |= SURFACE_ALPHA_TESTED;
    }
    // Refraction and transmission leave through the back faces.
    let transmits = match &m.bsdf {
        Bsdf::Dielectric { .. } => true,
        Bsdf::GltfPbr(p) => p.transmission > 0.0,
        _ => false,
    };
    if !m.double_sided && !transmits {
        flags |= SURFACE_SINGLE_SIDED;
    }
    flags
}
