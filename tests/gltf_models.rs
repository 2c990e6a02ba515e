//! Every shared glTF sample model loads, with the warnings expected of it, and
//! malformed glTF is an error naming the problem, never a panic. (Rendering
//! them on the GPU is tests/gpu/models.rs.)

use caustic::scene::assets::Directory;
use caustic::scene::{Lighting, load_scene, load_scene_from_bytes};
use std::path::{Path, PathBuf};

fn test_data(p: &str) -> PathBuf {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data")
        .join(p);
    assert!(path.exists(), "test data missing: {}", path.display());
    path
}

/// `<Model>/<Model>.glb`, else `<Model>/glTF*/<Model>.gltf`.
pub fn model_path(model: &str) -> PathBuf {
    let dir = test_data(&format!("gltf/{model}"));
    let glb = dir.join(format!("{model}.glb"));
    if glb.exists() {
        return glb;
    }
    for variant in ["glTF", "glTF-Embedded", "glTF-Binary"] {
        let p = dir.join(variant).join(format!("{model}.gltf"));
        if p.exists() {
            return p;
        }
    }
    panic!("no .glb or .gltf for {model}");
}

/// (model, a phrase each expected warning contains). Every model lacking a
/// camera or an emitter also gets those two warnings; they are not listed.
const MODELS: &[(&str, &[&str])] = &[
    ("Avocado", &[]),
    ("Box", &[]),
    ("BoxInterleaved", &[]),
    ("BoxTextured", &[]),
    ("BoxTexturedNonPowerOfTwo", &[]),
    ("BoxVertexColors", &[]),
    ("Cameras", &[]),
    ("EmissiveStrengthTest", &[]),
    ("MeshPrimitiveModes", &["skipped point and line primitives"]),
    ("MetalRoughSpheresNoTextures", &[]),
    ("NormalTangentTest", &["occlusion texture is ignored"]),
    ("OrientationTest", &[]),
    ("SimpleInstancing", &[]),
    ("SimpleSparseAccessor", &[]),
    ("Suzanne", &[]),
    ("TextureCoordinateTest", &[]),
    ("TextureTransformTest", &[]),
    ("TransmissionTest", &["KHR_xmp"]),
    ("Triangle", &[]),
    ("TriangleWithoutIndices", &[]),
];

const ROUTINE: &[&str] = &[
    "no camera",
    // Which lighting the loader chose, and why (every glTF file says).
    "lit by",
    "occlusion texture is ignored",
];

