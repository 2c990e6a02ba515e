//! `--integrator auto`: which integrator renders a job, decided on the job
//! itself (the measurements behind each rule are in docs/benchmarks.md,
//! "The `auto` policy").
//!
//! - On a GPU the wavefront builds on a thread of its own after the job's
//!   first two passes (`WavefrontBuild`), while the megakernel renders, if
//!   the rest of the job is long enough for a trial (`worth_building`);
//!   a shorter job stays on the megakernel. The trial never waits for the
//!   build, it starts at the first pass after the build is done. (A CPU adapter renders on the cores the build
//!   would take: it builds the wavefront when the trial starts.)
//! - After at least two megakernel passes the wavefront renders one warm-up
//!   pass (untimed: some drivers compile a pipeline at its first dispatch)
//!   no larger than a job's first pass, however far the schedule has grown
//!   by then. Then the megakernel renders a trial pass that fills the
//!   wavefront's path pool once, the wavefront one of the same size, and
//!   the integrator with the lower time per row-sample renders the rest
//!   (CPU adapters measure two such pairs and keep each integrator's
//!   faster pass; a pair whose wavefront pass was slower than its warm-up,
//!   when the adapter was busy with something else, gets one pair more). A
//!   pass of a full pool has only full waves, so the wavefront's time per
//!   path is the one it keeps for the whole job; on a fast GPU at 512² the
//!   trial ends at sample 18 of a 256 spp job.
//! - Where a pool-filling pass would run too long (slow adapters), or the
//!   job is too short to spare one, the trial waits for a pass of half the
//!   target length and measures the largest pass that fits in a few pass
//!   targets (longer passes, less timing noise); a short job on a fast GPU
//!   runs no trial.
//!
//! Both integrators give every sample the same value, so every pass,
//! warm-up and trial included, is part of the image.
//!
//! Every scene runs the trial, one material class included: on the H100
//! the wavefront renders the bunny box (diffuse only, 69k triangles) 1.3x
//! faster at 512², and a one-class rule sent it to the megakernel.

use super::schedule::{Schedule, first_pass_units, units};
use crate::gpu::GpuContext;
use crate::integrator::{self, Integrator, IntegratorKind, IntegratorSetup};
use anyhow::{Result, anyhow};
use std::thread::JoinHandle;
use std::time::Duration;

/// Passes before the trial: the first ones are short and carry one-time
/// costs (lazy buffer initialisation, a cold GPU clock).
pub(super) const TRIAL_AFTER_PASSES: u32 = 2;
/// On a GPU a job builds the wavefront for its trial only when the rest of
/// it, at the megakernel's speed, takes at least this many times the
/// megakernel's pipeline creation: the wavefront's build takes about twice
/// that, and a job that ends before its trial pays for a compilation beside
/// its passes and gains nothing (docs/benchmarks.md, "The rerun,
/// 2026-12-22").
const TRIAL_JOB_PIPELINES: f64 = 4.0;

/// Whether a GPU job with `remaining` render time left is long enough to
/// build the wavefront for a trial.
pub(super) fn worth_building(remaining: Duration, megakernel_pipeline: Duration) -> bool {
    remaining.as_secs_f64() >= TRIAL_JOB_PIPELINES * megakernel_pipeline.as_secs_f64()
}
/// A pool-filling trial pass may take up to this many pass targets.
const TRIAL_STRETCH: f64 = 4.0;
/// The trial waits for a job with this many pool-filling passes left; on
/// shorter ones it falls back to a pass of half the target length.
const TRIAL_SHARE: f64 = 4.0;
/// The fallback trial runs at this pass at the latest.
const TRIAL_LATEST_PASS: u32 = 12;

/// The wavefront of an `auto` job, built on a thread of its own: it
/// compiles while the megakernel renders. Dropped unfinished (a job that
/// ended before its trial), it waits for the build: a detached build
/// would outlive its job, and a process that exited while the driver
/// compiled on that thread crashed in the driver (NVIDIA, after `caustic
/// bench --auto` had written its results).
pub(super) struct WavefrontBuild(Option<JoinHandle<Result<Box<dyn Integrator + Send>>>>);

impl WavefrontBuild {
    pub fn spawn(ctx: &GpuContext, setup: &IntegratorSetup) -> Self {
        let ctx = ctx.clone();
        let setup = IntegratorSetup {
            kind: IntegratorKind::Wavefront,
            ..*setup
        };
        WavefrontBuild(Some(std::thread::spawn(move || {
            integrator::create(&ctx, &setup)
        })))
    }

