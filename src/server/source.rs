//! What renders a job: this process's GPU, its device pool (every GPU of
//! the host), or the cluster's workers. The render thread treats them alike
//! (passes, frames, denoising, saving).

use super::devices::SpreadRender;
use super::remote::ClusterRender;
use crate::cluster::unit::RecordState;
use crate::output::Image;
use crate::render::GpuContext;
use crate::render::{PendingResume, Progress, RenderJob, RenderSettings, Resume};
use anyhow::Result;

pub enum Source {
    Local(Box<RenderJob>),
    Cluster(Box<ClusterRender>),
    /// Units over this host's devices (`--adapters`).
    Spread(Box<SpreadRender>),
}

impl Source {
    pub fn settings(&self) -> &RenderSettings {
        match self {
            Source::Local(r) => &r.settings,
            Source::Cluster(c) => &c.settings,
            Source::Spread(s) => &s.settings,
        }
    }

    /// Whether a viewer watches: the cluster's workers, or the pool's
    /// devices, then send their films often enough for its frames.
    pub fn set_watched(&mut self, watched: bool) {
        match self {
            Source::Cluster(c) => c.set_watched(watched),
            Source::Spread(s) => s.set_watched(watched),
            Source::Local(_) => {}
        }
    }

    /// The cluster's workers, or the pool's devices, rendering the job now.
    pub fn workers(&self) -> Vec<super::jobs::WorkerRate> {
        let workers = match self {
            Source::Cluster(c) => c.workers(),
            Source::Spread(s) => s.devices(),
            Source::Local(_) => Vec::new(),
        };
        workers
            .into_iter()
            .map(|(name, samples_per_second)| super::jobs::WorkerRate {
                name,
                samples_per_second,
            })
            .collect()
    }

    /// One pass here, or the accumulations that arrived from the cluster.
    pub fn step(&mut self, ctx: &GpuContext) -> Result<Progress> {
        match self {
            Source::Local(r) => r.step(ctx),
            Source::Cluster(c) => c.step(),
            Source::Spread(s) => s.step(),
        }
    }

    pub fn progress(&self) -> Progress {
        match self {
            Source::Local(r) => r.progress(),
            Source::Cluster(c) => c.progress(),
            Source::Spread(s) => s.progress(),
        }
    }

    pub fn finished(&self) -> bool {
        match self {
            Source::Local(r) => r.finished(),
            Source::Cluster(c) => c.finished(),
            Source::Spread(s) => s.finished(),
        }
    }

    pub fn stop_early(&mut self) {
        match self {
            Source::Local(r) => r.stop_early(),
            Source::Cluster(c) => c.stop_early(),
            Source::Spread(s) => s.stop_early(),
        }
    }

    /// Samples dropped as NaN or infinite (a worker or device fails its
    /// units instead).
    pub fn non_finite_samples(&self) -> u64 {
        match self {
            Source::Local(r) => r.non_finite_samples(),
            Source::Cluster(_) | Source::Spread(_) => 0,
        }
    }

    /// Under adaptive sampling, the tiles still taking samples.
    pub fn active_tiles(&self) -> Option<crate::render::adaptive::ActiveTiles> {
        match self {
            Source::Local(r) => r.active_tiles(),
            Source::Cluster(_) | Source::Spread(_) => None,
        }
    }

    pub fn mean(&self, ctx: &GpuContext) -> Result<Image> {
        match self {
            Source::Local(r) => r.mean(ctx),
            Source::Cluster(c) => Ok(c.mean()),
            Source::Spread(s) => Ok(s.mean()),
        }
    }

    /// Starts the accumulation again from `camera` (jobs rendered here).
    pub fn restart_with_camera(
        &mut self,
        ctx: &GpuContext,
        camera: &crate::scene::Camera,
    ) -> Result<()> {
        match self {
            Source::Local(r) => r.restart_with_camera(ctx, camera),
            Source::Cluster(_) => {
                anyhow::bail!("the cluster's workers render this job: its camera cannot move")
            }
            Source::Spread(_) => {
                anyhow::bail!(
                    "this job's units are spread over several devices: its camera cannot move"
                )
            }
        }
    }

    /// The whole accumulation: sums, squares and AOVs.
    pub fn snapshot(&self, ctx: &GpuContext) -> Result<crate::film::FilmSnapshot> {
        match self {
            Source::Local(r) => r.snapshot(ctx),
            Source::Cluster(c) => Ok(c.resume_state().film),
            Source::Spread(s) => Ok(s.resume_state().film),
        }
    }

    pub fn resume_state(&self, ctx: &GpuContext) -> Result<Resume> {
        self.begin_resume_state(ctx).wait(ctx)
    }

    /// `resume_state` without waiting for a GPU readback.
    pub fn begin_resume_state(&self, ctx: &GpuContext) -> PendingResume {
        match self {
            Source::Local(r) => r.begin_resume_state(ctx),
            Source::Cluster(c) => PendingResume::ready(c.resume_state()),
            Source::Spread(s) => PendingResume::ready(s.resume_state()),
        }
    }

    /// Saves where the job is for a restart: the cluster's record (the
    /// local checkpoint is written by the caller).
    pub fn checkpoint_cluster(&mut self) {
        if let Source::Cluster(c) = self {
            c.checkpoint_now();
        }
    }

    /// What a finished cluster job leaves in the cluster, to delete once its
    /// result is on disk.
    pub fn cluster_leftovers(&self) -> Option<super::remote::Leftovers> {
        match self {
            Source::Local(_) | Source::Spread(_) => None,
            Source::Cluster(c) => Some(c.leftovers()),
        }
    }

    /// The job ended unfinished: the cluster stops rendering it.
    pub fn abandon(&mut self, state: RecordState) {
        if let Source::Cluster(c) = self {
            c.abandon(state);
        }
    }
}
