//! White furnace tests and a closed scene with an analytic answer.

use crate::common::{grand_mean, native, render_checked, settings};
use caustic::integrator::IntegratorKind;
use caustic::render::RenderSettings;

fn furnace_sphere(material: &str) -> String {
    format!(
        r#"{{
        "camera": {{ "position": [0, 0, 4], "look_at": [0, 0, 0], "vfov": 40 }},
        "environment": {{ "type": "constant", "color": [1, 1, 1] }},
        "materials": {{ "m": {material} }},
        "shapes": [ {{ "type": "sphere", "center": [0, 0, 0], "radius": 1, "material": "m" }} ]
    }}"#
    )
}

/// Whether all of pixel (x, y) of a `size`^2 image sees the unit sphere at
/// distance 4 (`Some(true)`), none of it (`Some(false)`), or part of it.
fn coverage(x: u32, y: u32, size: u32) -> Option<bool> {
    let tan_half = 20f64.to_radians().tan();
    let cos_limit = (1.0f64 - 1.0 / 16.0).sqrt();
    let inside = |fx: f64, fy: f64| {
        let (u, v) = (
            (2.0 * fx / size as f64 - 1.0) * tan_half,
            (1.0 - 2.0 * fy / size as f64) * tan_half,
        );
        1.0 / (1.0 + u * u + v * v).sqrt() > cos_limit
    };
    let corners = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)]
        .map(|(dx, dy)| inside(x as f64 + dx, y as f64 + dy));
    if corners.iter().all(|&c| c) {
        Some(true)
    } else if corners.iter().all(|&c| !c) {
        Some(false)
    } else {
        None
    }
}

fn furnace(albedo: f32) {
    let scene = native(&furnace_sphere(&format!(
        r#"{{ "type": "diffuse", "albedo": [{albedo}, {albedo}, {albedo}] }}"#
    )));
    let size = 48;
    let (film, _) = render_checked(&scene, settings(size, size, 8));
    let image = film.mean();
    // A convex diffuse object under radiance 1 reflects exactly its albedo:
    // every bounced ray escapes, so each sample is `albedo` (or 1 on a miss).
    let (mut inner, mut outer) = (0, 0);
    for y in 0..size {
        for x in 0..size {
            let p = image.pixels[(y * size + x) as usize];
            let expected = match coverage(x, y, size) {
                Some(true) => {
                    inner += 1;
                    albedo
                }
                Some(false) => {
                    outer += 1;
                    1.0
                }
                None => {
                    assert!(
                        p.iter().all(|&c| (albedo - 1e-5..=1.0 + 1e-5).contains(&c)),
                        "edge pixel ({x},{y}) = {p:?}"
                    );
                    continue;
                }
            };
            for c in p {
                assert!(
                    (c - expected).abs() < 1e-5,
                    "pixel ({x},{y}) = {p:?}, expected {expected}"
                );
            }
        }
    }
    assert!(
        inner > 200 && outer > 200,
        "the test covers both sphere and background"
    );
}

#[test]
fn white_furnace_diffuse_albedo_one_is_uniformly_one() {
    furnace(1.0);
}

#[test]
fn white_furnace_diffuse_albedo_point_eight_reflects_its_albedo() {
    furnace(0.8);
}

