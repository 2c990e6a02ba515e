//! Jobs as the API sees them: settings, state, progress, and the registry the
//! HTTP handlers and the render worker share.

use crate::render::IntegratorKind;
use crate::render::adaptive::ActiveTiles;
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::SystemTime;
use std::time::{Duration, Instant};
use tokio::sync::watch;

pub use super::frame::{Frame, encode_png_fast};

pub type JobId = String;

/// `settings` of a job. Every key is optional; unknown keys are rejected.
#[derive(Clone, Debug, Default, Deserialize, Serialize, PartialEq, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JobSettings {
    #[serde(skip_serializing_if = "Option::is_none")]
    pub width: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub height: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spp: Option<u32>,
    /// The job ends at whichever of `spp` and this comes first.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub time_limit_s: Option<f64>,
    /// Largest number of scattering events (as the CLI's --max-depth).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub max_depth: Option<u32>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub integrator: Option<IntegratorKind>,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seed: Option<u32>,
    /// One of the scene's cameras (glTF), by index or name, or a camera
    /// written out (a job record's `camera`); default: the first.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<crate::scene::CameraChoice>,
    /// Sample counts at which the image is denoised besides the end, in
    /// any order (default 1, 4, 16, 64, ...; `[]`: only at the end).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub checkpoints: Option<Vec<u32>>,
    /// Edge of the square PNG tiles streamed over the WebSocket (default 64).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tile_size: Option<u32>,
    /// Least time between two streamed versions of the image (default 250).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stream_interval_ms: Option<u64>,
    /// Adaptive sampling: 16x16 tiles stop once their estimated relMSE is
    /// at most this (`spp` and `time_limit_s` stay upper bounds).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub noise_threshold: Option<f32>,
    /// Samples every pixel takes before its tile may stop (default 16;
    /// only with `noise_threshold`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub min_spp: Option<u32>,
    /// What `noise_threshold` bounds: `tiles` (default: every tile's
    /// estimate, even noise) or `image` (the image's estimated relMSE,
    /// reached with the fewest samples).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptive_goal: Option<crate::render::adaptive::AdaptiveGoal>,
    /// Tile side of adaptive sampling in pixels: 16 (default) or 8 (saves
    /// more samples, and stops more tiles early on lucky samples: a slight
    /// dark bias in heavy-tailed scenes; docs/benchmarks.md).
    #[schema(example = 16)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptive_tile: Option<u32>,
    /// What lights the scene: `scene` (the file's own light), `studio` (the
    /// studio environment in place of the file's environment and lights)
    /// or `both`; default: the file's, and for glTF the loader's measured
    /// choice (its warning says which and why).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub lighting: Option<crate::scene::Lighting>,
    /// One of the scene's material variants (glTF KHR_materials_variants),
    /// by name (a job's `variants` lists them); default: the primitives'
    /// own materials.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub variant: Option<String>,
}

/// `tile_size` unless set: the edge of the streamed PNG tiles.
pub const DEFAULT_TILE_SIZE: u32 = 64;
/// `stream_interval_ms` unless set.
pub const DEFAULT_STREAM_INTERVAL_MS: u64 = 250;

impl JobSettings {
    /// The streamed tiles' edge.
    pub fn tile_size(&self) -> u32 {
        self.tile_size.unwrap_or(DEFAULT_TILE_SIZE)
    }

    /// The least time between two streamed versions of the image.
    pub fn stream_interval(&self) -> std::time::Duration {
        std::time::Duration::from_millis(
            self.stream_interval_ms
                .unwrap_or(DEFAULT_STREAM_INTERVAL_MS),
        )
    }

    /// Every key of `settings` (a test holds it to the struct), for the
    /// errors that name a misspelt one.
    pub const KEYS: &[&str] = &[
        "width",
        "height",
        "spp",
        "time_limit_s",
        "max_depth",
        "integrator",
        "seed",
        "camera",
        "checkpoints",
        "tile_size",
        "stream_interval_ms",
        "noise_threshold",
        "min_spp",
        "adaptive_goal",
        "adaptive_tile",
        "lighting",
        "variant",
    ];
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum JobState {
    Queued,
    Running,
    Done,
    Failed,
    Cancelled,
}

impl JobState {
    pub fn is_terminal(self) -> bool {
        matches!(
            self,
            JobState::Done | JobState::Failed | JobState::Cancelled
        )
    }

