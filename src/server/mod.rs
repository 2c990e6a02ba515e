//! The render server: axum over tokio, one render worker thread owning the
//! GPU (worker.rs), jobs shared through a registry (jobs.rs), REST handlers
//! (api.rs), the WebSocket tile stream (stream.rs), finished results on disk
//! (persist.rs) and the embedded web viewer (web.rs).

mod api;
mod error;
mod jobs;
mod persist;
mod stream;
mod web;
mod worker;

pub use api::Limits;
pub use error::ApiError;
pub use jobs::{JobInfo, JobSettings, JobState};

use crate::gpu::AdapterChoice;
use axum::extract::{Path, Query, Request, State, WebSocketUpgrade};
use axum::http::{StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use axum::{Json, Router};
use jobs::Registry;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use utoipa::OpenApi;
use worker::{Command, SessionStatus};

#[derive(Clone, Debug)]
pub struct ServeConfig {
    pub data_dir: PathBuf,
    pub max_upload_bytes: usize,
    pub token: Option<String>,
    pub adapter: AdapterChoice,
    pub limits: Limits,
    /// Jobs rendering at once, sharing the GPU pass by pass.
    pub max_running: usize,
    /// Jobs waiting beyond those; more are refused with 503.
    pub max_queue: usize,
    /// A scene to submit at start-up (the embedded default scene for `caustic serve`).
    pub initial_scene: Option<String>,
    /// Denoise checkpoints with Intel OIDN where its library loads; false:
    /// always the built-in a-trous filter.
    pub oidn: bool,
}

impl Default for ServeConfig {
    fn default() -> Self {
        ServeConfig {
            data_dir: PathBuf::from("caustic-data"),
            max_upload_bytes: 512 << 20,
            token: None,
            adapter: AdapterChoice::Auto,
            limits: Limits::default(),
            max_running: 4,
            max_queue: 64,
            initial_scene: None,
            oidn: true,
        }
    }
}

/// State shared by every handler.
pub struct App {
    config: ServeConfig,
    registry: Arc<Registry>,
    status: Arc<SessionStatus>,
    commands: Mutex<std::sync::mpsc::Sender<Command>>,
    viewers: AtomicUsize,
    bytes_streamed: AtomicU64,
}

impl App {
    fn send(&self, command: Command) -> Result<(), ApiError> {
        self.commands
            .lock()
            .unwrap()
            .send(command)
            .map_err(|_| ApiError::unavailable("the render worker has stopped"))
    }
}

#[derive(OpenApi)]
#[openapi(
    info(title = "caustic", description = "GPU path-tracing render server"),
    paths(
        api::create_job,
        api::list_jobs,
        api::get_job,
        api::cancel_job,
        api::image_png,
        api::image_exr,
        stream_job
    ),
    components(schemas(JobInfo, JobSettings, JobState, error::ErrorBody, error::ErrorDetail))
)]
struct ApiDoc;

/// A running server: its address, and a way to stop it.
pub struct Server {
    pub addr: SocketAddr,
    shutdown: Option<tokio::sync::oneshot::Sender<()>>,
    task: tokio::task::JoinHandle<std::io::Result<()>>,
    worker: Option<std::thread::JoinHandle<()>>,
    app: Arc<App>,
}

