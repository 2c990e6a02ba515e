//! glTF 2.0 (.gltf / .glb) geometry, cameras and materials. Materials map onto
//! caustic's BSDFs where the mapping is exact (docs/scene-format.md lists the
//! cases); anything else is approximated with a warning naming the material
//! until the metallic-roughness BRDF lands.

use super::assets::{Assets, confined_path};
use super::budget::{self, Budget};
use super::{
    AlphaMode, Attenuation, Bsdf, Camera, Coverage, Environment, GltfPbr, Material, Mesh,
    NamedCamera, PunctualKind, PunctualLight, Scene, SceneSettings, Shape, Texture, TextureRef,
    Wrap,
};
use anyhow::{Context, Result, bail};
use base64::Engine;
use glam::{DMat4, DQuat, DVec3, Mat4, Vec3};
use gltf::mesh::Mode;
use std::collections::HashMap;
use std::sync::Arc;

use super::gltf_extensions::{SUPPORTED_EXTENSIONS, accept_requirements};

pub(super) const NO_CAMERA_WARNING: &str = "the file has no camera: framing the scene's bounds";
pub(super) const UNLIT_WARNING: &str =
    "the file has no emissive surfaces: it is lit by a uniform white environment of radiance 1";

/// Parses glTF JSON or GLB bytes; `assets` provides external buffers.
pub fn parse(bytes: &[u8], assets: &dyn Assets, budget: &Budget) -> Result<Scene> {
    if bytes.starts_with(b"glTF") {
        check_glb_length(bytes)?;
    }
    check_what_validation_misses(bytes)?;
    let bytes = accept_requirements(bytes)?;
    let gltf::Gltf { document, blob } = gltf::Gltf::from_slice(&bytes).context("invalid glTF")?;
    let mut warnings = Vec::new();
    let unsupported: Vec<&str> = document
        .extensions_used()
        .filter(|e| !SUPPORTED_EXTENSIONS.contains(e))
        .collect();
    if !unsupported.is_empty() {
        warnings.push(format!(
            "ignored glTF extensions: {}",
            unsupported.join(", ")
        ));
    }
    let buffers = load_buffers(&document, blob, assets)?;
    check_accessor_bounds(&document, &buffers)?;
    let textures = load_textures(&document, &buffers, assets, budget)?;

    let mut materials: Vec<Material> = document
        .materials()
        .map(|m| material(&m, &mut warnings))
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
            let (camera, note) = node_camera(&cam, &name, &world);
            cameras.push(NamedCamera { name, camera, note });
        }
        if let Some(light) = node.light() {
            lights.extend(punctual_light(&light, &world, &mut warnings));
        }
        if let Some(mesh) = node.mesh() {
            let placements = match gpu_instances(&node, &document, &buffers)? {
                Some(local) => local.into_iter().map(|m| world * m).collect(),
                None => vec![world],
            };
            for prim in mesh.primitives() {
                let material = prim.material().index().unwrap_or(default_material);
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
                        let g = primitive_mesh(&prim, &buffers, tangent_set)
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
        warnings.push(format!(
            "skipped point and line primitives of meshes: {}",
            skipped_modes.join(", ")
        ));
    }

    // glTF carries no environment; a file without any emitter would render
    // black, so it gets the neutral lighting glTF viewers default to.
    let emits = |s: &Shape| materials[s.material()].emission.max_element() > 0.0;
    let environment = if shapes.iter().any(emits) || !lights.is_empty() {
        Environment::None
    } else {
        warnings.push(UNLIT_WARNING.to_owned());
        Environment::Constant(Vec3::ONE)
    };
    let mut out = Scene {
        camera: Camera::look_at(DVec3::Z, DVec3::ZERO, DVec3::Y, 40.0),
        settings: SceneSettings::default(),
        materials,
        shapes,
        lights,
        environment,
        textures,
        warnings,
        cameras,
    };
    out.camera = match out.cameras.first() {
        Some(c) => {
            out.warnings.extend(c.note.clone());
            c.camera.clone()
        }
        None => {
            out.warnings.push(NO_CAMERA_WARNING.into());
            frame_bounds(&out)
        }
    };
    Ok(out)
}

