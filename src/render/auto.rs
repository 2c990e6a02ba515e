//! `--integrator auto`: which integrator renders a job, decided on the job
//! itself (the measurements behind each rule are in docs/benchmarks.md,
//! "The `auto` policy").
//!
//! - On a GPU, a scene whose surfaces all shade with one material class
//!   renders with the megakernel: with nothing to sort, the wavefront only
//!   adds its memory traffic. (On lavapipe the wavefront wins such scenes
//!   too, so a CPU adapter always runs the trial.)
//! - Otherwise the megakernel renders two warm-up passes and the wavefront
//!   one (untimed: some drivers compile a pipeline at its first dispatch).
//!   Then the megakernel renders a trial pass that fills the wavefront's
//!   path pool, the wavefront one of the same size, and the integrator
//!   with the lower time per row-sample renders the rest. A pass of a full
//!   pool has only full waves, so the wavefront's time per path is the one
//!   it keeps for the whole job; on fast GPUs the trial ends within the
//!   first few percent of a 256 spp job.
//! - Where a pool-filling pass would run too long (slow adapters), or the
//!   job is too short to spare one, the trial waits for a pass of half the
//!   target length and measures the largest pass that fits in a few pass
//!   targets (longer passes, less timing noise); a short job on a fast GPU
//!   runs no trial.
//!
//! Both integrators give every sample the same value, so every pass,
//! warm-up and trial included, is part of the image.

use super::schedule::{Schedule, units};
use crate::gpu::GpuContext;
use crate::integrator::{self, Integrator, IntegratorKind, IntegratorSetup};
use std::time::{Duration, Instant};

/// Passes before the trial: the first ones are short and carry one-time
/// costs (lazy buffer initialisation, a cold GPU clock).
const TRIAL_AFTER_PASSES: u32 = 2;
/// A pool-filling trial pass may take up to this many pass targets.
const TRIAL_STRETCH: f64 = 4.0;
/// The trial waits for a job with this many pool-filling passes left; on
/// shorter ones it falls back to a pass of half the target length.
const TRIAL_SHARE: f64 = 4.0;
/// The fallback trial runs at this pass at the latest.
const TRIAL_LATEST_PASS: u32 = 12;

/// Whether `auto` needs a trial for a scene that uses these material
/// classes (`wavefront::material_classes`) on this kind of adapter; false
/// means the megakernel.
pub(super) fn needs_trial(material_classes: [bool; 3], adapter: wgpu::DeviceType) -> bool {
    adapter == wgpu::DeviceType::Cpu || material_classes.iter().filter(|&&used| used).count() > 1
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
    /// The wall time a pass aims for.
    target: Duration,
    stage: Stage,
    /// Passes rendered so far.
    passes: u32,
    /// The megakernel's last pass: wall time and row-samples (its speed
    /// sizes the trial; the wavefront's warm-up may have compiled).
    megakernel_last: Option<(Duration, f64)>,
}

impl AutoTrial {
    /// The trial for a job whose wavefront would hold `pool_paths` paths;
    /// the megakernel renders first.
    pub fn new(setup: IntegratorSetup, pool_paths: u32, target: Duration) -> Self {
        AutoTrial {
            pool_units: pool_units(pool_paths, setup.width, setup.height),
            setup,
            target,
            stage: Stage::Warming,
            passes: 0,
            megakernel_last: None,
        }
    }

