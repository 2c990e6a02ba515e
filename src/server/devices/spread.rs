//! One job spread over the device pool, as the render thread sees it: its
//! samples cut into units sized by the devices' measured speed, a window
//! of them in flight, each device adding its units to its own film. The
//! job runs in segments (to its next checkpoint, or about SEGMENT_SECONDS
//! of the pool's rendering): at a segment's end every device's film is
//! taken and added, in f64, to the job's film, which therefore always
//! holds exactly samples [0, merged) (so the image does not depend on
//! which device rendered what, and a checkpoint or a restart resumes a
//! prefix). A viewer's frame adds copies of the devices' films to it.

use super::{DevicePool, FilmRequest, SpreadScene, UnitOutcome, UnitRequest};
use crate::cluster::merge::MergedFilm;
use crate::cluster::unit::RangeSet;
use crate::film::FilmSnapshot;
use crate::render::{IntegratorKind, Progress, RenderSettings, Resume};
use anyhow::Result;
use std::collections::VecDeque;
use std::sync::Arc;
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::time::{Duration, Instant};

/// Device time a unit aims at once the devices' speed is known: long
/// against a unit's bookkeeping, short against a segment.
const UNIT_SECONDS: f64 = 0.5;

/// The pool's rendering a segment aims at: the most a lost device costs
/// (its film since the last segment's end is rendered again), and how
/// often the job's progress moves while nobody watches.
const SEGMENT_SECONDS: f64 = 5.0;

/// How often a watched job's frame gets fresh copies of the devices' films.
const VIEWER_COPIES: Duration = Duration::from_secs(1);

/// How long the render thread waits for a unit's answer in one step.
const STEP_WAIT: Duration = Duration::from_millis(20);

/// Units a job keeps in flight per live device (one rendering, one
/// waiting, so a device never idles between units).
const IN_FLIGHT_PER_DEVICE: usize = 2;

/// What the render thread knows of one device's film of the job.
#[derive(Default)]
struct DeviceFilm {
    /// Samples rendered into it (from the device's answers).
    ranges: RangeSet,
    /// The last copy read for a viewer.
    copy: Option<FilmSnapshot>,
    /// A film request is outstanding.
    asked: bool,
    lost: bool,
}

