//! The studies beside the convergence curves: ablations of the design's
//! claims, workgroup sweeps, the denoisers, `auto` against both
//! integrators, and ray throughput per BVH layout.

use super::convergence::warmed_up;
use super::suite::settings;
use super::{Ablation, AutoCheck, BenchOptions, DenoiseResult, DenoiseTiming};
use crate::denoise::oidn::{Oidn, Quality};
use crate::denoise::{Atrous, AtrousSettings};
use crate::metrics::{REL_MSE_EPSILON, rel_mse};
use crate::output::Image;
use crate::render::rays;
use crate::render::{
    GpuContext, IntegratorKind, KernelTuning, RenderJob, RenderSettings, WavefrontOptions,
};
use crate::scene::Scene;
use anyhow::Result;

/// Recorded runs of each integrator in `auto_check` (`AutoCheck`).
const AUTO_CHECK_RUNS: u32 = 2;

/// Renders `variants` of one scene at one spp and compares each with the first.
pub(super) fn ablate(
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

pub(super) type AblationStudy =
    fn(&GpuContext, &str, &Scene, &Image, &BenchOptions) -> Result<Vec<Ablation>>;

/// The ablation study a scene hosts: scheduling switches where several
/// material classes meet, workgroup sizes on the complex scene, the BVH on
/// the smallest one, instancing where 98 spheres share one mesh, texture
/// sampling on the textured model.
pub(super) fn ablation_study(scene: &str) -> Option<AblationStudy> {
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
pub(super) fn texture_ablation(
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

pub(super) fn instancing_ablation(
    ctx: &GpuContext,
    name: &str,
    scene: &Scene,
    reference: &Image,
    options: &BenchOptions,
) -> Result<Vec<Ablation>> {
    let spp = (options.max_spp / 4).max(1);
    let instanced = settings(options, IntegratorKind::Megakernel, spp, 11);
    let flattened = RenderSettings {
        instancing: crate::render::Instancing::Never,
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

pub(super) fn scheduling_ablations(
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
pub(super) fn tuning_sweep(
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

pub(super) struct Denoisers<'a> {
    pub atrous: &'a Atrous,
    pub oidn: Option<&'a mut Oidn>,
}

/// Raw, a-trous and OIDN (balanced) relMSE at 4, 16 and 64 spp.
pub(super) fn denoise_study(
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

pub(super) fn median_ms(mut run: impl FnMut() -> Result<()>) -> Result<f64> {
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
pub(super) fn denoise_timing(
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

pub(super) fn auto_check(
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
            ctx.forget_compiled_shaders();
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

pub(super) fn traversal_ablation(
    ctx: &GpuContext,
    name: &str,
    scene: &Scene,
    reference: &Image,
    options: &BenchOptions,
) -> Result<Vec<Ablation>> {
    let spp = (options.max_spp / 16).max(1);
    let bvh = RenderSettings {
        bvh: crate::render::BvhWidth::Wide,
        ..settings(options, IntegratorKind::Megakernel, spp, 9)
    };
    let binary = RenderSettings {
        bvh: crate::render::BvhWidth::Binary,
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
pub(super) fn ray_study(
    ctx: &GpuContext,
    name: &str,
    scene: &Scene,
) -> Result<Vec<rays::RayThroughput>> {
    use crate::render::{BvhWidth, Instancing, LayoutOptions};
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
