//! CIS 565 materials as caustic's BSDFs (docs/scene-format.md has the table).

use super::section::Section;
use crate::scene::{Attenuation, Bsdf, GltfPbr, Material, Warning};
use anyhow::{Context, Result, bail};
use glam::Vec3;

const TYPES: &str = "Diffuse, Emitting, Specular, Refractive (or Transmissive, Glass, Dielectric), Microfacet, Metal or Plastic";

pub fn material(name: &str, mut def: Section, warnings: &mut Vec<Warning>) -> Result<Material> {
    let kind = def.string("TYPE")?;
    let rgb = |def: &mut Section, default: Option<Vec3>| -> Result<Vec3> {
        match (def.optional_vec3(&["RGB"])?, default) {
            (Some(c), _) => Ok(c.as_vec3()),
            (None, Some(d)) => Ok(d),
            (None, None) => def.vec3(&["RGB"]).map(|c| c.as_vec3()),
        }
    };
    let specular_color = |def: &mut Section| -> Result<Option<Vec3>> {
        Ok(def
            .optional_vec3(&["SPECRGB", "SPECULAR_COLOR"])?
            .map(|c| c.as_vec3()))
    };
    let roughness = |def: &mut Section| -> Result<f32> {
        let r = def.optional_number(&["ROUGHNESS"])?.unwrap_or(0.0);
        if !(0.0..=1.0).contains(&r) {
            bail!("{}: must be in [0, 1], got {r}", def.key("ROUGHNESS"));
        }
        Ok(r as f32)
    };
    let mut emission = Vec3::ZERO;
    let bsdf = match kind {
        "Diffuse" => Bsdf::Diffuse {
            albedo: rgb(&mut def, None)?,
        },
        "Emitting" => {
            emission = rgb(&mut def, None)? * def.number(&["EMITTANCE"])? as f32;
            Bsdf::Diffuse { albedo: Vec3::ZERO }
        }
        "Specular" => {
            let base = rgb(&mut def, None)?;
            let tint = specular_color(&mut def)?.unwrap_or(base);
            match roughness(&mut def)? {
                0.0 => Bsdf::Mirror { tint },
                // A rough mirror is the metal of the glTF BRDF.
                r => pbr(tint, 1.0, r, 1.5, Vec3::ONE),
            }
        }
        "Refractive" | "Transmissive" | "Glass" | "Dielectric" => {
            let tint = rgb(&mut def, Some(Vec3::ONE))?;
            let (key, ior) = def.named_number(&["IOR", "ETA"])?;
            if !(ior >= 1.0) {
                bail!("{key}: the index of refraction must be at least 1, got {ior}");
            }
            let ior = ior as f32;
            match roughness(&mut def)? {
                0.0 => Bsdf::Dielectric {
                    ior,
                    tint,
                    attenuation: Attenuation::NONE,
                },
                r => Bsdf::GltfPbr(GltfPbr {
                    transmission: 1.0,
                    volume: Some(Attenuation::NONE),
                    ..gltf_pbr(tint, 0.0, r, ior, Vec3::ONE)
                }),
            }
        }
        "Metal" | "Microfacet" | "Plastic" => {
            let default_metallic = if kind == "Metal" { 1.0 } else { 0.0 };
            let metallic = def
                .optional_number(&["METALLIC"])?
                .unwrap_or(default_metallic);
            if !(0.0..=1.0).contains(&metallic) {
                bail!("{}: must be in [0, 1], got {metallic}", def.key("METALLIC"));
            }
            let r = roughness(&mut def)?;
            let ior = match def.optional_named_number(&["IOR", "ETA"])? {
                Some((key, ior)) if !(ior >= 1.0) => {
                    bail!("{key}: the index of refraction must be at least 1, got {ior}")
                }
                Some((_, ior)) => ior as f32,
                None => 1.5,
            };
            let specular = specular_color(&mut def)?;
            if kind == "Metal" {
                // A metal's colour is its specular colour.
                let base = match specular {
                    Some(c) => c,
                    None => rgb(&mut def, None)?,
                };
                pbr(base, metallic as f32, r, ior, Vec3::ONE)
            } else {
                let base = rgb(&mut def, None)?;
                pbr(base, metallic as f32, r, ior, specular.unwrap_or(Vec3::ONE))
            }
        }
        other => bail!(
            "{}: unknown material type `{other}` (expected {TYPES})",
            def.key("TYPE")
        ),
    };
    let at = def.at.clone();
    def.finish(warnings);
    let m = Material::new(name, bsdf, emission);
    crate::scene::validate::check_material(&m).with_context(|| at)?;
    Ok(m)
}

fn pbr(base: Vec3, metallic: f32, roughness: f32, ior: f32, specular_color: Vec3) -> Bsdf {
    Bsdf::GltfPbr(gltf_pbr(base, metallic, roughness, ior, specular_color))
}

fn gltf_pbr(base: Vec3, metallic: f32, roughness: f32, ior: f32, specular_color: Vec3) -> GltfPbr {
    GltfPbr {
        specular_color: specular_color.max(Vec3::ZERO),
        ..GltfPbr::untextured(base.clamp(Vec3::ZERO, Vec3::ONE), metallic, roughness, ior)
    }
}