    pub fn is_finished(&self) -> bool {
        self.0.as_ref().is_none_or(JoinHandle::is_finished)
    }

    /// Waits for the build.
    pub fn finish(mut self) -> Result<Box<dyn Integrator + Send>> {
        let handle = self.0.take().expect("only finish and drop take the build");
        handle
            .join()
            .unwrap_or_else(|_| Err(anyhow!("building the wavefront integrator panicked")))
    }
}

impl Drop for WavefrontBuild {
    fn drop(&mut self) {
        if let Some(handle) = self.0.take() {
            // Its result (or panic) belongs to a job that no longer wants it.
            let _ = handle.join();
        }
    }
}

/// The integrator rendering a job's passes, and which one it is.
pub(super) struct Active {
    pub integrator: Box<dyn Integrator + Send>,
    pub kind: IntegratorKind,
}

impl Active {
    /// Makes `other` the active integrator and returns the one it replaced.
    fn swap(
        &mut self,
        other: Box<dyn Integrator + Send>,
        kind: IntegratorKind,
    ) -> Box<dyn Integrator + Send> {
        self.kind = kind;
        std::mem::replace(&mut self.integrator, other)
    }
}

/// What the next pass is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Role {
    Render,
    /// The wavefront's first pass: part of the image, not timed.
    WarmUp,
    /// Timed for the trial, at the size the trial set.
    Trial,
}

impl Role {
    /// Whether a pass of this role rendered by `kind` resizes the schedule:
    /// the warm-up may have compiled, and the trial's two passes have the
    /// same size.
    pub fn resizes_schedule(self, kind: IntegratorKind) -> bool {
        match self {
            Role::Render => true,
            Role::WarmUp => false,
            Role::Trial => kind == IntegratorKind::Wavefront,
        }
    }
}

/// Seconds per row-sample each integrator took in the `auto` trial.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct TrialTimes {
    pub megakernel: f64,
    pub wavefront: f64,
}

impl TrialTimes {
    pub fn faster(&self) -> IntegratorKind {
        if self.megakernel <= self.wavefront {
            IntegratorKind::Megakernel
        } else {
            IntegratorKind::Wavefront
        }
    }
}

/// Where the trial stands, and the integrator that is not active.
enum Stage {
    /// The megakernel's warm-up passes.
    Warming,
    /// The wavefront renders its warm-up pass; the megakernel waits.
    WarmingWavefront(Box<dyn Integrator + Send>),
    /// The megakernel renders until its trial pass; the wavefront waits.
    MeasuringMegakernel(Box<dyn Integrator + Send>),
    /// The wavefront renders a pass of the megakernel's trial size.
    MeasuringWavefront {
        megakernel: Box<dyn Integrator + Send>,
        seconds_per_unit: f64,
    },
    Done,
}

/// The `auto` measurement of one job.
pub(super) struct AutoTrial {
    /// What the wavefront is built with.
    setup: IntegratorSetup,
    /// Row-samples of a pass that fills the wavefront's pool.
    pool_units: f64,
    /// The schedule's pass size while the wavefront's warm-up pass runs at
    /// the size of a job's first pass (a trial that starts late would
    /// otherwise warm up on a pass grown to the target, rendering much of
    /// the job with an integrator not yet measured).
    resume_work: Option<f64>,
    /// The wall time a pass aims for.
    target: Duration,
    stage: Stage,
    /// The megakernel's last pass: wall time and row-samples (its speed
    /// sizes the trial; the wavefront's warm-up may have compiled).
    megakernel_last: Option<(Duration, f64)>,
    /// Seconds per row-sample of the wavefront's warm-up pass: with its
    /// compilation and a pool not yet full, more than a sound trial pass
    /// of it takes.
    wavefront_warm_up: Option<f64>,
    /// Trial rounds (a pass of each integrator) still to measure after
    /// the one under way.
    rounds_left: u32,
    /// Whether a disturbed round has been given a round more.
    extra_round_given: bool,
    /// Each integrator's fastest trial pass of the rounds measured.
    best: Option<TrialTimes>,
    /// The row-samples the first round's passes asked for: later rounds
    /// follow at once with the same, however short the rest of the job.
    round_work: Option<f64>,
}

