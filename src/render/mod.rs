//! A render job: a scene on the GPU, a film, an integrator, and the schedule
//! that cuts the work into passes short enough that no dispatch runs for
//! seconds (bands of rows at low sample rates, whole-image batches of samples
//! when the GPU is fast). Every pixel's sample `i` uses the RNG stream
//! (pixel, i, seed), so the image does not depend on how passes were cut.

use crate::film::{Film, FilmSnapshot};
use crate::gpu::bindings::bind_buffers;
use crate::gpu::profiler::KernelProfiler;
use crate::gpu::scene::GpuScene;
use crate::integrator::{self, IntegratorSetup, KernelVariant, PassResources};
use crate::layout::{self, GpuCamera, GpuEnvironment, GpuFrameParams};
use crate::scene::{Camera, Environment, Scene};
use anyhow::Result;
use glam::Vec3;
use std::time::{Duration, Instant};

pub mod adaptive;
mod auto;
pub mod command;
pub mod rays;
mod schedule;
mod settings;

// What the layers above (CLI, server, cluster, bench) render with.
pub use crate::gpu::context::parse_adapter_list;
pub use crate::gpu::profiler::KernelTime;
pub use crate::gpu::{AdapterChoice, GpuContext};
pub use crate::integrator::{IntegratorKind, KernelTuning, WavefrontOptions};
pub use crate::layout::{BvhWidth, DEFAULT_BINDING_BYTES, Instancing, LayoutOptions, SceneLayout};

use adaptive::AdaptiveSampler;
pub use adaptive::{AdaptiveSettings, AdaptiveStats};
pub use auto::TrialTimes;
use auto::{Active, AutoTrial, Role, WavefrontBuild};
use schedule::{Schedule, units};
pub use settings::{
    DEFAULT_HEIGHT, DEFAULT_MAX_DEPTH, DEFAULT_RR_START, DEFAULT_SPP, DEFAULT_WIDTH,
    RenderSettings, lay_out,
};

#[derive(Clone, Copy, Debug, Default)]
pub struct Progress {
    /// The integrator that rendered the latest pass.
    pub integrator: IntegratorKind,
    pub spp_done: u32,
    pub spp_target: u32,
    pub elapsed: Duration,
    pub rays: u64,
    /// Under adaptive sampling: tiles active, samples spent, the estimate.
    pub adaptive: Option<AdaptiveStats>,
}

#[derive(Clone, Debug)]
pub struct RenderStats {
    /// The integrator that rendered the latest pass (`auto` resolved; a
    /// job that ends within the trial names the one that rendered last).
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
    /// Time the job waited for pipelines: building its integrator and, for
    /// `auto`, taking the wavefront (a finished build thread's on a GPU,
    /// built there and then on a CPU adapter).
    pub pipeline_time: Duration,
    pub scene_bytes: u64,
    pub adaptive: Option<AdaptiveStats>,
}

/// The first sample count past `spp` at which a job is denoised and
/// saved: its settings' `checkpoints`, else 1, 4, 16, ... (the rule of the
/// render thread's `Checkpoints`, which sources that render elsewhere plan
/// their reports by).
pub fn checkpoint_after(list: Option<&[u32]>, spp: u32) -> Option<u32> {
    match list {
        Some(list) => list.iter().copied().filter(|&c| c > spp).min(),
        None => std::iter::successors(Some(1u32), |c| c.checked_mul(4)).find(|&c| c > spp),
    }
}

/// Where a job stands, enough to go on after a restart: the film's
/// accumulation and the schedule's place (whole sample rounds done, rows of
/// the next). The sampler is indexed by (pixel, sample index, seed), so the
/// resumed job renders exactly the samples it had not.
#[derive(Clone, Debug)]
pub struct Resume {
    pub film: FilmSnapshot,
    pub spp_done: u32,
    pub rows_done: u32,
    pub elapsed: Duration,
    /// Adaptive sampling's tile estimates at its last check, which chose
    /// the pixels the rows above count in.
    pub adaptive: Option<adaptive::AdaptiveResume>,
}

/// Why a render with `count` non-finite samples fails (they are dropped
/// from the film, so the image would be biased without saying so).
pub fn non_finite_error(count: u64) -> String {
    format!(
        "the render produced {count} non-finite samples (a numerical fault: the scene's values overflow, or a bug)"
    )
}

/// A `Resume` whose film may still be on its way back from the GPU.
pub struct PendingResume {
    film: FilmReadback,
    spp_done: u32,
    rows_done: u32,
    elapsed: Duration,
    adaptive: Option<adaptive::AdaptiveResume>,
}

