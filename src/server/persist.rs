//! Jobs on disk, so that no accepted work is lost on a restart (graceful or
//! `kill -9`): `DATA_DIR/jobs/ID/` holds
//!
//! - `job.json`: the job's record (JobInfo), rewritten on every change of
//!   state; its presence makes the folder a job;
//! - `scene` and `assets/...`: the submission as uploaded, parsed again on
//!   restart;
//! - `checkpoint.bin`: a running job's accumulation (the film's sums, second
//!   moments and AOVs) with its place in the sample schedule, written at its
//!   denoising checkpoints and when the server drains;
//! - `image.png`, `image.exr` (and the denoised pair): the result.
//!
//! Every file is written to a temporary name, fsynced, renamed over the old
//! one and the folder fsynced, so a crash at any point leaves the previous
//! good version readable. `crash_point` lets tests abort the process between
//! those steps.

use super::jobs::{Frame, Job, JobInfo, JobState};
use crate::film::FilmSnapshot;
use crate::output::Tonemap;
use crate::render::Resume;
use crate::render::adaptive::{AdaptiveResume, AdaptiveStats};
use crate::scene::assets::Uploads;
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};

pub const PNG: &str = "image.png";
pub const EXR: &str = "image.exr";
pub const DENOISED_PNG: &str = "image.denoised.png";
pub const DENOISED_EXR: &str = "image.denoised.exr";
/// The film's planes beside the image (variance, AOVs, samples): a
/// finished job's viewers and inspector read them (frame::FramePlanes).
pub const PLANES_EXR: &str = "planes.exr";
const INFO: &str = "job.json";
const SCENE: &str = "scene";
const ASSETS: &str = "assets";
const CHECKPOINT: &str = "checkpoint.bin";
/// Version 2 adds adaptive sampling's state after the header; version 1
/// checkpoints (written before it) still restore.
const CHECKPOINT_MAGIC: &[u8; 8] = b"cstckpt2";
const CHECKPOINT_MAGIC_V1: &[u8; 8] = b"cstckpt1";

pub fn job_dir(data_dir: &Path, id: &str) -> PathBuf {
    data_dir.join("jobs").join(id)
}

/// Aborts the process at the named point when `CAUSTIC_CRASH_AT` names it:
/// the fault-injection hook of the durability tests (`kill -9` at a chosen
/// instant). Unset, it costs one cached lookup.
pub fn crash_point(name: &str) {
    static AT: std::sync::OnceLock<Option<String>> = std::sync::OnceLock::new();
    let at = AT.get_or_init(|| std::env::var("CAUSTIC_CRASH_AT").ok());
    if at.as_deref() == Some(name) {
        eprintln!("caustic: crashing at `{name}` (CAUSTIC_CRASH_AT)");
        std::process::abort();
    }
}

/// The fault-injection hook of the disk tests: while the file that
/// `CAUSTIC_DISK_FULL_WHILE` names exists, every write fails as it does on
/// a full disk. Unset, it costs one cached lookup.
fn injected_disk_fault() -> std::io::Result<()> {
    static WHILE: std::sync::OnceLock<Option<PathBuf>> = std::sync::OnceLock::new();
    let flag = WHILE.get_or_init(|| std::env::var_os("CAUSTIC_DISK_FULL_WHILE").map(PathBuf::from));
    match flag {
        Some(flag) if flag.exists() => Err(std::io::Error::new(
            std::io::ErrorKind::StorageFull,
            "no space left on device (CAUSTIC_DISK_FULL_WHILE)",
        )),
        _ => Ok(()),
    }
}

/// Writes `bytes` to `path` so that a crash leaves either the old file or
/// the new one, never a torn one.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    write_atomic_via(path, bytes, path.parent().context("a parent folder")?)
}

/// `write_atomic` with the temporary file in `scratch` (on the same file
/// system): uploads are written through the job's folder, where no upload
/// lives, so no uploaded name can be taken for a temporary file.
fn write_atomic_via(path: &Path, bytes: &[u8], scratch: &Path) -> Result<()> {
    use std::io::Write;
    injected_disk_fault()?;
    let name = path.file_name().context("a file name")?.to_string_lossy();
    let tmp = scratch.join(format!(".{name}.tmp"));
    let mut file =
        std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?;
    file.write_all(bytes)
        .and_then(|_| file.sync_all())
        .with_context(|| format!("writing {}", tmp.display()))?;
    drop(file);
    crash_point(&format!("before-rename:{name}"));
    std::fs::rename(&tmp, path).with_context(|| format!("renaming onto {}", path.display()))?;
    let folder = path.parent().context("a parent folder")?;
    if folder != scratch {
        sync_dir(scratch)?;
    }
    sync_dir(folder)
}