impl AutoTrial {
    /// What the wavefront is built with.
    pub fn setup(&self) -> &IntegratorSetup {
        &self.setup
    }

    /// The trial for a job whose wavefront would hold `pool_paths` paths;
    /// the megakernel renders first. It measures `rounds` passes of each
    /// integrator and keeps each one's fastest: more than one where pass
    /// times vary (lavapipe's vary by up to 2x, as it shares the CPU).
    pub fn new(setup: IntegratorSetup, pool_paths: u32, target: Duration, rounds: u32) -> Self {
        AutoTrial {
            pool_units: pool_units(pool_paths, setup.width, setup.height),
            resume_work: None,
            setup,
            target,
            stage: Stage::Warming,
            megakernel_last: None,
            wavefront_warm_up: None,
            rounds_left: rounds.max(1) - 1,
            extra_round_given: false,
            best: None,
            round_work: None,
        }
    }

    /// Whether the trial ended without measuring (the job is too short for
    /// it, or the wavefront failed to build): the megakernel renders the rest.
    pub fn gave_up(&self) -> bool {
        matches!(self.stage, Stage::Done)
    }

    /// Plans the next pass after `passes` passes: may switch the active
    /// integrator and size the pass. `built_wavefront` gives the wavefront
    /// built for the given setup, or None while it is still building.
    pub fn before_pass(
        &mut self,
        passes: u32,
        active: &mut Active,
        schedule: &mut Schedule,
        built_wavefront: impl FnOnce(&IntegratorSetup) -> Option<Result<Box<dyn Integrator + Send>>>,
    ) -> Role {
        let Some(last) = self
            .megakernel_last
            .filter(|_| passes >= TRIAL_AFTER_PASSES)
        else {
            return Role::Render;
        };
        match &self.stage {
            Stage::Warming => {
                if !worth_a_trial(self.pool_units, schedule, last, self.target) {
                    self.stage = Stage::Done;
                    return Role::Render;
                }
                let built = built_wavefront(&IntegratorSetup {
                    kind: IntegratorKind::Wavefront,
                    ..self.setup
                });
                match built {
                    // Still compiling: the megakernel renders on.
                    None => Role::Render,
                    Some(Ok(wavefront)) => {
                        let megakernel = active.swap(wavefront, IntegratorKind::Wavefront);
                        self.stage = Stage::WarmingWavefront(megakernel);
                        self.resume_work = Some(schedule.work);
                        let first = first_pass_units(self.setup.width, self.setup.height);
                        schedule.work = schedule.work.min(first);
                        Role::WarmUp
                    }
                    Some(Err(e)) => {
                        tracing::warn!("auto keeps the megakernel: {e:#}");
                        self.stage = Stage::Done;
                        Role::Render
                    }
                }
            }
            Stage::MeasuringMegakernel(_) => {
                if let Some(work) = self.resume_work.take() {
                    schedule.work = work;
                }
                let work = self.round_work.or_else(|| {
                    megakernel_trial_work(self.pool_units, schedule, passes, last, self.target)
                });
                match work {
                    Some(work) => {
                        self.round_work = Some(work);
                        schedule.work = work;
                        Role::Trial
                    }
                    None => Role::Render,
                }
            }
            // The same size as the megakernel's trial pass.
            Stage::MeasuringWavefront { .. } => Role::Trial,
            Stage::WarmingWavefront(_) | Stage::Done => Role::Render,
        }
    }

