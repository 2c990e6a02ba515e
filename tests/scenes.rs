//! Scene loading without a GPU: every shipped scene, the CIS 565 format's
//! semantics, and bad input that must fail with a message naming the field.

use caustic::scene::{Bsdf, CameraChoice, SceneFormat, Shape, load_scene, load_scene_from_str};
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
    scene
        .select_camera(&CameraChoice::parse("1").unwrap())
        .unwrap();
    assert_eq!(scene.camera.vfov_degrees, 40.0);
    assert!(
        orthographic(&scene),
        "the approximation is said once the camera is used"
    );
    scene
        .select_camera(&CameraChoice::parse("camera 0").unwrap())
        .unwrap();
    assert!(!orthographic(&scene), "{:?}", scene.warnings);
    assert!((scene.camera.vfov_degrees - perspective).abs() < 1e-5);
    let err = format!(
        "{:#}",
        scene
            .select_camera(&CameraChoice::parse("7").unwrap())
            .unwrap_err()
    );
    assert!(err.contains("0: `camera 0`, 1: `camera 1`"), "{err}");
    let (mut native, _) = load_scene(&repo("scenes/cornell_box.json")).unwrap();
    let err = format!(
        "{:#}",
        native
            .select_camera(&CameraChoice::parse("0").unwrap())
            .unwrap_err()
    );
    assert!(err.contains("defines no cameras"), "{err}");
}

/// A CIS 565 scene with the keys its users add, in a folder of its own
/// (the meshes beside it): every key maps onto caustic's scene.
fn extended_cis565(dir: &Path, objects: &str) -> String {
    std::fs::copy(repo("tests/data/gltf/Box/Box.glb"), dir.join("box.glb")).unwrap();
    std::fs::write(dir.join("tri.obj"), "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n").unwrap();
    format!(
        r#"{{
  "Materials": {{
    "light": {{ "TYPE": "Emitting", "RGB": [1, 1, 1], "EMITTANCE": 4.0 }},
    "white": {{ "TYPE": "Diffuse", "RGB": [0.8, 0.8, 0.8], "REFL": 0 }},
    "glass": {{ "TYPE": "Glass", "ETA": 1.33 }},
    "rough_glass": {{ "TYPE": "Dielectric", "IOR": 1.5, "ROUGHNESS": 0.3 }},
    "gold": {{ "TYPE": "Metal", "SPECULAR_COLOR": [1.0, 0.8, 0.3], "ROUGHNESS": 0.2 }},
    "plastic": {{ "TYPE": "Plastic", "RGB": [0.2, 0.3, 0.9], "SPECRGB": [0.5, 0.5, 0.5], "ROUGHNESS": 0.4 }},
    "brushed": {{ "TYPE": "Microfacet", "RGB": [0.7, 0.7, 0.7], "METALLIC": 0.5, "ROUGHNESS": 0.6 }},
    "rough_mirror": {{ "TYPE": "Specular", "RGB": [0.9, 0.9, 0.9], "ROUGHNESS": 0.25 }}
  }},
  "Camera": {{ "RES": [64, 48], "FOVY": 22.5, "ITERATIONS": 4, "DEPTH": 8, "FILE": "out",
              "EYE": [0, 0, 10], "LOOKAT": [0, 0, 0], "UP": [0, 1, 0],
              "LENS_RADIUS": 0.25, "FOCALDISTANCE": 7.5, "SHUTTER": 1 }},
  "Environment": {{ "COLOR": [0.1, 0.2, 0.3] }},
  "Objects": [{objects}]
}}"#
    )
}

