//! A scene as Mitsuba 3 would render it exactly: a JSON description of
//! Mitsuba plugins (the sensor, shapes with their BSDFs and emitters, the
//! environment, the path integrator's depth) beside one binary PLY per
//! mesh, which scripts/mitsuba-compare.py turns into `mi.load_dict`. Only
//! what both renderers compute the same way is exported: anything else
//! (the glTF BRDF, textures, alpha, media, spot lights, environment maps,
//! ellipsoids) is refused, naming the material or shape, so a comparison
//! never measures two different scenes.

use crate::scene::{AlphaMode, Bsdf, Environment, Mesh, PunctualKind, Scene, Shape, load_scene};
use anyhow::{Context, Result, bail};
use glam::DVec3;
use serde_json::{Value, json};
use std::io::Write;
use std::path::Path;

/// The image and depth the export is for (caustic's `max_depth`
/// scattering events are Mitsuba's `max_depth` + 1 path segments).
pub struct ExportSettings {
    pub width: u32,
    pub height: u32,
    pub max_depth: u32,
}

/// Loads `scene_path` and writes `scene.json` and its PLY meshes into `out`.
pub fn export_file(scene_path: &Path, settings: &ExportSettings, out: &Path) -> Result<()> {
    let (mut scene, _) = load_scene(scene_path)?;
    scene.frame_for_aspect(settings.width as f64 / settings.height as f64);
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let description = export(&scene, settings, out)?;
    let path = out.join("scene.json");
    std::fs::write(&path, serde_json::to_vec_pretty(&description)?)
        .with_context(|| format!("cannot write {}", path.display()))
}

pub fn export(scene: &Scene, settings: &ExportSettings, out: &Path) -> Result<Value> {
    let mut shapes = Vec::new();
    for (i, shape) in scene.shapes.iter().enumerate() {
        let material = &scene.materials[shape.material()];
        let at = format!("shapes[{i}] (material `{}`)", material.name);
        if material.coverage.mode != AlphaMode::Opaque {
            bail!("{at}: alpha coverage has no exact Mitsuba counterpart");
        }
        if material.emission_texture.is_some() {
            bail!("{at}: textured emission is not exported");
        }
        let bsdf = bsdf(&material.bsdf, material.double_sided).with_context(|| at.clone())?;
        let mut entry = match shape {
            Shape::Mesh {
                mesh,
                object_to_world,
                ..
            } => {
                let file = format!("mesh_{i}.ply");
                write_ply(&mesh.transformed(object_to_world), &out.join(&file))?;
                // Without vertex normals caustic shades flat; Mitsuba would
                // make smooth ones up unless told to use the faces'.
                json!({"type": "ply", "filename": file, "face_normals": mesh.normals.is_none()})
            }
            Shape::Sphere {
                object_to_world, ..
            } => {
                let (scale, _, center) = object_to_world.to_scale_rotation_translation();
                if (scale.x - scale.y).abs() > 1e-9 * scale.x
                    || (scale.x - scale.z).abs() > 1e-9 * scale.x
                {
                    bail!("{at}: an ellipsoid (Mitsuba's sphere is round)");
                }
                json!({"type": "sphere", "center": center.to_array(), "radius": scale.x.abs()})
            }
        };
        entry["bsdf"] = bsdf;
        if material.emission.max_element() > 0.0 {
            entry["emitter"] = json!({"type": "area", "radiance": material.emission.to_array()});
        }
        shapes.push(entry);
    }
    let mut emitters = Vec::new();
    for light in &scene.lights {
        match light.kind {
            PunctualKind::Point if light.range.is_none() => emitters.push(json!({
                "type": "point",
                "position": light.position.to_array(),
                "intensity": light.intensity.to_array(),
            })),
            _ => bail!(
                "light `{}`: only point lights without a range are exported",
                light.name
            ),
        }
    }
    match &scene.environment {
        Environment::None => {}
        Environment::Constant(c) => {
            emitters.push(json!({"type": "constant", "radiance": c.to_array()}))
        }
        Environment::Map(_) => bail!("environment maps are not exported"),
    }
    let c = &scene.camera;
    Ok(json!({
        "sensor": {
            "position": c.position.to_array(),
            "target": (c.position + c.forward).to_array(),
            "up": c.up.to_array(),
            "fov_y_degrees": c.vfov_degrees,
            "aperture_radius": c.aperture_radius,
            "focus_distance": c.focus_distance,
            "width": settings.width,
            "height": settings.height,
        },
        "max_depth": settings.max_depth + 1,
        "shapes": shapes,
        "emitters": emitters,
    }))
}

