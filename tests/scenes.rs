//! Scene loading without a GPU: every shipped scene, the CIS 565 format's
//! semantics, and bad input that must fail with a message naming the field.

use caustic::scene::{Bsdf, SceneFormat, Shape, load_scene, load_scene_from_str};
use std::path::Path;

fn repo(p: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn load_str(json: &str) -> anyhow::Result<caustic::scene::Scene> {
    load_scene_from_str(json, &repo("scenes")).map(|(s, _)| s)
}

fn error_of(json: &str) -> String {
    match load_str(json) {
        Ok(_) => panic!("expected an error for {json}"),
        Err(e) => format!("{e:#}"),
    }
}

#[test]
fn every_shipped_scene_loads_in_its_format() {
    let expected = [
        ("cornell_box.json", SceneFormat::Native),
        ("cornell_lambert.json", SceneFormat::Native),
        ("cornell_cis565.json", SceneFormat::Cis565),
        ("furnace.json", SceneFormat::Native),
    ];
    for (file, format) in expected {
        let (scene, got) =
            load_scene(&repo("scenes").join(file)).unwrap_or_else(|e| panic!("{file}: {e:#}"));
        assert_eq!(got, format, "{file}");
        assert!(!scene.shapes.is_empty(), "{file} has shapes");
    }
    let shared = repo("tests/data/scenes/cornell_lambert.glb");
    assert!(shared.exists(), "test data missing: {}", shared.display());
    let (glb, format) = load_scene(&shared).unwrap();
    assert_eq!(format, SceneFormat::Gltf);
    let (twin, _) = load_scene(&repo("scenes/cornell_lambert.json")).unwrap();
    assert_eq!(glb.triangle_count(), twin.triangle_count());
    assert_eq!(
        glb.camera.vfov_degrees.round(),
        twin.camera.vfov_degrees.round()
    );
}

const CIS565: &str = r#"{
  "Materials": {
    "light": { "TYPE": "Emitting", "RGB": [1.0, 0.5, 0.25], "EMITTANCE": 4.0 },
    "white": { "TYPE": "Diffuse", "RGB": [0.8, 0.8, 0.8] },
    "mirror": { "TYPE": "Specular", "RGB": [0.9, 0.9, 0.9], "SPECRGB": [0.5, 0.6, 0.7] },
    "glass": { "TYPE": "Refractive", "RGB": [1, 1, 1], "IOR": 1.5 }
  },
  "Camera": { "RES": [320, 240], "FOVY": 22.5, "ITERATIONS": 100, "DEPTH": 8, "FILE": "x",
              "EYE": [0, 5, 10], "LOOKAT": [0, 5, 0], "UP": [0, 1, 0] },
  "Objects": [
    { "TYPE": "sphere", "MATERIAL": "glass", "TRANS": [1, 2, 3], "ROTAT": [0, 0, 0], "SCALE": [2, 2, 2] },
    { "TYPE": "cube", "MATERIAL": "light", "TRANS": [0, 10, 0], "ROTAT": [0, 0, 90], "SCALE": [3, 0.3, 3] }
  ]
}"#;

