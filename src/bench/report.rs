//! What the bench writes: the results (`results.json`) and their tables
//! (`summary.md`).

use super::adaptive::AdaptiveResult;
use crate::render::rays;
use crate::render::{IntegratorKind, KernelTime};
use serde::Serialize;
use std::collections::BTreeMap;

#[derive(Clone, Debug, Serialize)]
pub struct Point {
    /// Samples in the image (the first is the untimed warm-up).
    pub spp: u32,
    pub seconds: f64,
    pub rel_mse: f64,
}

#[derive(Clone, Debug, Serialize)]
pub struct RayCounts {
    pub camera: u64,
    /// Closest-hit rays after the camera's (bounces).
    pub extension: u64,
    pub shadow: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct IntegratorResult {
    pub integrator: IntegratorKind,
    /// Pipeline creation of the job, without caustic's pipeline cache (the
    /// driver's own shader cache stays as it is).
    pub pipeline_ms: f64,
    pub points: Vec<Point>,
    /// Seconds, samples and rays of the timed samples (the warm-up sample
    /// left out, as in `points`).
    pub seconds: f64,
    pub samples_per_second: f64,
    pub rays: RayCounts,
    pub grays_per_second: f64,
    pub camera_grays_per_second: f64,
    pub extension_grays_per_second: f64,
    pub shadow_grays_per_second: f64,
    /// Wavefront only: paths extended at bounce 0, 1, ...
    pub live_paths_per_bounce: Option<Vec<u64>>,
    /// GPU time per kernel from timestamp queries over a separate profiled
    /// render of `profiled_spp` (None without timestamp support).
    pub kernel_times: Option<BTreeMap<String, KernelTime>>,
    pub profiled_spp: u32,
}

#[derive(Clone, Debug, Serialize)]
pub struct SceneResult {
    pub name: String,
    pub what: String,
    pub triangles: usize,
    pub bvh_build_ms: f64,
    pub scene_bytes: u64,
    pub reference: String,
    pub integrators: Vec<IntegratorResult>,
    /// The relMSE every integrator reached, and the seconds each needed for it.
    pub target_rel_mse: f64,
    pub seconds_to_target: Vec<(IntegratorKind, f64)>,
}

#[derive(Clone, Debug, Serialize)]
pub struct Ablation {
    pub scene: String,
    pub variant: String,
    /// Samples timed; the error is of the image with the warm-up sample too.
    pub spp: u32,
    pub seconds: f64,
    pub rel_mse: f64,
    /// relMSE scaled to the baseline's time (relMSE x time is constant for an
    /// unbiased estimator): lower is better at equal time.
    pub rel_mse_at_baseline_time: f64,
    pub speedup: f64,
    /// Bytes of the scene's GPU buffers under this variant.
    pub scene_bytes: u64,
}

#[derive(Clone, Debug, Serialize)]
pub struct BenchReport {
    pub adapter: String,
    pub date: String,
    pub version: &'static str,
    pub size: u32,
    pub max_spp: u32,
    pub scenes: Vec<SceneResult>,
    pub ablations: Vec<Ablation>,
    pub denoising: Vec<DenoiseResult>,
    pub denoise_timing: Vec<DenoiseTiming>,
    pub rays: Vec<rays::RayThroughput>,
    pub auto: Vec<AutoCheck>,
    /// Adaptive against uniform sampling to the same relMSE (`--adaptive`).
    pub adaptive: Vec<AdaptiveResult>,
    /// OIDN's library and device, or why it is unavailable.
    pub oidn: String,
}

/// Whole renders of `spp` as the CLI runs them (fresh jobs, first passes
/// included), `AUTO_CHECK_RUNS` of each integrator, interleaved, after one
/// unrecorded round (a first round on the H100 once ran slower for every
/// integrator by more than the 5% it checks; docs/benchmarks.md). `*_seconds`
/// are the render passes; `*_pipeline_seconds` the pipeline creation of
/// the same job (`auto` builds the wavefront too when it runs a trial).
#[derive(Clone, Debug, Serialize)]
pub struct AutoCheck {
    pub scene: String,
    pub spp: u32,
    pub megakernel_seconds: Vec<f64>,
    pub wavefront_seconds: Vec<f64>,
    pub auto_seconds: Vec<f64>,
    pub megakernel_pipeline_seconds: Vec<f64>,
    pub wavefront_pipeline_seconds: Vec<f64>,
    pub auto_pipeline_seconds: Vec<f64>,
    /// The integrator `auto`'s trial chose in each run; null where the job
    /// ended without a trial (the megakernel rendered it, but for a
    /// wavefront warm-up pass if the trial started too late to finish).
    pub auto_chose: Vec<Option<IntegratorKind>>,
    /// `auto`'s mean time over the faster integrator's, minus one: render
    /// passes only.
    pub auto_vs_best: f64,
    /// The same with each job's pipeline creation added.
    pub auto_vs_best_with_pipelines: f64,
}

/// relMSE of one render before and after each denoiser.
#[derive(Clone, Debug, Serialize)]
pub struct DenoiseResult {
    pub scene: String,
    pub spp: u32,
    pub raw: f64,
    pub atrous: f64,
    /// OIDN balanced; None without the library.
    pub oidn: Option<f64>,
}

/// Milliseconds per denoiser call (median of three) at one image size.
#[derive(Clone, Debug, Serialize)]
pub struct DenoiseTiming {
    /// The scene rendered (4 spp) for the denoisers' input.
    pub scene: String,
    pub width: u32,
    pub height: u32,
    /// Upload, five levels and readback on the bench's adapter.
    pub atrous_ms: f64,
    /// fast, balanced, high (the three RT filters of one call each).
    pub oidn_ms: Option<[f64; 3]>,
}

/// A Markdown table, row by row.
struct Table {
    header: &'static [&'static str],
    rows: Vec<Vec<String>>,
}

