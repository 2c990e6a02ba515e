//! A bare OBJ or PLY file given as the scene: what a user who drops a mesh
//! on a renderer expects. One grey diffuse material, the studio lighting,
//! and the camera a glTF file without one gets (src/scene/framing.rs); each
//! default is a warning, so the job says what it chose.

use super::{
    Bsdf, Camera, Environment, Lighting, Material, Scene, SceneSettings, Shape, Warning,
    WarningKind, framing, obj, ply,
};
use anyhow::{Result, bail};
use glam::{DVec3, Vec3};

/// Which mesh format the bytes are.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MeshFormat {
    Obj,
    Ply,
}

/// The grey of the default material: light enough to show shading, far
/// from white so that it never blends with a bright background.
const DEFAULT_ALBEDO: f32 = 0.7;

pub fn parse(bytes: &[u8], format: MeshFormat) -> Result<Scene> {
    let mut warnings = Vec::new();
    let meshes = match format {
        MeshFormat::Obj => {
            let text = std::str::from_utf8(bytes)?;
            if text.lines().any(|l| l.trim_start().starts_with("usemtl")) {
                warnings.push(Warning::new(
                    WarningKind::Skipped,
                    "the OBJ file's materials (usemtl) are not read when it is the scene: every face is grey diffuse; a native scene gives its groups materials by name",
                ));
            }
            obj::parse(text, Some(0), &|_| unreachable!("a fixed material"))?
                .into_iter()
                .map(|(mesh, _)| mesh)
                .collect()
        }
        MeshFormat::Ply => vec![ply::load(bytes, "the PLY file")?],
    };
    if meshes.iter().all(|m| m.triangles.is_empty()) {
        bail!("the mesh has no faces");
    }
    warnings.push(Warning::new(
        WarningKind::DefaultCamera,
        "a mesh file has no camera: framing its bounds from the front (+Z), slightly above",
    ));
    let mut scene = Scene {
        camera: Camera::look_at(DVec3::Z, DVec3::ZERO, DVec3::Y, 40.0),
        settings: SceneSettings::default(),
        materials: vec![Material::new(
            "default",
            Bsdf::Diffuse {
                albedo: Vec3::splat(DEFAULT_ALBEDO),
            },
            Vec3::ZERO,
        )],
        shapes: meshes.into_iter().map(|m| Shape::mesh(m, 0)).collect(),
        lights: Vec::new(),
        environment: Environment::None,
        textures: Vec::new(),
        warnings,
        cameras: Vec::new(),
        auto_camera: Some(framing::front()),
        lighting: Lighting::Scene,
        variants: Vec::new(),
    };
    scene.set_lighting(Lighting::Studio);
    // After set_lighting, which drops an earlier note on the lighting.
    scene.warnings.push(Warning::new(
        WarningKind::DefaultLighting,
        "a mesh file carries no materials or lights: grey diffuse, lit by the studio environment",
    ));
    scene.frame_for_aspect(1.0);
    Ok(scene)
}
