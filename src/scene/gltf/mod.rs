//! glTF 2.0 (.gltf / .glb): the document's scene graph walked into shapes,
//! cameras and lights. Materials map onto caustic's BSDFs where the mapping
//! is exact (docs/scene-format.md lists the cases); what is approximated or
//! skipped gets a warning naming it.
//!
//! The steps: `document` checks what the gltf crate would panic on and
//! loads the buffers, `extensions` accepts the required extensions caustic
//! implements, `texture` decodes the images, `material` maps the materials,
//! `mesh` reads the primitives, `variants` their KHR_materials_variants
//! mappings, and `parse` walks the nodes.

mod camera;
mod document;
mod extensions;
mod light;
mod material;
mod mesh;
mod meshopt;
mod texture;
mod variants;

use super::assets::Assets;
use super::budget::Budget;
use super::{Bsdf, Camera, Environment, Material, Mesh, NamedCamera, Scene, SceneSettings, Shape};
use super::{Warning, WarningKind, camera_note};
use anyhow::{Context, Result, bail};
use glam::{DMat4, DVec3, Mat4, Vec3};
use std::collections::HashMap;
use std::sync::Arc;

use extensions::{SUPPORTED_EXTENSIONS, accept_requirements};
use mesh::GeometryKey;

const NO_CAMERA_WARNING: &str =
    "the file has no camera: framing the scene's bounds from the front (+Z), slightly above";

