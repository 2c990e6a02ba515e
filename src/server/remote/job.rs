//! One cluster job on the front end: merging its accumulations by sample
//! range, keeping a window of its units on the queue, asking the workers
//! for their films when something needs them (a viewer, a checkpoint, the
//! job's end), committing its film and record, and what it leaves behind
//! when it ends.

use super::{Arrival, Delivery, MAX_REFUSALS, MAX_UNITS, MIN_UNIT_WORK, Remote, Route};
use crate::cluster::accumulation::Accumulation;
use crate::cluster::merge::MergedFilm;
use crate::cluster::unit::{JobRecord, RangeSet, RecordState, Unit};
use crate::cluster::{REPORT_SECONDS, checkpoint_object};
use crate::render::{Progress, RenderSettings, Resume};
use crate::server::JobSettings;
use anyhow::{Context, Result};
use async_nats::jetstream::Message;
use futures_util::StreamExt;
use std::collections::{HashMap, HashSet};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};

/// A finished job's record and last film in the cluster. (Scene bundles
/// stay: they are shared by every job of the same upload.)
pub struct Leftovers {
    remote: Arc<Remote>,
    job: String,
    generation: u64,
}

impl Leftovers {
    pub fn delete(self) {
        let Leftovers {
            remote,
            job,
            generation,
        } = self;
        let cluster = remote.cluster.clone();
        remote.runtime.spawn(async move {
            if generation > 0 {
                cluster
                    .delete_object(&checkpoint_object(&job, generation))
                    .await;
            }
            if let Err(e) = cluster.delete_record(&job).await {
                tracing::warn!(job, "deleting the finished job's record: {e:#}");
            }
        });
    }
}

/// The first sample the job's checkpoint lacks.
fn merged_until_gap(record: &JobRecord) -> u32 {
    record
        .checkpoint
        .missing((0, record.spp))
        .first()
        .map_or(record.spp, |gap| gap.0)
}

/// A cluster job as the render thread sees it.
pub struct ClusterRender {
    remote: Arc<Remote>,
    pub settings: RenderSettings,
    record: JobRecord,
    film: MergedFilm,
    merged: RangeSet,
    rx: Receiver<Delivery>,
    /// Reports merged since the last commit, acknowledged by the next one.
    uncommitted: Vec<(Message, String)>,
    committing: Arc<AtomicBool>,
    /// The generation of the last commit that reached the record.
    committed: Arc<AtomicU64>,
    last_commit: Instant,
    started: Instant,
    /// Samples the job ends at (lowered by a time limit).
    target: u32,
    in_flight: Arc<AtomicUsize>,
    /// Units of samples [0, published) are on the queue (or done).
    published: u32,
    /// The job's own channel, for units whose publishing failed.
    requeue: Sender<Delivery>,
    last_merge: Instant,
    /// Mean time between merges (an exponential average), in seconds.
    merge_interval: Option<f64>,
    /// When the tail was last published again.
    tail_reissued: Option<Instant>,
    /// The reports (stream sequences) whose accumulations were refused, by
    /// their ranges: a report delivered again (its ack lost while JetStream
    /// elects a leader) is not a second refusal.
    refusals: HashMap<String, HashSet<u64>>,
    /// Whether a viewer watches: the workers are asked for their films
    /// every WATCHED_REPORTS.
    watched: bool,
    /// When the workers were last asked for their films.
    last_request: Option<Instant>,
    /// When a time limit asked the job to stop: it ends with what the
    /// workers report within STOP_GRACE.
    stop_asked: Option<Instant>,
}

/// How often the workers are asked for their films while a viewer watches.
const WATCHED_REPORTS: Duration = Duration::from_millis(1500);
/// The least time between two requests for films.
const REQUEST_SPACING: Duration = Duration::from_secs(1);

/// How long a job with nothing merged yet waits before its unclaimed units
/// are published again (claimed ones are being rendered).
const FIRST_MERGE_PATIENCE: Duration = Duration::from_secs(4);
/// How long a stopped job waits for the films its workers hold.
const STOP_GRACE: Duration = Duration::from_secs(2);