    /// Takes the pass of `role` just rendered: `took` for `units`
    /// row-samples. Returns the trial's times once both integrators have
    /// been measured (the faster is then active).
    pub fn after_pass(
        &mut self,
        active: &mut Active,
        role: Role,
        took: Duration,
        units: f64,
    ) -> Option<TrialTimes> {
        if active.kind == IntegratorKind::Megakernel {
            self.megakernel_last = Some((took, units));
        }
        if role == Role::Render {
            return None;
        }
        let seconds_per_unit = took.as_secs_f64() / units;
        match std::mem::replace(&mut self.stage, Stage::Done) {
            Stage::WarmingWavefront(megakernel) => {
                self.wavefront_warm_up = Some(seconds_per_unit);
                let wavefront = active.swap(megakernel, IntegratorKind::Megakernel);
                self.stage = Stage::MeasuringMegakernel(wavefront);
                None
            }
            Stage::MeasuringMegakernel(wavefront) => {
                let megakernel = active.swap(wavefront, IntegratorKind::Wavefront);
                self.stage = Stage::MeasuringWavefront {
                    megakernel,
                    seconds_per_unit,
                };
                None
            }
            Stage::MeasuringWavefront {
                megakernel,
                seconds_per_unit: megakernel_time,
            } => {
                let round = TrialTimes {
                    megakernel: megakernel_time,
                    wavefront: seconds_per_unit,
                };
                let times = match self.best {
                    Some(best) => TrialTimes {
                        megakernel: best.megakernel.min(round.megakernel),
                        wavefront: best.wavefront.min(round.wavefront),
                    },
                    None => round,
                };
                // Slower than its own warm-up: something else took the
                // adapter (seen in lavapipe bench jobs; docs/benchmarks.md).
                // A round more, once.
                let disturbed = self
                    .wavefront_warm_up
                    .is_some_and(|warm_up| seconds_per_unit > warm_up);
                if disturbed && !self.extra_round_given {
                    self.extra_round_given = true;
                    self.rounds_left += 1;
                }
                if self.rounds_left > 0 {
                    tracing::debug!(?round, disturbed, "auto trial round");
                    self.rounds_left -= 1;
                    self.best = Some(times);
                    let wavefront = active.swap(megakernel, IntegratorKind::Megakernel);
                    self.stage = Stage::MeasuringMegakernel(wavefront);
                    return None;
                }
                if times.faster() == IntegratorKind::Megakernel {
                    active.swap(megakernel, IntegratorKind::Megakernel);
                }
                Some(times)
            }
            stage => {
                self.stage = stage;
                None
            }
        }
    }
}

/// Whether the job can spare the trial's passes: a fast GPU measures on a
/// full pool, which a short job cannot spare; a slow adapter measures on
/// shorter passes of a job that is long anyway.
fn worth_a_trial(
    pool_units: f64,
    schedule: &Schedule,
    last: (Duration, f64),
    target: Duration,
) -> bool {
    let estimate = last.0.as_secs_f64() / last.1 * pool_units;
    estimate > TRIAL_STRETCH * target.as_secs_f64()
        || schedule.remaining_units() >= TRIAL_SHARE * pool_units
}

/// Row-samples of the largest pass of a `width` x `height` film that the
/// pool holds in one wave: whole sample rounds once it holds the image.
fn pool_units(pool_paths: u32, width: u32, height: u32) -> f64 {
    let rows = (pool_paths / width).max(1) as f64;
    let height = height as f64;
    if rows >= height {
        (rows / height).floor() * height
    } else {
        rows
    }
}

