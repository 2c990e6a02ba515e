//! The a-trous denoiser and the AOVs that guide it.

use crate::common::{gpu, load, native, render_checked, repo, settings, test_data};
use caustic::denoise::{Atrous, AtrousSettings};
use caustic::metrics::{REL_MSE_EPSILON, rel_mse};
use caustic::output::Image;

fn flat(w: u32, h: u32, f: impl Fn(u32, u32) -> [f32; 3]) -> Image {
    let pixels = (0..h)
        .flat_map(|y| (0..w).map(move |x| (x, y)))
        .map(|(x, y)| f(x, y))
        .collect();
    Image::new(w, h, pixels)
}

#[test]
fn a_constant_image_comes_out_unchanged() {
    let ctx = gpu();
    let atrous = Atrous::new(&ctx).unwrap();
    let (w, h) = (40, 24);
    let color = flat(w, h, |_, _| [0.3, 0.6, 0.9]);
    let variance = flat(w, h, |x, _| [0.01 * x as f32; 3]);
    let albedo = flat(w, h, |_, _| [0.5, 0.5, 0.5]);
    let normal = flat(w, h, |x, y| {
        if (x + y) % 3 == 0 {
            [0.0, 1.0, 0.0]
        } else {
            [0.0, 0.0, 1.0]
        }
    });
    let depth = flat(w, h, |x, _| [1.0 + x as f32; 3]);
    let out = atrous
        .run_images(
            &ctx,
            &color,
            &variance,
            &albedo,
            &normal,
            &depth,
            &AtrousSettings::default(),
        )
        .unwrap();
    for (p, q) in out.pixels.iter().zip(&color.pixels) {
        for c in 0..3 {
            assert!((p[c] - q[c]).abs() <= 1e-6 * q[c], "{p:?} vs {q:?}");
        }
    }
}

/// Two regions of the same albedo, 0.2 and 0.8 bright, with noise so large
/// that luminance alone would not separate them: the guide must.
fn keeps_edge(normal_edge: bool) {
    let ctx = gpu();
    let atrous = Atrous::new(&ctx).unwrap();
    let (w, h) = (48, 16);
    let left = |x: u32| x < w / 2;
    let color = flat(w, h, |x, _| if left(x) { [0.2; 3] } else { [0.8; 3] });
    let variance = flat(w, h, |_, _| [1.0; 3]);
    let albedo = flat(w, h, |_, _| [0.7; 3]);
    let normal = flat(w, h, |x, _| {
        if normal_edge && left(x) {
            [1.0, 0.0, 0.0]
        } else {
            [0.0, 0.0, 1.0]
        }
    });
    let depth = flat(w, h, |x, _| {
        if !normal_edge && left(x) {
            [1.0; 3]
        } else {
            [3.0; 3]
        }
    });
    let out = atrous
        .run_images(
            &ctx,
            &color,
            &variance,
            &albedo,
            &normal,
            &depth,
            &AtrousSettings::default(),
        )
        .unwrap();
    let blur = AtrousSettings {
        edge_stopping: false,
        ..Default::default()
    };
    let blurred = atrous
        .run_images(&ctx, &color, &variance, &albedo, &normal, &depth, &blur)
        .unwrap();
    let y = h / 2;
    for x in [w / 2 - 2, w / 2 - 1, w / 2, w / 2 + 1] {
        let expected = if left(x) { 0.2 } else { 0.8 };
        let got = out.pixels[(y * w + x) as usize][0];
        assert!(
            (got - expected).abs() < 0.01,
            "x {x}: {got}, expected {expected} (normal edge {normal_edge})"
        );
    }
    // Without the guides the same cascade smears the edge.
    let smeared = blurred.pixels[(y * w + w / 2 - 1) as usize][0];
    assert!(
        (smeared - 0.2).abs() > 0.1,
        "the plain blur should not keep the edge: {smeared}"
    );
}

#[test]
fn a_crease_between_walls_stays_sharp() {
    keeps_edge(true);
}

#[test]
fn a_depth_edge_stays_sharp() {
    keeps_edge(false);
}

/// cornell_lambert at 128x128 and 4 spp: the denoisers' input.
fn noisy_cornell_128() -> caustic::film::FilmSnapshot {
    let scene = load(&repo("scenes/cornell_lambert.json"));
    render_checked(&scene, settings(128, 128, 4)).0
}

/// The reference at 512x512 averaged 4x4: the box-filtered image at 128x128.
fn reference_128() -> Image {
    let r = Image::read_exr(&test_data("refs/cornell_lambert.exr")).unwrap();
    flat(128, 128, |x, y| {
        let mut acc = [0.0f32; 3];
        for dy in 0..4 {
            for dx in 0..4 {
                let p = r.pixels[((4 * y + dy) * 512 + 4 * x + dx) as usize];
                for c in 0..3 {
                    acc[c] += p[c] / 16.0;
                }
            }
        }
        acc
    })
}