    pub fn as_str(self) -> &'static str {
        match self {
            JobState::Queued => "queued",
            JobState::Running => "running",
            JobState::Done => "done",
            JobState::Failed => "failed",
            JobState::Cancelled => "cancelled",
        }
    }
}

/// The job JSON of the API.
#[derive(Clone, Debug, Serialize, Deserialize, utoipa::ToSchema)]
pub struct JobInfo {
    pub id: JobId,
    pub state: JobState,
    /// 1-based place in the queue while queued.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub queue_position: Option<usize>,
    pub width: u32,
    pub height: u32,
    pub spp_done: u32,
    pub spp_target: u32,
    pub elapsed_ms: u64,
    pub samples_per_second: f64,
    pub scene_format: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub error: Option<String>,
    /// What the scene loader approximated or skipped.
    pub warnings: Vec<crate::scene::Warning>,
    /// The scene's material variants (glTF KHR_materials_variants), which
    /// `settings.variant` chooses among.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub variants: Vec<String>,
    /// The denoiser run at checkpoints (settings.checkpoints and the end).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub denoiser: Option<String>,
    /// The integrator running the job now (`auto` settles after its trial passes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub integrator: Option<IntegratorKind>,
    /// Samples per pixel of the newest denoised checkpoint.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub denoised_spp: Option<u32>,
    /// Under adaptive sampling: tiles still sampled, samples spent and the
    /// estimated relMSE at the last check.
    #[schema(value_type = Option<Object>)]
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub adaptive: Option<crate::render::AdaptiveStats>,
    /// The camera the image renders from: the scene's (as settings.camera
    /// chose it, or the automatic framing), or where `PATCH` moved it. The
    /// CLI renders the same image with `--camera` and this as JSON.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera: Option<crate::scene::CameraSpec>,
    /// Camera changes applied so far: tiles and frames say which view
    /// they show by this count.
    #[serde(default)]
    pub camera_moves: u32,
    /// The estimated relMSE against time of the current view, at the
    /// checkpoints and the frames read with their planes (convergence.rs).
    #[serde(default)]
    pub convergence: Vec<super::convergence::ConvergencePoint>,
    /// A finished render whose image waits in memory until the server's
    /// disk takes it: why it cannot be written yet (the state stays
    /// `running` until the files exist).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unwritten: Option<String>,
    /// A cluster job's workers rendering it now, from their claims.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub workers: Vec<WorkerRate>,
    /// Seconds since the Unix epoch.
    pub created: f64,
    pub settings: JobSettings,
}

/// A cluster worker and its measured speed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct WorkerRate {
    pub name: String,
    /// Pixel-samples per second.
    pub samples_per_second: f64,
}

/// What WebSocket viewers watch: state and progress with the newest frame.
#[derive(Clone, Debug)]
pub struct JobView {
    pub info: JobInfo,
    pub frame: Option<Arc<Frame>>,
    /// The newest denoised checkpoint.
    pub denoised: Option<Arc<Frame>>,
    /// Under adaptive sampling, which tiles still take samples.
    pub active_tiles: Option<Arc<ActiveTiles>>,
}

/// One job, shared between the handlers and the worker.
pub struct Job {
    info: Mutex<JobInfo>,
    view: watch::Sender<Arc<JobView>>,
    /// The job's folder (persist.rs), where every change of state is
    /// recorded; None for a job kept only in memory.
    pub dir: Option<PathBuf>,
    /// Where the finished job's files are, once written.
    pub result_dir: Mutex<Option<PathBuf>>,
    /// Viewers whose look reads the film's planes beyond the estimate.
    plane_viewers: Arc<AtomicUsize>,
    /// When the pixel endpoint last asked for the planes.
    planes_asked: Mutex<Option<Instant>>,
    /// A camera change the worker has yet to apply (the latest wins).
    pending_camera: Mutex<Option<(crate::scene::Camera, Instant)>>,
    /// The scene's own camera, which a reset returns to.
    scene_camera: Mutex<Option<crate::scene::Camera>>,
    /// Whether the job's folder was removed; held by every write into the
    /// folder and by its removal, so a DELETE racing a save wins.
    folder_removed: Mutex<bool>,
}

/// How long one pixel read keeps the planes published: an inspector reads
/// pixels as the pointer moves.
const PLANES_ASKED_FOR: Duration = Duration::from_secs(30);