#[test]
fn cis565_extensions_map_onto_caustic() {
    use caustic::scene::{Environment, WarningKind};
    let dir = tempfile::tempdir().unwrap();
    let objects = r#"
    { "TYPE": "gltf", "FILE": "box.glb", "TRANS": [3, 0, 0], "ROTAT": [0, 0, 0], "SCALE": [1, 1, 1] },
    { "TYPE": "mesh", "PATH": "box.glb", "MATERIAL": "gold", "TRANS": [-3, 0, 0], "ROTAT": [0, 0, 0], "SCALE": [2, 2, 2] },
    { "TYPE": "obj", "FILE": "tri.obj", "MATERIAL": "white", "TRANS": [0, 0, 1], "ROTAT": [0, 0, 0], "SCALE": [1, 1, 1] },
    { "TYPE": "cube", "MATERIAL": "light", "TRANS": [0, 4, 0], "ROTAT": [0, 0, 0], "SCALE": [1, 0.1, 1], "VELOCITY": [1, 0, 0] }"#;
    let path = dir.path().join("scene.json");
    std::fs::write(&path, extended_cis565(dir.path(), objects)).unwrap();
    let (scene, _) = load_scene(&path).unwrap_or_else(|e| panic!("{e:#}"));

    assert_eq!(scene.camera.aperture_radius, 0.25);
    assert_eq!(scene.camera.focus_distance, 7.5);
    assert_eq!(
        scene.environment,
        Environment::Constant(glam::Vec3::new(0.1, 0.2, 0.3))
    );
    let material = |name: &str| {
        &scene
            .materials
            .iter()
            .find(|m| m.name == name)
            .unwrap()
            .bsdf
    };
    assert!(
        matches!(material("glass"), Bsdf::Dielectric { ior, .. } if (*ior - 1.33).abs() < 1e-6)
    );
    assert!(
        matches!(material("rough_glass"), Bsdf::GltfPbr(p) if p.transmission == 1.0 && p.volume.is_some() && p.roughness == 0.3)
    );
    assert!(
        matches!(material("gold"), Bsdf::GltfPbr(p) if p.metallic == 1.0 && p.base_color == glam::Vec3::new(1.0, 0.8, 0.3))
    );
    assert!(
        matches!(material("plastic"), Bsdf::GltfPbr(p) if p.metallic == 0.0 && p.specular_color == glam::Vec3::splat(0.5))
    );
    assert!(
        matches!(material("brushed"), Bsdf::GltfPbr(p) if p.metallic == 0.5 && p.roughness == 0.6)
    );
    assert!(
        matches!(material("rough_mirror"), Bsdf::GltfPbr(p) if p.metallic == 1.0 && p.roughness == 0.25)
    );

    // The glTF box keeps its own material and sits where TRANS puts it; the
    // second takes the scene's gold and is scaled by 2.
    let placed: Vec<(glam::DVec3, glam::DVec3, String)> = scene
        .shapes
        .iter()
        .filter_map(|s| match s {
            Shape::Mesh {
                mesh,
                object_to_world,
                material,
            } => {
                let world = mesh.transformed(object_to_world);
                let lo = world
                    .positions
                    .iter()
                    .fold(glam::DVec3::MAX, |a, p| a.min(*p));
                let hi = world
                    .positions
                    .iter()
                    .fold(glam::DVec3::MIN, |a, p| a.max(*p));
                Some((
                    (lo + hi) * 0.5,
                    hi - lo,
                    scene.materials[*material].name.clone(),
                ))
            }
            _ => None,
        })
        .collect();
    let (center, size, name) = &placed[0];
    assert!(
        (*center - glam::DVec3::new(3.0, 0.0, 0.0)).length() < 1e-9,
        "{center}"
    );
    assert!(
        name.starts_with("box.glb: "),
        "the file's own material: {name}"
    );
    let (center, size_2, name) = &placed[1];
    assert!(
        (*center - glam::DVec3::new(-3.0, 0.0, 0.0)).length() < 1e-9,
        "{center}"
    );
    assert!((*size_2 - *size * 2.0).length() < 1e-9);
    assert_eq!(name, "gold");
    assert_eq!(placed[2].2, "white", "the OBJ triangle");
    assert_eq!(
        placed.len(),
        4,
        "two boxes, the triangle and the light's cube"
    );

    // Keys caustic does not read are named, each once.
    let unused: Vec<&str> = scene
        .warnings
        .iter()
        .filter(|w| w.kind == WarningKind::UnusedKey)
        .map(|w| w.message.as_str())
        .collect();
    for key in [
        "Materials.white.REFL",
        "Camera.SHUTTER",
        "Camera.FILE",
        "Objects[3].VELOCITY",
    ] {
        assert_eq!(
            unused.iter().filter(|m| m.starts_with(key)).count(),
            1,
            "{key} in {unused:?}"
        );
    }
    assert_eq!(unused.len(), 4, "{unused:?}");
}

