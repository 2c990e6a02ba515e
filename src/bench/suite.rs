//! The scene suite: each bench scene, where it comes from, the settings it
//! renders with and its reference image.

use super::{BenchOptions, Suite};
use crate::output::Image;
use crate::render::{GpuContext, IntegratorKind, RenderJob, RenderSettings};
use crate::scene::{self, Scene};
use anyhow::{Context, Result, bail, ensure};
use std::path::Path;

pub(super) const MATERIALS_SCENE: &str = include_str!("../../scenes/materials.json");
/// Resolution of the shared references.
pub(super) const REFERENCE_SIZE: u32 = 512;

/// Where a bench scene comes from.
pub(super) enum Source {
    Embedded(&'static str),
    /// A file under the assets folder.
    Asset(&'static str),
    /// A native scene written into the output folder beside copies of the
    /// asset files it names: (path under the assets folder, file name).
    Generated {
        json: fn() -> serde_json::Value,
        files: &'static [(&'static str, &'static str)],
    },
}

/// scenes/cornell_box.json's five walls and light, and `extra` shapes.
pub(super) fn cornell_with(extra: serde_json::Value) -> serde_json::Value {
    let mut json: serde_json::Value =
        serde_json::from_str(scene::DEFAULT_SCENE).expect("the embedded default scene is JSON");
    let shapes = json["shapes"].as_array_mut().expect("default scene shapes");
    shapes.truncate(6);
    shapes.extend(extra.as_array().expect("a list of shapes").iter().cloned());
    json
}

pub(super) fn bunny_box() -> serde_json::Value {
    cornell_with(serde_json::json!([{
        "type": "mesh", "file": "stanford-bunny.obj", "material": "white",
        "transform": { "translate": [0.17, -0.33, 0], "scale": [10, 10, 10] }
    }]))
}

/// Textures, GGX and glass in a closed box: the scene of the wavefront's
/// claim (several complex materials, long paths).
pub(super) fn showcase() -> serde_json::Value {
    let mut json = cornell_with(serde_json::json!([
        { "type": "gltf", "file": "avocado/Avocado.gltf",
          "transform": { "translate": [-0.4, 0, -0.2], "rotate": [0, 30, 0], "scale": [12, 12, 12] } },
        { "type": "sphere", "center": [0.45, 0.3, 0.35], "radius": 0.3, "material": "glass" },
        { "type": "sphere", "center": [0.4, 0.95, -0.45], "radius": 0.25, "material": "gold" },
        { "type": "cube", "material": "plastic",
          "transform": { "translate": [-0.45, 1.3, -0.6], "rotate": [20, 30, 0], "scale": [0.3, 0.3, 0.3] } }
    ]));
    let materials = json["materials"].as_object_mut().expect("materials");
    materials.insert(
        "gold".into(),
        serde_json::json!({ "type": "pbr", "base_color": [1.0, 0.78, 0.34], "metallic": 1, "roughness": 0.3 }),
    );
    materials.insert(
        "plastic".into(),
        serde_json::json!({ "type": "pbr", "base_color": [0.1, 0.25, 0.8], "roughness": 0.45 }),
    );
    // A rough, slightly glossy floor: most bounces shade the glTF BRDF.
    materials.insert(
        "floor".into(),
        serde_json::json!({ "type": "pbr", "base_color": [0.73, 0.73, 0.73], "roughness": 0.6 }),
    );
    json["shapes"][0]["material"] = "floor".into();
    json
}

/// Spheres of four materials on a GGX ground under the studio HDRI: every
/// shade kernel, and the environment's importance sampling.
pub(super) fn hdri_spheres() -> serde_json::Value {
    serde_json::json!({
        "camera": { "position": [0, 1.2, 4.2], "look_at": [0, 0.5, 0], "vfov": 40 },
        "environment": { "type": "map", "file": "studio.hdr", "rotation": 40 },
        "materials": {
            "ground": { "type": "pbr", "base_color": [0.5, 0.5, 0.5], "roughness": 0.5 },
            "gold": { "type": "pbr", "base_color": [1.0, 0.78, 0.34], "metallic": 1, "roughness": 0.2 },
            "glass": { "type": "dielectric", "ior": 1.5 },
            "clay": { "type": "diffuse", "albedo": [0.8, 0.4, 0.3] },
            "chrome": { "type": "mirror", "tint": [0.9, 0.9, 0.9] }
        },
        "shapes": [
            { "type": "quad", "corner": [-5, 0, 5], "edge_u": [10, 0, 0], "edge_v": [0, 0, -10], "material": "ground" },
            { "type": "sphere", "center": [-1.5, 0.5, 0], "radius": 0.5, "material": "gold" },
            { "type": "sphere", "center": [-0.5, 0.5, 0.3], "radius": 0.5, "material": "glass" },
            { "type": "sphere", "center": [0.5, 0.5, 0], "radius": 0.5, "material": "clay" },
            { "type": "sphere", "center": [1.5, 0.5, 0.3], "radius": 0.5, "material": "chrome" }
        ]
    })
}

pub(super) struct BenchScene {
    pub name: &'static str,
    pub what: &'static str,
    source: Source,
    /// Name of the shared reference (refs/NAME.exr), if any.
    shared_reference: Option<&'static str>,
    full_only: bool,
}

pub(super) const SCENES: &[BenchScene] = &[
    BenchScene {
        name: "cornell_lambert",
        what: "Cornell box, Lambertian (glTF)",
        source: Source::Asset("scenes/cornell_lambert.glb"),
        shared_reference: Some("cornell_lambert"),
        full_only: false,
    },
    BenchScene {
        name: "cornell_gltf",
        what: "Cornell box, glTF metallic-roughness BRDF",
        source: Source::Asset("scenes/cornell.glb"),
        shared_reference: Some("cornell"),
        full_only: false,
    },
    BenchScene {
        name: "cornell_glass",
        what: "Cornell box with glass and mirror spheres (the default scene)",
        source: Source::Embedded(scene::DEFAULT_SCENE),
        shared_reference: None,
        full_only: false,
    },
    BenchScene {
        name: "materials",
        what: "Cornell box with GGX metals and plastic, glass, mirror, diffuse",
        source: Source::Embedded(MATERIALS_SCENE),
        shared_reference: None,
        full_only: false,
    },
    BenchScene {
        name: "avocado",
        what: "Avocado (glTF, base colour / metal-rough / normal textures)",
        source: Source::Asset("gltf/Avocado/glTF/Avocado.gltf"),
        shared_reference: None,
        full_only: true,
    },
    BenchScene {
        name: "showcase",
        what: "Cornell box with the textured Avocado, glass, GGX gold and plastic, a GGX floor",
        source: Source::Generated {
            json: showcase,
            files: &[
                ("gltf/Avocado/glTF/Avocado.gltf", "avocado/Avocado.gltf"),
                ("gltf/Avocado/glTF/Avocado.bin", "avocado/Avocado.bin"),
                (
                    "gltf/Avocado/glTF/Avocado_baseColor.png",
                    "avocado/Avocado_baseColor.png",
                ),
                (
                    "gltf/Avocado/glTF/Avocado_normal.png",
                    "avocado/Avocado_normal.png",
                ),
                (
                    "gltf/Avocado/glTF/Avocado_roughnessMetallic.png",
                    "avocado/Avocado_roughnessMetallic.png",
                ),
            ],
        },
        shared_reference: None,
        full_only: false,
    },
    BenchScene {
        name: "hdri_spheres",
        what: "GGX gold, glass, diffuse and chrome spheres under the studio HDRI",
        source: Source::Generated {
            json: hdri_spheres,
            files: &[("hdri/studio_small_03_1k.hdr", "studio.hdr")],
        },
        shared_reference: None,
        full_only: true,
    },
    BenchScene {
        name: "bunny",
        what: "Stanford bunny (69k triangles) in the Cornell box",
        source: Source::Generated {
            json: bunny_box,
            files: &[("meshes/stanford-bunny.obj", "stanford-bunny.obj")],
        },
        shared_reference: None,
        full_only: true,
    },
    BenchScene {
        name: "metal_rough_spheres",
        what: "MetalRoughSpheresNoTextures (1.04M triangles, GGX)",
        source: Source::Asset("gltf/MetalRoughSpheresNoTextures/MetalRoughSpheresNoTextures.glb"),
        shared_reference: None,
        full_only: true,
    },
];

pub(super) fn load(bench_scene: &BenchScene, options: &BenchOptions) -> Result<Scene> {
    let scene = match &bench_scene.source {
        Source::Embedded(text) => scene::load_scene_from_str(text, Path::new("."))?.0,
        Source::Asset(path) => scene::load_scene(&options.assets.join(path))?.0,
        Source::Generated { json, files } => {
            let dir = options.out.join("scenes").join(bench_scene.name);
            for (from, to) in *files {
                let (from, to) = (options.assets.join(from), dir.join(to));
                std::fs::create_dir_all(to.parent().unwrap_or(&dir))?;
                std::fs::copy(&from, &to)
                    .with_context(|| format!("cannot copy {}", from.display()))?;
            }
            let path = dir.join("scene.json");
            std::fs::write(&path, serde_json::to_string_pretty(&json())?)?;
            scene::load_scene(&path)?.0
        }
    };
    Ok(scene)
}

pub(super) fn settings(
    options: &BenchOptions,
    integrator: IntegratorKind,
    spp: u32,
    seed: u32,
) -> RenderSettings {
    RenderSettings {
        width: options.size,
        height: options.size,
        spp,
        seed,
        integrator,
        ..RenderSettings::default()
    }
}

/// The shared reference downsampled to the bench size, or our own, cached.
pub(super) fn reference(
    ctx: &GpuContext,
    bench_scene: &BenchScene,
    scene: &Scene,
    options: &BenchOptions,
) -> Result<(Image, String)> {
    if let Some(name) = bench_scene.shared_reference {
        let path = options.assets.join(format!("refs/{name}.exr"));
        let image = Image::read_exr(&path)?;
        ensure!(
            image.width == REFERENCE_SIZE && image.height == REFERENCE_SIZE,
            "{} is not {REFERENCE_SIZE}x{REFERENCE_SIZE}",
            path.display()
        );
        return Ok((
            image.box_downsample(REFERENCE_SIZE / options.size),
            format!("{} (Mitsuba 3)", path.display()),
        ));
    }
    let path = options.out.join(format!(
        "refs/{}_{}px_{}spp.exr",
        bench_scene.name, options.size, options.reference_spp
    ));
    if !path.exists() {
        tracing::info!(
            scene = bench_scene.name,
            spp = options.reference_spp,
            "rendering the reference"
        );
        let s = settings(
            options,
            IntegratorKind::Megakernel,
            options.reference_spp,
            0x5eed,
        );
        let mut job = RenderJob::new(ctx, scene, s)?;
        job.run(ctx, |_| {})?;
        job.mean(ctx)?.write_exr(&path)?;
    }
    Ok((
        Image::read_exr(&path)?,
        format!("{} (caustic megakernel)", path.display()),
    ))
}

pub(super) fn selected(options: &BenchOptions) -> impl Iterator<Item = &'static BenchScene> + '_ {
    SCENES.iter().filter(move |s| {
        (options.suite == Suite::Full || !s.full_only)
            && (options.only.is_empty() || options.only.iter().any(|o| s.name.contains(o.as_str())))
    })
}

/// Checks, before any GPU work, that the selected scenes' files are there.
pub fn validate_assets(options: &BenchOptions) -> Result<()> {
    let mut missing = Vec::new();
    for scene in selected(options) {
        let mut files: Vec<String> = match &scene.source {
            Source::Embedded(_) => Vec::new(),
            Source::Asset(path) => vec![path.to_string()],
            Source::Generated { files, .. } => {
                files.iter().map(|(from, _)| from.to_string()).collect()
            }
        };
        files.extend(scene.shared_reference.map(|r| format!("refs/{r}.exr")));
        missing.extend(
            files
                .into_iter()
                .filter(|f| !options.assets.join(f).exists()),
        );
    }
    if selected(options).next().is_none() {
        bail!("no bench scene matches --only {:?}", options.only);
    }
    if !missing.is_empty() {
        bail!(
            "missing under {} (--assets names the shared test data folder): {}",
            options.assets.display(),
            missing.join(", ")
        );
    }
    Ok(())
}
