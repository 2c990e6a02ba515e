//! The `caustic` binary end to end: a real render, its JSON summary, and the
//! messages bad input gets.

use std::process::{Command, Output};

fn caustic(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_caustic"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("the caustic binary runs")
}

/// A fresh folder, removed when the test ends.
fn temp_dir(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("caustic-cli-{name}-"))
        .tempdir()
        .unwrap()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn render_writes_png_and_exr_and_prints_one_json_summary() {
    let dir = temp_dir("render");
    let (png, exr) = (dir.path().join("out.png"), dir.path().join("out.exr"));
    let out = caustic(&[
        "render",
        "scenes/cornell_cis565.json",
        "--spp",
        "2",
        "--width",
        "24",
        "--height",
        "16",
        "--max-depth",
        "3",
        "-o",
        png.to_str().unwrap(),
        "--exr",
        exr.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let stdout = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 1, "one JSON line on stdout: {stdout:?}");
    let summary: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
    for key in [
        "spp",
        "width",
        "height",
        "seconds",
        "samples_per_second",
        "rays",
        "mrays_per_second",
        "adapter",
    ] {
        assert!(summary.get(key).is_some(), "summary lacks {key}: {summary}");
    }
    assert_eq!(
        (
            summary["spp"].as_u64(),
            summary["width"].as_u64(),
            summary["height"].as_u64()
        ),
        (Some(2), Some(24), Some(16))
    );
    assert!(summary["rays"].as_u64().unwrap() >= 2 * 24 * 16);
    // The default `auto` names the integrator it settled on.
    assert!(
        ["megakernel", "wavefront"].contains(&summary["integrator"].as_str().unwrap()),
        "{summary}"
    );
    let img = image::open(&png).unwrap();
    assert_eq!((img.width(), img.height()), (24, 16));
    let hdr = caustic::output::Image::read_exr(&exr).unwrap();
    assert!(
        hdr.mean_rgb().iter().all(|&c| c > 0.0 && c.is_finite()),
        "the box is lit"
    );
}

#[test]
fn the_default_scene_renders_without_arguments_but_the_output() {
    let dir = temp_dir("default");
    let png = dir.path().join("default.png");
    let out = caustic(&[
        "render",
        "--spp",
        "1",
        "--width",
        "16",
        "--height",
        "16",
        "-o",
        png.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(png.exists());
}

#[test]
fn bad_input_fails_with_a_message_naming_the_file_and_field() {
    let dir = temp_dir("bad");
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, r#"{"camera": {"position": [0,0,1], "look_at": [0,0,0], "vfov": 40}, "materials": {}, "shapes": [{"type": "sphere", "material": "nope"}]}"#).unwrap();
    let cases: [(Vec<&str>, &[&str]); 9] = [
        (vec!["render", bad.to_str().unwrap()], &["bad.json", "nope"]),
        (
            vec!["render", "does/not/exist.json"],
            &["does/not/exist.json"],
        ),
        (vec!["render", "--env-color", "1,2"], &["R,G,B"]),
        (vec!["render", "--spp", "0"], &["--spp"]),
        (
            vec!["render", "--noise-threshold", "0"],
            &["--noise-threshold", "..=1 (a relMSE)"],
        ),
        (vec!["render", "--min-spp", "4"], &["--noise-threshold"]),
        (
            vec!["render", "--denoise", "oidn:best"],
            &["--denoise", "fast, balanced or high"],
        ),
        (
            vec![
                "render",
                "tests/data/gltf/Cameras/glTF-Embedded/Cameras.gltf",
                "--camera",
                "5",
            ],
            &["--camera", "0: `camera 0`, 1: `camera 1`"],
        ),
        (
            vec!["render", "--adapter", "no-such-gpu-anywhere", "--spp", "1"],
            &["no usable adapter", "no-such-gpu-anywhere"],
        ),
    ];
    for (args, needles) in cases {
        let out = caustic(&args);
        assert!(!out.status.success(), "{args:?} should fail");
        let err = stderr(&out);
        for n in needles {
            assert!(err.contains(n), "{args:?}: stderr {err:?} lacks {n:?}");
        }
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
    }
}

#[test]
fn aovs_go_into_the_exr_as_named_layers_and_denoising_keeps_the_raw_image() {
    let dir = temp_dir("aovs");
    let (png, exr) = (dir.path().join("dn.png"), dir.path().join("dn.exr"));
    let out = caustic(&[
        "render",
        "scenes/cornell_lambert.json",
        "--spp",
        "2",
        "--width",
        "16",
        "--height",
        "16",
        "--denoise",
        "atrous",
        "--aovs",
        "-o",
        png.to_str().unwrap(),
        "--exr",
        exr.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        dir.path().join("dn.raw.png").exists() && dir.path().join("dn.raw.exr").exists(),
        "the raw image is kept beside"
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert!(summary["denoise_ms"].as_f64().is_some(), "{summary}");
    let image = exr::prelude::read_all_flat_layers_from_file(&exr).unwrap();
    let channels = &image.layer_data[0].channel_data.list;
    let names: Vec<String> = channels.iter().map(|c| c.name.to_string()).collect();
    for expected in [
        "R", "G", "B", "albedo.R", "albedo.G", "albedo.B", "normal.X", "normal.Y", "normal.Z",
        "depth.Z",
    ] {
        assert!(
            names.iter().any(|n| n == expected),
            "{expected} missing from {names:?}"
        );
    }
    // The back wall's albedo (white, 0.73) at the top centre.
    let albedo_r = channels
        .iter()
        .find(|c| c.name.to_string() == "albedo.R")
        .unwrap();
    let value = albedo_r
        .sample_data
        .value_by_flat_index(3 * 16 + 8)
        .to_f32();
    assert!((value - 0.73).abs() < 1e-3, "albedo.R {value}");
}

/// `caustic bench` end to end on the smallest setting: both integrators'
/// convergence points, kernel times where the adapter has timestamps,
/// the ablations, the whole-render `auto` check, and the plots.
#[test]
fn bench_writes_results_summary_and_plots() {
    let dir = temp_dir("bench");
    let out = caustic(&[
        "bench",
        "--assets",
        "tests/data",
        "--out",
        dir.path().to_str().unwrap(),
        "--size",
        "16",
        "--max-spp",
        "2",
        "--only",
        "cornell_lambert,materials",
        "--auto",
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    let text = std::fs::read_to_string(dir.path().join("results.json")).unwrap();
    let results: serde_json::Value = serde_json::from_str(&text).unwrap();
    let scene = &results["scenes"][0];
    assert_eq!(scene["name"], "cornell_lambert");
    let integrators = scene["integrators"].as_array().unwrap();
    assert_eq!(integrators.len(), 2);
    for r in integrators {
        let points = r["points"].as_array().unwrap();
        assert_eq!(points.len(), 2, "points after 1 and 2 timed spp: {r}");
        assert_eq!(
            points[1]["spp"], 3,
            "the untimed warm-up sample is in the image"
        );
        let (e1, e2) = (
            points[0]["rel_mse"].as_f64().unwrap(),
            points[1]["rel_mse"].as_f64().unwrap(),
        );
        assert!(e2 < e1, "error falls with samples: {e1} then {e2}");
        assert!(r["rays"]["shadow"].as_u64().unwrap() > 0);
    }
    let live = integrators[1]["live_paths_per_bounce"].as_array().unwrap();
    assert_eq!(
        live[0].as_u64(),
        Some(3 * 16 * 16),
        "every camera path (warm-up and 2 timed spp) is extended at bounce 0"
    );
    let ablations = results["ablations"].as_array().unwrap();
    assert!(
        ablations
            .iter()
            .any(|a| a["variant"] == "megakernel, brute force"),
        "{ablations:?}"
    );
    let auto = results["auto"].as_array().unwrap();
    assert_eq!(auto.len(), 2, "a whole-render check per scene: {auto:?}");
    for check in auto {
        for key in [
            "megakernel_seconds",
            "wavefront_seconds",
            "auto_seconds",
            "megakernel_pipeline_seconds",
            "wavefront_pipeline_seconds",
            "auto_pipeline_seconds",
        ] {
            let runs = check[key].as_array().unwrap();
            assert_eq!(runs.len(), 2, "{key}: {check}");
            assert!(runs.iter().all(|t| t.as_f64().unwrap() > 0.0), "{check}");
        }
        for key in ["auto_vs_best", "auto_vs_best_with_pipelines"] {
            assert!(check[key].as_f64().unwrap().is_finite(), "{key}: {check}");
        }
        // The trial's choice per run, null where no trial finished.
        let chose = check["auto_chose"].as_array().unwrap();
        assert_eq!(chose.len(), 2, "{check}");
        assert!(
            chose
                .iter()
                .all(|c| c.is_null() || *c == "megakernel" || *c == "wavefront"),
            "{check}"
        );
    }
    for file in [
        "summary.md",
        "convergence_cornell_lambert.svg",
        "live_paths.svg",
    ] {
        let body = std::fs::read_to_string(dir.path().join(file)).unwrap();
        assert!(!body.is_empty(), "{file} is written");
    }
}

/// A scene that renders black is rendered, with a warning on stderr; one
/// whose `up` is parallel to the view is refused, naming the camera.
#[test]
fn render_warns_about_a_dark_scene_and_refuses_a_degenerate_camera() {
    let dir = temp_dir("warnings");
    let mut scene: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string("scenes/cornell_box.json").unwrap()).unwrap();
    scene["materials"]["light"]["emission"] = serde_json::json!([0, 0, 0]);
    let dark = dir.path().join("dark.json");
    std::fs::write(&dark, scene.to_string()).unwrap();
    let png = dir.path().join("dark.png");
    let args = [
        "render",
        dark.to_str().unwrap(),
        "--spp",
        "1",
        "--width",
        "8",
        "--height",
        "8",
        "-o",
        png.to_str().unwrap(),
    ];
    let out = caustic(&args);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("warning: the scene has no light"),
        "{}",
        stderr(&out)
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(summary["warnings"][0]["kind"], "renders_empty", "{summary}");
    // An environment lights it: no warning.
    let lit = caustic(&[&args[..], &["--env-color", "1,1,1"]].concat());
    assert!(lit.status.success(), "{}", stderr(&lit));
    assert!(!stderr(&lit).contains("no light"), "{}", stderr(&lit));

    scene["camera"]["up"] = serde_json::json!([0, 0, -2]);
    std::fs::write(&dark, scene.to_string()).unwrap();
    let out = caustic(&args);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("parallel to the view direction"),
        "{}",
        stderr(&out)
    );
    assert!(
        stderr(&out).contains("dark.json"),
        "names the file: {}",
        stderr(&out)
    );
}

/// A glTF file without lights is lit by a white environment, said once as a
/// `default_lighting` warning; given an environment on the command line it
/// is not, and the warning is gone.
#[test]
fn the_default_lighting_warning_goes_when_an_environment_is_given() {
    let dir = temp_dir("lighting");
    let png = dir.path().join("box.png");
    let args = [
        "render",
        "tests/data/gltf/Box/Box.glb",
        "--spp",
        "1",
        "--width",
        "8",
        "--height",
        "8",
        "-o",
        png.to_str().unwrap(),
    ];
    let kinds = |o: &Output| -> Vec<String> {
        let summary: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        let list = summary["warnings"].as_array().unwrap().clone();
        list.iter()
            .map(|w| w["kind"].as_str().unwrap().to_owned())
            .collect()
    };
    let unlit = caustic(&args);
    assert!(unlit.status.success(), "{}", stderr(&unlit));
    assert!(stderr(&unlit).contains("lit by the studio environment"));
    assert!(kinds(&unlit).contains(&"default_lighting".to_owned()));
    for extra in [
        ["--env-color", "0.5,0.5,0.5"],
        ["--env-map", "scenes/studio_small_03_1k.hdr"],
    ] {
        let lit = caustic(&[&args[..], &extra[..]].concat());
        assert!(lit.status.success(), "{}", stderr(&lit));
        assert!(
            !stderr(&lit).contains("lit by the studio environment"),
            "{extra:?}: {}",
            stderr(&lit)
        );
        assert!(!kinds(&lit).contains(&"default_lighting".to_owned()));
    }
}

/// Off a terminal the render says what it renders, its estimate after the
/// first sample and a progress line every few seconds; `--time-limit`
/// writes the image it has, and says so in the summary.
#[test]
fn a_time_limited_render_reports_progress_and_writes_what_it_has() {
    let dir = temp_dir("time-limit");
    let png = dir.path().join("out.png");
    let out = Command::new(env!("CARGO_BIN_EXE_caustic"))
        .args([
            "render",
            "scenes/cornell_box.json",
            "--spp",
            "1000000",
            "--width",
            "32",
            "--height",
            "32",
            "--time-limit",
            "7",
            "-o",
        ])
        .arg(&png)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        // Mesa's Wayland probe would print its XDG_RUNTIME_DIR error here.
        .env_remove("XDG_RUNTIME_DIR")
        .output()
        .unwrap();
    let err = stderr(&out);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("rendering 32x32 at 1000000 spp"), "{err}");
    assert!(err.contains("for at most 7 s"), "{err}");
    assert!(
        err.contains("spp in ") && err.contains("for 1000000 spp"),
        "{err}"
    );
    assert!(err.contains("M samples/s") && err.contains("left"), "{err}");
    assert!(
        err.contains("time limit reached: writing the image at"),
        "{err}"
    );
    assert!(!err.contains("XDG_RUNTIME_DIR"), "{err}");
    let summary: serde_json::Value =
        serde_json::from_str(String::from_utf8_lossy(&out.stdout).trim()).unwrap();
    assert_eq!(summary["stopped"], "time limit reached");
    let spp = summary["spp"].as_u64().unwrap();
    assert!((1..1_000_000).contains(&spp), "{summary}");
    assert_eq!(image::open(&png).unwrap().width(), 32);
}

/// Ctrl-C during a render writes the image so far instead of nothing.
#[test]
fn ctrl_c_writes_the_image_so_far() {
    use std::io::{BufRead, BufReader};
    let dir = temp_dir("interrupt");
    let png = dir.path().join("out.png");
    let mut child = Command::new(env!("CARGO_BIN_EXE_caustic"))
        .args([
            "render",
            "scenes/cornell_box.json",
            "--spp",
            "1000000",
            "--width",
            "32",
            "--height",
            "32",
            "-o",
        ])
        .arg(&png)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    // After the estimate the render is under way.
    let mut lines = BufReader::new(child.stderr.take().unwrap()).lines();
    let mut seen = Vec::new();
    for line in lines.by_ref() {
        let line = line.unwrap();
        let estimated = line.contains("spp in ");
        seen.push(line);
        if estimated {
            break;
        }
    }
    // SAFETY: signalling our own child.
    assert_eq!(unsafe { libc::kill(child.id() as i32, libc::SIGINT) }, 0);
    seen.extend(lines.map(|l| l.unwrap()));
    let status = child.wait().unwrap();
    let err = seen.join("\n");
    assert!(status.success(), "{err}");
    assert!(err.contains("interrupted"), "{err}");
    assert_eq!(image::open(&png).unwrap().width(), 32);
}

/// Files that are no scene caustic reads say which formats it reads and
/// how to get there; a bare mesh renders as a scene of its own.
#[test]
fn other_formats_are_refused_with_the_way_there_and_meshes_render() {
    let dir = temp_dir("formats");
    let blend = dir.path().join("model.blend");
    std::fs::write(&blend, b"BLENDER-v300 and more").unwrap();
    let out = caustic(&["render", blend.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains("model.blend"), "{err}");
    assert!(
        err.contains("Blender (.blend) files are not a scene"),
        "{err}"
    );
    assert!(err.contains("File > Export > glTF 2.0"), "{err}");
    let png = dir.path().join("mesh.png");
    let out = caustic(&[
        "render",
        "fuzz/seeds/ply/triangle.ply",
        "--spp",
        "1",
        "--width",
        "16",
        "--height",
        "16",
        "-o",
        png.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", stderr(&out));
    assert!(
        stderr(&out).contains("studio environment"),
        "{}",
        stderr(&out)
    );
    let camra = dir.path().join("typo.json");
    std::fs::write(&camra, r#"{"camra": {}, "shapes": [], "materials": {}}"#).unwrap();
    let err = stderr(&caustic(&["render", camra.to_str().unwrap()]));
    assert!(err.contains("`camra` (did you mean `camera`?)"), "{err}");
}

/// KHR_materials_variants: `--dry-run` lists them, a render without a
/// choice warns and keeps the grey default, `--variant` gives the cube its
/// colour, an unknown one is refused with the names there are.
#[test]
fn material_variants_are_listed_chosen_and_checked() {
    let scene = "tests/data/scenes/variants.gltf";
    let dry = caustic(&["--dry-run", "render", scene]);
    assert!(dry.status.success(), "{}", stderr(&dry));
    let said = String::from_utf8_lossy(&dry.stdout).into_owned();
    assert!(
        said.contains("material variants (--variant): red, blue"),
        "{said}"
    );

    let dir = temp_dir("variants");
    let mean = |variant: Option<&str>| -> ([f32; 3], String) {
        let exr = dir
            .path()
            .join(format!("{}.exr", variant.unwrap_or("default")));
        let mut args = vec![
            "render", scene, "--spp", "4", "--width", "16", "--height", "16", "-o",
        ];
        let png = dir.path().join("out.png");
        args.extend([png.to_str().unwrap(), "--exr", exr.to_str().unwrap()]);
        if let Some(v) = variant {
            args.extend(["--variant", v]);
        }
        let out = caustic(&args);
        assert!(out.status.success(), "{variant:?}: {}", stderr(&out));
        let image = caustic::output::Image::read_exr(&exr).unwrap();
        // The cube fills the middle of the frame.
        let mut sum = [0.0f32; 3];
        for y in 6..10 {
            for x in 6..10 {
                let p = image.pixels[y * 16 + x];
                (0..3).for_each(|c| sum[c] += p[c]);
            }
        }
        (sum, stderr(&out))
    };
    let (grey, warned) = mean(None);
    assert!(
        warned.contains("offers material variants (red, blue)"),
        "{warned}"
    );
    assert!((grey[0] / grey[2] - 1.0).abs() < 0.2, "grey: {grey:?}");
    let (red, said) = mean(Some("red"));
    assert!(!said.contains("offers material variants"), "{said}");
    assert!(red[0] > 4.0 * red[2], "red: {red:?}");
    let (blue, _) = mean(Some("blue"));
    assert!(blue[2] > 4.0 * blue[0], "blue: {blue:?}");

    let out = caustic(&["render", scene, "--variant", "green", "-o", "/dev/null"]);
    assert!(!out.status.success());
    let e = stderr(&out);
    assert!(
        e.contains("--variant") && e.contains("`green`") && e.contains("red, blue"),
        "{e}"
    );
}
