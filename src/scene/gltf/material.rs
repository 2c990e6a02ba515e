//! glTF materials as caustic's: the exact cases as the cheaper BSDFs, the
//! rest as the metallic-roughness BRDF with its extensions.

use super::texture::{UvTransform, texture_ref};
use crate::scene::{
    AlphaMode, Attenuation, Bsdf, Clearcoat, Coverage, GltfPbr, Material, TextureRef, Warning,
    WarningKind,
};
use anyhow::{Context, Result, bail};
use glam::Vec3;
use serde_json::Value;

pub(super) fn material(
    m: &gltf::Material,
    document: &gltf::Document,
    warnings: &mut Vec<Warning>,
) -> Result<Material> {
    let name = m
        .name()
        .map(str::to_owned)
        .unwrap_or_else(|| format!("material {}", m.index().unwrap_or(0)));
    let pbr = m.pbr_metallic_roughness();
    let base = Vec3::from_slice(&pbr.base_color_factor()[..3]);
    let metallic = pbr.metallic_factor();
    let roughness = pbr.roughness_factor();
    let specular = m.specular().map_or(1.0, |s| s.specular_factor());
    let transmission = m.transmission().map_or(0.0, |t| t.transmission_factor());
    let ior = m.ior().unwrap_or(1.5);
    // A path tracer takes the thickness from the geometry itself: any
    // thickness above 0 makes the surface the boundary of a solid (ior 0,
    // F0 = 1, reflects everything: nothing enters to refract).
    let volume = match m
        .volume()
        .filter(|v| v.thickness_factor() > 0.0 && ior != 0.0)
    {
        None => None,
        Some(v) => {
            let distance = v.attenuation_distance();
            if !(distance > 0.0) {
                bail!(
                    "material `{name}`: KHR_materials_volume attenuationDistance must be above 0, got {distance}"
                );
            }
            Some(Attenuation {
                color: Vec3::from(v.attenuation_color()).clamp(Vec3::ZERO, Vec3::ONE),
                distance,
            })
        }
    };
    let emission = Vec3::from(m.emissive_factor()) * m.emissive_strength().unwrap_or(1.0);

    let specular_color = m
        .specular()
        .map_or(Vec3::ONE, |s| Vec3::from(s.specular_color_factor()));
    let info_ref = |info: Option<gltf::texture::Info>| {
        info.map(|i| {
            let transform = i.texture_transform().map(|t| UvTransform {
                offset: t.offset(),
                rotation: t.rotation(),
                scale: t.scale(),
                tex_coord: t.tex_coord(),
            });
            texture_ref(&i.texture(), i.tex_coord(), transform)
        })
    };
    let base_color_texture = info_ref(pbr.base_color_texture());
    let metallic_roughness_texture = info_ref(pbr.metallic_roughness_texture());
    let specular_texture = info_ref(m.specular().and_then(|s| s.specular_texture()));
    let specular_color_texture = info_ref(m.specular().and_then(|s| s.specular_color_texture()));
    let clearcoat = match m.extension_value("KHR_materials_clearcoat") {
        Some(ext) => clearcoat(ext, document)
            .with_context(|| format!("material `{name}`: KHR_materials_clearcoat"))?,
        None => None,
    };
    // The crate types KHR_texture_transform on plain texture infos only; a
    // normal texture's comes as JSON.
    let normal_texture = m.normal_texture().map(|n| {
        let transform = n
            .extension_value("KHR_texture_transform")
            .map(UvTransform::from_json);
        (
            texture_ref(&n.texture(), n.tex_coord(), transform),
            n.scale(),
        )
    });
    let emission_texture = info_ref(m.emissive_texture());
    let coverage = Coverage {
        mode: match m.alpha_mode() {
            gltf::material::AlphaMode::Opaque => AlphaMode::Opaque,
            gltf::material::AlphaMode::Mask => AlphaMode::Mask {
                cutoff: m.alpha_cutoff().unwrap_or(0.5),
            },
            gltf::material::AlphaMode::Blend => AlphaMode::Blend,
        },
        factor: pbr.base_color_factor()[3].clamp(0.0, 1.0),
        texture: base_color_texture,
    };
    if m.unlit() {
        // KHR_materials_unlit: the surface shows its base colour whatever
        // lights it. A path tracer's reading is a black surface emitting
        // that colour (so it also lights what faces it, as a lamp would).
        return Ok(Material {
            emission_texture: base_color_texture,
            emission_vertex_colored: true,
            coverage,
            double_sided: m.double_sided(),
            ..Material::new(
                name,
                Bsdf::Diffuse { albedo: Vec3::ZERO },
                base.max(Vec3::ZERO),
            )
        });
    }
    let textured = base_color_texture.is_some()
        || metallic_roughness_texture.is_some()
        || normal_texture.is_some()
        || specular_texture.is_some()
        || specular_color_texture.is_some()
        || clearcoat.is_some()
        || m.transmission()
            .is_some_and(|t| t.transmission_texture().is_some());
    let bsdf = if let (Some(attenuation), true) = (
        volume,
        transmission >= 1.0 && roughness == 0.0 && metallic == 0.0 && !textured,
    ) {
        // Untextured smooth glass: the cheaper exact-Fresnel dielectric.
        Bsdf::Dielectric {
            ior: ior.max(1.0),
            tint: base,
            attenuation,
        }
    } else if metallic == 1.0 && roughness == 0.0 && !textured {
        Bsdf::MirrorSchlick { f0: base }
    } else if metallic == 0.0 && specular == 0.0 && transmission == 0.0 && !textured {
        Bsdf::Diffuse { albedo: base }
    } else {
        Bsdf::GltfPbr(GltfPbr {
            base_color: base.clamp(Vec3::ZERO, Vec3::ONE),
            metallic: metallic.clamp(0.0, 1.0),
            roughness: roughness.clamp(0.0, 1.0),
            // ior 0 is glTF's "no dielectric Fresnel" limit; F0 = 1 there.
            ior: if ior == 0.0 { f32::MAX } else { ior.max(1.0) },
            specular: specular.clamp(0.0, 1.0),
            specular_color: specular_color.max(Vec3::ZERO),
            transmission: transmission.clamp(0.0, 1.0),
            transmission_texture: info_ref(m.transmission().and_then(|t| t.transmission_texture())),
            volume,
            base_color_texture,
            metallic_roughness_texture,
            normal_texture,
            specular_texture,
            specular_color_texture,
            clearcoat,
        })
    };
    if m.occlusion_texture().is_some() {
        warnings.push(Warning::new(
            WarningKind::Skipped,
            format!(
                "material `{name}`: the occlusion texture is ignored (a path tracer computes occlusion)"
            ),
        ));
    }
    Ok(Material {
        name,
        bsdf,
        emission_texture,
        emission_vertex_colored: false,
        emission: if emission.is_finite() {
            emission.max(Vec3::ZERO)
        } else {
            Vec3::ZERO
        },
        coverage,
        double_sided: m.double_sided(),
    })
}