impl ClusterRender {
    /// Starts a job on the cluster, or goes on with it where its record
    /// says (a restart of the front end). Blocks on NATS: call it from the
    /// render thread, not an async task.
    pub fn start(
        remote: &Arc<Remote>,
        job: &str,
        digest: &str,
        settings: RenderSettings,
        job_settings: &JobSettings,
    ) -> Result<ClusterRender> {
        let (tx, rx) = std::sync::mpsc::channel();
        let requeue = tx.clone();
        let in_flight = Arc::new(AtomicUsize::new(0));
        remote.routes.lock().unwrap().insert(
            job.to_owned(),
            Route {
                tx,
                in_flight: in_flight.clone(),
                width: settings.width,
                height: settings.height,
            },
        );
        let started = remote.runtime.block_on(Self::resume_or_create(
            remote,
            job,
            digest,
            &settings,
            job_settings,
        ));
        let (record, film) = match started {
            Ok(s) => s,
            Err(e) => {
                remote.routes.lock().unwrap().remove(job);
                // Units published before the error must not render for nothing.
                remote.runtime.block_on(async {
                    if let Ok(Some(mut record)) = remote.cluster.record(job).await {
                        record.state = RecordState::Failed;
                        let _ = remote.cluster.put_record(&record).await;
                        let _ = remote.cluster.purge_units(job).await;
                    }
                });
                return Err(e);
            }
        };
        let generation = record.generation;
        let published = merged_until_gap(&record);
        let render = ClusterRender {
            remote: remote.clone(),
            target: settings.spp,
            settings,
            merged: record.checkpoint.clone(),
            record,
            film,
            rx,
            uncommitted: Vec::new(),
            committing: Arc::new(AtomicBool::new(false)),
            committed: Arc::new(AtomicU64::new(generation)),
            last_commit: Instant::now(),
            started: Instant::now(),
            in_flight,
            // After a restart the units from the first missing sample on are
            // published again: JetStream drops those it still holds (their
            // message ids), and a unit rendered twice is merged once.
            published,
            requeue,
            last_merge: Instant::now(),
            merge_interval: None,
            tail_reissued: None,
            refusals: HashMap::new(),
            watched: false,
            last_request: None,
            stop_asked: None,
        };
        let mut render = render;
        render.top_up();
        Ok(render)
    }

    /// Units published and not merged.
    fn count_in_flight(&self) -> usize {
        let open = self
            .record
            .units()
            .take_while(|u| u.0 < self.published)
            .filter(|&u| !self.merged.covers(u))
            .count();
        self.in_flight.store(open, Ordering::Relaxed);
        open
    }

    /// Units published that no worker has claimed nor reported: those on
    /// the queue (or on their way to a worker).
    fn waiting(&self) -> usize {
        let in_hand = self.in_hand();
        self.record
            .units()
            .take_while(|u| u.0 < self.published)
            .filter(|&u| !self.merged.covers(u) && !in_hand.covers(u))
            .count()
    }

