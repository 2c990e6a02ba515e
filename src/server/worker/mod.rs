//! The render worker: one thread per GPU session owns the wgpu device and the
//! jobs' GPU resources. The async side sends it commands and never waits on
//! the GPU. Running jobs share the GPU in time slices of whole passes (round
//! robin); the rest wait in a bounded queue.

use super::api::Prepared;
use super::devices::{DevicePool, DeviceStatus};
use super::jobs::{Frame, Job, JobSettings, JobState, Registry};
use super::persist;
use super::remote::Remote;
use super::source::Source;
use crate::cluster::unit::RecordState;
use crate::render::{AdapterChoice, GpuContext, SceneLayout};
use crate::render::{RenderSettings, Resume};
use crate::scene::CameraSpec;
use crate::scene::Scene;
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

mod denoising;
mod frames;
mod start;

pub use denoising::Checkpoints;
use denoising::{CheckpointThread, Denoiser, choose_denoiser};
use frames::{publish, update_progress};

/// A job ready to render: its scene is parsed and its BVH built.
pub struct Submission {
    pub job: Arc<Job>,
    pub scene: Scene,
    pub layout: SceneLayout,
    pub settings: RenderSettings,
    pub time_limit: Option<Duration>,
    pub tile_size: u32,
    pub stream_interval: Duration,
    pub checkpoints: Checkpoints,
    /// Where a job restored after a restart goes on from.
    pub resume: Option<Resume>,
    /// The scene's digest in the cluster's store: the cluster renders it.
    pub cluster: Option<String>,
}

impl Submission {
    pub fn new(
        job: Arc<Job>,
        prepared: Prepared,
        settings: &JobSettings,
        resume: Option<Resume>,
    ) -> Self {
        let mut prepared = prepared;
        // A restored job renders from the camera its record has (where a
        // camera change moved it); a reset goes back to the scene's.
        job.set_scene_camera(prepared.scene.camera.clone());
        let recorded = job.info().camera;
        if recorded.is_some()
            && recorded != Some(CameraSpec::of(&prepared.scene.camera))
            && let Some(camera) = recorded.and_then(|c| c.to_camera().ok())
        {
            prepared.scene.camera = camera;
        }
        let mut checkpoints = Checkpoints::new(settings.checkpoints.as_deref());
        if let Some(r) = &resume {
            checkpoints.reached(r.spp_done);
        }
        Submission {
            job,
            scene: prepared.scene,
            layout: prepared.layout,
            settings: prepared.settings,
            // Bounded by limits::check_settings, so the conversion cannot panic.
            time_limit: settings.time_limit_s.map(Duration::from_secs_f64),
            tile_size: settings.tile_size(),
            stream_interval: settings.stream_interval(),
            checkpoints,
            resume,
            cluster: None,
        }
    }

    /// Renders on the cluster's workers (the scene stored under `digest`).
    pub fn on_cluster(mut self, digest: Option<String>) -> Self {
        self.cluster = digest;
        self
    }
}

pub enum Command {
    Submit(Box<Submission>),
    Cancel(String),
    Shutdown,
}

/// What the HTTP side can read about the GPU session.
#[derive(Default)]
pub struct SessionStatus {
    pub ready: AtomicBool,
    pub adapter: Mutex<Option<String>>,
    /// The checkpoint denoiser, once the GPU session has one.
    pub denoiser: Mutex<Option<String>>,
    /// Where Intel OIDN loaded from, or why it did not.
    pub oidn: Mutex<Option<Result<String, String>>>,
    pub failure: Mutex<Option<String>>,
    /// Pixel-samples completed by all jobs.
    pub samples_total: AtomicU64,
    /// The device pool's adapters (`--adapters`), empty with one device.
    pub devices: Mutex<Vec<Arc<DeviceStatus>>>,
    /// Why the data directory cannot be written now (a failed save or
    /// probe, restore::watch_disk); readiness is 503 while it is set.
    pub disk_fault: Mutex<Option<String>>,
    /// Finished images held in memory until their files can be written.
    pub unwritten_results: AtomicUsize,
    /// The largest storage binding of the device that renders this
    /// server's jobs, and its name, once known (not for cluster jobs, whose
    /// workers' devices the front end does not know): submissions over it
    /// are refused at once.
    pub device_binding: Mutex<Option<(u64, String)>>,
    /// Set when the server stops: saves waiting for the disk give up (the
    /// job's record still says `running`, so a restart renders it again).
    pub stopping: AtomicBool,
}

