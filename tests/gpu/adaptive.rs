//! Adaptive sampling (src/render/adaptive.rs): tiles stop where the image
//! has converged, the rest keep sampling, the threshold holds, and the
//! image stays unbiased.

use crate::common::{gpu, grand_mean, load, native, repo};
use caustic::film::{Film, FilmSnapshot};
use caustic::metrics::{REL_MSE_EPSILON, rel_mse};
use caustic::render::adaptive::{AdaptiveGoal, AdaptiveResume, AdaptiveSampler, DEFAULT_TILE};
use caustic::render::{AdaptiveSettings, AdaptiveStats, IntegratorKind, RenderSettings, render};
use caustic::scene::Scene;

fn adaptive(noise_threshold: f32, min_spp: u32) -> Option<AdaptiveSettings> {
    Some(AdaptiveSettings {
        noise_threshold,
        min_spp,
        goal: AdaptiveGoal::Tiles,
        tile: DEFAULT_TILE,
    })
}

fn render_with(scene: &Scene, settings: RenderSettings) -> (FilmSnapshot, Option<AdaptiveStats>) {
    let ctx = gpu();
    let (film, stats) = render(&ctx, scene, settings).unwrap_or_else(|e| panic!("{e:#}"));
    assert_eq!(stats.non_finite, 0);
    (film, stats.adaptive)
}

fn samples_at(film: &FilmSnapshot, x: u32, y: u32) -> u32 {
    film.sum[(y * film.width + x) as usize][3] as u32
}

/// Left half of the view a constant emitter (every sample the same), right
/// half a wall lit by an area light out of view (noisy).
fn half_constant_half_noisy() -> Scene {
    native(
        r#"{
        "camera": {"position": [0, 0, 3], "look_at": [0, 0, 0], "up": [0, 1, 0], "vfov": 60},
        "render": {"max_depth": 4},
        "materials": {
            "glow": {"type": "emissive", "emission": [1, 1, 1]},
            "wall": {"type": "diffuse", "albedo": [0.8, 0.8, 0.8]},
            "lamp": {"type": "emissive", "emission": [20, 20, 20]}
        },
        "shapes": [
            {"type": "quad", "corner": [-10, -10, 0], "edge_u": [10, 0, 0], "edge_v": [0, 20, 0], "material": "glow"},
            {"type": "quad", "corner": [0, -10, 0], "edge_u": [10, 0, 0], "edge_v": [0, 20, 0], "material": "wall"},
            {"type": "quad", "corner": [2, -0.5, 2], "edge_u": [0, 1, 0], "edge_v": [1, 0, 0], "material": "lamp"}
        ]
    }"#,
    )
}

#[test]
fn converged_tiles_stop_at_min_spp_and_noisy_ones_go_on() {
    let scene = half_constant_half_noisy();
    let cases = [
        (IntegratorKind::Megakernel, DEFAULT_TILE),
        (IntegratorKind::Wavefront, DEFAULT_TILE),
        (IntegratorKind::Wavefront, 8),
    ];
    for (integrator, tile) in cases {
        let settings = RenderSettings {
            width: 64,
            height: 32,
            spp: 64,
            integrator,
            adaptive: Some(AdaptiveSettings {
                tile,
                ..adaptive(1e-9, 8).unwrap()
            }),
            ..RenderSettings::default()
        };
        let (film, stats) = render_with(&scene, settings);
        let stats = stats.expect("adaptive stats");
        for y in 0..32 {
            for x in 0..16 {
                assert_eq!(
                    samples_at(&film, x, y),
                    8,
                    "{integrator:?}: constant pixel ({x}, {y})"
                );
            }
            for x in 48..64 {
                assert_eq!(
                    samples_at(&film, x, y),
                    64,
                    "{integrator:?}: noisy pixel ({x}, {y})"
                );
            }
        }
        // The constant half is what it emits, sample for sample.
        let mean = film.mean();
        assert!((mean.pixels[5 * 64 + 3][1] - 1.0).abs() < 1e-6);
        let tiles = (64 / tile) * (32 / tile);
        assert_eq!(stats.tiles, tiles, "{tile}x{tile} tiles");
        // The left half's tiles stopped, at least the right quarter's did not.
        assert!(
            stats.active_tiles <= tiles / 2 && stats.active_tiles >= tiles / 4,
            "{integrator:?}, {tile}x{tile}: {stats:?}"
        );
        let uniform = 64 * 32 * 64;
        assert!(stats.samples_spent < uniform, "{stats:?}");
    }
}

