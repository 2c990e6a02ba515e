//! `caustic worker`: pulls work units, renders their sample ranges on one
//! GPU and publishes the accumulations. The GPU lives on a thread of its
//! own (as in the server); the async side talks to NATS, and while a render
//! runs it tells JetStream the units are in progress so they are not
//! delivered to another worker. The loaded scene, BVH and pipelines stay
//! cached per (scene digest, settings), so a job's later units cost no reload.

use super::accumulation::Accumulation;
use super::unit::{RecordState, Report, Unit};
use super::{Cluster, ClusterConfig, accumulation_object, bundle, scene_object};
use crate::render::RenderJob;
use crate::render::{AdapterChoice, GpuContext};
use crate::server::{JobSettings, Limits};
use anyhow::Result;
use async_nats::jetstream::consumer::PullConsumer;
use async_nats::jetstream::{AckKind, Message};
use futures_util::StreamExt;
use std::collections::VecDeque;
use std::sync::Arc;
use std::time::{Duration, Instant};
use tokio::sync::oneshot;

pub struct WorkerOptions {
    pub cluster: ClusterConfig,
    pub adapter: AdapterChoice,
    /// Names the worker in reports and metrics.
    pub name: String,
    /// Wall time of work to take per fetch, from the measured speed.
    pub unit_seconds: f64,
}

/// Jobs kept loaded on the GPU (scene buffers, film, integrator).
const CACHED_JOBS: usize = 2;
/// The most units taken at once.
const MAX_BATCH: usize = 256;
/// Runs encoded and uploaded while the next renders.
const UPLOADS: usize = 2;

/// Why a run could not be rendered.
enum RenderError {
    /// The GPU thread has not loaded this scene: send the bundle.
    NeedScene,
    /// The scene or its settings cannot render anywhere: the job fails.
    Job(String),
    /// This worker failed (a device error, a panic): another may succeed.
    Worker(String),
}

struct RenderRequest {
    digest: String,
    settings: JobSettings,
    bundle: Option<Arc<Vec<u8>>>,
    samples: (u32, u32),
    reply: oneshot::Sender<Result<Accumulation, RenderError>>,
}

pub async fn run(options: WorkerOptions) -> Result<()> {
    let cluster = Cluster::connect(options.cluster.clone()).await?;
    let gpu = spawn_gpu_thread(options.adapter.clone())?;
    let consumer = cluster.unit_consumer().await?;
    tracing::info!(worker = %options.name, url = %options.cluster.url, "worker ready");
    let mut worker = Worker {
        cluster,
        gpu,
        name: options.name,
        unit_seconds: options.unit_seconds,
        speed: None,
        uploads: Arc::new(tokio::sync::Semaphore::new(UPLOADS)),
        mismatched: 0,
    };
    // SIGTERM ends the worker between runs: the run in hand (about
    // `unit_seconds` of work) is finished and reported, nothing is dropped.
    let stopping = Arc::new(std::sync::atomic::AtomicBool::new(false));
    tokio::spawn({
        let stopping = stopping.clone();
        async move {
            crate::server::shutdown_signal().await;
            stopping.store(true, std::sync::atomic::Ordering::SeqCst);
        }
    });
    loop {
        if stopping.load(std::sync::atomic::Ordering::SeqCst) {
            tracing::info!(worker = %worker.name, "worker stopping");
            // The runs being uploaded are reported first.
            let _ = worker.uploads.acquire_many(UPLOADS as u32).await;
            return Ok(());
        }
        let want = worker.batch_size();
        let messages = match pull(&consumer, want).await {
            Ok(m) => m,
            Err(e) => {
                tracing::warn!("fetching units: {e:#}; retrying");
                tokio::time::sleep(Duration::from_secs(1)).await;
                continue;
            }
        };
        let mut units = Vec::new();
        for message in messages {
            match Unit::parse(&message.payload) {
                Ok(unit) => units.push((unit, message)),
                Err(e) => {
                    tracing::error!(subject = %message.subject, "dropping a message: {e:#}");
                    let _ = message.ack_with(AckKind::Term).await;
                }
            }
        }
        while !units.is_empty() {
            let job = units[0].0.job.clone();
            let (mine, rest): (Vec<_>, Vec<_>) = units.into_iter().partition(|(u, _)| u.job == job);
            units = rest;
            worker.render_job(&job, mine).await;
        }
    }
}

