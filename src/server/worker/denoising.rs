//! Checkpoints: when (`Checkpoints`), and what runs off the render thread
//! so that a checkpoint never delays the next pass (a viewer moving the
//! camera waits for that pass): the render thread only submits the film's
//! copy; the checkpoint thread waits for it, saves it for a restart, adds
//! the job's convergence point and hands it to the denoiser thread (Intel
//! OIDN, else the a-trous filter on the GPU: `choose_denoiser`).

use super::{Active, SessionStatus, Worker};
use crate::denoise::{Atrous, AtrousSettings};
use crate::render::{GpuContext, PendingResume, Resume};
use crate::server::convergence::ConvergencePoint;
use crate::server::jobs::{Frame, Job};
use crate::server::persist;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, Sender, SyncSender, TrySendError};

/// Checkpoints waiting for the checkpoint thread; an intermediate one
/// past these is skipped (each holds a copy of the film: bounded memory).
const CHECKPOINTS_IN_FLIGHT: usize = 2;

/// When a running job's image is denoised (besides at its end): at the
/// given sample counts, or at 1, 4, 16, 64, ... spp by default.
#[derive(Clone, Debug, PartialEq)]
pub enum Checkpoints {
    Geometric { next: u32 },
    At(std::collections::VecDeque<u32>),
}

impl Checkpoints {
    pub fn new(list: Option<&[u32]>) -> Self {
        match list {
            Some(l) => Checkpoints::At(l.iter().copied().collect()),
            None => Checkpoints::Geometric { next: 1 },
        }
    }

    /// Whether `spp` samples reached a checkpoint not yet taken (taking it).
    pub(super) fn reached(&mut self, spp: u32) -> bool {
        match self {
            Checkpoints::Geometric { next } => {
                if spp < *next {
                    return false;
                }
                while *next <= spp {
                    *next = next.saturating_mul(4);
                }
                true
            }
            Checkpoints::At(list) => {
                let mut reached = false;
                while list.front().is_some_and(|&c| c <= spp) {
                    list.pop_front();
                    reached = true;
                }
                reached
            }
        }
    }
}

/// What the checkpoint thread does, in the order sent.
pub(super) enum CheckpointWork {
    Take(Box<Checkpoint>),
    /// The job's camera moved and came to rest: its checkpoint (of an
    /// older view, written before this) goes, then the record gets the
    /// camera, so that a restart never resumes one view under another.
    NewCamera(Arc<Job>, PathBuf),
}

/// A job's accumulation at a checkpoint, on its way back from the GPU.
pub(super) struct Checkpoint {
    job: Arc<Job>,
    state: PendingResume,
    /// Where to save it for a restart (not at the job's end: its result
    /// supersedes a checkpoint).
    save_to: Option<PathBuf>,
    /// The job's camera changes before it was taken.
    camera_moves: u32,
    /// The frame version of its denoised image.
    version: u64,
    tile_size: u32,
    /// The job's end: the result waits for this answer (the denoised
    /// image, or none), so its record has every convergence point.
    reply: Option<Sender<Option<Arc<Frame>>>>,
}

/// A checkpoint for the denoiser thread.
struct DenoiseRequest {
    job: Arc<Job>,
    state: Arc<Resume>,
    version: u64,
    tile_size: u32,
    camera_moves: u32,
    reply: Option<Sender<Option<Arc<Frame>>>>,
}

/// The checkpoints' denoiser: Intel OIDN (a CPU filter) or the a-trous
/// filter on the render worker's GPU.
pub(super) enum Denoiser {
    Oidn(Box<crate::denoise::oidn::Oidn>),
    Atrous(Arc<GpuContext>, Atrous),
}

impl Denoiser {
    pub(super) fn name(&self) -> &'static str {
        match self {
            Denoiser::Oidn(_) => "oidn",
            Denoiser::Atrous(..) => "atrous",
        }
    }

    fn denoise(
        &mut self,
        film: &crate::film::FilmSnapshot,
    ) -> anyhow::Result<crate::output::Image> {
        match self {
            Denoiser::Oidn(oidn) => oidn.denoise(film, crate::denoise::oidn::Quality::Balanced),
            Denoiser::Atrous(ctx, atrous) => atrous.run(ctx, film, &AtrousSettings::default()),
        }
    }
}

/// Runs `denoiser` on a thread of its own; a busy denoiser skips
/// intermediate checkpoints, the final one waits.
fn spawn_denoiser(mut denoiser: Denoiser) -> SyncSender<DenoiseRequest> {
    let (tx, rx) = std::sync::mpsc::sync_channel::<DenoiseRequest>(1);
    std::thread::Builder::new()
        .name("caustic-denoise".into())
        .spawn(move || {
            for r in rx {
                let image = match denoiser.denoise(&r.state.film) {
                    Ok(image) => image,
                    Err(e) => {
                        tracing::warn!(job = %r.job.id(), "denoising failed: {e:#}");
                        if let Some(reply) = r.reply {
                            let _ = reply.send(None);
                        }
                        continue;
                    }
                };
                let tiles = (image.width.div_ceil(r.tile_size) * image.height.div_ceil(r.tile_size))
                    as usize;
                let frame = Arc::new(
                    Frame::new(image, r.state.spp_done, r.tile_size, vec![r.version; tiles])
                        .of_camera(r.camera_moves),
                );
                r.job.publish_denoised(frame.clone());
                if let Some(reply) = r.reply {
                    let _ = reply.send(Some(frame));
                }
            }
        })
        .expect("spawning the denoiser thread");
    tx
}

/// The checkpoint thread's end of the render thread.
pub(super) struct CheckpointThread {
    work: SyncSender<CheckpointWork>,
}

