//! A server for each test (in this process, or as a child process that a
//! test may kill), and a small HTTP client.

use caustic::server::{ServeConfig, Server};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// One server at a time: each owns a GPU device, and lavapipe shares two cores.
pub static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

pub fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

pub fn small_scene() -> Value {
    serde_json::from_str(&std::fs::read_to_string(repo("scenes/cornell_box.json")).unwrap())
        .unwrap()
}

pub async fn start(config: ServeConfig) -> Server {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    Server::start(config, listener).await.unwrap()
}

pub fn config(data: &Path) -> ServeConfig {
    ServeConfig {
        data_dir: data.to_path_buf(),
        oidn: false,
        ..Default::default()
    }
}

pub struct Client {
    pub http: reqwest::Client,
    pub base: String,
}

impl Client {
    pub fn new(addr: impl std::fmt::Display) -> Self {
        Client {
            http: reqwest::Client::builder()
                .pool_max_idle_per_host(0)
                .timeout(Duration::from_secs(60))
                .build()
                .unwrap(),
            base: format!("http://{addr}"),
        }
    }

    pub fn url(&self, path: &str) -> String {
        format!("{}{path}", self.base)
    }

    pub async fn post(&self, body: Value) -> reqwest::Response {
        self.http
            .post(self.url("/api/v1/jobs"))
            .json(&body)
            .send()
            .await
            .unwrap()
    }

    /// Posts a multipart submission.
    pub async fn post_multipart(&self, form: reqwest::multipart::Form) -> reqwest::Response {
        self.http
            .post(self.url("/api/v1/jobs"))
            .multipart(form)
            .send()
            .await
            .unwrap()
    }