/// A required key that is absent is reported as missing; aliases given
/// twice, motion blur and files outside the scene's folder are refused.
#[test]
fn cis565_missing_keys_and_refusals_say_what_they_are() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            r#"{ "TYPE": "cube", "MATERIAL": "white", "ROTAT": [0, 0, 0], "SCALE": [1, 1, 1] }"#,
            "Objects[0].TRANS: missing",
        ),
        (
            r#"{ "TYPE": "cube", "MATERIAL": "white", "TRANS": [0, 0], "ROTAT": [0, 0, 0], "SCALE": [1, 1, 1] }"#,
            "Objects[0].TRANS: expected 3 finite numbers, got an array of 2",
        ),
        (
            r#"{ "TYPE": "cube", "TRANS": [0, 0, 0], "ROTAT": [0, 0, 0], "SCALE": [1, 1, 1] }"#,
            "Objects[0].MATERIAL: missing",
        ),
        (
            r#"{ "TYPE": "gltf", "TRANS": [0, 0, 0], "ROTAT": [0, 0, 0], "SCALE": [1, 1, 1] }"#,
            "Objects[0].FILE: missing",
        ),
        (
            r#"{ "TYPE": "gltf", "FILE": "box.glb", "PATH": "box.glb", "TRANS": [0, 0, 0], "ROTAT": [0, 0, 0], "SCALE": [1, 1, 1] }"#,
            "Objects[0].FILE and Objects[0].PATH",
        ),
        (
            r#"{ "TYPE": "gltf", "FILE": "../box.glb", "TRANS": [0, 0, 0], "ROTAT": [0, 0, 0], "SCALE": [1, 1, 1] }"#,
            "outside the scene's folder",
        ),
        (
            r#"{ "TYPE": "obj", "PATH": "nowhere.obj", "MATERIAL": "white", "TRANS": [0, 0, 0], "ROTAT": [0, 0, 0], "SCALE": [1, 1, 1] }"#,
            "Objects[0].PATH `nowhere.obj`",
        ),
    ];
    for (object, expected) in cases {
        let path = dir.path().join("scene.json");
        std::fs::write(&path, extended_cis565(dir.path(), object)).unwrap();
        let err = format!("{:#}", load_scene(&path).map(|_| ()).unwrap_err());
        assert!(
            err.contains(expected),
            "{object}: {err:?} does not say {expected:?}"
        );
    }
    let both = extended_cis565(dir.path(), "").replace(
        "\"LENS_RADIUS\": 0.25",
        "\"LENS_RADIUS\": 0.25, \"APERTURE\": 0.5",
    );
    let err = error_of(&both);
    assert!(
        err.contains("Camera.LENS_RADIUS and Camera.APERTURE"),
        "{err}"
    );
    let no_camera_res = CIS565.replace("\"RES\": [320, 240], ", "");
    assert!(error_of(&no_camera_res).contains("Camera.RES: missing"));
}