/// A viewer's interest in the film's planes, for as long as it is held.
pub struct PlaneInterest(Option<Arc<AtomicUsize>>);

impl Drop for PlaneInterest {
    fn drop(&mut self) {
        if let Some(count) = &self.0 {
            count.fetch_sub(1, Ordering::Relaxed);
        }
    }
}

impl Job {
    /// A job kept only in memory (the worker's tests).
    #[cfg(test)]
    pub fn new(info: JobInfo) -> Arc<Job> {
        Job::build(info, None)
    }

    /// A job recorded in `dir` (persist::record_new wrote it).
    pub fn durable(info: JobInfo, dir: PathBuf) -> Arc<Job> {
        Job::build(info, Some(dir))
    }

    fn build(info: JobInfo, dir: Option<PathBuf>) -> Arc<Job> {
        let (view, _) = watch::channel(Arc::new(JobView {
            info: info.clone(),
            frame: None,
            denoised: None,
            active_tiles: None,
        }));
        Arc::new(Job {
            info: Mutex::new(info),
            view,
            dir,
            result_dir: Mutex::new(None),
            plane_viewers: Arc::default(),
            planes_asked: Mutex::new(None),
            pending_camera: Mutex::new(None),
            scene_camera: Mutex::new(None),
            folder_removed: Mutex::new(false),
        })
    }

    /// Asks the worker to render from `camera` from its next pass on.
    pub fn move_camera(&self, camera: crate::scene::Camera) {
        *self.pending_camera.lock().unwrap() = Some((camera, Instant::now()));
    }

    /// The camera change to apply, with when it was asked for.
    pub fn take_pending_camera(&self) -> Option<(crate::scene::Camera, Instant)> {
        self.pending_camera.lock().unwrap().take()
    }

    pub fn set_scene_camera(&self, camera: crate::scene::Camera) {
        *self.scene_camera.lock().unwrap() = Some(camera);
    }

    pub fn scene_camera(&self) -> Option<crate::scene::Camera> {
        self.scene_camera.lock().unwrap().clone()
    }

    /// A camera change restarted the accumulation: the denoised image and
    /// adaptive tiles of the old view go.
    pub fn restart_view(&self) {
        self.view.send_modify(|v| {
            let mut next = JobView::clone(v);
            next.denoised = None;
            next.active_tiles = None;
            *v = Arc::new(next);
        });
    }

    /// Adds a point to the convergence history of view `camera_moves`
    /// (a point of an older view is dropped).
    pub fn note_convergence(
        &self,
        camera_moves: u32,
        point: super::convergence::ConvergencePoint,
        last: bool,
    ) {
        let mut info = self.info.lock().unwrap();
        if info.camera_moves == camera_moves {
            super::convergence::admit(&mut info.convergence, point, last);
        }
    }

    /// Counts a viewer whose look needs the planes (when `wanted`) until
    /// the returned interest is dropped.
    pub fn plane_interest(&self, wanted: bool) -> PlaneInterest {
        PlaneInterest(wanted.then(|| {
            self.plane_viewers.fetch_add(1, Ordering::Relaxed);
            self.plane_viewers.clone()
        }))
    }

    /// A pixel read: the planes are published for a while.
    pub fn ask_for_planes(&self) {
        *self.planes_asked.lock().unwrap() = Some(Instant::now());
    }

    /// Whether a viewer watches the job's stream now.
    pub fn watched(&self) -> bool {
        self.view.receiver_count() > 0
    }

    /// Whether the worker should read the film's planes back with the
    /// estimate when it publishes.
    pub fn wants_planes(&self) -> bool {
        self.plane_viewers.load(Ordering::Relaxed) > 0
            || self
                .planes_asked
                .lock()
                .unwrap()
                .is_some_and(|t| t.elapsed() < PLANES_ASKED_FOR)
    }

    /// Marks the job done with its files in `dir`, and drops its images from
    /// memory: readers take them from disk (through the server's cache).
    pub fn finish_with_result(&self, dir: PathBuf) {
        *self.result_dir.lock().unwrap() = Some(dir);
        if self.set_state(JobState::Done, None) {
            self.release_frames();
        }
    }

    /// A cancelled job's image so far is in `dir`: dropped from memory.
    pub fn images_saved(&self, dir: PathBuf) {
        *self.result_dir.lock().unwrap() = Some(dir);
        self.release_frames();
    }

