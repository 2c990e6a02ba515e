//! The CIS 565 (UPenn GPU programming) path-tracer JSON format, with the base
//! code's semantics and the keys its users commonly add (mesh objects, a
//! thin lens, more materials, an environment); docs/scene-format.md has the
//! mapping. Where the base code surprises:
//! - `FOVY` is a half-angle: the base code computes `tan(FOVY)` for the half
//!   height of the image plane, so the full vertical field of view is 2 FOVY.
//! - `cube` is the unit cube [-0.5, 0.5]^3 and `sphere` has radius 0.5.
//! - Transforms are T * Rx * Ry * Rz * S with `ROTAT` in degrees (z first).
//! - `DEPTH` counts path segments; caustic's max depth counts scattering
//!   events, so max_depth = DEPTH - 1.
//! - `Emitting` radiance is `RGB * EMITTANCE`.
//!
//! Every key the loader does not read is a warning naming it; a required key
//! that is absent is reported as missing.

mod material;
mod section;

use super::assets::Assets;
use super::budget::Budget;
use super::shapes::{trs_degrees, unit_cube};
use super::{Camera, Environment, Scene, SceneSettings, Shape, Warning};
use anyhow::{Context, Result, bail};
use glam::{DMat4, DVec3};
use section::Section;
use serde_json::Value;

const MOTION_BLUR: &str = "motion blur is not rendered: the scene renders at its first frame (the transform given beside FRAMES)";

pub fn parse(root: &Value, assets: &dyn Assets, budget: &Budget) -> Result<Scene> {
    let mut warnings = Vec::new();
    let mut root = Section::new("", root)?;
    root.approximate("FRAMES", MOTION_BLUR, &mut warnings);
    let (materials, names) = materials(&mut root, &mut warnings)?;
    let (camera, settings) = camera(&mut root, &mut warnings)?;
    let environment = environment(&mut root, assets, budget, &mut warnings)?;
    let mut scene = Scene {
        camera,
        settings,
        materials,
        shapes: Vec::new(),
        lights: Vec::new(),
        environment,
        textures: Vec::new(),
        warnings: Vec::new(),
        cameras: Vec::new(),
        auto_camera: None,
        lighting: Default::default(),
        variants: Vec::new(),
    };
    objects(&mut root, &names, assets, budget, &mut scene, &mut warnings)?;
    root.finish(&mut warnings);
    scene.warnings.splice(0..0, warnings);
    Ok(scene)
}

fn materials(
    root: &mut Section,
    warnings: &mut Vec<Warning>,
) -> Result<(Vec<super::Material>, Vec<String>)> {
    let defs = root
        .get("Materials")
        .context("Materials: missing (expected an object of named materials)")?;
    let defs = defs
        .as_object()
        .with_context(|| format!("Materials: expected an object, got {}", section::kind(defs)))?;
    let mut names = Vec::new();
    let mut out = Vec::new();
    for (name, def) in defs {
        let at = format!("Materials.{name}");
        out.push(material::material(name, Section::new(at, def)?, warnings)?);
        names.push(name.clone());
    }
    Ok((out, names))
}

fn camera(root: &mut Section, warnings: &mut Vec<Warning>) -> Result<(Camera, SceneSettings)> {
    let def = root
        .get("Camera")
        .context("Camera: missing (expected an object)")?;
    let mut cam = Section::new("Camera", def)?;
    cam.approximate("FRAMES", MOTION_BLUR, warnings);
    let res = cam.ints::<2>("RES")?;
    if res.iter().any(|&r| r == 0 || r > 16384) {
        bail!(
            "{}: resolution must be 1..=16384, got {res:?}",
            cam.key("RES")
        );
    }
    let fovy = cam.number(&["FOVY"])?;
    if !(fovy > 0.0 && fovy < 90.0) {
        bail!(
            "{}: must be in (0, 90) degrees (a half-angle), got {fovy}",
            cam.key("FOVY")
        );
    }
    let iterations = cam.optional_int("ITERATIONS")?;
    let depth = cam.optional_int("DEPTH")?;
    if depth == Some(0) {
        bail!("{}: must be at least 1", cam.key("DEPTH"));
    }
    let eye = cam.vec3(&["EYE"])?;
    let look_at = cam.vec3(&["LOOKAT"])?;
    let up = cam.vec3(&["UP"])?;
    if (look_at - eye).length() == 0.0 {
        bail!("{}: must differ from Camera.EYE", cam.key("LOOKAT"));
    }
    let mut camera = Camera::look_at(eye, look_at, up, 2.0 * fovy);
    // The thin lens: a radius (students name it either way) and the
    // distance in focus, by default the distance to LOOKAT.
    if let Some((key, r)) = cam.optional_named_number(&["LENS_RADIUS", "LENSRADIUS", "APERTURE"])? {
        if r < 0.0 {
            bail!("{key}: the lens radius must be non-negative, got {r}");
        }
        camera.aperture_radius = r;
    }
    if let Some((key, f)) =
        cam.optional_named_number(&["FOCALDISTANCE", "FOCAL_DISTANCE", "FOCALDIST"])?
    {
        if !(f > 0.0) {
            bail!("{key}: the focal distance must be positive, got {f}");
        }
        camera.focus_distance = f;
    }
    cam.note_unused(
        "FILE",
        "the output file's name, which the CLI's -o or the server chooses",
        warnings,
    );
    cam.finish(warnings);
    let settings = SceneSettings {
        width: Some(res[0]),
        height: Some(res[1]),
        spp: iterations,
        max_depth: depth.map(|d| d - 1),
    };
    Ok((camera, settings))
}