    /// Plans the next pass: may switch the active integrator (building the
    /// wavefront, whose time is added to `pipeline_time`) and size the pass.
    pub fn before_pass(
        &mut self,
        ctx: &GpuContext,
        active: &mut Active,
        schedule: &mut Schedule,
        pipeline_time: &mut Duration,
    ) -> Role {
        let Some(last) = self
            .megakernel_last
            .filter(|_| self.passes >= TRIAL_AFTER_PASSES)
        else {
            return Role::Render;
        };
        match &self.stage {
            Stage::Warming => {
                if !worth_a_trial(self.pool_units, schedule, last, self.target) {
                    self.stage = Stage::Done;
                    return Role::Render;
                }
                let t = Instant::now();
                let built = integrator::create(
                    ctx,
                    &IntegratorSetup {
                        kind: IntegratorKind::Wavefront,
                        ..self.setup
                    },
                );
                *pipeline_time += t.elapsed();
                match built {
                    Ok(wavefront) => {
                        let megakernel = active.swap(wavefront, IntegratorKind::Wavefront);
                        self.stage = Stage::WarmingWavefront(megakernel);
                        Role::WarmUp
                    }
                    Err(e) => {
                        tracing::warn!("auto keeps the megakernel: {e:#}");
                        self.stage = Stage::Done;
                        Role::Render
                    }
                }
            }
            Stage::MeasuringMegakernel(_) => {
                match megakernel_trial_work(
                    self.pool_units,
                    schedule,
                    self.passes,
                    last,
                    self.target,
                ) {
                    Some(work) => {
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
        self.passes += 1;
        if active.kind == IntegratorKind::Megakernel {
            self.megakernel_last = Some((took, units));
        }
        if role == Role::Render {
            return None;
        }
        let seconds_per_unit = took.as_secs_f64() / units;
        match std::mem::replace(&mut self.stage, Stage::Done) {
            Stage::WarmingWavefront(megakernel) => {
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
                let times = TrialTimes {
                    megakernel: megakernel_time,
                    wavefront: seconds_per_unit,
                };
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
    let work = schedule.work.max(pool_units);
    let pool_pass = units(&schedule.pass_of(work));
    let estimate = last.0.as_secs_f64() / last.1 * pool_pass;
    let in_time = estimate <= TRIAL_STRETCH * target.as_secs_f64();
    let long_job = schedule.remaining_units() >= TRIAL_SHARE * pool_units;
    if pool_pass >= pool_units && in_time && long_job {
        return Some(work);
    }
    let waited = last.0 >= target / 2 || passes >= TRIAL_LATEST_PASS;
    let longest = TRIAL_STRETCH * target.as_secs_f64() * last.1 / last.0.as_secs_f64().max(1e-6);
    ((!in_time || !long_job) && waited).then(|| longest.min(pool_units).max(schedule.work))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrator::Pass;

    const TARGET: Duration = Duration::from_millis(40);

    /// Runs a job's schedule through the trial's decisions on a GPU that
    /// takes `seconds_per_unit` per row-sample (the wavefront's warm-up pass
    /// `warm_up_factor` times as long); returns the megakernel's trial pass
    /// (its index and shape).
    fn first_trial(
        (width, height, spp): (u32, u32, u32),
        seconds_per_unit: f64,
        warm_up_factor: f64,
        pool_paths: u32,
    ) -> Option<(u32, Pass)> {
        let pool_units = pool_units(pool_paths, width, height);
        let mut schedule = Schedule::new(width, height, spp);
        let mut last = None;
        let mut warmed = false;
        let mut passes = 0;
        while !schedule.finished() {
            let mut warm_up = false;
            if let Some(last) = last.filter(|_| passes >= TRIAL_AFTER_PASSES) {
                if !warmed {
                    if !worth_a_trial(pool_units, &schedule, last, TARGET) {
                        return None;
                    }
                    warmed = true;
                    warm_up = true;
                } else if let Some(work) =
                    megakernel_trial_work(pool_units, &schedule, passes, last, TARGET)
                {
                    schedule.work = work;
                    return Some((passes, schedule.next()));
                }
            }
            let pass = schedule.next();
            let factor = if warm_up { warm_up_factor } else { 1.0 };
            let elapsed = Duration::from_secs_f64(units(&pass) * seconds_per_unit * factor);
            // The warm-up pass does not resize the schedule.
            schedule.record(&pass, elapsed, TARGET, !warm_up);
            if !warm_up {
                last = Some((elapsed, units(&pass)));
            }
            passes += 1;
        }
        None
    }

    #[test]
    fn a_fast_gpu_measures_a_full_pool_early() {
        // 512², 1.8 ms per sample of the image; the pool holds 8 spp.
        let (index, pass) =
            first_trial((512, 512, 256), 1.8e-3 / 512.0, 1.0, 8 * 512 * 512).expect("a trial pass");
        assert_eq!(
            (index, pass.samples, pass.band_rows),
            (3, 8, 512),
            "{pass:?}"
        );
        // 1080p: the pool holds one sample round; the trial waits for the
        // start of a round and takes the pass the schedule has grown to.
        let (index, pass) =
            first_trial((1920, 1080, 256), 6.5e-3 / 1080.0, 1.0, 1 << 21).expect("a trial pass");
        assert_eq!(pass.band_rows, 1080, "{pass:?}");
        assert!(
            pass.sample_offset + pass.samples <= 8 && index <= 6,
            "pass {index}: {pass:?}"
        );
    }

    #[test]
    fn a_slow_gpu_measures_the_longest_pass_it_allows() {
        // Lavapipe-like: a pool-filling pass would take seconds, and the
        // wavefront's first pass compiles its kernels. The trial measures
        // passes longer than the target (less timing noise), within the
        // stretch.
        for seconds_per_unit in [2e-4, 5e-5] {
            let (_, pass) = first_trial((512, 512, 256), seconds_per_unit, 50.0, 8 * 512 * 512)
                .expect("a trial pass");
            let seconds = units(&pass) * seconds_per_unit;
            assert!(
                seconds >= 2.0 * TARGET.as_secs_f64()
                    && seconds <= TRIAL_STRETCH * TARGET.as_secs_f64(),
                "{seconds_per_unit} s per unit: {pass:?} takes {seconds} s"
            );
        }
    }

    #[test]
    fn a_short_job_is_not_measured_on_a_pool_it_cannot_spare() {
        // 16 spp cannot spare 2 x 8 spp of trial; its passes stay short on a
        // fast GPU, so it renders without a trial.
        assert_eq!(
            first_trial((512, 512, 16), 1.8e-3 / 512.0, 1.0, 8 * 512 * 512),
            None
        );
    }

    #[test]
    fn one_material_class_needs_no_trial_on_a_gpu() {
        let gpu = wgpu::DeviceType::DiscreteGpu;
        assert!(!needs_trial([false, false, true], gpu));
        assert!(!needs_trial([true, false, false], gpu));
        assert!(needs_trial([true, true, false], gpu));
        assert!(needs_trial([false, false, true], wgpu::DeviceType::Cpu));
    }
}
