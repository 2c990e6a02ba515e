//! `caustic bench`: run time against error for each scene of a suite and each
//! integrator, plus ablations of what the design claims (Russian roulette,
//! stream compaction, material sorting, the BVH). Writes `results.json`,
//! `summary.md` and SVG plots into the output folder.
//!
//! Error is relMSE against a reference: the shared Mitsuba renders where the
//! scene has one (box-downsampled to the bench resolution, which is exactly
//! what a box-filtered render at that resolution estimates), else one this
//! tool renders once at high spp with the megakernel and caches in `refs/`.

mod plot;
pub mod rays;

use crate::denoise::oidn::{Oidn, Quality};
use crate::denoise::{Atrous, AtrousSettings};
use crate::gpu::GpuContext;
use crate::gpu::profiler::KernelTime;
use crate::integrator::{IntegratorKind, KernelTuning, WavefrontOptions};
use crate::metrics::{REL_MSE_EPSILON, rel_mse};
use crate::output::Image;
use crate::render::{RenderJob, RenderSettings, RenderStats};
use crate::scene::{self, Scene};
use anyhow::{Context, Result, bail, ensure};
use serde::Serialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

const MATERIALS_SCENE: &str = include_str!("../../scenes/materials.json");
/// Resolution of the shared references.
const REFERENCE_SIZE: u32 = 512;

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
    /// Folder with the shared test data (scenes/, refs/, gltf/, meshes/).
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
    /// Measure ray throughput by kind and BVH layout (src/bench/rays.rs).
    pub rays: bool,
    /// Time whole renders of `max_spp` with `auto` against both integrators.
    pub auto: bool,
    /// Only the scenes whose names contain one of these (all when empty).
    pub only: Vec<String>,
}

