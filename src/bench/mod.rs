//! `caustic bench`: run time against error for each scene of a suite and each
//! integrator, plus ablations of what the design claims (Russian roulette,
//! stream compaction, material sorting, the BVH). Writes `results.json`,
//! `summary.md` and SVG plots into the output folder.
//!
//! Error is relMSE against a reference: the shared Mitsuba renders where the
//! scene has one (box-downsampled to the bench resolution, which is exactly
//! what a box-filtered render at that resolution estimates), else one this
//! tool renders once at high spp with the megakernel and caches in `refs/`.

mod adaptive;
mod convergence;
mod plot;
mod report;
mod studies;
mod suite;

pub use adaptive::{AdaptiveAttempt, AdaptiveResult, BiasCheck};
pub use report::{
    Ablation, AutoCheck, BenchReport, DenoiseResult, DenoiseTiming, IntegratorResult, Point,
    RayCounts, SceneResult,
};
pub use suite::validate_assets;

use crate::denoise::Atrous;
use crate::denoise::oidn::Oidn;
use crate::render::GpuContext;
use anyhow::{Context, Result, ensure};
use convergence::measure_scene;
use std::path::PathBuf;
use studies::{Denoisers, ablation_study, auto_check, denoise_study, denoise_timing, ray_study};
use suite::{REFERENCE_SIZE, load, reference, selected};

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Suite {
    /// The small scenes, for lavapipe and CI-sized machines.
    Quick,
    /// Adds the textured model and the heavy meshes.
    Full,
}

#[derive(Clone, Debug)]
pub struct BenchOptions {
    pub out: PathBuf,
    /// Folder with the test data (scenes/, refs/, gltf/; the full suite also meshes/).
    pub assets: PathBuf,
    pub suite: Suite,
    /// Image side; 512 divided by a power of two.
    pub size: u32,
    /// The convergence curves go 1, 2, 4, ... up to this many spp.
    pub max_spp: u32,
    /// Samples of the references this tool renders itself.
    pub reference_spp: u32,
    pub ablations: bool,
    /// Compare raw, a-trous and OIDN images, and time the denoisers.
    pub denoisers: bool,
    /// Measure ray throughput by kind and BVH layout (src/render/rays.rs).
    pub rays: bool,
    /// Time whole renders of `max_spp` with `auto` against both integrators.
    pub auto: bool,
    /// Time adaptive sampling to each scene's relMSE target against uniform.
    pub adaptive: bool,
    /// What the adaptive renders' threshold bounds.
    pub adaptive_goal: crate::render::adaptive::AdaptiveGoal,
    /// The adaptive renders' tile side.
    pub adaptive_tile: u32,
    /// Only the scenes whose names contain one of these (all when empty).
    pub only: Vec<String>,
}

pub fn run(ctx: &GpuContext, options: &BenchOptions) -> Result<BenchReport> {
    ensure!(
        options.size > 0 && REFERENCE_SIZE.is_multiple_of(options.size),
        "--size must divide {REFERENCE_SIZE} (the shared references' size), got {}",
        options.size
    );
    ensure!(options.max_spp > 0, "--max-spp must be positive");
    std::fs::create_dir_all(options.out.join("refs"))
        .with_context(|| format!("cannot create {}", options.out.display()))?;
    let mut report = BenchReport {
        adapter: format!("{} ({:?})", ctx.info.name, ctx.info.backend),
        date: today(),
        version: env!("CARGO_PKG_VERSION"),
        size: options.size,
        max_spp: options.max_spp,
        scenes: Vec::new(),
        ablations: Vec::new(),
        denoising: Vec::new(),
        denoise_timing: Vec::new(),
        rays: Vec::new(),
        auto: Vec::new(),
        adaptive: Vec::new(),
        oidn: String::new(),
    };
    let atrous = Atrous::new(ctx)?;
    let mut oidn = match Oidn::load() {
        Ok(o) => {
            report.oidn = format!("{} ({} device)", o.path().display(), o.device_kind());
            Some(o)
        }
        Err(e) => {
            report.oidn = format!("{e:#}");
            None
        }
    };
    for bench_scene in selected(options) {
        tracing::info!(scene = bench_scene.name, "benchmarking");
        let scene = load(bench_scene, options)?;
        let (reference, reference_name) = reference(ctx, bench_scene, &scene, options)?;
        report.scenes.push(measure_scene(
            ctx,
            bench_scene,
            &scene,
            &reference,
            reference_name,
            options,
        )?);
        if options.adaptive {
            let measured = report.scenes.last().expect("just pushed");
            report.adaptive.push(adaptive::adaptive_study(
                ctx, &scene, &reference, measured, options,
            )?);
        }
        if options.denoisers && ["cornell_gltf", "showcase"].contains(&bench_scene.name) {
            let mut denoisers = Denoisers {
                atrous: &atrous,
                oidn: oidn.as_mut(),
            };
            report.denoising.extend(denoise_study(
                ctx,
                bench_scene.name,
                &scene,
                &reference,
                options,
                &mut denoisers,
            )?);
            if report.denoise_timing.is_empty() {
                for (width, height) in [(512, 512), (1920, 1080)] {
                    report.denoise_timing.push(denoise_timing(
                        ctx,
                        bench_scene.name,
                        &scene,
                        width,
                        height,
                        &mut denoisers,
                    )?);
                }
            }
        }
        if options.rays {
            report
                .rays
                .extend(ray_study(ctx, bench_scene.name, &scene)?);
        }
        if options.auto {
            report
                .auto
                .push(auto_check(ctx, bench_scene.name, &scene, options)?);
        }
        if options.ablations
            && let Some(study) = ablation_study(bench_scene.name)
        {
            report
                .ablations
                .extend(study(ctx, bench_scene.name, &scene, &reference, options)?);
        }
    }
    let json = serde_json::to_string_pretty(&report)?;
    std::fs::write(options.out.join("results.json"), json)?;
    std::fs::write(options.out.join("summary.md"), report::summary(&report))?;
    for scene in &report.scenes {
        plot::convergence(
            &options.out.join(format!("convergence_{}.svg", scene.name)),
            scene,
        )?;
    }
    plot::live_paths(&options.out.join("live_paths.svg"), &report.scenes)?;
    Ok(report)
}

fn today() -> String {
    std::process::Command::new("date")
        .arg("+%F")
        .output()
        .ok()
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .unwrap_or_default()
}
