//! caustic's own JSON scene format; see docs/scene-format.md and
//! scenes/caustic-scene.schema.json.

use super::assets::{Assets, Subfolder, confined_path};
use super::budget::Budget;
use super::shapes::{quad, trs_degrees, unit_cube};
use super::{
    Bsdf, Camera, Environment, Material, PunctualKind, PunctualLight, Scene, SceneSettings, Shape,
    obj, ply,
};
use anyhow::{Context, Result, bail};
use glam::{DMat4, DVec3, Vec3};
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    camera: super::CameraSpec,
    #[serde(default)]
    render: RenderDef,
    #[serde(default)]
    environment: Option<EnvironmentDef>,
    materials: BTreeMap<String, MaterialDef>,
    shapes: Vec<ShapeDef>,
    #[serde(default)]
    lights: Vec<LightDef>,
}

/// A punctual light (reached by next-event estimation only).
#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
enum LightDef {
    /// `intensity` is radiant intensity: a surface at distance d facing the
    /// light receives irradiance intensity / d^2.
    Point {
        position: [f64; 3],
        intensity: [f32; 3],
        range: Option<f64>,
    },
    Spot {
        position: [f64; 3],
        look_at: [f64; 3],
        intensity: [f32; 3],
        /// Cone half-angles, degrees: full intensity inside `inner`, none
        /// outside `outer`.
        #[serde(default)]
        inner_degrees: f64,
        outer_degrees: f64,
        range: Option<f64>,
    },
    /// `irradiance` on a surface facing the light; `direction` it shines along.
    Directional {
        direction: [f64; 3],
        irradiance: [f32; 3],
    },
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct RenderDef {
    width: Option<u32>,
    height: Option<u32>,
    spp: Option<u32>,
    max_depth: Option<u32>,
}

#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
enum EnvironmentDef {
    None,
    Constant {
        color: [f32; 3],
    },
    /// An equirectangular .hdr or .exr file relative to the scene.
    Map {
        file: String,
        #[serde(default = "one_f32")]
        intensity: f32,
        /// Degrees about +y.
        #[serde(default)]
        rotation: f32,
    },
}

#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
enum MaterialDef {
    Diffuse {
        albedo: [f32; 3],
        #[serde(default)]
        emission: [f32; 3],
    },
    Mirror {
        #[serde(default = "white")]
        tint: [f32; 3],
    },
    Dielectric {
        ior: f32,
        #[serde(default = "white")]
        tint: [f32; 3],
        /// Beer-Lambert absorption inside, as in AttenuationDef.
        #[serde(default = "white")]
        attenuation_color: [f32; 3],
        attenuation_distance: Option<f32>,
    },
    /// Shorthand for a black diffuse surface that emits.
    Emissive { emission: [f32; 3] },
    /// The glTF metallic-roughness BRDF.
    Pbr {
        base_color: [f32; 3],
        #[serde(default)]
        metallic: f32,
        #[serde(default = "one_f32")]
        roughness: f32,
        #[serde(default = "default_ior")]
        ior: f32,
        #[serde(default = "one_f32")]
        specular: f32,
        /// Transmission (KHR_materials_transmission): thin-walled, or
        /// refracting into a solid when `volume` is given.
        #[serde(default)]
        transmission: f32,
        /// KHR_materials_volume: the surface bounds a solid.
        volume: Option<AttenuationDef>,
        #[serde(default)]
        emission: [f32; 3],
    },
}

/// Beer-Lambert absorption inside a solid, named as in KHR_materials_volume.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct AttenuationDef {
    #[serde(default = "white")]
    attenuation_color: [f32; 3],
    /// Absent: the medium is clear.
    attenuation_distance: Option<f32>,
}

impl AttenuationDef {
    fn attenuation(&self) -> super::Attenuation {
        attenuation(self.attenuation_color, self.attenuation_distance)
    }
}

fn attenuation(color: [f32; 3], distance: Option<f32>) -> super::Attenuation {
    super::Attenuation {
        color: Vec3::from(color),
        distance: distance.unwrap_or(f32::INFINITY),
    }
}

fn one_f32() -> f32 {
    1.0
}

fn default_ior() -> f32 {
    1.5
}