/// The camera, and what it approximates (said when it is the one used).
fn node_camera(cam: &gltf::Camera, name: &str, world: &DMat4) -> (Camera, Option<String>) {
    let (vfov, note) = match cam.projection() {
        gltf::camera::Projection::Perspective(p) => ((p.yfov() as f64).to_degrees(), None),
        gltf::camera::Projection::Orthographic(_) => (
            40.0,
            Some(format!(
                "camera `{name}` is orthographic: rendered as a 40 degree perspective camera"
            )),
        ),
    };
    // glTF cameras look down their local -Z with +Y up.
    let position = world.transform_point3(DVec3::ZERO);
    let forward = world.transform_vector3(-DVec3::Z).normalize();
    let up = world.transform_vector3(DVec3::Y).normalize();
    let camera = Camera {
        position,
        forward,
        up,
        vfov_degrees: vfov,
        aperture_radius: 0.0,
        focus_distance: 1.0,
    };
    (camera, note)
}

/// A KHR_lights_punctual light placed by its node (lights shine down their
/// local -Z), or None (with a warning) for one that cannot emit.
fn punctual_light(
    light: &gltf::khr_lights_punctual::Light,
    world: &DMat4,
    warnings: &mut Vec<String>,
) -> Option<PunctualLight> {
    use gltf::khr_lights_punctual::Kind;
    let name = light
        .name()
        .map_or_else(|| format!("light {}", light.index()), str::to_owned);
    let intensity = Vec3::from(light.color()) * light.intensity();
    if !intensity.is_finite() || intensity.min_element() < 0.0 {
        warnings.push(format!(
            "light `{name}`: negative or non-finite intensity, skipped"
        ));
        return None;
    }
    let kind = match light.kind() {
        Kind::Point => PunctualKind::Point,
        Kind::Directional => PunctualKind::Directional,
        Kind::Spot {
            inner_cone_angle,
            outer_cone_angle,
        } => {
            let outer = (outer_cone_angle as f64).clamp(1e-6, std::f64::consts::FRAC_PI_2);
            PunctualKind::Spot {
                inner_cone: (inner_cone_angle as f64).clamp(0.0, outer),
                outer_cone: outer,
            }
        }
    };
    let range = light.range().map(|r| r as f64).filter(|r| *r > 0.0);
    let direction = world.transform_vector3(-DVec3::Z).normalize();
    if !direction.is_finite() {
        warnings.push(format!(
            "light `{name}`: its node's transform is singular, skipped"
        ));
        return None;
    }
    // The node's scale moves the light but, per the extension, changes
    // neither its range nor its intensity.
    Some(PunctualLight {
        name,
        kind,
        position: world.transform_point3(DVec3::ZERO),
        direction,
        intensity,
        range,
    })
}

/// A camera on +Z looking at the bounds' centre from far enough to see them whole.
fn frame_bounds(scene: &Scene) -> Camera {
    let (lo, hi) = scene.bounds().unwrap_or((-DVec3::ONE, DVec3::ONE));
    let center = (lo + hi) * 0.5;
    let radius = ((hi - lo).length() * 0.5).max(1e-6);
    let vfov = 40.0f64;
    let distance = radius / (vfov.to_radians() * 0.5).sin();
    Camera::look_at(center + DVec3::Z * distance, center, DVec3::Y, vfov)
}

/// What makes two primitives the same geometry: the accessors they read
/// (meshes differ in material, not in these).
#[derive(Clone, Copy, PartialEq, Eq, Hash)]
struct GeometryKey {
    mode: u32,
    indices: Option<usize>,
    /// POSITION, NORMAL, TEXCOORD_0, TEXCOORD_1, COLOR_0.
    attributes: [Option<usize>; 5],
}

impl GeometryKey {
    fn of(prim: &gltf::Primitive) -> Self {
        use gltf::Semantic;
        let accessor = |s: Semantic| prim.get(&s).map(|a| a.index());
        GeometryKey {
            mode: prim.mode().as_gl_enum(),
            indices: prim.indices().map(|a| a.index()),
            attributes: [
                accessor(Semantic::Positions),
                accessor(Semantic::Normals),
                accessor(Semantic::TexCoords(0)),
                accessor(Semantic::TexCoords(1)),
                accessor(Semantic::Colors(0)),
            ],
        }
    }
}