/// A threshold no tile meets: every pixel gets every sample, and the image
/// is the uniform render's (up to the order passes summed the samples in;
/// the megakernel's lanes share a pixel's samples at 32x32).
#[test]
fn an_unreachable_threshold_renders_the_uniform_image() {
    let scene = load(&repo("scenes/cornell_box.json"));
    // 17x17 tiles of 8x8 (edge tiles cut short) are more than the tile
    // list's 256 threads: each thread lists a run of two.
    for (side, spp, tile, integrator) in [
        (32, 32, DEFAULT_TILE, IntegratorKind::Wavefront),
        (32, 32, DEFAULT_TILE, IntegratorKind::Megakernel),
        (136, 8, 8, IntegratorKind::Wavefront),
    ] {
        let base = RenderSettings {
            width: side,
            height: side,
            spp,
            integrator,
            ..RenderSettings::default()
        };
        let (uniform, _) = render_with(&scene, base.clone());
        let (listed, stats) = render_with(
            &scene,
            RenderSettings {
                adaptive: Some(AdaptiveSettings {
                    tile,
                    ..adaptive(1e-12, 4).unwrap()
                }),
                ..base
            },
        );
        assert_eq!(listed.min_samples(), spp, "{side}x{side}, tiles of {tile}");
        assert_eq!(stats.unwrap().samples_spent, (side * side * spp) as u64);
        let (a, b) = (uniform.mean(), listed.mean());
        for (p, q) in a.pixels.iter().zip(&b.pixels) {
            for c in 0..3 {
                let tolerance = 1e-5 * p[c].abs().max(1e-3);
                assert!((p[c] - q[c]).abs() <= tolerance, "{p:?} vs {q:?}");
            }
        }
    }
}

/// Against a high-spp reference: the image's relMSE is at the threshold's
/// level (within the estimate's own error) and its mean is unbiased. The
/// Lambertian box: where caustics make the radiance heavy-tailed (the glass
/// and mirror box) the sample variance understates the error at any spp
/// (docs/benchmarks.md, "Adaptive sampling").
#[test]
fn the_threshold_holds_and_the_mean_stays_unbiased() {
    let scene = load(&repo("scenes/cornell_lambert.json"));
    let base = RenderSettings {
        width: 48,
        height: 48,
        spp: 512,
        integrator: IntegratorKind::Wavefront,
        seed: 7,
        ..RenderSettings::default()
    };
    let (reference, _) = render_with(&scene, base.clone());
    let threshold = 0.005;
    let (film, stats) = render_with(
        &scene,
        RenderSettings {
            adaptive: adaptive(threshold, 16),
            seed: 1,
            ..base
        },
    );
    let stats = stats.unwrap();
    assert!(
        stats.samples_spent < 48 * 48 * 512 / 2,
        "most tiles should stop well before 512 spp: {stats:?}"
    );
    assert!(stats.estimated_rel_mse <= threshold as f64, "{stats:?}");
    // The measured error includes the reference's own.
    let reference_error = estimated_rel_mse(&reference);
    let measured = rel_mse(&film.mean(), &reference.mean(), REL_MSE_EPSILON);
    assert!(
        measured <= 1.5 * threshold as f64 + reference_error,
        "relMSE {measured} against the reference (its own {reference_error}), threshold {threshold}"
    );
    let (m, se) = grand_mean(&film);
    let (r, se_r) = grand_mean(&reference);
    let z = (m - r) / (se * se + se_r * se_r).sqrt();
    assert!(z.abs() < 4.0, "mean {m} against {r}: z = {z}");
}

/// With the image as the goal the threshold is the image's estimated
/// relMSE, reached with fewer samples than the tiles' goal spends at the
/// same threshold (which leaves every tile, and so the image, well under
/// it), and the mean stays unbiased.
#[test]
fn the_image_goal_reaches_its_threshold_with_fewer_samples() {
    let scene = load(&repo("scenes/cornell_lambert.json"));
    let base = RenderSettings {
        width: 48,
        height: 48,
        spp: 1024,
        integrator: IntegratorKind::Wavefront,
        seed: 5,
        ..RenderSettings::default()
    };
    let threshold = 0.004;
    let with_goal = |goal| RenderSettings {
        adaptive: Some(AdaptiveSettings {
            noise_threshold: threshold,
            min_spp: 16,
            goal,
            tile: DEFAULT_TILE,
        }),
        ..base.clone()
    };
    let (tiles_film, tiles) = render_with(&scene, with_goal(AdaptiveGoal::Tiles));
    let (image_film, image) = render_with(&scene, with_goal(AdaptiveGoal::Image));
    let (tiles, image) = (tiles.unwrap(), image.unwrap());
    // The job ends once the image's estimate is at the threshold, not
    // before it and not far under it: checks come each time the samples
    // grew a fifth, so the last check lands between T / 1.2 and T (0.8 T
    // leaves room for the estimate's own noise; 1.05 T for this test's
    // estimate dividing by each pixel's own mean where the check's takes
    // the smaller of it and its neighbours').
    let estimate = estimated_rel_mse(&image_film);
    eprintln!(
        "image goal: {estimate:.2e} with {} samples; tiles goal: {:.2e} with {}",
        image.samples_spent,
        estimated_rel_mse(&tiles_film),
        tiles.samples_spent
    );
    assert!(
        (0.8 * threshold as f64..=1.05 * threshold as f64).contains(&estimate),
        "image goal: estimated relMSE {estimate}, threshold {threshold}: {image:?}"
    );
    assert!(
        estimated_rel_mse(&tiles_film) < estimate,
        "the tiles' goal over-converges the image: {tiles:?}"
    );
    assert!(
        image.samples_spent < tiles.samples_spent,
        "image goal {image:?} against tiles {tiles:?}"
    );
    let (m, se) = grand_mean(&image_film);
    let (r, se_r) = grand_mean(&tiles_film);
    let z = (m - r) / (se * se + se_r * se_r).sqrt();
    assert!(z.abs() < 4.0, "mean {m} against {r}: z = {z}");
}

