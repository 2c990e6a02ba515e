//! Convergence: one render read at 1, 2, 4, ... spp per integrator, its
//! rates, kernel times and the time to reach a relMSE target.

use super::suite::{BenchScene, settings};
use super::{BenchOptions, IntegratorResult, Point, RayCounts, SceneResult};
use crate::metrics::{REL_MSE_EPSILON, rel_mse};
use crate::output::Image;
use crate::render::{
    GpuContext, IntegratorKind, KernelTime, RenderJob, RenderSettings, RenderStats,
};
use crate::scene::Scene;
use anyhow::Result;
use std::collections::BTreeMap;

/// One render read at 1, 2, 4, ... spp.
/// A job that has rendered one untimed warm-up sample: drivers may compile
/// a pipeline at its first dispatch (lavapipe does), which is not rendering.
/// Returns the job and the time of that sample, to subtract.
pub(super) fn warmed_up(
    ctx: &GpuContext,
    scene: &Scene,
    settings: RenderSettings,
) -> Result<(RenderJob, f64)> {
    let mut job = RenderJob::new(ctx, scene, RenderSettings { spp: 1, ..settings })?;
    let stats = job.run(ctx, |_| {})?;
    Ok((job, stats.elapsed.as_secs_f64()))
}

/// One render read after 1, 2, 4, ... timed samples (plus the warm-up one,
/// which the error includes and the time does not).
pub(super) fn convergence(
    ctx: &GpuContext,
    scene: &Scene,
    settings: RenderSettings,
    reference: &Image,
    max_spp: u32,
) -> Result<(RenderJob, Vec<Point>, f64)> {
    let (mut job, warm_up) = warmed_up(ctx, scene, settings)?;
    let mut points = Vec::new();
    let mut timed = 1;
    loop {
        job.extend_to(1 + timed);
        job.run(ctx, |_| {})?;
        let stats = job.stats();
        let image = job.mean(ctx)?;
        points.push(Point {
            spp: stats.spp,
            seconds: stats.elapsed.as_secs_f64() - warm_up,
            rel_mse: rel_mse(&image, reference, REL_MSE_EPSILON),
        });
        if timed >= max_spp {
            return Ok((job, points, warm_up));
        }
        timed = (timed * 2).min(max_spp);
    }
}

pub(super) fn measure_scene(
    ctx: &GpuContext,
    bench_scene: &BenchScene,
    scene: &Scene,
    reference: &Image,
    reference_name: String,
    options: &BenchOptions,
) -> Result<SceneResult> {
    let mut integrators = Vec::new();
    let mut build = (0.0, 0, 0);
    for (i, kind) in [IntegratorKind::Megakernel, IntegratorKind::Wavefront]
        .into_iter()
        .enumerate()
    {
        let s = settings(options, kind, 1, i as u32);
        // The reference render built these pipelines; time them as a
        // fresh process would build them.
        ctx.forget_compiled_shaders();
        let (job, points, warm_up) = convergence(ctx, scene, s, reference, options.max_spp)?;
        let stats = job.stats();
        let live = job.live_paths_per_bounce(ctx)?;
        drop(job);
        let profiled_spp = (options.max_spp / 8).max(1);
        let kernel_times = kernel_times(ctx, scene, settings(options, kind, profiled_spp, 3))?;
        build = (
            stats.bvh_build_time.as_secs_f64() * 1e3,
            stats.scene_bytes,
            scene.triangle_count(),
        );
        let mut result = integrator_result(kind, &stats, warm_up, points, live, options);
        result.kernel_times = kernel_times;
        result.profiled_spp = profiled_spp;
        integrators.push(result);
    }
    let target_rel_mse = integrators
        .iter()
        .map(|r| r.points.last().map_or(f64::INFINITY, |p| p.rel_mse))
        .fold(0.0, f64::max);
    let seconds_to_target = integrators
        .iter()
        .map(|r| (r.integrator, seconds_to(&r.points, target_rel_mse)))
        .collect();
    Ok(SceneResult {
        name: bench_scene.name.to_string(),
        what: bench_scene.what.to_string(),
        triangles: build.2,
        bvh_build_ms: build.0,
        scene_bytes: build.1,
        reference: reference_name,
        integrators,
        target_rel_mse,
        seconds_to_target,
    })
}