enum FilmReadback {
    Gpu(crate::film::PendingSnapshot),
    Ready(FilmSnapshot),
}

impl PendingResume {
    /// A state already on the CPU (a cluster job's merged film).
    pub fn ready(resume: Resume) -> Self {
        PendingResume {
            film: FilmReadback::Ready(resume.film),
            spp_done: resume.spp_done,
            rows_done: resume.rows_done,
            elapsed: resume.elapsed,
            adaptive: resume.adaptive,
        }
    }

    pub fn wait(self, ctx: &GpuContext) -> Result<Resume> {
        let film = match self.film {
            FilmReadback::Gpu(pending) => pending.wait(ctx)?,
            FilmReadback::Ready(film) => film,
        };
        Ok(Resume {
            film,
            spp_done: self.spp_done,
            rows_done: self.rows_done,
            elapsed: self.elapsed,
            adaptive: self.adaptive,
        })
    }
}

pub struct RenderJob {
    pub settings: RenderSettings,
    scene: GpuScene,
    film: Film,
    active: Active,
    /// The integrator of the latest pass: the trial may already have
    /// swapped `active` for the next one.
    latest_pass_integrator: IntegratorKind,
    trial: Option<AutoTrial>,
    /// The wavefront `trial` will switch to, while it builds.
    wavefront_build: Option<WavefrontBuild>,
    /// A GPU's build that waits for the first passes' speed (`auto::worth_building`).
    build_deferred: bool,
    trial_times: Option<TrialTimes>,
    profiler: Option<KernelProfiler>,
    frame_buffer: wgpu::Buffer,
    frame_group: wgpu::BindGroup,
    adaptive: Option<AdaptiveSampler>,
    params: GpuFrameParams,
    schedule: Schedule,
    started: Option<Instant>,
    elapsed: Duration,
    rays: u64,
    shadow_rays: u64,
    non_finite: u64,
    passes: u32,
    bvh_build_time: Duration,
    pipeline_time: Duration,
    /// Where the layout put the world's origin (cameras are rebased to it).
    origin: glam::DVec3,
}

impl RenderJob {
    pub fn new(ctx: &GpuContext, scene: &Scene, settings: RenderSettings) -> Result<Self> {
        let options =
            LayoutOptions::for_settings(&settings, ctx.limits.max_storage_buffer_binding_size);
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
        let binding = ctx.limits.max_storage_buffer_binding_size;
        // A layout made before the device was known (the server's, at
        // submission, for wgpu's default binding size) is made again where
        // that size changed its textures: as the CLI would render them.
        let shrunk_needlessly =
            !layout.downscaled_textures.is_empty() && layout.max_texel_bytes < binding;
        // Once laid out for this size, textures that still do not fit are
        // GpuScene::upload's error, not another layout.
        let laid_out_elsewhere = layout.max_texel_bytes != binding;
        if laid_out_elsewhere && (layout.texel_bytes() > binding || shrunk_needlessly) {
            tracing::info!("laying the scene out again for this device's texture binding");
            let options = LayoutOptions::for_settings(&settings, binding);
            return Self::from_layout(ctx, scene, &layout::build_with(scene, &options)?, settings);
        }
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
            adaptive: settings.adaptive.is_some(),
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
        let cpu_adapter = ctx.info.device_type == wgpu::DeviceType::Cpu;
        // lavapipe's pass times vary by up to 2x: two trial rounds there.
        let trial_rounds = if cpu_adapter { 2 } else { 1 };
        let trial = (settings.integrator == IntegratorKind::Auto).then(|| {
            let pool = integrator::wavefront::pool_paths(&ctx.limits, &setup);
            AutoTrial::new(setup, pool, settings.pass_target, trial_rounds)
        });
        let t = Instant::now();
        let integrator = integrator::create(ctx, &setup)?;
        let pipeline_time = t.elapsed();
        // On a GPU the wavefront builds beside the passes, started after
        // the first ones: built beside the wavefront, the megakernel's
        // pipeline took longer on the H100, delaying the first pixels, and
        // those passes tell whether the job is long enough for a trial
        // (docs/benchmarks.md). On a CPU adapter the build would take the
        // cores the render runs on: there the wavefront is built when the
        // trial starts.
        let build_deferred = trial.is_some() && !cpu_adapter;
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
            active_pixels: settings.width * settings.height,
            sample_lanes: 1,
        };
        let frame_buffer = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("frame params"),
            size: std::mem::size_of::<GpuFrameParams>() as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let adaptive = match settings.adaptive {
            Some(a) => {
                a.validate().map_err(anyhow::Error::msg)?;
                Some(AdaptiveSampler::new(ctx, &film, a)?)
            }
            None => None,
        };
        // Without adaptive sampling the kernels never read the list.
        let no_list = (adaptive.is_none()).then(|| {
            ctx.device.create_buffer(&wgpu::BufferDescriptor {
                label: Some("no active-pixel list"),
                size: 4,
                usage: wgpu::BufferUsages::STORAGE,
                mapped_at_creation: false,
            })
        });
        let list = adaptive
            .as_ref()
            .map(|a| &a.active_pixel_list)
            .or(no_list.as_ref())
            .expect("one of the two");
        let frame_group = bind_buffers(
            &ctx.device,
            "frame",
            &ctx.layouts.frame,
            &[&frame_buffer, list],
        );
        let profiler = settings
            .profile_kernels
            .then(|| KernelProfiler::new(ctx))
            .flatten();
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        film.clear(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
        let mut schedule = Schedule::new(settings.width, settings.height, settings.spp);
        schedule.pause_at = adaptive.as_ref().map(|a| a.next_check());
        Ok(RenderJob {
            schedule,
            settings,
            scene: gpu_scene,
            film,
            active: Active {
                integrator,
                kind: setup.kind,
            },
            latest_pass_integrator: setup.kind,
            trial,
            wavefront_build: None,
            build_deferred,
            trial_times: None,
            profiler,
            frame_buffer,
            frame_group,
            adaptive,
            params,
            started: None,
            elapsed: Duration::ZERO,
            rays: 0,
            shadow_rays: 0,
            non_finite: 0,
            passes: 0,
            bvh_build_time: layout.bvh_build_time,
            pipeline_time,
            origin: layout.origin,
        })
    }