/// The node's EXT_mesh_gpu_instancing transforms (TRS per instance, in the
/// node's space), or None when it has none.
fn gpu_instances(
    node: &gltf::Node,
    document: &gltf::Document,
    buffers: &[Vec<u8>],
) -> Result<Option<Vec<DMat4>>> {
    let Some(ext) = node.extension_value("EXT_mesh_gpu_instancing") else {
        return Ok(None);
    };
    let at = format!(
        "node `{}`: EXT_mesh_gpu_instancing",
        node.name().unwrap_or("(unnamed)")
    );
    let attributes = ext
        .get("attributes")
        .and_then(|a| a.as_object())
        .with_context(|| format!("{at}: no attributes"))?;
    let read = |name: &str, width: usize| -> Result<Option<Vec<Vec<f64>>>> {
        let Some(index) = attributes.get(name) else {
            return Ok(None);
        };
        let accessor = index
            .as_u64()
            .and_then(|i| document.accessors().nth(i as usize))
            .with_context(|| format!("{at}.{name}: no such accessor {index}"))?;
        read_floats(&accessor, width, buffers)
            .with_context(|| format!("{at}.{name}"))
            .map(Some)
    };
    let translations = read("TRANSLATION", 3)?;
    let rotations = read("ROTATION", 4)?;
    let scales = read("SCALE", 3)?;
    let counts: Vec<usize> = [&translations, &rotations, &scales]
        .iter()
        .filter_map(|a| a.as_ref().map(Vec::len))
        .collect();
    let Some(&count) = counts.first() else {
        bail!("{at}: needs TRANSLATION, ROTATION or SCALE");
    };
    if counts.iter().any(|&c| c != count) {
        bail!("{at}: the attributes' counts differ ({counts:?})");
    }
    let instance = |i: usize| -> Result<DMat4> {
        let t = translations
            .as_ref()
            .map_or(DVec3::ZERO, |v| DVec3::from_slice(&v[i]));
        let r = rotations
            .as_ref()
            .map_or(DQuat::IDENTITY, |v| DQuat::from_slice(&v[i]));
        let s = scales
            .as_ref()
            .map_or(DVec3::ONE, |v| DVec3::from_slice(&v[i]));
        let m = DMat4::from_scale_rotation_translation(s, r.normalize(), t);
        if !m.is_finite() || m.determinant() == 0.0 {
            bail!("{at}: instance {i} has a singular or non-finite transform");
        }
        Ok(m)
    };
    (0..count).map(instance).collect::<Result<_>>().map(Some)
}

/// An accessor of `width` floats per element: f32, or normalized integers
/// (read as the specification maps them to [-1, 1] or [0, 1]).
fn read_floats(
    accessor: &gltf::Accessor,
    width: usize,
    buffers: &[Vec<u8>],
) -> Result<Vec<Vec<f64>>> {
    use gltf::accessor::{DataType, Dimensions, Iter};
    let dims = match accessor.dimensions() {
        Dimensions::Vec3 => 3,
        Dimensions::Vec4 => 4,
        other => bail!("expected {width} components, the accessor is {other:?}"),
    };
    if dims != width {
        bail!("expected {width} components, the accessor has {dims}");
    }
    let get = |b: gltf::Buffer| buffers.get(b.index()).map(|d| d.as_slice());
    let bad = || {
        anyhow::anyhow!(
            "accessor {} is out of its buffer's bounds",
            accessor.index()
        )
    };
    macro_rules! read {
        ($t:ty, $scale:expr) => {{
            let rows: Vec<Vec<f64>> = if width == 3 {
                Iter::<[$t; 3]>::new(accessor.clone(), get)
                    .ok_or_else(bad)?
                    .map(|v| v.iter().map(|&x| $scale(x)).collect())
                    .collect()
            } else {
                Iter::<[$t; 4]>::new(accessor.clone(), get)
                    .ok_or_else(bad)?
                    .map(|v| v.iter().map(|&x| $scale(x)).collect())
                    .collect()
            };
            rows
        }};
    }
    let rows = match (accessor.data_type(), accessor.normalized()) {
        (DataType::F32, _) => read!(f32, |x: f32| x as f64),
        (DataType::I8, true) => read!(i8, |x: i8| (x as f64 / 127.0).max(-1.0)),
        (DataType::U8, true) => read!(u8, |x: u8| x as f64 / 255.0),
        (DataType::I16, true) => read!(i16, |x: i16| (x as f64 / 32767.0).max(-1.0)),
        (DataType::U16, true) => read!(u16, |x: u16| x as f64 / 65535.0),
        (t, n) => bail!(
            "component type {t:?}{} is not allowed here",
            if n { " normalized" } else { "" }
        ),
    };
    if rows.iter().flatten().any(|x| !x.is_finite()) {
        bail!("non-finite value");
    }
    Ok(rows)
}