impl Table {
    fn new(header: &'static [&'static str]) -> Self {
        Table {
            header,
            rows: Vec::new(),
        }
    }

    fn row(&mut self, cells: Vec<String>) {
        debug_assert_eq!(cells.len(), self.header.len());
        self.rows.push(cells);
    }

    fn write(&self, md: &mut String) {
        let line = |cells: &[&str]| format!("| {} |\n", cells.join(" | "));
        md.push_str(&line(self.header));
        md.push_str(&line(&vec!["---"; self.header.len()]));
        for row in &self.rows {
            let cells: Vec<&str> = row.iter().map(String::as_str).collect();
            md.push_str(&line(&cells));
        }
    }
}

fn mib(bytes: u64) -> String {
    format!("{:.1}", bytes as f64 / (1 << 20) as f64)
}

/// `summary.md`: the report's tables.
pub(super) fn summary(report: &BenchReport) -> String {
    let mut md = format!(
        "# caustic bench: {} ({}², up to {} spp, {}, v{})\n\n",
        report.adapter, report.size, report.max_spp, report.date, report.version
    );
    convergence_table(report).write(&mut md);
    if !report.ablations.is_empty() {
        md.push('\n');
        ablation_table(report).write(&mut md);
    }
    if !report.auto.is_empty() {
        md.push_str(
            "\nWhole renders (render passes of each run, then the mean pipeline \
             creation; `auto`'s choice per run; auto vs best by means, passes \
             and passes + pipelines):\n\n",
        );
        auto_table(report).write(&mut md);
    }
    if !report.denoising.is_empty() {
        md.push_str(&format!("\nDenoisers (OIDN: {}):\n\n", report.oidn));
        denoiser_tables(report, &mut md);
    }
    if !report.adaptive.is_empty() {
        let goal = match report.adaptive[0].goal {
            crate::render::adaptive::AdaptiveGoal::Tiles => "every tile's",
            crate::render::adaptive::AdaptiveGoal::Image => "the image's",
        };
        let tile = report.adaptive[0].tile;
        md.push_str(&format!(
            "\nAdaptive sampling (tiles of {tile}x{tile} pixels; the threshold bounds {goal} \
             estimated relMSE) to the \
             relMSE of a uniform render of max spp (the faster of two uniform runs \
             interleaved with the adaptive ones; seconds of the fastest threshold that \
             reached it). The best share is what an allocation over these tiles that knew \
             each tile's variance (the uniform render's) would spend for the uniform \
             render's expected relMSE, from min spp to 4x max spp a tile (one render's \
             measured relMSE can beat it where rare paths are missed):\n\n",
        ));
        adaptive_table(report).write(&mut md);
    }
    if !report.rays.is_empty() {
        md.push_str(
            "\nRay throughput (Mrays/s; diffuse and occlusion rays leave the primary hits):\n\n",
        );
        ray_table(report).write(&mut md);
    }
    for s in &report.scenes {
        for r in &s.integrators {
            if let Some(times) = &r.kernel_times {
                let total: f64 = times.values().map(|t| t.seconds).sum();
                let parts: Vec<String> = times
                    .iter()
                    .map(|(k, t)| {
                        let ms = t.seconds * 1e3;
                        format!("{k} {ms:.1} ms ({:.0}%)", 100.0 * t.seconds / total)
                    })
                    .collect();
                md.push_str(&format!(
                    "\nKernel times, {} {:?} ({} spp): {}\n",
                    s.name,
                    r.integrator,
                    r.profiled_spp,
                    parts.join(", ")
                ));
            }
        }
    }
    for s in &report.scenes {
        if let Some(live) = s
            .integrators
            .iter()
            .find_map(|r| r.live_paths_per_bounce.as_ref())
        {
            md.push_str(&format!("\nLive paths per bounce, {}: {live:?}\n", s.name));
        }
    }
    md
}

