//! deploy/compose.yaml as written (NATS with JetStream, the front end, two
//! workers on lavapipe): a job over both workers equals one container's
//! render, and a worker killed, NATS killed or a worker cut off from the
//! network mid-job each end with the job done with exactly its samples.

use crate::docker::{Compose, Container, docker};
use crate::support::{Client, SERIAL, small_scene};
use serde_json::{Value, json};
use std::time::Duration;

fn job_settings() -> Value {
    json!({"width": 64, "height": 64, "spp": 480, "seed": 11,
           "integrator": "megakernel", "checkpoints": []})
}

/// The largest relative difference (to the reference, or to 1e-3 where it
/// is darker), asserted within docs/cluster.md's 1e-5.
fn assert_same_image(image: &[[f32; 3]], reference: &[[f32; 3]], what: &str) {
    assert_eq!(image.len(), reference.len());
    let worst = image
        .iter()
        .zip(reference)
        .flat_map(|(a, b)| (0..3).map(move |c| ((a[c] - b[c]).abs() / b[c].abs().max(1e-3)) as f64))
        .fold(0.0, f64::max);
    println!("{what}: largest relative difference to one container's render {worst:.2e}");
    assert!(
        worst <= 1e-5,
        "{what}: the merged image differs by {worst:.3e} (relative)"
    );
}

/// Samples each worker container logged as rendered for `job`.
fn rendered_by(compose: &Compose, worker: usize, job: &str) -> u32 {
    let logs = compose.container("worker", worker).logs();
    logs.lines()
        .filter(|l| l.contains("units rendered") && l.contains(job))
        .map(|l| {
            let field = |name: &str| -> u32 {
                let at = l.find(&format!(" {name}=")).unwrap() + name.len() + 2;
                l[at..].split(' ').next().unwrap().parse().unwrap()
            };
            field("s1") - field("s0")
        })
        .sum()
}

/// Submits the job, lets `fault` strike once it is under way, waits for the
/// end: done with exactly its samples, the image the reference's.
async fn job_through(
    client: &Client,
    reference: &[[f32; 3]],
    what: &str,
    fault: impl FnOnce(),
) -> String {
    let settings = job_settings();
    let id = client.submit(small_scene(), settings.clone()).await;
    let under_way = client
        .wait_until(&id, |j| j["spp_done"].as_u64().unwrap() > 0)
        .await;
    assert!(
        under_way["spp_done"].as_u64() < settings["spp"].as_u64(),
        "{what}: the job ended before the fault: {under_way}"
    );
    fault();
    let done = client.wait_for(&id, "done").await;
    assert_eq!(done["spp_done"], settings["spp"], "{what}: {done}");
    assert_same_image(&client.exr(&id).await, reference, what);
    id
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_compose_cluster_renders_exactly_through_worker_nats_and_network_faults() {
    let _serial = SERIAL.lock().await;
    crate::docker::require_image();

    // The reference: the same job in one container without a cluster, on the
    // same Mesa.
    let single = Container::run(&["-p", "127.0.0.1::8080"], &["serve", "--no-default-scene"]);
    let client = Client::new(single.wait_listening().await);
    let id = client.submit(small_scene(), job_settings()).await;
    client.wait_for(&id, "done").await;
    let reference = client.exr(&id).await;
    drop(single);

    let compose = Compose::up(2);
    let front = Container::named(&format!("{}_front-end_1", compose.project));
    let client = Client::new(front.wait_listening().await);
    let ready: Value = client
        .http
        .get(client.url("/readyz"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(ready["cluster"]["connected"], true, "{ready}");
    // The front end submitted the default scene at start (minutes over two
    // lavapipe workers): cancelled, its units purged, so each job below is
    // all the workers have to do.
    for job in client.list().await {
        let r = client.cancel(job["id"].as_str().unwrap()).await;
        assert_eq!(r.status(), 200, "{job}");
    }

    let id = job_through(&client, &reference, "two workers", || {}).await;
    let shares = [rendered_by(&compose, 1, &id), rendered_by(&compose, 2, &id)];
    println!("samples rendered by each worker: {shares:?}");
    assert!(
        shares.iter().all(|&s| s > 0),
        "a worker rendered nothing: {shares:?}"
    );

    let worker = compose.container("worker", 1);
    job_through(&client, &reference, "a worker killed", || worker.kill()).await;
    worker.start();

    let nats = compose.container("nats", 1);
    job_through(&client, &reference, "NATS killed and started", || {
        nats.kill();
        std::thread::sleep(Duration::from_secs(2));
        nats.start();
    })
    .await;

    let network = compose.network();
    let worker = compose.container("worker", 2);
    job_through(&client, &reference, "a worker cut off", || {
        docker(&["network", "disconnect", &network, &worker.name]);
        std::thread::sleep(Duration::from_secs(5));
        docker(&["network", "connect", &network, &worker.name]);
    })
    .await;
}