impl Server {
    /// Starts serving on `listener` (bind port 0 for tests).
    pub async fn start(
        config: ServeConfig,
        listener: tokio::net::TcpListener,
    ) -> anyhow::Result<Server> {
        std::fs::create_dir_all(config.data_dir.join("jobs")).map_err(|e| {
            anyhow::anyhow!(
                "cannot create the data dir {}: {e}",
                config.data_dir.display()
            )
        })?;
        let registry = Arc::new(Registry::default());
        for (job, dir) in persist::load_finished(&config.data_dir) {
            *job.result_dir.lock().unwrap() = Some(dir);
            registry.insert(job);
        }
        let status = Arc::new(SessionStatus::default());
        let (tx, rx) = std::sync::mpsc::channel();
        let worker = worker::spawn(
            worker::WorkerConfig {
                adapter: config.adapter.clone(),
                max_running: config.max_running,
                data_dir: config.data_dir.clone(),
                oidn: config.oidn,
            },
            registry.clone(),
            status.clone(),
            rx,
        );
        let app = Arc::new(App {
            config,
            registry,
            status,
            commands: Mutex::new(tx),
            viewers: AtomicUsize::new(0),
            bytes_streamed: AtomicU64::new(0),
        });
        if let Some(scene) = app.config.initial_scene.clone() {
            let body = format!(r#"{{"scene": {scene}}}"#);
            let request = Request::builder()
                .method("POST")
                .header(header::CONTENT_TYPE, "application/json")
                .body(axum::body::Body::from(body))?;
            let response = api::create_job(State(app.clone()), request).await;
            if let Err(e) = response {
                anyhow::bail!("the initial scene was rejected: {}", e.detail.message);
            }
        }
        let router = router(app.clone());
        let addr = listener.local_addr()?;
        let (shutdown, on_shutdown) = tokio::sync::oneshot::channel::<()>();
        let task = tokio::spawn(async move {
            axum::serve(listener, router)
                .with_graceful_shutdown(async {
                    let _ = on_shutdown.await;
                })
                .await
        });
        tracing::info!("serving on http://{addr}");
        Ok(Server {
            addr,
            shutdown: Some(shutdown),
            task,
            worker: Some(worker),
            app,
        })
    }

    /// Stops accepting requests, lets the worker finish its pass, and returns.
    pub async fn stop(mut self) -> anyhow::Result<()> {
        if let Some(s) = self.shutdown.take() {
            let _ = s.send(());
        }
        let _ = self.app.send(Command::Shutdown);
        if let Some(worker) = self.worker.take() {
            tokio::task::spawn_blocking(move || worker.join())
                .await?
                .ok();
        }
        // Open WebSockets do not hold the shutdown up for long.
        let _ = tokio::time::timeout(std::time::Duration::from_secs(5), &mut self.task).await;
        Ok(())
    }
}

/// Serves until SIGINT or SIGTERM.
pub async fn serve(config: ServeConfig, addr: SocketAddr) -> anyhow::Result<()> {
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|e| anyhow::anyhow!("cannot listen on {addr}: {e}"))?;
    let server = Server::start(config, listener).await?;
    println!("caustic is serving on http://{}", server.addr);
    shutdown_signal().await;
    tracing::info!("shutting down");
    server.stop().await
}

async fn shutdown_signal() {
    let ctrl_c = tokio::signal::ctrl_c();
    #[cfg(unix)]
    {
        let mut term = tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate())
            .expect("SIGTERM handler");
        tokio::select! {
            _ = ctrl_c => {},
            _ = term.recv() => {},
        }
    }
    #[cfg(not(unix))]
    let _ = ctrl_c.await;
}

fn router(app: Arc<App>) -> Router {
    let api = Router::new()
        .route("/jobs", get(api::list_jobs).post(api::create_job))
        .route("/jobs/{id}", get(api::get_job).delete(api::cancel_job))
        .route("/jobs/{id}/image.png", get(api::image_png))
        .route("/jobs/{id}/image.exr", get(api::image_exr))
        .route("/jobs/{id}/stream", get(stream_job))
        .route("/openapi.json", get(openapi))
        .fallback(|| async { ApiError::not_found("no such API route") })
        .route_layer(middleware::from_fn_with_state(app.clone(), require_token))
        // Limits are enforced while reading (413 with a JSON body); this only
        // lifts axum's 2 MB default.
        .layer(axum::extract::DefaultBodyLimit::max(
            app.config.max_upload_bytes,
        ));
    Router::new()
        .nest("/api/v1", api)
        .route("/healthz", get(|| async { "ok" }))
        .route("/readyz", get(readyz))
        .route("/metrics", get(metrics))
        .merge(web::routes())
        .layer(tower_http::trace::TraceLayer::new_for_http())
        .with_state(app)
}

async fn require_token(State(app): State<Arc<App>>, request: Request, next: Next) -> Response {
    if let Some(token) = &app.config.token
        && !api::authorized(token, request.headers(), request.uri().query())
    {
        return ApiError::unauthorized().into_response();
    }
    next.run(request).await
}