    fn release_frames(&self) {
        self.view.send_modify(|v| {
            *v = Arc::new(JobView {
                info: v.info.clone(),
                frame: None,
                denoised: None,
                // Small, and what viewers of the finished job still show.
                active_tiles: v.active_tiles.clone(),
            });
        });
    }

    pub fn id(&self) -> JobId {
        self.info.lock().unwrap().id.clone()
    }

    pub fn info(&self) -> JobInfo {
        self.info.lock().unwrap().clone()
    }

    pub fn state(&self) -> JobState {
        self.info.lock().unwrap().state
    }

    pub fn subscribe(&self) -> watch::Receiver<Arc<JobView>> {
        self.view.subscribe()
    }

    pub fn frame(&self) -> Option<Arc<Frame>> {
        self.view.borrow().frame.clone()
    }

    pub fn denoised(&self) -> Option<Arc<Frame>> {
        self.view.borrow().denoised.clone()
    }

    /// Publishes a denoised checkpoint of `spp` samples.
    /// Publishes adaptive sampling's tiles when they changed.
    pub fn publish_active_tiles(&self, tiles: ActiveTiles) {
        self.view.send_if_modified(|v| {
            if v.active_tiles.as_deref() == Some(&tiles) {
                return false;
            }
            let mut next = JobView::clone(v);
            next.active_tiles = Some(Arc::new(tiles));
            *v = Arc::new(next);
            true
        });
    }

    pub fn publish_denoised(&self, frame: Arc<Frame>) {
        // A denoiser still busy with the view before a camera change.
        if frame.camera_moves < self.info().camera_moves {
            return;
        }
        let spp = frame.spp;
        self.update(|i| i.denoised_spp = Some(spp), None);
        self.view.send_modify(|v| {
            let mut next = JobView::clone(v);
            next.denoised = Some(frame);
            *v = Arc::new(next);
        });
    }

    /// Runs `write` (a write into the job's folder) unless the folder was
    /// removed: None then.
    pub fn write_folder<T>(
        &self,
        write: impl FnOnce() -> anyhow::Result<T>,
    ) -> Option<anyhow::Result<T>> {
        let removed = self.folder_removed.lock().unwrap();
        (!*removed).then(write)
    }

    /// Removes the job's folder `dir` for good: no write begins after it,
    /// and none is under way while it runs.
    pub fn remove_folder(&self, dir: &std::path::Path) -> std::io::Result<()> {
        let mut removed = self.folder_removed.lock().unwrap();
        *removed = true;
        match std::fs::remove_dir_all(dir) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e),
            _ => Ok(()),
        }
    }

    /// Cancels the job once its record says so: an error (and no change)
    /// when the record cannot be written, so the API never reports a
    /// cancel that a restart would undo. Returns whether it moved.
    pub fn cancel_recorded(&self) -> anyhow::Result<bool> {
        let mut next = self.info();
        if next.state.is_terminal() {
            return Ok(false);
        }
        next.state = JobState::Cancelled;
        next.error = None;
        if let Some(dir) = &self.dir
            && let Some(written) = self.write_folder(|| super::persist::write_info(dir, &next))
        {
            written?;
        }
        Ok(self.set_state(JobState::Cancelled, None))
    }

    /// Moves the job to `state` unless it has already ended (a cancelled job
    /// stays cancelled even if its last pass completes). Returns whether it moved.
    pub fn set_state(&self, state: JobState, error: Option<String>) -> bool {
        let mut moved = false;
        self.update(
            |i| {
                if !i.state.is_terminal() {
                    i.state = state;
                    i.error = error;
                    moved = true;
                }
            },
            None,
        );
        // `done` is recorded by persist::save_result, after the images.
        if moved
            && state != JobState::Done
            && let Some(dir) = &self.dir
            && let Some(Err(e)) =
                self.write_folder(|| super::persist::write_info(dir, &self.info()))
        {
            tracing::error!(job = %self.id(), "recording the job's state: {e:#}");
        }
        moved
    }

    /// Changes the job's info and publishes it, with a new frame if given.
    pub fn update(&self, change: impl FnOnce(&mut JobInfo), frame: Option<Arc<Frame>>) {
        let info = {
            let mut info = self.info.lock().unwrap();
            change(&mut info);
            info.clone()
        };
        self.view.send_modify(|v| {
            let frame = frame.or_else(|| v.frame.clone());
            *v = Arc::new(JobView {
                info,
                frame,
                denoised: v.denoised.clone(),
                active_tiles: v.active_tiles.clone(),
            });
        });
    }
}

