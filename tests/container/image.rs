//! The image as `docker run` starts it: healthy, on its own Mesa, as its
//! non-root user, rendering the default scene and an upload without compiling
//! a shader, keeping its jobs across a restart on the same volume.

use crate::docker::{Container, Volume};
use crate::support::{Client, SERIAL, repo, small_scene};
use serde_json::{Value, json};
use std::time::Duration;

/// Published on a free loopback port, health checked every second (the
/// image's HEALTHCHECK command, at a test's pace).
const SERVE: &[&str] = &["-p", "127.0.0.1::8080", "--health-interval", "1s"];

/// Bytes in Mesa's shader cache under `cache` (its database grows by each
/// pipeline compiled; a cache hit only reads it).
fn cache_bytes(container: &Container, cache: &str) -> u64 {
    let sizes = container.exec(&["find", cache, "-type", "f", "-printf", "%s\\n"]);
    sizes.lines().map(|l| l.parse::<u64>().unwrap()).sum()
}

/// The same, in the image as built.
fn image_cache_bytes(cache: &str) -> u64 {
    let image = crate::docker::image();
    let sizes = crate::docker::docker(&[
        "run",
        "--rm",
        "--entrypoint",
        "find",
        &image,
        cache,
        "-type",
        "f",
        "-printf",
        "%s\\n",
    ]);
    sizes.lines().map(|l| l.parse::<u64>().unwrap()).sum()
}

/// The one job a fresh container submits (the embedded default scene, 256
/// spp at 512x512: minutes on lavapipe), followed to its checkpoint at 4 spp,
/// by which the integrator trial, the chosen kernel and the denoiser have
/// all run; its id and the render time it reported there.
async fn default_job_to_4_spp(client: &Client) -> (String, Duration) {
    let jobs = client.list().await;
    assert_eq!(jobs.len(), 1, "{jobs:?}");
    let id = jobs[0]["id"].as_str().unwrap().to_owned();
    let job = client
        .wait_until(&id, |j| j["denoised_spp"].as_u64().is_some_and(|s| s >= 4))
        .await;
    let at_4 = job["convergence"]
        .as_array()
        .unwrap()
        .iter()
        .find(|c| c["spp"] == 4)
        .unwrap_or_else(|| panic!("no convergence point at 4 spp: {job}"));
    (
        id,
        Duration::from_millis(at_4["elapsed_ms"].as_u64().unwrap()),
    )
}

