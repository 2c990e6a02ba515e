//! Every GPU of a host (`serve --adapters`): one device thread per adapter,
//! each with its own wgpu device, scene uploads and pipelines, rendering
//! work units (sample ranges of a job, as the cluster's units are) that the
//! render thread hands out and merges into one film (spread.rs). A device
//! that is lost (its submissions fail) hands its unit back; the others
//! finish the job.

mod spread;

pub use spread::SpreadRender;

use crate::render::SceneLayout;
use crate::render::{AdapterChoice, GpuContext, RenderJob, RenderSettings};
use crate::scene::Scene;
use std::collections::VecDeque;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::mpsc::Sender;
use std::sync::{Arc, Condvar, Mutex, Weak};
use std::time::Instant;

/// A job as the device threads share it: each uploads the scene once.
pub struct SpreadScene {
    pub job: String,
    pub scene: Scene,
    pub layout: SceneLayout,
    pub settings: RenderSettings,
}

/// Samples [first, end) of every pixel of `scene`, for one device.
struct UnitRequest {
    scene: Arc<SpreadScene>,
    samples: (u32, u32),
    reply: Sender<UnitOutcome>,
}

/// A device's answer to a unit.
pub enum UnitOutcome {
    Done {
        samples: (u32, u32),
        film: crate::film::FilmSnapshot,
        /// Device time of the render and its readback.
        seconds: f64,
        integrator: crate::render::IntegratorKind,
    },
    /// The device was lost: the unit goes to another.
    Lost { samples: (u32, u32), device: usize },
    /// The unit cannot render anywhere (the job fails with this).
    Failed(String),
}

/// What `/readyz` and `/metrics` say of one adapter.
pub struct DeviceStatus {
    pub name: String,
    pub samples: AtomicU64,
    pub units: AtomicU64,
    busy_nanos: AtomicU64,
    pub lost: AtomicBool,
}

impl DeviceStatus {
    /// Pixel-samples per second of the device's time rendering units.
    pub fn samples_per_second(&self) -> f64 {
        let busy = self.busy_nanos.load(Ordering::Relaxed) as f64 * 1e-9;
        if busy > 0.0 {
            self.samples.load(Ordering::Relaxed) as f64 / busy
        } else {
            0.0
        }
    }
}

/// The device threads and the queue of units they take from.
pub struct DevicePool {
    queue: Mutex<VecDeque<UnitRequest>>,
    wake: Condvar,
    pub devices: Vec<Arc<DeviceStatus>>,
    shutdown: AtomicBool,
}

/// `CAUSTIC_FAIL_DEVICE=INDEX:UNITS`: device INDEX destroys its wgpu device
/// after rendering UNITS units, so its next submission fails as a lost
/// device's does (the fault-injection hook of the multi-GPU tests).
fn injected_loss(index: usize) -> Option<u64> {
    let spec = std::env::var("CAUSTIC_FAIL_DEVICE").ok()?;
    let parsed = spec.split_once(':').and_then(|(device, units)| {
        Some((
            device.trim().parse::<usize>().ok()?,
            units.trim().parse::<u64>().ok()?,
        ))
    });
    match parsed {
        Some((device, units)) => (device == index).then_some(units),
        None => {
            tracing::warn!(value = %spec, "CAUSTIC_FAIL_DEVICE is not INDEX:UNITS: ignored");
            None
        }
    }
}

impl DevicePool {
    /// Opens a device on each adapter and starts its thread. Returns the
    /// pool and the first device's context (the render thread's, for the
    /// denoiser and jobs that render on one device); adapters that fail are
    /// logged and left out, and none is an error.
    pub fn start(adapters: &[AdapterChoice]) -> anyhow::Result<(Arc<DevicePool>, GpuContext)> {
        let mut contexts = Vec::new();
        let mut failures = Vec::new();
        for choice in adapters {
            match GpuContext::new(choice) {
                Ok(ctx) => contexts.push(ctx),
                Err(e) => {
                    tracing::error!(adapter = %choice, "no device on this adapter: {e:#}");
                    failures.push(format!("{choice}: {e:#}"));
                }
            }
        }
        anyhow::ensure!(
            !contexts.is_empty(),
            "no adapter of --adapters opened: {}",
            failures.join("; ")
        );
        let pool = Arc::new(DevicePool {
            queue: Mutex::new(VecDeque::new()),
            wake: Condvar::new(),
            devices: contexts
                .iter()
                .enumerate()
                .map(|(i, ctx)| {
                    Arc::new(DeviceStatus {
                        name: format!("{i}: {}", ctx.adapter_name()),
                        samples: AtomicU64::new(0),
                        units: AtomicU64::new(0),
                        busy_nanos: AtomicU64::new(0),
                        lost: AtomicBool::new(false),
                    })
                })
                .collect(),
            shutdown: AtomicBool::new(false),
        });
        let first = contexts[0].clone();
        for (index, ctx) in contexts.into_iter().enumerate() {
            let pool = pool.clone();
            std::thread::Builder::new()
                .name(format!("caustic-device-{index}"))
                .spawn(move || pool.run_device(index, ctx))?;
        }
        tracing::info!(devices = pool.devices.len(), "device pool ready");
        Ok((pool, first))
    }