#[test]
fn cis565_scenes_follow_the_base_code_semantics() {
    let (scene, format) = load_scene_from_str(CIS565, Path::new(".")).unwrap();
    assert_eq!(format, SceneFormat::Cis565);
    // FOVY is the half-angle.
    assert_eq!(scene.camera.vfov_degrees, 45.0);
    assert_eq!(
        (scene.settings.width, scene.settings.height),
        (Some(320), Some(240))
    );
    assert_eq!(scene.settings.spp, Some(100));
    // DEPTH counts path segments: 8 segments are 7 scattering events.
    assert_eq!(scene.settings.max_depth, Some(7));
    let light = scene.materials.iter().find(|m| m.name == "light").unwrap();
    assert_eq!(light.emission.to_array(), [4.0, 2.0, 1.0]);
    let mirror = scene.materials.iter().find(|m| m.name == "mirror").unwrap();
    assert_eq!(
        mirror.bsdf,
        Bsdf::Mirror {
            tint: glam::Vec3::new(0.5, 0.6, 0.7)
        }
    );
    // The base code's sphere has radius 0.5: SCALE 2 gives radius 1.
    let Shape::Sphere {
        object_to_world, ..
    } = &scene.shapes[0]
    else {
        panic!("sphere first")
    };
    let (lo, hi) = caustic::scene::sphere_bounds(object_to_world);
    assert!(
        (lo - glam::DVec3::new(0.0, 1.0, 2.0)).length() < 1e-12
            && (hi - glam::DVec3::new(2.0, 3.0, 4.0)).length() < 1e-12
    );
    // The unit cube [-0.5, 0.5]^3, rotated 90 degrees about z, then scaled (3, 0.3, 3) first.
    let Shape::Mesh {
        mesh,
        object_to_world,
        ..
    } = &scene.shapes[1]
    else {
        panic!("cube second")
    };
    let cube = mesh.transformed(object_to_world);
    let (mut lo, mut hi) = (glam::DVec3::splat(f64::MAX), glam::DVec3::splat(f64::MIN));
    for p in &cube.positions {
        lo = lo.min(*p);
        hi = hi.max(*p);
    }
    assert!(
        (hi - lo - glam::DVec3::new(0.3, 3.0, 3.0)).length() < 1e-9,
        "extent {:?}",
        hi - lo
    );
}

#[test]
fn cis565_bad_input_names_the_field() {
    let cases = [
        (
            CIS565.replace("\"Refractive\"", "\"Glossy\""),
            "Materials.glass.TYPE",
        ),
        (
            CIS565.replace("\"MATERIAL\": \"glass\"", "\"MATERIAL\": \"nope\""),
            "Objects[0].MATERIAL",
        ),
        (
            CIS565.replace("\"TYPE\": \"sphere\"", "\"TYPE\": \"torus\""),
            "Objects[0].TYPE",
        ),
        (
            CIS565.replace("\"FOVY\": 22.5", "\"FOVY\": 120"),
            "Camera.FOVY",
        ),
        (
            CIS565.replace("\"RES\": [320, 240]", "\"RES\": [320]"),
            "Camera.RES",
        ),
        (
            CIS565.replace("\"IOR\": 1.5", "\"IOR\": 0.5"),
            "Materials.glass.IOR",
        ),
        (
            CIS565.replace("\"SCALE\": [2, 2, 2]", "\"SCALE\": [2, 0, 2]"),
            "Objects[0].SCALE",
        ),
        (
            CIS565.replace("\"EMITTANCE\": 4.0", "\"EMITTANCE\": \"bright\""),
            "Materials.light.EMITTANCE",
        ),
    ];
    for (json, field) in cases {
        let err = error_of(&json);
        assert!(err.contains(field), "error {err:?} does not name {field}");
    }
}

const NATIVE: &str = r#"{
  "camera": { "position": [0, 0, 5], "look_at": [0, 0, 0], "vfov": 40 },
  "materials": { "m": { "type": "diffuse", "albedo": [0.5, 0.5, 0.5] } },
  "shapes": [ { "type": "sphere", "radius": 1, "material": "m" } ]
}"#;

fn with_light(light: &str) -> String {
    NATIVE.replace(
        "\"shapes\":",
        &format!("\"lights\": [{light}],\n  \"shapes\":"),
    )
}