/// The check's image goal on the GPU (list_tiles in shaders/film/adaptive.wgsl),
/// given tile estimates and samples through `resume`: two 16x16 tiles, the
/// second's per-sample variance 100x the first's.
#[test]
fn the_image_goal_shares_samples_by_the_square_root_of_the_variance() {
    let ctx = gpu();
    let film = Film::new(&ctx, 32, 16).unwrap();
    let settings = AdaptiveSettings {
        noise_threshold: 0.5,
        min_spp: 2,
        goal: AdaptiveGoal::Image,
        tile: 16,
    };
    // Lists the tiles that go on with `errors` at `samples` per tile.
    let listed = |errors: [f32; 2], samples: [u32; 2], target: f32| {
        let mut sampler = AdaptiveSampler::new(
            &ctx,
            &film,
            AdaptiveSettings {
                noise_threshold: target,
                ..settings
            },
        )
        .unwrap();
        let counts = FilmSnapshot {
            width: 32,
            height: 16,
            sum: (0..32 * 16)
                .map(|i| [0.0, 0.0, 0.0, samples[(i % 32 / 16) as usize] as f32])
                .collect(),
            sum_sq: Vec::new(),
            aov: Vec::new(),
        };
        let saved = AdaptiveResume {
            tile_errors: errors.to_vec(),
            next_check: 200,
            stats: AdaptiveStats::default(),
        };
        let pixels = sampler.resume(&ctx, &saved, &counts).unwrap();
        let tiles = sampler.active_tiles();
        let active = [tiles.is_active(0), tiles.is_active(1)];
        assert_eq!(pixels, 256 * active.iter().filter(|&&a| a).count() as u32);
        active
    };
    // Both at 16 spp: n_j = c sqrt(v_j) with c = (1 + 10) / (2 * 0.5) = 11,
    // so tile 0 wants 11 samples (it stops) and tile 1 110 (it goes on).
    assert_eq!(
        listed([1.0 / 16.0, 100.0 / 16.0], [16, 16], 0.5),
        [false, true]
    );
    // With tile 0 a bit noisier it still has enough; at 12x the variance
    // (c = sqrt 12 + 10 ~ 13.5, n_0 = c sqrt 12 ~ 47) it wants more than its 16.
    assert_eq!(
        listed([1.2 / 16.0, 100.0 / 16.0], [16, 16], 0.5),
        [false, true]
    );
    assert_eq!(
        listed([12.0 / 16.0, 100.0 / 16.0], [16, 16], 0.5),
        [true, true]
    );
    // At their shares (11 and 110 samples) the image is at the target,
    // (1/11 + 100/110) / 2 = 0.5: nothing goes on just under it, the
    // noisy tile goes on just over it.
    let at_share = [1.0 / 11.0, 100.0 / 110.0];
    assert_eq!(
        listed([at_share[0], 0.999 * at_share[1]], [11, 110], 0.5),
        [false, false]
    );
    assert_eq!(
        listed(at_share.map(|e| 1.01 * e), [11, 110], 0.5),
        [false, true]
    );
    // No variance anywhere: nothing to sample.
    assert_eq!(listed([0.0, 0.0], [16, 16], 1e-9), [false, false]);
}

/// The relMSE a film's own variance predicts for its mean image.
fn estimated_rel_mse(film: &FilmSnapshot) -> f64 {
    let mean = film.mean();
    let var = film.variance_of_mean();
    let mut sum = 0.0;
    for (m, v) in mean.pixels.iter().zip(&var.pixels) {
        for c in 0..3 {
            sum += v[c] as f64 / ((m[c] * m[c]) as f64 + REL_MSE_EPSILON);
        }
    }
    sum / (3.0 * mean.pixels.len() as f64)
}