async fn png(client: &Client, id: &str) -> image::DynamicImage {
    let r = client
        .http
        .get(client.url(&format!("/api/v1/jobs/{id}/image.png")))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    image::load_from_memory(&r.bytes().await.unwrap()).expect("a PNG")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_image_serves_healthy_as_its_user_on_its_mesa_without_build_tools() {
    let _serial = SERIAL.lock().await;
    crate::docker::require_image();
    let server = Container::run(SERVE, &[]);
    server.wait_healthy(Duration::from_secs(120));
    let client = Client::new(server.wait_listening().await);

    let uid = server.exec(&["id", "-u"]);
    assert_ne!(uid, "0", "the server runs as root");
    let status = server.exec(&["cat", "/proc/1/status"]);
    let process_uid = status.lines().find(|l| l.starts_with("Uid:")).unwrap();
    assert!(
        process_uid.split_whitespace().skip(1).all(|id| id == uid),
        "the server process is not the image's user {uid}: {process_uid}"
    );
    let tools = server.exec(&[
        "sh",
        "-c",
        "for t in cc gcc c++ cargo rustc make; do command -v $t || true; done",
    ]);
    assert!(
        tools.is_empty(),
        "the runtime image carries build tools: {tools}"
    );

    let (_, ready) = client.readyz().await;
    assert!(
        ready["adapter"].as_str().unwrap().contains("llvmpipe"),
        "{ready}"
    );
    let logs = server.logs();
    assert!(logs.contains("Mesa 25."), "not the image's Mesa 25: {logs}");

    let (id, _) = default_job_to_4_spp(&client).await;
    let image = png(&client, &id).await;
    assert_eq!((image.width(), image.height()), (512, 512));
    assert_eq!(client.cancel(&id).await.status(), 200);

    // A glTF upload (multipart), as a browser sends it.
    let glb = std::fs::read(repo("tests/data/gltf/BoxTextured/BoxTextured.glb")).unwrap();
    let form = reqwest::multipart::Form::new()
        .part(
            "scene",
            reqwest::multipart::Part::bytes(glb).file_name("BoxTextured.glb"),
        )
        .text("settings", r#"{"width": 48, "height": 32, "spp": 8}"#);
    let r = client.post_multipart(form).await;
    assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
    let id = r.json::<Value>().await.unwrap()["id"]
        .as_str()
        .unwrap()
        .to_owned();
    client.wait_for(&id, "done").await;
    let image = png(&client, &id).await.to_rgb8();
    assert_eq!((image.width(), image.height()), (48, 32));
    let lit = image
        .pixels()
        .filter(|p| p.0.iter().any(|&c| c > 16))
        .count();
    assert!(
        lit > 48 * 32 / 4,
        "the upload rendered almost black: {lit} lit pixels"
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_image_ships_the_default_scenes_kernels_compiled() {
    let _serial = SERIAL.lock().await;
    crate::docker::require_image();
    let cache = "/var/lib/caustic/data/mesa-shader-cache";

    // A new volume starts with the image's cache: the first job compiles nothing.
    let warm = Container::run(SERVE, &[]);
    let client = Client::new(warm.wait_listening().await);
    let (_, warm_time) = default_job_to_4_spp(&client).await;
    let (shipped, after) = (image_cache_bytes(cache), cache_bytes(&warm, cache));
    assert!(shipped > 0, "the image has no shader cache in {cache}");
    assert_eq!(
        after, shipped,
        "the default scene compiled shaders: the cache grew"
    );
    drop(warm);

    // An empty cache: the same job pays for compiling, and fills it.
    let cold = Container::run(
        &[SERVE, &["-e", "MESA_SHADER_CACHE_DIR=/tmp/cold-cache"]].concat(),
        &[],
    );
    let client = Client::new(cold.wait_listening().await);
    let (_, cold_time) = default_job_to_4_spp(&client).await;
    let written = cache_bytes(&cold, "/tmp/cold-cache");
    assert!(
        written > 0,
        "a cold cache was not written: is the cache used at all?"
    );
    println!(
        "the default scene's first 4 spp (512x512, from the job's start): warm cache {:.1} s, cold {:.1} s",
        warm_time.as_secs_f64(),
        cold_time.as_secs_f64()
    );
}

/// A job long enough to be caught mid-render, with early checkpoints.
fn long_settings() -> Value {
    json!({"width": 32, "height": 32, "spp": 1200, "seed": 5, "checkpoints": [2, 8]})
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn docker_stop_drains_and_a_new_container_on_the_volume_finishes_the_jobs() {
    let _serial = SERIAL.lock().await;
    crate::docker::require_image();
    let volume = Volume::new();
    let data = volume.as_data();
    let options = [SERVE, &["-v", &data]].concat();
    let command = ["serve", "--no-default-scene"];

    let first = Container::run(&options, &command);
    let client = Client::new(first.wait_listening().await);
    let finished = client
        .submit(small_scene(), json!({"width": 16, "height": 16, "spp": 4}))
        .await;
    client.wait_for(&finished, "done").await;
    let finished_image = client.exr(&finished).await;
    let running = client.submit(small_scene(), long_settings()).await;
    let queued = client
        .submit(small_scene(), json!({"width": 16, "height": 16, "spp": 8}))
        .await;
    client
        .wait_until(&running, |j| j["spp_done"].as_u64().unwrap() >= 8)
        .await;

    let exit = first.stop(Duration::from_secs(60));
    assert_eq!(
        exit,
        0,
        "docker stop did not drain cleanly: {}",
        first.logs()
    );
    drop(first);

    let second = Container::run(&options, &command);
    let client = Client::new(second.wait_listening().await);
    assert_eq!(client.list().await.len(), 3);
    assert_eq!(
        client.exr(&finished).await,
        finished_image,
        "the finished image changed"
    );
    assert_eq!(client.wait_for(&queued, "done").await["spp_done"], 8);
    assert_eq!(client.wait_for(&running, "done").await["spp_done"], 1200);
}
