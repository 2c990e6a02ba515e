//! Finished jobs on disk: `DATA_DIR/jobs/ID/{job.json,image.png,image.exr}`,
//! read back at start-up so a restart loses no finished work.

use super::jobs::{Frame, Job, JobInfo, JobState};
use crate::output::Tonemap;
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::sync::Arc;

pub const PNG: &str = "image.png";
pub const EXR: &str = "image.exr";
pub const DENOISED_PNG: &str = "image.denoised.png";
pub const DENOISED_EXR: &str = "image.denoised.exr";
const INFO: &str = "job.json";

fn job_dir(data_dir: &Path, id: &str) -> PathBuf {
    data_dir.join("jobs").join(id)
}

/// Writes the final image and the job JSON; returns the job's folder.
pub fn save(
    data_dir: &Path,
    job: &Job,
    frame: &Frame,
    denoised: Option<&Frame>,
) -> Result<PathBuf> {
    let mut info = job.info();
    info.state = JobState::Done;
    let dir = job_dir(data_dir, &info.id);
    let partial = dir.with_extension("partial");
    std::fs::create_dir_all(&partial).with_context(|| format!("creating {}", partial.display()))?;
    frame
        .image
        .write_png(&partial.join(PNG), 0.0, Tonemap::Aces)?;
    frame.image.write_exr(&partial.join(EXR))?;
    if let Some(d) = denoised {
        d.image
            .write_png(&partial.join(DENOISED_PNG), 0.0, Tonemap::Aces)?;
        d.image.write_exr(&partial.join(DENOISED_EXR))?;
    }
    std::fs::write(partial.join(INFO), serde_json::to_vec_pretty(&info)?)?;
    // The folder appears complete or not at all.
    std::fs::rename(&partial, &dir)
        .with_context(|| format!("moving results into {}", dir.display()))?;
    Ok(dir)
}

/// The finished jobs found under `data_dir`.
pub fn load_finished(data_dir: &Path) -> Vec<(Arc<Job>, PathBuf)> {
    let Ok(entries) = std::fs::read_dir(data_dir.join("jobs")) else {
        return Vec::new();
    };
    let mut jobs = Vec::new();
    for entry in entries.flatten() {
        let dir = entry.path();
        if dir.extension().is_some() {
            continue; // an interrupted save
        }
        let read = std::fs::read(dir.join(INFO))
            .map_err(anyhow::Error::from)
            .and_then(|b| Ok(serde_json::from_slice::<JobInfo>(&b)?));
        match read {
            Ok(info) if dir.join(PNG).exists() && dir.join(EXR).exists() => {
                jobs.push((Job::new(info), dir))
            }
            Ok(_) => tracing::warn!("{}: incomplete result, skipped", dir.display()),
            Err(e) => tracing::warn!("{}: unreadable job ({e:#}), skipped", dir.display()),
        }
    }
    jobs
}
