//! Single-sided surfaces (glTF `doubleSided: false`) are culled for camera
//! rays only: seen from behind by a shadow or bounce ray they still block
//! light.

use crate::common::{native, render_checked, settings};

/// A floor of albedo 0.5 lit straight from above by a directional light,
/// seen from just above it; with `occluder`, a black quad at height 1 over
/// the whole view, facing up (`facing_up`) or down, and single-sided.
fn floor_mean(occluder: bool, facing_up: bool) -> f64 {
    let (edge_u, edge_v) = if facing_up {
        ("[0, 0, 4]", "[4, 0, 0]")
    } else {
        ("[4, 0, 0]", "[0, 0, 4]")
    };
    let occluder_shape = if occluder {
        format!(
            r#", {{"type": "quad", "corner": [-2, 1, -2], "edge_u": {edge_u}, "edge_v": {edge_v}, "material": "black"}}"#
        )
    } else {
        String::new()
    };
    let json = format!(
        r#"{{
        "camera": {{"position": [0, 0.6, 0], "look_at": [0, 0, 0], "up": [0, 0, -1], "vfov": 60}},
        "render": {{"max_depth": 3}},
        "materials": {{
            "floor": {{"type": "diffuse", "albedo": [0.5, 0.5, 0.5]}},
            "black": {{"type": "diffuse", "albedo": [0, 0, 0]}}
        }},
        "shapes": [{{"type": "quad", "corner": [-10, 0, 10], "edge_u": [20, 0, 0], "edge_v": [0, 0, -20], "material": "floor"}}{occluder_shape}],
        "lights": [{{"type": "directional", "direction": [0, -1, 0], "irradiance": [3, 3, 3]}}]
    }}"#
    );
    let mut scene = native(&json);
    for m in &mut scene.materials {
        if m.name == "black" {
            m.double_sided = false;
        }
    }
    let (film, _) = render_checked(&scene, settings(16, 16, 4));
    let image = film.mean();
    image.pixels.iter().map(|p| p[1] as f64).sum::<f64>() / image.pixels.len() as f64
}

#[test]
fn a_one_sided_quad_shadows_the_floor_from_either_side() {
    // Unoccluded: L = albedo / pi * E.
    let lit = floor_mean(false, true);
    let expected = 0.5 / std::f64::consts::PI * 3.0;
    assert!(
        (lit - expected).abs() < 0.01 * expected,
        "lit floor {lit}, expected {expected}"
    );
    for facing_up in [true, false] {
        let shadowed = floor_mean(true, facing_up);
        assert!(
            shadowed < 1e-4,
            "a single-sided occluder facing {}: the floor under it is {shadowed}, lit {lit}",
            if facing_up { "up" } else { "down" }
        );
    }
}
