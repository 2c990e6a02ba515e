//! A job's start: what renders it (the cluster, the device pool or this
//! worker's device), from its checkpoint where it has one.

use super::{Active, Submission, Worker, guarded};
use crate::render::{RenderJob, RenderSettings, Resume, SceneLayout};
use crate::scene::Scene;
use crate::server::devices::{SpreadRender, SpreadScene};
use crate::server::jobs::{Job, JobState};
use crate::server::remote::ClusterRender;
use crate::server::source::Source;

impl Worker {
    pub(super) fn start_pending(&mut self) {
        while self.running.len() < self.config.max_running {
            let Some(s) = self.pending.pop_front() else {
                return;
            };
            if s.job.state() == JobState::Cancelled {
                continue;
            }
            self.registry.dequeue(&s.job.id());
            let Submission {
                job,
                scene,
                layout,
                settings,
                time_limit,
                tile_size,
                stream_interval,
                checkpoints,
                resume,
                cluster,
            } = *s;
            let started = guarded(&job, "starting", || {
                self.open_source(&job, scene, layout, settings, resume.as_ref(), cluster)
            });
            let Some(render) = started else {
                continue;
            };
            let denoiser = self.denoiser.map(str::to_owned);
            let integrator = render.progress().integrator;
            job.update(
                |i| {
                    i.denoiser = denoiser;
                    i.integrator = Some(integrator);
                },
                None,
            );
            job.set_state(JobState::Running, None);
            self.running.push_back(Active {
                job: job.clone(),
                render,
                time_limit,
                tile_size,
                stream_interval,
                last_publish: None,
                last_image: None,
                seq: 0,
                checkpoints,
                final_denoised: None,
                camera_moved: None,
                first_view_frame: None,
            });
        }
    }

    /// What renders a job: the cluster, the device pool, or this device.
    fn open_source(
        &self,
        job: &Job,
        scene: Scene,
        layout: SceneLayout,
        settings: RenderSettings,
        resume: Option<&Resume>,
        cluster: Option<String>,
    ) -> anyhow::Result<Source> {
        if let Some(digest) = &cluster {
            let remote =
                self.config.remote.as_ref().ok_or_else(|| {
                    anyhow::anyhow!("a cluster job on a server without --cluster")
                })?;
            let render =
                ClusterRender::start(remote, &job.id(), digest, settings, &job.info().settings)?;
            return Ok(Source::Cluster(Box::new(render)));
        }
        // Adaptive sampling's checks read the whole film of one device, and
        // a checkpoint within a sample round resumes where it was taken.
        let spreads = settings.adaptive.is_none()
            && resume.is_none_or(|r| r.rows_done == 0 && r.adaptive.is_none());
        if let Some(pool) = &self.pool
            && spreads
        {
            let scene = SpreadScene {
                job: job.id().to_string(),
                scene,
                layout,
                settings,
                checkpoints: job.info().settings.checkpoints.clone(),
            };
            let render = SpreadRender::start(pool.clone(), scene, resume)?;
            if let Some(resume) = resume {
                tracing::info!(job = %job.id(), spp = resume.spp_done, "resumed from its checkpoint over the device pool");
            }
            return Ok(Source::Spread(Box::new(render)));
        }
        let mut render = RenderJob::from_layout(&self.ctx, &scene, &layout, settings)?;
        if let Some(resume) = resume {
            render.resume(&self.ctx, resume)?;
            tracing::info!(job = %job.id(), spp = resume.spp_done, rows = resume.rows_done, "resumed from its checkpoint");
        }
        Ok(Source::Local(Box::new(render)))
    }
}
