//! The jobs' life beyond one process: bringing recorded jobs back at
//! start-up (persist.rs has the files), and the retention of finished ones.

use super::api::{self, Prepared};
use super::jobs::{Job, JobState};
use super::worker::{Command, Submission};
use super::{App, persist};
use std::sync::Arc;
use std::time::SystemTime;

/// Registers every job of the data dir; queued and running ones are
/// prepared again and submitted, running ones from their checkpoint.
/// Returns how many jobs were found.
pub async fn restore_jobs(app: &Arc<App>) -> anyhow::Result<usize> {
    let data_dir = app.config.data_dir.clone();
    let stored = tokio::task::spawn_blocking(move || persist::load_all(&data_dir)).await?;
    let found = stored.len();
    for persist::Stored { mut info, dir } in stored {
        match info.state {
            JobState::Done => {
                let job = Job::durable(info, dir.clone());
                *job.result_dir.lock().unwrap() = Some(dir);
                app.registry.insert(job);
            }
            JobState::Failed | JobState::Cancelled => {
                let job = Job::durable(info, dir.clone());
                if persist::has_result(&dir) {
                    *job.result_dir.lock().unwrap() = Some(dir);
                }
                app.registry.insert(job);
            }
            JobState::Queued | JobState::Running => {
                let (limits, settings, folder) = (
                    app.config.limits.clone(),
                    info.settings.clone(),
                    dir.clone(),
                );
                let prepared = tokio::task::spawn_blocking(move || -> anyhow::Result<_> {
                    let (scene, files) = persist::read_submission(&folder)?;
                    let prepared = api::prepare(&limits, &scene, &files, &settings)
                        .map_err(|e| anyhow::anyhow!("{}", e.detail.message))?;
                    let submission = (scene, files);
                    let resume = match persist::read_checkpoint(&folder) {
                        Ok(r) => r,
                        Err(e) => {
                            tracing::warn!(dir = %folder.display(), "checkpoint unusable, starting over: {e:#}");
                            None
                        }
                    };
                    Ok((prepared, resume, submission))
                })
                .await?;
                // A cluster job's scene is stored again (a no-op where it is).
                let prepared = match (prepared, &app.remote) {
                    (Ok((prepared, resume, (scene, files))), Some(remote)) => remote
                        .store_submission(&scene, &files)
                        .await
                        .map(|digest| (prepared, resume, Some(digest))),
                    (Ok((prepared, resume, _)), None) => Ok((prepared, resume, None)),
                    (Err(e), _) => Err(e),
                };
                info.state = JobState::Queued;
                let id = info.id.clone();
                match prepared {
                    Ok((prepared, resume, digest)) => {
                        info.spp_done = resume.as_ref().map_or(0, |r| r.spp_done);
                        info.elapsed_ms =
                            resume.as_ref().map_or(0, |r| r.elapsed.as_millis() as u64);
                        let job = Job::durable(info.clone(), dir);
                        requeue(app, job, prepared, &info.settings, resume, digest)?;
                    }
                    Err(e) => {
                        let job = Job::durable(info, dir);
                        app.registry.insert(job.clone());
                        job.set_state(
                            JobState::Failed,
                            Some(format!("could not be restored after a restart: {e:#}")),
                        );
                    }
                }
                tracing::info!(job = %id, "restored");
            }
        }
    }
    Ok(found)
}

fn requeue(
    app: &App,
    job: Arc<Job>,
    prepared: Prepared,
    settings: &super::JobSettings,
    resume: Option<crate::render::Resume>,
    digest: Option<String>,
) -> anyhow::Result<()> {
    if let Some(dir) = &job.dir {
        persist::write_info(dir, &job.info())?;
    }
    app.registry.insert(job.clone());
    app.registry.enqueue(job.id(), prepared.memory_bytes());
    app.send(Command::Submit(Box::new(
        Submission::new(job, prepared, settings, resume).on_cluster(digest),
    )))
    .map_err(|e| anyhow::anyhow!("{}", e.detail.message))
}

/// Applies the retention policy now and then until the server stops.
pub async fn housekeeping(app: Arc<App>, mut stop: tokio::sync::watch::Receiver<bool>) {
    loop {
        let app2 = app.clone();
        if let Err(e) = tokio::task::spawn_blocking(move || apply_retention(&app2)).await {
            tracing::error!("retention: {e}");
        }
        tokio::select! {
            _ = tokio::time::sleep(app.config.retention.check_every) => {}
            _ = stop.changed() => return,
        }
    }
}

/// How often the data directory's probe is written.
const DISK_PROBE_EVERY: std::time::Duration = std::time::Duration::from_secs(2);

/// Writes a probe file into the data directory every `DISK_PROBE_EVERY`:
/// while it fails (a full or read-only disk) readiness is 503, and the
/// first write that succeeds again clears it.
pub async fn watch_disk(app: Arc<App>, mut stop: tokio::sync::watch::Receiver<bool>) {
    loop {
        let probe = app.config.data_dir.join("probe");
        let written =
            tokio::task::spawn_blocking(move || persist::write_atomic(&probe, b"caustic\n")).await;
        let fault = match written {
            Ok(Ok(())) => None,
            Ok(Err(e)) => {
                tracing::debug!("the data directory's probe: {e:#}");
                Some(persist::fault(&e).to_owned())
            }
            Err(e) => Some(format!("the disk probe panicked: {e}")),
        };
        let was = std::mem::replace(&mut *app.status.disk_fault.lock().unwrap(), fault.clone());
        match (was.is_some(), &fault) {
            (false, Some(why)) => tracing::error!("the data directory cannot be written: {why}"),
            (true, None) => tracing::info!("the data directory can be written again"),
            _ => {}
        }
        tokio::select! {
            _ = tokio::time::sleep(DISK_PROBE_EVERY) => {}
            _ = stop.changed() => return,
        }
    }
}

/// Deletes the oldest finished jobs beyond the count and byte limits, and
/// those older than the age limit. Returns the ids removed.
pub fn apply_retention(app: &App) -> Vec<String> {
    let policy = &app.config.retention;
    let finished = app.registry.finished();
    let now = api_now();
    let sizes: Vec<u64> = finished
        .iter()
        .map(|j| j.dir.as_deref().map_or(0, persist::folder_bytes))
        .collect();
    let (mut count, mut bytes) = (finished.len(), sizes.iter().sum::<u64>());
    let mut removed = Vec::new();
    for (job, size) in finished.iter().zip(sizes) {
        let too_old = policy
            .max_age
            .is_some_and(|age| now - job.info().created > age.as_secs_f64());
        if !(count > policy.max_jobs || bytes > policy.max_bytes || too_old) {
            continue;
        }
        let id = job.id();
        remove_job(app, &id);
        count -= 1;
        bytes -= size;
        removed.push(id);
    }
    if !removed.is_empty() {
        tracing::info!(
            count = removed.len(),
            "finished jobs removed by the retention policy"
        );
    }
    removed
}

/// Forgets a job and deletes its folder.
pub fn remove_job(app: &App, id: &str) {
    if let Some(job) = app.registry.remove(id) {
        app.results.forget(id);
        if let Some(dir) = &job.dir
            && let Err(e) = job.remove_folder(dir)
        {
            tracing::error!(job = id, "deleting {}: {e}", dir.display());
        }
    }
}

fn api_now() -> f64 {
    super::jobs::unix_seconds(SystemTime::now())
}
