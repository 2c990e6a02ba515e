//! One job spread over the device pool, as the render thread sees it: its
//! samples cut into units sized by the devices' measured speed, a window
//! of them in flight, the answers merged into one film in sample order (so
//! the image does not depend on which device rendered what, and a
//! checkpoint holds exactly samples [0, spp_done)).

use super::{DevicePool, SpreadScene, UnitOutcome, UnitRequest};
use crate::cluster::merge::MergedFilm;
use crate::film::FilmSnapshot;
use crate::render::{IntegratorKind, Progress, RenderSettings, Resume};
use anyhow::Result;
use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};

/// Device time a unit aims at once the devices' speed is known: long
/// against a unit's readback and merge, short against a job.
const UNIT_SECONDS: f64 = 0.5;

/// How long the render thread waits for a unit's answer in one step.
const STEP_WAIT: Duration = Duration::from_millis(20);

/// Units a job keeps in flight per live device (one rendering, one
/// waiting, so a device never idles between units).
const IN_FLIGHT_PER_DEVICE: usize = 2;

pub struct SpreadRender {
    pool: Arc<DevicePool>,
    scene: Arc<SpreadScene>,
    pub settings: RenderSettings,
    film: MergedFilm,
    /// Samples [0, merged) of every pixel are in `film`.
    merged: u32,
    /// Answers past a gap, merged once the gap fills (at most the window).
    waiting: BTreeMap<u32, (u32, FilmSnapshot)>,
    /// Sample ranges handed back by lost devices, issued before new ones.
    reissue: VecDeque<(u32, u32)>,
    /// Samples [0, issued) were handed out.
    issued: u32,
    in_flight: usize,
    /// Samples the job ends at (lowered by a time limit).
    target: u32,
    /// Samples per second of one device, measured from the answers.
    spp_per_second: Option<f64>,
    integrator: IntegratorKind,
    started: Instant,
    elapsed_before: Duration,
    tx: Sender<UnitOutcome>,
    rx: Receiver<UnitOutcome>,
    /// Merge time per unit on the render thread (seconds, summed) and units.
    merge_seconds: f64,
    units_merged: u64,
}

impl SpreadRender {
    /// Starts `scene`'s job on the pool, from `resume` where it has one.
    pub fn start(
        pool: Arc<DevicePool>,
        scene: SpreadScene,
        resume: Option<&Resume>,
    ) -> Result<Self> {
        let settings = scene.settings.clone();
        let (width, height) = (settings.width, settings.height);
        let mut film = MergedFilm::new(width, height);
        let (mut merged, mut elapsed_before) = (0, Duration::ZERO);
        if let Some(r) = resume {
            anyhow::ensure!(
                r.rows_done == 0 && r.adaptive.is_none() && r.spp_done <= settings.spp,
                "the checkpoint ({} spp, {} rows) is not one of whole sample rounds of this job",
                r.spp_done,
                r.rows_done
            );
            anyhow::ensure!(
                (r.film.width, r.film.height) == (width, height),
                "the checkpoint is {}x{}, the job {width}x{height}",
                r.film.width,
                r.film.height
            );
            film.add(&r.film);
            merged = r.spp_done;
            elapsed_before = r.elapsed;
        }
        let (tx, rx) = std::sync::mpsc::channel();
        Ok(SpreadRender {
            pool,
            integrator: settings.integrator,
            target: settings.spp,
            settings,
            scene: Arc::new(scene),
            film,
            merged,
            waiting: BTreeMap::new(),
            reissue: VecDeque::new(),
            issued: merged,
            in_flight: 0,
            spp_per_second: None,
            started: Instant::now(),
            elapsed_before,
            tx,
            rx,
            merge_seconds: 0.0,
            units_merged: 0,
        })
    }

    pub fn finished(&self) -> bool {
        self.merged >= self.target
    }

    /// Hands out units up to the window, then merges the answers that
    /// arrive within a short wait.
    pub fn step(&mut self) -> Result<Progress> {
        let live = self.pool.live();
        anyhow::ensure!(live > 0, "every device of --adapters is lost");
        while self.in_flight < live * IN_FLIGHT_PER_DEVICE {
            let Some(samples) = self.next_range(live) else {
                break;
            };
            self.in_flight += 1;
            self.pool.submit(UnitRequest {
                scene: self.scene.clone(),
                samples,
                reply: self.tx.clone(),
            });
        }
        let mut wait = STEP_WAIT;
        loop {
            match self.rx.recv_timeout(wait) {
                Ok(outcome) => self.receive(outcome)?,
                Err(RecvTimeoutError::Timeout) => break,
                Err(RecvTimeoutError::Disconnected) => unreachable!("the job holds a sender"),
            }
            wait = Duration::ZERO;
        }
        Ok(self.progress())
    }

