//! Credentials and least privilege: on a NATS server that admits only the
//! roles' users (deploy/nats/caustic-permissions.conf), a worker renders a
//! job with its own permissions, and those permissions cannot delete an
//! object, write a job record or publish a unit.

use crate::nats::{FRONT_END_USER, Nats, WORKER_USER, Worker};
use crate::support::{Process, SERIAL, small_scene};
use crate::{UNIT_SPP, assert_same_image, reference, settings};
use std::time::Duration;
use tokio::io::AsyncReadExt;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_worker_renders_with_its_permissions_and_cannot_delete_or_record() {
    let _serial = SERIAL.lock().await;
    let nats = Nats::start_with_users();
    let (data, logs) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
    // Without credentials nothing connects.
    assert!(async_nats::connect(nats.url()).await.is_err());
    let front = Process::start_with(
        data.path(),
        &[
            "--cluster",
            &nats.url(),
            "--ack-wait-s",
            "3",
            "--unit-spp",
            UNIT_SPP,
        ],
        &[
            ("CAUSTIC_CLUSTER_USER", FRONT_END_USER.0),
            ("CAUSTIC_CLUSTER_PASSWORD", FRONT_END_USER.1),
        ],
    );
    let worker = Worker::start_as(&nats, "w", logs.path(), WORKER_USER);
    let client = front.client();
    let job_settings = settings(32, 32, 16);
    let id = client.submit(small_scene(), job_settings.clone()).await;
    // The record is read while the job runs (the end deletes it).
    let admin = nats.jetstream_as(FRONT_END_USER).await;
    let records = admin.get_key_value("caustic_jobs").await.unwrap();
    let mut record = None;
    for _ in 0..400 {
        if let Some(bytes) = records.get(&id).await.unwrap() {
            record = Some(serde_json::from_slice::<serde_json::Value>(&bytes).unwrap());
            break;
        }
        tokio::time::sleep(Duration::from_millis(5)).await;
    }
    let record = record.expect("the job's record");
    let done = client.wait_for(&id, "done").await;
    assert_eq!(done["spp_done"], 16, "{done}");
    let image = client.exr(&id).await;
    assert!(!worker.rendered().is_empty(), "the worker rendered the job");

    // What the worker's credentials cannot do. Each refused write is
    // answered by no acknowledgement, so each is bounded by a timeout.
    let scene = format!("scene/{}", record["digest"].as_str().unwrap());
    let as_worker = nats.jetstream_as(WORKER_USER).await;
    let refused = |what: &str, ok: bool| assert!(!ok, "a worker's credentials could {what}");
    let objects = as_worker.get_object_store("caustic_objects").await.unwrap();
    let deleted =
        tokio::time::timeout(Duration::from_secs(20), objects.delete(scene.as_str())).await;
    refused("delete a scene", matches!(deleted, Ok(Ok(()))));
    let mut over = b"forged".as_slice();
    let written = tokio::time::timeout(
        Duration::from_secs(20),
        objects.put(scene.as_str(), &mut over),
    )
    .await;
    refused("overwrite a scene", matches!(written, Ok(Ok(_))));
    let as_worker_records = as_worker.get_key_value("caustic_jobs").await.unwrap();
    let put = tokio::time::timeout(
        Duration::from_secs(20),
        as_worker_records.put("forged", "{}".into()),
    )
    .await;
    refused("write a job record", matches!(put, Ok(Ok(_))));
    let unit = tokio::time::timeout(Duration::from_secs(20), async {
        as_worker
            .publish(format!("caustic.units.{id}"), "{}".into())
            .await?
            .await
            .map_err(|e| Box::new(e) as Box<dyn std::error::Error + Send + Sync>)
    })
    .await;
    refused("publish a unit", matches!(unit, Ok(Ok(_))));

    // The scene and the record are as they were.
    let mut stored = admin
        .get_object_store("caustic_objects")
        .await
        .unwrap()
        .get(scene.as_str())
        .await
        .expect("the scene is still stored");
    let mut bytes = Vec::new();
    stored.read_to_end(&mut bytes).await.unwrap();
    assert!(
        bytes.len() > 100,
        "the scene kept its bytes: {}",
        bytes.len()
    );
    assert!(
        records.get("forged").await.unwrap().is_none(),
        "no record was written"
    );
    drop((front, worker));
    assert_same_image(&image, &reference(&job_settings).await, 1e-5);
}

/// The quoted subjects of `text` after `from`, in order.
fn quoted_after(text: &str, from: &str) -> Vec<String> {
    let at = text.find(from).unwrap_or_else(|| panic!("no `{from}`"));
    text[at..]
        .split('"')
        .skip(1)
        .step_by(2)
        .map(str::to_owned)
        .collect()
}

/// The Helm values give the worker the permissions the NATS configuration
/// does (one list, written twice because the chart takes YAML).
#[test]
fn the_kubernetes_values_grant_the_workers_what_the_nats_configuration_does() {
    let repo = std::path::Path::new(env!("CARGO_MANIFEST_DIR"));
    let conf = std::fs::read_to_string(repo.join("deploy/nats/caustic-permissions.conf")).unwrap();
    let values = std::fs::read_to_string(repo.join("deploy/k8s/nats-values.yaml")).unwrap();
    let from_conf = quoted_after(&conf, "CAUSTIC_WORKER_PERMISSIONS");
    let from_values: Vec<String> = quoted_after(&values, "- user: worker")
        .into_iter()
        .take_while(|s| !s.starts_with("CAUSTIC_NATS"))
        .collect();
    assert!(from_conf.len() > 10, "{from_conf:?}");
    assert_eq!(from_values, from_conf);
}