/// KHR_materials_clearcoat from its JSON (the gltf crate does not type it);
/// None for a coat of factor 0.
fn clearcoat(ext: &Value, document: &gltf::Document) -> Result<Option<Clearcoat>> {
    let number = |key: &str, default: f32| -> Result<f32> {
        match ext.get(key) {
            None => Ok(default),
            Some(v) => v
                .as_f64()
                .filter(|x| (0.0..=1.0).contains(x))
                .map(|x| x as f32)
                .with_context(|| format!("{key}: expected a number in [0, 1], got {v}")),
        }
    };
    let factor = number("clearcoatFactor", 0.0)?;
    if factor == 0.0 {
        return Ok(None);
    }
    let texture = |key: &str| -> Result<Option<(TextureRef, f32)>> {
        let Some(info) = ext.get(key) else {
            return Ok(None);
        };
        let index = info
            .get("index")
            .and_then(Value::as_u64)
            .with_context(|| format!("{key}: no texture index"))?;
        let texture = document
            .textures()
            .nth(index as usize)
            .with_context(|| format!("{key}: no texture {index}"))?;
        let tex_coord = info.get("texCoord").and_then(Value::as_u64).unwrap_or(0) as u32;
        let transform = info
            .get("extensions")
            .and_then(|e| e.get("KHR_texture_transform"))
            .map(UvTransform::from_json);
        let scale = info.get("scale").and_then(Value::as_f64).unwrap_or(1.0) as f32;
        Ok(Some((texture_ref(&texture, tex_coord, transform), scale)))
    };
    Ok(Some(Clearcoat {
        factor,
        roughness: number("clearcoatRoughnessFactor", 0.0)?,
        texture: texture("clearcoatTexture")?.map(|(t, _)| t),
        roughness_texture: texture("clearcoatRoughnessTexture")?.map(|(t, _)| t),
        normal_texture: texture("clearcoatNormalTexture")?,
    }))
}