#[test]
fn native_bad_input_names_the_field() {
    let cases = [
        (
            NATIVE.replace("\"vfov\": 40", "\"vfov\": 40, \"zoom\": 2"),
            "zoom",
        ),
        (
            NATIVE.replace("\"material\": \"m\"", "\"material\": \"x\""),
            "x",
        ),
        (NATIVE.replace("\"diffuse\"", "\"velvet\""), "velvet"),
        (
            NATIVE.replace("[0.5, 0.5, 0.5]", "[0.5, 0.5]"),
            "materials.m",
        ),
        (
            NATIVE.replace(
                "\"type\": \"sphere\", \"radius\": 1",
                "\"type\": \"mesh\", \"file\": \"missing.obj\"",
            ),
            "missing.obj",
        ),
        (NATIVE.replace("\"radius\": 1", "\"radius\": -1"), "radius"),
        (
            with_light(
                r#"{"type": "spot", "position": [0, 2, 0], "look_at": [0, 0, 0], "intensity": [1, 1, 1], "outer_degrees": 120}"#,
            ),
            "lights[0]: outer_degrees must be in (0, 90]",
        ),
        (
            with_light(r#"{"type": "point", "position": [0, 2, 0], "intensity": [1, -1, 1]}"#),
            "lights[0]: intensity must be finite and non-negative",
        ),
        (
            with_light(
                r#"{"type": "directional", "direction": [0, 0, 0], "irradiance": [1, 1, 1]}"#,
            ),
            "lights[0]: direction must be a non-zero vector",
        ),
        (
            with_light(r#"{"type": "area", "position": [0, 2, 0]}"#),
            "area",
        ),
        (
            NATIVE.replace(
                r#"{ "type": "diffuse", "albedo": [0.5, 0.5, 0.5] }"#,
                r#"{ "type": "pbr", "base_color": [0.5, 0.5, 0.5], "transmission": 2 }"#,
            ),
            "transmission must be in [0, 1]",
        ),
        (
            NATIVE.replace(
                r#"{ "type": "diffuse", "albedo": [0.5, 0.5, 0.5] }"#,
                r#"{ "type": "dielectric", "ior": 1.5, "attenuation_color": [1, 0.5, 0.5], "attenuation_distance": 0 }"#,
            ),
            "attenuation_distance must be above 0",
        ),
        (
            NATIVE.replace(
                r#"{ "type": "diffuse", "albedo": [0.5, 0.5, 0.5] }"#,
                r#"{ "type": "pbr", "base_color": [1, 1, 1], "transmission": 1, "volume": { "attenuation_color": [2, 1, 1] } }"#,
            ),
            "attenuation_color must be in [0, 1]",
        ),
        (
            NATIVE.replace(
                r#"{ "type": "diffuse", "albedo": [0.5, 0.5, 0.5] }"#,
                r#"{ "type": "pbr", "base_color": [1, 1, 1], "volume": { "thickness": 1 } }"#,
            ),
            "thickness",
        ),
        ("{ not json".to_string(), "JSON"),
    ];
    for (json, needle) in cases {
        let err = error_of(&json);
        assert!(
            err.contains(needle),
            "error {err:?} does not mention {needle}"
        );
    }
}

/// A native scene placing a glTF model (external .bin and textures in its
/// own subfolder) with a transform: its materials and textures follow the
/// scene's, and paths may not leave the scene's folder.
#[test]
fn native_scenes_place_gltf_models() {
    let temp = tempfile::tempdir().unwrap();
    let dir = temp.path();
    let model_dir = dir.join("models/avocado");
    std::fs::create_dir_all(&model_dir).unwrap();
    let source = repo("tests/data/gltf/Avocado/glTF");
    for entry in std::fs::read_dir(&source).unwrap() {
        let entry = entry.unwrap();
        std::fs::copy(entry.path(), model_dir.join(entry.file_name())).unwrap();
    }
    let scene_json = |file: &str| {
        format!(
            r#"{{
  "camera": {{ "position": [0, 1, 3], "look_at": [0, 1, 0], "vfov": 40 }},
  "materials": {{ "white": {{ "type": "diffuse", "albedo": [0.8, 0.8, 0.8] }} }},
  "shapes": [
    {{ "type": "quad", "corner": [-1, 0, 1], "edge_u": [2, 0, 0], "edge_v": [0, 0, -2], "material": "white" }},
    {{ "type": "gltf", "file": "{file}", "transform": {{ "translate": [0, 1, 0], "scale": [10, 10, 10] }} }}
  ]
}}"#
        )
    };
    let path = dir.join("scene.json");
    std::fs::write(&path, scene_json("models/avocado/Avocado.gltf")).unwrap();
    let (scene, _) = load_scene(&path).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(scene.triangle_count(), 2 + 682);
    assert_eq!(scene.textures.len(), 3, "base colour, metal-rough, normal");
    assert!(
        scene.warnings.is_empty(),
        "the scene's own lighting applies: {:?}",
        scene.warnings
    );
    let avocado = scene
        .materials
        .iter()
        .find(|m| m.name.starts_with("models/avocado/Avocado.gltf: "))
        .expect("the model's material, named after its file");
    let Bsdf::GltfPbr(pbr) = &avocado.bsdf else {
        panic!("{avocado:?}");
    };
    assert!(pbr.base_color_texture.unwrap().texture < scene.textures.len());
    let lowest = scene
        .shapes
        .iter()
        .filter_map(|s| match s {
            Shape::Mesh {
                mesh,
                object_to_world,
                ..
            } if mesh.triangles.len() == 682 => Some(mesh.transformed(object_to_world)),
            _ => None,
        })
        .flat_map(|m| m.positions.into_iter().map(|p| p.y))
        .fold(f64::MAX, f64::min);
    // The model's lowest vertex is at y = -4.8e-5 in the file.
    assert!(
        (lowest - (1.0 - 4.8e-4)).abs() < 1e-5,
        "the avocado is scaled by 10 and raised by 1: lowest y {lowest}"
    );
    std::fs::write(&path, scene_json("../outside.gltf")).unwrap();
    let err = format!("{:#}", load_scene(&path).unwrap_err());
    assert!(
        err.contains("shapes[1].file") && err.contains("outside the scene's folder"),
        "{err}"
    );
}

