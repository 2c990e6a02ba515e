//! Every GPU of a host (`serve --adapters`): one device thread per adapter,
//! each with its own wgpu device, scene uploads and pipelines, rendering
//! work units (sample ranges of a job, as the cluster's units are) that the
//! render thread hands out (spread.rs). Each device keeps its own film of a
//! job across the units it renders; the render thread reads it back only
//! when something needs it (a viewer's frame, a checkpoint, the end of a
//! segment). A device that is lost (its submissions fail) hands back its
//! unit and the samples its film held; the others render them again.

mod spread;

pub use spread::SpreadRender;

use crate::cluster::unit::RangeSet;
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
    /// The job's `checkpoints` setting: segments end at each.
    pub checkpoints: Option<Vec<u32>>,
}

/// Samples [first, end) of every pixel of `scene`, added to the film of
/// whichever device takes it.
struct UnitRequest {
    scene: Arc<SpreadScene>,
    samples: (u32, u32),
    reply: Sender<UnitOutcome>,
}

/// The render thread asks one device for its film of a job: a copy for a
/// viewer's frame (`take` false), or the film itself, which the device
/// then clears.
struct FilmRequest {
    scene: Arc<SpreadScene>,
    take: bool,
    reply: Sender<UnitOutcome>,
}

/// What a device thread does next: film requests come before units, so a
/// film taken at a segment's end holds that segment's samples only.
enum Work {
    Film(FilmRequest),
    Unit(UnitRequest),
}

/// A device's answers to the render thread.
pub enum UnitOutcome {
    /// The samples are in the device's film.
    Rendered {
        samples: (u32, u32),
        device: usize,
        /// Device time of the render.
        seconds: f64,
        integrator: crate::render::IntegratorKind,
    },
    /// The device's film of the job and the samples it holds.
    Film {
        device: usize,
        ranges: RangeSet,
        film: crate::film::FilmSnapshot,
        taken: bool,
    },
    /// The device was lost: the samples its film held are gone, and so is
    /// `unit` if it was rendering one of the job's.
    Lost {
        device: usize,
        unit: Option<(u32, u32)>,
    },
    /// The unit cannot render anywhere (the job fails with this).
    Failed(String),
}

/// A job as one device holds it: its uploads and its film.
struct DeviceJob {
    scene: Weak<SpreadScene>,
    render: RenderJob,
    /// Samples in the film.
    ranges: RangeSet,
    reply: Sender<UnitOutcome>,
}

