//! Each fault of issue 19 as a test: a worker killed mid-unit, the front
//! end and nats-server restarted mid-job, a cancel, and messages that are
//! not what they claim to be.

use super::nats::{Nats, Worker};
use super::support::{SERIAL, small_scene};
use super::{assert_same_image, coverage, front_end, metric, reference, settings};
use caustic::cluster::accumulation::Accumulation;
use caustic::cluster::unit::RangeSet;
use caustic::film::FilmSnapshot;
use serde_json::{Value, json};
use std::time::Duration;

async fn record(nats: &Nats, job: &str) -> Option<Value> {
    let kv = nats
        .jetstream()
        .await
        .get_key_value("caustic_jobs")
        .await
        .ok()?;
    let bytes = kv.get(job).await.unwrap()?;
    Some(serde_json::from_slice(&bytes).unwrap())
}

async fn units_waiting(nats: &Nats) -> u64 {
    let js = nats.jetstream().await;
    let mut stream = js.get_stream("CAUSTIC_UNITS").await.unwrap();
    stream.info().await.unwrap().state.messages
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_killed_mid_unit_is_redelivered_and_nothing_counts_twice() {
    let _serial = SERIAL.lock().await;
    let nats = Nats::start();
    let (data, logs) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let front = front_end(&nats, data.path());
    let client = front.client();
    let first = Worker::start(&nats, "doomed", logs.path());
    // Long enough that the redelivery (after 3 s) comes before the job's tail.
    let job_settings = settings(64, 64, 160);
    let id = client.submit(small_scene(), job_settings.clone()).await;
    client
        .wait_until(&id, |j| j["spp_done"].as_u64().unwrap_or(0) >= 2)
        .await;
    // Stopped while it renders, so it holds units when it dies.
    first.stall_mid_run();
    first.kill();
    let second = Worker::start(&nats, "second", logs.path());
    let job = client.wait_for(&id, "done").await;
    assert_eq!(job["spp_done"], 160, "{job}");
    assert!(
        metric(&client, "caustic_cluster_redeliveries_total").await > 0.0,
        "the killed worker held units, delivered again to the second"
    );
    let image = client.exr(&id).await;
    drop((front, second));
    assert_same_image(&image, &reference(&job_settings).await, 1e-5);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_front_end_restarted_mid_job_resumes_from_the_bucket() {
    let _serial = SERIAL.lock().await;
    let nats = Nats::start();
    let (data, logs) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let front = front_end(&nats, data.path());
    let worker = Worker::start(&nats, "w", logs.path());
    let job_settings = settings(64, 64, 64);
    let id = front
        .client()
        .submit(small_scene(), job_settings.clone())
        .await;
    // Until a checkpoint holds some samples, then kill -9.
    let mut committed = Vec::new();
    for _ in 0..1200 {
        if let Some(r) = record(&nats, &id).await {
            committed = serde_json::from_value::<Vec<(u32, u32)>>(r["checkpoint"].clone()).unwrap();
            if !committed.is_empty() {
                break;
            }
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    front.kill();
    let committed = match record(&nats, &id).await {
        Some(r) => serde_json::from_value::<Vec<(u32, u32)>>(r["checkpoint"].clone()).unwrap(),
        None => committed,
    };
    assert!(
        !committed.is_empty(),
        "a checkpoint was committed before the kill"
    );
    let front = front_end(&nats, data.path());
    let client = front.client();
    let job = client.wait_for(&id, "done").await;
    assert_eq!(job["spp_done"], 64, "{job}");
    let image = client.exr(&id).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    let rendered = worker.rendered();
    let count = coverage(&rendered, 64);
    for &(a, b) in &committed {
        for s in a..b {
            assert_eq!(
                count[s as usize], 1,
                "sample {s} was committed before the restart and rendered again: {rendered:?}"
            );
        }
    }
    drop((front, worker));
    assert_same_image(&image, &reference(&job_settings).await, 1e-5);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_nats_server_restarted_mid_job_loses_nothing() {
    let _serial = SERIAL.lock().await;
    let mut nats = Nats::start();
    let (data, logs) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let front = front_end(&nats, data.path());
    let worker = Worker::start(&nats, "w", logs.path());
    let client = front.client();
    let job_settings = settings(64, 64, 48);
    let id = client.submit(small_scene(), job_settings.clone()).await;
    client
        .wait_until(&id, |j| j["spp_done"].as_u64().unwrap_or(0) >= 4)
        .await;
    nats.restart();
    let job = client.wait_for(&id, "done").await;
    assert_eq!(job["spp_done"], 48, "{job}");
    // Once the result is on disk the cluster keeps nothing of the job but its scene.
    let mut gone = false;
    for _ in 0..100 {
        if record(&nats, &id).await.is_none() {
            gone = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(gone, "the finished job's record was deleted");
    let image = client.exr(&id).await;
    drop((front, worker));
    assert_same_image(&image, &reference(&job_settings).await, 1e-5);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_cancel_reaches_the_workers() {
    let _serial = SERIAL.lock().await;
    let nats = Nats::start();
    let (data, logs) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let front = front_end(&nats, data.path());
    let worker = Worker::start(&nats, "w", logs.path());
    let client = front.client();
    let id = client.submit(small_scene(), settings(64, 64, 2000)).await;
    client
        .wait_until(&id, |j| j["spp_done"].as_u64().unwrap_or(0) >= 2)
        .await;
    let r = client.cancel(&id).await;
    assert!(r.status().is_success(), "{}", r.status());
    client.wait_for(&id, "cancelled").await;
    // A unit already being rendered may finish; then nothing more.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let after_cancel = worker.rendered().len();
    assert_eq!(record(&nats, &id).await.unwrap()["state"], "cancelled");
    assert_eq!(units_waiting(&nats).await, 0, "the job's units were purged");
    tokio::time::sleep(Duration::from_secs(3)).await;
    assert_eq!(
        worker.rendered().len(),
        after_cancel,
        "the worker renders no unit of the cancelled job"
    );
    let rendered: u32 = worker.rendered().iter().map(|(a, b)| b - a).sum();
    assert!(rendered < 2000, "rendered {rendered} of 2000 samples");
}

/// A report for the job's samples `samples` pointing at `bytes`, stored
/// under the range's own name as a worker would.
async fn inject_report(nats: &Nats, job: &str, samples: (u32, u32), bytes: Option<Vec<u8>>) {
    let object = format!("acc/{job}/forger/{}-{}", samples.0, samples.1);
    inject_report_naming(nats, job, samples, &object, bytes).await;
}

/// A report for the job's samples `samples` naming `object` (holding
/// `bytes` when given).
async fn inject_report_naming(
    nats: &Nats,
    job: &str,
    samples: (u32, u32),
    object: &str,
    bytes: Option<Vec<u8>>,
) {
    let js = nats.jetstream().await;
    if let Some(bytes) = bytes {
        // Where the front end reads it: accumulations have a bucket of
        // their own.
        let bucket = if object.starts_with("acc/") {
            "caustic_accumulations"
        } else {
            "caustic_objects"
        };
        let store = js.get_object_store(bucket).await.unwrap();
        store.put(object, &mut bytes.as_slice()).await.unwrap();
    }
    let report = json!({"job": job, "worker": "forger", "samples": samples, "object": object,
        "error": null, "seconds": 0.1, "samples_per_second": 1.0, "redelivered": 0});
    js.publish(
        format!("caustic.reports.{job}"),
        serde_json::to_vec(&report).unwrap().into(),
    )
    .await
    .unwrap()
    .await
    .unwrap();
}

fn film(width: u32, height: u32, samples: (u32, u32)) -> Accumulation {
    let n = (width * height) as usize;
    let s = [0.5, 0.5, 0.5, (samples.1 - samples.0) as f32];
    Accumulation {
        ranges: RangeSet::of(samples),
        film: FilmSnapshot {
            width,
            height,
            sum: vec![s; n],
            sum_sq: vec![s; n],
            aov: vec![s; 2 * n],
        },
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn messages_that_are_not_what_they_claim_never_reach_the_image() {
    let _serial = SERIAL.lock().await;
    let nats = Nats::start();
    let (data, logs) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    let front = front_end(&nats, data.path());
    let worker = Worker::start(&nats, "w", logs.path());
    let client = front.client();
    let js = nats.jetstream().await;
    // Not units, and a unit of no job: dropped by the worker.
    for (subject, payload) in [
        ("caustic.units.zzz", b"not json".to_vec()),
        (
            "caustic.units.zzz",
            br#"{"job":"zzz","digest":"d","settings":{},"samples":[3,1]}"#.to_vec(),
        ),
        (
            "caustic.units.nojob",
            br#"{"job":"nojob","digest":"d","settings":{},"samples":[0,1]}"#.to_vec(),
        ),
        ("caustic.reports.zzz", b"\x00\x01 not a report".to_vec()),
    ] {
        js.publish(subject, payload.into())
            .await
            .unwrap()
            .await
            .unwrap();
    }
    let job_settings = settings(64, 64, 96);
    let id = client.submit(small_scene(), job_settings.clone()).await;
    client.wait_for(&id, "running").await;
    // Forged accumulations: garbage, truncated, the wrong size, missing.
    let good = film(64, 64, (2, 4)).encode();
    inject_report(&nats, &id, (0, 2), Some(b"garbage".to_vec())).await;
    inject_report(&nats, &id, (2, 4), Some(good[..good.len() / 2].to_vec())).await;
    inject_report(&nats, &id, (4, 6), Some(film(32, 64, (4, 6)).encode())).await;
    inject_report(&nats, &id, (6, 8), None).await;
    // Reports naming objects that are not their range's accumulation: the
    // job's scene bundle, another range's name. Dropped untouched.
    let digest = record(&nats, &id).await.unwrap()["digest"]
        .as_str()
        .unwrap()
        .to_owned();
    let scene = format!("scene/{digest}");
    inject_report_naming(&nats, &id, (10, 12), &scene, None).await;
    inject_report_naming(&nats, &id, (12, 14), &format!("acc/{id}/forger/0-96"), None).await;
    // A duplicate unit: recognised by the worker holding its samples, or
    // rendered and merged once (the image check below).
    let unit = json!({"job": id, "digest": record(&nats, &id).await.unwrap()["digest"],
        "settings": job_settings, "samples": [8, 10]});
    let publish = async_nats::jetstream::message::PublishMessage::build()
        .payload(serde_json::to_vec(&unit).unwrap().into())
        .message_id("a-second-copy");
    js.send_publish(format!("caustic.units.{id}"), publish)
        .await
        .unwrap()
        .await
        .unwrap();
    let job = client.wait_for(&id, "done").await;
    assert_eq!(job["spp_done"], 96, "{job}");
    // The garbage, the truncated and the wrong-sized film are refused as
    // they arrive; the missing one only at its third delivery (a second
    // apart), which this short job may outlast: its samples render anyway.
    assert!(metric(&client, "caustic_cluster_refused_total").await >= 3.0);
    assert_eq!(
        metric(&client, "caustic_cluster_mismatched_total").await,
        2.0
    );
    let store = js.get_object_store("caustic_objects").await.unwrap();
    assert!(
        store.info(scene.as_str()).await.is_ok(),
        "the scene bundle a forged report named is still stored"
    );
    let image = client.exr(&id).await;
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert_eq!(units_waiting(&nats).await, 0, "every bad unit was dropped");

    // Units naming another scene or other settings than the job's record
    // (a peer on the account): dropped by the worker; the job renders on.
    let long = client.submit(small_scene(), settings(64, 64, 4000)).await;
    client.wait_for(&long, "running").await;
    let digest = record(&nats, &long).await.unwrap()["digest"].clone();
    for rogue in [
        json!({"job": long, "digest": "0".repeat(64), "settings": {}, "samples": [0, 1]}),
        json!({"job": long, "digest": digest, "settings": settings(8, 8, 1), "samples": [1, 2]}),
    ] {
        js.publish(
            format!("caustic.units.{long}"),
            serde_json::to_vec(&rogue).unwrap().into(),
        )
        .await
        .unwrap()
        .await
        .unwrap();
    }
    tokio::time::sleep(Duration::from_secs(3)).await;
    let going = client.job(&long).await;
    assert_eq!(going["state"], "running", "{going}");
    let log = std::fs::read_to_string(&worker.log).unwrap();
    assert!(
        log.contains("not its job's record: dropped") && log.contains("dropped=2"),
        "the worker dropped both rogue units"
    );
    drop((front, worker));
    assert_same_image(&image, &reference(&job_settings).await, 1e-5);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stalled_worker_does_not_hold_up_the_end_of_a_job() {
    let _serial = SERIAL.lock().await;
    let nats = Nats::start();
    let (data, logs) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    // An ack wait far longer than the job: only the tail's reissue ends it soon.
    let front = super::support::Process::start_with(
        data.path(),
        &[
            "--cluster",
            &nats.url(),
            "--ack-wait-s",
            "120",
            "--unit-spp",
            "2",
        ],
        &[],
    );
    let client = front.client();
    let (stalled, healthy) = (
        Worker::start_with(&nats, "stalled", logs.path(), 120),
        Worker::start_with(&nats, "healthy", logs.path(), 120),
    );
    let job_settings = settings(64, 64, 48);
    let id = client.submit(small_scene(), job_settings.clone()).await;
    client
        .wait_until(&id, |j| j["spp_done"].as_u64().unwrap_or(0) >= 8)
        .await;
    stalled.stall_mid_run();
    let t = std::time::Instant::now();
    let job = client.wait_for(&id, "done").await;
    assert_eq!(job["spp_done"], 48, "{job}");
    assert!(
        t.elapsed() < Duration::from_secs(60),
        "the job waited {:?} for the stalled worker",
        t.elapsed()
    );
    assert!(metric(&client, "caustic_cluster_reissued_total").await > 0.0);
    let image = client.exr(&id).await;
    drop((front, stalled, healthy));
    assert_same_image(&image, &reference(&job_settings).await, 1e-5);
}
