//! `--integrator auto`: which integrator renders a job, decided on the job
//! itself (the measurements behind each rule are in docs/benchmarks.md,
//! "The `auto` policy").
//!
//! - A scene whose surfaces all shade with one material class renders with
//!   the megakernel: with nothing to sort, the wavefront only adds its
//!   memory traffic, and every such scene measured ran faster on the
//!   megakernel.
//! - Otherwise the megakernel renders the first passes, then one trial pass
//!   that fills the wavefront's path pool; the wavefront renders the next
//!   pass at the same size, and the integrator with the lower time per
//!   row-sample renders the rest. A pass of a full pool has only full
//!   waves, so the wavefront's time per path is the one it would keep for
//!   the whole job, and it comes early: on fast GPUs within the first
//!   few percent of a 256 spp job.
//! - Where a pool-filling pass would run too long (slow adapters), the
//!   trial waits for a pass of half the target length instead.
//!
//! Both integrators give every sample the same value, so the trial passes
//! are part of the image.

use super::schedule::{Schedule, units};
use crate::integrator::{Integrator, IntegratorKind, IntegratorSetup};
use std::time::Duration;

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
/// classes (`wavefront::material_classes`); false means the megakernel.
pub(super) fn needs_trial(material_classes: [bool; 3]) -> bool {
    material_classes.iter().filter(|&&used| used).count() > 1
}

/// The pass just finished, as the trial sees it.
#[derive(Clone, Copy, Debug)]
pub(super) struct LastPass {
    pub elapsed: Duration,
    pub units: f64,
}

/// The `auto` measurement in progress.
pub(super) enum AutoTrial {
    /// The megakernel renders; what the wavefront will be built with, and
    /// the row-samples of a pass that fills its pool.
    Pending {
        setup: IntegratorSetup,
        pool_units: f64,
    },
    /// The megakernel's trial pass ran (seconds per row-sample); the
    /// wavefront runs the next pass and the megakernel waits here.
    Measured {
        megakernel: Box<dyn Integrator + Send>,
        seconds_per_unit: f64,
    },
}

/// A pass that measures an integrator for `auto`: the integrator, and the
/// row-samples the schedule sizes the pass for.
#[derive(Clone, Copy, Debug)]
pub(super) struct TrialPass {
    pub kind: IntegratorKind,
    pub work: f64,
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

impl AutoTrial {
    /// The trial for a job whose wavefront would hold `pool_paths` paths.
    pub fn new(setup: IntegratorSetup, pool_paths: u32) -> Self {
        let pool_units = pool_units(pool_paths, setup.width, setup.height);
        AutoTrial::Pending { setup, pool_units }
    }

    /// The next pass if it is a trial pass, given the passes run so far.
    pub fn plan(
        &self,
        schedule: &Schedule,
        passes: u32,
        last: Option<LastPass>,
        target: Duration,
    ) -> Option<TrialPass> {
        match self {
            // The same size as the megakernel's trial pass.
            AutoTrial::Measured { .. } => Some(TrialPass {
                kind: IntegratorKind::Wavefront,
                work: schedule.work,
            }),
            AutoTrial::Pending { pool_units, .. } => {
                let last = last.filter(|_| passes >= TRIAL_AFTER_PASSES)?;
                megakernel_trial_work(*pool_units, schedule, passes, last, target).map(|work| {
                    TrialPass {
                        kind: IntegratorKind::Megakernel,
                        work,
                    }
                })
            }
        }
    }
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
    last: LastPass,
    target: Duration,
) -> Option<f64> {
    let work = schedule.work.max(pool_units);
    let pool_pass = units(&schedule.pass_of(work));
    let estimate = last.elapsed.as_secs_f64() / last.units * pool_pass;
    let in_time = estimate <= TRIAL_STRETCH * target.as_secs_f64();
    let long_job = schedule.remaining_units() >= TRIAL_SHARE * pool_units;
    if pool_pass >= pool_units && in_time && long_job {
        return Some(work);
    }
    let waited = last.elapsed >= target / 2 || passes >= TRIAL_LATEST_PASS;
    ((!in_time || !long_job) && waited).then_some(schedule.work)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::integrator::Pass;

    const TARGET: Duration = Duration::from_millis(40);

    /// Runs a megakernel-only schedule on a GPU that takes `seconds_per_unit`
    /// per row-sample; returns the first trial pass (its index and shape).
    fn first_trial(
        (width, height, spp): (u32, u32, u32),
        seconds_per_unit: f64,
        pool_paths: u32,
    ) -> Option<(u32, Pass)> {
        let pool_units = pool_units(pool_paths, width, height);
        let mut schedule = Schedule::new(width, height, spp);
        let mut last = None;
        let mut passes = 0;
        while !schedule.finished() {
            let trial = last
                .filter(|_| passes >= TRIAL_AFTER_PASSES)
                .and_then(|last| {
                    megakernel_trial_work(pool_units, &schedule, passes, last, TARGET)
                });
            if let Some(work) = trial {
                schedule.work = work;
                return Some((passes, schedule.next()));
            }
            let pass = schedule.next();
            let elapsed = Duration::from_secs_f64(units(&pass) * seconds_per_unit);
            schedule.record(&pass, elapsed, TARGET, true);
            last = Some(LastPass {
                elapsed,
                units: units(&pass),
            });
            passes += 1;
        }
        None
    }

    #[test]
    fn a_fast_gpu_measures_a_full_pool_early() {
        // 512², 1.8 ms per sample of the image; the pool holds 8 spp.
        let (index, pass) =
            first_trial((512, 512, 256), 1.8e-3 / 512.0, 8 * 512 * 512).expect("a trial pass");
        assert_eq!(
            (index, pass.samples, pass.band_rows),
            (2, 8, 512),
            "{pass:?}"
        );
        // 1080p: the pool holds one sample round; the trial waits for the
        // start of a round and takes the pass the schedule has grown to.
        let (index, pass) =
            first_trial((1920, 1080, 256), 6.5e-3 / 1080.0, 1 << 21).expect("a trial pass");
        assert_eq!(pass.band_rows, 1080, "{pass:?}");
        assert!(
            pass.sample_offset + pass.samples <= 8 && index <= 6,
            "pass {index}: {pass:?}"
        );
    }

    #[test]
    fn a_slow_gpu_measures_a_pass_of_half_the_target() {
        // Lavapipe-like: a pool-filling pass would take seconds.
        let seconds_per_unit = 2e-4;
        let (_, pass) =
            first_trial((512, 512, 256), seconds_per_unit, 8 * 512 * 512).expect("a trial pass");
        let seconds = units(&pass) * seconds_per_unit;
        assert!(
            seconds >= TARGET.as_secs_f64() / 2.0 && seconds <= 4.0 * TARGET.as_secs_f64(),
            "{pass:?} takes {seconds} s"
        );
    }

    #[test]
    fn a_short_job_is_not_measured_on_a_pool_it_cannot_spare() {
        // 16 spp cannot spare 2 x 8 spp of trial; its passes stay short on a
        // fast GPU, so it renders without a trial.
        assert_eq!(
            first_trial((512, 512, 16), 1.8e-3 / 512.0, 8 * 512 * 512),
            None
        );
    }

    #[test]
    fn one_material_class_needs_no_trial() {
        assert!(!needs_trial([false, false, true]));
        assert!(!needs_trial([true, false, false]));
        assert!(needs_trial([true, true, false]));
    }
}