#[test]
fn every_shared_model_loads_with_the_expected_warnings() {
    let on_disk: Vec<String> = std::fs::read_dir(test_data("gltf"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    for model in &on_disk {
        assert!(
            MODELS.iter().any(|(m, _)| m == model),
            "{model} is in tests/data/gltf but not in the table"
        );
    }
    for (model, expected) in MODELS {
        let (scene, _) =
            load_scene(&model_path(model)).unwrap_or_else(|e| panic!("{model}: {e:#}"));
        assert!(scene.triangle_count() > 0, "{model} has triangles");
        // The emissive cubes light themselves (16% of the studio's power),
        // TransmissionTest's emissive labels do not (2%): src/scene/studio.rs.
        let lighting = match *model {
            "EmissiveStrengthTest" => Lighting::Scene,
            "TransmissionTest" => Lighting::Both,
            _ => Lighting::Studio,
        };
        assert_eq!(scene.lighting, lighting, "{model}: {:?}", scene.warnings);
        for phrase in *expected {
            assert!(
                scene.warnings.iter().any(|w| w.message.contains(phrase)),
                "{model}: no warning about {phrase:?} in {:?}",
                scene.warnings
            );
        }
        for w in &scene.warnings {
            let known = expected
                .iter()
                .chain(ROUTINE)
                .any(|p| w.message.contains(p));
            assert!(known, "{model}: unexpected warning {w:?}");
        }
    }
}

/// Primitives reading the same accessors share one mesh, and
/// EXT_mesh_gpu_instancing places a mesh once per instance.
#[test]
fn shared_geometry_is_loaded_once() {
    let (instancing, _) = load_scene(&model_path("SimpleInstancing")).unwrap();
    assert_eq!(instancing.shapes.len(), 125, "one shape per instance");
    assert_eq!(instancing.stored_triangle_count(), 12);
    assert_eq!(instancing.triangle_count(), 125 * 12);
    let (lo, hi) = instancing.bounds().unwrap();
    assert!(
        lo.cmple(glam::DVec3::splat(0.5)).all() && hi.cmpge(glam::DVec3::splat(10.0)).all(),
        "the instances spread over the 10-unit grid: {lo} .. {hi}"
    );
    // 98 spheres reading one POSITION/indices pair, in 98 materials.
    let (spheres, _) = load_scene(&model_path("MetalRoughSpheresNoTextures")).unwrap();
    let (stored, rendered) = (spheres.stored_triangle_count(), spheres.triangle_count());
    assert!(
        rendered > 1_000_000 && stored * 50 < rendered,
        "{stored} of {rendered}"
    );
    assert!(spheres.has_shared_meshes() && instancing.has_shared_meshes());
    let (box_scene, _) = load_scene(&model_path("Box")).unwrap();
    assert!(!box_scene.has_shared_meshes());
}

#[test]
fn malformed_gltf_is_an_error_not_a_panic() {
    let glb = std::fs::read(test_data("scenes/cornell_lambert.glb")).unwrap();
    let gltf_text = std::fs::read_to_string(test_data("scenes/cornell_lambert.gltf")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&gltf_text).unwrap();
    let dir = Directory(test_data("scenes"));
    let with = |edit: &dyn Fn(&mut serde_json::Value)| {
        let mut j = json.clone();
        edit(&mut j);
        serde_json::to_vec(&j).unwrap()
    };
    let cases: Vec<(&str, Vec<u8>, &str)> = vec![
        ("truncated GLB", glb[..glb.len() / 2].to_vec(), "glTF"),
        (
            "accessor beyond its buffer view",
            with(&|j| j["accessors"][1]["count"] = 100000.into()),
            "",
        ),
        (
            "index out of range",
            with(&|j| {
                // Point the index accessor at the position data: floats read as u16 indices.
                j["accessors"][0]["byteOffset"] = 0.into();
                j["accessors"][0]["count"] = 6.into();
                j["bufferViews"][0]["byteLength"] = 12.into();
                j["accessors"][1]["count"] = 1.into();
            }),
            "",
        ),
        (
            "instancing attribute naming no accessor",
            with(&|j| {
                j["nodes"][0]["extensions"] = serde_json::json!(
                    {"EXT_mesh_gpu_instancing": {"attributes": {"TRANSLATION": 99}}}
                )
            }),
            "TRANSLATION: no such accessor 99",
        ),
        (
            "instancing attribute of the wrong type",
            with(&|j| {
                j["nodes"][0]["extensions"] = serde_json::json!(
                    {"EXT_mesh_gpu_instancing": {"attributes": {"SCALE": 0}}}
                )
            }),
            "SCALE: expected 3 components",
        ),
        (
            "volume attenuation distance of 0",
            with(&|j| {
                j["extensionsUsed"] = serde_json::json!(["KHR_materials_volume"]);
                j["materials"][0]["extensions"] = serde_json::json!(
                    {"KHR_materials_volume": {"thicknessFactor": 1, "attenuationDistance": 0}}
                )
            }),
            "attenuationDistance must be above 0",
        ),
        (
            "URI escaping the folder",
            with(&|j| j["buffers"][0]["uri"] = "../../etc/passwd".into()),
            "outside",
        ),
        (
            "absolute URI",
            with(&|j| j["buffers"][0]["uri"] = "/etc/passwd".into()),
            "relative",
        ),
        (
            "remote URI",
            with(&|j| j["buffers"][0]["uri"] = "https://example.com/x.bin".into()),
            "relative",
        ),
    ];
    for (what, bytes, needle) in cases {
        match load_scene_from_bytes(&bytes, &dir) {
            Ok(_) => panic!("{what}: accepted"),
            Err(e) => {
                let msg = format!("{e:#}");
                assert!(msg.contains(needle), "{what}: {msg:?} lacks {needle:?}");
            }
        }
    }
}

#[test]
fn nan_positions_are_rejected() {
    // A one-triangle glTF whose second vertex is NaN, in a data: URI.
    let floats: [f32; 9] = [0.0, 0.0, 0.0, f32::NAN, 0.0, 0.0, 0.0, 1.0, 0.0];
    let bytes: Vec<u8> = floats.iter().flat_map(|f| f.to_le_bytes()).collect();
    use base64::Engine;
    let uri = format!(
        "data:application/octet-stream;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(&bytes)
    );
    let doc = serde_json::json!({
        "asset": {"version": "2.0"},
        "scene": 0, "scenes": [{"nodes": [0]}], "nodes": [{"mesh": 0}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0}}]}],
        "buffers": [{"byteLength": 36, "uri": uri}],
        "bufferViews": [{"buffer": 0, "byteLength": 36}],
        "accessors": [{"bufferView": 0, "componentType": 5126, "count": 3, "type": "VEC3", "min": [0, 0, 0], "max": [1, 1, 0]}],
    });
    let err = load_scene_from_bytes(
        &serde_json::to_vec(&doc).unwrap(),
        &Directory(PathBuf::from(".")),
    )
    .unwrap_err();
    assert!(format!("{err:#}").contains("non-finite"), "{err:#}");
}

