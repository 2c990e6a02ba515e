//! A client of a running server's REST API (the operations of
//! `GET /api/v1/openapi.json`), typed by the server's own job types so the
//! two cannot drift apart: what `caustic jobs` runs on.

pub mod command;

use crate::server::{JobInfo, JobSettings};
use anyhow::{Context, Result, bail};
use std::path::{Path, PathBuf};
use std::time::Duration;

pub struct Client {
    http: reqwest::Client,
    base: String,
    token: Option<String>,
}

/// A scene to submit: its file, and the files it names that go with it.
pub struct Submission {
    pub scene: PathBuf,
    pub settings: JobSettings,
    /// Extra parts, each named by its path relative to the scene's folder.
    pub files: Vec<PathBuf>,
}

impl Client {
    /// `server` is the server's base URL (`http://host:8080`).
    pub fn new(server: &str, token: Option<String>) -> Result<Self> {
        let base = server.trim_end_matches('/').to_owned();
        if !(base.starts_with("http://") || base.starts_with("https://")) {
            bail!("--server must be an http:// URL, got `{server}`");
        }
        let http = reqwest::Client::builder()
            .connect_timeout(Duration::from_secs(10))
            .build()?;
        Ok(Client { http, base, token })
    }

    fn request(&self, method: reqwest::Method, path: &str) -> reqwest::RequestBuilder {
        let r = self
            .http
            .request(method, format!("{}/api/v1{path}", self.base));
        match &self.token {
            Some(t) => r.bearer_auth(t),
            None => r,
        }
    }

    /// Sends and turns an error status into the server's error message.
    async fn send(&self, request: reqwest::RequestBuilder) -> Result<reqwest::Response> {
        let response = request
            .send()
            .await
            .with_context(|| format!("cannot reach the server at {}", self.base))?;
        if response.status().is_success() {
            return Ok(response);
        }
        let status = response.status();
        let body: serde_json::Value = response.json().await.unwrap_or_default();
        let message = body["error"]["message"].as_str().unwrap_or("no error body");
        match body["error"]["field"].as_str() {
            Some(field) => bail!("{status}: {message} (field {field})"),
            None if status == reqwest::StatusCode::UNAUTHORIZED => {
                bail!("{status}: {message} (give --token or CAUSTIC_TOKEN)")
            }
            None => bail!("{status}: {message}"),
        }
    }

    pub async fn list(&self) -> Result<Vec<JobInfo>> {
        Ok(self
            .send(self.request(reqwest::Method::GET, "/jobs"))
            .await?
            .json()
            .await?)
    }

    pub async fn get(&self, id: &str) -> Result<JobInfo> {
        Ok(self
            .send(self.request(reqwest::Method::GET, &format!("/jobs/{id}")))
            .await?
            .json()
            .await?)
    }

    pub async fn cancel(&self, id: &str) -> Result<JobInfo> {
        Ok(self
            .send(self.request(reqwest::Method::POST, &format!("/jobs/{id}/cancel")))
            .await?
            .json()
            .await?)
    }

    pub async fn delete(&self, id: &str) -> Result<()> {
        self.send(self.request(reqwest::Method::DELETE, &format!("/jobs/{id}")))
            .await?;
        Ok(())
    }

    /// The job's image: `image.png` or `image.exr`, the denoised checkpoint
    /// if asked.
    pub async fn image(&self, id: &str, file: &str, denoised: bool) -> Result<Vec<u8>> {
        let request = self
            .request(reqwest::Method::GET, &format!("/jobs/{id}/{file}"))
            .query(&[("denoised", denoised)]);
        Ok(self.send(request).await?.bytes().await?.to_vec())
    }

    /// Uploads the scene as multipart (the scene file, its settings, and
    /// its files by relative name) and returns the created job.
    pub async fn submit(&self, submission: &Submission) -> Result<JobInfo> {
        let read = |path: &Path| {
            std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))
        };
        let file_name = |path: &Path| {
            path.file_name()
                .map(|n| n.to_string_lossy().into_owned())
                .unwrap_or_default()
        };
        let scene = &submission.scene;
        let mut form = reqwest::multipart::Form::new()
            .part(
                "scene",
                reqwest::multipart::Part::bytes(read(scene)?).file_name(file_name(scene)),
            )
            .text("settings", serde_json::to_string(&submission.settings)?);
        let folder = scene.parent().unwrap_or(Path::new("."));
        for file in &submission.files {
            let name = file
                .strip_prefix(folder)
                .unwrap_or(file)
                .to_string_lossy()
                .replace('\\', "/");
            form = form.part(
                name.clone(),
                reqwest::multipart::Part::bytes(read(file)?).file_name(name),
            );
        }
        Ok(self
            .send(self.request(reqwest::Method::POST, "/jobs").multipart(form))
            .await?
            .json()
            .await?)
    }
}

/// The files a .gltf names by relative URI (buffers and images) that exist
/// beside it: what a multipart upload of it must carry.
pub fn gltf_files(scene: &Path) -> Result<Vec<PathBuf>> {
    let text = std::fs::read_to_string(scene)
        .with_context(|| format!("cannot read {}", scene.display()))?;
    let root: serde_json::Value = serde_json::from_str(&text)
        .with_context(|| format!("{}: invalid JSON", scene.display()))?;
    let folder = scene.parent().unwrap_or(Path::new("."));
    let mut files = Vec::new();
    for key in ["buffers", "images"] {
        for item in root[key].as_array().into_iter().flatten() {
            let Some(uri) = item["uri"].as_str() else {
                continue;
            };
            if uri.starts_with("data:") {
                continue;
            }
            // Decoded and kept inside the folder, as the server reads it.
            let relative = crate::scene::assets::confined_path(uri)
                .with_context(|| format!("{}: {key} names `{uri}`", scene.display()))?;
            let path = folder.join(&relative);
            if !path.is_file() {
                bail!(
                    "{}: {key} names `{uri}`, which is not beside it",
                    scene.display()
                );
            }
            if !files.contains(&path) {
                files.push(path);
            }
        }
    }
    Ok(files)
}