fn convergence_table(report: &BenchReport) -> Table {
    let mut table = Table::new(&[
        "scene",
        "triangles",
        "scene MiB",
        "BVH ms",
        "integrator",
        "pipeline ms",
        "samples/s",
        "Mrays/s (all / camera / bounce / shadow)",
        "relMSE @ max spp",
        "s to relMSE target",
    ]);
    for s in &report.scenes {
        for (r, (_, t)) in s.integrators.iter().zip(&s.seconds_to_target) {
            let mrays = [
                r.grays_per_second,
                r.camera_grays_per_second,
                r.extension_grays_per_second,
                r.shadow_grays_per_second,
            ]
            .map(|g| format!("{:.1}", g * 1e3));
            table.row(vec![
                s.name.clone(),
                s.triangles.to_string(),
                mib(s.scene_bytes),
                format!("{:.1}", s.bvh_build_ms),
                format!("{:?}", r.integrator),
                format!("{:.0}", r.pipeline_ms),
                format!("{:.3e}", r.samples_per_second),
                mrays.join(" / "),
                format!("{:.3e}", r.points.last().map_or(f64::NAN, |p| p.rel_mse)),
                format!("{t:.3} (target {:.2e})", s.target_rel_mse),
            ]);
        }
    }
    table
}

fn ablation_table(report: &BenchReport) -> Table {
    let mut table = Table::new(&[
        "scene",
        "variant",
        "spp",
        "seconds",
        "speed-up",
        "relMSE",
        "relMSE at the baseline's time",
        "scene MiB",
    ]);
    for a in &report.ablations {
        table.row(vec![
            a.scene.clone(),
            a.variant.clone(),
            a.spp.to_string(),
            format!("{:.3}", a.seconds),
            format!("{:.2}x", a.speedup),
            format!("{:.3e}", a.rel_mse),
            format!("{:.3e}", a.rel_mse_at_baseline_time),
            mib(a.scene_bytes),
        ]);
    }
    table
}

fn auto_table(report: &BenchReport) -> Table {
    let mut table = Table::new(&[
        "scene",
        "spp",
        "megakernel s",
        "wavefront s",
        "auto s",
        "pipelines ms (m / w / auto)",
        "auto chose",
        "auto vs best",
        "with pipelines",
    ]);
    let runs = |v: &[f64]| {
        v.iter()
            .map(|t| format!("{t:.3}"))
            .collect::<Vec<_>>()
            .join(" / ")
    };
    let mean_ms = |v: &[f64]| 1e3 * v.iter().sum::<f64>() / v.len() as f64;
    for a in &report.auto {
        let chose: Vec<String> = a
            .auto_chose
            .iter()
            .map(|k| k.map_or("no trial".to_string(), |k| format!("{k:?}")))
            .collect();
        table.row(vec![
            a.scene.clone(),
            a.spp.to_string(),
            runs(&a.megakernel_seconds),
            runs(&a.wavefront_seconds),
            runs(&a.auto_seconds),
            format!(
                "{:.1} / {:.1} / {:.1}",
                mean_ms(&a.megakernel_pipeline_seconds),
                mean_ms(&a.wavefront_pipeline_seconds),
                mean_ms(&a.auto_pipeline_seconds)
            ),
            chose.join(" / "),
            format!("{:+.1}%", a.auto_vs_best * 100.0),
            format!("{:+.1}%", a.auto_vs_best_with_pipelines * 100.0),
        ]);
    }
    table
}