    /// What the workers claim and the reports being read, of every job.
    fn claims(&self) -> std::sync::MutexGuard<'_, super::claims::Claims> {
        self.remote.claims.lock().unwrap()
    }

    /// Samples workers claim or reports being read hold.
    fn in_hand(&self) -> RangeSet {
        self.claims().in_hand(&self.record.job)
    }

    /// Of `ranges`, what is neither merged nor in a report being read:
    /// what renders again. (Workers' claims do not count here: the claim
    /// of the worker whose film is being dropped may still name it.)
    fn unaccounted(&self, ranges: &RangeSet) -> RangeSet {
        let reported = self.claims().reported(&self.record.job);
        ranges.without(&self.merged).without(&reported)
    }

    /// The report is no longer being read (merged, dropped or refused).
    fn report_done(&self, report: u64) {
        self.claims().report_done(&self.record.job, report);
    }

    /// Units a job keeps on the queue: about two seconds of the workers'
    /// measured speed (at least two a worker), so that jobs share the
    /// workers in turn instead of one job's units queueing before another's,
    /// and a cancel or a failure leaves little on the queue.
    fn window(&self) -> usize {
        let speeds = self.remote.metrics.workers.lock().unwrap();
        let total: f64 = speeds.values().sum();
        let unit_work =
            self.settings.width as f64 * self.settings.height as f64 * self.record.unit_spp as f64;
        let floor = (2 * speeds.len()).max(4);
        ((2.0 * total / unit_work).ceil() as usize).clamp(floor, MAX_UNITS as usize)
    }

    /// Publishes the next units while fewer than a window are out.
    fn top_up(&mut self) {
        self.count_in_flight();
        let open = self.waiting();
        let window = self.window();
        if open >= window || self.published >= self.record.spp || self.finished() {
            return;
        }
        let from = self.published;
        let units: Vec<(u32, u32)> = self
            .record
            .units()
            .filter(|u| u.0 >= from)
            .take(window - open)
            .collect();
        let Some(last) = units.last() else {
            return;
        };
        tracing::debug!(job = %self.record.job, from, to = last.1, open, window, "publishing units");
        self.published = last.1;
        self.count_in_flight();
        let template = Unit {
            job: self.record.job.clone(),
            digest: self.record.digest.clone(),
            settings: self.record.settings.clone(),
            samples: (0, 0),
        };
        let (cluster, requeue) = (self.remote.cluster.clone(), self.requeue.clone());
        self.remote.runtime.spawn(async move {
            let published = futures_util::stream::iter(units.into_iter().map(|samples| {
                let unit = Unit {
                    samples,
                    ..template.clone()
                };
                let cluster = cluster.clone();
                async move { (samples, cluster.publish_unit(&unit, 0).await) }
            }))
            .buffer_unordered(64)
            .collect::<Vec<_>>()
            .await;
            for (samples, result) in published {
                if let Err(e) = result {
                    tracing::warn!(job = %template.job, "publishing a unit: {e:#}; retrying");
                    tokio::time::sleep(Duration::from_millis(500)).await;
                    let _ = requeue.send(Delivery::Again(RangeSet::of(samples)));
                }
            }
        });
    }

    async fn resume_or_create(
        remote: &Remote,
        job: &str,
        digest: &str,
        settings: &RenderSettings,
        job_settings: &JobSettings,
    ) -> Result<(JobRecord, MergedFilm)> {
        let cluster = &remote.cluster;
        let (width, height) = (settings.width, settings.height);
        let mut film = MergedFilm::new(width, height);
        let existing = cluster.record(job).await?;
        let record = match existing {
            // A finished record whose result did not reach the disk (a crash
            // in between) resumes complete.
            Some(r)
                if r.digest == digest
                    && matches!(r.state, RecordState::Running | RecordState::Finished) =>
            {
                if r.generation > 0 {
                    let bytes = cluster
                        .get_object(&checkpoint_object(job, r.generation))
                        .await?
                        .context("the job's record names a checkpoint the store does not hold")?;
                    film = MergedFilm::decode(&bytes, width, height)?;
                }
                tracing::info!(
                    job,
                    merged = r.checkpoint.total(),
                    "cluster job resumed from its record"
                );
                r
            }
            _ => {
                let pixels = width as u64 * height as u64;
                let by_work = MIN_UNIT_WORK.div_ceil(pixels) as u32;
                let unit_spp = cluster
                    .config
                    .unit_spp
                    .unwrap_or_else(|| settings.spp.div_ceil(MAX_UNITS).max(by_work))
                    .clamp(1, settings.spp);
                let record = JobRecord {
                    job: job.to_owned(),
                    digest: digest.to_owned(),
                    settings: job_settings.clone(),
                    width,
                    height,
                    spp: settings.spp,
                    unit_spp,
                    state: RecordState::Running,
                    checkpoint: RangeSet::default(),
                    generation: 0,
                };
                cluster.put_record(&record).await?;
                record
            }
        };
        Ok((record, film))
    }

    pub fn finished(&self) -> bool {
        self.merged.total() >= self.target
    }

    /// Merges what arrived (waiting a little for the first); commits now and
    /// then, and when the job is complete.
    pub fn step(&mut self) -> Result<Progress> {
        let mut wait = Duration::from_millis(20);
        loop {
            let delivery = match self.rx.recv_timeout(wait) {
                Ok(d) => d,
                Err(RecvTimeoutError::Timeout) => break,
                Err(RecvTimeoutError::Disconnected) => anyhow::bail!("the report router stopped"),
            };
            wait = Duration::ZERO;
            match delivery {
                Delivery::Merge(arrival) => {
                    let Arrival {
                        accumulation,
                        message,
                        object,
                    } = *arrival;
                    self.merge(accumulation, message, object)
                }
                Delivery::Again(ranges) => ranges.iter().for_each(|r| self.publish_again(r)),
                Delivery::Refused {
                    ranges,
                    why,
                    report,
                } => self.refused(&ranges, why, report)?,
                Delivery::Fail(why) => anyhow::bail!(why),
            }
        }
        self.publish_lost();
        self.top_up();
        self.reissue_tail();
        self.ask_for_films();
        if self.stop_asked.is_some_and(|t| t.elapsed() >= STOP_GRACE) {
            self.target = self.merged.total().max(1).min(self.target);
        }
        let due = self.last_commit.elapsed() >= self.remote.cluster.config.ack_wait / 3;
        if self.finished() || (due && !self.uncommitted.is_empty()) {
            self.commit(self.finished());
        }
        Ok(self.progress())
    }

    /// An accumulation refused: what of its samples is neither merged nor
    /// in another report being read renders again. A late copy of a merged
    /// report (its ack lost in an election, its object deleted since)
    /// refuses nothing new and counts for nothing.
    fn refused(&mut self, ranges: &RangeSet, why: String, report: u64) -> Result<()> {
        self.report_done(report);
        let again = self.unaccounted(ranges);
        if again.is_empty() {
            tracing::info!(job = %self.record.job, samples = %ranges, "a refused copy of samples merged or being read: nothing to render again");
            return Ok(());
        }
        let refused = self.refusals.entry(ranges.to_string()).or_default();
        if !refused.insert(report) {
            return Ok(());
        }
        if refused.len() >= MAX_REFUSALS as usize {
            anyhow::bail!(
                "the accumulation of samples {ranges} was refused {} times, last: {why}",
                refused.len()
            );
        }
        again.iter().for_each(|r| self.publish_again(r));
        Ok(())
    }

    fn merge(&mut self, accumulation: Accumulation, message: Message, object: String) {
        let ranges = accumulation.ranges.clone();
        let job = self.record.job.clone();
        if let Ok(info) = message.info() {
            self.report_done(info.stream_sequence);
        }
        if self.merged.overlaps_any(&ranges) {
            // Samples rendered twice (a worker's claims published again
            // after it went quiet, or a redelivery): merged once, by sample
            // range; what the film held beyond them (and no other report
            // being read holds) is rendered again.
            let again = self.unaccounted(&ranges);
            tracing::info!(job, samples = %ranges, "a duplicate accumulation: not merged");
            let cluster = self.remote.cluster.clone();
            self.remote.runtime.spawn(async move {
                crate::cluster::acknowledge(&message).await;
                cluster.delete_object(&object).await;
            });
            for part in again.iter() {
                self.publish_again(part);
            }
            return;
        }
        let t = Instant::now();
        self.film.add(&accumulation.film);
        self.merged.extend(&ranges);
        let metrics = &self.remote.metrics;
        metrics.merges.fetch_add(1, Ordering::Relaxed);
        if let Ok(info) = message.info() {
            let now = std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as i128);
            let lag = (now - info.published.unix_timestamp_nanos()).max(0) as u64;
            metrics.merge_lag_nanos.fetch_add(lag, Ordering::Relaxed);
        }
        metrics
            .merge_nanos
            .fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
        self.uncommitted.push((message, object));
        self.count_in_flight();
        let dt = self.last_merge.elapsed().as_secs_f64();
        self.merge_interval = Some(self.merge_interval.map_or(dt, |m| 0.8 * m + 0.2 * dt));
        self.last_merge = Instant::now();
    }

    /// Once every unit is published, units no worker claims after four
    /// merge intervals without a merge are published again (and again
    /// after as long, should those go astray too), so a slow or stalled
    /// worker does not hold the job up (the idle ones take them);
    /// whichever copy arrives first is merged, the other dropped.
    fn reissue_tail(&mut self) {
        if self.finished() {
            return;
        }
        if self.published < self.record.spp {
            return;
        }
        // Before its first merge a job waits FIRST_MERGE_PATIENCE: units no
        // worker claims are then on nobody's GPU (a delivery lost on its
        // way stays invisible until the ack wait).
        let patience = match self.merge_interval {
            Some(interval) => Duration::from_secs_f64((4.0 * interval).max(1.0)),
            None => FIRST_MERGE_PATIENCE,
        };
        if self.tail_reissued.is_some_and(|t| t.elapsed() < patience) {
            return;
        }
        if self.last_merge.elapsed() < patience {
            return;
        }
        // While reports cannot be pulled (and for a patience after), no
        // merge says nothing of the units: copies would only spoil films.
        if self.remote.reports_flowing_for() < patience {
            return;
        }
        // Samples of reports being read are not late: their objects may be
        // unreadable for a while (a clustered store electing its leader),
        // and copies of them would spoil the films they join.
        let in_hand = self.in_hand();
        let open: Vec<(u32, u32)> = self
            .record
            .units()
            .filter(|&u| !self.merged.covers(u) && !in_hand.covers(u))
            .collect();
        if open.is_empty() {
            return;
        }
        tracing::info!(job = %self.record.job, units = open.len(), "the job's last units are late: published again");
        self.remote
            .metrics
            .reissued
            .fetch_add(open.len() as u64, Ordering::Relaxed);
        for unit in open {
            self.publish_again(unit);
        }
        self.tail_reissued = Some(Instant::now());
    }

    /// What workers that went quiet claimed and nobody reported is
    /// published again now (their units come back from JetStream only
    /// after the ack wait; a copy rendered twice is merged once).
    fn publish_lost(&mut self) {
        let lost = self.claims().take_lost(&self.record.job);
        let Some(lost) = lost else { return };
        let again = self.unaccounted(&lost);
        if again.is_empty() {
            return;
        }
        tracing::info!(job = %self.record.job, samples = %lost, "a worker went quiet holding samples: published again");
        self.remote
            .metrics
            .reissued
            .fetch_add(again.iter().count() as u64, Ordering::Relaxed);
        for part in again.iter() {
            self.publish_again(part);
        }
    }

    /// Asks the workers for the films they hold when something needs
    /// them: a viewer (every WATCHED_REPORTS), a checkpoint within what
    /// they claim, a time limit, and the job's last stretch (every quarter
    /// of the time left, so a lost worker costs less as the end nears).
    fn ask_for_films(&mut self) {
        let since = self.last_request.map(|t| t.elapsed());
        if since.is_some_and(|s| s < REQUEST_SPACING) || self.finished() {
            return;
        }
        let merged = self.merged.total();
        let claimed = self.claims().claimed(&self.record.job);
        let checkpoint = self
            .next_checkpoint(merged)
            .is_some_and(|c| merged + claimed.total() >= c);
        let speed: f64 = self.remote.metrics.workers.lock().unwrap().values().sum();
        let pixels = self.settings.width as f64 * self.settings.height as f64;
        let left = (self.target.saturating_sub(merged)) as f64 * pixels / speed.max(1.0);
        let end_cadence = Duration::from_secs_f64((left / 4.0).max(2.0));
        let due = (self.watched && since.is_none_or(|s| s >= WATCHED_REPORTS))
            || (checkpoint && !claimed.is_empty())
            || self.stop_asked.is_some()
            || (left < 2.0 * REPORT_SECONDS
                && !claimed.is_empty()
                && since.is_none_or(|s| s >= end_cadence));
        if !due {
            return;
        }
        self.last_request = Some(Instant::now());
        let (cluster, job) = (self.remote.cluster.clone(), self.record.job.clone());
        self.remote.runtime.spawn(async move {
            if let Err(e) = cluster.request_reports(&job).await {
                tracing::debug!(job, "{e:#}");
            }
        });
    }

    /// The first sample count past `merged` the job denoises at (the
    /// render thread's checkpoints: the settings' list, else 1, 4, 16, ...).
    fn next_checkpoint(&self, merged: u32) -> Option<u32> {
        crate::render::checkpoint_after(self.record.settings.checkpoints.as_deref(), merged)
    }

    /// Whether a viewer watches the job (set by the render thread).
    pub fn set_watched(&mut self, watched: bool) {
        self.watched = watched;
    }

    /// The workers rendering the job, with their pixel-samples per second.
    pub fn workers(&self) -> Vec<(String, f64)> {
        self.claims().workers_on(&self.record.job)
    }

    fn publish_again(&self, samples: (u32, u32)) {
        let unit = Unit {
            job: self.record.job.clone(),
            digest: self.record.digest.clone(),
            settings: self.record.settings.clone(),
            samples,
        };
        let cluster = self.remote.cluster.clone();
        // A fresh message id, so JetStream does not drop it as a duplicate.
        let attempt = (self.started.elapsed().as_millis() as u32).max(1);
        // Until it is in: a unit lost here would hold the job open for
        // ever. JetStream refuses publishes while a clustered stream elects
        // its leader (seconds).
        self.remote.runtime.spawn(async move {
            let mut wait = Duration::from_millis(250);
            loop {
                match cluster.publish_unit(&unit, attempt).await {
                    Ok(()) => break,
                    Err(e) => {
                        tracing::warn!(job = %unit.job, "publishing a unit again: {e:#}; retrying in {wait:?}");
                        tokio::time::sleep(wait).await;
                        wait = (wait * 2).min(Duration::from_secs(5));
                    }
                }
            }
        });
    }

    /// Stores the film and the merged ranges, then acknowledges the
    /// reports they hold. One commit per job at a time; `last` waits for
    /// the one in flight and marks the record finished.
    fn commit(&mut self, last: bool) {
        if self.committing.load(Ordering::SeqCst) {
            if !last {
                return;
            }
            while self.committing.load(Ordering::SeqCst) {
                std::thread::sleep(Duration::from_millis(5));
            }
        }
        self.record.generation += 1;
        let mut record = self.record.clone();
        record.checkpoint = self.merged.clone();
        if last {
            record.state = RecordState::Finished;
        }
        let committed = self.committed.clone();
        let film = self.film.clone();
        let acks = std::mem::take(&mut self.uncommitted);
        let cluster = self.remote.cluster.clone();
        let committing = self.committing.clone();
        committing.store(true, Ordering::SeqCst);
        self.last_commit = Instant::now();
        let job = record.job.clone();
        let commit = async move {
            let stored = async {
                let bytes = tokio::task::spawn_blocking(move || film.encode()).await?;
                cluster
                    .put_object(&checkpoint_object(&job, record.generation), &bytes)
                    .await?;
                cluster.put_record(&record).await
            };
            match stored.await {
                Ok(()) => {
                    let previous = committed.swap(record.generation, Ordering::SeqCst);
                    if previous > 0 {
                        cluster
                            .delete_object(&checkpoint_object(&job, previous))
                            .await;
                    }
                    for (message, object) in acks {
                        crate::cluster::acknowledge(&message).await;
                        cluster.delete_object(&object).await;
                    }
                    if last {
                        let _ = cluster.purge_units(&job).await;
                    }
                }
                // The reports stay unacknowledged: JetStream delivers them
                // again, and the duplicates are recognised by sample range.
                Err(e) => tracing::warn!(job, "cluster checkpoint failed: {e:#}"),
            }
            committing.store(false, Ordering::SeqCst);
        };
        if last {
            self.remote.runtime.block_on(commit);
            self.remote.routes.lock().unwrap().remove(&self.record.job);
        } else {
            self.remote.runtime.spawn(commit);
        }
    }

    /// Commits now and waits (the drain before a shutdown).
    pub fn checkpoint_now(&mut self) {
        self.commit(false);
        while self.committing.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Ends the job at the samples merged once the workers have reported
    /// what they hold (a time limit): within STOP_GRACE.
    pub fn stop_early(&mut self) {
        if self.stop_asked.is_none() {
            self.stop_asked = Some(Instant::now());
            self.last_request = None;
        }
    }

    /// The job was cancelled or failed: workers drop its units from now on.
    pub fn abandon(&mut self, state: RecordState) {
        self.remote.routes.lock().unwrap().remove(&self.record.job);
        // A commit in flight would write the record back to `running`.
        while self.committing.load(Ordering::SeqCst) {
            std::thread::sleep(Duration::from_millis(5));
        }
        let mut record = self.record.clone();
        record.state = state;
        let cluster = self.remote.cluster.clone();
        let acks = std::mem::take(&mut self.uncommitted);
        let committed = self.committed.load(Ordering::SeqCst);
        self.remote.runtime.spawn(async move {
            if let Err(e) = cluster.put_record(&record).await {
                tracing::error!(job = %record.job, "recording the end of a cluster job: {e:#}");
            }
            let _ = cluster.purge_units(&record.job).await;
            for (message, object) in acks {
                crate::cluster::acknowledge(&message).await;
                cluster.delete_object(&object).await;
            }
            if committed > 0 {
                cluster
                    .delete_object(&checkpoint_object(&record.job, committed))
                    .await;
            }
        });
    }

    pub fn leftovers(&self) -> Leftovers {
        Leftovers {
            remote: self.remote.clone(),
            job: self.record.job.clone(),
            generation: self.committed.load(Ordering::SeqCst),
        }
    }

    pub fn progress(&self) -> Progress {
        Progress {
            integrator: self.settings.integrator,
            spp_done: self.merged.total(),
            spp_target: self.target,
            elapsed: self.started.elapsed(),
            rays: 0,
            adaptive: None,
        }
    }

    pub fn mean(&self) -> crate::output::Image {
        self.film.mean()
    }

    pub fn resume_state(&self) -> Resume {
        Resume {
            film: self.film.snapshot(),
            spp_done: self.merged.total(),
            rows_done: 0,
            elapsed: self.started.elapsed(),
            adaptive: None,
        }
    }
}