/// KHR_lights_punctual: a spot light on a node turned to face down; the
/// node's scale moves nothing but the position (range and intensity keep
/// their values, as the extension says), and a lit file gets no default
/// environment.
#[test]
fn punctual_lights_are_placed_by_their_nodes() {
    use caustic::scene::{Environment, PunctualKind};
    let half = std::f64::consts::FRAC_1_SQRT_2;
    let doc = serde_json::json!({
        "asset": {"version": "2.0"},
        "extensionsUsed": ["KHR_lights_punctual"],
        "extensions": {"KHR_lights_punctual": {"lights": [
            {"type": "spot", "name": "lamp", "color": [1.0, 0.5, 0.25], "intensity": 8.0, "range": 5.0,
             "spot": {"innerConeAngle": 0.2, "outerConeAngle": 0.4}}
        ]}},
        "scene": 0, "scenes": [{"nodes": [0]}],
        "nodes": [{"translation": [0.0, 2.0, 0.0], "scale": [3.0, 3.0, 3.0],
                   "rotation": [-half, 0.0, 0.0, half],
                   "extensions": {"KHR_lights_punctual": {"light": 0}}}],
    });
    let (scene, _) = load_scene_from_bytes(
        &serde_json::to_vec(&doc).unwrap(),
        &Directory(PathBuf::from(".")),
    )
    .unwrap();
    assert_eq!(scene.lights.len(), 1);
    let light = &scene.lights[0];
    assert_eq!(light.name, "lamp");
    assert!((light.position - glam::DVec3::new(0.0, 2.0, 0.0)).length() < 1e-9);
    assert!(
        (light.direction - glam::DVec3::NEG_Y).length() < 1e-6,
        "-Z turned 90 degrees about x points down: {}",
        light.direction
    );
    assert_eq!(light.intensity, glam::Vec3::new(8.0, 4.0, 2.0));
    assert_eq!(light.range, Some(5.0));
    let PunctualKind::Spot {
        inner_cone,
        outer_cone,
    } = light.kind
    else {
        panic!("{:?}", light.kind)
    };
    assert!((inner_cone - 0.2).abs() < 1e-6 && (outer_cone - 0.4).abs() < 1e-6);
    assert_eq!(scene.environment, Environment::None);
    assert!(
        scene
            .warnings
            .iter()
            .all(|w| !w.message.contains("extension")),
        "{:?}",
        scene.warnings
    );
}

/// KHR_texture_transform applies to every texture slot, the normal map's
/// included (which the gltf crate leaves as raw JSON), texCoord override too.
#[test]
fn normal_textures_take_their_texture_transform() {
    use caustic::scene::Bsdf;
    let png = {
        let mut bytes = Vec::new();
        image::RgbaImage::from_pixel(1, 1, image::Rgba([128, 128, 255, 255]))
            .write_to(
                &mut std::io::Cursor::new(&mut bytes),
                image::ImageFormat::Png,
            )
            .unwrap();
        use base64::Engine;
        format!(
            "data:image/png;base64,{}",
            base64::engine::general_purpose::STANDARD.encode(bytes)
        )
    };
    let doc = serde_json::json!({
        "asset": {"version": "2.0"},
        "extensionsUsed": ["KHR_texture_transform"],
        "scene": 0, "scenes": [{"nodes": []}], "nodes": [],
        "images": [{"uri": png}], "textures": [{"source": 0}],
        "materials": [{"normalTexture": {"index": 0, "scale": 0.5, "extensions": {
            "KHR_texture_transform": {"offset": [0.25, 0.5], "scale": [2.0, 3.0], "texCoord": 1}
        }}}],
    });
    let (scene, _) = load_scene_from_bytes(
        &serde_json::to_vec(&doc).unwrap(),
        &Directory(PathBuf::from(".")),
    )
    .unwrap();
    let Bsdf::GltfPbr(pbr) = &scene.materials[0].bsdf else {
        panic!("{:?}", scene.materials[0].bsdf)
    };
    let (normal, scale) = pbr.normal_texture.unwrap();
    assert_eq!(scale, 0.5);
    assert_eq!(normal.tex_coord, 1);
    assert_eq!(normal.transform, [2.0, 0.0, 0.25, 0.0, 3.0, 0.5]);
}