/// `Environment`: a constant `COLOR`, an HDR `FILE` (tinted by `COLOR`), or
/// none without the section.
fn environment(
    root: &mut Section,
    assets: &dyn Assets,
    budget: &Budget,
    warnings: &mut Vec<Warning>,
) -> Result<Environment> {
    let Some(def) = root.get("Environment") else {
        return Ok(Environment::None);
    };
    let mut env = Section::new("Environment", def)?;
    let color = env.optional_vec3(&["COLOR"])?;
    if color.is_some_and(|c| c.min_element() < 0.0) {
        bail!(
            "Environment.COLOR: must be non-negative, got {}",
            color.unwrap()
        );
    }
    // Students' files name the map FILE, PATH or HDR.
    let file = env.optional_named_string(&["FILE", "PATH", "HDR"])?;
    let environment = match (file, color) {
        (None, None) => bail!("Environment: missing COLOR or FILE (give either or both)"),
        (None, Some(c)) => Environment::Constant(c.as_vec3()),
        (Some((at, file)), tint) => {
            let bytes = assets.read(file).with_context(|| at.clone())?;
            let (w, h) = super::budget::image_dimensions(&bytes).with_context(|| at.clone())?;
            budget
                .take_image(file, w, h, 12)
                .with_context(|| at.clone())?;
            let mut map = super::EnvironmentMap::decode(&bytes, file).with_context(|| at)?;
            if let Some(t) = tint.map(|t| t.as_vec3()) {
                let tinted: Vec<[f32; 3]> = map
                    .texels
                    .iter()
                    .map(|&p| (glam::Vec3::from(p) * t).to_array())
                    .collect();
                map.texels = std::sync::Arc::new(tinted);
            }
            Environment::Map(map)
        }
    };
    env.finish(warnings);
    Ok(environment)
}

fn objects(
    root: &mut Section,
    names: &[String],
    assets: &dyn Assets,
    budget: &Budget,
    scene: &mut Scene,
    warnings: &mut Vec<Warning>,
) -> Result<()> {
    let list = root
        .get("Objects")
        .context("Objects: missing (expected an array)")?;
    let list = list
        .as_array()
        .with_context(|| format!("Objects: expected an array, got {}", section::kind(list)))?;
    for (i, def) in list.iter().enumerate() {
        let mut obj = Section::new(format!("Objects[{i}]"), def)?;
        obj.approximate("FRAMES", MOTION_BLUR, warnings);
        object(&mut obj, names, assets, budget, scene)?;
        obj.finish(warnings);
    }
    Ok(())
}

fn object(
    obj: &mut Section,
    names: &[String],
    assets: &dyn Assets,
    budget: &Budget,
    scene: &mut Scene,
) -> Result<()> {
    let kind = obj.string("TYPE")?;
    let lookup = |name: &str, at: &str| -> Result<usize> {
        names.iter().position(|n| n == name).with_context(|| {
            format!(
                "{at}: unknown material `{name}` (defined: {})",
                names.join(", ")
            )
        })
    };
    let at = obj.at.clone();
    // glTF objects keep their own materials unless MATERIAL names one.
    let material = match obj.optional_string(&["MATERIAL"])? {
        Some(name) => Some(lookup(name, &obj.key("MATERIAL"))?),
        None => None,
    };
    let m = trs_degrees(
        obj.vec3(&["TRANS"])?,
        obj.vec3(&["ROTAT"])?,
        obj.vec3(&["SCALE"])?,
    );
    let det = m.determinant();
    if !(det.abs() > 0.0 && det.is_finite()) {
        bail!("{}: the transform is singular", obj.key("SCALE"));
    }
    let needs_material =
        || material.with_context(|| format!("{at}.MATERIAL: missing (a {kind} needs a material)"));
    match kind {
        "cube" => scene
            .shapes
            .push(Shape::placed(unit_cube(), m, needs_material()?)),
        // The base code's sphere has radius 0.5; ours is the unit sphere.
        "sphere" => scene.shapes.push(Shape::Sphere {
            object_to_world: m * DMat4::from_scale(DVec3::splat(0.5)),
            material: needs_material()?,
        }),
        "gltf" | "obj" | "mesh" => {
            let (key, file) = obj
                .optional_named_string(&["FILE", "PATH"])?
                .with_context(|| format!("{at}.FILE: missing (a {kind} object names its file)"))?;
            let file_at = format!("{key} `{file}`");
            let lower = file.to_ascii_lowercase();
            let is_gltf = lower.ends_with(".gltf") || lower.ends_with(".glb");
            if kind == "gltf" && !is_gltf {
                bail!("{file_at}: a gltf object's file must be .gltf or .glb");
            }
            if kind == "obj" && !lower.ends_with(".obj") {
                bail!("{file_at}: an obj object's file must be .obj");
            }
            if is_gltf {
                let asset = super::native::load_gltf(assets, file, budget).context(file_at)?;
                super::native::place_gltf(asset, &m, file, material, scene);
            } else {
                let meshes = super::native::load_mesh_file(assets, file, material, &|group| {
                    lookup(group, &format!("{file_at}: usemtl"))
                })
                .context(file_at)?;
                scene.shapes.extend(
                    meshes
                        .into_iter()
                        .map(|(mesh, material)| Shape::placed(mesh, m, material)),
                );
            }
        }
        other => bail!(
            "{}: unknown object type `{other}` (expected cube, sphere, gltf, obj or mesh)",
            obj.key("TYPE")
        ),
    }
    Ok(())
}