/// `Environment.FILE` is an HDR map beside the scene, tinted by `COLOR`.
#[test]
fn cis565_environment_maps_are_tinted_by_their_color() {
    use caustic::scene::Environment;
    let dir = tempfile::tempdir().unwrap();
    std::fs::copy(
        repo("scenes/studio_small_03_1k.hdr"),
        dir.path().join("sky.hdr"),
    )
    .unwrap();
    let map_of = |environment: &str| {
        let json = extended_cis565(dir.path(), "").replace(
            r#""Environment": { "COLOR": [0.1, 0.2, 0.3] }"#,
            environment,
        );
        let path = dir.path().join("scene.json");
        std::fs::write(&path, json).unwrap();
        match load_scene(&path)
            .unwrap_or_else(|e| panic!("{e:#}"))
            .0
            .environment
        {
            Environment::Map(m) => m,
            other => panic!("{other:?}"),
        }
    };
    let plain = map_of(r#""Environment": { "FILE": "sky.hdr" }"#);
    let tinted = map_of(r#""Environment": { "FILE": "sky.hdr", "COLOR": [2, 1, 0] }"#);
    for (p, t) in plain.texels.iter().zip(tinted.texels.iter()).step_by(997) {
        assert_eq!([p[0] * 2.0, p[1], 0.0], *t);
    }
    // A student's `HDR` key is the map too, and a missing file is named by
    // the key that gave it.
    let by_hdr = map_of(r#""Environment": { "HDR": "sky.hdr" }"#);
    assert_eq!(by_hdr.texels, plain.texels);
    let json = extended_cis565(dir.path(), "").replace(
        r#""Environment": { "COLOR": [0.1, 0.2, 0.3] }"#,
        r#""Environment": { "PATH": "nowhere.hdr" }"#,
    );
    assert!(
        error_of(&json).contains("Environment.PATH"),
        "{}",
        error_of(&json)
    );
    let json = extended_cis565(dir.path(), "").replace(
        r#""Environment": { "COLOR": [0.1, 0.2, 0.3] }"#,
        r#""Environment": {}"#,
    );
    assert!(error_of(&json).contains("Environment: missing COLOR or FILE"));
}

/// Motion blur's FRAMES renders the first frame, with a warning naming it.
#[test]
fn cis565_frames_render_the_first_frame_with_a_warning() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("scene.json");
    std::fs::write(
        &path,
        extended_cis565(
            dir.path(),
            r#"{ "TYPE": "cube", "MATERIAL": "white", "TRANS": [0, 0, 0], "ROTAT": [0, 0, 0], "SCALE": [1, 1, 1], "FRAMES": 2 }"#,
        ),
    )
    .unwrap();
    let (scene, _) = load_scene(&path).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(scene.shapes.len(), 1);
    assert!(
        scene.warnings.iter().any(|w| w
            .message
            .starts_with("Objects[0].FRAMES: motion blur is not rendered")),
        "{:?}",
        scene.warnings
    );
}

/// `--assets-root`: a scene's `../...` reaches files under the root (a
/// student's repository layout), never above it; without it, the scene's
/// folder confines them.
#[test]
fn an_assets_root_lets_a_scene_reach_up_to_it_and_no_further() {
    use caustic::scene::load_scene_rooted;
    let root = tempfile::tempdir().unwrap();
    let (scenes, meshes) = (root.path().join("hw/scenes"), root.path().join("hw/meshes"));
    std::fs::create_dir_all(&scenes).unwrap();
    std::fs::create_dir_all(&meshes).unwrap();
    std::fs::write(
        meshes.join("tri.obj"),
        "v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 3\n",
    )
    .unwrap();
    let object = |file: &str| {
        format!(
            r#"{{ "TYPE": "obj", "FILE": "{file}", "MATERIAL": "white", "TRANS": [0, 0, 0], "ROTAT": [0, 0, 0], "SCALE": [1, 1, 1] }}"#
        )
    };
    let path = scenes.join("scene.json");
    std::fs::write(
        &path,
        extended_cis565(&scenes, &object("../meshes/tri.obj")),
    )
    .unwrap();
    let refused = format!("{:#}", load_scene(&path).unwrap_err());
    assert!(refused.contains("outside the scene's folder"), "{refused}");
    let (scene, _) = load_scene_rooted(&path, root.path()).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(scene.shapes.len(), 1);
    // Climbing above the root is refused, as is a scene outside it.
    std::fs::write(&path, extended_cis565(&scenes, &object("../../../tri.obj"))).unwrap();
    let escape = format!("{:#}", load_scene_rooted(&path, root.path()).unwrap_err());
    assert!(escape.contains("outside the assets root"), "{escape}");
    let elsewhere = tempfile::tempdir().unwrap();
    let outside = format!(
        "{:#}",
        load_scene_rooted(&path, elsewhere.path()).unwrap_err()
    );
    assert!(outside.contains("is not inside --assets-root"), "{outside}");
}

/// A glTF file's material variants where a scene places it: a native
/// scene keeps them (shape and material indices moved to where the file's
/// land), a CIS 565 object whose MATERIAL replaces the file's says its
/// variants do not apply.
#[test]
fn placed_gltf_files_keep_their_variants_unless_their_materials_are_replaced() {
    let temp = tempfile::tempdir().unwrap();
    let dir = temp.path();
    std::fs::copy(
        repo("tests/data/scenes/variants.gltf"),
        dir.join("cube.gltf"),
    )
    .unwrap();
    let native = dir.join("scene.json");
    std::fs::write(
        &native,
        r#"{
  "camera": { "position": [0, 1, 3], "look_at": [0, 0, 0], "vfov": 40 },
  "materials": { "white": { "type": "diffuse", "albedo": [0.8, 0.8, 0.8] } },
  "shapes": [
    { "type": "quad", "corner": [-1, 0, 1], "edge_u": [2, 0, 0], "edge_v": [0, 0, -2], "material": "white" },
    { "type": "gltf", "file": "cube.gltf" }
  ]
}"#,
    )
    .unwrap();
    let (mut scene, _) = load_scene(&native).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(scene.variant_names(), ["red", "blue"]);
    let offered = |s: &caustic::scene::Scene| {
        s.warnings.iter().any(|w| {
            w.message
                .starts_with("cube.gltf: the file offers material variants")
        })
    };
    assert!(offered(&scene), "{:?}", scene.warnings);
    let names = |s: &caustic::scene::Scene| -> Vec<String> {
        s.shapes
            .iter()
            .map(|shape| s.materials[shape.material()].name.clone())
            .collect()
    };
    let before = names(&scene);
    scene.select_variant("red").unwrap();
    let after = names(&scene);
    assert_eq!(
        after[..after.len() - 1],
        before[..before.len() - 1],
        "the quad keeps white"
    );
    assert_eq!(after.last().unwrap(), "cube.gltf: red");
    assert!(!offered(&scene));

    let cis565 = dir.join("cis565.json");
    std::fs::write(
        &cis565,
        extended_cis565(
            dir,
            r#"{ "TYPE": "gltf", "FILE": "cube.gltf", "MATERIAL": "gold", "TRANS": [0, 0, 0], "ROTAT": [0, 0, 0], "SCALE": [1, 1, 1] }"#,
        ),
    )
    .unwrap();
    let (scene, _) = load_scene(&cis565).unwrap_or_else(|e| panic!("{e:#}"));
    assert!(scene.variants.is_empty());
    assert!(
        scene.warnings.iter().any(|w| w.message
            == "cube.gltf: its material variants do not apply: the scene's material replaces the file's"),
        "{:?}",
        scene.warnings
    );
}
