//! Three NATS servers of one JetStream cluster with caustic's streams at
//! three replicas (docs/cluster.md, "Replication"): the server leading the
//! work units killed, or cut off for a while, mid-job; the job still ends
//! with exactly its samples and the single-process image.

use super::nats::{Nats, Worker};
use super::support::{Process, SERIAL, small_scene};
use super::{assert_same_image, reference, settings};
use std::time::Duration;

/// The servers' URLs as `--cluster` takes them.
fn urls(servers: &[Nats]) -> String {
    servers.iter().map(Nats::url).collect::<Vec<_>>().join(",")
}

/// The server leading `stream`, asked of `server` (after an election: the
/// name may take a moment to settle).
async fn leader(server: &Nats, stream: &str) -> String {
    let js = server.jetstream().await;
    for _ in 0..200 {
        if let Ok(mut s) = js.get_stream(stream).await
            && let Ok(info) = s.info().await
            && let Some(leader) = info.cluster.as_ref().and_then(|c| c.leader.clone())
        {
            return leader;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("{stream} has no leader");
}

/// A fault done to the cluster's servers mid-job, given the servers and
/// the one leading `CAUSTIC_UNITS`.
type Fault = fn(&mut [Nats], usize);

/// Renders a job on three servers (replicas 3, a front end, two workers),
/// does `fault` once the job is under way, and checks that the job ends
/// with exactly its samples and the single-process image; prints every
/// server's and worker's log when it does not end.
async fn job_through(fault: Fault, what: &str) {
    let _serial = SERIAL.lock().await;
    let mut servers = Nats::start_cluster(3);
    let urls = urls(&servers);
    servers[0].wait_for_jetstream().await;
    let (data, logs) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let replicas = [("CAUSTIC_CLUSTER_REPLICAS", "3")];
    let front = Process::start_with(
        data.path(),
        &["--cluster", &urls, "--ack-wait-s", "3", "--unit-spp", "2"],
        &replicas,
    );
    let workers: Vec<Worker> = (0..2)
        .map(|i| {
            Worker::start_on(
                &urls,
                &format!("w{i}"),
                logs.path(),
                &["--cluster-replicas", "3"],
            )
        })
        .collect();
    let client = front.client();
    let job_settings = settings(64, 64, 96);
    let id = client.submit(small_scene(), job_settings.clone()).await;
    client
        .wait_until(&id, |j| j["spp_done"].as_u64().unwrap_or(0) >= 4)
        .await;
    let leader = leader(&servers[0], "CAUSTIC_UNITS").await;
    let index: usize = leader.trim_start_matches('n').parse().unwrap();
    fault(&mut servers, index);
    println!("{what} ({leader} led the units)");
    let mut job = client.job(&id).await;
    for _ in 0..1800 {
        if job["state"] == "done" || job["state"] == "failed" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
        job = client.job(&id).await;
    }
    if job["state"] != "done" {
        // What the servers and workers said, to see where it stuck.
        for (i, server) in servers.iter().enumerate() {
            let log = std::fs::read_to_string(server.log()).unwrap_or_default();
            println!("--- n{i}'s log\n{log}");
        }
        for worker in &workers {
            let log = std::fs::read_to_string(&worker.log).unwrap_or_default();
            println!("--- {}\n{log}", worker.log.display());
        }
        panic!("the job did not end after {what}: {job}");
    }
    assert_eq!(job["spp_done"], 96, "{job}");
    let image = client.exr(&id).await;
    drop((front, workers));
    assert_same_image(&image, &reference(&job_settings).await, 1e-5);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_units_leader_killed_mid_job_loses_nothing() {
    job_through(
        |servers, leader| servers[leader].kill(),
        "the units' leader killed",
    )
    .await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_server_cut_off_mid_job_loses_nothing() {
    // The units' leader answers nothing for 10 s (longer than an election
    // and than the clients' pings), then comes back behind the others.
    job_through(
        |servers, leader| {
            servers[leader].freeze();
            std::thread::sleep(Duration::from_secs(10));
            servers[leader].thaw();
        },
        "the units' leader cut off for 10 s",
    )
    .await;
}