/// The row-samples of the megakernel's trial pass if the next pass is it.
fn megakernel_trial_work(
    pool_units: f64,
    schedule: &Schedule,
    passes: u32,
    last: (Duration, f64),
    target: Duration,
) -> Option<f64> {
    let pool_pass = units(&schedule.pass_of(pool_units));
    let estimate = last.0.as_secs_f64() / last.1 * pool_pass;
    let in_time = estimate <= TRIAL_STRETCH * target.as_secs_f64();
    let long_job = schedule.remaining_units() >= TRIAL_SHARE * pool_units;
    if pool_pass >= pool_units && in_time && long_job {
        return Some(pool_units);
    }
    let waited = last.0 >= target / 2 || passes >= TRIAL_LATEST_PASS;
    let longest = TRIAL_STRETCH * target.as_secs_f64() * last.1 / last.0.as_secs_f64().max(1e-6);
    ((!in_time || !long_job) && waited).then(|| longest.min(pool_units).max(schedule.work))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrator::{Pass, PassResources};

    const TARGET: Duration = Duration::from_millis(40);

    /// Stands in for an integrator: the simulated clock decides its speed.
    struct Idle;

    impl Integrator for Idle {
        fn encode_pass(&self, _: &mut wgpu::CommandEncoder, _: &PassResources, _: &Pass) {}
    }

    /// Seconds per row-sample of each integrator, and how many times
    /// longer the wavefront's first (warm-up) pass takes.
    #[derive(Clone, Copy)]
    struct Speeds {
        megakernel: f64,
        wavefront: f64,
        warm_up_factor: f64,
        /// Passes rendered before the wavefront's build is done.
        build_passes: u32,
        /// The wavefront's first trial passes, this many, take 15x longer.
        disturbed_trials: u32,
        /// Trial rounds asked for (two on CPU adapters).
        trial_rounds: u32,
    }

    /// What a simulated job did.
    struct Outcome {
        /// The megakernel's trial pass: its index and shape.
        trial_pass: Option<(u32, Pass)>,
        /// The wavefront's warm-up pass.
        warm_up: Option<Pass>,
        /// The indices of the trial's passes, both integrators'.
        trial_indices: Vec<u32>,
        times: Option<TrialTimes>,
        /// The integrator that rendered the last pass.
        last: IntegratorKind,
        /// The job's simulated wall time.
        seconds: f64,
    }

    /// Runs a whole job through the real trial on a simulated clock.
    fn simulate((width, height, spp): (u32, u32, u32), speeds: Speeds, pool_paths: u32) -> Outcome {
        let setup = IntegratorSetup {
            kind: IntegratorKind::Megakernel,
            variant: Default::default(),
            wavefront: Default::default(),
            width,
            height,
            max_depth: 8,
            material_classes: [true, true, true],
            tuning: Default::default(),
        };
        let mut trial = AutoTrial::new(setup, pool_paths, TARGET, speeds.trial_rounds);
        let mut active = Active {
            integrator: Box::new(Idle),
            kind: IntegratorKind::Megakernel,
        };
        let mut schedule = Schedule::new(width, height, spp);
        let (mut trial_pass, mut times, mut warm_up) = (None, None, None);
        let mut total = 0.0;
        let mut passes = 0;
        let mut wavefront_trials = 0;
        let mut trial_indices = Vec::new();
        while !schedule.finished() {
            let role = trial.before_pass(passes, &mut active, &mut schedule, |setup| {
                assert_eq!(setup.kind, IntegratorKind::Wavefront);
                (passes >= speeds.build_passes).then(|| Ok(Box::new(Idle) as _))
            });
            // The job drops a trial that gave up (and the wavefront's pool):
            // it must not be mid-way.
            if trial.gave_up() && times.is_none() {
                assert_eq!(
                    (role, active.kind),
                    (Role::Render, IntegratorKind::Megakernel),
                    "pass {passes}"
                );
            }
            let pass = schedule.next();
            if role == Role::Trial && active.kind == IntegratorKind::Megakernel {
                trial_pass = Some((passes, pass));
            }
            let mut seconds = units(&pass)
                * match active.kind {
                    IntegratorKind::Wavefront => speeds.wavefront,
                    _ => speeds.megakernel,
                };
            if active.kind == IntegratorKind::Wavefront && warm_up.is_none() {
                assert_eq!(role, Role::WarmUp, "the wavefront's first pass is untimed");
                seconds *= speeds.warm_up_factor;
                warm_up = Some(pass);
            }
            if role == Role::Trial {
                trial_indices.push(passes);
            }
            if active.kind == IntegratorKind::Wavefront && role == Role::Trial {
                if wavefront_trials < speeds.disturbed_trials {
                    seconds *= 15.0;
                }
                wavefront_trials += 1;
            }
            total += seconds;
            let took = Duration::from_secs_f64(seconds);
            schedule.record(&pass, took, TARGET, role.resizes_schedule(active.kind));
            if let Some(t) = trial.after_pass(&mut active, role, took, units(&pass)) {
                times = Some(t);
            }
            passes += 1;
        }
        Outcome {
            trial_pass,
            warm_up,
            trial_indices,
            times,
            last: active.kind,
            seconds: total,
        }
    }

    /// 512² on a fast GPU: 1.8 ms per sample of the image for the
    /// megakernel, 1.15 for the wavefront.
    const FAST_512: Speeds = Speeds {
        megakernel: 1.8e-3 / 512.0,
        wavefront: 1.15e-3 / 512.0,
        warm_up_factor: 3.0,
        build_passes: 0,
        disturbed_trials: 0,
        trial_rounds: 1,
    };

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-9 * b.abs()
    }

    #[test]
    fn a_fast_gpu_measures_a_full_pool_early_and_keeps_the_faster() {
        // The pool holds 8 spp.
        let speeds = FAST_512;
        let Outcome {
            trial_pass,
            times,
            last,
            ..
        } = simulate((512, 512, 256), speeds, 8 * 512 * 512);
        let (index, pass) = trial_pass.expect("a trial pass");
        assert_eq!(
            (index, pass.samples, pass.band_rows, pass.sample_offset),
            (4, 8, 512, 2),
            "{pass:?}"
        );
        let times = times.expect("both measured");
        assert!(close(times.megakernel, speeds.megakernel), "{times:?}");
        assert!(close(times.wavefront, speeds.wavefront), "{times:?}");
        assert_eq!(last, IntegratorKind::Wavefront);
        // The other way round, the megakernel renders the rest.
        let slower = Speeds {
            wavefront: 2.5e-3 / 512.0,
            ..speeds
        };
        let last = simulate((512, 512, 256), slower, 8 * 512 * 512).last;
        assert_eq!(last, IntegratorKind::Megakernel);
        // 1080p: the pool holds one sample round; the trial waits for the
        // start of a round and measures one.
        let hd = Speeds {
            megakernel: 6.5e-3 / 1080.0,
            wavefront: 5e-3 / 1080.0,
            warm_up_factor: 3.0,
            build_passes: 0,
            disturbed_trials: 0,
            trial_rounds: 1,
        };
        let trial_pass = simulate((1920, 1080, 256), hd, 1 << 21).trial_pass;
        let (index, pass) = trial_pass.expect("a trial pass");
        assert_eq!((pass.band_rows, pass.samples), (1080, 1), "{pass:?}");
        assert!(
            pass.sample_offset + pass.samples <= 8 && index <= 7,
            "pass {index}: {pass:?}"
        );
    }

    #[test]
    fn a_slow_gpu_measures_the_longest_pass_it_allows() {
        // Lavapipe-like: a pool-filling pass would take seconds, and the
        // wavefront's first pass compiles its kernels (which must not size
        // the trial). The trial measures passes longer than the target
        // (less timing noise), within the stretch.
        for seconds_per_unit in [2e-4, 5e-5] {
            let speeds = Speeds {
                megakernel: seconds_per_unit,
                wavefront: seconds_per_unit,
                warm_up_factor: 50.0,
                build_passes: 0,
                disturbed_trials: 0,
                trial_rounds: 1,
            };
            let outcome = simulate((512, 512, 256), speeds, 8 * 512 * 512);
            let (times, (_, pass)) = (outcome.times, outcome.trial_pass.expect("a trial pass"));
            let seconds = units(&pass) * seconds_per_unit;
            assert!(
                seconds >= 2.0 * TARGET.as_secs_f64()
                    && seconds <= TRIAL_STRETCH * TARGET.as_secs_f64(),
                "{seconds_per_unit} s per unit: {pass:?} takes {seconds} s"
            );
            assert!(times.is_some());
        }
    }

    #[test]
    fn a_short_job_is_not_measured_on_a_pool_it_cannot_spare() {
        // 16 spp cannot spare 4 pool passes of 8 spp; its passes stay short
        // on a fast GPU, so it renders without a trial.
        let speeds = Speeds {
            megakernel: 1.8e-3 / 512.0,
            wavefront: 1e-3 / 512.0,
            warm_up_factor: 1.0,
            build_passes: 0,
            disturbed_trials: 0,
            trial_rounds: 1,
        };
        let outcome = simulate((512, 512, 16), speeds, 8 * 512 * 512);
        assert!(outcome.trial_pass.is_none() && outcome.times.is_none());
        assert_eq!(outcome.last, IntegratorKind::Megakernel);
    }

    #[test]
    fn the_trial_waits_for_the_wavefront_build_without_blocking() {
        // The build is done only after pass 6, when the megakernel's passes
        // have grown to the target: the trial follows, warming the
        // wavefront up on a short pass and measuring one pool each.
        let speeds = Speeds {
            build_passes: 6,
            ..FAST_512
        };
        let megakernel_only = 256.0 * 512.0 * speeds.megakernel;
        let outcome = simulate((512, 512, 256), speeds, 8 * 512 * 512);
        let (index, pass) = outcome.trial_pass.expect("a trial pass");
        assert!(index > 6, "trial at pass {index}");
        assert_eq!(
            (pass.band_rows, pass.samples),
            (512, 8),
            "one pool: {pass:?}"
        );
        let warm_up = outcome.warm_up.expect("a warm-up pass");
        assert!(units(&warm_up) <= 128.0, "{warm_up:?}");
        assert!(outcome.times.is_some());
        assert_eq!(outcome.last, IntegratorKind::Wavefront);
        assert!(outcome.seconds < megakernel_only, "{} s", outcome.seconds);
        // Where the wavefront is slower, the late trial costs under 5%.
        let slower = Speeds {
            wavefront: 2.5e-3 / 512.0,
            ..speeds
        };
        let outcome = simulate((512, 512, 256), slower, 8 * 512 * 512);
        assert!(outcome.times.is_some());
        assert_eq!(outcome.last, IntegratorKind::Megakernel);
        assert!(
            outcome.seconds < 1.05 * megakernel_only,
            "{} s against {megakernel_only} s",
            outcome.seconds
        );
        // A build that outlasts the job: no trial, the megakernel throughout.
        let never = Speeds {
            build_passes: u32::MAX,
            ..speeds
        };
        let outcome = simulate((512, 512, 256), never, 8 * 512 * 512);
        assert!(outcome.trial_pass.is_none() && outcome.times.is_none());
        assert_eq!(outcome.last, IntegratorKind::Megakernel);
    }

    /// Lavapipe at 128² (a pool holds the image): the wavefront twice as
    /// fast, its warm-up 4.6x slower than its passes.
    const LAVAPIPE_128: Speeds = Speeds {
        megakernel: 6e-4,
        wavefront: 3e-4,
        warm_up_factor: 4.6,
        build_passes: 0,
        disturbed_trials: 0,
        trial_rounds: 1,
    };

    #[test]
    fn a_disturbed_wavefront_trial_is_measured_again() {
        // The wavefront's first trial pass 15x slower (the CPU was busy).
        let speeds = Speeds {
            disturbed_trials: 1,
            ..LAVAPIPE_128
        };
        let outcome = simulate((128, 128, 64), speeds, 128 * 128);
        let times = outcome.times.expect("both measured");
        assert!(close(times.wavefront, speeds.wavefront), "{times:?}");
        assert_eq!(outcome.last, IntegratorKind::Wavefront);
        // Measured again once only: a second disturbed pass decides.
        let outcome = simulate(
            (128, 128, 64),
            Speeds {
                disturbed_trials: 2,
                ..speeds
            },
            128 * 128,
        );
        assert!(outcome.times.is_some());
        assert_eq!(outcome.last, IntegratorKind::Megakernel);
    }

    #[test]
    fn a_cpu_adapter_keeps_each_integrators_faster_of_two_rounds() {
        // As above, but the disturbance is not caught by the warm-up (which
        // compiled for 20 passes' time): the second round is.
        let speeds = Speeds {
            warm_up_factor: 20.0,
            disturbed_trials: 1,
            trial_rounds: 2,
            ..LAVAPIPE_128
        };
        let outcome = simulate((128, 128, 64), speeds, 128 * 128);
        let times = outcome.times.expect("both measured");
        assert!(close(times.wavefront, speeds.wavefront), "{times:?}");
        assert!(close(times.megakernel, speeds.megakernel), "{times:?}");
        assert_eq!(outcome.last, IntegratorKind::Wavefront);
        // The rounds follow one another: four passes in a row.
        let first = outcome.trial_indices[0];
        assert_eq!(
            outcome.trial_indices,
            (first..first + 4).collect::<Vec<_>>()
        );
        let one_round = Speeds {
            trial_rounds: 1,
            ..speeds
        };
        let outcome = simulate((128, 128, 64), one_round, 128 * 128);
        assert_eq!(outcome.last, IntegratorKind::Megakernel);
    }

    /// A build its job drops unfinished has ended when the drop returns:
    /// its kernels are then in the device's pipeline cache, where a
    /// detached build, seconds from done on lavapipe, has put none yet.
    #[test]
    fn a_dropped_build_has_ended() {
        let ctx = GpuContext::new(&crate::gpu::AdapterChoice::Cpu).expect("lavapipe");
        let setup = IntegratorSetup {
            kind: IntegratorKind::Megakernel,
            variant: Default::default(),
            wavefront: Default::default(),
            width: 16,
            height: 16,
            max_depth: 4,
            material_classes: [true, false, false],
            tuning: Default::default(),
        };
        assert!(ctx.pipelines.is_empty());
        drop(WavefrontBuild::spawn(&ctx, &setup));
        assert!(!ctx.pipelines.is_empty());
    }
}