/// Finished images that may wait in memory for the disk at once; a job
/// finishing beyond them fails as it did before the disk could wait.
pub const MAX_UNWRITTEN_RESULTS: usize = 8;
/// The longest wait between two tries of an unwritten result.
const UNWRITTEN_RETRY_MAX: Duration = Duration::from_secs(10);

struct Active {
    job: Arc<Job>,
    render: Source,
    time_limit: Option<Duration>,
    tile_size: u32,
    stream_interval: Duration,
    last_publish: Option<Instant>,
    last_image: Option<Arc<Frame>>,
    seq: u64,
    /// When to checkpoint next, and where the final denoised image will
    /// arrive.
    checkpoints: Checkpoints,
    final_denoised: Option<Receiver<Option<Arc<Frame>>>>,
    /// When a viewer last moved the camera, until the record has the
    /// camera: checkpoints and the record wait until it rests (a drag
    /// moves it every frame).
    camera_moved: Option<Instant>,
    /// When the camera change whose first frame is not yet published was
    /// asked for (the latency a viewer sees, logged at debug level).
    first_view_frame: Option<Instant>,
}

/// How long the camera must stay put before a moved job denoises,
/// checkpoints and records its camera again.
const CAMERA_REST: Duration = Duration::from_millis(300);

pub struct WorkerConfig {
    pub adapter: AdapterChoice,
    /// Adapters of a device pool (two or more), instead of `adapter`.
    pub adapters: Vec<AdapterChoice>,
    pub max_running: usize,
    pub data_dir: PathBuf,
    /// Try to load Intel OIDN for the checkpoints (ServeConfig::oidn).
    pub oidn: bool,
    /// Where finished images go for their viewers.
    pub results: Arc<super::cache::ResultCache>,
    /// The cluster, when jobs render there (`serve --cluster`).
    pub remote: Option<Arc<Remote>>,
}

pub fn spawn(
    config: WorkerConfig,
    registry: Arc<Registry>,
    status: Arc<SessionStatus>,
    commands: Receiver<Command>,
    saving: Arc<std::sync::atomic::AtomicUsize>,
) -> std::thread::JoinHandle<()> {
    std::thread::Builder::new()
        .name("caustic-render".into())
        .spawn(move || {
            let opened = if config.adapters.len() >= 2 {
                DevicePool::start(&config.adapters).map(|(pool, ctx)| (ctx, Some(pool)))
            } else {
                GpuContext::new(&config.adapter).map(|ctx| (ctx, None))
            };
            let (ctx, pool) = match opened {
                Ok(opened) => opened,
                Err(e) => {
                    tracing::error!("GPU session failed: {e:#}");
                    *status.failure.lock().unwrap() = Some(format!("{e:#}"));
                    fail_all(commands, &registry, &format!("no GPU session: {e:#}"));
                    return;
                }
            };
            if let Some(pool) = &pool {
                *status.devices.lock().unwrap() = pool.devices.clone();
            }
            tracing::info!(adapter = %ctx.adapter_name(), "render worker ready");
            let adapter = match &pool {
                Some(pool) => {
                    let names: Vec<&str> = pool.devices.iter().map(|d| d.name.as_str()).collect();
                    format!("{} devices: {}", names.len(), names.join("; "))
                }
                None => ctx.adapter_name(),
            };
            *status.adapter.lock().unwrap() = Some(adapter);
            let ctx = Arc::new(ctx);
            let denoiser = choose_denoiser(&ctx, config.oidn, &status);
            let denoiser_name = denoiser.as_ref().map(Denoiser::name);
            *status.denoiser.lock().unwrap() = denoiser_name.map(str::to_owned);
            if config.remote.is_none() {
                *status.device_binding.lock().unwrap() = Some((
                    ctx.limits.max_storage_buffer_binding_size,
                    ctx.adapter_name(),
                ));
            }
            status.ready.store(true, Ordering::SeqCst);
            Worker {
                checkpoints: CheckpointThread::spawn(ctx.clone(), denoiser),
                ctx,
                pool,
                denoiser: denoiser_name,
                config,
                registry,
                status,
                pending: VecDeque::new(),
                running: VecDeque::new(),
                saving,
            }
            .run(commands);
        })
        .expect("spawning the render thread")
}

