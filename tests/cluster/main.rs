//! One render over many processes on NATS JetStream (issue 19), end to end
//! on lavapipe: a front end (`caustic serve --cluster`), `caustic worker`
//! processes and a nats-server per test. The merged image must equal the
//! single-process render of the same seed and spp (docs/cluster.md: within
//! 1e-5 relative, the f32 summation order), whatever fails on the way.

#[allow(dead_code)]
#[path = "../service/support.rs"]
mod support;

mod faults;
mod nats;
mod objects;
mod permissions;
mod replication;

use futures_util::StreamExt;
use nats::{Nats, Worker};
use serde_json::{Value, json};
use std::path::Path;
use std::time::Duration;
pub use support::metric;
use support::{Client, Process, SERIAL, config, small_scene, start};
use tokio_tungstenite::tungstenite::Message;

/// Samples per unit in these tests: many units from small jobs.
pub const UNIT_SPP: &str = "2";

pub fn settings(width: u32, height: u32, spp: u32) -> Value {
    json!({"width": width, "height": height, "spp": spp, "seed": 11,
           "integrator": "megakernel", "checkpoints": [], "stream_interval_ms": 50})
}

/// `caustic serve --cluster` on `data`.
pub fn front_end(nats: &Nats, data: &Path) -> Process {
    Process::start_with(
        data,
        &[
            "--cluster",
            &nats.url(),
            "--ack-wait-s",
            "3",
            "--unit-spp",
            UNIT_SPP,
        ],
        &[],
    )
}

/// The same job rendered by a server without a cluster.
pub async fn reference(settings: &Value) -> Vec<[f32; 3]> {
    let data = tempfile::tempdir().unwrap();
    let server = start(config(data.path())).await;
    let client = Client::new(server.addr);
    let id = client.submit(small_scene(), settings.clone()).await;
    client.wait_for(&id, "done").await;
    let image = client.exr(&id).await;
    server.stop().await.unwrap();
    image
}

/// The largest relative difference between two images (relative to the
/// reference, or to 1e-3 where it is darker), asserted within `tolerance`.
pub fn assert_same_image(image: &[[f32; 3]], reference: &[[f32; 3]], tolerance: f64) -> f64 {
    assert_eq!(image.len(), reference.len());
    let mut worst = 0.0f64;
    for (a, b) in image.iter().zip(reference) {
        for c in 0..3 {
            let (a, b) = (a[c] as f64, b[c] as f64);
            worst = worst.max((a - b).abs() / b.abs().max(1e-3));
        }
    }
    println!("largest relative difference to the single-process render: {worst:.3e}");
    assert!(
        worst <= tolerance,
        "the merged image differs from the single-process render by {worst:.3e} (relative)"
    );
    worst
}

/// Every sample of [0, spp) was rendered `times` times over `ranges`.
pub fn coverage(ranges: &[(u32, u32)], spp: u32) -> Vec<u32> {
    let mut count = vec![0u32; spp as usize];
    for &(a, b) in ranges {
        for s in a..b {
            count[s as usize] += 1;
        }
    }
    count
}

#[derive(Debug, Default)]
struct Watched {
    states: Vec<String>,
    progress: usize,
    tiles: usize,
}

