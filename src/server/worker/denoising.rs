//! Denoising at checkpoints: when (`Checkpoints`), on which denoiser (Intel
//! OIDN on a thread of its own, so the CPU filter never stalls the passes,
//! else the a-trous filter on the GPU), and the checkpoint writer that
//! saves the film beside it for a restart.

use super::{Active, Worker};
use crate::denoise::AtrousSettings;
use crate::render::Resume;
use crate::server::jobs::{Frame, Job};
use crate::server::persist;
use std::path::PathBuf;
use std::sync::Arc;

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

/// A checkpoint for the OIDN thread; `reply` gets the final one.
pub(super) struct DenoiseRequest {
    job: Arc<Job>,
    /// The checkpoint, shared with the checkpoint writer.
    snapshot: Arc<Resume>,
    spp: u32,
    tile_size: u32,
    version: u64,
    /// The job's camera changes before the snapshot was taken.
    camera_moves: u32,
    reply: Option<std::sync::mpsc::Sender<Arc<Frame>>>,
}

pub(super) fn spawn_oidn_thread(
    mut oidn: crate::denoise::oidn::Oidn,
) -> std::sync::mpsc::SyncSender<DenoiseRequest> {
    let (tx, rx) = std::sync::mpsc::sync_channel::<DenoiseRequest>(2);
    std::thread::Builder::new()
        .name("caustic-oidn".into())
        .spawn(move || {
            for r in rx {
                match oidn.denoise(&r.snapshot.film, crate::denoise::oidn::Quality::Balanced) {
                    Ok(image) => {
                        let tiles = (image.width.div_ceil(r.tile_size)
                            * image.height.div_ceil(r.tile_size))
                            as usize;
                        let frame = Arc::new(
                            Frame::new(image, r.spp, r.tile_size, vec![r.version; tiles])
                                .of_camera(r.camera_moves),
                        );
                        r.job.publish_denoised(frame.clone());
                        if let Some(reply) = r.reply {
                            let _ = reply.send(frame);
                        }
                    }
                    Err(e) => tracing::warn!(job = %r.job.id(), "OIDN failed: {e:#}"),
                }
            }
        })
        .expect("spawning the OIDN thread");
    tx
}

/// What the checkpoint writer does, in the order sent.
pub(super) enum CheckpointWrite {
    /// The job, its folder, the accumulation, and the job's camera changes
    /// before it was taken.
    Save(Arc<Job>, PathBuf, Arc<Resume>, u32),
    /// The job's camera moved and came to rest: its checkpoint (of an
    /// older view, written before this) goes, then the record gets the
    /// camera, so that a restart never resumes one view under another.
    NewCamera(Arc<Job>, PathBuf),
}

/// Writes checkpoints in the order they were taken, skipping jobs that
/// ended meanwhile (their result supersedes the checkpoint) and those
/// whose camera moved since (their accumulation restarted).
pub(super) fn spawn_checkpoint_writer() -> std::sync::mpsc::Sender<CheckpointWrite> {
    let (tx, rx) = std::sync::mpsc::channel::<CheckpointWrite>();
    std::thread::Builder::new()
        .name("caustic-checkpoints".into())
        .spawn(move || {
            for write in rx {
                let (job, written) = match write {
                    CheckpointWrite::Save(job, dir, resume, camera_moves) => {
                        if job.state().is_terminal() || job.info().camera_moves != camera_moves {
                            continue;
                        }
                        let written = persist::write_checkpoint(&dir, &resume);
                        (job, written)
                    }
                    CheckpointWrite::NewCamera(job, dir) => {
                        let written = persist::forget_checkpoint(&dir)
                            .and_then(|()| persist::write_info(&dir, &job.info()));
                        (job, written)
                    }
                };
                if let Err(e) = written {
                    tracing::error!(job = %job.id(), "checkpoint failed: {e:#}");
                }
            }
        })
        .expect("spawning the checkpoint writer");
    tx
}

impl Worker {
    /// Denoises at the job's checkpoints and at the end.
    pub(super) fn checkpoint(&self, active: &mut Active, finished: bool) -> anyhow::Result<()> {
        if self.oidn.is_none() && self.atrous.is_none() {
            return Ok(());
        }
        let spp = active.render.progress().spp_done;
        if spp == 0 || (!active.checkpoints.reached(spp) && !finished) {
            return Ok(());
        }
        let snapshot = Arc::new(active.render.resume_state(&self.ctx)?);
        if !finished && let Some(dir) = &active.job.dir {
            // Written off the render thread, in order (persist.rs).
            let moves = active.job.info().camera_moves;
            let _ = self.checkpoint_writer.send(CheckpointWrite::Save(
                active.job.clone(),
                dir.clone(),
                snapshot.clone(),
                moves,
            ));
        }
        active.seq += 1;
        if let Some(oidn) = &self.oidn {
            let reply = finished.then(|| {
                let (tx, rx) = std::sync::mpsc::channel();
                active.final_denoised = Some(rx);
                tx
            });
            let request = DenoiseRequest {
                job: active.job.clone(),
                snapshot,
                spp,
                tile_size: active.tile_size,
                version: active.seq,
                camera_moves: active.job.info().camera_moves,
                reply,
            };
            // A busy denoiser skips intermediate checkpoints; the final one waits.
            if finished {
                let _ = oidn.send(request);
            } else {
                let _ = oidn.try_send(request);
            }
            return Ok(());
        }
        let atrous = self.atrous.as_ref().expect("checked above");
        let image = atrous.run(&self.ctx, &snapshot.film, &AtrousSettings::default())?;
        let tiles = (image.width.div_ceil(active.tile_size)
            * image.height.div_ceil(active.tile_size)) as usize;
        let frame = Arc::new(
            Frame::new(image, spp, active.tile_size, vec![active.seq; tiles])
                .of_camera(active.job.info().camera_moves),
        );
        active.denoised = Some(frame.clone());
        active.job.publish_denoised(frame);
        Ok(())
    }
}