/// Without a GPU every job fails at once, with the reason.
fn fail_all(commands: Receiver<Command>, registry: &Registry, why: &str) {
    for command in commands {
        match command {
            Command::Submit(s) => {
                registry.dequeue(&s.job.id());
                s.job.set_state(JobState::Failed, Some(why.to_owned()));
            }
            Command::Cancel(_) => {}
            Command::Shutdown => return,
        }
    }
}

struct Worker {
    ctx: Arc<GpuContext>,
    /// Every GPU of the host (`--adapters`); `ctx` is its first device's.
    pool: Option<Arc<DevicePool>>,
    /// The checkpoints' denoiser, by name.
    denoiser: Option<&'static str>,
    checkpoints: CheckpointThread,
    config: WorkerConfig,
    registry: Arc<Registry>,
    status: Arc<SessionStatus>,
    pending: VecDeque<Box<Submission>>,
    running: VecDeque<Active>,
    /// Results being written (the drain waits for them).
    saving: Arc<std::sync::atomic::AtomicUsize>,
}

impl Worker {
    fn run(mut self, commands: Receiver<Command>) {
        loop {
            // Block only when there is nothing to render.
            let command = if self.running.is_empty() && self.pending.is_empty() {
                match commands.recv() {
                    Ok(c) => Some(c),
                    Err(_) => return,
                }
            } else {
                match commands.recv_timeout(Duration::ZERO) {
                    Ok(c) => Some(c),
                    Err(RecvTimeoutError::Timeout) => None,
                    Err(RecvTimeoutError::Disconnected) => return,
                }
            };
            match command {
                Some(Command::Submit(s)) => self.pending.push_back(s),
                Some(Command::Cancel(id)) => self.cancel(&id),
                Some(Command::Shutdown) => {
                    tracing::info!(running = self.running.len(), "render worker stopping");
                    self.checkpoint_all();
                    if let Some(pool) = &self.pool {
                        pool.shut_down();
                    }
                    return;
                }
                None => {}
            }
            self.start_pending();
            self.render_one_pass();
        }
    }

    /// Saves every running job's accumulation (the drain on SIGTERM), so a
    /// restart goes on where they are now.
    fn checkpoint_all(&mut self) {
        for active in &mut self.running {
            active.render.checkpoint_cluster();
            let Some(dir) = &active.job.dir else {
                continue;
            };
            let saved = active.job.write_folder(|| {
                let state = active.render.resume_state(&self.ctx)?;
                persist::write_checkpoint(dir, &state)
            });
            match saved.unwrap_or(Ok(())) {
                Ok(()) => tracing::info!(job = %active.job.id(), "checkpointed for the restart"),
                Err(e) => tracing::error!(job = %active.job.id(), "checkpoint failed: {e:#}"),
            }
        }
    }

    fn cancel(&mut self, id: &str) {
        let before = self.pending.len() + self.running.len();
        self.pending.retain(|s| s.job.id() != id);
        if let Some(i) = self.running.iter().position(|a| a.job.id() == id) {
            let mut active = self.running.remove(i).expect("found");
            // The image so far, with its planes (publish reads them for an
            // ended job), is what the cancelled job keeps.
            if let Err(e) = publish(&self.ctx, &mut active) {
                tracing::warn!(job = id, "reading the cancelled job's image: {e:#}");
            }
            active.render.abandon(RecordState::Cancelled);
            self.save_cancelled(active);
        }
        if self.pending.len() + self.running.len() < before {
            self.registry.dequeue(id);
            tracing::info!(job = id, "cancelled");
        }
    }

    /// Keeps a cancelled job's image so far on disk (and out of memory).
    fn save_cancelled(&self, active: Active) {
        let (Some(frame), Some(dir)) = (active.last_image, active.job.dir.clone()) else {
            return;
        };
        let denoised = active.job.denoised();
        let (job, results) = (active.job, self.config.results.clone());
        self.save_in_background(move || {
            match job.write_folder(|| persist::save_images(&dir, &frame, denoised.as_deref())) {
                Some(Ok(())) => {
                    results.insert(&job.id(), false, frame);
                    job.images_saved(dir);
                }
                Some(Err(e)) => {
                    tracing::error!(job = %job.id(), "saving the cancelled image: {e:#}")
                }
                None => tracing::debug!(job = %job.id(), "removed before its image was saved"),
            }
        });
    }

