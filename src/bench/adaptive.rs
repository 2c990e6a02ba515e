//! Adaptive sampling against uniform sampling: the time each takes to
//! reach the scene's relMSE target (`caustic bench --adaptive`).

use super::convergence::{seconds_to, warmed_up};
use super::suite::settings;
use super::{BenchOptions, SceneResult};
use crate::metrics::{REL_MSE_EPSILON, rel_mse};
use crate::output::Image;
use crate::render::{AdaptiveSettings, GpuContext};
use crate::scene::Scene;
use anyhow::Result;
use serde::Serialize;

/// Thresholds tried per scene: the first is the target itself, each next
/// one scaled by how far the previous render missed.
const ATTEMPTS: usize = 4;
/// Samples every pixel takes before its tile may stop.
const MIN_SPP: u32 = 8;

#[derive(Clone, Debug, Serialize)]
pub struct AdaptiveAttempt {
    pub noise_threshold: f32,
    pub seconds: f64,
    pub rel_mse: f64,
    pub estimated_rel_mse: f64,
    /// Pixel-samples spent over those of a uniform render of `max_spp`.
    pub samples_share: f64,
    pub spp: u32,
}

#[derive(Clone, Debug, Serialize)]
pub struct AdaptiveResult {
    pub scene: String,
    pub integrator: crate::render::IntegratorKind,
    pub target_rel_mse: f64,
    /// Uniform sampling's time to the target (from its convergence curve).
    pub uniform_seconds: f64,
    pub attempts: Vec<AdaptiveAttempt>,
    /// The first attempt at or under the target (NaN if none was).
    pub adaptive_seconds: f64,
    /// uniform_seconds / adaptive_seconds.
    pub speedup: f64,
}

/// Renders `scene` with thresholds until its relMSE against `reference`
/// reaches the target of `measured` (the scene's convergence result), with
/// the integrator that reached it sooner there.
pub(super) fn adaptive_study(
    ctx: &GpuContext,
    scene: &Scene,
    reference: &Image,
    measured: &SceneResult,
    options: &BenchOptions,
) -> Result<AdaptiveResult> {
    let (integrator, uniform_seconds) = measured
        .integrators
        .iter()
        .map(|r| (r.integrator, seconds_to(&r.points, measured.target_rel_mse)))
        .min_by(|a, b| a.1.total_cmp(&b.1))
        .expect("two integrators");
    let target = measured.target_rel_mse;
    // The spp cap leaves room: adaptive sampling may spend more on the
    // hardest tiles than the uniform render's max spp.
    let cap = 4 * options.max_spp;
    let mut threshold = target as f32;
    let mut attempts = Vec::new();
    for _ in 0..ATTEMPTS {
        let s = crate::render::RenderSettings {
            adaptive: Some(AdaptiveSettings {
                noise_threshold: threshold,
                min_spp: MIN_SPP,
            }),
            ..settings(options, integrator, 1, 5)
        };
        let (mut job, warm_up) = warmed_up(ctx, scene, s)?;
        job.extend_to(cap);
        let stats = job.run(ctx, |_| {})?;
        let adaptive = stats.adaptive.unwrap_or_default();
        let err = rel_mse(&job.mean(ctx)?, reference, REL_MSE_EPSILON);
        let uniform_samples = (options.size as f64).powi(2) * options.max_spp as f64;
        attempts.push(AdaptiveAttempt {
            noise_threshold: threshold,
            seconds: stats.elapsed.as_secs_f64() - warm_up,
            rel_mse: err,
            estimated_rel_mse: adaptive.estimated_rel_mse,
            samples_share: adaptive.samples_spent as f64 / uniform_samples,
            spp: stats.spp,
        });
        if err <= target {
            break;
        }
        // The estimate leaves out the reference's error and what fireflies
        // not yet sampled add: aim lower by the miss.
        threshold *= (0.9 * target / err) as f32;
    }
    let adaptive_seconds = attempts
        .iter()
        .find(|a| a.rel_mse <= target)
        .map_or(f64::NAN, |a| a.seconds);
    Ok(AdaptiveResult {
        scene: measured.name.clone(),
        integrator,
        target_rel_mse: target,
        uniform_seconds,
        attempts,
        adaptive_seconds,
        speedup: uniform_seconds / adaptive_seconds,
    })
}
