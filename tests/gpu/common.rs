use caustic::film::FilmSnapshot;
use caustic::gpu::{AdapterChoice, GpuContext};
use caustic::render::{RenderSettings, RenderStats, render};
use caustic::scene::{Scene, load_scene, load_scene_from_str};
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard, OnceLock};

/// The shared device, locked for the caller's exclusive use.
pub fn gpu() -> MutexGuard<'static, GpuContext> {
    static GPU: OnceLock<Mutex<GpuContext>> = OnceLock::new();
    GPU.get_or_init(|| {
        let choice: AdapterChoice = std::env::var("CAUSTIC_ADAPTER")
            .unwrap_or_default()
            .parse()
            .unwrap();
        Mutex::new(
            GpuContext::new(&choice)
                .expect("a GPU adapter (install mesa-vulkan-drivers for lavapipe)"),
        )
    })
    .lock()
    .unwrap_or_else(|poisoned| poisoned.into_inner())
}

pub fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

/// A file of the test data in tests/data (tests/data/README.md). Missing data fails
/// the test: it never silently skips.
pub fn test_data(path: &str) -> PathBuf {
    let p = repo("tests/data").join(path);
    assert!(p.exists(), "test data {} is missing", p.display());
    p
}

/// A native JSON scene given inline, resolving files against scenes/.
pub fn native(json: &str) -> Scene {
    load_scene_from_str(json, &repo("scenes"))
        .expect("valid test scene")
        .0
}

pub fn load(path: &Path) -> Scene {
    load_scene(path).unwrap_or_else(|e| panic!("{e:#}")).0
}

pub fn settings(width: u32, height: u32, spp: u32) -> RenderSettings {
    RenderSettings {
        width,
        height,
        spp,
        ..RenderSettings::default()
    }
}

/// `bytes` as a base64 `data:` URI (glTF buffers and images built in tests).
pub fn data_uri(bytes: &[u8]) -> String {
    use base64::Engine;
    format!(
        "data:application/octet-stream;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(bytes)
    )
}

/// Renders and checks that no sample was NaN or infinite.
pub fn render_checked(scene: &Scene, settings: RenderSettings) -> (FilmSnapshot, RenderStats) {
    let ctx = gpu();
    let (snapshot, stats) = render(&ctx, scene, settings).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(stats.non_finite, 0, "non-finite samples reached the film");
    assert_eq!(
        snapshot.min_samples(),
        stats.spp,
        "every pixel got every sample"
    );
    (snapshot, stats)
}

/// Mean over all pixels of channel-averaged radiance and its standard error,
/// from the per-pixel variance of the mean (pixels are independent).
pub fn grand_mean(snapshot: &FilmSnapshot) -> (f64, f64) {
    let mean = snapshot.mean();
    let var = snapshot.variance_of_mean();
    let n = mean.pixels.len() as f64;
    let m: f64 = mean
        .pixels
        .iter()
        .map(|p| (p[0] + p[1] + p[2]) as f64 / 3.0)
        .sum::<f64>()
        / n;
    // Channels of one pixel are correlated: bound the channel mean's variance
    // by the mean of the channel variances (Cauchy-Schwarz).
    let v: f64 = var
        .pixels
        .iter()
        .map(|p| (p[0] + p[1] + p[2]) as f64 / 3.0)
        .sum::<f64>()
        / (n * n);
    (m, v.sqrt())
}

/// Upper-tail p-value of Pearson's chi-square statistic with `dof` degrees
/// of freedom: Q(dof/2, x/2), the regularised upper incomplete gamma.
pub fn chi_square_p_value(x: f64, dof: f64) -> f64 {
    let (a, x) = (dof / 2.0, x / 2.0);
    if x <= 0.0 {
        return 1.0;
    }
    let ln_prefix = a * x.ln() - x - ln_gamma(a);
    if x < a + 1.0 {
        // Series for the lower function P, then Q = 1 - P.
        let (mut term, mut sum, mut n) = (1.0 / a, 1.0 / a, a);
        while term.abs() > sum.abs() * 1e-15 {
            n += 1.0;
            term *= x / n;
            sum += term;
        }
        1.0 - sum * ln_prefix.exp()
    } else {
        // Lentz's continued fraction for Q.
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            d = if d.abs() < tiny { tiny } else { d };
            c = b + an / c;
            c = if c.abs() < tiny { tiny } else { c };
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-15 {
                break;
            }
        }
        h * ln_prefix.exp()
    }
}

/// Lanczos approximation (g = 7, n = 9).
fn ln_gamma(x: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    let x = x - 1.0;
    let mut a = G[0];
    let t = x + 7.5;
    for (i, g) in G.iter().enumerate().skip(1) {
        a += g / (x + i as f64);
    }
    0.5 * (2.0 * std::f64::consts::PI).ln() + (x + 0.5) * t.ln() - t + a.ln()
}

/// Pearson's statistic over bins with expected counts (bins expected to be
/// empty must be empty). Returns (statistic, degrees of freedom).
pub fn chi_square(observed: &[f64], expected: &[f64]) -> (f64, f64) {
    let mut stat = 0.0;
    let mut bins = 0.0;
    for (&o, &e) in observed.iter().zip(expected) {
        if e == 0.0 {
            assert_eq!(o, 0.0, "samples landed where the pdf is zero");
            continue;
        }
        assert!(e >= 5.0, "expected count {e} too small for chi-square");
        stat += (o - e) * (o - e) / e;
        bins += 1.0;
    }
    (stat, bins - 1.0)
}

#[test]
fn chi_square_p_values_match_tables() {
    // Critical values: chi2(0.95; 10) = 18.307, chi2(0.99; 100) = 135.807, chi2(0.5; 1) = 0.4549.
    assert!((chi_square_p_value(18.307, 10.0) - 0.05).abs() < 1e-4);
    assert!((chi_square_p_value(135.807, 100.0) - 0.01).abs() < 1e-4);
    assert!((chi_square_p_value(0.4549, 1.0) - 0.5).abs() < 1e-3);
}