/// Why a job was not queued.
#[derive(Debug, PartialEq)]
pub enum QueueFull {
    Jobs,
    /// The queued scenes hold this many bytes already.
    Bytes(u64),
}

/// All jobs by id, and the queue order.
#[derive(Default)]
pub struct Registry {
    jobs: Mutex<BTreeMap<JobId, Arc<Job>>>,
    /// Queued jobs in order, with the memory their prepared scenes hold.
    queue: Mutex<VecDeque<(JobId, u64)>>,
}

impl Registry {
    pub fn insert(&self, job: Arc<Job>) {
        self.jobs.lock().unwrap().insert(job.id(), job);
    }

    pub fn get(&self, id: &str) -> Option<Arc<Job>> {
        self.jobs.lock().unwrap().get(id).cloned()
    }

    /// All jobs, oldest first.
    pub fn list(&self) -> Vec<JobInfo> {
        // The jobs lock is released before the queue's is taken (try_enqueue
        // takes them the other way round).
        let jobs: Vec<Arc<Job>> = self.jobs.lock().unwrap().values().cloned().collect();
        let mut infos: Vec<JobInfo> = jobs.iter().map(|j| self.with_position(j.info())).collect();
        infos.sort_by(oldest_first);
        infos
    }

    pub fn info(&self, job: &Job) -> JobInfo {
        self.with_position(job.info())
    }

    fn with_position(&self, mut info: JobInfo) -> JobInfo {
        if info.state == JobState::Queued {
            info.queue_position = self
                .queue
                .lock()
                .unwrap()
                .iter()
                .position(|(id, _)| *id == info.id)
                .map(|p| p + 1);
        }
        info
    }

    /// Adds a queued job whose prepared scene holds `bytes`, unless
    /// `max_queue` jobs wait already or their scenes would exceed
    /// `max_bytes`: the checks and the insertion under one lock, so
    /// concurrent submissions cannot overfill the queue.
    pub fn try_enqueue(
        &self,
        job: Arc<Job>,
        bytes: u64,
        max_queue: usize,
        max_bytes: u64,
    ) -> Result<(), QueueFull> {
        let mut queue = self.queue.lock().unwrap();
        if queue.len() >= max_queue {
            return Err(QueueFull::Jobs);
        }
        let queued: u64 = queue.iter().map(|(_, b)| b).sum();
        // One job alone is always admitted: the texel and triangle limits
        // bound it.
        if !queue.is_empty() && queued + bytes > max_bytes {
            return Err(QueueFull::Bytes(queued));
        }
        queue.push_back((job.id(), bytes));
        self.insert(job);
        Ok(())
    }

    /// Adds a restored job to the queue whatever its length (it was accepted).
    pub fn enqueue(&self, id: JobId, bytes: u64) {
        self.queue.lock().unwrap().push_back((id, bytes));
    }

    pub fn remove(&self, id: &str) -> Option<Arc<Job>> {
        self.dequeue(id);
        self.jobs.lock().unwrap().remove(id)
    }

    /// Jobs that have ended, oldest first.
    pub fn finished(&self) -> Vec<Arc<Job>> {
        let mut jobs: Vec<Arc<Job>> = self
            .jobs
            .lock()
            .unwrap()
            .values()
            .filter(|j| j.state().is_terminal())
            .cloned()
            .collect();
        jobs.sort_by(|a, b| oldest_first(&a.info(), &b.info()));
        jobs
    }

    pub fn dequeue(&self, id: &str) {
        self.queue.lock().unwrap().retain(|(q, _)| q != id);
    }

    pub fn queue_len(&self) -> usize {
        self.queue.lock().unwrap().len()
    }

    pub fn count_by_state(&self) -> BTreeMap<&'static str, usize> {
        let mut counts: BTreeMap<&'static str, usize> = [
            JobState::Queued,
            JobState::Running,
            JobState::Done,
            JobState::Failed,
            JobState::Cancelled,
        ]
        .iter()
        .map(|s| (s.as_str(), 0))
        .collect();
        for job in self.jobs.lock().unwrap().values() {
            *counts.entry(job.state().as_str()).or_default() += 1;
        }
        counts
    }
}