/// Refuses attributes and indices whose accessor type the glTF spec does not
/// allow for them: the gltf crate's readers meet them with `unreachable!`
/// (found by fuzzing, fuzz/regressions/gltf).
fn check_accessor_types(prim: &gltf::Primitive) -> Result<()> {
    use gltf::Semantic;
    use gltf::accessor::{DataType::*, Dimensions::*};
    let check = |what: String, a: &gltf::Accessor| -> Result<()> {
        let (t, d, n) = (a.data_type(), a.dimensions(), a.normalized());
        let allowed = match what.as_str() {
            "indices" => d == Scalar && matches!(t, U8 | U16 | U32),
            "POSITION" | "NORMAL" => d == Vec3 && t == F32,
            "TANGENT" => d == Vec4 && t == F32,
            w if w.starts_with("TEXCOORD") => {
                d == Vec2 && (t == F32 || (n && matches!(t, U8 | U16)))
            }
            w if w.starts_with("COLOR") => {
                matches!(d, Vec3 | Vec4) && (t == F32 || (n && matches!(t, U8 | U16)))
            }
            _ => true,
        };
        if !allowed {
            bail!(
                "accessor {} for {what} is {d:?} of {t:?}{}, which glTF does not allow there",
                a.index(),
                if n { " normalized" } else { "" }
            );
        }
        Ok(())
    };
    if let Some(indices) = prim.indices() {
        check("indices".into(), &indices)?;
    }
    for (semantic, accessor) in prim.attributes() {
        let name = match semantic {
            Semantic::Positions => "POSITION".to_string(),
            Semantic::Normals => "NORMAL".to_string(),
            Semantic::Tangents => "TANGENT".to_string(),
            Semantic::TexCoords(i) => format!("TEXCOORD_{i}"),
            Semantic::Colors(i) => format!("COLOR_{i}"),
            _ => continue,
        };
        check(name, &accessor)?;
    }
    Ok(())
}

/// The primitive as a mesh; `tangent_set` (when the file has normal maps)
/// generates MikkTSpace tangents on that UV set where it gives none.
fn primitive_mesh(
    prim: &gltf::Primitive,
    buffers: &[Vec<u8>],
    tangent_set: Option<u32>,
) -> Result<Option<Mesh>> {
    check_accessor_types(prim)?;
    let reader = prim.reader(|b| buffers.get(b.index()).map(|d| d.as_slice()));
    let positions: Vec<DVec3> = reader
        .read_positions()
        .context("no POSITION attribute")?
        .map(|p| Vec3::from(p).as_dvec3())
        .collect();
    if positions.iter().any(|p| !p.is_finite()) {
        bail!("non-finite vertex position");
    }
    let normals: Option<Vec<DVec3>> = reader
        .read_normals()
        .map(|n| n.map(|v| Vec3::from(v).as_dvec3()).collect());
    let indices: Vec<u32> = match reader.read_indices() {
        Some(i) => i.into_u32().collect(),
        None => (0..positions.len() as u32).collect(),
    };
    if let Some(bad) = indices.iter().find(|&&i| i as usize >= positions.len()) {
        bail!("index {bad} out of range ({} vertices)", positions.len());
    }
    let triangles: Vec<[u32; 3]> = match prim.mode() {
        Mode::Triangles => indices
            .chunks_exact(3)
            .map(|t| [t[0], t[1], t[2]])
            .collect(),
        // Strips alternate winding so every triangle keeps the first one's orientation.
        Mode::TriangleStrip => (2..indices.len())
            .map(|i| {
                let (a, b, c) = (indices[i - 2], indices[i - 1], indices[i]);
                if i % 2 == 0 { [a, b, c] } else { [b, a, c] }
            })
            .collect(),
        Mode::TriangleFan => (2..indices.len())
            .map(|i| [indices[0], indices[i - 1], indices[i]])
            .collect(),
        Mode::Points | Mode::Lines | Mode::LineLoop | Mode::LineStrip => return Ok(None),
    };
    let normals = normals.filter(|n| n.len() == positions.len() && n.iter().all(|v| v.is_finite()));
    let uv_set = |set: u32| {
        reader
            .read_tex_coords(set)
            .map(|t| t.into_f32().map(glam::Vec2::from).collect::<Vec<_>>())
            .filter(|t| t.len() == positions.len() && t.iter().all(|v| v.is_finite()))
    };
    let colors = reader
        .read_colors(0)
        .map(|c| c.into_rgba_f32().map(glam::Vec4::from).collect::<Vec<_>>())
        .filter(|c| c.len() == positions.len() && c.iter().all(|v| v.is_finite()));
    let uvs = [uv_set(0), uv_set(1)];
    let tangents = reader
        .read_tangents()
        .map(|t| t.map(glam::Vec4::from).collect::<Vec<_>>())
        .filter(|t| {
            t.len() == positions.len()
                && t.iter()
                    .all(|v| v.is_finite() && v.truncate() != Vec3::ZERO && v.w != 0.0)
        });
    let mut mesh = Mesh {
        positions,
        normals,
        triangles,
        uvs,
        colors,
        tangents,
    };
    if let (None, Some(set)) = (&mesh.tangents, tangent_set) {
        super::tangents::generate(&mut mesh, set.min(1) as usize);
    }
    Ok(Some(mesh))
}

