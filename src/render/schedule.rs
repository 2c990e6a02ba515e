//! Cuts a job's (rows x samples) work into passes of about the target wall
//! time: bands of rows at low sample rates, whole-image batches of samples
//! when the GPU is fast. Under adaptive sampling the rows are those of the
//! active-pixel list (`width` pixels each), fewer as tiles stop.

use crate::integrator::Pass;
use std::time::Duration;

/// Row-samples: one sample of one image row, the unit passes are sized in.
pub(super) fn units(pass: &Pass) -> f64 {
    pass.band_rows as f64 * pass.samples as f64
}

/// Row-samples of a job's first pass: about 64k pixel-samples, short on
/// any adapter.
pub(super) fn first_pass_units(width: u32, height: u32) -> f64 {
    (65_536.0 / width as f64).clamp(1.0, height as f64)
}

#[derive(Clone, Debug)]
pub(super) struct Schedule {
    width: u32,
    /// Rows a sample round covers: the image's, or the active-pixel list's.
    rows: u32,
    /// Pixels a sample round covers.
    pixels: u32,
    pub spp_target: u32,
    /// Samples every pixel has.
    pub spp_done: u32,
    /// Rows of the current sample round that have it already.
    pub rows_done: u32,
    /// Row-samples per pass, adapted to the measured speed.
    pub work: f64,
    /// A sample count whole-image passes do not cross: a round ends there
    /// (adaptive sampling checks its tiles at it).
    pub pause_at: Option<u32>,
}

impl Schedule {
    pub fn new(width: u32, height: u32, spp_target: u32) -> Self {
        Schedule {
            width,
            rows: height,
            pixels: width * height,
            spp_target,
            spp_done: 0,
            rows_done: 0,
            work: first_pass_units(width, height),
            pause_at: None,
        }
    }

    pub fn finished(&self) -> bool {
        self.spp_done >= self.spp_target || self.pixels == 0
    }

    /// Row-samples not yet rendered.
    pub fn remaining_units(&self) -> f64 {
        let rounds = self.spp_target.saturating_sub(self.spp_done) as f64;
        rounds * self.rows as f64 - self.rows_done as f64
    }

    /// From the next sample round on, rounds cover `pixels` (adaptive
    /// sampling's list); only between rounds.
    pub fn cover_pixels(&mut self, pixels: u32) {
        assert_eq!(self.rows_done, 0, "the pixels change between sample rounds");
        self.pixels = pixels;
        self.rows = pixels.div_ceil(self.width);
    }

    /// Pixels in the band of `rows` rows from `start`.
    fn band_pixels(&self, start: u32, rows: u32) -> u32 {
        (rows * self.width).min(self.pixels - start * self.width)
    }

    pub fn next(&self) -> Pass {
        self.pass_of(self.work)
    }

    /// The next pass if it were sized for `work` row-samples.
    pub fn pass_of(&self, work: f64) -> Pass {
        let h = self.rows as f64;
        if self.rows_done == 0 && work >= h {
            let mut most = self.spp_target - self.spp_done;
            if let Some(pause) = self.pause_at.filter(|&p| p > self.spp_done) {
                most = most.min(pause - self.spp_done);
            }
            let samples = ((work / h) as u32).clamp(1, most);
            return Pass {
                band_start: 0,
                band_rows: self.rows,
                pixels: self.pixels,
                sample_offset: self.spp_done,
                samples,
            };
        }
        let rows = (work as u32).clamp(1, self.rows - self.rows_done);
        Pass {
            band_start: self.rows_done,
            band_rows: rows,
            pixels: self.band_pixels(self.rows_done, rows),
            sample_offset: self.spp_done,
            samples: 1,
        }
    }

    /// The samples every pixel has once `pass` is done, if it ends a round.
    pub fn round_end(&self, pass: &Pass) -> Option<u32> {
        (self.rows_done + pass.band_rows >= self.rows).then_some(self.spp_done + pass.samples)
    }

    /// Counts `pass` as done; with `adapt`, resizes the next passes to its speed.
    pub fn record(&mut self, pass: &Pass, elapsed: Duration, target: Duration, adapt: bool) {
        match self.round_end(pass) {
            Some(spp) => {
                self.rows_done = 0;
                self.spp_done = spp;
            }
            None => self.rows_done += pass.band_rows,
        }
        if !adapt {
            return;
        }
        let seconds = elapsed.as_secs_f64().max(1e-4);
        let ideal = units(pass) * target.as_secs_f64() / seconds;
        // Grow cautiously (a slow pass hangs the GPU), shrink at once.
        self.work = ideal.min(self.work * 4.0).max(1.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_covers_every_row_sample_exactly_once() {
        let (w, h, spp) = (37, 23, 9);
        let mut s = Schedule::new(w, h, spp);
        let mut count = vec![0u32; h as usize];
        let mut elapsed = 1u64;
        while !s.finished() {
            let remaining = s.remaining_units();
            let p = s.next();
            for r in p.band_start..p.band_start + p.band_rows {
                assert_eq!(
                    count[r as usize], p.sample_offset,
                    "row {r} gets samples in order"
                );
                count[r as usize] += p.samples;
            }
            // Alternate fast and slow passes to exercise both pass shapes.
            elapsed = if elapsed == 1 { 200 } else { 1 };
            s.record(
                &p,
                Duration::from_millis(elapsed),
                Duration::from_millis(40),
                true,
            );
            assert_eq!(s.remaining_units(), remaining - units(&p));
        }
        assert!(count.iter().all(|&c| c == spp));
        assert_eq!(s.remaining_units(), 0.0);
    }

    /// Adaptive sampling: rounds stop at the pause, then cover the listed
    /// pixels (a partly filled last row) once per sample.
    #[test]
    fn rounds_pause_for_checks_and_then_cover_the_listed_pixels() {
        let (w, h) = (10, 6);
        let mut s = Schedule::new(w, h, 40);
        s.pause_at = Some(4);
        s.work = 1e6;
        let p = s.next();
        assert_eq!((p.samples, p.pixels), (4, 60), "{p:?}");
        s.record(
            &p,
            Duration::from_millis(1),
            Duration::from_millis(40),
            false,
        );
        assert_eq!(s.spp_done, 4);
        s.cover_pixels(23);
        s.pause_at = Some(9);
        let mut covered = 0u64;
        while s.spp_done < 9 {
            s.work = 1.0;
            let p = s.next();
            covered += p.pixels as u64 * p.samples as u64;
            s.record(
                &p,
                Duration::from_millis(1),
                Duration::from_millis(40),
                false,
            );
        }
        assert_eq!(covered, 23 * 5);
        s.cover_pixels(0);
        assert!(s.finished());
    }
}