/// The data directory's lock, held while a server uses it: a second
/// server on the same directory would render and rewrite the same jobs.
pub struct DataDirLock {
    _held: std::fs::File,
}

/// Takes the data directory's lock (`DATA_DIR/lock`, an advisory `flock`
/// that the kernel releases when the process ends, `kill -9` included).
pub fn lock_data_dir(data_dir: &Path) -> Result<DataDirLock> {
    use std::io::{Read, Seek, Write};
    use std::os::fd::AsRawFd;
    let path = data_dir.join("lock");
    let mut file = std::fs::OpenOptions::new()
        .read(true)
        .write(true)
        .create(true)
        .truncate(false)
        .open(&path)
        .with_context(|| format!("opening {}", path.display()))?;
    // SAFETY: flock on a descriptor this function owns.
    if unsafe { libc::flock(file.as_raw_fd(), libc::LOCK_EX | libc::LOCK_NB) } != 0 {
        let mut holder = String::new();
        let _ = file.read_to_string(&mut holder);
        bail!(
            "another caustic server (process {}) uses the data dir {}: give each server its own --data-dir",
            holder.trim(),
            data_dir.display()
        );
    }
    file.set_len(0)?;
    file.rewind()?;
    write!(file, "{}", std::process::id())?;
    Ok(DataDirLock { _held: file })
}

/// What went wrong with the disk, in words a client may read (no paths).
pub fn fault(e: &anyhow::Error) -> &'static str {
    use std::io::ErrorKind;
    let io = e.chain().find_map(|c| c.downcast_ref::<std::io::Error>());
    match io.map(std::io::Error::kind) {
        Some(ErrorKind::StorageFull | ErrorKind::QuotaExceeded) => "the server's disk is full",
        Some(ErrorKind::ReadOnlyFilesystem) => "the server's disk is read-only",
        Some(ErrorKind::PermissionDenied) => "the server may not write its data directory",
        _ => "the server's disk failed",
    }
}

fn sync_dir(dir: &Path) -> Result<()> {
    std::fs::File::open(dir)
        .and_then(|d| d.sync_all())
        .with_context(|| format!("syncing {}", dir.display()))
}

/// Records an accepted job: its submission first, its record last, so a
/// folder with a `job.json` always has the scene it names.
pub fn record_new(dir: &Path, info: &JobInfo, scene: &[u8], files: &Uploads) -> Result<()> {
    write_submission(dir, scene, files)?;
    write_info(dir, info)
}

fn write_submission(dir: &Path, scene: &[u8], files: &Uploads) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    write_atomic(&dir.join(SCENE), scene)?;
    for (name, bytes) in &files.0 {
        // Names passed confined_path: relative, without `..`.
        let path = dir.join(ASSETS).join(name);
        std::fs::create_dir_all(path.parent().expect("under assets/"))?;
        write_atomic_via(&path, bytes, dir)?;
    }
    Ok(())
}

pub fn write_info(dir: &Path, info: &JobInfo) -> Result<()> {
    write_atomic(&dir.join(INFO), &serde_json::to_vec_pretty(info)?)
}

/// The submission of a job recorded by `record_new`.
pub fn read_submission(dir: &Path) -> Result<(Vec<u8>, Uploads)> {
    let scene = std::fs::read(dir.join(SCENE))
        .with_context(|| format!("reading {}", dir.join(SCENE).display()))?;
    let mut files = Uploads::default();
    let root = dir.join(ASSETS);
    let mut stack = vec![root.clone()];
    while let Some(folder) = stack.pop() {
        let Ok(entries) = std::fs::read_dir(&folder) else {
            continue;
        };
        for entry in entries.flatten() {
            let path = entry.path();
            if path.is_dir() {
                stack.push(path);
            } else {
                // Every file here is an upload (temporary files live in
                // the job's folder), `.hidden.bin` included.
                let key = path
                    .strip_prefix(&root)
                    .expect("under assets/")
                    .to_string_lossy()
                    .replace('\\', "/");
                files.0.insert(key, std::fs::read(&path)?);
            }
        }
    }
    Ok((scene, files))
}

