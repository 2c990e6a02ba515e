//! `caustic worker`: pulls work units and renders their sample ranges on
//! one GPU into a film per job that stays on the GPU across the job's units
//! (gpu.rs). The film is reported (read back, stored, its units
//! acknowledged) only when something needs it: the front end asks (a
//! viewer, a checkpoint, the job's end), the queue holds no more of the
//! job, the film holds `report_seconds` of rendering, the worker moves to
//! more jobs than it keeps films for, or it stops. Until then it claims
//! what it holds every second (held.rs), so the front end neither counts
//! those units as waiting nor waits on a worker that has gone. With
//! `--simulate` one process runs many workers on simulated GPUs.

mod gpu;
mod held;
mod simulated;

use super::accumulation::Accumulation;
use super::unit::{RangeSet, RecordState, Report, Unit};
use super::{CLAIM_INTERVAL, Cluster, ClusterConfig, accumulation_object, scene_object};
use crate::render::AdapterChoice;
use anyhow::Result;
use async_nats::jetstream::consumer::PullConsumer;
use async_nats::jetstream::{AckKind, Message};
use futures_util::StreamExt;
use gpu::{CACHED_JOBS, GpuRequest, RenderError, Taken};
use held::{Film, Holdings};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};
use tokio::sync::{Notify, oneshot};

pub struct WorkerOptions {
    pub cluster: ClusterConfig,
    pub adapter: AdapterChoice,
    /// Names the worker in reports and metrics.
    pub name: String,
    /// Wall time of work to take per fetch, from the measured speed.
    pub unit_seconds: f64,
    /// Rendering a film holds at most before it is reported unasked.
    pub report_seconds: f64,
    /// Simulated GPUs in place of the adapter's (simulated.rs).
    pub simulate: Option<Simulation>,
}

/// `--simulate WORKERS --simulate-rate RATE`.
#[derive(Clone, Copy, Debug)]
pub struct Simulation {
    pub workers: usize,
    /// Pixel-samples per second of each simulated GPU.
    pub rate: f64,
}

/// The most units taken at once.
const MAX_BATCH: usize = 256;
/// Films encoded and uploaded while the next units render.
const UPLOADS: usize = 2;
/// Jobs whose films hold samples at once: one fewer than the GPU keeps
/// loaded, so loading another job never evicts a film that holds samples.
const HELD_JOBS: usize = CACHED_JOBS - 1;
/// How long an empty queue is waited on before the films are reported.
const DRY_WAIT: Duration = Duration::from_millis(300);
/// How long the next unit is waited for when nothing is held.
const IDLE_WAIT: Duration = Duration::from_secs(5);
/// How long past its expiry a pull request may go unanswered. A request
/// that reached a consumer leader as it died (a NATS server lost) is never
/// answered, and the client library waits for ever on one without expiry.
const UNANSWERED_PULL: Duration = Duration::from_secs(5);

pub async fn run(options: WorkerOptions) -> Result<()> {
    // SIGTERM ends a worker between runs: the run in hand (about
    // `unit_seconds` of work) is finished and every film reported.
    let stopping = Arc::new(AtomicBool::new(false));
    tokio::spawn({
        let stopping = stopping.clone();
        async move {
            crate::server::shutdown_signal().await;
            stopping.store(true, Ordering::SeqCst);
        }
    });
    let Some(simulation) = options.simulate else {
        let gpu = gpu::spawn(options.adapter.clone())?;
        return serve(&options, options.name.clone(), gpu, stopping).await;
    };
    let fleet = simulated::Fleet::new(&options.adapter)?;
    let options = Arc::new(options);
    let mut workers = tokio::task::JoinSet::new();
    for i in 0..simulation.workers {
        let gpu = simulated::spawn(fleet.clone(), simulation.rate)?;
        let (options, stopping) = (options.clone(), stopping.clone());
        workers.spawn(async move {
            let name = format!("{}-{i}", options.name);
            serve(&options, name, gpu, stopping).await
        });
    }
    tracing::info!(
        workers = simulation.workers,
        rate = simulation.rate,
        "simulated fleet started"
    );
    while let Some(done) = workers.join_next().await {
        done??;
    }
    Ok(())
}