/// Up to `want` units: those waiting now, else the next one to arrive
/// (waiting at most 5 s, so the stop flag is seen).
async fn pull(consumer: &PullConsumer, want: usize) -> Result<Vec<Message>> {
    let waiting = consumer.fetch().max_messages(want).messages().await?;
    let got = collect(waiting).await;
    if !got.is_empty() {
        return Ok(got);
    }
    let next = consumer
        .batch()
        .max_messages(1)
        .expires(Duration::from_secs(5))
        .messages()
        .await?;
    Ok(collect(next).await)
}

async fn collect<E: std::fmt::Display>(
    messages: impl futures_util::Stream<Item = Result<Message, E>>,
) -> Vec<Message> {
    let mut messages = std::pin::pin!(messages);
    let mut got = Vec::new();
    while let Some(message) = messages.next().await {
        match message {
            Ok(m) => got.push(m),
            Err(e) => tracing::warn!("receiving a unit: {e}"),
        }
    }
    got
}

struct Worker {
    cluster: Cluster,
    gpu: std::sync::mpsc::Sender<RenderRequest>,
    name: String,
    unit_seconds: f64,
    /// Measured pixel-samples per second, and the pixel-samples of one unit
    /// of the latest job.
    speed: Option<(f64, f64)>,
    /// Permits for accumulations being encoded and uploaded.
    uploads: Arc<tokio::sync::Semaphore>,
    /// Units dropped for disagreeing with their job's record.
    mismatched: u64,
}

impl Worker {
    /// Units to take: about `unit_seconds` of work at the measured speed.
    fn batch_size(&self) -> usize {
        match self.speed {
            None => 1,
            Some((per_second, per_unit)) => {
                ((self.unit_seconds * per_second / per_unit) as usize).clamp(1, MAX_BATCH)
            }
        }
    }

    async fn render_job(&mut self, job: &str, units: Vec<(Unit, Message)>) {
        let record = match self.cluster.record(job).await {
            Ok(r) => r,
            Err(e) => {
                tracing::warn!(job, "{e:#}; the units go back");
                return nak_all(&units).await;
            }
        };
        let Some(record) = record else {
            tracing::error!(job, "units of a job the cluster has no record of: dropped");
            return term_all(&units).await;
        };
        if record.state != RecordState::Running {
            tracing::info!(job, state = ?record.state, units = units.len(), "units of an ended job: dropped unrendered");
            for (_, m) in &units {
                let _ = m.ack().await;
            }
            return;
        }
        // A unit renders the record's scene with the record's settings: one
        // that names others (a peer's forgery, or a stale message) is
        // dropped, so it can neither fail nor change the job.
        let mut agreeing = Vec::with_capacity(units.len());
        for (unit, message) in units {
            if unit.digest == record.digest && unit.settings == record.settings {
                agreeing.push((unit, message));
            } else {
                self.mismatched += 1;
                tracing::error!(
                    job,
                    s0 = unit.samples.0,
                    s1 = unit.samples.1,
                    dropped = self.mismatched,
                    "a unit whose scene or settings are not its job's record: dropped"
                );
                let _ = message.ack_with(AckKind::Term).await;
            }
        }
        let mut units = agreeing;
        units.sort_by_key(|(u, _)| u.samples.0);
        // Runs of contiguous units with the same scene render as one range.
        let mut runs: Vec<Vec<(Unit, Message)>> = Vec::new();
        for (unit, message) in units {
            match runs.last_mut() {
                Some(run)
                    if run.last().is_some_and(|(u, _)| {
                        u.samples.1 == unit.samples.0
                            && u.digest == unit.digest
                            && u.settings == unit.settings
                    }) =>
                {
                    run.push((unit, message))
                }
                _ => runs.push(vec![(unit, message)]),
            }
        }
        for run in runs {
            self.render_run(job, run).await;
        }
    }

