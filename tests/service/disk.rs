//! A disk that refuses writes (full or read-only) discards no finished
//! work: readiness says so, finished images wait in memory and are written
//! once the disk takes them, and the states the API reports are the states
//! the disk holds. The fault is injected (`CAUSTIC_DISK_FULL_WHILE`).

use crate::support::*;
use serde_json::{Value, json};
use std::time::Duration;

/// Polls `/readyz` until its status is `status` (at most 20 s).
async fn wait_ready(client: &Client, status: u16) -> Value {
    for _ in 0..200 {
        let (now, body) = client.readyz().await;
        if now == status {
            return body;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!(
        "/readyz never answered {status}: {:?}",
        client.readyz().await
    );
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_full_disk_keeps_finished_images_and_reports_only_recorded_states() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let flag = tempfile::tempdir().unwrap();
    let full = flag.path().join("full");
    let env = [("CAUSTIC_DISK_FULL_WHILE", full.to_str().unwrap())];
    let server = Process::start(data.path(), &env);
    let client = server.client();
    wait_ready(&client, 200).await;
    // One job that ends while the disk is full, one that runs on.
    let finishing = client
        .submit(
            small_scene(),
            json!({"width": 16, "height": 16, "spp": 64, "checkpoints": [4]}),
        )
        .await;
    let long = client
        .submit(
            small_scene(),
            json!({"width": 16, "height": 16, "spp": 1000000}),
        )
        .await;
    client
        .wait_until(&finishing, |j| j["state"] == "running")
        .await;

    std::fs::write(&full, b"").unwrap();
    let body = wait_ready(&client, 503).await;
    assert_eq!(body["disk"], "the server's disk is full", "{body}");
    // Nothing new is accepted that could not be recorded, and no path of
    // the server's shows.
    let r = client
        .post(json!({"scene": small_scene(), "settings": {"width": 8, "height": 8, "spp": 1}}))
        .await;
    let refusal = expect_error(r, 503, "the server's disk is full").await;
    assert!(
        !refusal
            .to_string()
            .contains(&*data.path().to_string_lossy()),
        "{refusal}"
    );
    // A cancel that cannot be recorded is not reported as done.
    let r = client.cancel(&long).await;
    expect_error(r, 503, "could not be recorded").await;
    assert_eq!(client.job(&long).await["state"], "running");
    // The finished job keeps its image in memory, says why, and stays
    // `running`, as its record does.
    let waiting = client
        .wait_until(&finishing, |j| {
            j["unwritten"].is_string() || j["state"] != "running"
        })
        .await;
    assert_eq!(waiting["state"], "running", "{waiting}");
    assert_eq!(waiting["spp_done"], 64, "{waiting}");
    assert_eq!(waiting["unwritten"], "the server's disk is full");
    assert_eq!(metric(&client, "caustic_results_unwritten").await, 1.0);
    assert_eq!(metric(&client, "caustic_disk_writable").await, 0.0);

    // The disk takes writes again: the image is written, the job is done,
    // the cancel goes through, readiness returns.
    std::fs::remove_file(&full).unwrap();
    let done = client.wait_for(&finishing, "done").await;
    assert!(done.get("unwritten").is_none(), "{done}");
    assert_eq!(client.exr(&finishing).await.len(), 16 * 16);
    wait_ready(&client, 200).await;
    assert_eq!(metric(&client, "caustic_results_unwritten").await, 0.0);
    let r = client.cancel(&long).await;
    assert_eq!(r.status(), 200);

    // What the API reported is what the disk holds.
    server.kill();
    let again = Process::start(data.path(), &[]);
    let client = again.client();
    assert_eq!(client.job(&finishing).await["state"], "done");
    assert_eq!(client.job(&long).await["state"], "cancelled");
    again.kill();
}

/// A job folder without its record (a crash before the 201, or a removal
/// cut short) is removed at start, not warned about at every start.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn folders_without_a_record_are_cleaned_at_start() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let stray = data.path().join("jobs").join("stray");
    std::fs::create_dir_all(&stray).unwrap();
    std::fs::write(stray.join("image.png"), b"x").unwrap();
    let server = start(config(data.path())).await;
    assert!(!stray.exists(), "the stray folder is still there");
    server.stop().await.unwrap();
}

/// A DELETE of a running job (cancel, then remove) while the worker saves
/// the cancelled image, and a cancel followed at once by a DELETE: the
/// removal wins, the id answers 404, and no folder is left behind.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_delete_racing_a_save_leaves_no_folder() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let server = start(config(data.path())).await;
    let client = Client::new(server.addr);
    for round in 0..40u64 {
        let id = client
            .submit(
                small_scene(),
                json!({"width": 16, "height": 16, "spp": 100000}),
            )
            .await;
        client
            .wait_until(&id, |j| j["spp_done"].as_u64() > Some(0))
            .await;
        tokio::time::sleep(Duration::from_millis(round % 7)).await;
        if round % 2 == 1 {
            assert_eq!(client.cancel(&id).await.status(), 200);
        }
        assert_eq!(client.delete(&id).await.status(), 204);
        assert_eq!(client.job_status(&id).await, 404);
    }
    // Saves still under way have ended.
    tokio::time::sleep(Duration::from_millis(500)).await;
    let left: Vec<_> = std::fs::read_dir(data.path().join("jobs"))
        .unwrap()
        .flatten()
        .map(|e| e.file_name())
        .collect();
    assert!(left.is_empty(), "folders left behind: {left:?}");
    server.stop().await.unwrap();
}
