//! A render job: a scene on the GPU, a film, an integrator, and the schedule
//! that cuts the work into passes short enough that no dispatch runs for
//! seconds (bands of rows at low sample rates, whole-image batches of samples
//! when the GPU is fast). Every pixel's sample `i` uses the RNG stream
//! (pixel, i, seed), so the image does not depend on how passes were cut.

use crate::film::{Film, FilmSnapshot};
use crate::gpu::GpuContext;
use crate::gpu::bindings::bind_buffers;
use crate::gpu::layout::{self, GpuCamera, SceneLayout};
use crate::gpu::profiler::{KernelProfiler, KernelTime};
use crate::gpu::scene::GpuScene;
use crate::integrator::{
    self, GpuEnvironment, GpuFrameParams, Integrator, IntegratorKind, IntegratorSetup,
    KernelTuning, KernelVariant, Pass, PassResources, WavefrontOptions,
};
use crate::scene::{Environment, Scene};
use anyhow::Result;
use glam::Vec3;
use std::time::{Duration, Instant};

pub const DEFAULT_WIDTH: u32 = 512;
pub const DEFAULT_HEIGHT: u32 = 512;
pub const DEFAULT_SPP: u32 = 64;
pub const DEFAULT_MAX_DEPTH: u32 = 32;
/// Russian roulette starts after this many scattering events.
pub const DEFAULT_RR_START: u32 = 5;

#[derive(Clone, Debug, PartialEq)]
pub struct RenderSettings {
    pub width: u32,
    pub height: u32,
    pub spp: u32,
    pub max_depth: u32,
    pub seed: u32,
    pub integrator: IntegratorKind,
    /// The wavefront integrator's scheduling switches (ablations).
    pub wavefront: WavefrontOptions,
    /// Workgroup sizes of both integrators.
    pub tuning: KernelTuning,
    /// Next-event estimation with MIS (used only where the scene has lights).
    pub next_event_estimation: bool,
    pub rr_start: u32,
    /// Test every primitive per ray instead of the BVH (benchmark ablation).
    pub brute_force_traversal: bool,
    /// Which meshes placed several times are stored once, under a
    /// two-level BVH (the others are copied per placement).
    pub instancing: layout::Instancing,
    pub bvh: layout::BvhWidth,
    /// Time every kernel with timestamp queries (one compute pass per
    /// dispatch, so slower; where the adapter has them).
    pub profile_kernels: bool,
    /// Overrides the scene's environment with a constant colour.
    pub environment: Option<Vec3>,
    /// Wall time one pass aims for.
    pub pass_target: Duration,
}

impl Default for RenderSettings {
    fn default() -> Self {
        RenderSettings {
            width: DEFAULT_WIDTH,
            height: DEFAULT_HEIGHT,
            spp: DEFAULT_SPP,
            max_depth: DEFAULT_MAX_DEPTH,
            seed: 0,
            // The CLI and the server default to `auto`; embedders and tests
            // get the megakernel without the trial's second compile.
            integrator: IntegratorKind::Megakernel,
            wavefront: WavefrontOptions::default(),
            tuning: KernelTuning::default(),
            next_event_estimation: true,
            rr_start: DEFAULT_RR_START,
            brute_force_traversal: false,
            instancing: layout::Instancing::default(),
            bvh: layout::BvhWidth::default(),
            profile_kernels: false,
            environment: None,
            pass_target: Duration::from_millis(40),
        }
    }
}

impl RenderSettings {
    /// Defaults, then the scene file's settings.
    pub fn for_scene(scene: &Scene) -> Self {
        let d = RenderSettings::default();
        let s = &scene.settings;
        RenderSettings {
            width: s.width.unwrap_or(d.width),
            height: s.height.unwrap_or(d.height),
            spp: s.spp.unwrap_or(d.spp),
            max_depth: s.max_depth.unwrap_or(d.max_depth),
            ..d
        }
    }
}

#[derive(Clone, Copy, Debug, Default)]
pub struct Progress {
    /// The integrator running now.
    pub integrator: IntegratorKind,
    pub spp_done: u32,
    pub spp_target: u32,
    pub elapsed: Duration,
    pub rays: u64,
}