    /// Devices not lost.
    pub fn live(&self) -> usize {
        self.devices
            .iter()
            .filter(|d| !d.lost.load(Ordering::SeqCst))
            .count()
    }

    fn submit(&self, request: UnitRequest) {
        self.queue.lock().unwrap().push_back(request);
        self.wake.notify_one();
    }

    /// Drops the queued units of `job` (it ended; units being rendered
    /// finish and their answers go nowhere).
    pub fn forget(&self, job: &str) {
        self.queue.lock().unwrap().retain(|u| u.scene.job != job);
    }

    /// Stops the device threads once their units are done.
    pub fn shut_down(&self) {
        self.shutdown.store(true, Ordering::SeqCst);
        self.queue.lock().unwrap().clear();
        self.wake.notify_all();
    }

    fn next_unit(&self) -> Option<UnitRequest> {
        let mut queue = self.queue.lock().unwrap();
        loop {
            if self.shutdown.load(Ordering::SeqCst) {
                return None;
            }
            if let Some(unit) = queue.pop_front() {
                return Some(unit);
            }
            queue = self.wake.wait(queue).unwrap();
        }
    }

    fn run_device(&self, index: usize, ctx: GpuContext) {
        let status = self.devices[index].clone();
        let lost = Arc::new(AtomicBool::new(false));
        {
            let lost = lost.clone();
            ctx.device.set_device_lost_callback(move |reason, message| {
                tracing::error!(device = index, ?reason, "device lost: {message}");
                lost.store(true, Ordering::SeqCst);
            });
        }
        let fail_after = injected_loss(index);
        // Jobs this device has uploaded, dropped once their job is gone.
        let mut jobs: Vec<(Weak<SpreadScene>, RenderJob)> = Vec::new();
        while let Some(unit) = self.next_unit() {
            jobs.retain(|(scene, _)| scene.strong_count() > 0);
            if fail_after == Some(status.units.load(Ordering::SeqCst)) {
                tracing::warn!(device = index, "CAUSTIC_FAIL_DEVICE: destroying the device");
                ctx.device.destroy();
            }
            let started = Instant::now();
            let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                render_unit(&ctx, &mut jobs, &unit)
            }))
            .unwrap_or_else(|panic| {
                // The job may hold half-written GPU state: start it afresh.
                jobs.retain(|(scene, _)| !Weak::ptr_eq(scene, &Arc::downgrade(&unit.scene)));
                Err(anyhow::anyhow!(
                    "internal error: {}",
                    crate::panic_message(&*panic)
                ))
            });
            let lost_now = lost.load(Ordering::SeqCst);
            let answer = match outcome {
                Ok((film, integrator)) if !lost_now => {
                    let seconds = started.elapsed().as_secs_f64();
                    let (a, b) = unit.samples;
                    let pixels = film.width as u64 * film.height as u64;
                    status
                        .samples
                        .fetch_add(pixels * (b - a) as u64, Ordering::Relaxed);
                    status.units.fetch_add(1, Ordering::SeqCst);
                    status
                        .busy_nanos
                        .fetch_add((seconds * 1e9) as u64, Ordering::Relaxed);
                    UnitOutcome::Done {
                        samples: unit.samples,
                        film,
                        seconds,
                        integrator,
                    }
                }
                _ if lost_now => UnitOutcome::Lost {
                    samples: unit.samples,
                    device: index,
                },
                Err(e) => UnitOutcome::Failed(format!("{e:#}")),
                Ok(_) => unreachable!("a lost device's answer is Lost"),
            };
            let is_lost = matches!(answer, UnitOutcome::Lost { .. });
            let _ = unit.reply.send(answer);
            if is_lost {
                status.lost.store(true, Ordering::SeqCst);
                // Units queued for no device in particular stay for the others.
                self.wake.notify_all();
                return;
            }
        }
    }
}

/// Renders `unit` on this device (uploading its scene the first time).
fn render_unit(
    ctx: &GpuContext,
    jobs: &mut Vec<(Weak<SpreadScene>, RenderJob)>,
    unit: &UnitRequest,
) -> anyhow::Result<(crate::film::FilmSnapshot, crate::render::IntegratorKind)> {
    let index = match jobs
        .iter()
        .position(|(scene, _)| Weak::ptr_eq(scene, &Arc::downgrade(&unit.scene)))
    {
        Some(i) => i,
        None => {
            let s = &unit.scene;
            let job = RenderJob::from_layout(ctx, &s.scene, &s.layout, s.settings.clone())?;
            jobs.push((Arc::downgrade(&unit.scene), job));
            jobs.len() - 1
        }
    };
    let job = &mut jobs[index].1;
    let (film, non_finite) = job.render_range(ctx, unit.samples)?;
    anyhow::ensure!(non_finite == 0, crate::render::non_finite_error(non_finite));
    Ok((film, job.progress().integrator))
}