pub struct SpreadRender {
    pool: Arc<DevicePool>,
    scene: Arc<SpreadScene>,
    pub settings: RenderSettings,
    film: MergedFilm,
    /// Samples [0, merged) of every pixel are in `film`.
    merged: u32,
    /// Films taken from the devices, added to `film` once with `merged`
    /// they cover a prefix (at once, unless a device was lost mid-segment).
    taken: Vec<(RangeSet, FilmSnapshot)>,
    devices: Vec<DeviceFilm>,
    /// Sample ranges lost with a device, issued before new ones.
    reissue: VecDeque<(u32, u32)>,
    /// Samples [0, issued) were handed out.
    issued: u32,
    in_flight: usize,
    /// The current segment's end: units stay below it.
    segment_end: u32,
    /// Samples the job ends at (lowered by a time limit).
    target: u32,
    /// Samples per second of one device, measured from the answers.
    spp_per_second: Option<f64>,
    integrator: IntegratorKind,
    watched: bool,
    last_copies: Option<Instant>,
    started: Instant,
    elapsed_before: Duration,
    tx: Sender<UnitOutcome>,
    rx: Receiver<UnitOutcome>,
    /// Time the render thread spent adding films (seconds), and films.
    merge_seconds: f64,
    films_merged: u64,
    units_rendered: u64,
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
        let devices = pool.devices.iter().map(|_| DeviceFilm::default()).collect();
        let mut render = SpreadRender {
            pool,
            integrator: settings.integrator,
            target: settings.spp,
            settings,
            scene: Arc::new(scene),
            film,
            merged,
            taken: Vec::new(),
            devices,
            reissue: VecDeque::new(),
            issued: merged,
            in_flight: 0,
            segment_end: merged,
            spp_per_second: None,
            watched: false,
            last_copies: None,
            started: Instant::now(),
            elapsed_before,
            tx,
            rx,
            merge_seconds: 0.0,
            films_merged: 0,
            units_rendered: 0,
        };
        render.segment_end = render.next_segment_end_after(merged);
        Ok(render)
    }

    pub fn finished(&self) -> bool {
        self.merged >= self.target
    }

    /// Whether a viewer watches: its frames then add copies of the
    /// devices' films every VIEWER_COPIES.
    pub fn set_watched(&mut self, watched: bool) {
        self.watched = watched;
    }

    /// Hands out units up to the window, merges the answers that arrive
    /// within a short wait, and asks for the films the job needs.
    pub fn step(&mut self) -> Result<Progress> {
        let live = self.pool.live();
        anyhow::ensure!(live > 0, "every device of --adapters is lost");
        self.issue(live);
        let mut wait = STEP_WAIT;
        loop {
            match self.rx.recv_timeout(wait) {
                Ok(outcome) => self.receive(outcome)?,
                Err(RecvTimeoutError::Timeout) => break,
                Err(RecvTimeoutError::Disconnected) => unreachable!("the job holds a sender"),
            }
            wait = Duration::ZERO;
        }
        self.ask_for_films();
        // A segment that just began (its films were asked for) renders at once.
        self.issue(live);
        Ok(self.progress())
    }

    fn issue(&mut self, live: usize) {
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
    }

    /// The next range to render: one a lost device held, else new samples
    /// of the segment, sized to UNIT_SECONDS of one device (one sample
    /// until the speed is known, so the first image comes at once) and
    /// split evenly over the devices at the segment's end.
    fn next_range(&mut self, live: usize) -> Option<(u32, u32)> {
        if let Some(range) = self.reissue.pop_front() {
            return Some(range);
        }
        let remaining = self.segment_end.saturating_sub(self.issued);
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

    /// At a segment's end (all its units rendered), takes every device's
    /// film and begins the next segment; while a viewer watches, asks for
    /// copies every VIEWER_COPIES.
    fn ask_for_films(&mut self) {
        if self.devices.iter().any(|d| d.asked) || self.finished() {
            return;
        }
        let segment_rendered =
            self.issued >= self.segment_end && self.reissue.is_empty() && self.in_flight == 0;
        let copies_due = self.watched
            && self
                .last_copies
                .is_none_or(|t| t.elapsed() >= VIEWER_COPIES);
        if !segment_rendered && !copies_due {
            return;
        }
        for (device, film) in self.devices.iter_mut().enumerate() {
            if film.lost || film.ranges.is_empty() {
                continue;
            }
            film.asked = true;
            self.pool.ask_film(
                device,
                FilmRequest {
                    scene: self.scene.clone(),
                    take: segment_rendered,
                    reply: self.tx.clone(),
                },
            );
        }
        if segment_rendered {
            // Film requests come before units on each device: the next
            // segment's units go into cleared films.
            let ended = self.segment_end;
            self.segment_end = self.next_segment_end_after(ended);
        } else {
            self.last_copies = Some(Instant::now());
        }
    }

    /// Where the segment after samples [0, `ended`) ends: the job's end,
    /// its next checkpoint, or SEGMENT_SECONDS of the live devices'
    /// rendering (one sample while their speed is unknown).
    fn next_segment_end_after(&self, ended: u32) -> u32 {
        let live = self.pool.live().max(1) as f64;
        let by_time = self.spp_per_second.map_or(1, |speed| {
            (speed * live * SEGMENT_SECONDS).clamp(1.0, u32::MAX as f64) as u32
        });
        let checkpoint = crate::render::checkpoint_after(self.scene.checkpoints.as_deref(), ended);
        self.target
            .min(ended.saturating_add(by_time))
            .min(checkpoint.unwrap_or(u32::MAX))
            .max(ended)
    }

    fn receive(&mut self, outcome: UnitOutcome) -> Result<()> {
        match outcome {
            UnitOutcome::Rendered {
                samples,
                device,
                seconds,
                integrator,
            } => {
                self.in_flight -= 1;
                self.units_rendered += 1;
                let speed = (samples.1 - samples.0) as f64 / seconds.max(1e-6);
                // An average that follows the devices' speed as passes settle.
                self.spp_per_second = Some(match self.spp_per_second {
                    Some(s) => 0.7 * s + 0.3 * speed,
                    None => speed,
                });
                self.integrator = integrator;
                self.devices[device].ranges.insert(samples);
            }
            UnitOutcome::Film {
                device,
                ranges,
                film,
                taken,
            } => {
                let held = &mut self.devices[device];
                held.asked = false;
                if taken {
                    held.copy = None;
                    held.ranges = held.ranges.without(&ranges);
                    self.taken.push((ranges, film));
                    self.merge_taken();
                } else {
                    held.copy = Some(film);
                }
            }
            UnitOutcome::Lost { device, unit } => {
                let held = &mut self.devices[device];
                let lost: Vec<_> = held.ranges.iter().chain(unit).collect();
                tracing::warn!(job = %self.scene.job, device, ?lost, "a lost device's samples go to the others");
                if unit.is_some() {
                    self.in_flight -= 1;
                }
                *held = DeviceFilm {
                    lost: true,
                    ..DeviceFilm::default()
                };
                self.reissue.extend(lost);
            }
            UnitOutcome::Failed(why) => anyhow::bail!(why),
        }
        Ok(())
    }

    /// Adds the taken films to the job's film once they and `merged`
    /// cover a prefix of the samples.
    fn merge_taken(&mut self) {
        let mut covered = RangeSet::of((0, self.merged));
        for (ranges, _) in &self.taken {
            covered.extend(ranges);
        }
        if !covered.is_prefix() {
            return;
        }
        let end = covered.total();
        let started = Instant::now();
        for (_, film) in self.taken.drain(..) {
            self.film.add(&film);
            self.films_merged += 1;
        }
        self.merge_seconds += started.elapsed().as_secs_f64();
        self.merged = end;
    }

    /// Ends the job with the samples handed out so far (a time limit was
    /// hit), or at its first sample.
    pub fn stop_early(&mut self) {
        self.target = self.issued.max(1).min(self.target);
        self.segment_end = self.segment_end.min(self.target);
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

    /// The devices rendering the job, with their pixel-samples per second.
    pub fn devices(&self) -> Vec<(String, f64)> {
        self.pool
            .devices
            .iter()
            .zip(&self.devices)
            .filter(|(_, film)| !film.lost)
            .map(|(status, _)| (status.name.clone(), status.samples_per_second()))
            .collect()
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

    /// The image of the merged film, with the devices' latest copies and
    /// the films taken but not yet merged (a viewer's frame).
    pub fn mean(&self) -> crate::output::Image {
        let extra: Vec<&FilmSnapshot> = self
            .taken
            .iter()
            .map(|(_, film)| film)
            .chain(self.devices.iter().filter_map(|d| d.copy.as_ref()))
            .collect();
        self.film.mean_with(&extra)
    }

    /// The merged film: samples [0, merged), for checkpoints and restarts.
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
        if self.films_merged > 0 {
            tracing::info!(
                job = %self.scene.job,
                units = self.units_rendered,
                films = self.films_merged,
                merge_ms_per_film = self.merge_seconds * 1e3 / self.films_merged as f64,
                "spread job ended"
            );
        }
    }
}