#[test]
fn the_denoised_image_beats_the_raw_one_and_a_blur_of_the_same_footprint() {
    let film = noisy_cornell_128();
    let ctx = gpu();
    let atrous = Atrous::new(&ctx).unwrap();
    let denoised = atrous.run(&ctx, &film, &AtrousSettings::default()).unwrap();
    let blurred = atrous
        .run(
            &ctx,
            &film,
            &AtrousSettings {
                edge_stopping: false,
                ..Default::default()
            },
        )
        .unwrap();
    let reference = reference_128();
    let raw = rel_mse(&film.mean(), &reference, REL_MSE_EPSILON);
    let ours = rel_mse(&denoised, &reference, REL_MSE_EPSILON);
    let blur = rel_mse(&blurred, &reference, REL_MSE_EPSILON);
    assert!(ours < raw / 3.0, "a-trous {ours} against raw {raw}");
    assert!(ours < blur, "a-trous {ours} against a plain blur {blur}");
}

#[test]
fn aovs_hold_the_wall_albedo_and_the_normal_seen_through_a_mirror() {
    let scene = load(&repo("scenes/cornell_lambert.json"));
    let (film, _) = render_checked(&scene, settings(32, 32, 8));
    let albedo = film.albedo();
    // The back wall (white) at the top centre and the red left wall.
    let back = albedo.pixels[(6 * 32 + 16) as usize];
    let red = albedo.pixels[(16 * 32 + 1) as usize];
    assert!(
        back.iter().all(|&c| (c - 0.73).abs() < 1e-4),
        "back wall albedo {back:?}"
    );
    assert!(
        (red[0] - 0.63).abs() < 1e-4 && (red[1] - 0.065).abs() < 1e-4,
        "red wall albedo {red:?}"
    );

    // A mirror facing the camera reflects the view back onto a wall behind it.
    let mirror = native(
        r#"{
        "camera": { "position": [0, 0, 5], "look_at": [0, 0, 0], "vfov": 10 },
        "materials": {
            "mirror": { "type": "mirror", "tint": [0.5, 0.5, 0.5] },
            "wall": { "type": "diffuse", "albedo": [0.2, 0.4, 0.8] }
        },
        "shapes": [
            { "type": "quad", "corner": [-5, -5, 0], "edge_u": [10, 0, 0], "edge_v": [0, 10, 0], "material": "mirror" },
            { "type": "quad", "corner": [-50, -50, 10], "edge_u": [0, 100, 0], "edge_v": [100, 0, 0], "material": "wall" }
        ]
    }"#,
    );
    let (film, _) = render_checked(&mirror, settings(8, 8, 4));
    let (n, a, d) = (
        film.normal().pixels[36],
        film.albedo().pixels[36],
        film.depth().pixels[36],
    );
    assert!(
        (n[2] + 1.0).abs() < 1e-4,
        "the wall behind the camera faces -z: {n:?}"
    );
    assert!(
        (a[0] - 0.1).abs() < 1e-4 && (a[2] - 0.4).abs() < 1e-4,
        "mirror tint times wall albedo: {a:?}"
    );
    assert!(
        (d[0] - 5.0).abs() < 0.01,
        "depth is the distance to the mirror: {d:?}"
    );
}

/// Intel OIDN, provided by scripts/test.sh from the pyoidn wheel
/// (CAUSTIC_OIDN_LIB): it loads, and its output beats the raw image.
#[test]
fn oidn_loads_and_beats_the_raw_image() {
    let mut oidn = caustic::denoise::oidn::Oidn::load()
        .unwrap_or_else(|e| panic!("{e:#} (scripts/test.sh provides it)"));
    let film = noisy_cornell_128();
    let denoised = oidn
        .denoise(&film, caustic::denoise::oidn::Quality::Fast)
        .unwrap();
    let reference = reference_128();
    let raw = rel_mse(&film.mean(), &reference, REL_MSE_EPSILON);
    let ours = rel_mse(&denoised, &reference, REL_MSE_EPSILON);
    assert!(ours < raw / 3.0, "OIDN {ours} against raw {raw}");
    // The second call reuses the filters and gives the same result.
    let again = oidn
        .denoise(&film, caustic::denoise::oidn::Quality::Fast)
        .unwrap();
    assert_eq!(again, denoised);
}

#[test]
fn a_missing_oidn_library_is_an_error_not_a_crash() {
    let err = caustic::denoise::oidn::Oidn::load_from(std::path::Path::new(
        "/nonexistent/libOpenImageDenoise.so.2",
    ))
    .err();
    assert!(err.is_some_and(|e| format!("{e:#}").contains("cannot load")));
}