#[test]
fn glass_sphere_in_the_furnace_is_invisible() {
    assert_invisible_in_the_furnace(r#"{ "type": "dielectric", "ior": 1.5 }"#);
}

/// The glTF BRDF's smooth solid glass (transmission through a volume):
/// reflection takes Schlick's F and refraction 1 - F, so it vanishes too,
/// total internal reflection inside included.
#[test]
fn smooth_gltf_glass_sphere_in_the_furnace_is_invisible() {
    assert_invisible_in_the_furnace(
        r#"{ "type": "pbr", "base_color": [1, 1, 1], "roughness": 0, "transmission": 1, "volume": {} }"#,
    );
}

fn assert_invisible_in_the_furnace(material: &str) {
    let scene = native(&furnace_sphere(material));
    let s = RenderSettings {
        max_depth: 64,
        ..settings(48, 48, 16)
    };
    let (film, _) = render_checked(&scene, s);
    let image = film.mean();
    // Every path ends in the environment with throughput exactly 1 (the
    // 1/eta^2 of entering cancels on leaving); only paths cut at max depth
    // lose energy, and those are rare.
    let off: Vec<_> = image
        .pixels
        .iter()
        .filter(|p| p.iter().any(|c| (c - 1.0).abs() > 1e-3))
        .collect();
    assert!(
        off.len() * 100 <= image.pixels.len(),
        "{material}: {} pixels differ from 1: {:?}",
        off.len(),
        &off[..off.len().min(5)]
    );
    let (m, _) = grand_mean(&film);
    assert!((m - 1.0).abs() < 2e-3, "{material}: mean {m}");
}

/// Rough solid glass (Walter et al. 2007 in the glTF BRDF) in the furnace:
/// each microfacet splits light into F and 1 - F, so the sphere returns all
/// but the single-scattering loss of its GGX microfacets, which grows with
/// roughness: lavapipe measured 0.951 at roughness 0.3 and 0.577 at 0.7,
/// where the paths trapped inside lose at every rough internal reflection.
/// A radiance scaling left uncancelled (1/eta^2 on one side only) would
/// give 2.25x or 0.44x.
#[test]
fn rough_glass_sphere_in_the_furnace_loses_only_single_scattering_energy() {
    let mut last = 1.0;
    for (roughness, floor) in [(0.3, 0.9), (0.7, 0.5)] {
        let scene = native(&furnace_sphere(&format!(
            r#"{{ "type": "pbr", "base_color": [1, 1, 1], "roughness": {roughness}, "transmission": 1, "volume": {{}} }}"#
        )));
        let s = RenderSettings {
            max_depth: 64,
            ..settings(32, 32, 32)
        };
        let (film, _) = render_checked(&scene, s);
        let image = film.mean();
        let sphere: Vec<f64> = (0..32 * 32)
            .filter(|&i| coverage(i % 32, i / 32, 32) == Some(true))
            .map(|i| {
                image.pixels[i as usize]
                    .iter()
                    .map(|&c| c as f64)
                    .sum::<f64>()
                    / 3.0
            })
            .collect();
        let n = sphere.len() as f64;
        let mean = sphere.iter().sum::<f64>() / n;
        let se = (sphere.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt();
        assert!(
            mean > floor && mean < 1.0 + 4.0 * se && mean < last,
            "roughness {roughness}: sphere {mean} +- {se}, expected in ({floor}, 1] and below {last}"
        );
        last = mean;
    }
}

/// Beer-Lambert absorption: a unit cube of index 1 (no refraction, no
/// reflection) whose medium keeps `color` per unit length, in the furnace:
/// each pixel seen through it is color^L for the ray's path length L in the
/// cube, for the exact dielectric and the glTF BRDF's volume alike, on both
/// integrators (the wavefront stores the medium between its kernels).
#[test]
fn an_absorbing_cube_passes_the_beer_lambert_fraction() {
    let color = [0.5f64, 0.25, 0.8];
    let size = 24u32;
    for material in [
        r#"{ "type": "dielectric", "ior": 1, "attenuation_color": [0.5, 0.25, 0.8], "attenuation_distance": 1 }"#,
        r#"{ "type": "pbr", "base_color": [1, 1, 1], "roughness": 0.5, "ior": 1, "transmission": 1,
             "volume": { "attenuation_color": [0.5, 0.25, 0.8], "attenuation_distance": 1 } }"#,
    ] {
        let scene = native(&format!(
            r#"{{
            "camera": {{ "position": [0, 0, 4], "look_at": [0, 0, 0], "vfov": 10 }},
            "environment": {{ "type": "constant", "color": [1, 1, 1] }},
            "materials": {{ "m": {material} }},
            "shapes": [ {{ "type": "cube", "material": "m" }} ]
        }}"#
        ));
        for integrator in [IntegratorKind::Megakernel, IntegratorKind::Wavefront] {
            let (film, _) = render_checked(
                &scene,
                RenderSettings {
                    integrator,
                    ..settings(size, size, 4)
                },
            );
            let image = film.mean();
            let tan_half = 5f64.to_radians().tan();
            for y in 0..size {
                for x in 0..size {
                    // The pixel centre's ray from z = 4 crosses the faces
                    // z = 0.5 and z = -0.5 inside the cube's x, y range.
                    let u = (2.0 * (x as f64 + 0.5) / size as f64 - 1.0) * tan_half;
                    let v = (1.0 - 2.0 * (y as f64 + 0.5) / size as f64) * tan_half;
                    assert!(3.5 * u.abs() < 0.5 && 3.5 * v.abs() < 0.5);
                    let length = (1.0 + u * u + v * v).sqrt();
                    let p = image.pixels[(y * size + x) as usize];
                    for (c, k) in p.iter().zip(color) {
                        let expected = k.powf(length);
                        assert!(
                            (*c as f64 - expected).abs() < 2e-3,
                            "{integrator:?} {material}: pixel ({x},{y}) = {p:?}, expected {k}^{length}"
                        );
                    }
                }
            }
        }
    }
}

