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
    /// The share of the uniform render's samples that the best allocation
    /// over these tiles spends for its expected error (`best_tile_share`).
    pub best_share: f64,
}

/// The samples share that reaches the uniform render's expected relMSE
/// with the fewest samples over tiles of `tile`² pixels, knowing each
/// tile's per-sample variance (the uniform film's, relative to the
/// reference as the relMSE counts it), every tile taking `min_spp` to `cap`
/// samples: n_j = clamp(c sqrt(v_j), min_spp, cap), c by bisection. At
/// equal cost per sample, 1 / share bounds the speed-up in expectation (one
/// render's relMSE can beat it: a tile stopped before its rare bright paths
/// showed up measures lower than it would on average).
pub fn best_tile_share(
    uniform: &FilmSnapshot,
    reference: &Image,
    tile: u32,
    min_spp: u32,
    cap: u32,
) -> f64 {
    let (width, height) = (uniform.width, uniform.height);
    let (tiles_x, tiles_y) = (width.div_ceil(tile), height.div_ceil(tile));
    let variance = uniform.variance_of_mean();
    // Per tile: pixels, summed per-sample relative variance.
    let mut tiles = vec![(0.0f64, 0.0f64); (tiles_x * tiles_y) as usize];
    for (i, (var, r)) in variance.pixels.iter().zip(&reference.pixels).enumerate() {
        let (x, y) = (i as u32 % width, i as u32 / width);
        let n = uniform.sum[i][3] as f64;
        let relative: f64 = (0..3)
            .map(|c| var[c] as f64 * n / ((r[c] * r[c]) as f64 + REL_MSE_EPSILON))
            .sum::<f64>()
            / 3.0;
        let t = &mut tiles[((y / tile) * tiles_x + x / tile) as usize];
        t.0 += 1.0;
        t.1 += relative;
    }
    let spp = uniform.sum.iter().map(|s| s[3] as f64).sum::<f64>() / uniform.sum.len() as f64;
    // Tile j's error is w_j v_j / n_j with v_j its pixels' mean variance.
    let error_at = |c: f64| -> (f64, f64) {
        tiles.iter().fold((0.0, 0.0), |(error, samples), &(w, v)| {
            let v = v / w;
            let n = (c * v.sqrt()).clamp(min_spp as f64, cap as f64);
            (error + w * v / n, samples + w * n)
        })
    };
    let target: f64 = tiles.iter().map(|&(_, v)| v / spp).sum();
    let (mut low, mut high) = (1e-9f64, 1e12f64);
    for _ in 0..200 {
        let c = (low * high).sqrt();
        if error_at(c).0 > target {
            low = c;
        } else {
            high = c;
        }
    }
    error_at(high).1 / (spp * (width * height) as f64)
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
        best_share: best_tile_share(&uniform, reference, options.adaptive_tile, min_spp, cap),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A film of `width` x 8 pixels at `spp` samples of mean 1 whose left
    /// half has per-sample variance `left` and right half `right`.
    fn two_halves(width: u32, spp: u32, left: f32, right: f32) -> FilmSnapshot {
        let n = spp as f32;
        let pixel = |variance: f32| {
            let q = variance * (n - 1.0) + n;
            ([n, n, n, n], [q, q, q, 0.0])
        };
        let (sum, sum_sq) = (0..width * 8)
            .map(|i| pixel(if i % width < width / 2 { left } else { right }))
            .unzip();
        FilmSnapshot {
            width,
            height: 8,
            sum,
            sum_sq,
            aov: Vec::new(),
        }
    }

    #[test]
    fn the_best_share_follows_the_square_root_of_the_variance() {
        // Two 8x8 tiles, one 100x noisier: the shares sqrt(v) / mean sqrt(v)
        // spend (1 + 10)^2 / (2 (1 + 100)) of the uniform samples.
        // ref^2 + eps = 1: the relative variance is the variance.
        let r = (1.0 - REL_MSE_EPSILON).sqrt() as f32;
        let reference = Image::new(16, 8, vec![[r; 3]; 128]);
        let film = two_halves(16, 256, 1.0, 100.0);
        let share = best_tile_share(&film, &reference, 8, 1, 1 << 20);
        assert!((share - 121.0 / 202.0).abs() < 1e-3, "{share}");
        // Even noise saves nothing; a floor at the uniform count neither.
        let even = two_halves(16, 256, 5.0, 5.0);
        assert!((best_tile_share(&even, &reference, 8, 1, 1 << 20) - 1.0).abs() < 1e-3);
        assert!((best_tile_share(&film, &reference, 8, 256, 1 << 20) - 1.0).abs() < 1e-3);
        // One tile covering both halves sees even noise.
        assert!((best_tile_share(&film, &reference, 16, 1, 1 << 20) - 1.0).abs() < 1e-3);
        // The cap binds: the noisy tile wants 279 samples and may take 260;
        // the other makes up for it with 1 / (101/256 - 100/260) samples.
        let capped = best_tile_share(&film, &reference, 8, 1, 260);
        let quiet = 1.0 / (101.0 / 256.0 - 100.0 / 260.0);
        assert!((capped - (quiet + 260.0) / 512.0).abs() < 1e-3, "{capped}");
    }
}