#[utoipa::path(get, path = "/api/v1/jobs/{id}/stream", tag = "jobs",
    responses((status = 101, description = "WebSocket: JSON events as text, tiles as binary messages"), (status = 404, body = error::ErrorBody)))]
async fn stream_job(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
    Query(query): Query<std::collections::HashMap<String, String>>,
    ws: WebSocketUpgrade,
) -> Result<Response, ApiError> {
    let job = app
        .registry
        .get(&id)
        .ok_or_else(|| ApiError::not_found(format!("no job `{id}`")))?;
    let view = match query.get("view").map(String::as_str) {
        None | Some("raw") => stream::View::Raw,
        Some("denoised") => stream::View::Denoised,
        Some(other) => {
            return Err(
                ApiError::invalid(format!("view must be raw or denoised, not `{other}`"))
                    .with_field("view"),
            );
        }
    };
    Ok(ws.on_upgrade(move |socket| stream::viewer(socket, job, app, view)))
}

async fn openapi() -> Json<utoipa::openapi::OpenApi> {
    Json(ApiDoc::openapi())
}

async fn readyz(State(app): State<Arc<App>>) -> Response {
    let adapter = app.status.adapter.lock().unwrap().clone();
    let failure = app.status.failure.lock().unwrap().clone();
    let ready = app.status.ready.load(Ordering::SeqCst);
    let denoiser = app.status.denoiser.lock().unwrap().clone();
    let oidn = match app.status.oidn.lock().unwrap().clone() {
        Some(Ok(path)) => serde_json::json!({ "available": true, "library": path }),
        Some(Err(why)) => serde_json::json!({ "available": false, "reason": why }),
        None => serde_json::Value::Null,
    };
    let body = serde_json::json!({ "ready": ready, "adapter": adapter, "denoiser": denoiser, "oidn": oidn, "error": failure });
    let status = if ready {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (status, Json(body)).into_response()
}

async fn metrics(State(app): State<Arc<App>>) -> Response {
    use std::fmt::Write;
    let mut out = String::new();
    out.push_str("# HELP caustic_jobs Jobs by state.\n# TYPE caustic_jobs gauge\n");
    for (state, n) in app.registry.count_by_state() {
        let _ = writeln!(out, "caustic_jobs{{state=\"{state}\"}} {n}");
    }
    let rate: f64 = app
        .registry
        .list()
        .iter()
        .filter(|j| j.state == JobState::Running)
        .map(|j| j.samples_per_second)
        .sum();
    let _ = writeln!(
        out,
        "# HELP caustic_samples_per_second Pixel samples per second of running jobs.\n# TYPE caustic_samples_per_second gauge\ncaustic_samples_per_second {rate}"
    );
    let _ = writeln!(
        out,
        "# HELP caustic_samples_total Pixel samples rendered.\n# TYPE caustic_samples_total counter\ncaustic_samples_total {}",
        app.status.samples_total.load(Ordering::Relaxed)
    );
    let _ = writeln!(
        out,
        "# HELP caustic_queue_length Jobs waiting for the GPU.\n# TYPE caustic_queue_length gauge\ncaustic_queue_length {}",
        app.registry.queue_len()
    );
    let _ = writeln!(
        out,
        "# HELP caustic_stream_bytes_total Bytes sent to WebSocket viewers.\n# TYPE caustic_stream_bytes_total counter\ncaustic_stream_bytes_total {}",
        app.bytes_streamed.load(Ordering::Relaxed)
    );
    let _ = writeln!(
        out,
        "# HELP caustic_viewers Open WebSocket viewers.\n# TYPE caustic_viewers gauge\ncaustic_viewers {}",
        app.viewers.load(Ordering::Relaxed)
    );
    let adapter = app
        .status
        .adapter
        .lock()
        .unwrap()
        .clone()
        .unwrap_or_default()
        .replace('"', "'");
    let _ = writeln!(
        out,
        "# HELP caustic_gpu_info The GPU adapter of the render session.\n# TYPE caustic_gpu_info gauge\ncaustic_gpu_info{{adapter=\"{adapter}\"}} {}",
        u8::from(app.status.ready.load(Ordering::SeqCst))
    );
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], out).into_response()
}
