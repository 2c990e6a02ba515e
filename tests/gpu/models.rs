//! Every shared glTF sample model renders a few samples without NaN or Inf,
//! and textures land where the specification puts them.

use crate::common::{load, render_checked, settings, test_data};
use std::path::PathBuf;

fn model_path(model: &str) -> PathBuf {
    let dir = test_data(&format!("gltf/{model}"));
    let glb = dir.join(format!("{model}.glb"));
    if glb.exists() {
        return glb;
    }
    ["glTF", "glTF-Embedded"]
        .iter()
        .map(|v| dir.join(v).join(format!("{model}.gltf")))
        .find(|p| p.exists())
        .unwrap_or_else(|| panic!("no .glb or .gltf for {model}"))
}

#[test]
fn every_shared_model_renders_without_non_finite_samples() {
    let mut models: Vec<String> = std::fs::read_dir(test_data("gltf"))
        .unwrap()
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    models.sort();
    assert!(
        models.len() >= 20,
        "expected the shared sample models, found {models:?}"
    );
    for model in models {
        let scene = load(&model_path(&model));
        // render_checked fails on any NaN/Inf sample.
        let (film, _) = render_checked(&scene, settings(16, 16, 1));
        let mean = film.mean().mean_rgb();
        assert!(
            mean.iter().all(|c| c.is_finite() && *c >= 0.0),
            "{model}: mean {mean:?}"
        );
    }
}

/// TextureCoordinateTest: four quads whose labels say where they are; the
/// texture puts yellow top-left, orange-red top-right, blue bottom-left and
/// green bottom-right when UV (0, 0) is the image's top-left corner.
#[test]
fn texture_coordinates_follow_the_gltf_convention() {
    let mut scene = load(&model_path("TextureCoordinateTest"));
    // Head-on from +Z, as its labels are read (the file has no camera).
    let (lo, hi) = scene.bounds().unwrap();
    let (center, radius) = ((lo + hi) * 0.5, (hi - lo).length() * 0.5);
    scene.camera = caustic::scene::Camera::look_at(
        center + glam::DVec3::Z * radius / 20f64.to_radians().sin(),
        center,
        glam::DVec3::Y,
        40.0,
    );
    let size = 64;
    let (film, _) = render_checked(&scene, settings(size, size, 16));
    let image = film.mean();
    let at = |fx: f32, fy: f32| {
        let (x, y) = ((fx * size as f32) as u32, (fy * size as f32) as u32);
        image.pixels[(y * size + x) as usize]
    };
    let (tl, tr, bl, br) = (at(0.3, 0.3), at(0.7, 0.3), at(0.3, 0.7), at(0.7, 0.7));
    assert!(
        tl[0] > 2.0 * tl[2] && tl[1] > 2.0 * tl[2],
        "top left is yellow: {tl:?}"
    );
    assert!(
        tr[0] > 2.0 * tr[1] && tr[0] > 2.0 * tr[2],
        "top right is orange-red: {tr:?}"
    );
    assert!(
        bl[2] > 2.0 * bl[0] && bl[2] > bl[1],
        "bottom left is blue: {bl:?}"
    );
    assert!(
        br[1] > 2.0 * br[0] && br[1] > 2.0 * br[2],
        "bottom right is green: {br:?}"
    );
}

