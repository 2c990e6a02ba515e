//! Precision far from the origin and determinism.

use crate::common::{load, render_checked, repo, settings};
use caustic::metrics::{REL_MSE_EPSILON, rel_mse};
use caustic::render::RenderSettings;
use glam::DVec3;

/// Moving the whole scene (camera included) 1e5 units away must not change
/// the image beyond the difference two seeds make: the CPU rebases the world
/// to the camera in f64, and ray offsets scale with the hit's magnitude.
#[test]
fn a_scene_translated_by_1e5_renders_the_same_image() {
    let scene = load(&repo("scenes/cornell_box.json"));
    let far = scene.translated(DVec3::new(1e5, -1e5, 1e5));
    let at = |seed| RenderSettings {
        seed,
        ..settings(48, 48, 16)
    };
    let original = render_checked(&scene, at(0)).0.mean();
    let moved = render_checked(&far, at(0)).0.mean();
    let other_seed = render_checked(&scene, at(1)).0.mean();
    let shift = rel_mse(&moved, &original, REL_MSE_EPSILON);
    let noise = rel_mse(&other_seed, &original, REL_MSE_EPSILON);
    assert!(
        shift <= noise,
        "translation changed the image by relMSE {shift}, two seeds differ by {noise}"
    );
}

#[test]
fn a_fixed_seed_gives_the_same_image_and_another_seed_does_not() {
    let scene = load(&repo("scenes/cornell_box.json"));
    let at = |seed| RenderSettings {
        seed,
        ..settings(24, 24, 4)
    };
    let a = render_checked(&scene, at(7)).0;
    let b = render_checked(&scene, at(7)).0;
    let c = render_checked(&scene, at(8)).0;
    // Passes are cut by measured time, so two runs may group samples
    // differently and round differently: equal up to f32 summation order.
    let close = |x: &[[f32; 4]], y: &[[f32; 4]]| {
        x.iter()
            .flatten()
            .zip(y.iter().flatten())
            .all(|(p, q)| (p - q).abs() <= 1e-5 * p.abs().max(1.0))
    };
    assert!(
        close(&a.sum, &b.sum) && close(&a.sum_sq, &b.sum_sq),
        "same seed, different image"
    );
    assert!(!close(&a.sum, &c.sum), "another seed gave the same image");
}

/// The wavefront's path state keeps the depth in 16 bits: a deeper limit is
/// refused with a message; the megakernel (where `auto` starts) renders it.
#[test]
fn a_max_depth_past_the_wavefronts_16_bits_is_refused_there_only() {
    let scene = load(&repo("scenes/cornell_box.json"));
    let deep = |integrator| RenderSettings {
        max_depth: 70_000,
        integrator,
        ..settings(8, 8, 2)
    };
    let ctx = crate::common::gpu();
    let refused = caustic::render::RenderJob::new(
        &ctx,
        &scene,
        deep(caustic::integrator::IntegratorKind::Wavefront),
    );
    let message = format!("{:#}", refused.err().expect("refused"));
    assert!(message.contains("depths below 65536"), "{message}");
    drop(ctx);
    let (_, stats) = render_checked(
        &scene,
        deep(caustic::integrator::IntegratorKind::Megakernel),
    );
    assert_eq!(stats.spp, 2);
}