/// Parses glTF JSON or GLB bytes; `assets` provides external buffers.
pub fn parse(bytes: &[u8], assets: &dyn Assets, budget: &Budget) -> Result<Scene> {
    if bytes.starts_with(b"glTF") {
        document::check_glb_length(bytes)?;
    }
    document::check_what_validation_misses(bytes)?;
    let bytes = accept_requirements(bytes)?;
    let gltf::Gltf { document, blob } = gltf::Gltf::from_slice(&bytes).context("invalid glTF")?;
    let mut warnings = Vec::new();
    let unsupported: Vec<&str> = document
        .extensions_used()
        .filter(|e| !SUPPORTED_EXTENSIONS.contains(e))
        .collect();
    if !unsupported.is_empty() {
        warnings.push(Warning::new(
            WarningKind::UnsupportedExtension,
            format!("ignored glTF extensions: {}", unsupported.join(", ")),
        ));
    }
    let mut buffers = document::load_buffers(&document, blob, assets)?;
    meshopt::decode_views(&document, &mut buffers)?;
    document::check_accessor_bounds(&document, &buffers)?;
    let textures = texture::load_textures(&document, &buffers, assets, budget, &mut warnings)?;

    let mut materials: Vec<Material> = document
        .materials()
        .map(|m| material::material(&m, &document, &mut warnings))
        .collect::<Result<_>>()?;
    // Primitives without a material get the glTF default material.
    let default_material = materials.len();
    // glTF's default material is single-sided.
    materials.push(Material {
        double_sided: false,
        ..Material::new(
            "(glTF default)",
            Bsdf::Diffuse { albedo: Vec3::ONE },
            Vec3::ZERO,
        )
    });

    let scene = document
        .default_scene()
        .or_else(|| document.scenes().next())
        .context("the file has no scene")?;
    let mut shapes = Vec::new();
    let mut variants = variants::declared(&document);
    let mut cameras = Vec::new();
    let mut lights = Vec::new();
    let mut stack: Vec<(gltf::Node, DMat4)> = scene.nodes().map(|n| (n, DMat4::IDENTITY)).collect();
    stack.reverse();
    let mut skipped_modes = Vec::new();
    let normal_mapped = document.materials().any(|m| m.normal_texture().is_some());
    // Primitives reading the same accessors share one mesh (None: not triangles).
    let mut geometries: HashMap<GeometryKey, Option<Arc<Mesh>>> = HashMap::new();
    // glTF's nodes form disjoint trees: a node met twice is a cycle (which
    // would never end) or a shared child, both invalid.
    let mut visited = vec![false; document.nodes().len()];
    // Depth-first, in document order: "the first camera" is well defined.
    while let Some((node, parent)) = stack.pop() {
        if std::mem::replace(&mut visited[node.index()], true) {
            bail!(
                "nodes[{}] is reached twice from the scene: glTF's node hierarchy must be a forest, without cycles or shared children",
                node.index()
            );
        }
        let local = Mat4::from_cols_array_2d(&node.transform().matrix()).as_dmat4();
        let world = parent * local;
        if let Some(cam) = node.camera() {
            let name = cam
                .name()
                .or(node.name())
                .map_or_else(|| format!("camera {}", cameras.len()), str::to_owned);
            let (camera, note) = camera::node_camera(&cam, &name, &world);
            cameras.push(NamedCamera { name, camera, note });
        }
        if let Some(light) = node.light() {
            lights.extend(light::punctual_light(&light, &world, &mut warnings));
        }
        if let Some(mesh) = node.mesh() {
            let placements = match mesh::gpu_instances(&node, &document, &buffers)? {
                Some(local) => local.into_iter().map(|m| world * m).collect(),
                None => vec![world],
            };
            for prim in mesh.primitives() {
                let material = prim.material().index().unwrap_or(default_material);
                let mappings = variants::mappings(&prim, &mesh, variants.len())?;
                let key = GeometryKey::of(&prim);
                let geometry = match geometries.get(&key) {
                    Some(g) => g.clone(),
                    None => {
                        // Tangents follow the UV set of the normal map of
                        // the primitive's material (set 0 for other uses).
                        let tangent_set = normal_mapped.then(|| {
                            prim.material()
                                .normal_texture()
                                .map_or(0, |n| n.tex_coord())
                        });
                        let g = mesh::primitive_mesh(&prim, &buffers, tangent_set)
                            .with_context(|| {
                                format!(
                                    "mesh `{}` primitive {}",
                                    mesh.name().unwrap_or("(unnamed)"),
                                    prim.index()
                                )
                            })?
                            .map(Arc::new);
                        geometries.insert(key, g.clone());
                        g
                    }
                };
                let Some(geometry) = geometry else {
                    skipped_modes.push(mesh.name().unwrap_or("(unnamed)").to_owned());
                    continue;
                };
                for m in &placements {
                    for &(variant, material) in &mappings {
                        variants[variant].materials.push((shapes.len(), material));
                    }
                    shapes.push(Shape::Mesh {
                        mesh: geometry.clone(),
                        object_to_world: *m,
                        material,
                    });
                }
            }
        }
        for child in node.children().collect::<Vec<_>>().into_iter().rev() {
            stack.push((child, world));
        }
    }
    if !skipped_modes.is_empty() {
        skipped_modes.dedup();
        warnings.push(Warning::new(
            WarningKind::Skipped,
            format!(
                "skipped point and line primitives of meshes: {}",
                skipped_modes.join(", ")
            ),
        ));
    }

    let mut out = Scene {
        camera: Camera::look_at(DVec3::Z, DVec3::ZERO, DVec3::Y, 40.0),
        settings: SceneSettings::default(),
        materials,
        shapes,
        lights,
        environment: Environment::None,
        textures,
        warnings,
        cameras,
        auto_camera: None,
        lighting: super::Lighting::Scene,
        variants,
    };
    // glTF carries no environment: the studio lights a model whose own
    // light is too little for it (src/scene/studio.rs says how it is measured).
    if !out.variants.is_empty() {
        let names = out.variant_names().join(", ");
        out.warnings.push(Warning::new(
            WarningKind::DefaultVariant,
            format!("the file offers material variants ({names}): rendering its default materials (settings.variant or --variant picks one)"),
        ));
    }
    out.choose_lighting();
    out.camera = match out.cameras.first() {
        Some(c) => {
            out.warnings.extend(c.note.clone().map(camera_note));
            c.camera.clone()
        }
        None => {
            out.warnings
                .push(Warning::new(WarningKind::DefaultCamera, NO_CAMERA_WARNING));
            out.auto_camera = Some(super::framing::front());
            // Square until the image's aspect is known.
            out.frame_for_aspect(1.0);
            out.camera.clone()
        }
    };
    Ok(out)
}