impl CheckpointThread {
    /// Starts the checkpoint thread (and the denoiser's, when there is one).
    pub(super) fn spawn(ctx: Arc<GpuContext>, denoiser: Option<Denoiser>) -> Self {
        let denoiser = denoiser.map(spawn_denoiser);
        let (tx, rx) = std::sync::mpsc::sync_channel(CHECKPOINTS_IN_FLIGHT);
        std::thread::Builder::new()
            .name("caustic-checkpoints".into())
            .spawn(move || run_checkpoints(&ctx, rx, denoiser))
            .expect("spawning the checkpoint thread");
        CheckpointThread { work: tx }
    }

    /// Sends a job's end or camera record (waiting for room), or an
    /// intermediate checkpoint where there is room (else it is skipped).
    fn send(&self, work: CheckpointWork, must: bool) {
        if must {
            let _ = self.work.send(work);
            return;
        }
        if let Err(TrySendError::Full(CheckpointWork::Take(c))) = self.work.try_send(work) {
            tracing::debug!(job = %c.job.id(), "checkpoint skipped: the last ones are still being saved");
        }
    }

    pub(super) fn new_camera(&self, job: Arc<Job>, dir: PathBuf) {
        self.send(CheckpointWork::NewCamera(job, dir), true);
    }
}

/// Takes checkpoints in the order they were sent, skipping jobs that
/// ended meanwhile (their result supersedes the checkpoint) and those
/// whose camera moved since (their accumulation restarted).
fn run_checkpoints(
    ctx: &GpuContext,
    work: Receiver<CheckpointWork>,
    denoiser: Option<SyncSender<DenoiseRequest>>,
) {
    for item in work {
        let c = match item {
            CheckpointWork::Take(c) => c,
            CheckpointWork::NewCamera(job, dir) => {
                let written = job.write_folder(|| {
                    persist::forget_checkpoint(&dir)?;
                    persist::write_info(&dir, &job.info())
                });
                if let Some(Err(e)) = written {
                    tracing::error!(job = %job.id(), "recording the camera failed: {e:#}");
                }
                continue;
            }
        };
        let state = match c.state.wait(ctx) {
            Ok(state) => Arc::new(state),
            Err(e) => {
                tracing::error!(job = %c.job.id(), "reading the checkpoint back failed: {e:#}");
                continue;
            }
        };
        if c.job.info().camera_moves != c.camera_moves {
            continue;
        }
        let mean = state.film.mean();
        let variance = state.film.variance_of_mean();
        let point = ConvergencePoint {
            elapsed_ms: state.elapsed.as_millis() as u64,
            spp: state.spp_done,
            estimated_rel_mse: crate::server::view::image_relative_error(
                &mean.pixels,
                &variance.pixels,
            ),
        };
        c.job
            .note_convergence(c.camera_moves, point, c.reply.is_some());
        if let Some(dir) = &c.save_to
            && !c.job.state().is_terminal()
            && let Some(Err(e)) = c
                .job
                .write_folder(|| persist::write_checkpoint(dir, &state))
        {
            tracing::error!(job = %c.job.id(), "checkpoint failed: {e:#}");
        }
        let Some(denoiser) = &denoiser else {
            if let Some(reply) = c.reply {
                let _ = reply.send(None);
            }
            continue;
        };
        let request = DenoiseRequest {
            job: c.job,
            state,
            version: c.version,
            tile_size: c.tile_size,
            camera_moves: c.camera_moves,
            reply: c.reply,
        };
        if request.reply.is_some() {
            let _ = denoiser.send(request);
        } else {
            let _ = denoiser.try_send(request);
        }
    }
}

impl Worker {
    /// At the job's checkpoints and its end: submits the film's copy and
    /// leaves the rest to the checkpoint thread.
    pub(super) fn checkpoint(&self, active: &mut Active, finished: bool) {
        let spp = active.render.progress().spp_done;
        if spp == 0 || (!active.checkpoints.reached(spp) && !finished) {
            return;
        }
        active.seq += 1;
        let reply = finished.then(|| {
            let (tx, rx) = std::sync::mpsc::channel();
            active.final_denoised = Some(rx);
            tx
        });
        let checkpoint = Checkpoint {
            job: active.job.clone(),
            state: active.render.begin_resume_state(&self.ctx),
            save_to: if finished {
                None
            } else {
                active.job.dir.clone()
            },
            camera_moves: active.job.info().camera_moves,
            version: active.seq,
            tile_size: active.tile_size,
            reply,
        };
        self.checkpoints
            .send(CheckpointWork::Take(Box::new(checkpoint)), finished);
    }
}

/// Intel OIDN where its library loads (a CPU filter, on the denoiser's
/// thread), else the a-trous filter on the GPU.
pub(super) fn choose_denoiser(
    ctx: &Arc<GpuContext>,
    oidn: bool,
    status: &SessionStatus,
) -> Option<Denoiser> {
    let loaded = if oidn {
        crate::denoise::oidn::Oidn::load()
    } else {
        Err(anyhow::anyhow!("disabled by --no-oidn"))
    };
    match loaded {
        Ok(o) => {
            *status.oidn.lock().unwrap() = Some(Ok(o.path().display().to_string()));
            return Some(Denoiser::Oidn(Box::new(o)));
        }
        Err(e) => {
            tracing::info!("Intel OIDN unavailable, using the a-trous filter: {e:#}");
            *status.oidn.lock().unwrap() = Some(Err(format!("{e:#}")));
        }
    }
    match Atrous::new(ctx) {
        Ok(a) => Some(Denoiser::Atrous(ctx.clone(), a)),
        Err(e) => {
            tracing::warn!("no a-trous denoiser: {e:#}");
            None
        }
    }
}