/// The inside of a closed box whose walls all emit radiance E (towards the
/// inside) and reflect with albedo a: every path vertex sees E, so with at
/// most D scattering events L = E (1 + a + ... + a^D) everywhere.
fn emitting_box(nee: bool, rr_start: u32) {
    let (e, a, depth) = (0.5f64, 0.6f64, 6u32);
    let wall = |corner: [i32; 3], u: [i32; 3], v: [i32; 3]| {
        format!(
            r#"{{ "type": "quad", "corner": {corner:?}, "edge_u": {u:?}, "edge_v": {v:?}, "material": "wall" }}"#
        )
    };
    // Each quad's front (edge_u x edge_v) faces the inside of [-1, 1]^3.
    let walls = [
        wall([-1, -1, -1], [0, 0, 2], [2, 0, 0]),
        wall([-1, 1, -1], [2, 0, 0], [0, 0, 2]),
        wall([-1, -1, -1], [2, 0, 0], [0, 2, 0]),
        wall([-1, -1, 1], [0, 2, 0], [2, 0, 0]),
        wall([-1, -1, -1], [0, 2, 0], [0, 0, 2]),
        wall([1, -1, -1], [0, 0, 2], [0, 2, 0]),
    ]
    .join(",");
    let scene = native(&format!(
        r#"{{
        "camera": {{ "position": [0.2, -0.1, 0.5], "look_at": [0, 0, -1], "vfov": 70 }},
        "materials": {{ "wall": {{ "type": "diffuse", "albedo": [{a}, {a}, {a}], "emission": [{e}, {e}, {e}] }} }},
        "shapes": [ {walls} ]
    }}"#
    ));
    let s = RenderSettings {
        max_depth: depth,
        next_event_estimation: nee,
        rr_start,
        ..settings(32, 32, 16)
    };
    let (film, _) = render_checked(&scene, s);
    let expected = e * (1.0 - a.powi(depth as i32 + 1)) / (1.0 - a);
    let (m, se) = grand_mean(&film);
    assert!(
        (m - expected).abs() <= 4.0 * se + 1e-5,
        "mean {m} +- {se}, expected {expected} (nee {nee}, rr from {rr_start})"
    );
    assert!(
        (m - expected).abs() < 0.01 * expected,
        "mean {m}, expected {expected}"
    );
}

#[test]
fn emitting_box_matches_the_geometric_series_with_bsdf_sampling() {
    emitting_box(false, 100);
}

#[test]
fn emitting_box_matches_the_geometric_series_with_nee_and_mis() {
    emitting_box(true, 100);
}

#[test]
fn emitting_box_stays_unbiased_under_russian_roulette() {
    emitting_box(true, 1);
}