/// What `/readyz` and `/metrics` say of one adapter.
pub struct DeviceStatus {
    pub name: String,
    pub samples: AtomicU64,
    pub units: AtomicU64,
    /// Films read back to the render thread.
    pub films_read: AtomicU64,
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

/// Units for any device, and film requests for each.
#[derive(Default)]
struct Queues {
    units: VecDeque<UnitRequest>,
    films: Vec<VecDeque<FilmRequest>>,
}

/// The device threads and the queues they take from.
pub struct DevicePool {
    queue: Mutex<Queues>,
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
            queue: Mutex::new(Queues {
                units: VecDeque::new(),
                films: contexts.iter().map(|_| VecDeque::new()).collect(),
            }),
            wake: Condvar::new(),
            devices: contexts
                .iter()
                .enumerate()
                .map(|(i, ctx)| {
                    Arc::new(DeviceStatus {
                        name: format!("{i}: {}", ctx.adapter_name()),
                        samples: AtomicU64::new(0),
                        units: AtomicU64::new(0),
                        films_read: AtomicU64::new(0),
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
        self.queue.lock().unwrap().units.push_back(request);
        self.wake.notify_one();
    }

    fn ask_film(&self, device: usize, request: FilmRequest) {
        self.queue.lock().unwrap().films[device].push_back(request);
        self.wake.notify_all();
    }

    /// Drops the queued units and film requests of `job` (it ended; units
    /// being rendered finish and their answers go nowhere).
    pub fn forget(&self, job: &str) {
        let mut queue = self.queue.lock().unwrap();
        queue.units.retain(|u| u.scene.job != job);
        for films in &mut queue.films {
            films.retain(|f| f.scene.job != job);
        }
    }

    /// Stops the device threads once their units are done.
    pub fn shut_down(&self) {
        self.shutdown.store(true, Ordering::SeqCst);
        let mut queue = self.queue.lock().unwrap();
        queue.units.clear();
        queue.films.iter_mut().for_each(VecDeque::clear);
        drop(queue);
        self.wake.notify_all();
    }

    fn next_work(&self, device: usize) -> Option<Work> {
        let mut queue = self.queue.lock().unwrap();
        loop {
            if self.shutdown.load(Ordering::SeqCst) {
                return None;
            }
            if let Some(film) = queue.films[device].pop_front() {
                return Some(Work::Film(film));
            }
            if let Some(unit) = queue.units.pop_front() {
                return Some(Work::Unit(unit));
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
        // Jobs this device holds, dropped once their job is gone.
        let mut jobs: Vec<DeviceJob> = Vec::new();
        while let Some(work) = self.next_work(index) {
            jobs.retain(|j| j.scene.strong_count() > 0);
            if fail_after == Some(status.units.load(Ordering::SeqCst)) {
                tracing::warn!(device = index, "CAUSTIC_FAIL_DEVICE: destroying the device");
                ctx.device.destroy();
            }
            let started = Instant::now();
            let (scene, unit, reply) = match &work {
                Work::Unit(u) => (u.scene.clone(), Some(u.samples), u.reply.clone()),
                Work::Film(f) => (f.scene.clone(), None, f.reply.clone()),
            };
            let outcome = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
                do_work(&ctx, index, &mut jobs, work)
            }))
            .unwrap_or_else(|panic| {
                // The job may hold half-written GPU state: it fails.
                jobs.retain(|j| !Weak::ptr_eq(&j.scene, &Arc::downgrade(&scene)));
                Err(anyhow::anyhow!(
                    "internal error: {}",
                    crate::panic_message(&*panic)
                ))
            });
            if outcome.is_err() {
                // A lost device's callback runs when the device is polled.
                let _ = ctx.wait_idle();
            }
            if lost.load(Ordering::SeqCst) {
                // Every job this device holds loses its film here.
                let mut told = false;
                for job in &jobs {
                    let this = Weak::ptr_eq(&job.scene, &Arc::downgrade(&scene));
                    told |= this;
                    let _ = job.reply.send(UnitOutcome::Lost {
                        device: index,
                        unit: unit.filter(|_| this),
                    });
                }
                if !told {
                    let _ = reply.send(UnitOutcome::Lost {
                        device: index,
                        unit,
                    });
                }
                status.lost.store(true, Ordering::SeqCst);
                // Units queued for no device in particular stay for the others.
                self.wake.notify_all();
                return;
            }
            let answer = match outcome {
                Ok(answer) => answer,
                Err(e) => UnitOutcome::Failed(format!("{e:#}")),
            };
            if let UnitOutcome::Rendered {
                samples: (a, b), ..
            } = answer
            {
                let pixels = scene.settings.width as u64 * scene.settings.height as u64;
                status
                    .samples
                    .fetch_add(pixels * (b - a) as u64, Ordering::Relaxed);
                status.units.fetch_add(1, Ordering::SeqCst);
                status
                    .busy_nanos
                    .fetch_add(started.elapsed().as_nanos() as u64, Ordering::Relaxed);
            }
            if let UnitOutcome::Film { .. } = answer {
                status.films_read.fetch_add(1, Ordering::Relaxed);
            }
            let _ = reply.send(answer);
        }
    }
}

/// Renders a unit into this device's film of its job (uploading the job
/// the first time), or reads the film back.
fn do_work(
    ctx: &GpuContext,
    device: usize,
    jobs: &mut Vec<DeviceJob>,
    work: Work,
) -> anyhow::Result<UnitOutcome> {
    let scene = match &work {
        Work::Unit(u) => &u.scene,
        Work::Film(f) => &f.scene,
    };
    let held = jobs
        .iter()
        .position(|j| Weak::ptr_eq(&j.scene, &Arc::downgrade(scene)));
    match work {
        Work::Unit(unit) => {
            let started = Instant::now();
            let index = match held {
                Some(i) => i,
                None => {
                    let s = &unit.scene;
                    let render =
                        RenderJob::from_layout(ctx, &s.scene, &s.layout, s.settings.clone())?;
                    jobs.push(DeviceJob {
                        scene: Arc::downgrade(&unit.scene),
                        render,
                        ranges: RangeSet::default(),
                        reply: unit.reply.clone(),
                    });
                    jobs.len() - 1
                }
            };
            let job = &mut jobs[index];
            let non_finite = job.render.add_range(ctx, unit.samples)?;
            anyhow::ensure!(non_finite == 0, crate::render::non_finite_error(non_finite));
            job.ranges.insert(unit.samples);
            Ok(UnitOutcome::Rendered {
                samples: unit.samples,
                device,
                seconds: started.elapsed().as_secs_f64(),
                integrator: job.render.progress().integrator,
            })
        }
        Work::Film(request) => {
            let Some(index) = held else {
                anyhow::bail!("internal error: device {device} was asked for a film it never held")
            };
            let job = &mut jobs[index];
            let film = if request.take {
                job.render.take_film(ctx)?
            } else {
                job.render.snapshot(ctx)?
            };
            let ranges = if request.take {
                std::mem::take(&mut job.ranges)
            } else {
                job.ranges.clone()
            };
            Ok(UnitOutcome::Film {
                device,
                ranges,
                film,
                taken: request.take,
            })
        }
    }
}
