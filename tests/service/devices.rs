//! Every GPU of a host (issue 25): `serve --adapters` spreads each job's
//! samples over a device pool. Two devices on the one lavapipe adapter
//! exercise the units, the merge and a lost device's hand-over.

use crate::support::{Process, SERIAL, config, max_relative_difference, small_scene, start};
use serde_json::{Value, json};

const SIZE: u32 = 32;

fn settings() -> Value {
    settings_of(64)
}

fn settings_of(spp: u32) -> Value {
    json!({"width": SIZE, "height": SIZE, "spp": spp, "integrator": "megakernel", "seed": 3})
}

async fn ready(addr: &str) -> Value {
    reqwest::get(format!("http://{addr}/readyz"))
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

/// The image of one device (the usual path), for comparison.
async fn one_device_image() -> Vec<[f32; 3]> {
    one_device_image_of(64).await
}

async fn one_device_image_of(spp: u32) -> Vec<[f32; 3]> {
    let data = tempfile::tempdir().unwrap();
    let server = start(caustic::server::ServeConfig {
        adapter: caustic::render::AdapterChoice::Cpu,
        ..config(data.path())
    })
    .await;
    let client = crate::support::Client::new(server.addr);
    let id = client.submit(small_scene(), settings_of(spp)).await;
    client.wait_for(&id, "done").await;
    let image = client.exr(&id).await;
    server.stop().await.unwrap();
    image
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_devices_render_the_image_one_device_does() {
    let _serial = SERIAL.lock().await;
    let expected = one_device_image().await;
    let data = tempfile::tempdir().unwrap();
    let server = Process::start_with(data.path(), &["--adapters", "cpu,cpu"], &[]);
    let client = server.client();
    let mut status = ready(&server.addr).await;
    for _ in 0..600 {
        if status["ready"] == true {
            break;
        }
        tokio::time::sleep(std::time::Duration::from_millis(100)).await;
        status = ready(&server.addr).await;
    }
    assert_eq!(status["adapters"].as_array().unwrap().len(), 2, "{status}");

    let id = client.submit(small_scene(), settings()).await;
    let done = client.wait_for(&id, "done").await;
    assert_eq!(done["spp_done"], 64, "{done}");
    let image = client.exr(&id).await;
    // The same samples, summed per unit (f32) and then across units (f64).
    let diff = max_relative_difference(&image, &expected);
    assert!(diff < 1e-4, "the pool's image differs by {diff}");

    // Both devices rendered, and together exactly the job's samples.
    let status = ready(&server.addr).await;
    let devices = status["adapters"].as_array().unwrap();
    for d in devices {
        assert!(d["units"].as_u64() > Some(0), "{status}");
        assert_eq!(d["lost"], false, "{status}");
    }
    let samples: u64 = devices.iter().map(|d| d["samples"].as_u64().unwrap()).sum();
    assert_eq!(samples, 64 * (SIZE * SIZE) as u64, "{status}");
    // Each device kept its film across its units: nobody watched, so the
    // films were read only at the segments' ends (the checkpoints 1, 4, 16
    // and 64), not once a unit.
    for d in devices {
        let films = d["films_read"].as_u64().unwrap();
        assert!(films <= 4, "{status}");
    }
    let films: u64 = devices
        .iter()
        .map(|d| d["films_read"].as_u64().unwrap())
        .sum();
    assert!(films >= 1, "{status}");
    let metrics = reqwest::get(format!("http://{}/metrics", server.addr))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    for index in ["0", "1"] {
        assert!(
            metrics.contains(&format!(
                "caustic_adapter_samples_per_second{{index=\"{index}\""
            )),
            "{metrics}"
        );
    }

    // Several jobs at once share the devices and all finish.
    let ids: Vec<String> =
        futures_util::future::join_all((0..3).map(|_| client.submit(small_scene(), settings())))
            .await;
    for id in &ids {
        let done = client.wait_for(id, "done").await;
        assert_eq!(done["spp_done"], 64, "{done}");
        let diff = max_relative_difference(&client.exr(id).await, &expected);
        assert!(diff < 1e-4, "job {id} differs by {diff}");
    }

    // A camera change moves a spread job to the first device, where its
    // new view renders.
    let long = client
        .submit(
            small_scene(),
            json!({"width": SIZE, "height": SIZE, "spp": 1000000}),
        )
        .await;
    let r = client
        .http
        .patch(client.url(&format!("/api/v1/jobs/{long}")))
        .header("content-type", "application/json")
        .body(r#"{"camera": null}"#)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let moved = client
        .wait_until(&long, |j| {
            j["camera_moves"] == 1 && j["spp_done"].as_u64() > Some(0)
        })
        .await;
    assert_eq!(moved["state"], "running", "{moved}");
    server.kill();
}

/// A device whose wgpu device is destroyed mid-job (CAUSTIC_FAIL_DEVICE)
/// hands its unit back; the other finishes the job with every sample.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_lost_device_hands_its_units_to_the_others() {
    let _serial = SERIAL.lock().await;
    let expected = one_device_image().await;
    let data = tempfile::tempdir().unwrap();
    let server = Process::start_with(
        data.path(),
        &["--adapters", "cpu,cpu"],
        &[("CAUSTIC_FAIL_DEVICE", "1:1")],
    );
    let client = server.client();
    let id = client.submit(small_scene(), settings()).await;
    let done = client.wait_for(&id, "done").await;
    assert_eq!(done["spp_done"], 64, "{done}");
    let diff = max_relative_difference(&client.exr(&id).await, &expected);
    assert!(diff < 1e-4, "the image differs by {diff}");
    let status = ready(&server.addr).await;
    let devices = status["adapters"].as_array().unwrap();
    assert_eq!(devices[1]["lost"], true, "{status}");
    assert_eq!(devices[1]["units"], 1, "{status}");
    assert_eq!(devices[0]["lost"], false, "{status}");
    assert_eq!(status["ready"], true, "one device still renders: {status}");
    // Later jobs render on the device left.
    let next = client.submit(small_scene(), settings()).await;
    assert_eq!(client.wait_for(&next, "done").await["spp_done"], 64);
    server.kill();
}

/// `kill -9` during a spread job: the restarted pool goes on from the
/// job's checkpoint (samples [0, n) merged in order) and ends with the
/// image of an uninterrupted render.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_spread_job_survives_kill_9_and_resumes_from_its_checkpoint() {
    let _serial = SERIAL.lock().await;
    let expected = one_device_image_of(1024).await;
    let data = tempfile::tempdir().unwrap();
    let args = ["--adapters", "cpu,cpu"];
    let server = Process::start_with(data.path(), &args, &[]);
    let client = server.client();
    let id = client.submit(small_scene(), settings_of(1024)).await;
    let checkpoint = data.path().join("jobs").join(&id).join("checkpoint.bin");
    let deadline = std::time::Instant::now() + std::time::Duration::from_secs(120);
    while !checkpoint.exists() {
        assert!(
            std::time::Instant::now() < deadline,
            "no checkpoint was written"
        );
        tokio::time::sleep(std::time::Duration::from_millis(20)).await;
    }
    let before = client.job(&id).await;
    server.kill();
    assert_ne!(
        before["state"], "done",
        "the job ended before the kill: {before}"
    );

    let again = Process::start_with(data.path(), &args, &[]);
    let client = again.client();
    let done = client.wait_for(&id, "done").await;
    assert_eq!(done["spp_done"], 1024, "{done}");
    let diff = max_relative_difference(&client.exr(&id).await, &expected);
    assert!(diff < 1e-4, "the resumed image differs by {diff}");
    again.kill();
}
