//! The wavefront integrator against the megakernel and the references.

use crate::common::{gpu, load, render_checked, repo, settings, test_data};
use crate::reference::reference_noise;
use caustic::film::FilmSnapshot;
use caustic::integrator::{IntegratorKind, WavefrontOptions};
use caustic::metrics::{REL_MSE_EPSILON, block_z_test, block_z_test_images};
use caustic::output::Image;
use caustic::render::{RenderSettings, render};

fn wavefront(options: WavefrontOptions, base: &RenderSettings) -> RenderSettings {
    RenderSettings {
        integrator: IntegratorKind::Wavefront,
        wavefront: options,
        ..base.clone()
    }
}

/// Share of pixels whose colour differs by more than float rounding.
fn differing_pixels(a: &Image, b: &Image) -> f64 {
    let differs = a
        .pixels
        .iter()
        .zip(&b.pixels)
        .filter(|(p, q)| (0..3).any(|c| (p[c] - q[c]).abs() > 1e-4 * (1.0 + q[c].abs())))
        .count();
    differs as f64 / a.pixels.len() as f64
}

/// The two integrators run the same per-vertex code on the same random
/// numbers: for one seed they trace the same rays and produce the same image,
/// whatever the wavefront's scheduling switches and however a pass is cut
/// into waves. cornell_box.json has diffuse, mirror, glass and an emitter;
/// cornell.glb the glTF BRDF: every shade kernel runs.
#[test]
fn wavefront_and_megakernel_trace_the_same_paths_for_a_seed() {
    let defaults = WavefrontOptions::default();
    let variants = [
        defaults,
        WavefrontOptions {
            compaction: false,
            ..defaults
        },
        WavefrontOptions {
            material_sorting: false,
            ..defaults
        },
        // Every bounce a wavefront bounce, and the tail from the first.
        WavefrontOptions {
            tail_bounce: None,
            ..defaults
        },
        WavefrontOptions {
            tail_bounce: Some(0),
            ..defaults
        },
        // 100 paths: a 32-pixel-wide band never fits, so waves split rows.
        WavefrontOptions {
            max_pool_paths: Some(100),
            ..defaults
        },
    ];
    for (scene, spp) in [
        (repo("scenes/cornell_box.json"), 8),
        (test_data("scenes/cornell.glb"), 4),
    ] {
        let scene_name = scene.display().to_string();
        let scene = load(&scene);
        let base = settings(32, 32, spp);
        let (mega, mega_stats) = render_checked(&scene, base.clone());
        assert!(
            mega_stats.shadow_rays > 0,
            "{scene_name}: NEE traced shadow rays"
        );
        for options in variants {
            let (wave, wave_stats) = render_checked(&scene, wavefront(options, &base));
            assert_eq!(
                (wave_stats.rays, wave_stats.shadow_rays),
                (mega_stats.rays, mega_stats.shadow_rays),
                "{scene_name} {options:?}: rays traced (all, shadow)"
            );
            for (what, a, b) in [
                ("radiance", wave.mean(), mega.mean()),
                ("albedo", wave.albedo(), mega.albedo()),
                ("normal", wave.normal(), mega.normal()),
                ("depth", wave.depth(), mega.depth()),
            ] {
                let share = differing_pixels(&a, &b);
                assert!(
                    share <= 0.01,
                    "{scene_name} {options:?}: {what} differs in {:.1}% of pixels",
                    share * 100.0
                );
            }
        }
    }
}

/// The reference at 1/4 resolution with the variance of its mean: its
/// relMSE estimate spread over pixels as var = relMSE (r^2 + eps), divided
/// by the 16 pixels averaged.
fn downsampled_reference(name: &str) -> (Image, Image) {
    let reference = Image::read_exr(&test_data(&format!("refs/{name}.exr")))
        .unwrap()
        .box_downsample(4);
    let (self_noise, _) = reference_noise(name);
    let variance = reference
        .pixels
        .iter()
        .map(|p| p.map(|r| (self_noise * (r as f64 * r as f64 + REL_MSE_EPSILON) / 16.0) as f32))
        .collect();
    let variance = Image::new(reference.width, reference.height, variance);
    (reference, variance)
}

fn z_test_against(film: &FilmSnapshot, reference: &(Image, Image)) -> caustic::metrics::BlockZTest {
    block_z_test_images(
        (&film.mean(), &film.variance_of_mean()),
        (&reference.0, &reference.1),
        16,
        0.01,
    )
}