    /// Runs `save` on its own thread, counted in `saving` until it ends so
    /// that the drain waits for it.
    fn save_in_background(&self, save: impl FnOnce() + Send + 'static) {
        let saving = self.saving.clone();
        saving.fetch_add(1, Ordering::SeqCst);
        std::thread::spawn(move || {
            save();
            saving.fetch_sub(1, Ordering::SeqCst);
        });
    }

    fn render_one_pass(&mut self) {
        let Some(mut active) = self.running.pop_front() else {
            return;
        };
        let job = active.job.clone();
        // A failed job is dropped here, with its GPU resources.
        match guarded(&job, "rendering", || self.advance(&mut active)) {
            Some(true) => self.finish(active),
            Some(false) => self.running.push_back(active),
            None => active.render.abandon(RecordState::Failed),
        }
    }

    /// Renders one pass of `active`, publishes and denoises where due.
    /// Returns whether the job is finished.
    fn advance(&self, active: &mut Active) -> anyhow::Result<bool> {
        if let Some((camera, asked)) = active.job.take_pending_camera() {
            let waited_ms = asked.elapsed().as_secs_f64() * 1e3;
            self.move_camera(active, &camera)?;
            tracing::debug!(job = %active.job.id(), waited_ms, "camera moved: accumulation restarted");
            active.first_view_frame = Some(asked);
        }
        let before = active.render.progress();
        active.render.set_watched(active.job.watched());
        let progress = active.render.step(&self.ctx)?;
        let pixels = active.render.settings().width as u64 * active.render.settings().height as u64;
        let new_samples = (progress.spp_done - before.spp_done) as u64 * pixels;
        self.status
            .samples_total
            .fetch_add(new_samples, Ordering::Relaxed);
        if let Some(limit) = active.time_limit
            && progress.elapsed >= limit
        {
            active.render.stop_early();
        }
        let non_finite = active.render.non_finite_samples();
        if non_finite > 0 {
            anyhow::bail!(crate::render::non_finite_error(non_finite));
        }
        let finished = active.render.finished();
        let due = active
            .last_publish
            .is_none_or(|t| t.elapsed() >= active.stream_interval);
        if due || finished {
            publish(&self.ctx, active)?;
            if let Some(asked) = active.first_view_frame.take() {
                tracing::debug!(job = %active.job.id(), since_asked_ms = asked.elapsed().as_secs_f64() * 1e3, "the new view's first frame is published");
            }
            let resting = active
                .camera_moved
                .is_none_or(|t| t.elapsed() >= CAMERA_REST);
            if resting || finished {
                // A moved camera has come to rest: recorded now.
                if active.camera_moved.take().is_some()
                    && let Some(dir) = &active.job.dir
                {
                    self.checkpoints.new_camera(active.job.clone(), dir.clone());
                }
                self.checkpoint(active, finished);
            }
        } else {
            update_progress(active);
        }
        Ok(finished)
    }

    /// Restarts `active`'s accumulation from `camera`: what was published
    /// and denoised of the old view goes, and the next pass is published at
    /// once.
    fn move_camera(
        &self,
        active: &mut Active,
        camera: &crate::scene::Camera,
    ) -> anyhow::Result<()> {
        if let Source::Spread(spread) = &active.render {
            active.render = Source::Local(Box::new(spread.to_one_device(&self.ctx)?));
            tracing::info!(job = %active.job.id(), "the camera moved: the job renders on the first device from now on");
        }
        active.render.restart_with_camera(&self.ctx, camera)?;
        let settings = active.job.info().settings;
        active.checkpoints = Checkpoints::new(settings.checkpoints.as_deref());
        active.final_denoised = None;
        active.last_image = None;
        active.last_publish = None;
        active.job.restart_view();
        active.job.update(
            |i| {
                i.camera = Some(CameraSpec::of(camera));
                i.camera_moves += 1;
                i.denoised_spp = None;
                i.convergence.clear();
            },
            None,
        );
        // The record and the checkpoint keep the old view until the camera
        // rests (CheckpointWrite::NewCamera).
        active.camera_moved = Some(Instant::now());
        Ok(())
    }