    async fn render_run(&mut self, job: &str, run: Vec<(Unit, Message)>) {
        let first = &run[0].0;
        let samples = (first.samples.0, run.last().expect("a run").0.samples.1);
        let delivered = run
            .iter()
            .filter_map(|(_, m)| m.info().ok().map(|i| i.delivered))
            .max()
            .unwrap_or(1);
        let redelivered: u32 = run
            .iter()
            .filter_map(|(_, m)| m.info().ok().map(|i| (i.delivered - 1).max(0) as u32))
            .sum();
        tracing::info!(job, s0 = samples.0, s1 = samples.1, "rendering units");
        let started = Instant::now();
        let rendered = self.render(first, samples, &run).await;
        let seconds = started.elapsed().as_secs_f64();
        let mut report = Report {
            job: job.to_owned(),
            worker: self.name.clone(),
            samples,
            object: None,
            error: None,
            seconds,
            samples_per_second: 0.0,
            redelivered,
        };
        match rendered {
            Ok(accumulation) => {
                tracing::info!(
                    job,
                    s0 = samples.0,
                    s1 = samples.1,
                    seconds,
                    "units rendered"
                );
                let pixels = (accumulation.film.width * accumulation.film.height) as f64;
                let per_unit = pixels * (first.samples.1 - first.samples.0) as f64;
                let rate = pixels * (samples.1 - samples.0) as f64 / seconds.max(1e-6);
                self.speed = Some(match self.speed {
                    Some((old, _)) => (0.5 * old + 0.5 * rate, per_unit),
                    None => (rate, per_unit),
                });
                report.samples_per_second = rate;
                // Encoding and uploading overlap the next render; at most
                // UPLOADS at once bound the memory they hold.
                let permit = self
                    .uploads
                    .clone()
                    .acquire_owned()
                    .await
                    .expect("the semaphore is never closed");
                let cluster = self.cluster.clone();
                tokio::spawn(async move {
                    publish_accumulation(&cluster, report, accumulation, &run).await;
                    drop(permit);
                });
            }
            Err(RenderError::Worker(why)) if delivered < self.cluster.config.max_deliver => {
                tracing::warn!(job, "render failed here: {why}; the units go back");
                nak_all(&run).await;
            }
            Err(RenderError::Worker(why) | RenderError::Job(why)) => {
                tracing::error!(job, "the job's units cannot render: {why}");
                report.error = Some(why);
                match self.cluster.publish_report(&report).await {
                    Ok(()) => term_all(&run).await,
                    Err(e) => {
                        tracing::warn!(job, "reporting the failure: {e:#}");
                        nak_all(&run).await;
                    }
                }
            }
            Err(RenderError::NeedScene) => unreachable!("render() loads the scene"),
        }
    }

    /// Renders `samples` on the GPU thread, loading the scene if it must,
    /// while telling JetStream the run's units are in progress.
    async fn render(
        &self,
        unit: &Unit,
        samples: (u32, u32),
        run: &[(Unit, Message)],
    ) -> Result<Accumulation, RenderError> {
        let mut bundle = None;
        loop {
            let (reply, answer) = oneshot::channel();
            let request = RenderRequest {
                digest: unit.digest.clone(),
                settings: unit.settings.clone(),
                bundle: bundle.clone(),
                samples,
                reply,
            };
            if self.gpu.send(request).is_err() {
                return Err(RenderError::Worker("the GPU thread has stopped".into()));
            }
            let mut answer = std::pin::pin!(answer);
            let mut beat = tokio::time::interval(self.cluster.config.ack_wait / 3);
            beat.tick().await;
            let result = loop {
                tokio::select! {
                    result = &mut answer => break result,
                    _ = beat.tick() => for (_, m) in run {
                        let _ = m.ack_with(AckKind::Progress).await;
                    },
                }
            };
            match result {
                Err(_) => {
                    return Err(RenderError::Worker(
                        "the GPU thread dropped the unit".into(),
                    ));
                }
                Ok(Err(RenderError::NeedScene)) if bundle.is_none() => {
                    let object = scene_object(&unit.digest);
                    match self.cluster.get_object(&object).await {
                        Ok(Some(bytes)) => bundle = Some(Arc::new(bytes)),
                        Ok(None) => {
                            return Err(RenderError::Job(format!(
                                "the cluster holds no scene with digest {}",
                                unit.digest
                            )));
                        }
                        Err(e) => return Err(RenderError::Worker(format!("{e:#}"))),
                    }
                }
                Ok(other) => return other,
            }
        }
    }
}