    /// The next range to render: one a lost device handed back, else new
    /// samples, sized to UNIT_SECONDS of one device (one sample until the
    /// speed is known, so the first image comes at once) and split evenly
    /// over the devices at the job's end.
    fn next_range(&mut self, live: usize) -> Option<(u32, u32)> {
        if let Some(range) = self.reissue.pop_front() {
            return Some(range);
        }
        let remaining = self.target.saturating_sub(self.issued);
        if remaining == 0 {
            return None;
        }
        let by_time =
            self.spp_per_second
                .map_or(1.0, |speed| (speed * UNIT_SECONDS).floor().max(1.0)) as u32;
        let even_tail = remaining.div_ceil(live as u32);
        let spp = by_time.min(even_tail).max(1);
        let range = (self.issued, self.issued + spp);
        self.issued = range.1;
        Some(range)
    }

    fn receive(&mut self, outcome: UnitOutcome) -> Result<()> {
        self.in_flight -= 1;
        match outcome {
            UnitOutcome::Done {
                samples,
                film,
                seconds,
                integrator,
            } => {
                let speed = (samples.1 - samples.0) as f64 / seconds.max(1e-6);
                // An average that follows the devices' speed as passes settle.
                self.spp_per_second = Some(match self.spp_per_second {
                    Some(s) => 0.7 * s + 0.3 * speed,
                    None => speed,
                });
                self.integrator = integrator;
                self.waiting.insert(samples.0, (samples.1, film));
                self.merge_in_order();
            }
            UnitOutcome::Lost { samples, device } => {
                tracing::warn!(job = %self.scene.job, device, ?samples, "a lost device's unit goes to the others");
                self.reissue.push_back(samples);
            }
            UnitOutcome::Failed(why) => anyhow::bail!(why),
        }
        Ok(())
    }

    fn merge_in_order(&mut self) {
        while self.merged < self.target
            && let Some((end, film)) = self.waiting.remove(&self.merged)
        {
            let started = Instant::now();
            self.film.add(&film);
            self.merge_seconds += started.elapsed().as_secs_f64();
            self.units_merged += 1;
            self.merged = end;
        }
    }

    /// Ends the job at the samples merged now (a time limit was hit), or
    /// at its first unit's.
    pub fn stop_early(&mut self) {
        self.target = self.merged.max(1).min(self.target);
    }

    pub fn progress(&self) -> Progress {
        Progress {
            integrator: self.integrator,
            spp_done: self.merged,
            spp_target: self.target,
            elapsed: self.elapsed_before + self.started.elapsed(),
            rays: 0,
            adaptive: None,
        }
    }

    /// The job on one device from now on, for a camera change (its
    /// accumulation restarts; one device's passes answer a viewer sooner
    /// than the pool's units).
    pub fn to_one_device(
        &self,
        ctx: &crate::render::GpuContext,
    ) -> Result<crate::render::RenderJob> {
        let s = &self.scene;
        crate::render::RenderJob::from_layout(ctx, &s.scene, &s.layout, self.settings.clone())
    }

    pub fn mean(&self) -> crate::output::Image {
        self.film.mean()
    }

    pub fn resume_state(&self) -> Resume {
        Resume {
            film: self.film.snapshot(),
            spp_done: self.merged,
            rows_done: 0,
            elapsed: self.progress().elapsed,
            adaptive: None,
        }
    }
}

/// The job ended (finished, cancelled or failed): its queued units go, and
/// answers of units being rendered go nowhere.
impl Drop for SpreadRender {
    fn drop(&mut self) {
        self.pool.forget(&self.scene.job);
        if self.units_merged > 0 {
            tracing::info!(
                job = %self.scene.job,
                units = self.units_merged,
                merge_ms_per_unit = self.merge_seconds * 1e3 / self.units_merged as f64,
                "spread job ended"
            );
        }
    }
}