/// A GLB whose JSON chunk is `json` and whose other chunks are `glb`'s.
fn with_json(glb: &[u8], json: &serde_json::Value) -> Vec<u8> {
    let old = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    let mut chunk = serde_json::to_vec(json).unwrap();
    chunk.resize(chunk.len().next_multiple_of(4), b' ');
    let rest = &glb[20 + old..];
    let total = 20 + chunk.len() + rest.len();
    let mut out = glb[..8].to_vec();
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(chunk.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&chunk);
    out.extend_from_slice(rest);
    out
}

/// `extensionsRequired` naming an extension caustic implements loads (the
/// gltf crate alone refuses EXT_mesh_gpu_instancing there); one it does not
/// is refused by name.
#[test]
fn required_extensions_caustic_implements_load_and_others_are_named() {
    let glb = std::fs::read(model_path("SimpleInstancing")).unwrap();
    let length = u32::from_le_bytes(glb[12..16].try_into().unwrap()) as usize;
    let mut json: serde_json::Value = serde_json::from_slice(&glb[20..20 + length]).unwrap();
    let dir = Directory(PathBuf::from("."));
    let (plain, _) = load_scene_from_bytes(&glb, &dir).unwrap();

    json["extensionsRequired"] = serde_json::json!(["EXT_mesh_gpu_instancing"]);
    let (required, _) =
        load_scene_from_bytes(&with_json(&glb, &json), &dir).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(required.shapes.len(), plain.shapes.len());
    assert_eq!(required.triangle_count(), plain.triangle_count());

    json["extensionsRequired"] =
        serde_json::json!(["EXT_mesh_gpu_instancing", "KHR_draco_mesh_compression"]);
    let err = load_scene_from_bytes(&with_json(&glb, &json), &dir).unwrap_err();
    let msg = format!("{err:#}");
    assert!(
        msg.contains("KHR_draco_mesh_compression") && !msg.contains("EXT_mesh_gpu_instancing"),
        "{msg}"
    );
}

/// Area-weighted statistics of a scene's surface: total area, bounds, and
/// the mean and second moment of the base colour texture's UV (after its
/// texture transform), which do not depend on vertex order.
struct Surface {
    area: f64,
    bounds: (glam::DVec3, glam::DVec3),
    uv_mean: glam::DVec2,
    uv_square: glam::DVec2,
}

fn surface(scene: &caustic::scene::Scene) -> Surface {
    use caustic::scene::{Bsdf, Shape};
    let (mut area, mut uv_sum, mut uv_sq) = (0.0, glam::DVec2::ZERO, glam::DVec2::ZERO);
    for shape in &scene.shapes {
        let Shape::Mesh {
            mesh,
            object_to_world,
            material,
        } = shape
        else {
            continue;
        };
        let transform = match &scene.materials[*material].bsdf {
            Bsdf::GltfPbr(p) => p.base_color_texture.map(|t| t.transform),
            _ => None,
        };
        let uv_of = |i: u32| {
            let uv = mesh.uvs[0]
                .as_ref()
                .map_or(glam::Vec2::ZERO, |u| u[i as usize]);
            let [a, b, c, d, e, f] = transform.unwrap_or([1.0, 0.0, 0.0, 0.0, 1.0, 0.0]);
            glam::DVec2::new(
                (a * uv.x + b * uv.y + c) as f64,
                (d * uv.x + e * uv.y + f) as f64,
            )
        };
        for t in &mesh.triangles {
            let p = t.map(|i| object_to_world.transform_point3(mesh.positions[i as usize]));
            let a = 0.5 * (p[1] - p[0]).cross(p[2] - p[0]).length();
            let uv = (uv_of(t[0]) + uv_of(t[1]) + uv_of(t[2])) / 3.0;
            area += a;
            uv_sum += uv * a;
            uv_sq += uv * uv * a;
        }
    }
    Surface {
        area,
        bounds: scene.bounds().unwrap(),
        uv_mean: uv_sum / area,
        uv_square: uv_sq / area,
    }
}

