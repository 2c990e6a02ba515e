//! A job's convergence history: its estimated relMSE against render time,
//! kept in the job's record so that a viewer opening a finished job (or
//! one rendering since before the page opened) draws the whole curve.

use serde::{Deserialize, Serialize};

/// One point of the curve: the image's relMSE estimated from the film's
/// per-pixel variance of the mean (frame::FramePlanes), after `elapsed_ms`
/// of rendering at `spp` samples per pixel.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, utoipa::ToSchema)]
pub struct ConvergencePoint {
    pub elapsed_ms: u64,
    pub spp: u32,
    pub estimated_rel_mse: f64,
}

/// Points are kept when the samples grew by this factor since the last
/// one (and the final one always), so the curve stays evenly spaced on
/// its log-log chart and short: about 40 points at 4096 spp.
const SPACING: f64 = 1.25;

/// Adds `point` to `history` (kept in order of samples) where it is at
/// least SPACING times the samples of the point before it, or is the job's
/// `last`. Points arrive out of order (a checkpoint is read back on its own
/// thread while the render goes on); one with the samples of a kept point
/// is dropped, and so is one whose estimate is not a positive number (a
/// film of one sample per pixel has no variance).
pub fn admit(history: &mut Vec<ConvergencePoint>, point: ConvergencePoint, last: bool) {
    if !(point.estimated_rel_mse.is_finite() && point.estimated_rel_mse > 0.0) {
        return;
    }
    let at = history.partition_point(|p| p.spp < point.spp);
    if history.get(at).is_some_and(|p| p.spp == point.spp) {
        return;
    }
    let spaced = at == 0 || point.spp as f64 >= history[at - 1].spp as f64 * SPACING;
    if spaced || last {
        history.insert(at, point);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at(spp: u32) -> ConvergencePoint {
        ConvergencePoint {
            elapsed_ms: spp as u64 * 10,
            spp,
            estimated_rel_mse: 1.0 / spp as f64,
        }
    }

    #[test]
    fn points_are_spaced_by_samples_and_the_last_is_kept() {
        let mut history = Vec::new();
        for spp in 1..=4096 {
            admit(&mut history, at(spp), false);
        }
        admit(&mut history, at(4097), true);
        let spp: Vec<u32> = history.iter().map(|p| p.spp).collect();
        assert_eq!(&spp[..7], &[1, 2, 3, 4, 5, 7, 9], "{spp:?}");
        assert_eq!(*spp.last().unwrap(), 4097);
        assert!(history.len() < 45, "{} points", history.len());
        for pair in spp[..spp.len() - 1].windows(2) {
            assert!(pair[1] as f64 >= pair[0] as f64 * SPACING, "{pair:?}");
        }
    }

    #[test]
    fn late_points_go_in_order_and_empty_estimates_are_dropped() {
        let mut history = vec![at(16)];
        admit(&mut history, at(4), false);
        admit(&mut history, at(8), false);
        admit(&mut history, at(16), true);
        assert_eq!(history, vec![at(4), at(8), at(16)]);
        admit(&mut history, at(9), false);
        assert_eq!(history, vec![at(4), at(8), at(16)]);
        let mut one_sample = at(32);
        one_sample.estimated_rel_mse = 0.0;
        admit(&mut history, one_sample, true);
        let mut nan = at(32);
        nan.estimated_rel_mse = f64::NAN;
        admit(&mut history, nan, true);
        assert_eq!(history, vec![at(4), at(8), at(16)]);
    }
}