/// Cameras.gltf has a perspective camera (yfov 0.7 rad) and an orthographic
/// one (rendered at 40 degrees), both unnamed: `--camera` picks by index or
/// by the generated name, and a wrong choice lists what exists.
#[test]
fn a_gltf_camera_is_chosen_by_index_or_name() {
    let path = repo("tests/data/gltf/Cameras/glTF-Embedded/Cameras.gltf");
    let (mut scene, _) = load_scene(&path).unwrap_or_else(|e| panic!("{e:#}"));
    let names: Vec<&str> = scene.cameras.iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["camera 0", "camera 1"]);
    let perspective = 0.7f64.to_degrees();
    assert!(
        (scene.camera.vfov_degrees - perspective).abs() < 1e-5,
        "the first camera by default"
    );
    let orthographic = |s: &caustic::scene::Scene| {
        s.warnings
            .iter()
            .any(|w| w.message.contains("orthographic"))
    };
    assert!(!orthographic(&scene), "{:?}", scene.warnings);
    scene.select_camera("1").unwrap();
    assert_eq!(scene.camera.vfov_degrees, 40.0);
    assert!(
        orthographic(&scene),
        "the approximation is said once the camera is used"
    );
    scene.select_camera("camera 0").unwrap();
    assert!(!orthographic(&scene), "{:?}", scene.warnings);
    assert!((scene.camera.vfov_degrees - perspective).abs() < 1e-5);
    let err = format!("{:#}", scene.select_camera("7").unwrap_err());
    assert!(err.contains("0: `camera 0`, 1: `camera 1`"), "{err}");
    let (mut native, _) = load_scene(&repo("scenes/cornell_box.json")).unwrap();
    let err = format!("{:#}", native.select_camera("0").unwrap_err());
    assert!(err.contains("defines no cameras"), "{err}");
}