/// Reads a job's WebSocket stream to its end.
async fn watch(addr: &str, id: &str) -> Watched {
    let url = format!("ws://{addr}/api/v1/jobs/{id}/stream");
    let (mut ws, _) = tokio_tungstenite::connect_async(url).await.unwrap();
    let mut seen = Watched::default();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(180);
    while let Ok(Some(message)) = tokio::time::timeout_at(deadline, ws.next()).await {
        match message.unwrap() {
            Message::Binary(bytes) => {
                let n = u32::from_le_bytes(bytes[..4].try_into().unwrap()) as usize;
                let header: Value = serde_json::from_slice(&bytes[4..4 + n]).unwrap();
                assert_eq!(header["job"], id);
                image::load_from_memory(&bytes[4 + n..]).expect("a PNG tile");
                seen.tiles += 1;
            }
            Message::Text(text) => {
                let event: Value = serde_json::from_str(&text).unwrap();
                match event["type"].as_str().unwrap() {
                    "progress" => seen.progress += 1,
                    "state" => seen.states.push(event["state"].as_str().unwrap().into()),
                    _ => {}
                }
            }
            Message::Close(_) => break,
            _ => {}
        }
    }
    seen
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn one_job_over_three_workers_equals_the_single_process_render() {
    let _serial = SERIAL.lock().await;
    let nats = Nats::start();
    let (data, logs) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let front = front_end(&nats, data.path());
    let workers: Vec<Worker> = (0..3)
        .map(|i| Worker::start(&nats, &format!("w{i}"), logs.path()))
        .collect();
    let client = front.client();
    let (_, ready) = client.readyz().await;
    assert_eq!(ready["cluster"]["connected"], true, "{ready}");
    let job_settings = settings(48, 40, 24);
    let id = client.submit(small_scene(), job_settings.clone()).await;
    let viewer = tokio::spawn({
        let (addr, id) = (front.addr.clone(), id.clone());
        async move { watch(&addr, &id).await }
    });
    let job = client.wait_for(&id, "done").await;
    assert_eq!(job["spp_done"], 24, "{job}");
    let image = client.exr(&id).await;
    let seen = viewer.await.unwrap();
    assert_eq!(
        seen.states.last().map(String::as_str),
        Some("done"),
        "{seen:?}"
    );
    assert!(seen.tiles > 0 && seen.progress > 0, "{seen:?}");
    assert!(metric(&client, "caustic_cluster_merges_total").await >= 1.0);
    tokio::time::sleep(Duration::from_millis(500)).await;
    let rendered: Vec<(u32, u32)> = workers.iter().flat_map(Worker::rendered).collect();
    for w in &workers {
        println!("{}: {:?}", w.log.display(), w.rendered());
    }
    // Each sample rendered; more than once only where a late tail was
    // published again (the merge takes one copy: the image check below).
    let count = coverage(&rendered, 24);
    let twice = count.iter().filter(|&&c| c > 1).count() as f64;
    assert!(count.iter().all(|&c| c >= 1), "{rendered:?}");
    let reissued = metric(&client, "caustic_cluster_reissued_total").await;
    assert!(
        twice <= reissued * 2.0,
        "{twice} samples rendered twice, {reissued} units reissued: {rendered:?}"
    );
    drop((front, workers));
    assert_same_image(&image, &reference(&job_settings).await, 1e-5);
}

/// A worker's film stays on its GPU across the job's units: with runs of
/// a fiftieth of a second, reports still come only when the front end asks
/// (the job's last stretch, a viewer) or the queue runs dry, each holding
/// many ranges, and the merged image is the single-process render's.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_keeps_its_film_across_units_and_reports_it_when_asked() {
    let _serial = SERIAL.lock().await;
    let nats = Nats::start();
    let (data, logs) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let front = front_end(&nats, data.path());
    let worker = Worker::start_with_args(&nats, "w", logs.path(), &["--unit-seconds", "0.02"]);
    let client = front.client();
    let job_settings = settings(48, 40, 240);
    let started = std::time::Instant::now();
    let id = client.submit(small_scene(), job_settings.clone()).await;
    let job = client.wait_for(&id, "done").await;
    let seconds = started.elapsed().as_secs_f64();
    assert_eq!(job["spp_done"], 240, "{job}");
    let runs = worker.rendered().len();
    let merges = metric(&client, "caustic_cluster_merges_total").await;
    println!("{runs} runs, {merges} reports merged in {seconds:.1} s");
    // Asked every 2 s at most in a job's last stretch, plus the queue's
    // lulls: far fewer than one report a run.
    assert!(runs >= 20, "{runs} runs: the test needs many");
    assert!(
        merges <= seconds / 2.0 + 4.0 && merges < runs as f64 / 4.0,
        "{merges} reports for {runs} runs in {seconds:.1} s"
    );
    // The samples of each report, from the worker's log (`samples=[a, b) ...`).
    let log = std::fs::read_to_string(&worker.log).unwrap();
    let reported: Vec<u32> = log
        .lines()
        .filter(|l| l.contains("film reported"))
        .map(|l| {
            l.split('[')
                .skip(1)
                .map(|r| {
                    let (a, b) = r.split_once(')').unwrap().0.split_once(", ").unwrap();
                    b.parse::<u32>().unwrap() - a.parse::<u32>().unwrap()
                })
                .sum()
        })
        .collect();
    assert_eq!(reported.iter().sum::<u32>(), 240, "{reported:?}");
    assert!(
        reported.iter().any(|&spp| spp >= 10 * 2),
        "a report held ten units or more: {reported:?}"
    );
    let image = client.exr(&id).await;
    drop((front, worker));
    assert_same_image(&image, &reference(&job_settings).await, 1e-5);
}

/// The fleet simulator: four workers in one process on simulated GPUs
/// take real units and publish real accumulations (one rendered sample,
/// replayed), which the front end checks and merges as any: the job's
/// image is that sample's, and the job lists its four workers.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn simulated_workers_publish_accumulations_the_front_end_merges_as_real_ones() {
    let _serial = SERIAL.lock().await;
    let nats = Nats::start();
    let (data, logs) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let front = front_end(&nats, data.path());
    let fleet = Worker::start_with_args(
        &nats,
        "sim",
        logs.path(),
        &["--simulate", "4", "--simulate-rate", "20000"],
    );
    let client = front.client();
    let job_settings = settings(48, 40, 64);
    let id = client.submit(small_scene(), job_settings.clone()).await;
    let running = client
        .wait_until(&id, |j| {
            j["workers"].as_array().is_some_and(|w| w.len() == 4) || j["state"] == "done"
        })
        .await;
    assert_eq!(
        running["workers"].as_array().map(Vec::len),
        Some(4),
        "{running}"
    );
    let job = client.wait_for(&id, "done").await;
    assert_eq!(job["spp_done"], 64, "{job}");
    assert!(metric(&client, "caustic_cluster_merges_total").await >= 1.0);
    let image = client.exr(&id).await;
    drop((front, fleet));
    let mut one_sample = job_settings.clone();
    one_sample["spp"] = json!(1);
    assert_same_image(&image, &reference(&one_sample).await, 1e-5);
}
