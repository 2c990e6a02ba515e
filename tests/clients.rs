//! The server's clients against a live server on a random local port: the
//! `caustic jobs` CLI, the Python client (clients/python, its own tests),
//! and Schemathesis holding the server to its API document. Renders on
//! lavapipe in CI.

#[allow(dead_code)]
#[path = "service/support.rs"]
mod support;

use caustic::server::{Limits, ServeConfig, Server};
use std::process::{Command, Output};
use support::{SERIAL, config, repo, start};

/// `caustic jobs ARGS` against `server`, run off the async runtime.
async fn jobs(server: &Server, token: Option<&str>, args: &[&str]) -> Output {
    let mut command = Command::new(env!("CARGO_BIN_EXE_caustic"));
    command
        .arg("jobs")
        .args(["--server", &format!("http://{}", server.addr)])
        .args(args)
        .env_remove("CAUSTIC_TOKEN");
    if let Some(t) = token {
        command.env("CAUSTIC_TOKEN", t);
    }
    tokio::task::spawn_blocking(move || command.output().unwrap())
        .await
        .unwrap()
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_jobs_command_submits_watches_lists_gets_cancels_and_deletes() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let server = start(config(data.path())).await;
    let out = data.path().join("out.png");
    let cornell = repo("scenes/cornell_box.json");
    let submitted = jobs(
        &server,
        None,
        &[
            "submit",
            cornell.to_str().unwrap(),
            "--spp",
            "2",
            "--width",
            "16",
            "--height",
            "16",
            "--watch",
            "-o",
            out.to_str().unwrap(),
        ],
    )
    .await;
    assert!(submitted.status.success(), "{}", text(&submitted.stderr));
    let id = text(&submitted.stdout).trim().to_owned();
    assert!(
        text(&submitted.stderr).contains("done: 2/2 spp"),
        "{}",
        text(&submitted.stderr)
    );
    assert_eq!(image::open(&out).unwrap().width(), 16);

    let listed = jobs(&server, None, &["list"]).await;
    assert!(listed.status.success());
    let table = text(&listed.stdout);
    let row = table
        .lines()
        .find(|l| l.starts_with(&id))
        .expect("the job is listed");
    assert!(
        row.contains("done") && row.contains("2/2") && row.contains("16x16"),
        "{row}"
    );

    let got = jobs(&server, None, &["get", &id]).await;
    let info: serde_json::Value = serde_json::from_slice(&got.stdout).unwrap();
    assert_eq!(info["state"], "done");

    // A glTF with external files: the command uploads the files it names.
    let gltf = repo("tests/data/gltf/Suzanne/glTF/Suzanne.gltf");
    let r = jobs(
        &server,
        None,
        &[
            "submit",
            gltf.to_str().unwrap(),
            "--spp",
            "1",
            "--width",
            "8",
            "--height",
            "8",
            "--watch",
        ],
    )
    .await;
    assert!(r.status.success(), "{}", text(&r.stderr));

    let long = jobs(
        &server,
        None,
        &[
            "submit",
            cornell.to_str().unwrap(),
            "--settings",
            r#"{"spp": 1000000, "width": 16, "height": 16}"#,
        ],
    )
    .await;
    let long_id = text(&long.stdout).trim().to_owned();
    let cancelled = jobs(&server, None, &["cancel", &long_id]).await;
    assert_eq!(
        text(&cancelled.stdout).trim(),
        format!("{long_id} cancelled")
    );
    let watched = jobs(&server, None, &["watch", &long_id]).await;
    assert!(!watched.status.success(), "a cancelled job's watch fails");
    assert!(
        text(&watched.stderr).contains("ended cancelled"),
        "{}",
        text(&watched.stderr)
    );
    let deleted = jobs(&server, None, &["delete", &long_id]).await;
    assert!(deleted.status.success());
    let gone = jobs(&server, None, &["get", &long_id]).await;
    assert!(!gone.status.success());
    assert!(text(&gone.stderr).contains("404"), "{}", text(&gone.stderr));

    // Bad input is named: the settings' field, a file that is not there.
    let bad = jobs(
        &server,
        None,
        &["submit", cornell.to_str().unwrap(), "--width", "0"],
    )
    .await;
    assert!(
        text(&bad.stderr).contains("field settings.width"),
        "{}",
        text(&bad.stderr)
    );
    let missing = jobs(&server, None, &["submit", "/no/such/scene.json"]).await;
    assert!(
        text(&missing.stderr).contains("/no/such/scene.json"),
        "{}",
        text(&missing.stderr)
    );
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_jobs_command_says_when_the_server_wants_its_token() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let server = start(ServeConfig {
        token: Some("s3cret".into()),
        ..config(data.path())
    })
    .await;
    let refused = jobs(&server, None, &["list"]).await;
    assert!(!refused.status.success());
    assert!(
        text(&refused.stderr).contains("--token"),
        "{}",
        text(&refused.stderr)
    );
    let allowed = jobs(&server, Some("s3cret"), &["list"]).await;
    assert!(allowed.status.success(), "{}", text(&allowed.stderr));
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_python_client_passes_its_tests() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let server = start(config(data.path())).await;
    let mut command = Command::new("python3");
    command
        .args(["-m", "unittest", "discover", "-v", "-s"])
        .arg(repo("clients/python/tests"))
        .env("CAUSTIC_SERVER", format!("http://{}", server.addr));
    let out = tokio::task::spawn_blocking(move || command.output().expect("running python3"))
        .await
        .unwrap();
    assert!(
        out.status.success(),
        "{}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
    server.stop().await.unwrap();
}

/// Schemathesis (scripts/test.sh installs it into target/) against a
/// server with small limits: every check, the examples, coverage, fuzzing
/// and the stateful phase over the document's links, a bounded number of
/// cases. Its configuration and what it allows are in schemathesis.toml,
/// the valid scene its positive submissions carry in
/// scripts/schemathesis_hooks.py.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_api_holds_to_its_document_under_schemathesis() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let server = start(ServeConfig {
        limits: Limits {
            max_width: 32,
            max_height: 32,
            max_spp: 4,
            ..Limits::default()
        },
        // Room for every job the run submits, so that a worker busy
        // compiling a new kernel variant never turns its POSTs into 503s
        // (the stateful phase needs created jobs to follow links from).
        max_queue: 100_000,
        ..config(data.path())
    })
    .await;
    let path = std::env::var("CAUSTIC_SCHEMATHESIS_PATH")
        .expect("CAUSTIC_SCHEMATHESIS_PATH names Schemathesis's folder (scripts/test.sh sets it)");
    let report = data.path().join("schemathesis");
    let mut command = Command::new("python3");
    command
        .args(["-m", "schemathesis.cli", "--config-file"])
        .arg(repo("schemathesis.toml"))
        .arg("run")
        .arg(format!("http://{}/api/v1/openapi.json", server.addr))
        .arg("--report-dir")
        .arg(&report)
        .env("PYTHONPATH", &path)
        .env("SCHEMATHESIS_HOOKS", repo("scripts/schemathesis_hooks.py"))
        .current_dir(data.path());
    let out = tokio::task::spawn_blocking(move || command.output().expect("running python3"))
        .await
        .unwrap();
    assert!(
        out.status.success(),
        "Schemathesis found failures:\n{}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
    // Its submissions rendered, and the stateful phase followed links from
    // them (`API Links: N covered / ...`).
    let metrics = reqwest::get(format!("http://{}/metrics", server.addr))
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    let samples: f64 = metrics
        .lines()
        .find_map(|l| l.strip_prefix("caustic_samples_total "))
        .and_then(|v| v.trim().parse().ok())
        .expect("caustic_samples_total in /metrics");
    assert!(samples > 0.0, "no job Schemathesis submitted rendered");
    let report = text(&out.stdout);
    let covered: u32 = report
        .lines()
        .find_map(|l| l.trim().strip_prefix("API Links:"))
        .and_then(|l| l.split_whitespace().next()?.parse().ok())
        .unwrap_or_else(|| panic!("no API Links line in:\n{report}"));
    assert!(
        covered > 0,
        "the stateful phase followed no link:\n{report}"
    );
    server.stop().await.unwrap();
}
