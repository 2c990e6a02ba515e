//! Cluster jobs on the front end (`caustic serve --cluster`). A job's
//! render is a `ClusterRender` in place of a `RenderJob`: the render thread
//! steps it like any job (publishing frames, denoising, saving), but its
//! samples come from workers. `Remote` routes the workers' reports to the
//! jobs and keeps what the workers claim (claims.rs); a job merges each
//! accumulation once (by sample range) and commits its film to the object
//! store and its merged ranges to the job's record before the reports are
//! acknowledged, so a restart of any process loses no finished unit and
//! renders none twice.

use super::jobs::Registry;
use crate::cluster::accumulation::Accumulation;
use crate::cluster::unit::{RangeSet, Report};
use crate::cluster::{Cluster, accumulation_object, scene_object};
use crate::scene::assets::Uploads;
use anyhow::Result;
use async_nats::jetstream::{AckKind, Message};
use futures_util::StreamExt;
use std::collections::{BTreeMap, HashMap};
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Units of one job at most (larger jobs get units of several samples).
const MAX_UNITS: u32 = 4096;
/// A unit's least work, in pixel-samples, so tiny images are not all overhead.
const MIN_UNIT_WORK: u64 = 1 << 16;
/// Accumulations of a range refused (corrupted, wrong size) before the job fails.
const MAX_REFUSALS: u32 = 3;
/// The report consumer's pulls: their expiry and the server's heartbeat.
const REPORT_PULL_EXPIRES: Duration = Duration::from_secs(5);
const REPORT_PULL_HEARTBEAT: Duration = Duration::from_secs(1);
/// Deliveries of a report whose accumulation is not (yet) readable before
/// it is refused: while a clustered JetStream elects a leader, a replica
/// behind the others may answer the read.
const MISSING_DELIVERIES: i64 = 3;

/// An accumulation checked against its unit, with its report (acknowledged
/// once a commit holds it) and its object (deleted then).
struct Arrival {
    accumulation: Accumulation,
    message: Message,
    object: String,
}

/// What the report router hands a job.
enum Delivery {
    Merge(Box<Arrival>),
    /// Samples whose unit failed to publish: publish them again.
    Again(RangeSet),
    /// Samples whose accumulation was refused, why, and the report's
    /// stream sequence: what of them is not merged renders again, until
    /// MAX_REFUSALS reports of them were refused.
    Refused {
        ranges: RangeSet,
        why: String,
        report: u64,
    },
    Fail(String),
}

struct Route {
    tx: Sender<Delivery>,
    /// Units not yet merged.
    in_flight: Arc<AtomicUsize>,
    width: u32,
    height: u32,
}

/// What /metrics shows of the cluster.
#[derive(Default)]
pub struct ClusterMetrics {
    /// Pixel-samples per second of each worker's latest report.
    pub workers: Mutex<BTreeMap<String, f64>>,
    pub redeliveries: AtomicU64,
    pub merges: AtomicU64,
    pub merge_nanos: AtomicU64,
    /// From each merged report's publication to its merge, summed.
    pub merge_lag_nanos: AtomicU64,
    pub refused: AtomicU64,
    /// Reports dropped for naming an object that is not their own range's
    /// accumulation (a peer's forgery or a bug): never read nor deleted.
    pub mismatched: AtomicU64,
    /// Late units published a second time at a job's end.
    pub reissued: AtomicU64,
    /// Compressed bytes of the accumulations read from the store.
    pub accumulation_bytes: AtomicU64,
}

pub struct Remote {
    pub cluster: Cluster,
    runtime: tokio::runtime::Handle,
    routes: Mutex<HashMap<String, Route>>,
    claims: Mutex<claims::Claims>,
    /// Since when reports can be pulled (None while they cannot: the
    /// report stream's leader lost or unreachable). Jobs hearing nothing
    /// then have not found their units late.
    reports_since: Mutex<Option<Instant>>,
    pub metrics: ClusterMetrics,
}

impl Remote {
    pub fn new(cluster: Cluster) -> Arc<Remote> {
        Arc::new(Remote {
            cluster,
            runtime: tokio::runtime::Handle::current(),
            routes: Mutex::new(HashMap::new()),
            claims: Mutex::new(claims::Claims::default()),
            reports_since: Mutex::new(None),
            metrics: ClusterMetrics::default(),
        })
    }

    /// Units published and not yet merged, over the running jobs.
    pub fn units_in_flight(&self) -> usize {
        let routes = self.routes.lock().unwrap();
        routes
            .values()
            .map(|r| r.in_flight.load(Ordering::Relaxed))
            .sum()
    }

    /// How long reports have been pullable without a break (zero while
    /// they are not).
    fn reports_flowing_for(&self) -> Duration {
        self.reports_since
            .lock()
            .unwrap()
            .map_or(Duration::ZERO, |t| t.elapsed())
    }

    fn set_reports_flowing(&self, flowing: bool) {
        let mut since = self.reports_since.lock().unwrap();
        if flowing {
            since.get_or_insert_with(Instant::now);
        } else {
            *since = None;
        }
    }

