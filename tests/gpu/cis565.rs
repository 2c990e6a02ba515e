//! CIS 565 scenes with the keys their users add, rendered: the thin lens
//! blurs what is out of focus, and a glTF object appears where TRANS puts it.

use crate::common::{load, render_checked, settings, test_data};

/// A scene in `dir` with a black environment unless `environment` says
/// otherwise, the camera on +Z looking at the origin.
fn scene(
    dir: &std::path::Path,
    camera_extra: &str,
    environment: &str,
    objects: &str,
) -> caustic::scene::Scene {
    std::fs::copy(test_data("gltf/Box/Box.glb"), dir.join("box.glb")).unwrap();
    let json = format!(
        r#"{{
  "Materials": {{
    "light": {{ "TYPE": "Emitting", "RGB": [1, 1, 1], "EMITTANCE": 1.0 }},
    "black": {{ "TYPE": "Diffuse", "RGB": [0, 0, 0] }}
  }},
  "Camera": {{ "RES": [64, 32], "FOVY": 20, "DEPTH": 2,
              "EYE": [0, 0, 10], "LOOKAT": [0, 0, 0], "UP": [0, 1, 0] {camera_extra} }},
  {environment}
  "Objects": [{objects}]
}}"#
    );
    let path = dir.join("scene.json");
    std::fs::write(&path, json).unwrap();
    load(&path)
}

/// Pixels of the middle row between 10% and 90% of its brightest: the width
/// of the edge's transition.
fn edge_width(scene: &caustic::scene::Scene) -> usize {
    let (film, _) = render_checked(scene, settings(64, 32, 64));
    let image = film.mean();
    let row: Vec<f32> = (0..64).map(|x| image.pixels[16 * 64 + x][0]).collect();
    let top = row.iter().cloned().fold(0.0, f32::max);
    assert!(top > 0.5, "the emitter is in view: {row:?}");
    row.iter()
        .filter(|&&v| v > 0.1 * top && v < 0.9 * top)
        .count()
}

#[test]
fn the_thin_lens_blurs_an_out_of_focus_edge() {
    let dir = tempfile::tempdir().unwrap();
    // An emitting slab filling the left half, its edge on the axis.
    let slab = r#"{ "TYPE": "cube", "MATERIAL": "light", "TRANS": [-5, 0, 0], "ROTAT": [0, 0, 0], "SCALE": [10, 10, 0.01] }"#;
    let sharp = edge_width(&scene(dir.path(), "", "", slab));
    let in_focus = edge_width(&scene(
        dir.path(),
        r#", "LENS_RADIUS": 1.5, "FOCALDISTANCE": 10"#,
        "",
        slab,
    ));
    let blurred = edge_width(&scene(
        dir.path(),
        r#", "APERTURE": 1.5, "FOCAL_DISTANCE": 4"#,
        "",
        slab,
    ));
    assert!(sharp <= 2, "a pinhole keeps the edge sharp: {sharp} pixels");
    assert!(
        in_focus <= 3,
        "the edge in focus stays sharp: {in_focus} pixels"
    );
    assert!(
        blurred >= 8,
        "out of focus, the edge spreads: {blurred} pixels (pinhole {sharp})"
    );
}

#[test]
fn a_gltf_object_appears_where_trans_puts_it() {
    let dir = tempfile::tempdir().unwrap();
    let lit = r#""Environment": { "COLOR": [1, 1, 1] },"#;
    let thirds = |x: f64| {
        let object = format!(
            r#"{{ "TYPE": "gltf", "FILE": "box.glb", "MATERIAL": "black", "TRANS": [{x}, 0, 0], "ROTAT": [0, 0, 0], "SCALE": [4, 4, 4] }}"#
        );
        let (film, _) = render_checked(&scene(dir.path(), "", lit, &object), settings(64, 32, 4));
        let image = film.mean();
        let third = |t: usize| {
            let (x0, x1) = (t * 64 / 3, (t + 1) * 64 / 3);
            let mut sum = 0.0;
            for y in 0..32 {
                for x in x0..x1 {
                    sum += image.pixels[y * 64 + x][1] as f64;
                }
            }
            sum / ((x1 - x0) * 32) as f64
        };
        [third(0), third(1), third(2)]
    };
    let left = thirds(-4.8);
    assert!(
        left[0] < 0.8 && left[2] > 0.99,
        "the box on the left: {left:?}"
    );
    let right = thirds(4.8);
    assert!(
        right[2] < 0.8 && right[0] > 0.99,
        "the box on the right: {right:?}"
    );
}
