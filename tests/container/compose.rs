//! deploy/compose.yaml as written (NATS with JetStream, the front end, two
//! workers on lavapipe): a job over both workers equals one container's
//! render, and a worker killed, NATS killed or a worker cut off from the
//! network mid-job each end with the job done with exactly its samples.
//! Three NATS servers at three replicas keep every stream on all three and
//! render exactly; losing one mid-job is not yet tested (docs/cluster.md).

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

/// The single-container reference render, then the compose deployment with
/// `overlays` up and ready, the default scene the front end submitted at
/// start cancelled (minutes over two lavapipe workers), so that each job of
/// a test is all the workers have to do.
async fn deployment(overlays: &[&str]) -> (Vec<[f32; 3]>, Compose, Client) {
    crate::docker::require_image();
    let single = Container::run(&["-p", "127.0.0.1::8080"], &["serve", "--no-default-scene"]);
    let client = Client::new(single.wait_listening().await);
    let id = client.submit(small_scene(), job_settings()).await;
    client.wait_for(&id, "done").await;
    let reference = client.exr(&id).await;
    drop(single);

    let compose = Compose::up(overlays, 2);
    let front = compose.container("front-end", 1);
    let client = Client::new(front.wait_listening().await);
    let (_, ready) = client.readyz().await;
    assert_eq!(ready["cluster"]["connected"], true, "{ready}");
    let mut listed = client.list().await;
    for _ in 0..100 {
        if !listed.is_empty() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
        listed = client.list().await;
    }
    assert_eq!(
        listed.len(),
        1,
        "not the default scene's job alone: {listed:?}"
    );
    let id = listed[0]["id"].as_str().unwrap();
    assert_eq!(client.cancel(id).await.status(), 200);
    client.wait_for(id, "cancelled").await;
    (reference, compose, client)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_compose_cluster_renders_exactly_through_worker_nats_and_network_faults() {
    let _serial = SERIAL.lock().await;
    let (reference, compose, client) = deployment(&[]).await;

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

/// The compose service of a NATS server of compose.nats-cluster.yaml.
fn nats_service(server: &str) -> &str {
    if server == "nats-1" { "nats" } else { server }
}

/// caustic's streams as a NATS server's monitoring sees them: name, the
/// replica count configured, the server leading it, and how many of the
/// other replicas are current.
async fn streams(compose: &Compose, server: &str) -> Vec<(String, u64, String, usize)> {
    let container = compose.container(nats_service(server), 1);
    let ip = container.inspect("{{range .NetworkSettings.Networks}}{{.IPAddress}}{{end}}");
    let url = format!("http://{ip}:8222/jsz?accounts=true&streams=true&config=true");
    let jsz: Value = reqwest::get(&url).await.unwrap().json().await.unwrap();
    let mut out = Vec::new();
    for account in jsz["account_details"].as_array().into_iter().flatten() {
        for stream in account["stream_detail"].as_array().into_iter().flatten() {
            out.push((
                stream["name"].as_str().unwrap().to_owned(),
                stream["config"]["num_replicas"].as_u64().unwrap_or(1),
                stream["cluster"]["leader"]
                    .as_str()
                    .unwrap_or("")
                    .to_owned(),
                stream["cluster"]["replicas"]
                    .as_array()
                    .into_iter()
                    .flatten()
                    .filter(|r| r["current"] == true)
                    .count(),
            ));
        }
    }
    out
}

/// Waits (a minute at most) until every stream has a leader that sees both
/// other replicas current (only a stream's leader knows its followers'
/// state); the work-unit stream's leader.
async fn caught_up(compose: &Compose) -> String {
    let mut views = Vec::new();
    for _ in 0..120 {
        views.clear();
        for server in ["nats-1", "nats-2", "nats-3"] {
            views.push((server, streams(compose, server).await));
        }
        let led_and_current = |name: &str| {
            views.iter().any(|(server, streams)| {
                streams
                    .iter()
                    .any(|s| s.0 == name && s.2 == *server && s.3 == 2)
            })
        };
        let names = [
            "CAUSTIC_UNITS",
            "CAUSTIC_REPORTS",
            "KV_caustic_jobs",
            "OBJ_caustic_objects",
            "OBJ_caustic_accumulations",
        ];
        if names.iter().all(|n| led_and_current(n)) {
            let (server, _) = views
                .iter()
                .find(|(server, streams)| {
                    streams
                        .iter()
                        .any(|s| s.0 == "CAUSTIC_UNITS" && s.2 == *server)
                })
                .unwrap();
            return server.to_string();
        }
        tokio::time::sleep(Duration::from_millis(500)).await;
    }
    panic!("the NATS cluster did not catch up: {views:?}");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn three_nats_servers_keep_every_stream_on_all_three_and_render_exactly() {
    let _serial = SERIAL.lock().await;
    let (reference, compose, client) = deployment(&["compose.nats-cluster.yaml"]).await;
    let streams = streams(&compose, "nats-1").await;
    println!("caustic's streams (name, replicas, leader, current followers): {streams:?}");
    assert_eq!(streams.len(), 5, "{streams:?}");
    assert!(
        streams.iter().all(|s| s.1 == 3),
        "not every stream has three replicas: {streams:?}"
    );

    // Every stream led and followed on all three servers, then a job.
    caught_up(&compose).await;
    job_through(&client, &reference, "three NATS servers", || {}).await;
}
