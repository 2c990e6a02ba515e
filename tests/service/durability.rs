//! Nothing accepted is lost: jobs survive `kill -9`, SIGTERM and crashes in
//! the middle of a save, and resumed jobs finish with exactly the asked
//! samples and the image an uninterrupted render gives.

use crate::support::*;
use serde_json::{Value, json};

/// A job long enough to be caught mid-render on lavapipe, with early
/// checkpoints (each one writes the accumulation to disk).
fn long_settings(seed: u32) -> Value {
    json!({"width": 32, "height": 32, "spp": 1500, "seed": seed, "checkpoints": [2, 8, 32]})
}

async fn states(client: &Client) -> Vec<(String, String)> {
    let jobs = client.list().await;
    jobs.iter()
        .map(|j| {
            (
                j["id"].as_str().unwrap().to_owned(),
                j["state"].as_str().unwrap().to_owned(),
            )
        })
        .collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn kill_9_loses_no_job_and_a_resumed_job_matches_an_uninterrupted_one() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = Process::start(data.path(), &[]);
    let client = server.client();
    let running = client.submit(small_scene(), long_settings(7)).await;
    let cancelled = client.submit(small_scene(), long_settings(8)).await;
    let r = client.cancel(&cancelled).await;
    assert_eq!(r.status(), 200);
    let queued = client
        .submit(small_scene(), json!({"width": 16, "height": 16, "spp": 4}))
        .await;
    // Past the checkpoint at 8 spp (denoised, and written to disk by the
    // checkpoint thread a moment later), then killed.
    let before = client
        .wait_until(&running, |j| {
            j["denoised_spp"].as_u64().is_some_and(|s| s >= 8)
        })
        .await;
    assert_eq!(before["state"], "running");
    tokio::time::sleep(std::time::Duration::from_millis(500)).await;
    server.kill();

    let server = Process::start(data.path(), &[]);
    let client = server.client();
    let listed = states(&client).await;
    assert_eq!(listed.len(), 3, "{listed:?}");
    assert_eq!(client.job(&cancelled).await["state"], "cancelled");
    let resumed = client.job(&running).await;
    assert!(
        resumed["spp_done"].as_u64() >= before["denoised_spp"].as_u64(),
        "resumed from its checkpoint: {resumed}, before: {before}"
    );
    client.wait_for(&queued, "done").await;
    let done = client.wait_for(&running, "done").await;
    assert_eq!(done["spp_done"], 1500);
    let interrupted = client.exr(&running).await;

    // The same job rendered without interruption.
    let fresh = client.submit(small_scene(), long_settings(7)).await;
    client.wait_for(&fresh, "done").await;
    let uninterrupted = client.exr(&fresh).await;
    let difference = max_relative_difference(&interrupted, &uninterrupted);
    assert!(
        difference < 1e-4,
        "largest relative difference {difference}"
    );
    server.kill();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_drains_and_the_restart_resumes() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = Process::start(data.path(), &[]);
    let client = server.client();
    let id = client.submit(small_scene(), long_settings(3)).await;
    let before = client
        .wait_until(&id, |j| j["spp_done"].as_u64().unwrap() >= 3)
        .await;
    let status = server.terminate();
    assert!(status.success(), "{status:?}");
    assert!(
        data.path()
            .join("jobs")
            .join(&id)
            .join("checkpoint.bin")
            .exists(),
        "the drain checkpoints running jobs"
    );

    let server = Process::start(data.path(), &[]);
    let client = server.client();
    let resumed = client.job(&id).await;
    assert!(
        resumed["spp_done"].as_u64().unwrap() >= before["spp_done"].as_u64().unwrap(),
        "{resumed} went back from {before}"
    );
    let done = client.wait_for(&id, "done").await;
    assert_eq!(done["spp_done"], 1500);
    server.kill();
}

/// The process aborts at `point`; the restart finds the previous good state
/// and finishes the job.
async fn crash_then_finish(point: &str) {
    let data = tempfile::tempdir().unwrap();
    let server = Process::start(data.path(), &[("CAUSTIC_CRASH_AT", point)]);
    let client = server.client();
    let id = client
        .submit(
            small_scene(),
            json!({"width": 16, "height": 16, "spp": 400, "checkpoints": [2]}),
        )
        .await;
    let status = server.wait_for_crash();
    assert!(!status.success(), "{point}: {status:?}");

    let server = Process::start(data.path(), &[]);
    let client = server.client();
    let done = client.wait_for(&id, "done").await;
    assert_eq!(done["spp_done"], 400, "{point}");
    let leftovers: Vec<String> = std::fs::read_dir(data.path().join("jobs").join(&id))
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    assert!(
        leftovers.contains(&"image.png".to_string()),
        "{leftovers:?}"
    );
    server.kill();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_crash_in_the_middle_of_a_save_leaves_the_previous_state_readable() {
    let _serial = SERIAL.lock().await;
    // The checkpoint written but not yet renamed into place.
    crash_then_finish("before-rename:checkpoint.bin").await;
    // The images written, the record not yet `done`.
    crash_then_finish("result-before-record").await;
}

/// Two servers on one data directory would render and rewrite the same
/// jobs: the second is refused until the first has stopped (or died).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_second_server_on_the_same_data_dir_is_refused() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let first = Process::start(data.path(), &[]);
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let second = caustic::server::Server::start(config(data.path()), listener).await;
    let refusal = format!("{:#}", second.err().expect("the second server is refused"));
    assert!(refusal.contains("another caustic server"), "{refusal}");
    assert!(
        refusal.contains(&first.child.id().to_string()),
        "names the holder: {refusal}"
    );
    // kill -9 releases the lock with the process.
    first.kill();
    let again = start(config(data.path())).await;
    again.stop().await.unwrap();
}

/// SIGTERM while an upload is still arriving: the client gets its answer
/// (503, nothing recorded) before the process exits, and no job appears
/// after the restart.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_answers_an_upload_in_flight_before_the_exit() {
    use tokio::io::{AsyncReadExt, AsyncWriteExt};
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = Process::start(data.path(), &[]);
    let mut upload = tokio::net::TcpStream::connect(&server.addr).await.unwrap();
    upload
        .write_all(b"POST /api/v1/jobs HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\ncontent-length: 5000\r\n\r\n{\"scene\": {")
        .await
        .unwrap();
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    let exit = tokio::task::spawn_blocking(move || server.terminate());
    let mut reply = Vec::new();
    let _ = tokio::time::timeout(
        std::time::Duration::from_secs(30),
        upload.read_to_end(&mut reply),
    )
    .await;
    let reply = String::from_utf8_lossy(&reply);
    assert!(reply.starts_with("HTTP/1.1 503"), "{reply}");
    assert!(reply.contains("shutting down"), "{reply}");
    assert!(exit.await.unwrap().success());
    let again = Process::start(data.path(), &[]);
    assert!(again.client().list().await.is_empty());
    again.kill();
}