#[derive(Clone, Debug)]
pub struct RenderStats {
    /// The integrator that ran (`auto` resolved).
    pub integrator: IntegratorKind,
    /// The `auto` trial's measurements, once it ran.
    pub trial: Option<TrialTimes>,
    pub spp: u32,
    pub elapsed: Duration,
    pub rays: u64,
    /// The part of `rays` that were next-event estimation shadow rays.
    pub shadow_rays: u64,
    pub non_finite: u64,
    pub passes: u32,
    pub bvh_build_time: Duration,
    pub pipeline_time: Duration,
    pub scene_bytes: u64,
}

/// Splits (rows x samples) work into passes of about `pass_target` each.
#[derive(Clone, Debug)]
struct Schedule {
    height: u32,
    spp_target: u32,
    /// Samples every pixel has.
    spp_done: u32,
    /// Rows of the current sample round that have it already.
    rows_done: u32,
    /// Row-samples per pass, adapted to the measured speed.
    work: f64,
}

impl Schedule {
    fn new(width: u32, height: u32, spp_target: u32) -> Self {
        // A first pass of about 64k pixel-samples is short anywhere.
        let work = (65_536.0 / width as f64).clamp(1.0, height as f64);
        Schedule {
            height,
            spp_target,
            spp_done: 0,
            rows_done: 0,
            work,
        }
    }

    fn finished(&self) -> bool {
        self.spp_done >= self.spp_target
    }

    fn next(&self) -> Pass {
        let h = self.height as f64;
        if self.rows_done == 0 && self.work >= h {
            let samples = ((self.work / h) as u32).clamp(1, self.spp_target - self.spp_done);
            return Pass {
                band_start: 0,
                band_rows: self.height,
                sample_offset: self.spp_done,
                samples,
            };
        }
        let rows = (self.work as u32).clamp(1, self.height - self.rows_done);
        Pass {
            band_start: self.rows_done,
            band_rows: rows,
            sample_offset: self.spp_done,
            samples: 1,
        }
    }

    /// Counts `pass` as done; with `adapt`, resizes the next passes to its speed.
    fn record(&mut self, pass: &Pass, elapsed: Duration, target: Duration, adapt: bool) {
        self.rows_done += pass.band_rows;
        if self.rows_done >= self.height {
            self.rows_done = 0;
            self.spp_done += pass.samples;
        }
        if !adapt {
            return;
        }
        let units = pass.band_rows as f64 * pass.samples as f64;
        let seconds = elapsed.as_secs_f64().max(1e-4);
        let ideal = units * target.as_secs_f64() / seconds;
        // Grow cautiously (a slow pass hangs the GPU), shrink at once.
        self.work = ideal.min(self.work * 4.0).max(1.0);
    }
}

/// Passes before the `auto` trial: the first ones are short and carry
/// one-time costs (lazy buffer initialisation). The trial waits further for
/// a pass of at least half the target length (small passes favour the
/// megakernel: the wavefront's per-wave dispatches are a fixed cost), but
/// not past `TRIAL_LATEST_PASS`.
const TRIAL_AFTER_PASSES: u32 = 2;
const TRIAL_LATEST_PASS: u32 = 12;

/// The `auto` integrator's measurement: one pass with the megakernel, then
/// one of the same size with the wavefront; the lower time per row-sample
/// renders the rest. Both integrators give every sample the same value, so
/// the trial passes are part of the image.
enum AutoTrial {
    /// Waiting for warm-up; what the wavefront will be built with.
    Pending(IntegratorSetup),
    /// The megakernel's trial pass ran (seconds per row-sample); the
    /// wavefront runs the next pass and the megakernel waits here.
    Measured {
        megakernel: Box<dyn Integrator + Send>,
        seconds_per_unit: f64,
    },
}

/// Seconds per row-sample each integrator took in the `auto` trial.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TrialTimes {
    pub megakernel: f64,
    pub wavefront: f64,
}

pub struct RenderJob {
    pub settings: RenderSettings,
    scene: GpuScene,
    film: Film,
    integrator: Box<dyn Integrator + Send>,
    integrator_kind: IntegratorKind,
    trial: Option<AutoTrial>,
    trial_times: Option<TrialTimes>,
    profiler: Option<KernelProfiler>,
    frame_buffer: wgpu::Buffer,
    frame_group: wgpu::BindGroup,
    params: GpuFrameParams,
    schedule: Schedule,
    started: Option<Instant>,
    elapsed: Duration,
    rays: u64,
    shadow_rays: u64,
    non_finite: u64,
    passes: u32,
    last_pass: Duration,
    bvh_build_time: Duration,
    pipeline_time: Duration,
}

