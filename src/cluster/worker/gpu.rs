//! The worker's GPU thread: one film per job it renders, kept across the
//! job's units and read back only when the worker reports it (mod.rs).
//! The loaded scene, BVH and pipelines stay with the film, so a job's
//! later units cost no reload.

use crate::cluster::bundle;
use crate::cluster::unit::RangeSet;
use crate::film::FilmSnapshot;
use crate::render::{AdapterChoice, GpuContext, RenderJob};
use crate::server::{JobSettings, Limits};
use anyhow::Result;
use std::sync::Arc;
use tokio::sync::oneshot;

/// Jobs kept loaded on the GPU (scene buffers, film, integrator).
pub const CACHED_JOBS: usize = 3;

/// Why a run could not be rendered.
pub enum RenderError {
    /// The GPU thread has not loaded this job: send the scene bundle.
    NeedScene,
    /// The scene or its settings cannot render anywhere: the job fails.
    Job(String),
    /// This worker failed (a device error, a panic): another may succeed.
    /// The job's film is gone with what it held.
    Worker(String),
}

/// Adds samples [first, end) of every pixel to the job's film.
pub struct RenderRequest {
    pub job: String,
    pub digest: String,
    pub settings: JobSettings,
    pub bundle: Option<Arc<Vec<u8>>>,
    pub samples: (u32, u32),
    pub reply: oneshot::Sender<Result<(), RenderError>>,
}

pub enum GpuRequest {
    Render(Box<RenderRequest>),
    /// Reads the job's film (holding `ranges`) back and clears it.
    Take {
        job: String,
        ranges: RangeSet,
        reply: oneshot::Sender<Result<Taken, RenderError>>,
    },
}

/// A film taken from a GPU.
pub enum Taken {
    Film(FilmSnapshot),
    /// A simulated GPU's accumulation, encoded already (simulated.rs).
    Encoded(Vec<u8>),
}

struct Loaded {
    job: String,
    digest: String,
    settings: JobSettings,
    render: RenderJob,
    /// Whether the film holds samples not yet taken: such a job is never
    /// evicted (the worker holds at most CACHED_JOBS - 1 films).
    holds: bool,
}

pub fn spawn(adapter: AdapterChoice) -> Result<std::sync::mpsc::Sender<GpuRequest>> {
    let ctx = GpuContext::new(&adapter)?;
    tracing::info!(adapter = %ctx.adapter_name(), "GPU ready");
    let (tx, rx) = std::sync::mpsc::channel::<GpuRequest>();
    std::thread::Builder::new()
        .name("caustic-worker-gpu".into())
        .spawn(move || {
            // Most recently used first.
            let mut cache: Vec<Loaded> = Vec::new();
            for request in rx {
                serve(&ctx, &mut cache, request);
            }
        })?;
    Ok(tx)
}

fn serve(ctx: &GpuContext, cache: &mut Vec<Loaded>, request: GpuRequest) {
    match request {
        GpuRequest::Render(request) => {
            let RenderRequest {
                job,
                digest,
                settings,
                bundle,
                samples,
                reply,
            } = *request;
            let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                render(ctx, cache, &job, &digest, &settings, bundle, samples)
            }))
            .unwrap_or_else(|panic| {
                Err(RenderError::Worker(format!(
                    "internal error: {}",
                    crate::panic_message(&*panic)
                )))
            });
            // A failed run may have left part of itself in the film: the
            // film goes (its units are rendered again) and the job reloads.
            if matches!(result, Err(RenderError::Worker(_) | RenderError::Job(_))) {
                cache.retain(|l| l.job != job);
            }
            let _ = reply.send(result);
        }
        GpuRequest::Take { job, reply, .. } => {
            let taken = match cache.iter_mut().find(|l| l.job == job) {
                None => Err(RenderError::Worker(format!(
                    "no film of job {job} is loaded"
                ))),
                Some(loaded) => {
                    let film = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                        loaded.render.take_film(ctx)
                    }));
                    match film {
                        Ok(Ok(film)) => {
                            loaded.holds = false;
                            Ok(Taken::Film(film))
                        }
                        Ok(Err(e)) => Err(RenderError::Worker(format!("{e:#}"))),
                        Err(panic) => Err(RenderError::Worker(format!(
                            "internal error: {}",
                            crate::panic_message(&*panic)
                        ))),
                    }
                }
            };
            if taken.is_err() {
                cache.retain(|l| l.job != job);
            }
            let _ = reply.send(taken);
        }
    }
}

fn render(
    ctx: &GpuContext,
    cache: &mut Vec<Loaded>,
    job: &str,
    digest: &str,
    settings: &JobSettings,
    bundle: Option<Arc<Vec<u8>>>,
    samples: (u32, u32),
) -> Result<(), RenderError> {
    let found = cache
        .iter()
        .position(|l| l.job == job && l.digest == digest && l.settings == *settings);
    let index = match found {
        Some(i) => i,
        None => {
            let Some(bundle) = bundle else {
                return Err(RenderError::NeedScene);
            };
            let render = load(ctx, digest, settings, &bundle)?;
            cache.retain(|l| l.job != job);
            if cache.len() >= CACHED_JOBS {
                let Some(evict) = cache.iter().rposition(|l| !l.holds) else {
                    return Err(RenderError::Worker(format!(
                        "every one of the {CACHED_JOBS} loaded jobs holds samples"
                    )));
                };
                cache.remove(evict);
            }
            cache.insert(
                0,
                Loaded {
                    job: job.to_owned(),
                    digest: digest.to_owned(),
                    settings: settings.clone(),
                    render,
                    holds: false,
                },
            );
            0
        }
    };
    let loaded = &mut cache[index];
    let non_finite = loaded
        .render
        .add_range(ctx, samples)
        .map_err(|e| RenderError::Worker(format!("{e:#}")))?;
    loaded.holds = true;
    if non_finite > 0 {
        return Err(RenderError::Job(crate::render::non_finite_error(
            non_finite,
        )));
    }
    let used = cache.remove(index);
    cache.insert(0, used);
    Ok(())
}

pub(super) fn load(
    ctx: &GpuContext,
    digest: &str,
    settings: &JobSettings,
    bundle: &[u8],
) -> Result<RenderJob, RenderError> {
    let (scene, files) =
        bundle::decode(bundle, digest).map_err(|e| RenderError::Job(format!("{e:#}")))?;
    // The front end checked the scene against its limits already.
    let limits = Limits {
        max_texture_bytes: u64::MAX / 4,
        max_triangles: usize::MAX,
        ..Limits::default()
    };
    let prepared = crate::server::prepare(&limits, &scene, &files, settings)
        .map_err(|e| RenderError::Job(e.detail.message))?;
    RenderJob::from_layout(ctx, &prepared.scene, &prepared.layout, prepared.settings)
        .map_err(|e| RenderError::Worker(format!("{e:#}")))
}