/// Where a bench scene comes from.
enum Source {
    Embedded(&'static str),
    /// A file under the assets folder.
    Asset(&'static str),
    /// A native scene written into the output folder beside copies of the
    /// asset files it names: (path under the assets folder, file name).
    Generated {
        json: fn() -> serde_json::Value,
        files: &'static [(&'static str, &'static str)],
    },
}

/// scenes/cornell_box.json's five walls and light, and `extra` shapes.
fn cornell_with(extra: serde_json::Value) -> serde_json::Value {
    let mut json: serde_json::Value =
        serde_json::from_str(scene::DEFAULT_SCENE).expect("the embedded default scene is JSON");
    let shapes = json["shapes"].as_array_mut().expect("default scene shapes");
    shapes.truncate(6);
    shapes.extend(extra.as_array().expect("a list of shapes").iter().cloned());
    json
}

fn bunny_box() -> serde_json::Value {
    cornell_with(serde_json::json!([{
        "type": "mesh", "file": "stanford-bunny.obj", "material": "white",
        "transform": { "translate": [0.17, -0.33, 0], "scale": [10, 10, 10] }
    }]))
}

/// Textures, GGX and glass in a closed box: the scene of the wavefront's
/// claim (several complex materials, long paths).
fn showcase() -> serde_json::Value {
    let mut json = cornell_with(serde_json::json!([
        { "type": "gltf", "file": "avocado/Avocado.gltf",
          "transform": { "translate": [-0.4, 0, -0.2], "rotate": [0, 30, 0], "scale": [12, 12, 12] } },
        { "type": "sphere", "center": [0.45, 0.3, 0.35], "radius": 0.3, "material": "glass" },
        { "type": "sphere", "center": [0.4, 0.95, -0.45], "radius": 0.25, "material": "gold" },
        { "type": "cube", "material": "plastic",
          "transform": { "translate": [-0.45, 1.3, -0.6], "rotate": [20, 30, 0], "scale": [0.3, 0.3, 0.3] } }
    ]));
    let materials = json["materials"].as_object_mut().expect("materials");
    materials.insert(
        "gold".into(),
        serde_json::json!({ "type": "pbr", "base_color": [1.0, 0.78, 0.34], "metallic": 1, "roughness": 0.3 }),
    );
    materials.insert(
        "plastic".into(),
        serde_json::json!({ "type": "pbr", "base_color": [0.1, 0.25, 0.8], "roughness": 0.45 }),
    );
    // A rough, slightly glossy floor: most bounces shade the glTF BRDF.
    materials.insert(
        "floor".into(),
        serde_json::json!({ "type": "pbr", "base_color": [0.73, 0.73, 0.73], "roughness": 0.6 }),
    );
    json["shapes"][0]["material"] = "floor".into();
    json
}

/// Spheres of four materials on a GGX ground under the studio HDRI: every
/// shade kernel, and the environment's importance sampling.
fn hdri_spheres() -> serde_json::Value {
    serde_json::json!({
        "camera": { "position": [0, 1.2, 4.2], "look_at": [0, 0.5, 0], "vfov": 40 },
        "environment": { "type": "map", "file": "studio.hdr", "rotation": 40 },
        "materials": {
            "ground": { "type": "pbr", "base_color": [0.5, 0.5, 0.5], "roughness": 0.5 },
            "gold": { "type": "pbr", "base_color": [1.0, 0.78, 0.34], "metallic": 1, "roughness": 0.2 },
            "glass": { "type": "dielectric", "ior": 1.5 },
            "clay": { "type": "diffuse", "albedo": [0.8, 0.4, 0.3] },
            "chrome": { "type": "mirror", "tint": [0.9, 0.9, 0.9] }
        },
        "shapes": [
            { "type": "quad", "corner": [-5, 0, 5], "edge_u": [10, 0, 0], "edge_v": [0, 0, -10], "material": "ground" },
            { "type": "sphere", "center": [-1.5, 0.5, 0], "radius": 0.5, "material": "gold" },
            { "type": "sphere", "center": [-0.5, 0.5, 0.3], "radius": 0.5, "material": "glass" },
            { "type": "sphere", "center": [0.5, 0.5, 0], "radius": 0.5, "material": "clay" },
            { "type": "sphere", "center": [1.5, 0.5, 0.3], "radius": 0.5, "material": "chrome" }
        ]
    })
}

struct BenchScene {
    name: &'static str,
    what: &'static str,
    source: Source,
    /// Name of the shared reference (refs/NAME.exr), if any.
    shared_reference: Option<&'static str>,
    full_only: bool,
}

const SCENES: &[BenchScene] = &[
    BenchScene {
        name: "cornell_lambert",
        what: "Cornell box, Lambertian (glTF)",
        source: Source::Asset("scenes/cornell_lambert.glb"),
        shared_reference: Some("cornell_lambert"),
        full_only: false,
    },
    BenchScene {
        name: "cornell_gltf",
        what: "Cornell box, glTF metallic-roughness BRDF",
        source: Source::Asset("scenes/cornell.glb"),
        shared_reference: Some("cornell"),
        full_only: false,
    },
    BenchScene {
        name: "cornell_glass",
        what: "Cornell box with glass and mirror spheres (the default scene)",
        source: Source::Embedded(scene::DEFAULT_SCENE),
        shared_reference: None,
        full_only: false,
    },
    BenchScene {
        name: "materials",
        what: "Cornell box with GGX metals and plastic, glass, mirror, diffuse",
        source: Source::Embedded(MATERIALS_SCENE),
        shared_reference: None,
        full_only: false,
    },
    BenchScene {
        name: "avocado",
        what: "Avocado (glTF, base colour / metal-rough / normal textures)",
        source: Source::Asset("gltf/Avocado/glTF/Avocado.gltf"),
        shared_reference: None,
        full_only: true,
    },
    BenchScene {
        name: "showcase",
        what: "Cornell box with the textured Avocado, glass, GGX gold and plastic, a GGX floor",
        source: Source::Generated {
            json: showcase,
            files: &[
                ("gltf/Avocado/glTF/Avocado.gltf", "avocado/Avocado.gltf"),
                ("gltf/Avocado/glTF/Avocado.bin", "avocado/Avocado.bin"),
                (
                    "gltf/Avocado/glTF/Avocado_baseColor.png",
                    "avocado/Avocado_baseColor.png",
                ),
                (
                    "gltf/Avocado/glTF/Avocado_normal.png",
                    "avocado/Avocado_normal.png",
                ),
                (
                    "gltf/Avocado/glTF/Avocado_roughnessMetallic.png",
                    "avocado/Avocado_roughnessMetallic.png",
                ),
            ],
        },
        shared_reference: None,
        full_only: false,
    },
    BenchScene {
        name: "hdri_spheres",
        what: "GGX gold, glass, diffuse and chrome spheres under the studio HDRI",
        source: Source::Generated {
            json: hdri_spheres,
            files: &[("hdri/studio_small_03_1k.hdr", "studio.hdr")],
        },
        shared_reference: None,
        full_only: true,
    },
    BenchScene {
        name: "bunny",
        what: "Stanford bunny (69k triangles) in the Cornell box",
        source: Source::Generated {
            json: bunny_box,
            files: &[("meshes/stanford-bunny.obj", "stanford-bunny.obj")],
        },
        shared_reference: None,
        full_only: true,
    },
    BenchScene {
        name: "metal_rough_spheres",
        what: "MetalRoughSpheresNoTextures (1.04M triangles, GGX)",
        source: Source::Asset("gltf/MetalRoughSpheresNoTextures/MetalRoughSpheresNoTextures.glb"),
        shared_reference: None,
        full_only: true,
    },
];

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
    /// OIDN's library and device, or why it is unavailable.
    pub oidn: String,
}

/// Whole renders of `spp` as the CLI runs them (fresh jobs, first passes
/// included), `AUTO_CHECK_RUNS` of each integrator, interleaved, after one
/// unrecorded round (on the H100 Avocado's first round once ran 20-30%
/// slower for every integrator, more than the 5% it checks). `*_seconds`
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

const AUTO_CHECK_RUNS: u32 = 2;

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
    std::fs::write(options.out.join("summary.md"), summary(&report))?;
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

fn load(bench_scene: &BenchScene, options: &BenchOptions) -> Result<Scene> {
    let scene = match &bench_scene.source {
        Source::Embedded(text) => scene::load_scene_from_str(text, Path::new("."))?.0,
        Source::Asset(path) => scene::load_scene(&options.assets.join(path))?.0,
        Source::Generated { json, files } => {
            let dir = options.out.join("scenes").join(bench_scene.name);
            for (from, to) in *files {
                let (from, to) = (options.assets.join(from), dir.join(to));
                std::fs::create_dir_all(to.parent().unwrap_or(&dir))?;
                std::fs::copy(&from, &to)
                    .with_context(|| format!("cannot copy {}", from.display()))?;
            }
            let path = dir.join("scene.json");
            std::fs::write(&path, serde_json::to_string_pretty(&json())?)?;
            scene::load_scene(&path)?.0
        }
    };
    Ok(scene)
}

fn settings(
    options: &BenchOptions,
    integrator: IntegratorKind,
    spp: u32,
    seed: u32,
) -> RenderSettings {
    RenderSettings {
        width: options.size,
        height: options.size,
        spp,
        seed,
        integrator,
        ..RenderSettings::default()
    }
}

/// The shared reference downsampled to the bench size, or our own, cached.
fn reference(
    ctx: &GpuContext,
    bench_scene: &BenchScene,
    scene: &Scene,
    options: &BenchOptions,
) -> Result<(Image, String)> {
    if let Some(name) = bench_scene.shared_reference {
        let path = options.assets.join(format!("refs/{name}.exr"));
        let image = Image::read_exr(&path)?;
        ensure!(
            image.width == REFERENCE_SIZE && image.height == REFERENCE_SIZE,
            "{} is not {REFERENCE_SIZE}x{REFERENCE_SIZE}",
            path.display()
        );
        return Ok((
            image.box_downsample(REFERENCE_SIZE / options.size),
            format!("{} (Mitsuba 3)", path.display()),
        ));
    }
    let path = options.out.join(format!(
        "refs/{}_{}px_{}spp.exr",
        bench_scene.name, options.size, options.reference_spp
    ));
    if !path.exists() {
        tracing::info!(
            scene = bench_scene.name,
            spp = options.reference_spp,
            "rendering the reference"
        );
        let s = settings(
            options,
            IntegratorKind::Megakernel,
            options.reference_spp,
            0x5eed,
        );
        let mut job = RenderJob::new(ctx, scene, s)?;
        job.run(ctx, |_| {})?;
        job.mean(ctx)?.write_exr(&path)?;
    }
    Ok((
        Image::read_exr(&path)?,
        format!("{} (caustic megakernel)", path.display()),
    ))
}

/// One render read at 1, 2, 4, ... spp.
/// A job that has rendered one untimed warm-up sample: drivers may compile
/// a pipeline at its first dispatch (lavapipe does), which is not rendering.
/// Returns the job and the time of that sample, to subtract.
fn warmed_up(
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
fn convergence(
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

/// Empties the device's pipeline cache and the idle shader composers, so
/// the next job composes and compiles its kernels as a fresh process does.
fn forget_compiled_shaders(ctx: &GpuContext) {
    ctx.pipelines.clear();
    crate::gpu::shaders::forget_composers();
}

fn measure_scene(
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
        forget_compiled_shaders(ctx);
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
fn integrator_result(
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
fn kernel_times(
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
fn seconds_to(points: &[Point], target: f64) -> f64 {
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

/// Renders `variants` of one scene at one spp and compares each with the first.
fn ablate(
    ctx: &GpuContext,
    scene_name: &str,
    scene: &Scene,
    reference: &Image,
    spp: u32,
    variants: Vec<(impl AsRef<str>, RenderSettings)>,
) -> Result<Vec<Ablation>> {
    let mut results: Vec<Ablation> = Vec::new();
    for (name, s) in variants {
        let (mut job, warm_up) = warmed_up(ctx, scene, s)?;
        job.extend_to(1 + spp);
        let stats = job.run(ctx, |_| {})?;
        let seconds = stats.elapsed.as_secs_f64() - warm_up;
        let err = rel_mse(&job.mean(ctx)?, reference, REL_MSE_EPSILON);
        let base_seconds = results.first().map_or(seconds, |b| b.seconds);
        results.push(Ablation {
            scene: scene_name.to_string(),
            variant: name.as_ref().to_string(),
            spp,
            seconds,
            rel_mse: err,
            rel_mse_at_baseline_time: err * seconds / base_seconds,
            speedup: base_seconds / seconds,
            scene_bytes: stats.scene_bytes,
        });
    }
    Ok(results)
}

type AblationStudy = fn(&GpuContext, &str, &Scene, &Image, &BenchOptions) -> Result<Vec<Ablation>>;

/// The ablation study a scene hosts: scheduling switches where several
/// material classes meet, workgroup sizes on the complex scene, the BVH on
/// the smallest one, instancing where 98 spheres share one mesh, texture
/// sampling on the textured model.
fn ablation_study(scene: &str) -> Option<AblationStudy> {
    match scene {
        "materials" => Some(scheduling_ablations),
        "showcase" => Some(tuning_sweep),
        "cornell_lambert" => Some(traversal_ablation),
        "metal_rough_spheres" => Some(instancing_ablation),
        "avocado" => Some(texture_ablation),
        _ => None,
    }
}

/// What texture sampling costs: the textured Avocado against the same
/// model with its textures removed (factors only). A different image, so
/// only the speed compares.
fn texture_ablation(
    ctx: &GpuContext,
    name: &str,
    scene: &Scene,
    reference: &Image,
    options: &BenchOptions,
) -> Result<Vec<Ablation>> {
    let spp = (options.max_spp / 4).max(1);
    let s = settings(options, IntegratorKind::Megakernel, spp, 13);
    let mut results = ablate(
        ctx,
        name,
        scene,
        reference,
        spp,
        vec![("megakernel, textured", s.clone())],
    )?;
    let mut untextured = scene.clone();
    for m in &mut untextured.materials {
        m.emission_texture = None;
        m.coverage.texture = None;
        if let crate::scene::Bsdf::GltfPbr(p) = &mut m.bsdf {
            p.base_color_texture = None;
            p.metallic_roughness_texture = None;
            p.normal_texture = None;
        }
    }
    untextured.textures.clear();
    let base_seconds = results[0].seconds;
    for mut a in ablate(
        ctx,
        name,
        &untextured,
        reference,
        spp,
        vec![("megakernel, textures removed (speed only)", s)],
    )? {
        a.speedup = base_seconds / a.seconds;
        a.rel_mse_at_baseline_time = a.rel_mse * a.seconds / base_seconds;
        results.push(a);
    }
    Ok(results)
}

fn instancing_ablation(
    ctx: &GpuContext,
    name: &str,
    scene: &Scene,
    reference: &Image,
    options: &BenchOptions,
) -> Result<Vec<Ablation>> {
    let spp = (options.max_spp / 4).max(1);
    let instanced = settings(options, IntegratorKind::Megakernel, spp, 11);
    let flattened = RenderSettings {
        instancing: crate::gpu::layout::Instancing::Never,
        ..instanced.clone()
    };
    ablate(
        ctx,
        name,
        scene,
        reference,
        spp,
        vec![
            ("megakernel, two-level BVH (instances)", instanced),
            ("megakernel, flattened copies", flattened),
        ],
    )
}

fn scheduling_ablations(
    ctx: &GpuContext,
    name: &str,
    scene: &Scene,
    reference: &Image,
    options: &BenchOptions,
) -> Result<Vec<Ablation>> {
    let spp = (options.max_spp / 4).max(1);
    let wave = settings(options, IntegratorKind::Wavefront, spp, 7);
    let mega = settings(options, IntegratorKind::Megakernel, spp, 7);
    let rr_off = |s: &RenderSettings| RenderSettings {
        rr_start: u32::MAX,
        ..s.clone()
    };
    let options_with = |w: WavefrontOptions| RenderSettings {
        wavefront: w,
        ..wave.clone()
    };
    let d = WavefrontOptions::default();
    let mut all = ablate(
        ctx,
        name,
        scene,
        reference,
        spp,
        vec![
            ("wavefront", wave.clone()),
            (
                "wavefront, no compaction",
                options_with(WavefrontOptions {
                    compaction: false,
                    ..d
                }),
            ),
            (
                "wavefront, no material sorting",
                options_with(WavefrontOptions {
                    material_sorting: false,
                    ..d
                }),
            ),
            (
                "wavefront, no megakernel tail",
                options_with(WavefrontOptions {
                    tail_bounce: None,
                    ..d
                }),
            ),
            ("wavefront, no Russian roulette", rr_off(&wave)),
        ],
    )?;
    all.extend(ablate(
        ctx,
        name,
        scene,
        reference,
        spp,
        vec![
            ("megakernel", mega.clone()),
            ("megakernel, no Russian roulette", rr_off(&mega)),
        ],
    )?);
    Ok(all)
}

/// Workgroup shapes of both integrators, each against its default.
fn tuning_sweep(
    ctx: &GpuContext,
    name: &str,
    scene: &Scene,
    reference: &Image,
    options: &BenchOptions,
) -> Result<Vec<Ablation>> {
    let spp = (options.max_spp / 4).max(1);
    let tuned = |kind, tuning: KernelTuning| RenderSettings {
        tuning,
        ..settings(options, kind, spp, 5)
    };
    let d = KernelTuning::default();
    let tiles = [[8, 8], [16, 8], [8, 16], [16, 16], [32, 4], [32, 8]];
    let variants: Vec<(String, RenderSettings)> = tiles
        .iter()
        .map(|&tile| {
            let t = KernelTuning {
                megakernel_tile: tile,
                ..d
            };
            (
                format!("megakernel, tile {}x{}", tile[0], tile[1]),
                tuned(IntegratorKind::Megakernel, t),
            )
        })
        .collect();
    let mut all = ablate(ctx, name, scene, reference, spp, variants)?;
    let groups = [64, 32, 128, 256];
    let variants = groups
        .iter()
        .map(|&group| {
            let t = KernelTuning {
                wavefront_group: group,
                ..d
            };
            (
                format!("wavefront, workgroup {group}"),
                tuned(IntegratorKind::Wavefront, t),
            )
        })
        .collect();
    all.extend(ablate(ctx, name, scene, reference, spp, variants)?);
    Ok(all)
}

struct Denoisers<'a> {
    atrous: &'a Atrous,
    oidn: Option<&'a mut Oidn>,
}

/// Raw, a-trous and OIDN (balanced) relMSE at 4, 16 and 64 spp.
fn denoise_study(
    ctx: &GpuContext,
    name: &str,
    scene: &Scene,
    reference: &Image,
    options: &BenchOptions,
    denoisers: &mut Denoisers,
) -> Result<Vec<DenoiseResult>> {
    let mut results = Vec::new();
    let mut job = RenderJob::new(
        ctx,
        scene,
        settings(options, IntegratorKind::Megakernel, 4, 21),
    )?;
    for spp in [4, 16, 64] {
        job.extend_to(spp);
        job.run(ctx, |_| {})?;
        let film = job.snapshot(ctx)?;
        let err = |image: &Image| rel_mse(image, reference, REL_MSE_EPSILON);
        let atrous = denoisers
            .atrous
            .run(ctx, &film, &AtrousSettings::default())?;
        let oidn = match denoisers.oidn.as_deref_mut() {
            Some(o) => Some(err(&o.denoise(&film, Quality::Balanced)?)),
            None => None,
        };
        results.push(DenoiseResult {
            scene: name.to_string(),
            spp,
            raw: err(&film.mean()),
            atrous: err(&atrous),
            oidn,
        });
    }
    Ok(results)
}

fn median_ms(mut run: impl FnMut() -> Result<()>) -> Result<f64> {
    let mut times = Vec::new();
    for _ in 0..3 {
        let t = std::time::Instant::now();
        run()?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    times.sort_by(f64::total_cmp);
    Ok(times[1])
}

/// Time per denoiser call on a 4 spp render of `scene` at one size, after
/// one untimed call (OIDN builds its filters for a new size).
fn denoise_timing(
    ctx: &GpuContext,
    name: &str,
    scene: &Scene,
    width: u32,
    height: u32,
    denoisers: &mut Denoisers,
) -> Result<DenoiseTiming> {
    let s = RenderSettings {
        width,
        height,
        spp: 4,
        ..RenderSettings::default()
    };
    let mut job = RenderJob::new(ctx, scene, s)?;
    job.run(ctx, |_| {})?;
    let film = job.snapshot(ctx)?;
    let atrous = denoisers.atrous;
    let atrous_ms = median_ms(|| atrous.run(ctx, &film, &AtrousSettings::default()).map(drop))?;
    let oidn_ms = match denoisers.oidn.as_deref_mut() {
        Some(o) => {
            let mut ms = [0.0; 3];
            for (slot, quality) in
                ms.iter_mut()
                    .zip([Quality::Fast, Quality::Balanced, Quality::High])
            {
                o.denoise(&film, quality)?;
                *slot = median_ms(|| o.denoise(&film, quality).map(drop))?;
            }
            Some(ms)
        }
        None => None,
    };
    Ok(DenoiseTiming {
        scene: name.to_string(),
        width,
        height,
        atrous_ms,
        oidn_ms,
    })
}

fn auto_check(
    ctx: &GpuContext,
    name: &str,
    scene: &Scene,
    options: &BenchOptions,
) -> Result<AutoCheck> {
    let kinds = [
        IntegratorKind::Megakernel,
        IntegratorKind::Wavefront,
        IntegratorKind::Auto,
    ];
    let mut seconds: [Vec<f64>; 3] = Default::default();
    let mut pipeline_seconds: [Vec<f64>; 3] = Default::default();
    let mut auto_chose = Vec::new();
    for run in 0..=AUTO_CHECK_RUNS {
        for (i, kind) in kinds.into_iter().enumerate() {
            // As the CLI runs them: each job builds its pipelines.
            forget_compiled_shaders(ctx);
            let mut job =
                RenderJob::new(ctx, scene, settings(options, kind, options.max_spp, run))?;
            let stats = job.run(ctx, |_| {})?;
            if run == 0 {
                continue;
            }
            seconds[i].push(stats.elapsed.as_secs_f64());
            pipeline_seconds[i].push(stats.pipeline_time.as_secs_f64());
            if kind == IntegratorKind::Auto {
                auto_chose.push(stats.trial.map(|t| t.faster()));
            }
        }
    }
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let auto_vs_best = |with_pipelines: bool| {
        let [megakernel, wavefront, auto] = std::array::from_fn(|i| {
            mean(&seconds[i])
                + if with_pipelines {
                    mean(&pipeline_seconds[i])
                } else {
                    0.0
                }
        });
        auto / megakernel.min(wavefront) - 1.0
    };
    let (auto_vs_best, auto_vs_best_with_pipelines) = (auto_vs_best(false), auto_vs_best(true));
    let [megakernel_seconds, wavefront_seconds, auto_seconds] = seconds;
    let [
        megakernel_pipeline_seconds,
        wavefront_pipeline_seconds,
        auto_pipeline_seconds,
    ] = pipeline_seconds;
    Ok(AutoCheck {
        scene: name.to_string(),
        spp: options.max_spp,
        megakernel_seconds,
        wavefront_seconds,
        auto_seconds,
        megakernel_pipeline_seconds,
        wavefront_pipeline_seconds,
        auto_pipeline_seconds,
        auto_chose,
        auto_vs_best,
        auto_vs_best_with_pipelines,
    })
}

fn traversal_ablation(
    ctx: &GpuContext,
    name: &str,
    scene: &Scene,
    reference: &Image,
    options: &BenchOptions,
) -> Result<Vec<Ablation>> {
    let spp = (options.max_spp / 16).max(1);
    let bvh = RenderSettings {
        bvh: crate::gpu::layout::BvhWidth::Wide,
        ..settings(options, IntegratorKind::Megakernel, spp, 9)
    };
    let binary = RenderSettings {
        bvh: crate::gpu::layout::BvhWidth::Binary,
        ..bvh.clone()
    };
    let brute = RenderSettings {
        brute_force_traversal: true,
        ..bvh.clone()
    };
    ablate(
        ctx,
        name,
        scene,
        reference,
        spp,
        vec![
            ("megakernel, wide BVH", bvh),
            ("megakernel, binary BVH", binary),
            ("megakernel, brute force", brute),
        ],
    )
}

/// Ray throughput of the scene at 1920x1080 (the size published traversal
/// figures use) under each BVH layout: binary and wide, flattened and, where
/// meshes are shared, two-level.
fn ray_study(ctx: &GpuContext, name: &str, scene: &Scene) -> Result<Vec<rays::RayThroughput>> {
    use crate::gpu::layout::{BvhWidth, Instancing, LayoutOptions};
    let base = LayoutOptions {
        max_texel_bytes: ctx.limits.max_storage_buffer_binding_size,
        instancing: Instancing::Never,
        bvh: BvhWidth::Binary,
    };
    let mut layouts = vec![
        base,
        LayoutOptions {
            bvh: BvhWidth::Wide,
            ..base
        },
    ];
    if scene.has_shared_meshes() {
        for bvh in [BvhWidth::Binary, BvhWidth::Wide] {
            layouts.push(LayoutOptions {
                instancing: Instancing::Always,
                bvh,
                ..base
            });
        }
    }
    layouts
        .iter()
        .map(|options| rays::measure(ctx, name, scene, options, 1920, 1080))
        .collect()
}

fn summary(report: &BenchReport) -> String {
    use std::fmt::Write;
    let mut md = String::new();
    let _ = writeln!(
        md,
        "# caustic bench: {} ({}², up to {} spp, {}, v{})\n",
        report.adapter, report.size, report.max_spp, report.date, report.version
    );
    let _ = writeln!(
        md,
        "| scene | triangles | scene MiB | BVH ms | integrator | pipeline ms | samples/s | Mrays/s (all / camera / bounce / shadow) | relMSE @ max spp | s to relMSE target |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|---|");
    for s in &report.scenes {
        for (r, (_, t)) in s.integrators.iter().zip(&s.seconds_to_target) {
            let _ = writeln!(
                md,
                "| {} | {} | {:.1} | {:.1} | {:?} | {:.0} | {:.3e} | {:.1} / {:.1} / {:.1} / {:.1} | {:.3e} | {:.3} (target {:.2e}) |",
                s.name,
                s.triangles,
                s.scene_bytes as f64 / (1 << 20) as f64,
                s.bvh_build_ms,
                r.integrator,
                r.pipeline_ms,
                r.samples_per_second,
                r.grays_per_second * 1e3,
                r.camera_grays_per_second * 1e3,
                r.extension_grays_per_second * 1e3,
                r.shadow_grays_per_second * 1e3,
                r.points.last().map_or(f64::NAN, |p| p.rel_mse),
                t,
                s.target_rel_mse
            );
        }
    }
    if !report.ablations.is_empty() {
        let _ = writeln!(
            md,
            "\n| scene | variant | spp | seconds | speed-up | relMSE | relMSE at the baseline's time | scene MiB |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
        for a in &report.ablations {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {:.3} | {:.2}x | {:.3e} | {:.3e} | {:.1} |",
                a.scene,
                a.variant,
                a.spp,
                a.seconds,
                a.speedup,
                a.rel_mse,
                a.rel_mse_at_baseline_time,
                a.scene_bytes as f64 / (1 << 20) as f64
            );
        }
    }
    if !report.auto.is_empty() {
        let _ = writeln!(
            md,
            "\nWhole renders (render passes of each run, then the mean pipeline \
             creation; `auto`'s choice per run; auto vs best by means, passes \
             and passes + pipelines):\n"
        );
        let _ = writeln!(
            md,
            "| scene | spp | megakernel s | wavefront s | auto s | pipelines ms (m / w / auto) | auto chose | auto vs best | with pipelines |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|---|---|");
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
            let _ = writeln!(
                md,
                "| {} | {} | {} | {} | {} | {:.1} / {:.1} / {:.1} | {} | {:+.1}% | {:+.1}% |",
                a.scene,
                a.spp,
                runs(&a.megakernel_seconds),
                runs(&a.wavefront_seconds),
                runs(&a.auto_seconds),
                mean_ms(&a.megakernel_pipeline_seconds),
                mean_ms(&a.wavefront_pipeline_seconds),
                mean_ms(&a.auto_pipeline_seconds),
                chose.join(" / "),
                a.auto_vs_best * 100.0,
                a.auto_vs_best_with_pipelines * 100.0
            );
        }
    }
    if !report.denoising.is_empty() {
        let _ = writeln!(md, "\nDenoisers (OIDN: {}):\n", report.oidn);
        let _ = writeln!(md, "| scene | spp | raw relMSE | a-trous | OIDN balanced |");
        let _ = writeln!(md, "|---|---|---|---|---|");
        for d in &report.denoising {
            let oidn = d.oidn.map_or("–".to_string(), |e| format!("{e:.3e}"));
            let _ = writeln!(
                md,
                "| {} | {} | {:.3e} | {:.3e} | {oidn} |",
                d.scene, d.spp, d.raw, d.atrous
            );
        }
        let _ = writeln!(
            md,
            "\n| size | a-trous ms | OIDN fast / balanced / high ms |"
        );
        let _ = writeln!(md, "|---|---|---|");
        for t in &report.denoise_timing {
            let oidn = t.oidn_ms.map_or("–".to_string(), |m| {
                format!("{:.0} / {:.0} / {:.0}", m[0], m[1], m[2])
            });
            let _ = writeln!(
                md,
                "| {}x{} | {:.1} | {oidn} |",
                t.width, t.height, t.atrous_ms
            );
        }
    }
    if !report.rays.is_empty() {
        let _ = writeln!(
            md,
            "\nRay throughput (Mrays/s; diffuse and occlusion rays leave the primary hits):\n"
        );
        let _ = writeln!(
            md,
            "| scene | triangles | BVH | size | primary hits | primary | diffuse | occlusion |"
        );
        let _ = writeln!(md, "|---|---|---|---|---|---|---|---|");
        for r in &report.rays {
            let _ = writeln!(
                md,
                "| {} | {} | {} | {}x{} | {} | {:.1} | {:.1} | {:.1} |",
                r.scene,
                r.triangles,
                r.bvh,
                r.width,
                r.height,
                r.primary_hits,
                r.primary_grays_per_second * 1e3,
                r.diffuse_grays_per_second * 1e3,
                r.occlusion_grays_per_second * 1e3
            );
        }
    }
    for s in &report.scenes {
        for r in &s.integrators {
            if let Some(times) = &r.kernel_times {
                let total: f64 = times.values().map(|t| t.seconds).sum();
                let parts: Vec<String> = times
                    .iter()
                    .map(|(k, t)| {
                        format!(
                            "{k} {:.1} ms ({:.0}%)",
                            t.seconds * 1e3,
                            100.0 * t.seconds / total
                        )
                    })
                    .collect();
                let _ = writeln!(
                    md,
                    "\nKernel times, {} {:?} ({} spp): {}",
                    s.name,
                    r.integrator,
                    r.profiled_spp,
                    parts.join(", ")
                );
            }
        }
    }
    for s in &report.scenes {
        if let Some(live) = s
            .integrators
            .iter()
            .find_map(|r| r.live_paths_per_bounce.as_ref())
        {
            let _ = writeln!(md, "\nLive paths per bounce, {}: {live:?}", s.name);
        }
    }
    md
}

fn selected(options: &BenchOptions) -> impl Iterator<Item = &'static BenchScene> + '_ {
    SCENES.iter().filter(move |s| {
        (options.suite == Suite::Full || !s.full_only)
            && (options.only.is_empty() || options.only.iter().any(|o| s.name.contains(o.as_str())))
    })
}

/// Checks, before any GPU work, that the selected scenes' files are there.
pub fn validate_assets(options: &BenchOptions) -> Result<()> {
    let mut missing = Vec::new();
    for scene in selected(options) {
        let mut files: Vec<String> = match &scene.source {
            Source::Embedded(_) => Vec::new(),
            Source::Asset(path) => vec![path.to_string()],
            Source::Generated { files, .. } => {
                files.iter().map(|(from, _)| from.to_string()).collect()
            }
        };
        files.extend(scene.shared_reference.map(|r| format!("refs/{r}.exr")));
        missing.extend(
            files
                .into_iter()
                .filter(|f| !options.assets.join(f).exists()),
        );
    }
    if selected(options).next().is_none() {
        bail!("no bench scene matches --only {:?}", options.only);
    }
    if !missing.is_empty() {
        bail!(
            "missing under {} (--assets names the shared test data folder): {}",
            options.assets.display(),
            missing.join(", ")
        );
    }
    Ok(())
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