/// A glTF of unlit quads in front of an unlit green wall, one per column:
/// each shows exactly the colour its alpha mode, double-sidedness and
/// KHR_materials_unlit predict (unlit surfaces emit their base colour, times
/// COLOR_0: the wall's vertex colours halve its red).
#[test]
fn alpha_modes_culling_and_unlit_show_what_the_specification_says() {
    let b64 = crate::common::data_uri;
    // A unit quad facing +Z: positions, UVs, indices.
    let mut bin: Vec<u8> = Vec::new();
    for p in [
        [-0.5f32, -0.5, 0.0],
        [0.5, -0.5, 0.0],
        [0.5, 0.5, 0.0],
        [-0.5, 0.5, 0.0],
    ] {
        p.iter().for_each(|f| bin.extend(f.to_le_bytes()));
    }
    for uv in [[0.0f32, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]] {
        uv.iter().for_each(|f| bin.extend(f.to_le_bytes()));
    }
    for i in [0u16, 1, 2, 0, 2, 3] {
        bin.extend(i.to_le_bytes());
    }
    for _ in 0..4 {
        [0.5f32, 1.0, 1.0, 1.0]
            .iter()
            .for_each(|f| bin.extend(f.to_le_bytes()));
    }
    // A 1x1 texture of alpha 0.3 for the textured mask.
    let mut png = Vec::new();
    image::RgbaImage::from_pixel(1, 1, image::Rgba([255, 255, 255, 77]))
        .write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .unwrap();
    let unlit = |rgba: [f32; 4], extra: serde_json::Value| {
        let mut m = serde_json::json!({
            "pbrMetallicRoughness": {"baseColorFactor": rgba},
            "extensions": {"KHR_materials_unlit": {}}
        });
        for (k, v) in extra.as_object().unwrap() {
            m[k] = v.clone();
        }
        m
    };
    let green = [0.2, 0.8, 0.2, 1.0];
    let red = [1.0, 0.0, 0.0, 1.0];
    let mut textured = unlit(
        [1.0, 0.0, 0.0, 1.0],
        serde_json::json!({"alphaMode": "MASK", "alphaCutoff": 0.5}),
    );
    textured["pbrMetallicRoughness"]["baseColorTexture"] = serde_json::json!({"index": 0});
    let materials = vec![
        unlit(green, serde_json::json!({})),
        unlit(
            [1.0, 0.0, 0.0, 0.4],
            serde_json::json!({"alphaMode": "MASK"}),
        ),
        unlit(
            [1.0, 0.0, 0.0, 0.6],
            serde_json::json!({"alphaMode": "MASK"}),
        ),
        unlit(
            [0.0, 0.0, 1.0, 0.25],
            serde_json::json!({"alphaMode": "BLEND"}),
        ),
        unlit(red, serde_json::json!({})),
        unlit(red, serde_json::json!({"doubleSided": true})),
        textured,
    ];
    let mut meshes: Vec<serde_json::Value> = (0..materials.len())
        .map(|m| serde_json::json!({"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2, "material": m}]}))
        .collect();
    meshes[0]["primitives"][0]["attributes"]["COLOR_0"] = 3.into();
    // Columns at x = -2.5 .. 2.5; the last two of the culling pair turned
    // to show their backs.
    let turned = [0.0, 1.0, 0.0, 0.0];
    let mut nodes = vec![
        serde_json::json!({"camera": 0, "translation": [0.0, 0.0, 4.0]}),
        serde_json::json!({"mesh": 0, "translation": [0.0, 0.0, -3.0], "scale": [40.0, 40.0, 1.0]}),
    ];
    for column in 0..6 {
        let mut node = serde_json::json!({
            "mesh": column + 1,
            "translation": [column as f64 - 2.5, 0.0, -1.0],
            "scale": [0.8, 2.0, 1.0]
        });
        if column == 3 || column == 4 {
            node["rotation"] = serde_json::json!(turned);
        }
        nodes.push(node);
    }
    let doc = serde_json::json!({
        "asset": {"version": "2.0"},
        "extensionsUsed": ["KHR_materials_unlit"],
        "scene": 0, "scenes": [{"nodes": (0..nodes.len()).collect::<Vec<_>>()}],
        "nodes": nodes,
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.2, "znear": 0.1}}],
        "meshes": meshes,
        "materials": materials,
        "images": [{"uri": b64(&png)}],
        "textures": [{"source": 0}],
        "buffers": [{"byteLength": bin.len(), "uri": b64(&bin)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": 32},
            {"buffer": 0, "byteOffset": 80, "byteLength": 12},
            {"buffer": 0, "byteOffset": 92, "byteLength": 64}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [-0.5, -0.5, 0.0], "max": [0.5, 0.5, 0.0]},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
            {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"},
            {"bufferView": 3, "componentType": 5126, "count": 4, "type": "VEC4"}
        ]
    });
    let (scene, _) = caustic::scene::load_scene_from_bytes(
        &serde_json::to_vec(&doc).unwrap(),
        &caustic::scene::assets::Directory(PathBuf::from(".")),
    )
    .unwrap();
    let (width, height) = (240, 24);
    let (film, _) = render_checked(&scene, settings(width, height, 32));
    let image = film.mean();
    // Half the view's width at the quads (distance 5) is 5 tan(0.1) x 10.
    let half_width = 5.0 * (0.1f64).tan() * width as f64 / height as f64;
    let column_mean = |column: usize| {
        let x = column as f64 - 2.5;
        let centre = ((x / half_width + 1.0) * 0.5 * width as f64) as u32;
        let mut sum = [0.0f64; 3];
        let mut n = 0.0;
        for y in 4..height - 4 {
            for px in centre - 5..centre + 5 {
                let p = image.pixels[(y * width + px) as usize];
                (0..3).for_each(|c| sum[c] += p[c] as f64);
                n += 1.0;
            }
        }
        sum.map(|s| s / n)
    };
    let wall = [0.1, 0.8, 0.2];
    let expected = [
        ("MASK below the cutoff: absent", wall, 0.01),
        ("MASK above the cutoff: there", [1.0, 0.0, 0.0], 0.01),
        // 32 samples x 160 pixels each find the quad with p = 0.25: sd 0.006.
        ("BLEND 0.25: a quarter of the rays", [0.075, 0.6, 0.4], 0.03),
        ("single-sided seen from behind: absent", wall, 0.01),
        (
            "double-sided seen from behind: its dark back",
            [0.0, 0.0, 0.0],
            0.01,
        ),
        ("MASK with a texture alpha of 0.3: absent", wall, 0.01),
    ];
    for (column, (what, want, tolerance)) in expected.iter().enumerate() {
        let got = column_mean(column);
        assert!(
            (0..3).all(|c| (got[c] - want[c]).abs() < *tolerance),
            "column {column}, {what}: {got:?}, expected {want:?}"
        );
    }
}

/// A camera on +z looking at the origin whose image spans exactly
/// [-half_width, half_width] x [-half_height, half_height] of the z = 0 plane.
struct Framing {
    half_width: f64,
    half_height: f64,
    width: u32,
    height: u32,
}

impl Framing {
    fn camera(&self, distance: f64) -> caustic::scene::Camera {
        caustic::scene::Camera::look_at(
            glam::DVec3::new(0.0, 0.0, distance),
            glam::DVec3::ZERO,
            glam::DVec3::Y,
            2.0 * (self.half_height / distance).atan().to_degrees(),
        )
    }

    /// The index of the pixel that sees point (x, y) of the plane.
    fn pixel(&self, x: f64, y: f64) -> usize {
        let px = ((x / self.half_width + 1.0) * 0.5 * self.width as f64) as usize;
        let py = ((1.0 - y / self.half_height) * 0.5 * self.height as f64) as usize;
        py * self.width as usize + px
    }
}

/// NormalTangentTest: each real bumpy cell (two columns of five) has a flat
/// twin 0.32 to its right whose normal map (in a different UV orientation
/// per row) must reproduce the cell's normals. The oracle at each pixel of a twin is the
/// shading normal the real geometry shows at the same point of its cell.
#[test]
fn normal_maps_reproduce_the_geometry_they_were_baked_from() {
    let mut scene = load(&model_path("NormalTangentTest"));
    let view = Framing {
        half_width: 1.26,
        half_height: 1.05,
        width: 240,
        height: 200,
    };
    scene.camera = view.camera(30.0);
    let (film, _) = render_checked(&scene, settings(view.width, view.height, 4));
    let normals = film.normal();
    let normal_at = |x: f64, y: f64| {
        let n = normals.pixels[view.pixel(x, y)];
        glam::DVec3::new(n[0] as f64, n[1] as f64, n[2] as f64).normalize()
    };
    const SHIFT: f64 = 0.32;
    let columns = [-0.96, -0.16];
    let rows = [-0.8, -0.4, 0.0, 0.4, 0.8];
    for &cx in &columns {
        for &cy in &rows {
            let (mut sum, mut tilted, mut n) = (0.0, 0.0, 0.0);
            for i in 0..12 {
                for j in 0..12 {
                    let x = cx + (i as f64 / 11.0 - 0.5) * 0.2;
                    let y = cy + (j as f64 / 11.0 - 0.5) * 0.2;
                    let real = normal_at(x, y);
                    let mapped = normal_at(x + SHIFT, y);
                    sum += real.dot(mapped);
                    tilted += 1.0 - real.z;
                    n += 1.0;
                }
            }
            let (agreement, tilt) = (sum / n, tilted / n);
            // The real cell's normals do vary: the comparison is not of
            // two flat patches.
            assert!(
                tilt > 0.02,
                "cell ({cx}, {cy}) is bumpy: mean 1 - n.z {tilt}"
            );
            assert!(
                agreement > 0.97,
                "cell ({cx}, {cy}): mean cosine between the geometry's normals and the normal map's {agreement}"
            );
        }
    }
}

/// TextureTransformTest's arrow quads: the arrow texture, transformed by
/// KHR_texture_transform, must point at the green "correct" marker the
/// model places beside each quad. The test finds the arrow's tail and tip in
/// Arrow.png, works out where a transform puts them on the quad under the
/// two readings of the extension's matrix (rows or columns), takes the one
/// whose arrow line passes nearest the correct marker as the model's answer,
/// and checks that the render has the arrow's black shaft along that line.
#[test]
fn texture_transforms_point_the_arrows_at_the_correct_markers() {
    let arrow = image::open(test_data("gltf/TextureTransformTest/glTF/Arrow.png"))
        .unwrap()
        .to_rgba8();
    let (w, h) = (arrow.width() as f64, arrow.height() as f64);
    // Tail and tip: the dark texels furthest up-left and down-right.
    let dark: Vec<glam::DVec2> = arrow
        .enumerate_pixels()
        .filter(|(_, _, p)| p[0] < 60 && p[3] > 200)
        .map(|(x, y, _)| glam::DVec2::new((x as f64 + 0.5) / w, (y as f64 + 0.5) / h))
        .collect();
    let key = |p: &&glam::DVec2| ((p.x + p.y) * 1e6) as i64;
    let tail = *dark.iter().min_by_key(key).unwrap();
    let tip = *dark.iter().max_by_key(key).unwrap();

    let mut scene = load(&model_path("TextureTransformTest"));
    let view = Framing {
        half_width: 1.75,
        half_height: 1.4,
        width: 350,
        height: 280,
    };
    scene.camera = view.camera(10.0);
    let (film, _) = render_checked(&scene, settings(view.width, view.height, 4));
    let albedo = film.albedo();
    let albedo_at = |p: glam::DVec2| albedo.pixels[view.pixel(p.x, p.y)][1] as f64;

    // (quad centre, offset, rotation, scale, the correct marker's centre):
    // the file's nodes and materials.
    type Quad = (&'static str, [f64; 2], [f64; 2], f64, [f64; 2], [f64; 2]);
    let quads: [Quad; 3] = [
        (
            "rotation",
            [-1.1, -0.55],
            [0.0, 0.0],
            std::f64::consts::FRAC_PI_8,
            [1.0, 1.0],
            [-0.07904822, -0.51626749],
        ),
        (
            "scale",
            [0.0, -0.55],
            [0.0, 0.0],
            0.0,
            [1.5, 1.5],
            [0.01854497, -0.01854497],
        ),
        (
            "all",
            [1.1, -0.55],
            [-0.2, -0.1],
            0.3,
            [1.5, 1.5],
            [-0.07, -0.25],
        ),
    ];
    for (name, centre, offset, rotation, scale, marker) in quads {
        let centre = glam::DVec2::from(centre);
        let (c, s) = (rotation.cos(), rotation.sin());
        // Mesh UV -> texture UV under each reading of T * R * S.
        let readings = [
            glam::DMat2::from_cols_array(&[
                c * scale[0],
                -s * scale[0],
                s * scale[1],
                c * scale[1],
            ]),
            glam::DMat2::from_cols_array(&[
                c * scale[0],
                s * scale[0],
                -s * scale[1],
                c * scale[1],
            ]),
        ];
        // Where on the quad a texture point shows: invert the transform,
        // then the quad's UV0 (u = x + 0.5, v = 0.5 - y, accessors 0 and 1).
        let on_quad = |m: &glam::DMat2, t: glam::DVec2| {
            let uv = m.inverse() * (t - glam::DVec2::from(offset));
            centre + glam::DVec2::new(uv.x - 0.5, 0.5 - uv.y)
        };
        let miss = |m: &glam::DMat2| {
            let (a, b) = (on_quad(m, tail), on_quad(m, tip));
            let dir = (b - a).normalize();
            let to_marker = centre + glam::DVec2::from(marker) - a;
            // Distance of the marker from the arrow's line, ahead of the tip.
            (to_marker - dir * to_marker.dot(dir)).length()
        };
        let correct = if miss(&readings[0]) <= miss(&readings[1]) {
            readings[0]
        } else {
            readings[1]
        };
        assert!(
            miss(&correct) < 0.05,
            "{name}: no reading points at the marker"
        );
        let (a, b) = (on_quad(&correct, tail), on_quad(&correct, tip));
        for t in [0.3, 0.45, 0.6] {
            let p = a + (b - a) * t;
            let g = albedo_at(p);
            assert!(
                g < 0.15,
                "{name}: the arrow's shaft at {p} is {g}, not black"
            );
        }
    }
}

/// The pipeline files (quantized, meshopt-compressed, WebP) render as their
/// uncompressed twins within noise: the image means and every 4x4 block's
/// mean agree.
#[test]
fn pipeline_extension_files_render_as_their_twins() {
    let pipelines = test_data("pipelines");
    let (size, spp) = (32u32, 32);
    let blocks = |scene: &caustic::scene::Scene| {
        let (film, _) = render_checked(scene, settings(size, size, spp));
        let image = film.mean();
        let mut out = vec![0.0f64; 16];
        for (i, p) in image.pixels.iter().enumerate() {
            let (x, y) = (i as u32 % size, i as u32 / size);
            let b = (y / (size / 4) * 4 + x / (size / 4)) as usize;
            out[b] += (p[0] + p[1] + p[2]) as f64 / (size * size / 16 * 3) as f64;
        }
        out
    };
    for (model, variants) in [
        ("BoxTextured", &["quantized", "meshopt", "webp"][..]),
        ("Avocado", &["quantized", "meshopt"][..]),
    ] {
        let want = blocks(&load(&pipelines.join(format!("{model}.glb"))));
        let want_mean = want.iter().sum::<f64>() / 16.0;
        for variant in variants {
            let got = blocks(&load(&pipelines.join(format!("{model}.{variant}.glb"))));
            let mean = got.iter().sum::<f64>() / 16.0;
            assert!(
                (mean - want_mean).abs() < 0.02 * want_mean,
                "{model}.{variant}: mean {mean} against {want_mean}"
            );
            for (b, (g, w)) in got.iter().zip(&want).enumerate() {
                assert!(
                    (g - w).abs() < 0.05 * w.max(0.05),
                    "{model}.{variant}: block {b}: {g} against {w}"
                );
            }
        }
    }
}