    /// Stores a submission in the object store; returns its digest.
    pub async fn store_submission(&self, scene: &[u8], files: &Uploads) -> Result<String> {
        let (digest, bytes) = crate::cluster::bundle::encode(scene, files);
        self.cluster
            .put_object_once(&scene_object(&digest), &bytes)
            .await?;
        Ok(digest)
    }

    /// Hands the workers' reports to their jobs, and keeps their claims,
    /// until the process ends.
    pub async fn route_reports(self: Arc<Self>, registry: Arc<Registry>) {
        tokio::join!(self.clone().route_claims(), self.reports(registry));
    }

    async fn reports(self: Arc<Self>, registry: Arc<Registry>) {
        loop {
            let consumer = match self.cluster.report_consumer().await {
                Ok(c) => c,
                Err(e) => {
                    self.set_reports_flowing(false);
                    tracing::warn!("the report consumer: {e:#}; retrying");
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    continue;
                }
            };
            // Short pulls with heartbeats: a pull held by a consumer leader
            // that died is found out in seconds (a missed heartbeat ends the
            // stream, and a new one pulls from the new leader), not after
            // the default 30 s expiry.
            let messages = match consumer
                .stream()
                .expires(REPORT_PULL_EXPIRES)
                .heartbeat(REPORT_PULL_HEARTBEAT)
                .messages()
                .await
            {
                Ok(m) => m,
                Err(e) => {
                    self.set_reports_flowing(false);
                    tracing::warn!("reading reports: {e}; retrying");
                    tokio::time::sleep(Duration::from_secs(1)).await;
                    continue;
                }
            };
            self.set_reports_flowing(true);
            // Reports are decoded and checked on as many threads as there
            // are cores: at large images that is the front end's main cost.
            let parallel = std::thread::available_parallelism().map_or(2, |n| n.get());
            messages
                .take_while(|m| {
                    if let Err(e) = m {
                        self.set_reports_flowing(false);
                        tracing::warn!("reading reports: {e}");
                    }
                    std::future::ready(m.is_ok())
                })
                .for_each_concurrent(parallel, |m| async {
                    self.route(m.expect("errors end the stream above"), &registry)
                        .await
                })
                .await;
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }

    async fn route(&self, message: Message, registry: &Registry) {
        let report: Report = match serde_json::from_slice(&message.payload) {
            Ok(r) => r,
            Err(e) => {
                tracing::error!(subject = %message.subject, "dropping a message that is not a report: {e}");
                let _ = message.ack_with(AckKind::Term).await;
                return;
            }
        };
        // The front end touches only the object of the job and range the
        // report is for: a report naming any other (a scene bundle, another
        // job's film) is dropped before anything reads or deletes it.
        let ranges = report.ranges();
        if let Some(object) = &report.object
            && (ranges.is_empty()
                || *object != accumulation_object(&report.job, &report.worker, &ranges))
        {
            self.metrics.mismatched.fetch_add(1, Ordering::Relaxed);
            tracing::error!(job = %report.job, worker = %report.worker, %object, "dropping a report whose object is not its range's accumulation");
            let _ = message.ack_with(AckKind::Term).await;
            return;
        }
        self.metrics
            .workers
            .lock()
            .unwrap()
            .insert(report.worker.clone(), report.samples_per_second);
        self.metrics
            .redeliveries
            .fetch_add(report.redelivered as u64, Ordering::Relaxed);
        let route = self
            .routes
            .lock()
            .unwrap()
            .get(&report.job)
            .map(|r| (r.tx.clone(), r.width, r.height));
        let Some((tx, width, height)) = route else {
            let waiting = registry
                .get(&report.job)
                .is_some_and(|j| !j.state().is_terminal());
            if waiting {
                // The job is being restored or started: its report waits.
                let _ = message
                    .ack_with(AckKind::Nak(Some(Duration::from_secs(1))))
                    .await;
            } else {
                tracing::info!(job = %report.job, "a report of a job that ended: dropped");
                if let Some(object) = &report.object {
                    self.cluster.delete_object(object).await;
                }
                let _ = message.ack().await;
            }
            return;
        };
        let sequence = message.info().map_or(0, |i| i.stream_sequence);
        self.claims
            .lock()
            .unwrap()
            .note_report(&report.job, sequence, &ranges);
        if let Some(why) = report.error {
            let _ = tx.send(Delivery::Fail(format!(
                "worker {} cannot render samples {ranges}: {why}",
                report.worker
            )));
            let _ = message.ack().await;
            return;
        }
        let accumulation = match &report.object {
            None => Err(anyhow::anyhow!("the report names no accumulation")),
            Some(object) => match self.cluster.get_object(object).await {
                Ok(Some(bytes)) => {
                    self.metrics
                        .accumulation_bytes
                        .fetch_add(bytes.len() as u64, Ordering::Relaxed);
                    let claimed = ranges.clone();
                    let t = Instant::now();
                    let decoded = tokio::task::spawn_blocking(move || {
                        Accumulation::decode(&bytes, width, height, &claimed)
                    })
                    .await
                    .expect("decoding does not panic");
                    self.metrics
                        .merge_nanos
                        .fetch_add(t.elapsed().as_nanos() as u64, Ordering::Relaxed);
                    decoded
                }
                Ok(None) => {
                    let delivered = message.info().map_or(i64::MAX, |i| i.delivered);
                    if delivered < MISSING_DELIVERIES {
                        tracing::info!(%object, delivered, "an accumulation not readable yet: the report waits");
                        let _ = message
                            .ack_with(AckKind::Nak(Some(Duration::from_secs(1))))
                            .await;
                        return;
                    }
                    Err(anyhow::anyhow!(
                        "the accumulation {object} is not in the store"
                    ))
                }
                Err(e) => {
                    tracing::warn!("{e:#}; the report waits");
                    let _ = message
                        .ack_with(AckKind::Nak(Some(Duration::from_secs(1))))
                        .await;
                    return;
                }
            },
        };
        match accumulation {
            Ok(accumulation) => {
                let object = report.object.expect("read above");
                let _ = tx.send(Delivery::Merge(Box::new(Arrival {
                    accumulation,
                    message,
                    object,
                })));
            }
            Err(e) => {
                self.metrics.refused.fetch_add(1, Ordering::Relaxed);
                let delivered = message.info().map_or(0, |i| i.delivered);
                tracing::error!(job = %report.job, worker = %report.worker, samples = %ranges, delivered, "refusing an accumulation: {e:#}");
                let _ = tx.send(Delivery::Refused {
                    ranges,
                    why: format!("{e:#}"),
                    report: sequence,
                });
                crate::cluster::acknowledge(&message).await;
                if let Some(object) = &report.object {
                    self.cluster.delete_object(object).await;
                }
            }
        }
    }
}

mod claims;
mod job;

pub use job::{ClusterRender, Leftovers};

impl Remote {
    /// The cluster's lines of /metrics (Prometheus text format).
    pub fn write_metrics(&self, out: &mut String) {
        use std::fmt::Write;
        let m = &self.metrics;
        let _ = writeln!(
            out,
            "# HELP caustic_cluster_connected Whether the front end is connected to NATS.\n# TYPE caustic_cluster_connected gauge\ncaustic_cluster_connected {}",
            u8::from(self.cluster.connected())
        );
        let _ = writeln!(
            out,
            "# HELP caustic_cluster_worker_samples_per_second Pixel-samples per second of each worker's latest units.\n# TYPE caustic_cluster_worker_samples_per_second gauge"
        );
        for (worker, rate) in m.workers.lock().unwrap().iter() {
            let name = worker.replace(['"', '\\', '\n'], "_");
            let _ = writeln!(
                out,
                "caustic_cluster_worker_samples_per_second{{worker=\"{name}\"}} {rate}"
            );
        }
        let merges = m.merges.load(Ordering::Relaxed);
        let merge_seconds = m.merge_nanos.load(Ordering::Relaxed) as f64 * 1e-9;
        for (name, kind, help, value) in [
            (
                "units_in_flight",
                "gauge",
                "Units of running jobs not merged yet.",
                self.units_in_flight() as f64,
            ),
            (
                "redeliveries_total",
                "counter",
                "Unit deliveries beyond the first, as workers reported them.",
                m.redeliveries.load(Ordering::Relaxed) as f64,
            ),
            (
                "merges_total",
                "counter",
                "Accumulations merged into jobs' films.",
                merges as f64,
            ),
            (
                "merge_seconds_total",
                "counter",
                "Time spent decoding, checking and adding accumulations.",
                merge_seconds,
            ),
            (
                "merge_lag_seconds_total",
                "counter",
                "Time from each merged report's publication to its merge, summed.",
                m.merge_lag_nanos.load(Ordering::Relaxed) as f64 * 1e-9,
            ),
            (
                "refused_total",
                "counter",
                "Accumulations refused (corrupted, truncated, the wrong size).",
                m.refused.load(Ordering::Relaxed) as f64,
            ),
            (
                "mismatched_total",
                "counter",
                "Reports dropped for naming an object other than their range's accumulation.",
                m.mismatched.load(Ordering::Relaxed) as f64,
            ),
            (
                "accumulation_bytes_total",
                "counter",
                "Compressed bytes of the accumulations read from the store.",
                m.accumulation_bytes.load(Ordering::Relaxed) as f64,
            ),
            (
                "reissued_total",
                "counter",
                "Late units published again at the end of a job.",
                m.reissued.load(Ordering::Relaxed) as f64,
            ),
        ] {
            let _ = writeln!(
                out,
                "# HELP caustic_cluster_{name} {help}\n# TYPE caustic_cluster_{name} {kind}\ncaustic_cluster_{name} {value}"
            );
        }
    }
}
