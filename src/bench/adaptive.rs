//! Adaptive sampling against uniform sampling: the time each takes to
//! reach the scene's relMSE target (`caustic bench --adaptive`).

use super::convergence::{seconds_to, warmed_up};
use super::suite::settings;
use super::{BenchOptions, SceneResult};
use crate::film::FilmSnapshot;
use crate::metrics::{REL_MSE_EPSILON, block_z_test_images, rel_mse};
use crate::output::Image;
use crate::render::{AdaptiveSettings, GpuContext, RenderSettings, RenderStats};
use crate::scene::Scene;
use anyhow::Result;
use serde::Serialize;

/// Thresholds tried per scene: the first is the target itself, each next
/// one scaled by how far the previous render's relMSE was from the target.
const ATTEMPTS: usize = 4;
/// Every pixel takes this share of the uniform render's samples before its
/// tile may stop (1/4): rare bright paths (caustics) must have had a chance
/// to show in a pixel's variance.
const MIN_SPP_SHARE: u32 = 4;

/// How a render compares with the reference beyond its relMSE: bias shows
/// as mean ratios away from 1 and blocks whose difference exceeds noise.
#[derive(Clone, Debug, Serialize)]
pub struct BiasCheck {
    /// Per channel, the image's sum over the reference's.
    pub mean_ratio: [f64; 3],
    /// 16x16 blocks: the largest |z| of the difference over the render's
    /// own standard error (the reference taken as exact), and the |z| a
    /// block may reach at an overall level of 1%.
    pub block_max_abs_z: f64,
    pub block_z_threshold: f64,
}

impl BiasCheck {
    fn of(film: &FilmSnapshot, reference: &Image) -> Self {
        let mean = film.mean();
        let (m, r) = (mean.mean_rgb(), reference.mean_rgb());
        let exact = Image::new(
            reference.width,
            reference.height,
            vec![[0.0; 3]; reference.pixels.len()],
        );
        let z = block_z_test_images(
            (&mean, &film.variance_of_mean()),
            (reference, &exact),
            16,
            0.01,
        );
        BiasCheck {
            mean_ratio: std::array::from_fn(|c| m[c] / r[c]),
            block_max_abs_z: z.max_abs_z,
            block_z_threshold: z.threshold,
        }
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct AdaptiveAttempt {
    pub noise_threshold: f32,
    pub seconds: f64,
    pub rel_mse: f64,
    pub estimated_rel_mse: f64,
    /// Pixel-samples spent over those of the uniform render.
    pub samples_share: f64,
    pub spp: u32,
    pub bias: BiasCheck,
}

#[derive(Clone, Debug, Serialize)]
pub struct AdaptiveResult {
    pub scene: String,
    pub goal: crate::render::adaptive::AdaptiveGoal,
    pub tile: u32,
    pub integrator: crate::render::IntegratorKind,
    /// The uniform render's relMSE against the reference.
    pub target_rel_mse: f64,
    /// Uniform sampling's time for its `max_spp` (the faster of two runs).
    pub uniform_seconds: f64,
    pub min_spp: u32,
    pub attempts: Vec<AdaptiveAttempt>,
    /// The fastest attempt at or under the target (NaN if none was).
    pub adaptive_seconds: f64,
    /// uniform_seconds / adaptive_seconds.
    pub speedup: f64,
    /// The same checks of the uniform render, for comparison.
    pub uniform_bias: BiasCheck,
}

/// One render as the bench times them: an untimed warm-up sample, then the
/// rest (`spp` in all) timed; the film and the render's statistics.
fn timed_render(
    ctx: &GpuContext,
    scene: &Scene,
    settings: RenderSettings,
    spp: u32,
) -> Result<(FilmSnapshot, f64, RenderStats)> {
    let (mut job, warm_up) = warmed_up(ctx, scene, settings)?;
    job.extend_to(spp);
    let stats = job.run(ctx, |_| {})?;
    Ok((
        job.snapshot(ctx)?,
        stats.elapsed.as_secs_f64() - warm_up,
        stats,
    ))
}

/// Uniform renders of `max_spp` before and after the adaptive ones (the
/// faster counts: lavapipe's speed drifts), with the integrator that reached
/// the scene's target sooner in its convergence run; the target is the
/// uniform render's own relMSE. Adaptive renders try thresholds until their
/// relMSE against `reference` reaches it.
pub(super) fn adaptive_study(
    ctx: &GpuContext,
    scene: &Scene,
    reference: &Image,
    measured: &SceneResult,
    options: &BenchOptions,
) -> Result<AdaptiveResult> {
    let integrator = measured
        .integrators
        .iter()
        .map(|r| (r.integrator, seconds_to(&r.points, measured.target_rel_mse)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .expect("two integrators")
        .0;
    let uniform_settings = settings(options, integrator, 1, 6);
    let spp = 1 + options.max_spp;
    let (uniform, first_seconds, _) = timed_render(ctx, scene, uniform_settings.clone(), spp)?;
    let target = rel_mse(&uniform.mean(), reference, REL_MSE_EPSILON);
    // The cap leaves room: adaptive sampling may spend more on the hardest
    // tiles than the uniform render's spp.
    let cap = 4 * options.max_spp;
    let min_spp = (options.max_spp / MIN_SPP_SHARE).max(2);
    let mut threshold = target as f32;
    let mut attempts = Vec::new();
    for _ in 0..ATTEMPTS {
        let s = RenderSettings {
            adaptive: Some(AdaptiveSettings {
                noise_threshold: threshold,
                min_spp,
                goal: options.adaptive_goal,
                tile: options.adaptive_tile,
            }),
            ..settings(options, integrator, 1, 5)
        };
        let (film, seconds, stats) = timed_render(ctx, scene, s, cap)?;
        let adaptive = stats.adaptive.unwrap_or_default();
        let err = rel_mse(&film.mean(), reference, REL_MSE_EPSILON);
        let uniform_samples = (options.size as f64).powi(2) * spp as f64;
        attempts.push(AdaptiveAttempt {
            noise_threshold: threshold,
            seconds,
            rel_mse: err,
            estimated_rel_mse: adaptive.estimated_rel_mse,
            samples_share: adaptive.samples_spent as f64 / uniform_samples,
            spp: stats.spp,
            bias: BiasCheck::of(&film, reference),
        });
        // Every tile at or under the threshold leaves the image under it:
        // aim higher while the error stays under the target, lower (by the
        // miss) once it goes over.
        if err <= target && err >= 0.9 * target {
            break;
        }
        threshold *= (0.95 * target / err) as f32;
    }
    let (_, second_seconds, _) = timed_render(ctx, scene, uniform_settings, spp)?;
    let uniform_seconds = first_seconds.min(second_seconds);
    let adaptive_seconds = attempts
        .iter()
        .filter(|a| a.rel_mse <= target)
        .map(|a| a.seconds)
        .fold(f64::NAN, f64::min);
    Ok(AdaptiveResult {
        scene: measured.name.clone(),
        goal: options.adaptive_goal,
        tile: options.adaptive_tile,
        integrator,
        target_rel_mse: target,
        uniform_seconds,
        min_spp,
        attempts,
        adaptive_seconds,
        speedup: uniform_seconds / adaptive_seconds,
        uniform_bias: BiasCheck::of(&uniform, reference),
    })
}