fn denoiser_tables(report: &BenchReport, md: &mut String) {
    let mut quality = Table::new(&["scene", "spp", "raw relMSE", "a-trous", "OIDN balanced"]);
    for d in &report.denoising {
        quality.row(vec![
            d.scene.clone(),
            d.spp.to_string(),
            format!("{:.3e}", d.raw),
            format!("{:.3e}", d.atrous),
            d.oidn.map_or("–".to_string(), |e| format!("{e:.3e}")),
        ]);
    }
    quality.write(md);
    md.push('\n');
    let mut timing = Table::new(&["size", "a-trous ms", "OIDN fast / balanced / high ms"]);
    for t in &report.denoise_timing {
        timing.row(vec![
            format!("{}x{}", t.width, t.height),
            format!("{:.1}", t.atrous_ms),
            t.oidn_ms.map_or("–".to_string(), |m| {
                format!("{:.0} / {:.0} / {:.0}", m[0], m[1], m[2])
            }),
        ]);
    }
    timing.write(md);
}

fn adaptive_table(report: &BenchReport) -> Table {
    let mut table = Table::new(&[
        "scene",
        "integrator",
        "target relMSE",
        "min spp",
        "uniform s",
        "adaptive s",
        "speed-up",
        "best share (its speed-up)",
        "thresholds tried: relMSE (estimate), samples share, mean ratio G, block max z",
        "uniform: mean ratio G, block max z (limit)",
    ]);
    for a in &report.adaptive {
        let tried: Vec<String> = a
            .attempts
            .iter()
            .map(|t| {
                format!(
                    "{:.2e}: {:.2e} ({:.2e}), {:.2}, {:.4}, {:.1}",
                    t.noise_threshold,
                    t.rel_mse,
                    t.estimated_rel_mse,
                    t.samples_share,
                    t.bias.mean_ratio[1],
                    t.bias.block_max_abs_z
                )
            })
            .collect();
        table.row(vec![
            a.scene.clone(),
            format!("{:?}", a.integrator),
            format!("{:.2e}", a.target_rel_mse),
            a.min_spp.to_string(),
            format!("{:.3}", a.uniform_seconds),
            format!("{:.3}", a.adaptive_seconds),
            format!("{:.2}x", a.speedup),
            format!("{:.2} ({:.2}x)", a.best_share, 1.0 / a.best_share),
            tried.join("; "),
            format!(
                "{:.4}, {:.1} ({:.1})",
                a.uniform_bias.mean_ratio[1],
                a.uniform_bias.block_max_abs_z,
                a.uniform_bias.block_z_threshold
            ),
        ]);
    }
    table
}

fn ray_table(report: &BenchReport) -> Table {
    let mut table = Table::new(&[
        "scene",
        "triangles",
        "BVH",
        "BVH build ms",
        "size",
        "primary hits",
        "primary",
        "diffuse",
        "occlusion",
        "full batch",
        "diffuse, full batch",
        "occlusion, full batch",
    ]);
    for r in &report.rays {
        table.row(vec![
            r.scene.clone(),
            r.triangles.to_string(),
            r.bvh.to_string(),
            format!("{:.0}", r.bvh_build_ms),
            format!("{}x{}", r.width, r.height),
            r.primary_hits.to_string(),
            format!("{:.1}", r.primary_grays_per_second * 1e3),
            format!("{:.1}", r.diffuse_grays_per_second * 1e3),
            format!("{:.1}", r.occlusion_grays_per_second * 1e3),
            r.batch_rays.to_string(),
            format!("{:.1}", r.diffuse_batch_grays_per_second * 1e3),
            format!("{:.1}", r.occlusion_batch_grays_per_second * 1e3),
        ]);
    }
    table
}