/// Writes the final images, then the record as `done`.
pub fn save_result(dir: &Path, job: &Job, frame: &Frame, denoised: Option<&Frame>) -> Result<()> {
    save_images(dir, frame, denoised)?;
    crash_point("result-before-record");
    let mut info = job.info();
    info.state = JobState::Done;
    write_info(dir, &info)?;
    // The result supersedes the accumulation.
    let _ = std::fs::remove_file(dir.join(CHECKPOINT));
    Ok(())
}

/// Writes a job's images (a cancelled job's image so far, or the result).
pub fn save_images(dir: &Path, frame: &Frame, denoised: Option<&Frame>) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let encode_png = |image: &crate::output::Image| {
        super::jobs::encode_png(&image.to_srgb8(0.0, Tonemap::default()))
    };
    write_atomic(&dir.join(PNG), &encode_png(&frame.image)?)?;
    write_atomic(&dir.join(EXR), &frame.image.encode_exr()?)?;
    if let Some(planes) = &frame.planes {
        let bytes = planes.encode_exr(frame.image.width, frame.image.height)?;
        write_atomic(&dir.join(PLANES_EXR), &bytes)?;
    }
    if let Some(d) = denoised {
        write_atomic(&dir.join(DENOISED_PNG), &encode_png(&d.image)?)?;
        write_atomic(&dir.join(DENOISED_EXR), &d.image.encode_exr()?)?;
    }
    Ok(())
}

/// A job found on disk at start-up.
pub struct Stored {
    pub info: JobInfo,
    pub dir: PathBuf,
}

/// Every job under `data_dir`, oldest first. Unreadable folders are
/// skipped with a warning (never deleted: an operator may want them).
pub fn load_all(data_dir: &Path) -> Vec<Stored> {
    let Ok(entries) = std::fs::read_dir(data_dir.join("jobs")) else {
        return Vec::new();
    };
    let mut jobs = Vec::new();
    for entry in entries.flatten() {
        let dir = entry.path();
        if !dir.is_dir() || dir.extension().is_some() {
            continue; // a save of an older version interrupted
        }
        let bytes = match std::fs::read(dir.join(INFO)) {
            // Never accepted (a crash before its record) or half removed:
            // no client was told of it.
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                match std::fs::remove_dir_all(&dir) {
                    Ok(()) => tracing::info!("{}: no job.json, removed", dir.display()),
                    Err(e) => tracing::warn!("{}: no job.json, not removed: {e}", dir.display()),
                }
                continue;
            }
            other => other,
        };
        let read = bytes
            .map_err(anyhow::Error::from)
            .and_then(|b| Ok(serde_json::from_slice::<JobInfo>(&b)?));
        match read {
            Ok(info) if info.state == JobState::Done && !has_result(&dir) => {
                tracing::warn!(
                    "{}: done but its images are missing, skipped",
                    dir.display()
                )
            }
            Ok(info) => jobs.push(Stored { info, dir }),
            Err(e) => tracing::warn!("{}: unreadable job ({e:#}), skipped", dir.display()),
        }
    }
    jobs.sort_by(|a, b| super::jobs::oldest_first(&a.info, &b.info));
    jobs
}

pub fn has_result(dir: &Path) -> bool {
    dir.join(PNG).exists() && dir.join(EXR).exists()
}

/// Bytes of every file in the job's folder.
pub fn folder_bytes(dir: &Path) -> u64 {
    let mut total = 0;
    let mut stack = vec![dir.to_path_buf()];
    while let Some(folder) = stack.pop() {
        for entry in std::fs::read_dir(&folder).into_iter().flatten().flatten() {
            match entry.metadata() {
                Ok(m) if m.is_dir() => stack.push(entry.path()),
                Ok(m) => total += m.len(),
                Err(_) => {}
            }
        }
    }
    total
}

/// Saves a running job's accumulation and its place in the schedule.
/// The job's accumulation was thrown away (a camera change): a restart
/// must not resume from the old one.
pub fn forget_checkpoint(dir: &Path) -> Result<()> {
    match std::fs::remove_file(dir.join(CHECKPOINT)) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(e.into()),
        _ => Ok(()),
    }
}