/// Stores a run's accumulation, reports it and acknowledges its units
/// (or gives them back when the cluster cannot take it).
async fn publish_accumulation(
    cluster: &Cluster,
    mut report: Report,
    accumulation: Accumulation,
    run: &[(Unit, Message)],
) {
    let (job, samples) = (report.job.clone(), report.samples);
    let name = accumulation_object(&job, samples);
    let bytes = tokio::task::spawn_blocking(move || accumulation.encode())
        .await
        .expect("encoding does not panic");
    let sent = async {
        cluster.put_object(&name, &bytes).await?;
        report.object = Some(name);
        cluster.publish_report(&report).await
    };
    match sent.await {
        Ok(()) => {
            for (_, m) in run {
                if let Err(e) = m.double_ack().await {
                    tracing::warn!(job, "acknowledging a unit: {e}");
                }
            }
            tracing::debug!(job, s0 = samples.0, s1 = samples.1, "units reported");
        }
        Err(e) => {
            tracing::warn!(job, "publishing the accumulation: {e:#}; the units go back");
            nak_all(run).await;
        }
    }
}

async fn nak_all(run: &[(Unit, Message)]) {
    for (_, m) in run {
        let _ = m.ack_with(AckKind::Nak(Some(Duration::from_secs(1)))).await;
    }
}

async fn term_all(run: &[(Unit, Message)]) {
    for (_, m) in run {
        let _ = m.ack_with(AckKind::Term).await;
    }
}

fn spawn_gpu_thread(adapter: AdapterChoice) -> Result<std::sync::mpsc::Sender<RenderRequest>> {
    let ctx = GpuContext::new(&adapter)?;
    tracing::info!(adapter = %ctx.adapter_name(), "GPU ready");
    let (tx, rx) = std::sync::mpsc::channel::<RenderRequest>();
    std::thread::Builder::new()
        .name("caustic-worker-gpu".into())
        .spawn(move || {
            let mut cache: VecDeque<((String, JobSettings), RenderJob)> = VecDeque::new();
            for request in rx {
                let result = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                    render_on_gpu(&ctx, &mut cache, &request)
                }))
                .unwrap_or_else(|panic| {
                    // The job may hold half-written GPU state: start it afresh.
                    cache.retain(|(k, _)| k.0 != request.digest || k.1 != request.settings);
                    Err(RenderError::Worker(format!(
                        "internal error: {}",
                        crate::panic_message(&*panic)
                    )))
                });
                let _ = request.reply.send(result);
            }
        })?;
    Ok(tx)
}

fn render_on_gpu(
    ctx: &GpuContext,
    cache: &mut VecDeque<((String, JobSettings), RenderJob)>,
    request: &RenderRequest,
) -> Result<Accumulation, RenderError> {
    let key = (request.digest.clone(), request.settings.clone());
    let index = match cache.iter().position(|(k, _)| *k == key) {
        Some(i) => i,
        None => {
            let Some(bundle) = &request.bundle else {
                return Err(RenderError::NeedScene);
            };
            let (scene, files) = bundle::decode(bundle, &request.digest)
                .map_err(|e| RenderError::Job(format!("{e:#}")))?;
            // The front end checked the scene against its limits already.
            let limits = Limits {
                max_texture_bytes: u64::MAX / 4,
                max_triangles: usize::MAX,
                ..Limits::default()
            };
            let prepared = crate::server::prepare(&limits, &scene, &files, &request.settings)
                .map_err(|e| RenderError::Job(e.detail.message))?;
            let job =
                RenderJob::from_layout(ctx, &prepared.scene, &prepared.layout, prepared.settings)
                    .map_err(|e| RenderError::Worker(format!("{e:#}")))?;
            if cache.len() >= CACHED_JOBS {
                cache.pop_back();
            }
            cache.push_front((key, job));
            0
        }
    };
    let job = &mut cache[index].1;
    let (film, non_finite) = job
        .render_range(ctx, request.samples)
        .map_err(|e| RenderError::Worker(format!("{e:#}")))?;
    if non_finite > 0 {
        return Err(RenderError::Job(crate::render::non_finite_error(
            non_finite,
        )));
    }
    Ok(Accumulation {
        samples: request.samples,
        film,
    })
}
