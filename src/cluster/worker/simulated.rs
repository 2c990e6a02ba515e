//! The fleet simulator (`caustic worker --simulate M --simulate-rate R`):
//! M workers in one process, each a real worker of the cluster (its own
//! NATS connection, units, claims, reports, acknowledgements) whose GPU is
//! simulated: a range of samples takes the time a GPU of R pixel-samples
//! per second would take, and a film of n samples is one sample really
//! rendered here (once per job, on this process's adapter) replayed n
//! times: every sum scaled by n, every pixel's count n. The front end
//! checks and merges those accumulations as any others, and the job's
//! image is that one sample's (within the f32 rounding of the scaling), a
//! checkable result. Each replayed film's data is compressed once per
//! sample count and shared, so the simulator's own cost stays small
//! against the front end's (the measured subject).

use super::gpu::{GpuRequest, RenderError, RenderRequest, Taken, load};
use crate::cluster::accumulation::Accumulation;
use crate::film::FilmSnapshot;
use crate::render::{AdapterChoice, GpuContext};
use crate::server::JobSettings;
use anyhow::Result;
use std::collections::HashMap;
use std::sync::mpsc::Sender;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// One job's really rendered sample, and its compressed replays by count.
struct Replay {
    width: u32,
    height: u32,
    one: FilmSnapshot,
    bodies: Mutex<HashMap<u32, Arc<Vec<u8>>>>,
}

/// Compressed replays kept per job (a 1080p one is about 30 MB).
const BODIES_KEPT: usize = 24;

impl Replay {
    fn body(&self, n: u32) -> Arc<Vec<u8>> {
        if let Some(body) = self.bodies.lock().unwrap().get(&n) {
            return body.clone();
        }
        let scale = |v: &[[f32; 4]]| -> Vec<[f32; 4]> {
            v.iter()
                .map(|p| [p[0] * n as f32, p[1] * n as f32, p[2] * n as f32, n as f32])
                .collect()
        };
        let film = FilmSnapshot {
            width: self.width,
            height: self.height,
            sum: scale(&self.one.sum),
            sum_sq: scale(&self.one.sum_sq),
            aov: self
                .one
                .aov
                .iter()
                .map(|p| p.map(|c| c * n as f32))
                .collect(),
        };
        let body = Arc::new(Accumulation::encode_body(&film));
        let mut bodies = self.bodies.lock().unwrap();
        if bodies.len() >= BODIES_KEPT {
            bodies.clear();
        }
        bodies.insert(n, body.clone());
        body
    }
}

/// What the simulated GPUs of one process share: the adapter that renders
/// each job's one sample, and the replays by content (jobs of the same
/// scene and settings share one) and by job.
pub struct Fleet {
    ctx: Mutex<GpuContext>,
    replays: Mutex<HashMap<String, Arc<Replay>>>,
    jobs: Mutex<HashMap<String, Arc<Replay>>>,
}

/// Jobs whose replays the fleet keeps (a job's replay must outlive its
/// films, so these are many: replays of the same content are shared).
const JOBS_KEPT: usize = 4096;

impl Fleet {
    pub fn new(adapter: &AdapterChoice) -> Result<Arc<Fleet>> {
        let ctx = GpuContext::new(adapter)?;
        tracing::info!(adapter = %ctx.adapter_name(), "the fleet's replays render here");
        Ok(Arc::new(Fleet {
            ctx: Mutex::new(ctx),
            replays: Mutex::new(HashMap::new()),
            jobs: Mutex::new(HashMap::new()),
        }))
    }

    fn replay(&self, request: &RenderRequest) -> Result<Arc<Replay>, RenderError> {
        if let Some(r) = self.jobs.lock().unwrap().get(&request.job) {
            return Ok(r.clone());
        }
        // The replayed sample does not depend on how many follow it.
        let sample = JobSettings {
            spp: None,
            checkpoints: None,
            ..request.settings.clone()
        };
        let content = format!(
            "{} {}",
            request.digest,
            serde_json::to_string(&sample).unwrap_or_default()
        );
        let Some(bundle) = &request.bundle else {
            return Err(RenderError::NeedScene);
        };
        // One render at a time on the shared adapter; the first simulated
        // GPU of a content renders its sample, the others find it.
        let ctx = self.ctx.lock().unwrap();
        let found = self.replays.lock().unwrap().get(&content).cloned();
        let replay = match found {
            Some(r) => r,
            None => {
                let mut render = load(&ctx, &request.digest, &request.settings, bundle)?;
                let (one, _) = render
                    .render_range(&ctx, (0, 1))
                    .map_err(|e| RenderError::Worker(format!("{e:#}")))?;
                let replay = Arc::new(Replay {
                    width: one.width,
                    height: one.height,
                    one,
                    bodies: Mutex::new(HashMap::new()),
                });
                self.replays.lock().unwrap().insert(content, replay.clone());
                replay
            }
        };
        let mut jobs = self.jobs.lock().unwrap();
        if jobs.len() >= JOBS_KEPT {
            jobs.clear();
            self.replays.lock().unwrap().clear();
        }
        jobs.insert(request.job.clone(), replay.clone());
        Ok(replay)
    }
}

/// A simulated GPU of `rate` pixel-samples per second.
pub fn spawn(fleet: Arc<Fleet>, rate: f64) -> Result<Sender<GpuRequest>> {
    let (tx, rx) = std::sync::mpsc::channel::<GpuRequest>();
    std::thread::Builder::new()
        .name("caustic-simulated-gpu".into())
        .spawn(move || {
            for request in rx {
                match request {
                    GpuRequest::Render(r) => {
                        let answer = fleet.replay(&r).map(|replay| {
                            let pixels = replay.width as f64 * replay.height as f64;
                            let seconds = pixels * (r.samples.1 - r.samples.0) as f64 / rate;
                            std::thread::sleep(Duration::from_secs_f64(seconds));
                        });
                        let _ = r.reply.send(answer);
                    }
                    GpuRequest::Take { job, ranges, reply } => {
                        let replay = fleet.jobs.lock().unwrap().get(&job).cloned();
                        let taken = match replay {
                            None => Err(RenderError::Worker(format!(
                                "no replay of job {job} is loaded"
                            ))),
                            Some(replay) => {
                                let body = replay.body(ranges.total());
                                Ok(Taken::Encoded(Accumulation::encode_with_body(
                                    replay.width,
                                    replay.height,
                                    &ranges,
                                    &body,
                                )))
                            }
                        };
                        let _ = reply.send(taken);
                    }
                }
            }
        })?;
    Ok(tx)
}