    /// Renders from `camera` from now on: the accumulation starts again
    /// (film cleared, no samples), the scene, pipelines and integrator stay,
    /// and the first pass covers the image at one sample where the speed
    /// measured so far allows (a viewer moving the camera sees it at once).
    pub fn restart_with_camera(&mut self, ctx: &GpuContext, camera: &Camera) -> Result<()> {
        let aspect = self.settings.width as f64 / self.settings.height as f64;
        self.params.camera = GpuCamera::new(camera, self.origin, aspect);
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        self.film.clear(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
        let work = self.schedule.work;
        self.schedule = Schedule::new(self.settings.width, self.settings.height, self.settings.spp);
        self.schedule.work = work
            .min(self.settings.height as f64)
            .max(self.schedule.work);
        self.elapsed = Duration::ZERO;
        self.started = None;
        // Adaptive sampling's estimates were of the old view.
        if let Some(adaptive) = &mut self.adaptive {
            let pixels = adaptive.restart(ctx)?;
            self.cover_pixels(pixels);
        }
        Ok(())
    }

    pub fn finished(&self) -> bool {
        self.schedule.finished()
    }

    /// Runs one pass and waits for it. Returns the progress after it.
    pub fn step(&mut self, ctx: &GpuContext) -> Result<Progress> {
        if self.finished() {
            return Ok(self.progress());
        }
        let role = match &mut self.trial {
            Some(trial) => {
                let pipeline_time = &mut self.pipeline_time;
                let build = &mut self.wavefront_build;
                // The trial asks for the wavefront only from TRIAL_AFTER_PASSES
                // on, when the deferred build has been decided.
                trial.before_pass(self.passes, &mut self.active, &mut self.schedule, |setup| {
                    if build.as_ref().is_some_and(|b| !b.is_finished()) {
                        return None;
                    }
                    let t = Instant::now();
                    let built = match build.take() {
                        Some(build) => build.finish(),
                        None => integrator::create(ctx, setup),
                    };
                    *pipeline_time += t.elapsed();
                    Some(built)
                })
            }
            None => Role::Render,
        };
        if self.trial.as_ref().is_some_and(AutoTrial::gave_up) {
            // Frees the wavefront's path pool (hundreds of MiB) once its
            // build is done, instead of at the job's end.
            self.trial = None;
            self.wavefront_build = None;
        }
        let start = Instant::now();
        self.started.get_or_insert(start);
        let pass = self.schedule.next();
        self.params.band_start = pass.band_start;
        self.params.band_rows = pass.band_rows;
        self.params.sample_offset = pass.sample_offset;
        self.params.samples_per_pass = pass.samples;
        self.params.sample_lanes = self.active.integrator.sample_lanes(&pass);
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
        self.active
            .integrator
            .encode_pass(&mut encoder, &resources, &pass);
        self.film.encode_take_stats(&mut encoder);
        // A check due once this pass ends its sample round rides in its
        // submission: the GPU goes from the pass to the check unwaited.
        let check_at = self.schedule.round_end(&pass).filter(|&spp| {
            self.adaptive
                .as_ref()
                .is_some_and(|adaptive| adaptive.due(spp))
        });
        if let (Some(spp), Some(adaptive)) = (check_at, &mut self.adaptive) {
            adaptive.encode_check(ctx, &mut encoder, spp);
        }
        if let Some(profiler) = &self.profiler {
            profiler.encode_resolve(&mut encoder);
        }
        ctx.queue.submit([encoder.finish()]);
        let stats = self.film.read_taken_stats(ctx)?;
        if let Some(profiler) = &self.profiler {
            profiler.collect(ctx)?;
        }
        let took = start.elapsed();
        tracing::debug!(
            integrator = ?self.active.kind,
            ?role,
            rows = pass.band_rows,
            samples = pass.samples,
            ms = took.as_secs_f64() * 1e3,
            "pass"
        );
        self.rays += stats.rays;
        self.shadow_rays += stats.shadow_rays;
        if stats.non_finite > 0 {
            tracing::warn!(count = stats.non_finite, "non-finite samples dropped");
        }
        self.non_finite += stats.non_finite;
        self.passes += 1;
        self.elapsed += took;
        self.latest_pass_integrator = self.active.kind;
        let adapt = role.resizes_schedule(self.active.kind);
        self.schedule
            .record(&pass, took, self.settings.pass_target, adapt);
        if let Some(adaptive) = &mut self.adaptive {
            adaptive.record(pass.pixels as u64 * pass.samples as u64);
            if let Some(spp) = check_at {
                let pixels = adaptive.finish_check(ctx)?;
                tracing::debug!(spp, pixels, "adaptive check");
                self.cover_pixels(pixels);
            }
        }
        if let Some(trial) = &mut self.trial {
            if let Some(times) = trial.after_pass(&mut self.active, role, took, units(&pass)) {
                tracing::info!(chosen = ?self.active.kind, ?times, "auto integrator");
                self.trial_times = Some(times);
                self.trial = None;
            }
        }
        if self.build_deferred && self.passes >= auto::TRIAL_AFTER_PASSES {
            self.build_deferred = false;
            self.start_wavefront_build(ctx, took, units(&pass));
        }
        Ok(self.progress())
    }

    /// Builds the wavefront for the trial on a thread of its own, or, on a
    /// job too short for a trial to pay, renders it all on the megakernel.
    /// `last_pass` took `last_units` row-samples: its speed times the rest.
    fn start_wavefront_build(&mut self, ctx: &GpuContext, last_pass: Duration, last_units: f64) {
        let Some(trial) = &self.trial else {
            return;
        };
        let rate = last_pass.as_secs_f64() / last_units.max(1.0);
        let remaining = Duration::try_from_secs_f64(rate * self.schedule.remaining_units())
            .unwrap_or(Duration::MAX);
        if auto::worth_building(remaining, self.pipeline_time) {
            self.wavefront_build = Some(WavefrontBuild::spawn(ctx, trial.setup()));
        } else {
            tracing::debug!(
                ?remaining,
                "auto: a job too short for a trial, on the megakernel"
            );
            self.trial = None;
        }
    }

    /// Later passes cover `pixels` of the active-pixel list, until the
    /// next check.
    fn cover_pixels(&mut self, pixels: u32) {
        self.schedule.cover_pixels(pixels);
        self.schedule.pause_at = self.adaptive.as_ref().map(|a| a.next_check());
        self.params.active_pixels = pixels;
    }

    pub fn progress(&self) -> Progress {
        Progress {
            integrator: self.latest_pass_integrator,
            spp_done: self.schedule.spp_done,
            spp_target: self.schedule.spp_target,
            elapsed: self.elapsed,
            rays: self.rays,
            adaptive: self.adaptive.as_ref().map(|a| a.stats),
        }
    }

    /// Under adaptive sampling, the tiles still taking samples.
    pub fn active_tiles(&self) -> Option<adaptive::ActiveTiles> {
        self.adaptive.as_ref().map(AdaptiveSampler::active_tiles)
    }

    /// Samples dropped from the film as NaN or infinite so far.
    pub fn non_finite_samples(&self) -> u64 {
        self.non_finite
    }

    pub fn stats(&self) -> RenderStats {
        RenderStats {
            integrator: self.latest_pass_integrator,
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
            adaptive: self.adaptive.as_ref().map(|a| a.stats),
        }
    }

    pub fn snapshot(&self, ctx: &GpuContext) -> Result<FilmSnapshot> {
        self.film.snapshot(ctx)
    }

    /// The job's state for `resume` (reads the film back).
    pub fn resume_state(&self, ctx: &GpuContext) -> Result<Resume> {
        self.begin_resume_state(ctx).wait(ctx)
    }

    /// `resume_state` as the passes submitted so far leave it, without
    /// waiting for the film's readback (another thread may wait).
    pub fn begin_resume_state(&self, ctx: &GpuContext) -> PendingResume {
        PendingResume {
            film: FilmReadback::Gpu(self.film.begin_snapshot(ctx)),
            spp_done: self.schedule.spp_done,
            rows_done: self.schedule.rows_done,
            elapsed: self.elapsed,
            adaptive: self.adaptive.as_ref().map(AdaptiveSampler::resume_state),
        }
    }

    /// Goes on from a saved state of the same scene and settings.
    pub fn resume(&mut self, ctx: &GpuContext, state: &Resume) -> Result<()> {
        anyhow::ensure!(
            state.spp_done <= self.schedule.spp_target && state.rows_done < self.settings.height,
            "the saved state ({} spp and {} rows) is past this job's {} spp x {} rows",
            state.spp_done,
            state.rows_done,
            self.schedule.spp_target,
            self.settings.height
        );
        self.film.restore(ctx, &state.film)?;
        self.schedule.spp_done = state.spp_done;
        self.elapsed = state.elapsed;
        match (&mut self.adaptive, &state.adaptive) {
            (Some(adaptive), Some(saved)) => {
                let pixels = adaptive.resume(ctx, saved, &state.film)?;
                self.cover_pixels(pixels);
            }
            (None, None) => {}
            (Some(_), None) | (None, Some(_)) => {
                anyhow::bail!("the saved state and the job disagree on adaptive sampling")
            }
        }
        self.schedule.rows_done = state.rows_done;
        Ok(())
    }

    /// Goes on with the samples [first, end) of every pixel, adding them to
    /// the film as it is.
    fn continue_with_samples(&mut self, first: u32, end: u32) -> Result<()> {
        anyhow::ensure!(first < end, "the sample range [{first}, {end}) is empty");
        self.schedule.spp_done = first;
        self.schedule.rows_done = 0;
        self.schedule.spp_target = end;
        Ok(())
    }

    /// Renders samples [first, end) of every pixel on a cleared film (a
    /// work unit of the device pool) and returns the film with the
    /// non-finite samples the range dropped.
    pub fn render_range(
        &mut self,
        ctx: &GpuContext,
        (first, end): (u32, u32),
    ) -> Result<(FilmSnapshot, u64)> {
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        self.film.clear(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
        let non_finite = self.add_range(ctx, (first, end))?;
        Ok((self.snapshot(ctx)?, non_finite))
    }

    /// Renders samples [first, end) of every pixel into the film as it is
    /// (a cluster worker's film holds many ranges between its reports) and
    /// returns the non-finite samples the range dropped.
    pub fn add_range(&mut self, ctx: &GpuContext, (first, end): (u32, u32)) -> Result<u64> {
        let non_finite_before = self.non_finite_samples();
        self.continue_with_samples(first, end)?;
        while !self.finished() {
            self.step(ctx)?;
        }
        Ok(self.non_finite_samples() - non_finite_before)
    }

    /// The film, read back, and cleared for the ranges that follow.
    pub fn take_film(&mut self, ctx: &GpuContext) -> Result<FilmSnapshot> {
        let film = self.snapshot(ctx)?;
        let mut encoder = ctx.device.create_command_encoder(&Default::default());
        self.film.clear(&mut encoder);
        ctx.queue.submit([encoder.finish()]);
        Ok(film)
    }

    /// The current mean image.
    pub fn mean(&self, ctx: &GpuContext) -> Result<crate::output::Image> {
        self.film.mean(ctx)
    }

    /// Paths extended per bounce so far, where the integrator counts them.
    pub fn live_paths_per_bounce(&self, ctx: &GpuContext) -> Result<Option<Vec<u64>>> {
        self.active.integrator.live_paths_per_bounce(ctx)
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
