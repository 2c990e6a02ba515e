//! Punctual lights (KHR_lights_punctual, and the native format's `lights`)
//! reached by next-event estimation, against the irradiance they predict on
//! a diffuse floor: L = albedo / pi * E with E = I cos(theta) / d^2 for point
//! and spot lights, E cos(theta) for a directional one.

use crate::common::{native, render_checked, settings};
use caustic::output::Image;

const SIZE: u32 = 48;
const SPP: u32 = 64;
const CAMERA_HEIGHT: f64 = 3.0;
const VFOV_DEGREES: f64 = 40.0;
const ALBEDO: f64 = 0.5;

/// A 20 x 20 floor of albedo 0.5 at y = 0 seen from straight above, black
/// surroundings, lit only by `lights`.
fn floor_scene(lights: &str) -> String {
    format!(
        r#"{{
        "camera": {{"position": [0, {CAMERA_HEIGHT}, 0], "look_at": [0, 0, 0], "up": [0, 0, -1], "vfov": {VFOV_DEGREES}}},
        "render": {{"max_depth": 4}},
        "materials": {{"floor": {{"type": "diffuse", "albedo": [{ALBEDO}, {ALBEDO}, {ALBEDO}]}}}},
        "shapes": [{{"type": "quad", "corner": [-10, 0, 10], "edge_u": [20, 0, 0], "edge_v": [0, 0, -20], "material": "floor"}}],
        "lights": [{lights}]
    }}"#
    )
}

/// The floor point seen at film position (fx, fy) in pixels: the view is
/// symmetric, so the offset's magnitude per axis does not depend on the
/// film's orientation.
fn floor_point(fx: f64, fy: f64) -> (f64, f64) {
    let t = (VFOV_DEGREES.to_radians() / 2.0).tan() * CAMERA_HEIGHT;
    let f = |i: f64| (2.0 * i / SIZE as f64 - 1.0) * t;
    (f(fx), f(fy))
}

fn render(lights: &str) -> Image {
    let scene = native(&floor_scene(lights));
    let (film, stats) = render_checked(&scene, settings(SIZE, SIZE, SPP));
    assert!(stats.shadow_rays > 0, "the light was sampled");
    film.mean()
}

/// Every pixel matches `expected(x, z)`, the irradiance at floor point
/// (x, z), averaged over the pixel: within 1% plus five standard errors of
/// the jittered samples' mean (from the expected spread inside the pixel).
fn assert_irradiance(image: &Image, what: &str, expected: impl Fn(f64, f64) -> f64) {
    const SUB: u32 = 8;
    let scale = ALBEDO / std::f64::consts::PI;
    for y in 0..SIZE {
        for x in 0..SIZE {
            let values: Vec<f64> = (0..SUB * SUB)
                .map(|j| {
                    let sx = x as f64 + ((j % SUB) as f64 + 0.5) / SUB as f64;
                    let sy = y as f64 + ((j / SUB) as f64 + 0.5) / SUB as f64;
                    let (fx, fz) = floor_point(sx, sy);
                    scale * expected(fx, fz)
                })
                .collect();
            let n = values.len() as f64;
            let want = values.iter().sum::<f64>() / n;
            let spread = values.iter().map(|v| (v - want).powi(2)).sum::<f64>() / n;
            let standard_error = (spread / SPP as f64).sqrt();
            let got = image.pixels[(y * SIZE + x) as usize][1] as f64;
            assert!(
                (got - want).abs() <= 0.01 * want + 5.0 * standard_error + 1e-5,
                "{what}: pixel ({x}, {y}) has {got}, the irradiance predicts {want} (standard error {standard_error})"
            );
        }
    }
}

#[test]
fn a_point_light_falls_off_with_the_inverse_square_and_the_cosine() {
    let image = render(r#"{"type": "point", "position": [0, 1, 0], "intensity": [2, 2, 2]}"#);
    assert_irradiance(&image, "point", |x, z| {
        let d2 = x * x + z * z + 1.0;
        2.0 / d2 / d2.sqrt()
    });
}

#[test]
fn a_point_light_range_window_reaches_zero_at_the_range() {
    let image =
        render(r#"{"type": "point", "position": [0, 1, 0], "intensity": [2, 2, 2], "range": 1.5}"#);
    assert_irradiance(&image, "point with range", |x, z| {
        let d2 = x * x + z * z + 1.0;
        let window = (1.0 - (d2 / 2.25) * (d2 / 2.25)).clamp(0.0, 1.0);
        2.0 / d2 / d2.sqrt() * window * window
    });
}

#[test]
fn a_spot_light_lights_its_cone_with_the_gltf_falloff() {
    let image = render(
        r#"{"type": "spot", "position": [0, 1, 0], "look_at": [0, 0, 0], "intensity": [3, 3, 3], "inner_degrees": 20, "outer_degrees": 30}"#,
    );
    let (cos_inner, cos_outer) = (20f64.to_radians().cos(), 30f64.to_radians().cos());
    assert_irradiance(&image, "spot", |x, z| {
        let d2 = x * x + z * z + 1.0;
        let cos = 1.0 / d2.sqrt();
        let cone = ((cos - cos_outer) / (cos_inner - cos_outer)).clamp(0.0, 1.0);
        3.0 * cos / d2 * cone * cone
    });
}

#[test]
fn a_directional_light_gives_its_irradiance_times_the_cosine() {
    // 60 degrees from the vertical: half the irradiance reaches the floor.
    let image = render(
        r#"{"type": "directional", "direction": [0.8660254, -0.5, 0], "irradiance": [4, 4, 4]}"#,
    );
    assert_irradiance(&image, "directional", |_, _| 2.0);
}

/// Two lights of different power are picked in proportion to it and each
/// sample divides by its pick probability: the image mean is their sum.
#[test]
fn several_lights_add_up() {
    let scene = native(&floor_scene(
        r#"{"type": "point", "position": [0.5, 1, 0], "intensity": [1, 1, 1]},
           {"type": "point", "position": [-0.5, 2, 0], "intensity": [6, 6, 6]}"#,
    ));
    let (film, _) = render_checked(&scene, settings(SIZE, SIZE, SPP));
    let (mean, standard_error) = crate::common::grand_mean(&film);
    let point = |i: f64, lx: f64, h: f64, x: f64, z: f64| {
        let d2 = (x - lx).powi(2) + z * z + h * h;
        i * h / (d2 * d2.sqrt())
    };
    const SUB: u32 = 4;
    let mut sum = 0.0;
    for j in 0..SIZE * SIZE * SUB * SUB {
        let (px, py) = (j % (SIZE * SUB), j / (SIZE * SUB));
        let (fx, fz) = floor_point(
            (px as f64 + 0.5) / SUB as f64,
            (py as f64 + 0.5) / SUB as f64,
        );
        // The field of view is symmetric: the mean does not depend on
        // whether the film mirrors x.
        sum += point(1.0, 0.5, 1.0, fx, fz) + point(6.0, -0.5, 2.0, fx, fz);
    }
    let want = ALBEDO / std::f64::consts::PI * sum / (SIZE * SIZE * SUB * SUB) as f64;
    assert!(
        (mean - want).abs() < 4.0 * standard_error + 0.005 * want,
        "image mean {mean} +- {standard_error}, the two lights predict {want}"
    );
}