/// Files as compressing pipelines write them (tests/data/pipelines: mesh
/// quantization, meshopt compression, WebP textures) load as their
/// uncompressed twins: the same triangles, the same surface within the
/// quantization step, the same texels.
#[test]
fn pipeline_extensions_load_as_their_uncompressed_twins() {
    let pipelines = test_data("pipelines");
    let cases = [
        ("BoxTextured", &["quantized", "meshopt", "webp"][..]),
        ("Avocado", &["quantized", "meshopt"][..]),
    ];
    for (model, variants) in cases {
        let (twin, _) = load_scene(&pipelines.join(format!("{model}.glb"))).unwrap();
        let want = surface(&twin);
        let size = (want.bounds.1 - want.bounds.0).length();
        for variant in variants {
            let file = format!("{model}.{variant}.glb");
            let (scene, _) =
                load_scene(&pipelines.join(&file)).unwrap_or_else(|e| panic!("{file}: {e:#}"));
            assert!(
                scene
                    .warnings
                    .iter()
                    .all(|w| !w.message.contains("extension")),
                "{file}: {:?}",
                scene.warnings
            );
            assert_eq!(scene.triangle_count(), twin.triangle_count(), "{file}");
            let got = surface(&scene);
            let close = |a: f64, b: f64, tol: f64| (a - b).abs() <= tol;
            assert!(
                close(got.area, want.area, 2e-3 * want.area),
                "{file}: area {} against {}",
                got.area,
                want.area
            );
            for (g, w) in [(got.bounds.0, want.bounds.0), (got.bounds.1, want.bounds.1)] {
                assert!(
                    (g - w).length() < 1e-3 * size,
                    "{file}: bounds {g} against {w}"
                );
            }
            for (g, w) in [(got.uv_mean, want.uv_mean), (got.uv_square, want.uv_square)] {
                assert!(
                    (g - w).length() < 2e-3 * w.length().max(1.0),
                    "{file}: UV {g} against {w}"
                );
            }
            let normals = |s: &caustic::scene::Scene| {
                s.shapes.iter().all(|shape| match shape {
                    caustic::scene::Shape::Mesh { mesh, .. } => mesh
                        .normals
                        .as_ref()
                        .is_some_and(|n| n.iter().all(|v| (v.length() - 1.0).abs() < 1e-6)),
                    _ => true,
                })
            };
            assert!(normals(&scene), "{file}: unit normals");
            assert_eq!(scene.textures.len(), twin.textures.len(), "{file}");
            if *variant == "webp" {
                assert_eq!(
                    scene.textures[0].texels, twin.textures[0].texels,
                    "lossless WebP"
                );
            }
        }
    }
}

/// KHR_texture_basisu (KTX2) images are not decoded: a file requiring the
/// extension is refused naming it; one that lists it as optional renders
/// its PNG fallback, with a warning saying so.
#[test]
fn ktx2_textures_are_refused_when_required_and_fall_back_when_optional() {
    let pipelines = test_data("pipelines");
    let err = load_scene(&pipelines.join("BoxTextured.basisu.gltf"))
        .map(|_| ())
        .unwrap_err();
    let message = format!("{err:#}");
    assert!(message.contains("KHR_texture_basisu"), "{message}");
    let (scene, _) = load_scene(&pipelines.join("BoxTextured.basisu-optional.gltf")).unwrap();
    let (twin, _) = load_scene(&pipelines.join("BoxTextured.glb")).unwrap();
    assert_eq!(
        scene.textures[0].texels, twin.textures[0].texels,
        "the PNG fallback"
    );
    assert!(
        scene
            .warnings
            .iter()
            .any(|w| w.message.contains("KHR_texture_basisu") && w.message.contains("fallback")),
        "{:?}",
        scene.warnings
    );
}