pub fn write_checkpoint(dir: &Path, resume: &Resume) -> Result<()> {
    let s = &resume.film;
    let mut out = Vec::with_capacity(48 + (s.sum.len() * 2 + s.aov.len()) * 16);
    out.extend_from_slice(CHECKPOINT_MAGIC);
    for word in [s.width, s.height, resume.spp_done, resume.rows_done] {
        out.extend_from_slice(&word.to_le_bytes());
    }
    out.extend_from_slice(&(resume.elapsed.as_nanos() as u64).to_le_bytes());
    out.extend_from_slice(&(s.aov.len() as u64).to_le_bytes());
    let adaptive = resume
        .adaptive
        .as_ref()
        .map(encode_adaptive)
        .unwrap_or_default();
    out.extend_from_slice(&(adaptive.len() as u64).to_le_bytes());
    out.extend_from_slice(&adaptive);
    for part in [&s.sum, &s.sum_sq, &s.aov] {
        out.extend_from_slice(bytemuck::cast_slice(part));
    }
    write_atomic(&dir.join(CHECKPOINT), &out)
}

/// The checkpoint of the job in `dir`, if one was written.
pub fn read_checkpoint(dir: &Path) -> Result<Option<Resume>> {
    let bytes = match std::fs::read(dir.join(CHECKPOINT)) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => return Err(e).context("reading the checkpoint"),
    };
    decode_checkpoint(&bytes).map(Some)
}

/// Adaptive sampling's part: next check, the stats' counters, then the
/// tile estimates.
fn encode_adaptive(a: &AdaptiveResume) -> Vec<u8> {
    let mut out = Vec::with_capacity(48 + 4 * a.tile_errors.len());
    let s = &a.stats;
    for word in [
        a.next_check,
        s.tiles,
        s.active_tiles,
        s.active_pixels,
        s.checks,
    ] {
        out.extend_from_slice(&word.to_le_bytes());
    }
    out.extend_from_slice(&[0; 4]);
    out.extend_from_slice(&s.samples_spent.to_le_bytes());
    out.extend_from_slice(&s.estimated_rel_mse.to_le_bytes());
    out.extend_from_slice(bytemuck::cast_slice(&a.tile_errors));
    out
}

fn decode_adaptive(bytes: &[u8]) -> Result<AdaptiveResume> {
    if bytes.len() < 40 || !bytes.len().is_multiple_of(4) {
        bail!("the checkpoint's adaptive sampling state is truncated");
    }
    let word = |i: usize| u32::from_le_bytes(bytes[4 * i..4 * i + 4].try_into().unwrap());
    let long = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
    let stats = AdaptiveStats {
        tiles: word(1),
        active_tiles: word(2),
        active_pixels: word(3),
        checks: word(4),
        samples_spent: long(24),
        estimated_rel_mse: f64::from_bits(long(32)),
    };
    let tile_errors: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes[40..]);
    if tile_errors.len() != stats.tiles as usize {
        bail!("the checkpoint's adaptive sampling state does not match its tile count");
    }
    Ok(AdaptiveResume {
        tile_errors,
        next_check: word(0),
        stats,
    })
}