/// A sheet filling the view, tilted 40 degrees, in the white furnace.
fn furnace_sheet(material: &str) -> String {
    format!(
        r#"{{
        "camera": {{ "position": [0, 0, 3], "look_at": [0, 0, 0], "vfov": 30 }},
        "environment": {{ "type": "constant", "color": [1, 1, 1] }},
        "materials": {{ "m": {material} }},
        "shapes": [ {{ "type": "quad", "corner": [-5, -5, 0], "edge_u": [10, 0, 0], "edge_v": [0, 10, 0],
                       "material": "m", "transform": {{ "rotate": [0, 40, 0] }} }} ]
    }}"#
    )
}

/// Thin-walled transmission (KHR_materials_transmission without a volume)
/// splits the specular lobe between F reflected and 1 - F mirrored through
/// the surface, with the same half vector: a white sheet of it in the
/// furnace returns exactly what a white metal (F = 1) of the same roughness
/// returns, the GGX lobe's single-scattering albedo; smooth, it vanishes.
#[test]
fn thin_transmission_loses_only_what_the_ggx_lobe_loses() {
    let mean = |material: &str| {
        let (film, _) = render_checked(&native(&furnace_sheet(material)), settings(32, 32, 16));
        grand_mean(&film)
    };
    let (smooth, _) =
        mean(r#"{ "type": "pbr", "base_color": [1, 1, 1], "roughness": 0, "transmission": 1 }"#);
    assert!(
        (smooth - 1.0).abs() < 1e-4,
        "a smooth thin sheet vanishes: {smooth}"
    );
    for roughness in [0.3, 0.7] {
        let (thin, se_thin) = mean(&format!(
            r#"{{ "type": "pbr", "base_color": [1, 1, 1], "roughness": {roughness}, "transmission": 1 }}"#
        ));
        let (metal, se_metal) = mean(&format!(
            r#"{{ "type": "pbr", "base_color": [1, 1, 1], "metallic": 1, "roughness": {roughness} }}"#
        ));
        let se = (se_thin * se_thin + se_metal * se_metal).sqrt();
        assert!(
            (thin - metal).abs() < 4.0 * se && thin < 1.0,
            "roughness {roughness}: thin sheet {thin}, white metal {metal} (+- {se})"
        );
    }
}

/// Looking through a smooth red sheet of transmission 1 at a lamp of
/// radiance 1: the sheet passes 1 - F0 = 0.96 of the red, none of the rest
/// (each sample reflects or transmits by chance: the mean is checked).
#[test]
fn a_smooth_thin_sheet_passes_what_fresnel_does_not_reflect() {
    let scene = native(
        r#"{
        "camera": { "position": [0, 0, 3], "look_at": [0, 0, 0], "vfov": 10 },
        "materials": {
            "sheet": { "type": "pbr", "base_color": [1, 0, 0], "roughness": 0, "transmission": 1 },
            "lamp": { "type": "emissive", "emission": [1, 1, 1] }
        },
        "shapes": [
            { "type": "quad", "corner": [-5, -5, -2], "edge_u": [10, 0, 0], "edge_v": [0, 10, 0], "material": "lamp" },
            { "type": "quad", "corner": [-5, -5, -1], "edge_u": [10, 0, 0], "edge_v": [0, 10, 0], "material": "sheet" }
        ]
    }"#,
    );
    let (film, _) = render_checked(&scene, settings(16, 16, 16));
    let image = film.mean();
    assert!(
        image.pixels.iter().all(|p| p[1] == 0.0 && p[2] == 0.0),
        "green or blue got through a red sheet"
    );
    let red: Vec<f64> = image.pixels.iter().map(|p| p[0] as f64).collect();
    let n = red.len() as f64;
    let mean = red.iter().sum::<f64>() / n;
    let se = (red.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / (n - 1.0) / n).sqrt();
    assert!(
        (mean - 0.96).abs() < 4.0 * se + 1e-3,
        "red through the sheet {mean} +- {se}, expected 0.96"
    );
}