impl RenderJob {
    pub fn new(ctx: &GpuContext, scene: &Scene, settings: RenderSettings) -> Result<Self> {
        // Brute force tests every primitive in world space: no instances.
        let options = layout::LayoutOptions {
            max_texel_bytes: ctx.limits.max_storage_buffer_binding_size,
            instancing: if settings.brute_force_traversal {
                layout::Instancing::Never
            } else {
                settings.instancing
            },
            bvh: settings.bvh,
        };
        let layout = layout::build_with(scene, &options)?;
        Self::from_layout(ctx, scene, &layout, settings)
    }

    pub fn from_layout(
        ctx: &GpuContext,
        scene: &Scene,
        layout: &SceneLayout,
        settings: RenderSettings,
    ) -> Result<Self> {
        anyhow::ensure!(
            settings.width > 0 && settings.height > 0,
            "image size must be positive"
        );
        anyhow::ensure!(settings.spp > 0, "spp must be positive");
        anyhow::ensure!(
            !(settings.brute_force_traversal && layout.instance_count > 0),
            "brute-force traversal needs a layout without instances (Instancing::Never)"
        );
        for name in &layout.downscaled_textures {
            tracing::warn!(texture = %name, "texture halved to fit the adapter's storage binding");
        }
        let gpu_scene = GpuScene::upload(ctx, layout)?;
        let film = Film::new(ctx, settings.width, settings.height)?;
        let environment = match (&settings.environment, &scene.environment) {
            (Some(c), _) => GpuEnvironment::constant(*c),
            (None, Environment::None) => GpuEnvironment::constant(Vec3::ZERO),
            (None, Environment::Constant(c)) => GpuEnvironment::constant(*c),
            (None, Environment::Map(map)) => {
                GpuEnvironment::map(map, settings.next_event_estimation)
            }
        };
        let variant = KernelVariant {
            next_event_estimation: settings.next_event_estimation
                && (gpu_scene.light_count > 0 || environment.sampled == 1),
            brute_force_traversal: settings.brute_force_traversal,
            punctual_lights: !scene.lights.is_empty(),
            ..KernelVariant::of_layout(layout)
        };
        let setup = IntegratorSetup {
            // `auto` starts on the megakernel (cheap to build, fast first tiles).
            kind: match settings.integrator {
                IntegratorKind::Auto => IntegratorKind::Megakernel,
                kind => kind,
            },
            variant,
            wavefront: settings.wavefront,
            width: settings.width,
            height: settings.height,
            max_depth: settings.max_depth,
            material_classes: integrator::wavefront::material_classes(layout),
            tuning: settings.tuning,
        };
        let t = Instant::now();
        let integrator = integrator::create(ctx, &setup)?;
        let trial =
            (settings.integrator == IntegratorKind::Auto).then_some(AutoTrial::Pending(setup));
        let pipeline_time = t.elapsed();
        let aspect = settings.width as f64 / settings.height as f64;
        let params = GpuFrameParams {
            camera: GpuCamera::new(&scene.camera, layout.origin, aspect),
            environment,
            width: settings.width,
            height: settings.height,
            band_start: 0,
            band_rows: 0,
            sample_offset: 0,
            samples_per_pass: 0,
            seed: settings.seed,
            max_depth: settings.max_depth,
            light_count: gpu_scene.light_count,
            rr_start: settings.rr_start,
            _pad: [0; 2],
        };
        let frame_buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("frame params"),
            size: std::mem::size_of::<GpuFrameParams>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let frame_group = bind_buffers(&ctx.device, "frame", &ctx.layouts.frame, &[&frame_buffer]);
        let profiler = settings
            .profile_kernels
            .then(|| KernelProfiler::new(ctx))
            .flatten();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        film.clear(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
        Ok(RenderJob {
            schedule: Schedule::new(settings.width, settings.height, settings.spp),
            settings,
            scene: gpu_scene,
            film,
            integrator,
            integrator_kind: setup.kind,
            trial,
            trial_times: None,
            profiler,
            frame_buffer,
            frame_group,
            params,
            started: None,
            elapsed: Duration::ZERO,
            rays: 0,
            shadow_rays: 0,
            non_finite: 0,
            passes: 0,
            last_pass: Duration::ZERO,
            bvh_build_time: layout.bvh_build_time,
            pipeline_time,
        })
    }

    pub fn finished(&self) -> bool {
        self.schedule.finished()
    }

    /// Runs one pass and waits for it. Returns the progress after it.
    pub fn step(&mut self, ctx: &GpuContext) -> Result<Progress> {
        if self.finished() {
            return Ok(self.progress());
        }
        let trial_pass = self.trial_role();
        let start = Instant::now();
        self.started.get_or_insert(start);
        let pass = self.schedule.next();
        self.params.band_start = pass.band_start;
        self.params.band_rows = pass.band_rows;
        self.params.sample_offset = pass.sample_offset;
        self.params.samples_per_pass = pass.samples;
        ctx.queue
            .write_buffer(&self.frame_buffer, 0, bytemuck::bytes_of(&self.params));
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        let resources = PassResources {
            queue: &ctx.queue,
            scene: &self.scene,
            film: &self.film,
            frame: &self.frame_group,
            profiler: self.profiler.as_ref(),
        };
        self.integrator.encode_pass(&mut encoder, &resources, &pass);
        self.film.encode_take_stats(&mut encoder);
        if let Some(profiler) = &self.profiler {
            profiler.encode_resolve(&mut encoder);
        }
        ctx.queue.submit([encoder.finish()]);
        let stats = self.film.read_taken_stats(ctx)?;
        if let Some(profiler) = &self.profiler {
            profiler.collect(ctx)?;
        }
        let took = start.elapsed();
        self.rays += stats.rays;
        self.shadow_rays += stats.shadow_rays;
        if stats.non_finite > 0 {
            tracing::warn!(count = stats.non_finite, "non-finite samples dropped");
        }
        self.non_finite += stats.non_finite;
        self.passes += 1;
        self.elapsed += took;
        self.last_pass = took;
        // The trial's two passes have the same size: no adapting in between.
        let adapt = trial_pass != Some(IntegratorKind::Megakernel);
        self.schedule
            .record(&pass, took, self.settings.pass_target, adapt);
        if let Some(kind) = trial_pass {
            let units = pass.band_rows as f64 * pass.samples as f64;
            self.finish_trial_pass(ctx, kind, took.as_secs_f64() / units);
        }
        Ok(self.progress())
    }

    /// Which integrator this pass measures for `auto`, if it is a trial pass.
    fn trial_role(&self) -> Option<IntegratorKind> {
        match &self.trial {
            Some(AutoTrial::Pending(_))
                if self.passes >= TRIAL_AFTER_PASSES
                    && (self.last_pass >= self.settings.pass_target / 2
                        || self.passes >= TRIAL_LATEST_PASS) =>
            {
                Some(IntegratorKind::Megakernel)
            }
            Some(AutoTrial::Measured { .. }) => Some(IntegratorKind::Wavefront),
            _ => None,
        }
    }

    fn finish_trial_pass(&mut self, ctx: &GpuContext, kind: IntegratorKind, seconds_per_unit: f64) {
        match (kind, self.trial.take()) {
            (IntegratorKind::Megakernel, Some(AutoTrial::Pending(setup))) => {
                let t = Instant::now();
                let built = integrator::create(
                    ctx,
                    &IntegratorSetup {
                        kind: IntegratorKind::Wavefront,
                        ..setup
                    },
                );
                self.pipeline_time += t.elapsed();
                match built {
                    Ok(wavefront) => {
                        let megakernel = std::mem::replace(&mut self.integrator, wavefront);
                        self.integrator_kind = IntegratorKind::Wavefront;
                        self.trial = Some(AutoTrial::Measured {
                            megakernel,
                            seconds_per_unit,
                        });
                    }
                    Err(e) => {
                        tracing::warn!("auto keeps the megakernel: {e:#}");
                    }
                }
            }
            (
                IntegratorKind::Wavefront,
                Some(AutoTrial::Measured {
                    megakernel,
                    seconds_per_unit: megakernel_time,
                }),
            ) => {
                let times = TrialTimes {
                    megakernel: megakernel_time,
                    wavefront: seconds_per_unit,
                };
                if times.megakernel <= times.wavefront {
                    self.integrator = megakernel;
                    self.integrator_kind = IntegratorKind::Megakernel;
                }
                tracing::info!(chosen = ?self.integrator_kind, ?times, "auto integrator");
                self.trial_times = Some(times);
            }
            (_, other) => self.trial = other,
        }
    }

    pub fn progress(&self) -> Progress {
        Progress {
            integrator: self.integrator_kind,
            spp_done: self.schedule.spp_done,
            spp_target: self.schedule.spp_target,
            elapsed: self.elapsed,
            rays: self.rays,
        }
    }

    pub fn stats(&self) -> RenderStats {
        RenderStats {
            integrator: self.integrator_kind,
            trial: self.trial_times,
            spp: self.schedule.spp_done,
            elapsed: self.elapsed,
            rays: self.rays,
            shadow_rays: self.shadow_rays,
            non_finite: self.non_finite,
            passes: self.passes,
            bvh_build_time: self.bvh_build_time,
            pipeline_time: self.pipeline_time,
            scene_bytes: self.scene.memory_bytes,
        }
    }

    pub fn snapshot(&self, ctx: &GpuContext) -> Result<FilmSnapshot> {
        self.film.snapshot(ctx)
    }

    /// The current mean image.
    pub fn mean(&self, ctx: &GpuContext) -> Result<crate::output::Image> {
        self.film.mean(ctx)
    }

    /// Paths extended per bounce so far, where the integrator counts them.
    pub fn live_paths_per_bounce(&self, ctx: &GpuContext) -> Result<Option<Vec<u64>>> {
        self.integrator.live_paths_per_bounce(ctx)
    }

    /// GPU time per kernel so far, with the dispatches that ran unprofiled;
    /// None unless `profile_kernels` was set and the adapter has timestamps.
    pub fn kernel_times(
        &self,
    ) -> Option<(std::collections::BTreeMap<&'static str, KernelTime>, u64)> {
        self.profiler.as_ref().map(|p| p.totals())
    }

    /// Raises the sample target of an unfinished or finished job, so a
    /// benchmark can read the image at 1, 2, 4, ... spp from one render.
    pub fn extend_to(&mut self, spp: u32) {
        self.schedule.spp_target = self.schedule.spp_target.max(spp);
    }

    /// Ends the job at the samples every pixel has now (a time limit was hit).
    pub fn stop_early(&mut self) {
        self.schedule.spp_target = self.schedule.spp_done.max(1).min(self.schedule.spp_target);
    }

    /// Runs passes until the target spp, reporting progress after each.
    pub fn run(
        &mut self,
        ctx: &GpuContext,
        mut on_progress: impl FnMut(&Progress),
    ) -> Result<RenderStats> {
        while !self.finished() {
            let p = self.step(ctx)?;
            on_progress(&p);
        }
        Ok(self.stats())
    }
}

/// Renders `scene` to completion: the convenience entry point of the CLI and tests.
pub fn render(
    ctx: &GpuContext,
    scene: &Scene,
    settings: RenderSettings,
) -> Result<(FilmSnapshot, RenderStats)> {
    let mut job = RenderJob::new(ctx, scene, settings)?;
    let stats = job.run(ctx, |_| {})?;
    Ok((job.snapshot(ctx)?, stats))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_covers_every_row_sample_exactly_once() {
        let (w, h, spp) = (37, 23, 9);
        let mut s = Schedule::new(w, h, spp);
        let mut count = vec![0u32; h as usize];
        let mut elapsed = 1u64;
        while !s.finished() {
            let p = s.next();
            for r in p.band_start..p.band_start + p.band_rows {
                assert_eq!(
                    count[r as usize], p.sample_offset,
                    "row {r} gets samples in order"
                );
                count[r as usize] += p.samples;
            }
            // Alternate fast and slow passes to exercise both pass shapes.
            elapsed = if elapsed == 1 { 200 } else { 1 };
            s.record(
                &p,
                Duration::from_millis(elapsed),
                Duration::from_millis(40),
                true,
            );
        }
        assert!(count.iter().all(|&c| c == spp));
    }
}