/// One worker's life: pull, render, report, until SIGTERM.
async fn serve(
    options: &WorkerOptions,
    name: String,
    gpu: std::sync::mpsc::Sender<GpuRequest>,
    stopping: Arc<AtomicBool>,
) -> Result<()> {
    let cluster = Cluster::connect(options.cluster.clone()).await?;
    let consumer = cluster.unit_consumer().await?;
    tracing::info!(worker = %name, url = %options.cluster.url, "worker ready");
    let mut worker = Worker {
        cluster,
        gpu,
        name,
        unit_seconds: options.unit_seconds,
        report_seconds: options.report_seconds,
        speed: Arc::new(Mutex::new(None)),
        holdings: Arc::new(Mutex::new(Holdings::default())),
        claim_now: Arc::new(Notify::new()),
        uploads: Arc::new(tokio::sync::Semaphore::new(UPLOADS)),
        mismatched: 0,
    };
    tokio::spawn(worker.claim_loop());
    tokio::spawn(worker.report_requests());
    loop {
        if stopping.load(Ordering::SeqCst) {
            tracing::info!(worker = %worker.name, "worker stopping");
            worker.report_all().await;
            let _ = worker.uploads.acquire_many(UPLOADS as u32).await;
            return Ok(());
        }
        let due = worker.holdings.lock().unwrap().due(worker.report_seconds);
        for job in due {
            worker.report(&job).await;
        }
        let messages = match worker.pull(&consumer).await {
            Ok(m) => m,
            Err(e) => {
                tracing::warn!("fetching units: {e:#}; retrying");
                tokio::time::sleep(Duration::from_secs(1)).await;
                continue;
            }
        };
        tracing::debug!(units = messages.len(), "units fetched");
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

/// The messages of one pull request that expires after `expires`, until
/// its end or `UNANSWERED_PULL` past its expiry. Units it delivered after
/// that are redelivered after the ack wait.
async fn collect<E: std::fmt::Display>(
    messages: impl futures_util::Stream<Item = Result<Message, E>>,
    expires: Duration,
) -> Vec<Message> {
    let deadline = tokio::time::Instant::now() + expires + UNANSWERED_PULL;
    let mut messages = std::pin::pin!(messages);
    let mut got = Vec::new();
    loop {
        match tokio::time::timeout_at(deadline, messages.next()).await {
            Ok(Some(Ok(m))) => got.push(m),
            Ok(Some(Err(e))) => tracing::warn!("receiving a unit: {e}"),
            Ok(None) => return got,
            Err(_) => {
                tracing::warn!(
                    units = got.len(),
                    "a pull for units went unanswered (a NATS server lost?): pulling again"
                );
                return got;
            }
        }
    }
}

struct Worker {
    cluster: Cluster,
    gpu: std::sync::mpsc::Sender<GpuRequest>,
    name: String,
    unit_seconds: f64,
    report_seconds: f64,
    /// Measured pixel-samples per second, and the pixel-samples of one unit
    /// of the latest job.
    speed: Arc<Mutex<Option<(f64, f64)>>>,
    holdings: Arc<Mutex<Holdings>>,
    /// Wakes the claim loop to say a change at once.
    claim_now: Arc<Notify>,
    /// Permits for films being encoded and uploaded.
    uploads: Arc<tokio::sync::Semaphore>,
    /// Units dropped for disagreeing with their job's record.
    mismatched: u64,
}

impl Worker {
    /// Units to take: about `unit_seconds` of work at the measured speed.
    fn batch_size(&self) -> usize {
        match *self.speed.lock().unwrap() {
            None => 1,
            Some((per_second, per_unit)) => {
                ((self.unit_seconds * per_second / per_unit) as usize).clamp(1, MAX_BATCH)
            }
        }
    }

    /// The units waiting now; when there are none, the films are reported
    /// (the queue holds no more of their jobs: a job's end, or a lull) and
    /// the next unit to arrive is waited for (at most 5 s, so the stop flag
    /// is seen).
    async fn pull(&self, consumer: &PullConsumer) -> Result<Vec<Message>> {
        let waiting = consumer
            .fetch()
            .max_messages(self.batch_size())
            .messages()
            .await?;
        let got = collect(waiting, Duration::ZERO).await;
        if !got.is_empty() {
            return Ok(got);
        }
        let holding = !self.holdings.lock().unwrap().films.is_empty();
        if holding {
            let soon = consumer
                .batch()
                .max_messages(self.batch_size())
                .expires(DRY_WAIT)
                .messages()
                .await?;
            let got = collect(soon, DRY_WAIT).await;
            if !got.is_empty() {
                return Ok(got);
            }
            self.report_all().await;
        }
        let next = consumer
            .batch()
            .max_messages(1)
            .expires(IDLE_WAIT)
            .messages()
            .await?;
        Ok(collect(next, IDLE_WAIT).await)
    }

    /// Says what the worker holds every CLAIM_INTERVAL (and at once when
    /// woken), and keeps the units it holds from redelivery.
    fn claim_loop(&self) -> impl std::future::Future<Output = ()> + 'static {
        let (cluster, holdings, wake) = (
            self.cluster.clone(),
            self.holdings.clone(),
            self.claim_now.clone(),
        );
        let (name, speed) = (self.name.clone(), self.speed.clone());
        async move {
            let progress_every = cluster.config.ack_wait / 3;
            let mut last_progress = Instant::now();
            loop {
                tokio::select! {
                    _ = tokio::time::sleep(CLAIM_INTERVAL) => {}
                    _ = wake.notified() => {}
                }
                let rate = speed.lock().unwrap().map_or(0.0, |(r, _)| r);
                let claim = holdings.lock().unwrap().claim(&name, rate);
                if let Err(e) = cluster.publish_claim(&claim).await {
                    tracing::debug!("{e:#}");
                }
                if last_progress.elapsed() >= progress_every {
                    last_progress = Instant::now();
                    let messages = holdings.lock().unwrap().messages();
                    for m in messages {
                        let _ = m.ack_with(AckKind::Progress).await;
                    }
                }
            }
        }
    }

    /// Marks the films the front end asks for.
    fn report_requests(&self) -> impl std::future::Future<Output = ()> + 'static {
        let (cluster, holdings) = (self.cluster.clone(), self.holdings.clone());
        async move {
            loop {
                let mut requests = match cluster.report_requests().await {
                    Ok(s) => s,
                    Err(e) => {
                        tracing::warn!("subscribing to report requests: {e:#}; retrying");
                        tokio::time::sleep(Duration::from_secs(1)).await;
                        continue;
                    }
                };
                while let Some(request) = requests.next().await {
                    let job = request.subject.rsplit('.').next().unwrap_or_default();
                    if let Some(film) = holdings.lock().unwrap().films.get_mut(job) {
                        film.report_asked = true;
                    }
                }
            }
        }
    }

    async fn render_job(&mut self, job: &str, units: Vec<(Unit, Message)>) {
        let record = match self.cluster.record(job).await {
            Ok(r) => r,
            Err(e) => {
                tracing::warn!(job, "{e:#}; the units go back");
                return nak_all(units.iter().map(|(_, m)| m)).await;
            }
        };
        let Some(record) = record else {
            tracing::error!(job, "units of a job the cluster has no record of: dropped");
            return term_all(units.iter().map(|(_, m)| m)).await;
        };
        if record.state != RecordState::Running {
            tracing::info!(job, state = ?record.state, units = units.len(), "units of an ended job: dropped unrendered");
            self.forget(job).await;
            for (_, m) in &units {
                let _ = m.ack().await;
            }
            return;
        }
        // A unit renders the record's scene with the record's settings: one
        // that names others (a peer's forgery, or a stale message) is
        // dropped, so it can neither fail nor change the job. One the job's
        // checkpoint holds already (a redelivery) is done.
        let mut agreeing = Vec::with_capacity(units.len());
        for (unit, message) in units {
            if unit.digest != record.digest || unit.settings != record.settings {
                self.mismatched += 1;
                tracing::error!(
                    job,
                    s0 = unit.samples.0,
                    s1 = unit.samples.1,
                    dropped = self.mismatched,
                    "a unit whose scene or settings are not its job's record: dropped"
                );
                let _ = message.ack_with(AckKind::Term).await;
            } else if record.checkpoint.covers(unit.samples) {
                let _ = message.ack().await;
            } else {
                agreeing.push((unit, message));
            }
        }
        if agreeing.is_empty() {
            return;
        }
        agreeing.sort_by_key(|(u, _)| u.samples.0);
        let other = {
            let holdings = self.holdings.lock().unwrap();
            let held = holdings
                .films
                .iter()
                .filter(|(j, f)| j.as_str() != job && !f.ranges.is_empty())
                .count();
            (held >= HELD_JOBS)
                .then(|| holdings.oldest_other(job))
                .flatten()
        };
        if let Some(other) = other {
            self.report(&other).await;
        }
        // What the film holds or renders already is not rendered again (a
        // unit delivered twice): its message is held with the film's.
        let mut parts: Vec<(u32, u32)> = Vec::new();
        {
            let mut holdings = self.holdings.lock().unwrap();
            let film = holdings
                .films
                .entry(job.to_owned())
                .or_insert_with(|| Film::new(record.width, record.height));
            for (unit, message) in agreeing {
                let todo = film.claimed().missing(unit.samples);
                for part in &todo {
                    film.rendering.insert(*part);
                }
                parts.extend(todo);
                film.messages.push(message);
            }
        }
        self.claim_now.notify_one();
        parts.sort();
        // Contiguous parts render as one range.
        let mut runs: Vec<(u32, u32)> = Vec::new();
        for (a, b) in parts {
            match runs.last_mut() {
                Some(last) if last.1 == a => last.1 = b,
                _ => runs.push((a, b)),
            }
        }
        let template = Unit {
            job: job.to_owned(),
            digest: record.digest.clone(),
            settings: record.settings.clone(),
            samples: (0, 0),
        };
        for run in runs {
            if !self.render_run(&template, run, record.unit_spp).await {
                return;
            }
        }
    }

    /// Renders `samples` into the job's film; false when the film is gone
    /// (its units went back or the job failed).
    async fn render_run(&mut self, unit: &Unit, samples: (u32, u32), unit_spp: u32) -> bool {
        let job = unit.job.as_str();
        tracing::info!(job, s0 = samples.0, s1 = samples.1, "rendering units");
        let started = Instant::now();
        let rendered = self.render(unit, samples).await;
        let seconds = started.elapsed().as_secs_f64();
        match rendered {
            Ok(()) => {
                tracing::info!(
                    job,
                    s0 = samples.0,
                    s1 = samples.1,
                    seconds,
                    "units rendered"
                );
                let pixels = {
                    let mut holdings = self.holdings.lock().unwrap();
                    let film = holdings.films.get_mut(job).expect("rendering into a film");
                    film.rendering = RangeSet::default();
                    if film.ranges.is_empty() {
                        film.since = Instant::now();
                    }
                    film.ranges.insert(samples);
                    film.seconds += seconds;
                    film.width as f64 * film.height as f64
                };
                let rate = pixels * (samples.1 - samples.0) as f64 / seconds.max(1e-6);
                let per_unit = pixels * unit_spp as f64;
                let mut speed = self.speed.lock().unwrap();
                *speed = Some(match *speed {
                    Some((old, _)) => (0.5 * old + 0.5 * rate, per_unit),
                    None => (rate, per_unit),
                });
                true
            }
            Err(RenderError::Worker(why)) => {
                let film = self.holdings.lock().unwrap().films.remove(job);
                let Some(film) = film else { return false };
                let delivered = film
                    .messages
                    .iter()
                    .filter_map(|m| m.info().ok().map(|i| i.delivered))
                    .max()
                    .unwrap_or(1);
                if delivered < self.cluster.config.max_deliver {
                    tracing::warn!(job, "render failed here: {why}; the film's units go back");
                    nak_all(film.messages.iter()).await;
                } else {
                    self.fail(job, &film, why).await;
                }
                false
            }
            Err(RenderError::Job(why)) => {
                let film = self.holdings.lock().unwrap().films.remove(job);
                if let Some(film) = film {
                    self.fail(job, &film, why).await;
                }
                false
            }
            Err(RenderError::NeedScene) => unreachable!("render() loads the scene"),
        }
    }

    /// Reports that the job's units cannot render anywhere.
    async fn fail(&self, job: &str, film: &Film, why: String) {
        tracing::error!(job, "the job's units cannot render: {why}");
        let report = Report {
            job: job.to_owned(),
            worker: self.name.clone(),
            ranges: Some(film.claimed()),
            samples: None,
            object: None,
            error: Some(why),
            seconds: film.seconds,
            samples_per_second: 0.0,
            redelivered: film.redelivered(),
        };
        match self.cluster.publish_report(&report).await {
            Ok(()) => term_all(film.messages.iter()).await,
            Err(e) => {
                tracing::warn!(job, "reporting the failure: {e:#}");
                nak_all(film.messages.iter()).await;
            }
        }
    }

    /// Renders `samples` on the GPU thread, loading the scene if it must.
    async fn render(&self, unit: &Unit, samples: (u32, u32)) -> Result<(), RenderError> {
        let mut bundle = None;
        loop {
            let (reply, answer) = oneshot::channel();
            let request = GpuRequest::Render(Box::new(gpu::RenderRequest {
                job: unit.job.clone(),
                digest: unit.digest.clone(),
                settings: unit.settings.clone(),
                bundle: bundle.clone(),
                samples,
                reply,
            }));
            if self.gpu.send(request).is_err() {
                return Err(RenderError::Worker("the GPU thread has stopped".into()));
            }
            match answer.await {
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

    async fn report_all(&self) {
        let jobs: Vec<String> = self
            .holdings
            .lock()
            .unwrap()
            .films
            .keys()
            .cloned()
            .collect();
        for job in jobs {
            self.report(&job).await;
        }
    }

    /// Takes the job's film from the GPU and, while the next units render,
    /// stores it, reports it and acknowledges its units (or gives them back
    /// when the cluster cannot take it).
    async fn report(&self, job: &str) {
        let sent = self.holdings.lock().unwrap().send(job);
        let Some((id, film)) = sent else { return };
        if film.ranges.is_empty() {
            self.holdings.lock().unwrap().landed(id);
            return;
        }
        let (reply, answer) = oneshot::channel();
        let taken = match self.gpu.send(GpuRequest::Take {
            job: job.to_owned(),
            ranges: film.ranges.clone(),
            reply,
        }) {
            Ok(()) => answer.await.unwrap_or_else(|_| {
                Err(RenderError::Worker(
                    "the GPU thread dropped the film".into(),
                ))
            }),
            Err(_) => Err(RenderError::Worker("the GPU thread has stopped".into())),
        };
        let taken = match taken {
            Ok(s) => s,
            Err(RenderError::Worker(why) | RenderError::Job(why)) => {
                tracing::warn!(job, "reading the film back: {why}; its units go back");
                nak_all(film.messages.iter()).await;
                self.holdings.lock().unwrap().landed(id);
                return;
            }
            Err(RenderError::NeedScene) => unreachable!("a take loads nothing"),
        };
        let rate = self.speed.lock().unwrap().map_or(0.0, |(r, _)| r);
        let report = Report {
            job: job.to_owned(),
            worker: self.name.clone(),
            ranges: Some(film.ranges.clone()),
            samples: None,
            object: None,
            error: None,
            seconds: film.seconds,
            samples_per_second: rate,
            redelivered: film.redelivered(),
        };
        let ranges = film.ranges.clone();
        let permit = self
            .uploads
            .clone()
            .acquire_owned()
            .await
            .expect("the semaphore is never closed");
        let (cluster, holdings) = (self.cluster.clone(), self.holdings.clone());
        tokio::spawn(async move {
            publish_accumulation(&cluster, report, ranges, taken, &film.messages).await;
            holdings.lock().unwrap().landed(id);
            drop(permit);
        });
    }

    /// The job ended: its film is dropped unreported, its units done.
    async fn forget(&self, job: &str) {
        let film = self.holdings.lock().unwrap().films.remove(job);
        if let Some(film) = film {
            for m in &film.messages {
                let _ = m.ack().await;
            }
        }
    }
}

/// Stores a film's accumulation, reports it and acknowledges its units.
async fn publish_accumulation(
    cluster: &Cluster,
    mut report: Report,
    ranges: RangeSet,
    taken: Taken,
    messages: &[Message],
) {
    let job = report.job.clone();
    let name = accumulation_object(&job, &report.worker, &ranges);
    let bytes = match taken {
        Taken::Encoded(bytes) => bytes,
        Taken::Film(film) => {
            let accumulation = Accumulation {
                ranges: ranges.clone(),
                film,
            };
            tokio::task::spawn_blocking(move || accumulation.encode())
                .await
                .expect("encoding does not panic")
        }
    };
    let sent = async {
        cluster.put_object(&name, &bytes).await?;
        report.object = Some(name);
        cluster.publish_report(&report).await
    };
    match sent.await {
        Ok(()) => {
            for m in messages {
                crate::cluster::acknowledge(m).await;
            }
            tracing::info!(job, samples = %ranges, "film reported");
        }
        Err(e) => {
            tracing::warn!(job, "publishing the film: {e:#}; its units go back");
            nak_all(messages.iter()).await;
        }
    }
}

async fn nak_all(messages: impl Iterator<Item = &Message>) {
    for m in messages {
        let _ = m.ack_with(AckKind::Nak(Some(Duration::from_secs(1)))).await;
    }
}

async fn term_all(messages: impl Iterator<Item = &Message>) {
    for m in messages {
        let _ = m.ack_with(AckKind::Term).await;
    }
}