    /// Every job the server lists.
    pub async fn list(&self) -> Vec<Value> {
        self.http
            .get(self.url("/api/v1/jobs"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap()
    }

    /// POST /api/v1/jobs/{id}/cancel: cancels a queued or running job,
    /// which stays listed with its image so far.
    pub async fn cancel(&self, id: &str) -> reqwest::Response {
        self.http
            .post(self.url(&format!("/api/v1/jobs/{id}/cancel")))
            .send()
            .await
            .unwrap()
    }

    /// DELETE /api/v1/jobs/{id}: the job and its files are gone (a queued or
    /// running one is cancelled first).
    pub async fn delete(&self, id: &str) -> reqwest::Response {
        self.http
            .delete(self.url(&format!("/api/v1/jobs/{id}")))
            .send()
            .await
            .unwrap()
    }

    /// Submits and expects a 201; returns the job's id.
    pub async fn submit(&self, scene: Value, settings: Value) -> String {
        let r = self
            .post(json!({ "scene": scene, "settings": settings }))
            .await;
        assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
        let job: Value = r.json().await.unwrap();
        job["id"].as_str().unwrap().to_owned()
    }

    /// GET /readyz: its status and body.
    pub async fn readyz(&self) -> (u16, Value) {
        let r = self.http.get(self.url("/readyz")).send().await.unwrap();
        let status = r.status().as_u16();
        (status, r.json().await.unwrap())
    }

    pub async fn job(&self, id: &str) -> Value {
        let r = self
            .http
            .get(self.url(&format!("/api/v1/jobs/{id}")))
            .send()
            .await
            .unwrap();
        r.json().await.unwrap()
    }

    /// The status GET /api/v1/jobs/{id} answers.
    pub async fn job_status(&self, id: &str) -> u16 {
        self.http
            .get(self.url(&format!("/api/v1/jobs/{id}")))
            .send()
            .await
            .unwrap()
            .status()
            .as_u16()
    }

    /// Polls until `done` holds for the job (at most two minutes).
    pub async fn wait_until(&self, id: &str, done: impl Fn(&Value) -> bool) -> Value {
        for _ in 0..2400 {
            let job = self.job(id).await;
            if done(&job) {
                return job;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        panic!("job {id} never got there: {}", self.job(id).await);
    }

    pub async fn wait_for(&self, id: &str, state: &str) -> Value {
        let job = self
            .wait_until(id, |j| j["state"] == state || j["state"] == "failed")
            .await;
        assert_eq!(job["state"], state, "{job}");
        job
    }

    pub async fn exr(&self, id: &str) -> Vec<[f32; 3]> {
        let r = self
            .http
            .get(self.url(&format!("/api/v1/jobs/{id}/image.exr")))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        let bytes = r.bytes().await.unwrap();
        let img = image::load_from_memory(&bytes).unwrap().to_rgb32f();
        img.pixels().map(|p| p.0).collect()
    }
}

/// `caustic serve` as a child process, so a test can kill it.
pub struct Process {
    pub child: Child,
    pub addr: String,
}

impl Process {
    /// Starts the server on `data` with extra environment `env` (the crash
    /// hook) and waits until it listens.
    pub fn start(data: &Path, env: &[(&str, &str)]) -> Process {
        Self::start_with(data, &[], env)
    }

    /// `start` with more arguments for `caustic serve`.
    pub fn start_with(data: &Path, args: &[&str], env: &[(&str, &str)]) -> Process {
        let mut command = Command::new(env!("CARGO_BIN_EXE_caustic"));
        command
            .args([
                "serve",
                "--addr",
                "127.0.0.1:0",
                "--no-default-scene",
                "--no-oidn",
            ])
            .arg("--data-dir")
            .arg(data)
            .args(args)
            .env("RUST_LOG", "caustic=info")
            .stdout(Stdio::piped())
            .stderr(Stdio::inherit());
        for (k, v) in env {
            command.env(k, v);
        }
        let mut child = command.spawn().expect("starting caustic serve");
        let stdout = child.stdout.take().unwrap();
        let mut lines = std::io::BufRead::lines(std::io::BufReader::new(stdout));
        let line = lines
            .next()
            .expect("caustic serve printed its address")
            .unwrap();
        let addr = line
            .strip_prefix("caustic is serving on http://")
            .unwrap_or_else(|| panic!("unexpected first line: {line}"))
            .to_owned();
        // Keep reading stdout so the child never blocks on a full pipe.
        std::thread::spawn(move || for _ in lines {});
        Process { child, addr }
    }

    pub fn client(&self) -> Client {
        Client::new(&self.addr)
    }

    /// `kill -9`.
    pub fn kill(mut self) {
        self.child.kill().unwrap();
        self.child.wait().unwrap();
    }

    /// SIGTERM, then waits for the exit; returns its status.
    pub fn terminate(mut self) -> std::process::ExitStatus {
        // SAFETY: sends a signal to our own child.
        unsafe { libc::kill(self.child.id() as i32, libc::SIGTERM) };
        for _ in 0..1200 {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!("the server did not exit within a minute of SIGTERM");
    }

    /// Waits for a process that is expected to abort by itself.
    pub fn wait_for_crash(mut self) -> std::process::ExitStatus {
        for _ in 0..2400 {
            if let Some(status) = self.child.try_wait().unwrap() {
                return status;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        panic!("the server did not reach its crash point");
    }
}

impl Drop for Process {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A GLB holding `json` and no binary chunk, with the header's total length.
pub fn glb(json: &Value) -> Vec<u8> {
    let mut text = serde_json::to_vec(json).unwrap();
    while !text.len().is_multiple_of(4) {
        text.push(b' ');
    }
    let total = 12 + 8 + text.len();
    let mut out = Vec::with_capacity(total);
    out.extend_from_slice(b"glTF");
    out.extend_from_slice(&2u32.to_le_bytes());
    out.extend_from_slice(&(total as u32).to_le_bytes());
    out.extend_from_slice(&(text.len() as u32).to_le_bytes());
    out.extend_from_slice(b"JSON");
    out.extend_from_slice(&text);
    out
}

/// The largest relative difference between two images, per channel, where
/// the reference is not tiny.
pub fn max_relative_difference(a: &[[f32; 3]], b: &[[f32; 3]]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .flat_map(|(p, q)| (0..3).map(move |c| (p[c], q[c])))
        .map(|(x, y)| (x - y).abs() / y.abs().max(1e-3))
        .fold(0.0, f32::max)
}

/// Expects `status` and an error body whose message contains `says`;
/// returns the body.
pub async fn expect_error(r: reqwest::Response, status: u16, says: &str) -> Value {
    assert_eq!(r.status().as_u16(), status, "{says}");
    let body: Value = r.json().await.unwrap();
    let message = body["error"]["message"].as_str().unwrap_or("");
    assert!(message.contains(says), "expected `{says}` in {body}");
    body
}

/// The value of the Prometheus line `name` in `/metrics`.
pub async fn metric(client: &Client, name: &str) -> f64 {
    let text = client
        .http
        .get(client.url("/metrics"))
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    text.lines()
        .find_map(|l| l.strip_prefix(name)?.strip_prefix(' ')?.parse().ok())
        .unwrap_or_else(|| panic!("no metric {name} in:\n{text}"))
}