/// The Mitsuba BSDF of a caustic BSDF, two-sided where the material is.
fn bsdf(b: &Bsdf, double_sided: bool) -> Result<Value> {
    let rgb = |c: glam::Vec3| json!({"type": "rgb", "value": c.to_array()});
    let one_sided = match b {
        Bsdf::Diffuse { albedo } => json!({"type": "diffuse", "reflectance": rgb(*albedo)}),
        // Mitsuba's perfect mirror: a conductor of material "none".
        Bsdf::Mirror { tint } => {
            json!({"type": "conductor", "material": "none", "specular_reflectance": rgb(*tint)})
        }
        Bsdf::Dielectric {
            ior,
            tint,
            attenuation,
        } => {
            if attenuation.coefficient() != glam::Vec3::ZERO {
                bail!("an absorbing dielectric (Mitsuba needs a medium for it)");
            }
            // Both renderers bound a solid: no two-sided wrapper.
            return Ok(json!({
                "type": "dielectric", "int_ior": ior, "ext_ior": 1.0,
                "specular_reflectance": rgb(*tint), "specular_transmittance": rgb(*tint),
            }));
        }
        Bsdf::MirrorSchlick { .. } => {
            bail!("a Schlick-Fresnel mirror has no exact Mitsuba counterpart")
        }
        Bsdf::GltfPbr(_) => bail!("the glTF BRDF has no exact Mitsuba counterpart"),
    };
    Ok(if double_sided {
        json!({"type": "twosided", "bsdf": one_sided})
    } else {
        one_sided
    })
}

/// A binary little-endian PLY of the mesh's positions, normals (when it
/// has them) and triangles.
fn write_ply(mesh: &Mesh, path: &Path) -> Result<()> {
    let mut out = Vec::new();
    writeln!(out, "ply\nformat binary_little_endian 1.0")?;
    writeln!(out, "element vertex {}", mesh.positions.len())?;
    writeln!(out, "property float x\nproperty float y\nproperty float z")?;
    if mesh.normals.is_some() {
        writeln!(
            out,
            "property float nx\nproperty float ny\nproperty float nz"
        )?;
    }
    writeln!(out, "element face {}", mesh.triangles.len())?;
    writeln!(out, "property list uchar int vertex_indices\nend_header")?;
    for (i, p) in mesh.positions.iter().enumerate() {
        let mut put = |v: DVec3| {
            for c in v.as_vec3().to_array() {
                out.extend(c.to_le_bytes());
            }
        };
        put(*p);
        if let Some(n) = &mesh.normals {
            put(n[i]);
        }
    }
    for t in &mesh.triangles {
        out.push(3);
        for i in t {
            out.extend((*i as i32).to_le_bytes());
        }
    }
    std::fs::write(path, out).with_context(|| format!("cannot write {}", path.display()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn what_mitsuba_renders_differently_is_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        let settings = ExportSettings {
            width: 8,
            height: 8,
            max_depth: 4,
        };
        let scene = |path: &str| load_scene(Path::new(path)).unwrap().0;
        // The Cornell box with its glass and mirror spheres exports whole.
        let box_scene = scene("scenes/cornell_box.json");
        let v = export(&box_scene, &settings, dir.path()).unwrap();
        assert_eq!(
            v["shapes"].as_array().unwrap().len(),
            box_scene.shapes.len()
        );
        assert_eq!(v["max_depth"], 5);
        let kinds: Vec<&str> = v["shapes"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["bsdf"]["type"].as_str().unwrap())
            .collect();
        assert!(
            kinds.contains(&"dielectric") && kinds.contains(&"twosided"),
            "{kinds:?}"
        );
        assert!(dir.path().join("mesh_0.ply").exists());
        // The box's cube has no vertex normals: Mitsuba must shade it flat.
        assert!(
            v["shapes"]
                .as_array()
                .unwrap()
                .iter()
                .any(|s| s["face_normals"] == true)
        );
        // The glTF BRDF box does not, and says which material.
        let gltf_box = scene("tests/data/scenes/cornell.glb");
        let err = format!(
            "{:#}",
            export(&gltf_box, &settings, dir.path()).unwrap_err()
        );
        assert!(
            err.contains("glTF BRDF") && err.contains("material `"),
            "{err}"
        );
    }

    #[test]
    fn ply_files_hold_the_mesh() {
        let dir = tempfile::tempdir().unwrap();
        let mesh = Mesh {
            positions: vec![DVec3::ZERO, DVec3::X, DVec3::Y],
            triangles: vec![[0, 1, 2]],
            ..Mesh::default()
        };
        let path = dir.path().join("t.ply");
        write_ply(
            &mesh.transformed(&glam::DMat4::from_translation(DVec3::Z)),
            &path,
        )
        .unwrap();
        let back = crate::scene::ply::load(&std::fs::read(&path).unwrap(), "t.ply").unwrap();
        assert_eq!(back.triangles, vec![[0, 1, 2]]);
        assert_eq!(back.positions[1], DVec3::new(1.0, 0.0, 1.0));
    }
}