fn white() -> [f32; 3] {
    [1.0; 3]
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct TransformDef {
    matrix: Option<[f64; 16]>,
    #[serde(default)]
    translate: [f64; 3],
    #[serde(default)]
    rotate: [f64; 3],
    scale: Option<[f64; 3]>,
}

impl TransformDef {
    fn to_matrix(&self) -> Result<DMat4> {
        if let Some(m) = self.matrix {
            if self.translate != [0.0; 3] || self.rotate != [0.0; 3] || self.scale.is_some() {
                bail!("give either `matrix` or translate/rotate/scale, not both");
            }
            // Row-major in the file, as one reads a matrix.
            return Ok(DMat4::from_cols_array(&m).transpose());
        }
        Ok(trs_degrees(
            self.translate.into(),
            self.rotate.into(),
            self.scale.unwrap_or([1.0; 3]).into(),
        ))
    }
}

#[derive(Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
enum ShapeDef {
    Sphere {
        #[serde(default)]
        center: [f64; 3],
        #[serde(default = "one")]
        radius: f64,
        material: String,
        #[serde(default)]
        transform: TransformDef,
    },
    Cube {
        material: String,
        #[serde(default)]
        transform: TransformDef,
    },
    Quad {
        corner: [f64; 3],
        edge_u: [f64; 3],
        edge_v: [f64; 3],
        material: String,
        #[serde(default)]
        transform: TransformDef,
    },
    /// A glTF / GLB file's meshes, materials and lights (its cameras and
    /// environment are not used), placed by `transform`.
    Gltf {
        file: String,
        #[serde(default)]
        transform: TransformDef,
    },
    Mesh {
        /// OBJ or PLY, relative to the scene file.
        file: String,
        /// One material for the whole mesh; without it, each OBJ group's
        /// `usemtl` name must name a scene material.
        material: Option<String>,
        #[serde(default)]
        transform: TransformDef,
    },
}

fn one() -> f64 {
    1.0
}

/// Parses a native scene; `assets` provides its mesh files.
pub fn parse(text: &str, assets: &dyn Assets, budget: &Budget) -> Result<Scene> {
    let de = &mut serde_json::Deserializer::from_str(text);
    let file: File = serde_path_to_error::deserialize(de)
        .map_err(|e| anyhow::anyhow!("at `{}`: {}", e.path(), e.inner()))?;

    let names: Vec<&String> = file.materials.keys().collect();
    let mut materials = Vec::with_capacity(names.len());
    for (name, def) in &file.materials {
        materials.push(material(name, def).with_context(|| format!("materials.{name}"))?);
    }
    let lookup = |name: &str, field: &str| -> Result<usize> {
        names.iter().position(|n| *n == name).with_context(|| {
            format!(
                "{field}: unknown material `{name}` (defined: {})",
                names
                    .iter()
                    .map(|s| s.as_str())
                    .collect::<Vec<_>>()
                    .join(", ")
            )
        })
    };

    // Filled shape by shape; camera and environment are set at the end.
    let mut scene = Scene {
        camera: Camera::look_at(DVec3::Z, DVec3::ZERO, DVec3::Y, 40.0),
        settings: SceneSettings::default(),
        materials,
        shapes: Vec::new(),
        lights: Vec::new(),
        environment: Environment::None,
        textures: Vec::new(),
        warnings: Vec::new(),
        cameras: Vec::new(),
        auto_camera: None,
        lighting: Default::default(),
        variants: Vec::new(),
    };
    for (i, def) in file.shapes.iter().enumerate() {
        let at = format!("shapes[{i}]");
        match def {
            ShapeDef::Sphere {
                center,
                radius,
                material,
                transform,
            } => {
                if !(*radius > 0.0) {
                    bail!("{at}.radius must be positive, got {radius}");
                }
                let local = DMat4::from_translation((*center).into())
                    * DMat4::from_scale(DVec3::splat(*radius));
                let m = transform
                    .to_matrix()
                    .with_context(|| format!("{at}.transform"))?
                    * local;
                check_invertible(&m, &at)?;
                scene.shapes.push(Shape::Sphere {
                    object_to_world: m,
                    material: lookup(material, &format!("{at}.material"))?,
                });
            }
            ShapeDef::Cube {
                material,
                transform,
            } => {
                let m = transform
                    .to_matrix()
                    .with_context(|| format!("{at}.transform"))?;
                check_invertible(&m, &at)?;
                let mat = lookup(material, &format!("{at}.material"))?;
                scene.shapes.push(Shape::placed(unit_cube(), m, mat));
            }
            ShapeDef::Quad {
                corner,
                edge_u,
                edge_v,
                material,
                transform,
            } => {
                let m = transform
                    .to_matrix()
                    .with_context(|| format!("{at}.transform"))?;
                let mat = lookup(material, &format!("{at}.material"))?;
                let q = quad((*corner).into(), (*edge_u).into(), (*edge_v).into());
                scene.shapes.push(Shape::placed(q, m, mat));
            }
            ShapeDef::Gltf {
                file: gltf_file,
                transform,
            } => {
                let m = transform
                    .to_matrix()
                    .with_context(|| format!("{at}.transform"))?;
                check_invertible(&m, &at)?;
                let asset =
                    load_gltf(assets, gltf_file, budget).with_context(|| format!("{at}.file"))?;
                place_gltf(asset, &m, gltf_file, None, &mut scene);
            }
            ShapeDef::Mesh {
                file: mesh_file,
                material,
                transform,
            } => {
                let m = transform
                    .to_matrix()
                    .with_context(|| format!("{at}.transform"))?;
                let fixed = match material {
                    Some(name) => Some(lookup(name, &format!("{at}.material"))?),
                    None => None,
                };
                let meshes = load_mesh_file(assets, mesh_file, fixed, &|group: &str| {
                    lookup(group, &format!("{at}: usemtl in {mesh_file}"))
                })
                .with_context(|| format!("{at}.file"))?;
                scene.shapes.extend(
                    meshes
                        .into_iter()
                        .map(|(mesh, material)| Shape::placed(mesh, m, material)),
                );
            }
        }
    }

    let camera = file.camera.to_camera()?;
    let environment = match file.environment {
        None | Some(EnvironmentDef::None) => Environment::None,
        Some(EnvironmentDef::Constant { color }) => {
            let c = Vec3::from(color);
            if !c.is_finite() || c.min_element() < 0.0 {
                bail!("environment.color must be finite and non-negative");
            }
            Environment::Constant(c)
        }
        Some(EnvironmentDef::Map {
            file,
            intensity,
            rotation,
        }) => {
            if !(intensity >= 0.0 && intensity.is_finite() && rotation.is_finite()) {
                bail!("environment: intensity must be finite and non-negative, rotation finite");
            }
            let bytes = assets.read(&file).context("environment.file")?;
            let (width, height) =
                super::budget::image_dimensions(&bytes).context("environment.file")?;
            budget
                .take_image(&file, width, height, 12)
                .context("environment.file")?;
            let mut map =
                super::EnvironmentMap::decode(&bytes, &file).context("environment.file")?;
            map.intensity = intensity;
            map.rotation_degrees = rotation;
            Environment::Map(map)
        }
    };
    for (i, def) in file.lights.iter().enumerate() {
        scene
            .lights
            .push(punctual_light(def).with_context(|| format!("lights[{i}]"))?);
    }
    let r = file.render;
    scene.camera = camera;
    scene.environment = environment;
    scene.settings = SceneSettings {
        width: r.width,
        height: r.height,
        spp: r.spp,
        max_depth: r.max_depth,
    };
    Ok(scene)
}

/// A glTF file of the scene's folder, its own files resolved beside it.
pub(super) fn load_gltf(assets: &dyn Assets, name: &str, budget: &Budget) -> Result<Scene> {
    let path = confined_path(name)?;
    let bytes = assets.read(&path)?;
    let prefix = path
        .rsplit_once('/')
        .map(|(folder, _)| format!("{folder}/"))
        .unwrap_or_default();
    super::gltf::parse(
        &bytes,
        &Subfolder {
            parent: assets,
            prefix,
        },
        budget,
    )
}

/// Appends a loaded glTF asset, transformed by `m`, to the scene being built:
/// its materials and textures go after the scene's, and its shapes point at them.
pub(super) fn place_gltf(
    asset: Scene,
    m: &DMat4,
    name: &str,
    material: Option<usize>,
    scene: &mut Scene,
) {
    // `material` (the scene's) replaces the file's: its own are not kept.
    let (material_base, texture_base) = (scene.materials.len(), scene.textures.len());
    let material_of = |own: usize| material.unwrap_or(own + material_base);
    let shift = |t: &mut Option<super::TextureRef>| {
        if let Some(t) = t {
            t.texture += texture_base;
        }
    };
    let (materials, textures) = match material {
        Some(_) => (Vec::new(), Vec::new()),
        None => (asset.materials, asset.textures),
    };
    for mut material in materials {
        material.name = format!("{name}: {}", material.name);
        shift(&mut material.emission_texture);
        shift(&mut material.coverage.texture);
        if let Bsdf::GltfPbr(p) = &mut material.bsdf {
            shift(&mut p.base_color_texture);
            shift(&mut p.metallic_roughness_texture);
            shift(&mut p.transmission_texture);
            shift(&mut p.specular_texture);
            shift(&mut p.specular_color_texture);
            if let Some((t, _)) = &mut p.normal_texture {
                t.texture += texture_base;
            }
            if let Some(c) = &mut p.clearcoat {
                shift(&mut c.texture);
                shift(&mut c.roughness_texture);
                if let Some((t, _)) = &mut c.normal_texture {
                    t.texture += texture_base;
                }
            }
        }
        scene.materials.push(material);
    }
    scene
        .lights
        .extend(asset.lights.iter().map(|l| PunctualLight {
            name: format!("{name}: {}", l.name),
            ..l.transformed(m)
        }));
    scene.textures.extend(textures);
    // The file's material variants apply to its shapes where they land,
    // merged by name with those of other files; a scene material in place
    // of the file's leaves them nothing to change.
    let shape_base = scene.shapes.len();
    if material.is_none() {
        for variant in asset.variants {
            let moved = variant
                .materials
                .into_iter()
                .map(|(shape, own)| (shape + shape_base, own + material_base));
            match scene.variants.iter_mut().find(|v| v.name == variant.name) {
                Some(v) => v.materials.extend(moved),
                None => scene.variants.push(super::MaterialVariant {
                    name: variant.name,
                    materials: moved.collect(),
                }),
            }
        }
    }
    for shape in asset.shapes {
        scene.shapes.push(match shape {
            Shape::Sphere {
                object_to_world,
                material,
            } => Shape::Sphere {
                object_to_world: *m * object_to_world,
                material: material_of(material),
            },
            Shape::Mesh {
                mesh,
                object_to_world,
                material,
            } => Shape::Mesh {
                mesh,
                object_to_world: *m * object_to_world,
                material: material_of(material),
            },
        });
    }
    // The scene's camera and environment are used, so the notes about the
    // file's missing ones do not apply.
    scene.warnings.extend(
        asset
            .warnings
            .into_iter()
            .filter(|w| {
                !matches!(
                    w.kind,
                    super::WarningKind::DefaultLighting | super::WarningKind::DefaultCamera
                )
            })
            .map(|w| match w.kind {
                super::WarningKind::DefaultVariant if material.is_some() => super::Warning::new(
                    super::WarningKind::Skipped,
                    format!("{name}: its material variants do not apply: the scene's material replaces the file's"),
                ),
                _ => super::Warning::new(w.kind, format!("{name}: {}", w.message)),
            }),
    );
}

fn punctual_light(def: &LightDef) -> Result<PunctualLight> {
    let colour = |c: &[f32; 3], field: &str| -> Result<Vec3> {
        let v = Vec3::from(*c);
        if !(v.is_finite() && v.min_element() >= 0.0) {
            bail!("{field} must be finite and non-negative, got {c:?}");
        }
        Ok(v)
    };
    let range = |r: &Option<f64>| -> Result<Option<f64>> {
        match r {
            Some(r) if !(*r > 0.0 && r.is_finite()) => bail!("range must be positive, got {r}"),
            r => Ok(*r),
        }
    };
    Ok(match def {
        LightDef::Point {
            position,
            intensity,
            range: r,
        } => PunctualLight {
            name: "point".into(),
            kind: PunctualKind::Point,
            position: (*position).into(),
            direction: DVec3::NEG_Z,
            intensity: colour(intensity, "intensity")?,
            range: range(r)?,
        },
        LightDef::Spot {
            position,
            look_at,
            intensity,
            inner_degrees,
            outer_degrees,
            range: r,
        } => {
            if !(*outer_degrees > 0.0 && *outer_degrees <= 90.0) {
                bail!("outer_degrees must be in (0, 90], got {outer_degrees}");
            }
            if !(*inner_degrees >= 0.0 && inner_degrees <= outer_degrees) {
                bail!("inner_degrees must be in [0, outer_degrees], got {inner_degrees}");
            }
            let direction = (DVec3::from(*look_at) - DVec3::from(*position)).normalize();
            if !direction.is_finite() {
                bail!("look_at must differ from position");
            }
            PunctualLight {
                name: "spot".into(),
                kind: PunctualKind::Spot {
                    inner_cone: inner_degrees.to_radians(),
                    outer_cone: outer_degrees.to_radians(),
                },
                position: (*position).into(),
                direction,
                intensity: colour(intensity, "intensity")?,
                range: range(r)?,
            }
        }
        LightDef::Directional {
            direction,
            irradiance,
        } => {
            let direction = DVec3::from(*direction).normalize();
            if !direction.is_finite() {
                bail!("direction must be a non-zero vector");
            }
            PunctualLight {
                name: "directional".into(),
                kind: PunctualKind::Directional,
                position: DVec3::ZERO,
                direction,
                intensity: colour(irradiance, "irradiance")?,
                range: None,
            }
        }
    })
}

fn check_invertible(m: &DMat4, at: &str) -> Result<()> {
    let det = m.determinant();
    if !(det.abs() > 0.0 && det.is_finite()) {
        bail!("{at}.transform is singular (determinant {det})");
    }
    Ok(())
}

fn material(name: &str, def: &MaterialDef) -> Result<Material> {
    let v = Vec3::from;
    let (bsdf, emission) = match def {
        MaterialDef::Diffuse { albedo, emission } => {
            (Bsdf::Diffuse { albedo: v(*albedo) }, v(*emission))
        }
        MaterialDef::Mirror { tint } => (Bsdf::Mirror { tint: v(*tint) }, Vec3::ZERO),
        MaterialDef::Dielectric {
            ior,
            tint,
            attenuation_color,
            attenuation_distance,
        } => {
            if !(*ior >= 1.0) {
                bail!("ior must be at least 1, got {ior}");
            }
            (
                Bsdf::Dielectric {
                    ior: *ior,
                    tint: v(*tint),
                    attenuation: attenuation(*attenuation_color, *attenuation_distance),
                },
                Vec3::ZERO,
            )
        }
        MaterialDef::Emissive { emission } => (Bsdf::Diffuse { albedo: Vec3::ZERO }, v(*emission)),
        MaterialDef::Pbr {
            base_color,
            metallic,
            roughness,
            ior,
            specular,
            transmission,
            volume,
            emission,
        } => (
            Bsdf::GltfPbr(super::GltfPbr {
                specular: *specular,
                transmission: *transmission,
                volume: volume.as_ref().map(AttenuationDef::attenuation),
                ..super::GltfPbr::untextured(v(*base_color), *metallic, *roughness, *ior)
            }),
            v(*emission),
        ),
    };
    let m = Material::new(name, bsdf, emission);
    super::validate::check_material(&m)?;
    Ok(m)
}

/// Meshes of an OBJ (one per group) or PLY file, in file coordinates.
pub(super) fn load_mesh_file(
    assets: &dyn Assets,
    name: &str,
    fixed_material: Option<usize>,
    by_name: &dyn Fn(&str) -> Result<usize>,
) -> Result<Vec<(super::Mesh, usize)>> {
    let ext = Path::new(name)
        .extension()
        .and_then(|e| e.to_str())
        .map(|e| e.to_ascii_lowercase());
    match ext.as_deref() {
        Some("obj") => obj::load(&assets.read(name)?, name, fixed_material, by_name),
        Some("ply") => {
            let material =
                fixed_material.with_context(|| format!("{name}: a PLY mesh needs `material`"))?;
            Ok(vec![(ply::load(&assets.read(name)?, name)?, material)])
        }
        _ => bail!("{name}: mesh files must be .obj or .ply"),
    }
}
