//! Every shared glTF sample model renders a few samples without NaN or Inf,
//! and textures land where the specification puts them.

use crate::common::{load, render_checked, settings, shared};
use std::path::PathBuf;

fn model_path(model: &str) -> PathBuf {
    let dir = shared(&format!("gltf/{model}"));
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
    let mut models: Vec<String> = std::fs::read_dir(shared("gltf"))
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
    let scene = load(&model_path("TextureCoordinateTest"));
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