fn decode_checkpoint(bytes: &[u8]) -> Result<Resume> {
    let version = match bytes.get(..8) {
        Some(m) if m == CHECKPOINT_MAGIC => 2,
        Some(m) if m == CHECKPOINT_MAGIC_V1 => 1,
        _ => bail!("not a caustic checkpoint"),
    };
    let header = if version == 2 { 48 } else { 40 };
    if bytes.len() < header {
        bail!("the checkpoint is truncated");
    }
    let word = |i: usize| u32::from_le_bytes(bytes[8 + 4 * i..12 + 4 * i].try_into().unwrap());
    let long = |at: usize| u64::from_le_bytes(bytes[at..at + 8].try_into().unwrap());
    let (width, height, spp_done, rows_done) = (word(0), word(1), word(2), word(3));
    let elapsed = std::time::Duration::from_nanos(long(24));
    let aov_len = long(32) as usize;
    let pixels = width as usize * height as usize;
    let (adaptive, floats) = if version == 2 {
        let len = long(40) as usize;
        if bytes.len() < header + len {
            bail!("the checkpoint is truncated");
        }
        let adaptive = (len > 0)
            .then(|| decode_adaptive(&bytes[header..header + len]))
            .transpose()?;
        (adaptive, &bytes[header + len..])
    } else {
        (None, &bytes[header..])
    };
    if floats.len() != (2 * pixels + aov_len) * 16 || rows_done >= height.max(1) {
        bail!("the checkpoint is truncated or does not match its header");
    }
    let vec4s: Vec<[f32; 4]> = bytemuck::pod_collect_to_vec(floats);
    Ok(Resume {
        film: FilmSnapshot {
            width,
            height,
            sum: vec4s[..pixels].to_vec(),
            sum_sq: vec4s[pixels..2 * pixels].to_vec(),
            aov: vec4s[2 * pixels..].to_vec(),
        },
        spp_done,
        rows_done,
        elapsed,
        adaptive,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_checkpoint_reads_back_as_written_and_a_torn_one_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let film = FilmSnapshot {
            width: 3,
            height: 2,
            sum: (0..6).map(|i| [i as f32, 1.0, 2.0, 4.0]).collect(),
            sum_sq: (0..6).map(|i| [i as f32 * 2.0, 1.0, 4.0, 0.0]).collect(),
            aov: (0..12).map(|i| [i as f32; 4]).collect(),
        };
        let resume = Resume {
            film,
            spp_done: 4,
            rows_done: 1,
            elapsed: std::time::Duration::from_millis(1234),
            adaptive: Some(AdaptiveResume {
                tile_errors: vec![0.5, 1e-4],
                next_check: 20,
                stats: AdaptiveStats {
                    tiles: 2,
                    active_tiles: 1,
                    active_pixels: 3,
                    samples_spent: 77,
                    estimated_rel_mse: 0.25,
                    checks: 2,
                },
            }),
        };
        write_checkpoint(dir.path(), &resume).unwrap();
        let back = read_checkpoint(dir.path()).unwrap().unwrap();
        assert_eq!(back.film.sum, resume.film.sum);
        assert_eq!(back.film.sum_sq, resume.film.sum_sq);
        assert_eq!(back.film.aov, resume.film.aov);
        assert_eq!((back.spp_done, back.rows_done), (4, 1));
        assert_eq!(back.elapsed, resume.elapsed);
        assert_eq!(back.adaptive, resume.adaptive);
        let bytes = std::fs::read(dir.path().join(CHECKPOINT)).unwrap();
        assert!(decode_checkpoint(&bytes[..bytes.len() - 4]).is_err());
        assert!(decode_checkpoint(b"cstckpt0").is_err());
    }

    /// A job checkpointed by a version before adaptive sampling resumes.
    #[test]
    fn a_version_1_checkpoint_still_reads() {
        let dir = tempfile::tempdir().unwrap();
        let resume = Resume {
            film: FilmSnapshot {
                width: 1,
                height: 1,
                sum: vec![[1.0, 2.0, 3.0, 4.0]],
                sum_sq: vec![[1.0; 4]],
                aov: vec![[0.5; 4]; 2],
            },
            spp_done: 4,
            rows_done: 0,
            elapsed: std::time::Duration::from_millis(5),
            adaptive: None,
        };
        write_checkpoint(dir.path(), &resume).unwrap();
        let v2 = std::fs::read(dir.path().join(CHECKPOINT)).unwrap();
        // Version 1: its magic, and no length of an adaptive part.
        let v1 = [CHECKPOINT_MAGIC_V1.as_slice(), &v2[8..40], &v2[48..]].concat();
        let back = decode_checkpoint(&v1).unwrap();
        assert_eq!((back.film.sum, back.spp_done), (resume.film.sum, 4));
        assert!(back.adaptive.is_none());
    }

    #[test]
    fn a_submission_reads_back_with_its_nested_assets() {
        let dir = tempfile::tempdir().unwrap();
        let mut files = Uploads::default();
        files.0.insert("textures/a.png".into(), vec![1, 2, 3]);
        files.0.insert("model.bin".into(), vec![4]);
        // Names a temporary file once had: uploads like any other.
        files.0.insert(".model.bin.tmp".into(), vec![5]);
        files.0.insert(".hidden/.a.bin".into(), vec![6]);
        write_submission(dir.path(), b"{}", &files).unwrap();
        let (scene, back) = read_submission(dir.path()).unwrap();
        assert_eq!(scene, b"{}");
        assert_eq!(back.0, files.0);
    }
}