/// Rates over the timed samples: the untimed warm-up sample (`warm_up`
/// seconds, which on lavapipe includes compiling the kernels at their first
/// dispatch) and its share of the rays are left out.
pub(super) fn integrator_result(
    integrator: IntegratorKind,
    stats: &RenderStats,
    warm_up: f64,
    points: Vec<Point>,
    live_paths_per_bounce: Option<Vec<u64>>,
    options: &BenchOptions,
) -> IntegratorResult {
    let seconds = (stats.elapsed.as_secs_f64() - warm_up).max(1e-9);
    let timed_spp = stats.spp.saturating_sub(1).max(1) as u64;
    let samples = timed_spp * options.size as u64 * options.size as u64;
    let timed = |n: u64| n * timed_spp / stats.spp.max(1) as u64;
    let (all, shadow) = (timed(stats.rays), timed(stats.shadow_rays));
    let rays = RayCounts {
        camera: samples,
        extension: (all - shadow).saturating_sub(samples),
        shadow,
    };
    let g = |n: u64| n as f64 / seconds / 1e9;
    IntegratorResult {
        integrator,
        pipeline_ms: stats.pipeline_time.as_secs_f64() * 1e3,
        points,
        seconds,
        samples_per_second: samples as f64 / seconds,
        grays_per_second: g(all),
        camera_grays_per_second: g(rays.camera),
        extension_grays_per_second: g(rays.extension),
        shadow_grays_per_second: g(rays.shadow),
        rays,
        live_paths_per_bounce: live_paths_per_bounce.map(|mut v| {
            while v.last() == Some(&0) {
                v.pop();
            }
            v
        }),
        kernel_times: None,
        profiled_spp: 0,
    }
}

/// A render with every dispatch timestamped: seconds per kernel.
pub(super) fn kernel_times(
    ctx: &GpuContext,
    scene: &Scene,
    settings: RenderSettings,
) -> Result<Option<BTreeMap<String, KernelTime>>> {
    let mut job = RenderJob::new(
        ctx,
        scene,
        RenderSettings {
            profile_kernels: true,
            ..settings
        },
    )?;
    job.run(ctx, |_| {})?;
    Ok(job.kernel_times().map(|(times, unprofiled)| {
        if unprofiled > 0 {
            tracing::warn!(
                unprofiled,
                "dispatches beyond the timestamp query set ran unprofiled"
            );
        }
        times.into_iter().map(|(k, t)| (k.to_string(), t)).collect()
    }))
}

/// Seconds at which the log-log interpolated curve first reaches `target`.
pub(super) fn seconds_to(points: &[Point], target: f64) -> f64 {
    let mut previous: Option<&Point> = None;
    for p in points {
        if p.rel_mse <= target {
            return match previous {
                Some(q) if q.rel_mse > p.rel_mse => {
                    let f = (q.rel_mse.ln() - target.ln()) / (q.rel_mse.ln() - p.rel_mse.ln());
                    (q.seconds.ln() + f * (p.seconds.ln() - q.seconds.ln())).exp()
                }
                _ => p.seconds,
            };
        }
        previous = Some(p);
    }
    f64::INFINITY
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seconds_to_interpolates_on_log_log_axes() {
        let points = [
            Point {
                spp: 1,
                seconds: 1.0,
                rel_mse: 1.0,
            },
            Point {
                spp: 4,
                seconds: 4.0,
                rel_mse: 0.25,
            },
        ];
        assert!((seconds_to(&points, 0.5) - 2.0).abs() < 1e-9);
        assert_eq!(seconds_to(&points, 1.0), 1.0);
        assert_eq!(seconds_to(&points, 0.1), f64::INFINITY);
    }
}
