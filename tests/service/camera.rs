//! Moving a job's camera (issue 24): `PATCH /api/v1/jobs/{id}` restarts the
//! accumulation from the new camera, viewers get the new view's tiles, the
//! record keeps the camera (across a restart too), and the CLI renders the
//! same image from the record's `camera`.

use crate::support::{Client, Process, SERIAL, config, expect_error, small_scene, start};
use caustic::server::protocol::TileHeader;
use futures_util::StreamExt;
use serde_json::{Value, json};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

const SIZE: u32 = 32;

async fn patch(client: &Client, id: &str, body: &str) -> reqwest::Response {
    client
        .http
        .patch(client.url(&format!("/api/v1/jobs/{id}")))
        .header("content-type", "application/json")
        .body(body.to_owned())
        .send()
        .await
        .unwrap()
}

fn moved() -> Value {
    json!({ "position": [0.6, 1.3, 3.0], "look_at": [0.1, 0.9, 0.0], "vfov": 45 })
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_moved_camera_restarts_the_job_and_its_viewers_get_the_new_view() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let server = start(config(data.path())).await;
    let client = Client::new(server.addr);
    let id = client
        .submit(
            small_scene(),
            json!({"width": SIZE, "height": SIZE, "spp": 100000, "tile_size": 16, "stream_interval_ms": 20}),
        )
        .await;
    // (Its checkpoint at 4 spp has given the curve a point by then.)
    let before = client
        .wait_until(&id, |j| {
            j["spp_done"].as_u64() > Some(8)
                && j["convergence"].as_array().is_some_and(|c| !c.is_empty())
        })
        .await;
    assert_eq!(before["camera_moves"], 0);
    let url = client
        .url(&format!("/api/v1/jobs/{id}/stream"))
        .replacen("http", "ws", 1);
    let (mut ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();

    // Malformed changes name what is wrong, and change nothing.
    for (body, status, field, says) in [
        (
            r#"{"camera": {"position": [0,1,3], "look_at": [0,1,3], "vfov": 40}}"#,
            422,
            "camera",
            "differ",
        ),
        (
            r#"{"camera": {"position": [0,1,3], "look_at": [0,1,0], "fov": 40}}"#,
            422,
            "camera",
            "fov",
        ),
        (r#"{"spp": 4}"#, 422, "spp", "cannot change once"),
        (r#"{"camra": {}}"#, 422, "camra", "did you mean `camera`"),
        (r#"{}"#, 422, "camera", "no `camera`"),
    ] {
        let e = expect_error(patch(&client, &id, body).await, status, says).await;
        assert_eq!(e["error"]["field"], field, "{body}: {e}");
    }
    expect_error(patch(&client, &id, "camera").await, 400, "not JSON").await;

    let asked = Instant::now();
    let r = patch(&client, &id, &json!({ "camera": moved() }).to_string()).await;
    assert_eq!(r.status(), 200);
    let answer: Value = r.json().await.unwrap();
    assert_eq!(answer["camera"]["vfov"], 45.0, "{answer}");

    // Every tile of the new view arrives (the header's `camera` counts the
    // moves), with fewer samples than the old view had.
    let mut new_tiles = std::collections::HashSet::new();
    let mut first_tile = None;
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    while new_tiles.len() < 4 {
        let msg = tokio::time::timeout_at(deadline, ws.next())
            .await
            .expect("the new view's tiles come")
            .unwrap()
            .unwrap();
        if let Message::Binary(bytes) = msg {
            let (header, _) = TileHeader::split(&bytes).unwrap();
            if header.camera == 1 {
                first_tile.get_or_insert(asked.elapsed());
                assert!(Some(header.spp as u64) <= before["spp_done"].as_u64());
                new_tiles.insert((header.x, header.y));
            }
        }
    }
    eprintln!(
        "camera change to the new view's first tile: {:?}",
        first_tile.unwrap()
    );
    let job = client.job(&id).await;
    assert_eq!(job["camera_moves"], 1, "{job}");
    assert_eq!(job["camera"]["position"], json!([0.6, 1.3, 3.0]), "{job}");
    // The convergence curve is of the new view only.
    let old_points = before["convergence"].as_array().unwrap();
    assert!(!old_points.is_empty(), "{before}");
    for point in job["convergence"].as_array().unwrap() {
        assert!(!old_points.contains(point), "{job}");
    }

    // Back to the scene's camera.
    let r = patch(&client, &id, r#"{"camera": null}"#).await;
    assert_eq!(r.status(), 200);
    let back = client.wait_until(&id, |j| j["camera_moves"] == 2).await;
    assert_eq!(back["camera"], before["camera"], "{back}");

    client.cancel(&id).await;
    let e = expect_error(
        patch(&client, &id, &json!({ "camera": moved() }).to_string()).await,
        409,
        "cancelled",
    )
    .await;
    assert!(e["error"]["message"].is_string());
    server.stop().await.unwrap();
}

/// An adaptive job moved after its checks stopped tiles samples the new
/// view from scratch (every tile again, the checks from `min_spp`): it
/// ends as a job submitted with the new camera does.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_moved_adaptive_job_renders_as_one_submitted_with_its_camera() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let server = start(config(data.path())).await;
    let client = Client::new(server.addr);
    let settings = json!({"width": SIZE, "height": SIZE, "spp": 4096, "noise_threshold": 0.005,
        "min_spp": 16, "integrator": "megakernel", "seed": 3});
    let id = client.submit(small_scene(), settings.clone()).await;
    let checked = client
        .wait_until(&id, |j| j["adaptive"]["checks"].as_u64() >= Some(2))
        .await;
    assert_eq!(checked["state"], "running", "{checked}");
    let r = patch(&client, &id, &json!({ "camera": moved() }).to_string()).await;
    assert_eq!(r.status(), 200);
    let moved_done = client.wait_for(&id, "done").await;
    assert_eq!(moved_done["camera_moves"], 1, "{moved_done}");
    let mut fresh_settings = settings.clone();
    fresh_settings["camera"] = moved_done["camera"].clone();
    let fresh = client.submit(small_scene(), fresh_settings).await;
    let fresh_done = client.wait_for(&fresh, "done").await;
    let (a, b) = (&moved_done["adaptive"], &fresh_done["adaptive"]);
    let spent = |s: &Value| s["samples_spent"].as_f64().unwrap();
    // The same samples up to the rebasing's f32 rounding, which may flip
    // one check's decision for a tile at the threshold.
    assert!(
        (spent(a) / spent(b) - 1.0).abs() < 0.1,
        "moved {a}, fresh {b}"
    );
    assert!(
        a["checks"]
            .as_i64()
            .unwrap()
            .abs_diff(b["checks"].as_i64().unwrap())
            <= 1,
        "moved {a}, fresh {b}"
    );
    let (moved_image, fresh_image) = (client.exr(&id).await, client.exr(&fresh).await);
    let sum = |img: &[[f32; 3]]| img.iter().map(|p| (p[0] + p[1] + p[2]) as f64).sum::<f64>();
    let ratio = sum(&moved_image) / sum(&fresh_image);
    assert!((ratio - 1.0).abs() < 0.02, "mean ratio {ratio}");
    // Every pixel was sampled in the new view (a tile stopped in the old
    // one would stay black).
    let dark = |img: &[[f32; 3]]| img.iter().filter(|p| p.iter().all(|&c| c == 0.0)).count();
    assert_eq!(dark(&moved_image), dark(&fresh_image));
    server.stop().await.unwrap();
}

/// A queued job's move applies from its first pass, survives a restart of
/// the server, and the CLI renders the same image from the record's camera.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_recorded_camera_survives_a_restart_and_renders_as_the_cli_does() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let server = Process::start(data.path(), &[]);
    let client = server.client();
    let settings =
        json!({"width": SIZE, "height": SIZE, "spp": 8, "integrator": "megakernel", "seed": 3});
    // The job waits in the queue behind enough long jobs to fill the
    // worker, and is moved while it waits.
    let mut blockers = Vec::new();
    for _ in 0..4 {
        blockers.push(
            client
                .submit(
                    small_scene(),
                    json!({"width": SIZE, "height": SIZE, "spp": 1000000}),
                )
                .await,
        );
    }
    let id = client.submit(small_scene(), settings.clone()).await;
    let r = patch(&client, &id, &json!({ "camera": moved() }).to_string()).await;
    assert_eq!(r.status(), 200);
    // The move applies at the job's first pass: cancel the blockers.
    for b in &blockers {
        client.cancel(b).await;
    }
    let done = client.wait_for(&id, "done").await;
    assert_eq!(done["camera_moves"], 1, "{done}");
    let served = client.exr(&id).await;
    server.kill();

    // After a kill the record still has the camera.
    let again = Process::start(data.path(), &[]);
    let restored = again.client().job(&id).await;
    assert_eq!(restored["camera"], done["camera"], "{restored}");
    again.kill();

    let dir = tempfile::tempdir().unwrap();
    let scene = dir.path().join("scene.json");
    std::fs::write(&scene, small_scene().to_string()).unwrap();
    let out = dir.path().join("cli.exr");
    let status = std::process::Command::new(env!("CARGO_BIN_EXE_caustic"))
        .args(["render"])
        .arg(&scene)
        .args([
            "--width",
            "32",
            "--height",
            "32",
            "--spp",
            "8",
            "--integrator",
            "megakernel",
            "--seed",
            "3",
        ])
        .args(["--camera", &done["camera"].to_string(), "-o"])
        .arg(dir.path().join("cli.png"))
        .arg("--exr")
        .arg(&out)
        .status()
        .unwrap();
    assert!(status.success());
    let cli = image::open(&out).unwrap().to_rgb32f();
    let cli: Vec<[f32; 3]> = cli.pixels().map(|p| p.0).collect();
    // The server rebases the scene to the camera it was laid out for, the
    // CLI to the moved one: the same samples up to f32 rounding, so almost
    // every pixel agrees within 1e-3 and a few flip a sample (a light's
    // edge, a Russian-roulette draw).
    let differing = served
        .iter()
        .zip(&cli)
        .filter(|(a, b)| (0..3).any(|c| (a[c] - b[c]).abs() > 1e-3 * b[c].abs().max(1e-2)))
        .count();
    let sum = |img: &[[f32; 3]]| img.iter().map(|p| (p[0] + p[1] + p[2]) as f64).sum::<f64>();
    let ratio = sum(&served) / sum(&cli);
    eprintln!(
        "{differing} of {} pixels differ; mean ratio {ratio}",
        cli.len()
    );
    assert!(differing * 50 < cli.len(), "{differing} pixels differ");
    assert!((ratio - 1.0).abs() < 5e-3, "mean ratio {ratio}");
}