/// Independent seeds: each integrator agrees with the Mitsuba reference and
/// with the other, block by block (Sidak-corrected, overall alpha 0.01).
/// The blocks are 16x16 (8k samples each): a film's own variance estimate is
/// correlated with its mean (a rare bright sample raises both), which skews z
/// at small sample counts; with 8x8 blocks seed 11 gave one block at
/// z = -4.6, which was at -0.6 with 128 spp of the same seed.
#[test]
fn both_integrators_converge_to_the_reference() {
    let scene = load(&test_data("scenes/cornell_lambert.glb"));
    let reference = downsampled_reference("cornell_lambert");
    let mega_settings = RenderSettings {
        seed: 11,
        ..settings(128, 128, 32)
    };
    let wave_settings = RenderSettings {
        seed: 12,
        ..wavefront(WavefrontOptions::default(), &mega_settings)
    };
    let (mega, _) = render_checked(&scene, mega_settings);
    let (wave, _) = render_checked(&scene, wave_settings);
    let z = z_test_against(&mega, &reference);
    assert!(z.passed(), "megakernel vs reference: {z:?}");
    let z = z_test_against(&wave, &reference);
    assert!(z.passed(), "wavefront vs reference: {z:?}");
    let z = block_z_test(&mega, &wave, 16, 0.01);
    assert!(z.passed(), "megakernel vs wavefront: {z:?}");
}

/// `auto` measures one pass of each integrator and keeps the faster; as both
/// give every sample the same value, its image is the megakernel's.
#[test]
fn auto_measures_both_integrators_and_renders_the_same_image() {
    let scene = load(&repo("scenes/materials.json"));
    let base = settings(32, 32, 64);
    let (mega, _) = render_checked(&scene, base.clone());
    let (auto, stats) = render_checked(
        &scene,
        RenderSettings {
            integrator: IntegratorKind::Auto,
            ..base
        },
    );
    let trial = stats.trial.expect("the trial ran within 64 spp");
    assert!(trial.megakernel > 0.0 && trial.wavefront > 0.0, "{trial:?}");
    let faster = if trial.megakernel <= trial.wavefront {
        IntegratorKind::Megakernel
    } else {
        IntegratorKind::Wavefront
    };
    assert_eq!(stats.integrator, faster);
    let share = differing_pixels(&auto.mean(), &mega.mean());
    assert!(share <= 0.01, "{:.1}% of pixels differ", share * 100.0);
}

/// The furnace's one surface is diffuse: with nothing to sort `auto` still
/// measures (on the H100 the wavefront wins the diffuse-only bunny box).
#[test]
fn auto_measures_a_scene_of_one_material_class_too() {
    let scene = load(&repo("scenes/furnace.json"));
    let (_, stats) = render_checked(
        &scene,
        RenderSettings {
            integrator: IntegratorKind::Auto,
            ..settings(32, 32, 64)
        },
    );
    let trial = stats.trial.expect("the trial ran within 64 spp");
    assert_eq!(stats.integrator, trial.faster());
}

/// Jobs on one device share compiled pipelines by what specialises them. A
/// scene rendered after one of another kind (the glTF BRDF's cornell.glb,
/// then cornell_box.json's diffuse, mirror and glass) gets its own kernels:
/// the same image as from an empty cache. A repeat builds nothing.
#[test]
fn cached_pipelines_serve_only_the_scenes_they_were_built_for() {
    let gltf = load(&test_data("scenes/cornell.glb"));
    let box_scene = load(&repo("scenes/cornell_box.json"));
    // Held throughout: other tests add to the cache between renders.
    let ctx = gpu();
    for integrator in [IntegratorKind::Megakernel, IntegratorKind::Wavefront] {
        let s = RenderSettings {
            integrator,
            ..settings(16, 16, 2)
        };
        let image = |scene| render(&ctx, scene, s.clone()).unwrap().0.mean();
        ctx.pipelines.clear();
        let fresh = image(&box_scene);
        ctx.pipelines.clear();
        image(&gltf);
        let after_gltf = ctx.pipelines.len();
        let reused = image(&box_scene);
        let after_both = ctx.pipelines.len();
        assert_eq!(
            differing_pixels(&fresh, &reused),
            0.0,
            "{integrator:?}: cornell_box after cornell.glb"
        );
        if integrator == IntegratorKind::Wavefront {
            assert!(
                after_both > after_gltf,
                "cornell_box's shade kernels are its own"
            );
        }
        image(&box_scene);
        assert_eq!(ctx.pipelines.len(), after_both, "{integrator:?}: a repeat");
    }
}