fn material(m: &gltf::Material, warnings: &mut Vec<String>) -> Result<Material> {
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
        })
    };
    if m.occlusion_texture().is_some() {
        warnings.push(format!(
            "material `{name}`: the occlusion texture is ignored (a path tracer computes occlusion)"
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

/// Refuses accessors whose elements run past their buffer view, and views
/// past their buffer: the gltf crate's readers assert on them (found by
/// fuzzing, fuzz/regressions/gltf).
fn check_accessor_bounds(document: &gltf::Document, buffers: &[Vec<u8>]) -> Result<()> {
    let view_fits = |view: &gltf::buffer::View, at: &str| -> Result<()> {
        let held = buffers.get(view.buffer().index()).map_or(0, Vec::len);
        if view.offset().saturating_add(view.length()) > held {
            bail!(
                "{at}: bufferViews[{}] ends at byte {}, its buffer holds {held}",
                view.index(),
                view.offset().saturating_add(view.length())
            );
        }
        Ok(())
    };
    // Bytes `count` elements of `element` bytes take from `offset` at `stride`.
    let span = |offset: usize, count: usize, element: usize, stride: usize| {
        if count == 0 {
            offset
        } else {
            offset
                .saturating_add(stride.saturating_mul(count - 1))
                .saturating_add(element)
        }
    };
    for accessor in document.accessors() {
        let at = format!("accessors[{}]", accessor.index());
        let element = accessor.size();
        if let Some(view) = accessor.view() {
            view_fits(&view, &at)?;
            let stride = view.stride().unwrap_or(element);
            if stride < element {
                bail!("{at}: a byteStride of {stride} is shorter than its {element}-byte elements");
            }
            let end = span(accessor.offset(), accessor.count(), element, stride);
            if end > view.length() {
                bail!(
                    "{at}: {} elements need {end} bytes of bufferViews[{}], which has {}",
                    accessor.count(),
                    view.index(),
                    view.length()
                );
            }
        }
        if let Some(sparse) = accessor.sparse() {
            let (indices, values) = (sparse.indices(), sparse.values());
            let index_size = match indices.index_type() {
                gltf::accessor::sparse::IndexType::U8 => 1,
                gltf::accessor::sparse::IndexType::U16 => 2,
                gltf::accessor::sparse::IndexType::U32 => 4,
            };
            for (view, offset, size) in [
                (indices.view(), indices.offset(), index_size),
                (values.view(), values.offset(), element),
            ] {
                view_fits(&view, &at)?;
                let end = span(offset, sparse.count(), size, size);
                if end > view.length() {
                    bail!(
                        "{at}: its sparse part needs {end} bytes of bufferViews[{}], which has {}",
                        view.index(),
                        view.length()
                    );
                }
            }
        }
    }
    Ok(())
}

/// The bytes of every buffer: the GLB's binary chunk, `data:` URIs, or files
/// beside the scene (confined to its folder).
fn load_buffers(
    document: &gltf::Document,
    mut blob: Option<Vec<u8>>,
    assets: &dyn Assets,
) -> Result<Vec<Vec<u8>>> {
    let mut out = Vec::new();
    for buffer in document.buffers() {
        let at = format!("buffers[{}]", buffer.index());
        let data = match buffer.source() {
            gltf::buffer::Source::Bin => blob
                .take()
                .with_context(|| format!("{at}: the GLB has no binary chunk"))?,
            gltf::buffer::Source::Uri(uri) => read_uri(uri, assets).with_context(|| at.clone())?,
        };
        if data.len() < buffer.length() {
            bail!(
                "{at}: holds {} bytes, the file declares {}",
                data.len(),
                buffer.length()
            );
        }
        out.push(data);
    }
    Ok(out)
}

/// Refuses a GLB whose header's total length is not the file's: a shorter
/// one would let chunks run past the declared end unnoticed.
fn check_glb_length(bytes: &[u8]) -> Result<()> {
    let declared = bytes
        .get(8..12)
        .map(|b| u32::from_le_bytes(b.try_into().expect("four bytes")) as usize)
        .context("invalid glTF: the GLB header is shorter than 12 bytes")?;
    if declared != bytes.len() {
        bail!(
            "invalid glTF: the GLB header declares {declared} bytes, the file has {}",
            bytes.len()
        );
    }
    Ok(())
}

/// Refuses what the gltf crate would panic on instead of reporting (each
/// found by fuzzing, fuzz/regressions/gltf): a primitive whose POSITION
/// names an accessor the file does not have (its validation indexes it
/// unchecked), an image with neither `uri` nor `bufferView`, or with a
/// `bufferView` and no `mimeType` (`Image::source` unwraps them), and JSON
/// that is not strictly valid (invalid UTF-8 in a value the crate skips).
fn check_what_validation_misses(bytes: &[u8]) -> Result<()> {
    let json = if bytes.starts_with(b"glTF") {
        let length = bytes
            .get(12..16)
            .map(|b| u32::from_le_bytes(b.try_into().expect("four bytes")) as usize)
            .context("invalid glTF: the GLB has no JSON chunk")?;
        bytes
            .get(20..20 + length)
            .context("invalid glTF: the JSON chunk runs past the file")?
    } else {
        bytes
    };
    // Strict JSON (UTF-8 everywhere): the gltf crate's parser skips what it
    // ignores unchecked, so a file it accepts could escape these checks.
    let root: serde_json::Value =
        serde_json::from_slice(json).map_err(|e| anyhow::anyhow!("invalid glTF: {e}"))?;
    let accessors = root
        .get("accessors")
        .and_then(|a| a.as_array())
        .map_or(0, Vec::len);
    let images = root.get("images").and_then(|m| m.as_array());
    for (i, image) in images.into_iter().flatten().enumerate() {
        let (uri, view) = (image.get("uri"), image.get("bufferView"));
        if uri.is_none() && view.is_none() {
            bail!("invalid glTF: images[{i}] has neither `uri` nor `bufferView`");
        }
        if view.is_some() && image.get("mimeType").is_none() {
            bail!("invalid glTF: images[{i}] has a `bufferView` and no `mimeType`");
        }
    }
    let meshes = root.get("meshes").and_then(|m| m.as_array());
    for (m, mesh) in meshes.into_iter().flatten().enumerate() {
        let primitives = mesh.get("primitives").and_then(|p| p.as_array());
        for (p, primitive) in primitives.into_iter().flatten().enumerate() {
            let position = primitive
                .get("attributes")
                .and_then(|a| a.get("POSITION"))
                .and_then(|i| i.as_u64());
            if let Some(i) = position
                && i as usize >= accessors
            {
                bail!(
                    "invalid glTF: meshes[{m}].primitives[{p}].attributes.POSITION names accessor {i}, the file has {accessors}"
                );
            }
        }
    }
    Ok(())
}

/// A glTF URI: an embedded base64 `data:` URI, or a relative file reference.
pub(super) fn read_uri(uri: &str, assets: &dyn Assets) -> Result<Vec<u8>> {
    if let Some(rest) = uri.strip_prefix("data:") {
        let (_, payload) = rest
            .split_once(";base64,")
            .context("only base64 data: URIs are supported")?;
        return base64::engine::general_purpose::STANDARD
            .decode(payload)
            .context("invalid base64 in a data: URI");
    }
    assets.read(&confined_path(uri)?)
}

fn wrap(mode: gltf::texture::WrappingMode) -> Wrap {
    match mode {
        gltf::texture::WrappingMode::ClampToEdge => Wrap::Clamp,
        gltf::texture::WrappingMode::MirroredRepeat => Wrap::Mirror,
        gltf::texture::WrappingMode::Repeat => Wrap::Repeat,
    }
}

/// KHR_texture_transform's parameters.
struct UvTransform {
    offset: [f32; 2],
    rotation: f32,
    scale: [f32; 2],
    tex_coord: Option<u32>,
}

impl UvTransform {
    /// From the extension's JSON object, with its defaults for what it omits.
    fn from_json(v: &serde_json::Value) -> Self {
        let pair = |key: &str, default: f32| {
            let get = |i: usize| {
                v.get(key)
                    .and_then(|a| a.get(i))
                    .and_then(|x| x.as_f64())
                    .map_or(default, |x| x as f32)
            };
            [get(0), get(1)]
        };
        UvTransform {
            offset: pair("offset", 0.0),
            rotation: v.get("rotation").and_then(|r| r.as_f64()).unwrap_or(0.0) as f32,
            scale: pair("scale", 1.0),
            tex_coord: v.get("texCoord").and_then(|t| t.as_u64()).map(|t| t as u32),
        }
    }
}

/// A slot's texture reference, with KHR_texture_transform as a 2x3 matrix
/// T * R * S.
fn texture_ref(
    texture: &gltf::Texture,
    tex_coord: u32,
    transform: Option<UvTransform>,
) -> TextureRef {
    let sampler = texture.sampler();
    let mut r = TextureRef {
        texture: texture.index(),
        tex_coord,
        transform: TextureRef::IDENTITY,
        wrap: [wrap(sampler.wrap_s()), wrap(sampler.wrap_t())],
    };
    if let Some(t) = transform {
        let ([ox, oy], rot, [sx, sy]) = (t.offset, t.rotation, t.scale);
        let (c, s) = (rot.cos(), rot.sin());
        // uv' = T R S uv with R = [[cos, sin], [-sin, cos]] (row-major): the
        // extension's GLSL matrix read as rows, which is what its sample
        // model TextureTransformTest checks (the column reading turns the
        // arrow the opposite way).
        r.transform = [c * sx, s * sy, ox, -s * sx, c * sy, oy];
        if let Some(set) = t.tex_coord {
            r.tex_coord = set;
        }
    }
    r
}

/// Every image of the file decoded to RGBA8, in texture order (a texture
/// names its image). Images come from the GLB, data: URIs or files beside
/// the scene.
fn load_textures(
    document: &gltf::Document,
    buffers: &[Vec<u8>],
    assets: &dyn Assets,
    budget: &Budget,
) -> Result<Vec<Texture>> {
    let mut images = Vec::new();
    for image in document.images() {
        let at = format!("images[{}]", image.index());
        let bytes = match image.source() {
            gltf::image::Source::View { view, .. } => {
                let buffer = buffers
                    .get(view.buffer().index())
                    .with_context(|| format!("{at}: missing buffer"))?;
                let end = view.offset() + view.length();
                buffer
                    .get(view.offset()..end)
                    .with_context(|| format!("{at}: buffer view out of range"))?
                    .to_vec()
            }
            gltf::image::Source::Uri { uri, .. } => {
                read_uri(uri, assets).with_context(|| at.clone())?
            }
        };
        let (declared_w, declared_h) = budget::image_dimensions(&bytes)
            .with_context(|| format!("{at}: cannot read the image's header"))?;
        budget.take_image(&at, declared_w, declared_h, 4)?;
        let decoded = image::load_from_memory(&bytes)
            .with_context(|| format!("{at}: cannot decode the image"))?;
        let rgba = decoded.into_rgba8();
        let (width, height) = rgba.dimensions();
        let texels = rgba
            .chunks_exact(4)
            .map(|p| [p[0], p[1], p[2], p[3]])
            .collect();
        drop(rgba);
        images.push(Texture {
            name: image.name().map_or_else(|| at.clone(), str::to_owned),
            width,
            height,
            texels: std::sync::Arc::new(texels),
        });
    }
    document
        .textures()
        .map(|t| {
            images
                .get(t.source().index())
                .cloned()
                .with_context(|| format!("textures[{}]: no image", t.index()))
        })
        .collect()
}
