//! Image error metrics shared by the tests and the benchmarks.

use crate::film::FilmSnapshot;
use crate::output::Image;

/// The epsilon of `rel_mse`, as in the shared references' notes.
pub const REL_MSE_EPSILON: f64 = 1e-2;

/// Relative MSE of `image` against `reference`:
/// mean over pixels and channels of (x - r)^2 / (r^2 + eps).
pub fn rel_mse(image: &Image, reference: &Image, eps: f64) -> f64 {
    assert_eq!(
        (image.width, image.height),
        (reference.width, reference.height),
        "image sizes differ"
    );
    let mut acc = 0.0;
    for (a, b) in image.pixels.iter().zip(&reference.pixels) {
        for c in 0..3 {
            let (x, r) = (a[c] as f64, b[c] as f64);
            acc += (x - r) * (x - r) / (r * r + eps);
        }
    }
    acc / (3.0 * image.pixels.len() as f64)
}

/// Result of comparing two renders block by block.
#[derive(Clone, Debug)]
pub struct BlockZTest {
    /// Largest |z| over blocks and channels.
    pub max_abs_z: f64,
    /// The |z| a block may reach at the requested overall alpha (Sidak).
    pub threshold: f64,
    pub blocks: usize,
    /// (block x, block y, channel) of the largest |z|.
    pub worst: (u32, u32, usize),
}

impl BlockZTest {
    pub fn passed(&self) -> bool {
        self.max_abs_z <= self.threshold
    }
}

/// Two-sided z-test that two independent renders estimate the same image:
/// per `block` x `block` tile and channel, the difference of block means over
/// its standard error from both renders' per-pixel second moments. The
/// per-test level is Sidak-corrected so the whole comparison has level `alpha`.
pub fn block_z_test(a: &FilmSnapshot, b: &FilmSnapshot, block: u32, alpha: f64) -> BlockZTest {
    block_z_test_images(
        (&a.mean(), &a.variance_of_mean()),
        (&b.mean(), &b.variance_of_mean()),
        block,
        alpha,
    )
}

/// `block_z_test` on (mean, variance of the mean) image pairs, for estimates
/// that are not films (e.g. a downsampled reference with its noise estimate).
pub fn block_z_test_images(
    (ma, va): (&Image, &Image),
    (mb, vb): (&Image, &Image),
    block: u32,
    alpha: f64,
) -> BlockZTest {
    assert_eq!(
        (ma.width, ma.height),
        (mb.width, mb.height),
        "image sizes differ"
    );
    let (width, height) = (ma.width, ma.height);
    let bx = width.div_ceil(block);
    let by = height.div_ceil(block);
    let tests = (bx * by) as f64 * 3.0;
    let per_test = 1.0 - (1.0 - alpha).powf(1.0 / tests);
    let threshold = normal_quantile(1.0 - per_test / 2.0);
    let mut result = BlockZTest {
        max_abs_z: 0.0,
        threshold,
        blocks: (bx * by) as usize,
        worst: (0, 0, 0),
    };
    for j in 0..by {
        for i in 0..bx {
            for c in 0..3 {
                let (mut diff, mut var, mut n) = (0.0f64, 0.0f64, 0.0f64);
                for y in j * block..((j + 1) * block).min(height) {
                    for x in i * block..((i + 1) * block).min(width) {
                        let p = (y * width + x) as usize;
                        diff += ma.pixels[p][c] as f64 - mb.pixels[p][c] as f64;
                        var += va.pixels[p][c] as f64 + vb.pixels[p][c] as f64;
                        n += 1.0;
                    }
                }
                let (diff, var) = (diff / n, var / (n * n));
                let z = if var > 0.0 {
                    diff.abs() / var.sqrt()
                } else if diff == 0.0 {
                    0.0
                } else {
                    f64::INFINITY
                };
                if z > result.max_abs_z {
                    result.max_abs_z = z;
                    result.worst = (i, j, c);
                }
            }
        }
    }
    result
}

/// Quantile of the standard normal distribution (Acklam's rational
/// approximation, relative error below 1.2e-9). Coefficients as published.
#[allow(clippy::excessive_precision)]
pub fn normal_quantile(p: f64) -> f64 {
    assert!(p > 0.0 && p < 1.0, "p must be in (0, 1)");
    const A: [f64; 6] = [
        -3.969683028665376e1,
        2.209460984245205e2,
        -2.759285104469687e2,
        1.383577518672690e2,
        -3.066479806614716e1,
        2.506628277459239,
    ];
    const B: [f64; 5] = [
        -5.447609879822406e1,
        1.615858368580409e2,
        -1.556989798598866e2,
        6.680131188771972e1,
        -1.328068155288572e1,
    ];
    const C: [f64; 6] = [
        -7.784894002430293e-3,
        -3.223964580411365e-1,
        -2.400758277161838,
        -2.549732539343734,
        4.374664141464968,
        2.938163982698783,
    ];
    const D: [f64; 4] = [
        7.784695709041462e-3,
        3.224671290700398e-1,
        2.445134137142996,
        3.754408661907416,
    ];
    let tail = |q: f64| {
        (((((C[0] * q + C[1]) * q + C[2]) * q + C[3]) * q + C[4]) * q + C[5])
            / ((((D[0] * q + D[1]) * q + D[2]) * q + D[3]) * q + 1.0)
    };
    if p < 0.02425 {
        tail((-2.0 * p.ln()).sqrt())
    } else if p > 1.0 - 0.02425 {
        -tail((-2.0 * (1.0 - p).ln()).sqrt())
    } else {
        let q = p - 0.5;
        let r = q * q;
        (((((A[0] * r + A[1]) * r + A[2]) * r + A[3]) * r + A[4]) * r + A[5]) * q
            / (((((B[0] * r + B[1]) * r + B[2]) * r + B[3]) * r + B[4]) * r + 1.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normal_quantile_matches_known_values() {
        assert!((normal_quantile(0.975) - 1.959_963_985).abs() < 1e-7);
        assert!((normal_quantile(0.5)).abs() < 1e-12);
        assert!((normal_quantile(1e-4) + 3.719_016_485).abs() < 1e-6);
    }

    #[test]
    fn identical_renders_pass_and_shifted_ones_fail() {
        let n = 16 * 16;
        let sum: Vec<[f32; 4]> = (0..n)
            .map(|i| [i as f32 % 7.0 * 10.0, 10.0, 10.0, 10.0])
            .collect();
        let sum_sq: Vec<[f32; 4]> = sum
            .iter()
            .map(|s| [s[0] * s[0] / 10.0 + 10.0, 20.0, 20.0, 0.0])
            .collect();
        let a = FilmSnapshot {
            width: 16,
            height: 16,
            sum,
            sum_sq,
            aov: Vec::new(),
        };
        assert!(block_z_test(&a, &a, 8, 0.01).passed());
        let mut b = a.clone();
        b.sum.iter_mut().for_each(|s| s[1] += 5.0);
        assert!(!block_z_test(&a, &b, 8, 0.01).passed());
    }
}