    fn finish(&self, active: Active) {
        let leftovers = active.render.cluster_leftovers();
        let job = active.job;
        let frame = active.last_image.expect("published before finishing");
        let pending = active.final_denoised;
        let dir = job
            .dir
            .clone()
            .unwrap_or_else(|| persist::job_dir(&self.config.data_dir, &job.id()));
        let results = self.config.results.clone();
        let status = self.status.clone();
        // Encoding and writing run off the render thread; the job is `done`
        // once its files exist, so a restart can always serve it. While the
        // disk refuses them the image waits in memory and is tried again.
        self.save_in_background(move || {
            let denoised = pending
                .and_then(|rx| rx.recv_timeout(Duration::from_secs(120)).ok())
                .flatten();
            let mut held = false;
            let mut wait = Duration::from_millis(500);
            loop {
                let saved =
                    job.write_folder(|| persist::save_result(&dir, &job, &frame, denoised.as_deref()));
                match saved {
                    None => break,
                    Some(Ok(())) => {
                        // Viewers watching now get the same tiles from the cache.
                        results.insert(&job.id(), false, frame);
                        if let Some(d) = denoised {
                            results.insert(&job.id(), true, d);
                        }
                        job.update(|i| i.unwritten = None, None);
                        job.finish_with_result(dir);
                        // The result is on disk: the cluster's copy can go.
                        if let Some(leftovers) = leftovers {
                            leftovers.delete();
                        }
                        break;
                    }
                    Some(Err(e)) => {
                        let fault = persist::fault(&e);
                        *status.disk_fault.lock().unwrap() = Some(fault.to_owned());
                        if !held {
                            let waiting = status.unwritten_results.fetch_add(1, Ordering::SeqCst);
                            if waiting >= MAX_UNWRITTEN_RESULTS {
                                status.unwritten_results.fetch_sub(1, Ordering::SeqCst);
                                fail(&job, &format!("saving the result: {e:#}"));
                                break;
                            }
                            held = true;
                            tracing::error!(job = %job.id(), "the result waits in memory: {e:#}");
                            job.update(|i| i.unwritten = Some(fault.to_owned()), None);
                        }
                        if status.stopping.load(Ordering::SeqCst) {
                            tracing::warn!(job = %job.id(), "stopping with the result unwritten: the restart renders it again");
                            break;
                        }
                        std::thread::sleep(wait);
                        wait = (wait * 2).min(UNWRITTEN_RETRY_MAX);
                    }
                }
            }
            if held {
                status.unwritten_results.fetch_sub(1, Ordering::SeqCst);
            }
        });
    }
}

/// Runs a step of `job`'s work (`doing` names it): an error fails the
/// job, and so does a panic (a bug, or a wgpu error no error scope caught,
/// which wgpu raises as a panic), so that the worker renders on with the
/// other jobs instead of dying with this one.
fn guarded<T>(job: &Job, doing: &str, step: impl FnOnce() -> anyhow::Result<T>) -> Option<T> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(step)) {
        Ok(Ok(value)) => Some(value),
        Ok(Err(e)) => {
            fail(job, &format!("{e:#}"));
            None
        }
        Err(panic) => {
            let what = crate::panic_message(&*panic);
            tracing::error!(job = %job.id(), "internal error while {doing}: {what}");
            fail(job, &format!("internal error while {doing}: {what}"));
            None
        }
    }
}

fn fail(job: &Job, message: &str) {
    tracing::warn!(job = %job.id(), "job failed: {message}");
    job.set_state(JobState::Failed, Some(message.to_owned()));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::server::jobs::tests::queued_job;

    /// A job whose work panics fails with the panic's message; the worker
    /// goes on, and another job's step runs and returns its value.
    #[test]
    fn a_job_that_panics_fails_alone() {
        let (job, other) = (queued_job(), queued_job());
        let out: Option<()> = guarded(&job, "rendering", || panic!("index 9 out of bounds"));
        assert_eq!(out, None);
        let info = job.info();
        assert_eq!(info.state, JobState::Failed);
        assert_eq!(
            info.error.as_deref(),
            Some("internal error while rendering: index 9 out of bounds")
        );
        let formatted: Option<()> = guarded(&other, "starting", || panic!("pass {}", 3));
        assert_eq!(formatted, None);
        assert_eq!(
            other.info().error.as_deref(),
            Some("internal error while starting: pass 3")
        );
        let third = queued_job();
        assert_eq!(guarded(&third, "rendering", || Ok(7)), Some(7));
        assert_eq!(third.state(), JobState::Queued);
        let failed: Option<()> = guarded(&third, "rendering", || anyhow::bail!("device lost"));
        assert_eq!(failed, None);
        assert_eq!(third.info().error.as_deref(), Some("device lost"));
    }
}
