//! Against the shared Mitsuba 3 references, and NEE against BSDF sampling.

use crate::common::{load, render_checked, repo, settings, test_data};
use caustic::metrics::{REL_MSE_EPSILON, block_z_test, rel_mse};
use caustic::output::Image;
use caustic::render::RenderSettings;

/// The reference's own noise, `est_relmse_self` in its JSON, and its spp.
pub fn reference_noise(name: &str) -> (f64, f64) {
    let text = std::fs::read_to_string(test_data(&format!("refs/{name}.json"))).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    (
        json["est_relmse_self"].as_f64().unwrap(),
        json["spp"].as_f64().unwrap(),
    )
}

/// Renders `scene_path` at the reference's full 512x512 and checks it against `refs/{name}.exr`.
///
/// The bound: for independent unbiased estimates, E[relMSE(ours, ref)] =
/// relMSE(ours) + relMSE(ref) (bias adds its square). The reference renderer's
/// relMSE falls as c/spp with c = est_relmse_self * spp_ref, so at our spp s
/// it would reach c/s. We require relMSE(ours, ref) <= 1.1 c/s + est_relmse_self:
/// our noise no worse than the reference renderer's at the same spp. The 10%
/// covers the uncertainty of c itself (est_relmse_self is the reference's own
/// estimate); the spread of our relMSE between seeds is far smaller
/// (cornell_lambert at 16 spp, seeds 0-2: 0.02792, 0.02787, 0.02797).
/// The mean of each channel must match within 1%.
fn matches_reference(scene_path: &std::path::Path, name: &str, spp: u32) -> Image {
    matches_reference_of(&load(scene_path), name, spp)
}

fn matches_reference_of(scene: &caustic::scene::Scene, name: &str, spp: u32) -> Image {
    let (film, _) = render_checked(scene, settings(512, 512, spp));
    let image = film.mean();
    let reference = Image::read_exr(&test_data(&format!("refs/{name}.exr"))).unwrap();
    let (ours, theirs) = (image.mean_rgb(), reference.mean_rgb());
    for c in 0..3 {
        let ratio = ours[c] / theirs[c];
        assert!(
            (ratio - 1.0).abs() < 0.01,
            "channel {c}: mean {} vs reference {} (ratio {ratio})",
            ours[c],
            theirs[c]
        );
    }
    let (self_noise, ref_spp) = reference_noise(name);
    let bound = 1.1 * self_noise * ref_spp / spp as f64 + self_noise;
    let err = rel_mse(&image, &reference, REL_MSE_EPSILON);
    assert!(
        err <= bound,
        "{name}: relMSE {err} exceeds {bound} at {spp} spp"
    );
    image
}

#[test]
fn cornell_lambert_glb_matches_the_reference() {
    let image = matches_reference(
        &test_data("scenes/cornell_lambert.glb"),
        "cornell_lambert",
        16,
    );
    // The light is a single-sided quad 1 cm under the ceiling: the ceiling
    // above its back (rows 35-37) is dark in the reference. Culling the
    // quad for shadow and bounce rays let light through there.
    let reference = Image::read_exr(&test_data("refs/cornell_lambert.exr")).unwrap();
    let luminance = |p: &[f32; 3]| (p[0] + p[1] + p[2]) as f64 / 3.0;
    let dark: Vec<usize> = (35 * 512..38 * 512)
        .filter(|&i| luminance(&reference.pixels[i]) < 0.014)
        .collect();
    assert!(dark.len() > 100, "{} dark pixels", dark.len());
    let mean = |img: &Image| {
        dark.iter().map(|&i| luminance(&img.pixels[i])).sum::<f64>() / dark.len() as f64
    };
    let (ours, theirs) = (mean(&image), mean(&reference));
    assert!(
        ours < theirs + 0.01,
        "the ceiling above the light's back: {ours}, the reference {theirs} ({} pixels)",
        dark.len()
    );
}

#[test]
fn cornell_lambert_native_twin_matches_the_reference() {
    matches_reference(&repo("scenes/cornell_lambert.json"), "cornell_lambert", 16);
}

/// The same box with glTF metallic-roughness materials: Lambert under the
/// 4% GGX dielectric layer at roughness 1 (the reference's exact glTF BRDF).
#[test]
fn cornell_with_the_gltf_brdf_matches_the_reference() {
    matches_reference(&test_data("scenes/cornell.glb"), "cornell", 16);
}

/// A glTF sphere (albedo 0.8 with the 4% specular layer) in a white furnace:
/// the answer varies with angle, about 0.780 at the centre and 0.790 at the rim.
#[test]
fn gltf_furnace_matches_the_reference() {
    // The reference's white furnace (a file without lights now gets the
    // studio environment).
    let mut scene = load(&test_data("scenes/furnace_gltf.glb"));
    scene.environment = caustic::scene::Environment::Constant(glam::Vec3::ONE);
    let image = matches_reference_of(&scene, "furnace_gltf", 8);
    // The centre of the sphere (a 32x32 block, 8k samples) against the
    // reference's same block: within 1%, and below the albedo of 0.8.
    let reference = Image::read_exr(&test_data("refs/furnace_gltf.exr")).unwrap();
    let block = |img: &Image| {
        let mut sum = 0.0;
        for y in 240..272 {
            for x in 240..272 {
                sum += img.pixels[y * 512 + x][0] as f64;
            }
        }
        sum / 1024.0
    };
    let (ours, theirs) = (block(&image), block(&reference));
    assert!(
        (ours / theirs - 1.0).abs() < 0.01,
        "centre {ours} vs reference {theirs}"
    );
    assert!(
        ours < 0.8,
        "the specular layer takes energy from the diffuse base: {ours}"
    );
}

/// NEE with MIS and pure BSDF sampling are two estimators of the same
/// integral: their images must agree within noise, block by block.
#[test]
fn next_event_estimation_and_bsdf_sampling_converge_to_the_same_image() {
    let scene = load(&repo("scenes/cornell_lambert.json"));
    let nee = RenderSettings {
        seed: 1,
        ..settings(48, 48, 64)
    };
    let bsdf_only = RenderSettings {
        seed: 2,
        next_event_estimation: false,
        ..settings(48, 48, 512)
    };
    let (a, _) = render_checked(&scene, nee);
    let (b, _) = render_checked(&scene, bsdf_only);
    let z = block_z_test(&a, &b, 8, 0.01);
    assert!(z.passed(), "{z:?}");
}
