//! glTF material extensions rendered against what their specifications
//! give analytically: a smooth surface over a black base under the uniform
//! white environment shows exactly its specular reflectance at normal
//! incidence, so textures that scale it show up as exact values.

use crate::common::{render_checked, settings};
use serde_json::{Value, json};

/// A 4 x 1 PNG: `left` in its left half, `right` in its right half, so
/// bilinear filtering is constant over u in [0.125, 0.375] and [0.625, 0.875].
fn png(left: [u8; 4], right: [u8; 4]) -> Vec<u8> {
    let mut image = image::RgbaImage::new(4, 1);
    for x in 0..4 {
        image.put_pixel(x, 0, image::Rgba(if x < 2 { left } else { right }));
    }
    let mut bytes = Vec::new();
    image
        .write_to(
            &mut std::io::Cursor::new(&mut bytes),
            image::ImageFormat::Png,
        )
        .unwrap();
    bytes
}

/// A 2 x 1 quad in `material` facing a camera 4 units away (yfov 0.2), the
/// images as textures 0.., no lights (so the white environment lights it),
/// rendered at 64 x 32; returns the mean radiance at u = 0.25 and u = 0.75.
fn render_quad(material: Value, images: &[Vec<u8>], extensions: &[&str]) -> [[f64; 3]; 2] {
    let b64 = crate::common::data_uri;
    let mut bin: Vec<u8> = Vec::new();
    for p in [
        [-1.0f32, -0.5, 0.0],
        [1.0, -0.5, 0.0],
        [1.0, 0.5, 0.0],
        [-1.0, 0.5, 0.0],
    ] {
        p.iter().for_each(|f| bin.extend(f.to_le_bytes()));
    }
    for uv in [[0.0f32, 1.0], [1.0, 1.0], [1.0, 0.0], [0.0, 0.0]] {
        uv.iter().for_each(|f| bin.extend(f.to_le_bytes()));
    }
    for i in [0u16, 1, 2, 0, 2, 3] {
        bin.extend(i.to_le_bytes());
    }
    let doc = json!({
        "asset": {"version": "2.0"},
        "extensionsUsed": extensions,
        "scene": 0, "scenes": [{"nodes": [0, 1]}],
        "nodes": [{"camera": 0, "translation": [0.0, 0.0, 4.0]}, {"mesh": 0}],
        "cameras": [{"type": "perspective", "perspective": {"yfov": 0.2, "znear": 0.1}}],
        "meshes": [{"primitives": [{"attributes": {"POSITION": 0, "TEXCOORD_0": 1}, "indices": 2, "material": 0}]}],
        "materials": [material],
        "images": images.iter().map(|i| json!({"uri": b64(i)})).collect::<Vec<_>>(),
        "samplers": [{"wrapS": 33071, "wrapT": 33071}],
        "textures": (0..images.len()).map(|i| json!({"source": i, "sampler": 0})).collect::<Vec<_>>(),
        "buffers": [{"byteLength": bin.len(), "uri": b64(&bin)}],
        "bufferViews": [
            {"buffer": 0, "byteOffset": 0, "byteLength": 48},
            {"buffer": 0, "byteOffset": 48, "byteLength": 32},
            {"buffer": 0, "byteOffset": 80, "byteLength": 12}
        ],
        "accessors": [
            {"bufferView": 0, "componentType": 5126, "count": 4, "type": "VEC3", "min": [-1.0, -0.5, 0.0], "max": [1.0, 0.5, 0.0]},
            {"bufferView": 1, "componentType": 5126, "count": 4, "type": "VEC2"},
            {"bufferView": 2, "componentType": 5123, "count": 6, "type": "SCALAR"}
        ]
    });
    let (mut scene, _) = caustic::scene::load_scene_from_bytes(
        &serde_json::to_vec(&doc).unwrap(),
        &caustic::scene::assets::Directory(std::path::PathBuf::from(".")),
    )
    .unwrap_or_else(|e| panic!("{e:#}"));
    // A white furnace of radiance 1: a pixel reads the reflectance.
    scene.environment = caustic::scene::Environment::Constant(glam::Vec3::ONE);
    let (width, height) = (64u32, 32u32);
    let (film, _) = render_checked(&scene, settings(width, height, 16));
    let image = film.mean();
    // Half the view's width at the quad is 4 tan(0.1) x 2; u = 0.25 and
    // 0.75 are x = -0.5 and 0.5.
    let half_width = 4.0 * 0.1f64.tan() * 2.0;
    let at = |x: f64| {
        let centre = ((x / half_width + 1.0) * 0.5 * width as f64).round() as u32;
        let mut sum = [0.0f64; 3];
        for y in 12..20 {
            for px in centre - 2..centre + 2 {
                let p = image.pixels[(y * width + px) as usize];
                (0..3).for_each(|c| sum[c] += p[c] as f64 / 32.0);
            }
        }
        sum
    };
    [at(-0.5), at(0.5)]
}

fn assert_close(what: &str, got: [f64; 3], want: [f64; 3]) {
    for c in 0..3 {
        assert!(
            (got[c] - want[c]).abs() <= 0.03 * want[c] + 2e-4,
            "{what}: {got:?}, expected {want:?}"
        );
    }
}

/// KHR_materials_specular's textures: A of `specularTexture` scales the
/// specular weight, RGB of `specularColorTexture` (sRGB) tints F0. A smooth
/// black dielectric of ior 1.5 reflects specular x F0 x colour at normal
/// incidence: 0.04 x 128/255 on the left, (0.04, 0, 0) on the right.
#[test]
fn specular_textures_scale_the_reflectance_as_the_extension_says() {
    let material = json!({
        "pbrMetallicRoughness": {"baseColorFactor": [0, 0, 0, 1], "metallicFactor": 0, "roughnessFactor": 0},
        "extensions": {"KHR_materials_specular": {
            "specularTexture": {"index": 0},
            "specularColorTexture": {"index": 1}
        }}
    });
    let images = [
        png([0, 0, 0, 128], [0, 0, 0, 255]),
        png([255, 255, 255, 255], [255, 0, 0, 255]),
    ];
    let [left, right] = render_quad(material, &images, &["KHR_materials_specular"]);
    let half = 0.04 * 128.0 / 255.0;
    assert_close("specular weight 128/255, white", left, [half; 3]);
    assert_close("specular weight 1, red", right, [0.04, 0.0, 0.0]);
}

/// KHR_materials_clearcoat: a smooth coat over a black base without its own
/// specular layer reflects clearcoat x 0.04 at normal incidence;
/// `clearcoatTexture`'s R halves it on the left.
#[test]
fn a_clear_coat_reflects_what_the_extension_says() {
    let material = json!({
        "pbrMetallicRoughness": {"baseColorFactor": [0, 0, 0, 1], "metallicFactor": 0, "roughnessFactor": 0.5},
        "extensions": {
            "KHR_materials_specular": {"specularFactor": 0},
            "KHR_materials_clearcoat": {"clearcoatFactor": 1, "clearcoatTexture": {"index": 0}}
        }
    });
    let images = [png([128, 0, 0, 255], [255, 0, 0, 255])];
    let [left, right] = render_quad(
        material,
        &images,
        &["KHR_materials_specular", "KHR_materials_clearcoat"],
    );
    assert_close("coat 128/255", left, [0.04 * 128.0 / 255.0; 3]);
    assert_close("coat 1", right, [0.04; 3]);
}