/// Submission order: by creation time, then id (ids are time-ordered too).
pub fn oldest_first(a: &JobInfo, b: &JobInfo) -> std::cmp::Ordering {
    a.created.total_cmp(&b.created).then(a.id.cmp(&b.id))
}

/// A new, unique, URL-safe job id (time-ordered).
pub fn new_job_id() -> JobId {
    use std::sync::atomic::{AtomicU32, Ordering};
    static COUNTER: AtomicU32 = AtomicU32::new(0);
    let micros = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap_or_default()
        .as_micros() as u64;
    let n = COUNTER.fetch_add(1, Ordering::Relaxed);
    format!("{micros:012x}{:04x}", n & 0xffff)
}

pub fn unix_seconds(t: SystemTime) -> f64 {
    t.duration_since(SystemTime::UNIX_EPOCH)
        .unwrap_or_default()
        .as_secs_f64()
}

/// PNG with the default compression: for results kept on disk.
pub fn encode_png(rgb: &image::RgbImage) -> anyhow::Result<Vec<u8>> {
    let mut out = std::io::Cursor::new(Vec::new());
    rgb.write_to(&mut out, image::ImageFormat::Png)?;
    Ok(out.into_inner())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    #[test]
    fn the_settings_keys_are_the_struct_s() {
        let every = JobSettings {
            width: Some(1),
            height: Some(1),
            spp: Some(1),
            time_limit_s: Some(1.0),
            max_depth: Some(1),
            integrator: Some(IntegratorKind::Megakernel),
            seed: Some(1),
            camera: Some(crate::scene::CameraChoice::Index(0)),
            checkpoints: Some(vec![]),
            tile_size: Some(16),
            stream_interval_ms: Some(1),
            noise_threshold: Some(0.1),
            min_spp: Some(1),
            adaptive_goal: Some(crate::render::adaptive::AdaptiveGoal::Image),
            adaptive_tile: Some(16),
            lighting: Some(crate::scene::Lighting::Studio),
            variant: Some("red".into()),
        };
        let value = serde_json::to_value(&every).unwrap();
        let mut keys: Vec<&str> = value
            .as_object()
            .unwrap()
            .keys()
            .map(|k| k.as_str())
            .collect();
        let mut expected = JobSettings::KEYS.to_vec();
        keys.sort();
        expected.sort();
        assert_eq!(keys, expected);
    }

    /// A queued 8x8 job kept in memory.
    pub(crate) fn queued_job() -> Arc<Job> {
        Job::new(JobInfo {
            id: new_job_id(),
            state: JobState::Queued,
            queue_position: None,
            width: 8,
            height: 8,
            spp_done: 0,
            spp_target: 1,
            elapsed_ms: 0,
            samples_per_second: 0.0,
            scene_format: "native".into(),
            error: None,
            warnings: Vec::new(),
            variants: Vec::new(),
            denoiser: None,
            integrator: None,
            denoised_spp: None,
            adaptive: None,
            camera: None,
            camera_moves: 0,
            convergence: Vec::new(),
            workers: Vec::new(),
            unwritten: None,
            created: 0.0,
            settings: JobSettings::default(),
        })
    }

    #[test]
    fn the_queue_refuses_beyond_its_count_and_its_bytes_but_takes_one_large_job() {
        let registry = Registry::default();
        let enqueue = |bytes| registry.try_enqueue(queued_job(), bytes, 3, 100);
        // One job alone is admitted whatever it holds.
        assert_eq!(enqueue(500), Ok(()));
        assert_eq!(enqueue(1), Err(QueueFull::Bytes(500)));
        let first = registry.list()[0].id.clone();
        registry.dequeue(&first);
        assert_eq!(enqueue(60), Ok(()));
        assert_eq!(enqueue(40), Ok(()));
        assert_eq!(enqueue(1), Err(QueueFull::Bytes(100)));
        assert_eq!(enqueue(0), Ok(()));
        assert_eq!(enqueue(0), Err(QueueFull::Jobs));
        assert_eq!(registry.queue_len(), 3);
        let listed = registry.list();
        let positions: Vec<Option<usize>> = listed.iter().map(|j| j.queue_position).collect();
        assert_eq!(positions, [None, Some(1), Some(2), Some(3)]);
    }
}
