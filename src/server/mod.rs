//! The render server: axum over tokio, one render worker thread owning the
//! GPU (worker.rs), jobs shared through a registry (jobs.rs), REST handlers
//! (api.rs), the WebSocket tile stream (stream.rs), finished results on disk
//! (persist.rs) and the embedded web viewer (web.rs).

mod api;
mod api_doc;
mod body;
mod cache;
mod camera;
mod connections;
mod convergence;
mod devices;
mod error;
mod frame;
mod inspect;
mod jobs;
mod limits;
mod memory;
mod persist;
pub mod protocol;
mod remote;
mod restore;
mod source;
mod stream;
mod upload;
mod view;
mod web;
mod worker;

pub(crate) use api::prepare;
pub use connections::connection_limit;
pub use error::ApiError;
pub use jobs::{JobInfo, JobSettings, JobState};
pub use limits::Limits;
pub(crate) use upload::read_multipart;

use crate::render::AdapterChoice;
use axum::extract::{Path, Query, Request, State, WebSocketUpgrade};
use axum::http::{StatusCode, header};
use axum::middleware::{self, Next};
use axum::response::{IntoResponse, Response};
use axum::routing::{get, post};
use axum::{Json, Router};
use jobs::Registry;
use std::net::SocketAddr;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use worker::{Command, SessionStatus};

#[derive(Clone, Debug)]
pub struct ServeConfig {
    pub data_dir: PathBuf,
    pub max_upload_bytes: usize,
    pub token: Option<String>,
    pub adapter: AdapterChoice,
    /// Every GPU of the host: a device pool of these adapters (two or
    /// more; `adapter` is then unused).
    pub adapters: Vec<AdapterChoice>,
    pub limits: Limits,
    /// Jobs rendering at once, sharing the GPU pass by pass.
    pub max_running: usize,
    /// Jobs waiting beyond those; more are refused with 503.
    pub max_queue: usize,
    /// Memory the waiting jobs' prepared scenes may hold (geometry, texels,
    /// GPU layout); more is refused with 503.
    pub max_queued_bytes: u64,
    /// A scene to submit at start-up (the embedded default scene for `caustic serve`).
    pub initial_scene: Option<String>,
    /// Denoise checkpoints with Intel OIDN where its library loads; false:
    /// always the built-in a-trous filter.
    pub oidn: bool,
    /// Uploads read and parsed at once (each holds its body and scene).
    pub max_parsing: usize,
    /// Memory the scenes being parsed may take together, estimated from
    /// their bytes (api::Upload::parse_cost); an upload that alone needs
    /// more is refused with 413.
    pub max_parse_bytes: u64,
    /// Open HTTP connections; more are closed on arrival.
    pub max_connections: usize,
    /// Open WebSocket viewers; more are refused with 503.
    pub max_viewers: usize,
    /// How long a client may take to send a request's headers, and how long
    /// an idle keep-alive connection stays open.
    pub header_timeout: std::time::Duration,
    /// How long a client may take to send a request's body.
    pub body_timeout: std::time::Duration,
    /// How long one WebSocket send may stall before the viewer is dropped.
    pub viewer_send_timeout: std::time::Duration,
    /// Which finished jobs are kept (oldest removed first).
    pub retention: Retention,
    /// Decoded finished images kept in memory for viewers and downloads.
    pub result_cache_bytes: usize,
    /// Render every job on the cluster's workers (NATS JetStream).
    pub cluster: Option<crate::cluster::ClusterConfig>,
}

/// Limits on the finished jobs kept on disk; the oldest beyond any of them
/// are deleted with their files.
#[derive(Clone, Debug)]
pub struct Retention {
    pub max_jobs: usize,
    pub max_bytes: u64,
    pub max_age: Option<std::time::Duration>,
    /// How often the limits are applied.
    pub check_every: std::time::Duration,
}

impl Default for Retention {
    fn default() -> Self {
        Retention {
            max_jobs: 1000,
            max_bytes: 20 << 30,
            max_age: None,
            check_every: std::time::Duration::from_secs(30),
        }
    }
}

impl Default for ServeConfig {
    fn default() -> Self {
        ServeConfig {
            data_dir: PathBuf::from("caustic-data"),
            max_upload_bytes: 512 << 20,
            token: None,
            adapter: AdapterChoice::Auto,
            adapters: Vec::new(),
            limits: Limits::default(),
            max_running: 4,
            max_queue: 64,
            max_queued_bytes: 4 << 30,
            initial_scene: None,
            oidn: true,
            max_parsing: 2,
            max_parse_bytes: 4 << 30,
            max_connections: 1024,
            max_viewers: 256,
            header_timeout: std::time::Duration::from_secs(15),
            body_timeout: std::time::Duration::from_secs(120),
            viewer_send_timeout: std::time::Duration::from_secs(10),
            retention: Retention::default(),
            result_cache_bytes: 256 << 20,
            cluster: None,
        }
    }
}

impl ServeConfig {
    /// Memory for request bodies being read at once: `max_parsing` uploads
    /// of the largest size.
    pub fn upload_memory_bytes(&self) -> usize {
        self.max_parsing
            .max(1)
            .saturating_mul(self.max_upload_bytes)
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
    /// Permits to parse an upload (ServeConfig::max_parsing).
    parsing: tokio::sync::Semaphore,
    /// Parse memory in KiB (ServeConfig::max_parse_bytes).
    parse_memory: tokio::sync::Semaphore,
    /// Memory of request bodies being read.
    bodies: body::BodyBudget,
    /// Set on SIGTERM: new jobs are refused while running ones checkpoint.
    draining: AtomicBool,
    /// Wakes submissions in flight when the drain begins.
    drain: tokio::sync::Notify,
    /// Submissions between their first byte and their answer.
    submissions: AtomicUsize,
    /// Finished images decoded from disk, shared by viewers.
    results: Arc<cache::ResultCache>,
    connections: AtomicUsize,
    /// The cluster the jobs render on, with `--cluster`.
    remote: Option<Arc<remote::Remote>>,
}

impl App {
    /// Returns once the server drains (at once if it already does).
    async fn drained(&self) {
        let notified = self.drain.notified();
        tokio::pin!(notified);
        notified.as_mut().enable();
        if !self.draining.load(Ordering::SeqCst) {
            notified.await;
        }
    }

    fn send(&self, command: Command) -> Result<(), ApiError> {
        self.commands
            .lock()
            .unwrap()
            .send(command)
            .map_err(|_| ApiError::unavailable("the render worker has stopped"))
    }
}

/// A running server: its address, and a way to stop it.
pub struct Server {
    pub addr: SocketAddr,
    shutdown: tokio::sync::watch::Sender<bool>,
    task: tokio::task::JoinHandle<()>,
    housekeeping: tokio::task::JoinHandle<()>,
    disk_watch: tokio::task::JoinHandle<()>,
    worker: Option<std::thread::JoinHandle<()>>,
    saving: Arc<AtomicUsize>,
    app: Arc<App>,
    /// Routes the cluster's reports to the jobs (with `--cluster`).
    router: Option<tokio::task::JoinHandle<()>>,
    /// Held until the server has stopped.
    _data_dir_lock: persist::DataDirLock,
}

impl Server {
    /// Starts serving on `listener` (bind port 0 for tests). Jobs recorded in
    /// the data dir come back: finished ones as they were, queued and running
    /// ones queued again (running ones from their last checkpoint).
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
        let data_dir_lock = persist::lock_data_dir(&config.data_dir)?;
        memory::check_memory_plan(&config);
        let registry = Arc::new(Registry::default());
        let status = Arc::new(SessionStatus::default());
        let saving = Arc::new(AtomicUsize::new(0));
        let results = Arc::new(cache::ResultCache::new(config.result_cache_bytes));
        let remote = match &config.cluster {
            Some(c) => {
                let cluster = crate::cluster::Cluster::connect(c.clone()).await?;
                // The workers' consumer is made here, so that a worker needs
                // no right to create one (deploy/nats/caustic-permissions.conf).
                cluster.unit_consumer().await?;
                Some(remote::Remote::new(cluster))
            }
            None => None,
        };
        let (tx, rx) = std::sync::mpsc::channel();
        let worker = worker::spawn(
            worker::WorkerConfig {
                adapter: config.adapter.clone(),
                adapters: config.adapters.clone(),
                max_running: config.max_running,
                data_dir: config.data_dir.clone(),
                oidn: config.oidn,
                results: results.clone(),
                remote: remote.clone(),
            },
            registry.clone(),
            status.clone(),
            rx,
            saving.clone(),
        );
        let app = Arc::new(App {
            parsing: tokio::sync::Semaphore::new(config.max_parsing.max(1)),
            parse_memory: tokio::sync::Semaphore::new(api::parse_memory_units(
                config.max_parse_bytes,
            ) as usize),
            bodies: body::BodyBudget::new(config.upload_memory_bytes()),
            results,
            config,
            registry,
            status,
            commands: Mutex::new(tx),
            viewers: AtomicUsize::new(0),
            bytes_streamed: AtomicU64::new(0),
            draining: AtomicBool::new(false),
            drain: tokio::sync::Notify::new(),
            submissions: AtomicUsize::new(0),
            connections: AtomicUsize::new(0),
            remote: remote.clone(),
        });
        let restored = restore::restore_jobs(&app).await?;
        // After the restore: a report of a job not yet registered would be
        // taken for one of a job that ended.
        let report_router = remote.map(|r| tokio::spawn(r.route_reports(app.registry.clone())));
        if app.config.initial_scene.is_some() && restored > 0 {
            // Said where a user looks: the viewer shows the newest of them.
            println!(
                "the data directory {} holds {restored} jobs from before: the default scene is queued only into an empty one",
                app.config.data_dir.display()
            );
        }
        if let Some(scene) = app.config.initial_scene.clone()
            && restored == 0
        {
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
        let routes = router(app.clone());
        let addr = listener.local_addr()?;
        let (shutdown, on_shutdown) = tokio::sync::watch::channel(false);
        let task = tokio::spawn(connections::serve(
            listener,
            routes,
            app.clone(),
            on_shutdown.clone(),
        ));
        let housekeeping = tokio::spawn(restore::housekeeping(app.clone(), on_shutdown.clone()));
        let disk_watch = tokio::spawn(restore::watch_disk(app.clone(), on_shutdown));
        tracing::info!("serving on http://{addr}");
        Ok(Server {
            addr,
            shutdown,
            task,
            housekeeping,
            disk_watch,
            worker: Some(worker),
            saving,
            app,
            router: report_router,
            _data_dir_lock: data_dir_lock,
        })
    }

    /// The drain: stops accepting connections and jobs, lets the worker
    /// checkpoint its running jobs and finish writing results, then returns.
    /// Queued and running jobs stay recorded and resume on the next start.
    pub async fn stop(mut self) -> anyhow::Result<()> {
        self.app.draining.store(true, Ordering::SeqCst);
        self.app.status.stopping.store(true, Ordering::SeqCst);
        // Submissions in flight answer first (503, or 201 once recorded):
        // a job recorded after this would reach no worker.
        self.app.drain.notify_waiters();
        for _ in 0..200 {
            if self.app.submissions.load(Ordering::SeqCst) == 0 {
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
        let _ = self.shutdown.send(true);
        let _ = self.app.send(Command::Shutdown);
        if let Some(worker) = self.worker.take() {
            tokio::task::spawn_blocking(move || worker.join())
                .await?
                .ok();
        }
        // Results being written finish (OIDN's final denoise may hold one).
        for _ in 0..1200 {
            if self.saving.load(Ordering::SeqCst) == 0 {
                break;
            }
            tokio::time::sleep(std::time::Duration::from_millis(50)).await;
        }
        self.housekeeping.abort();
        self.disk_watch.abort();
        if let Some(router) = &self.router {
            router.abort();
        }
        // Open connections get a moment to finish; WebSockets are dropped.
        let _ = tokio::time::timeout(std::time::Duration::from_secs(5), &mut self.task).await;
        Ok(())
    }
}

/// Serves until SIGINT or SIGTERM, then drains (Server::stop).
pub async fn serve(config: ServeConfig, addr: SocketAddr) -> anyhow::Result<()> {
    let listener = tokio::net::TcpListener::bind(addr)
        .await
        .map_err(|e| anyhow::anyhow!("cannot listen on {addr}: {e}"))?;
    let server = Server::start(config, listener).await?;
    println!("caustic is serving on http://{}", server.addr);
    shutdown_signal().await;
    tracing::info!("shutting down: checkpointing running jobs");
    server.stop().await
}

/// SIGINT or SIGTERM.
pub(crate) async fn shutdown_signal() {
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
    let api =
        Router::new()
            .route(
                "/jobs",
                get(api::list_jobs).post(api::create_job).layer(
                    axum::extract::DefaultBodyLimit::max(app.config.max_upload_bytes),
                ),
            )
            .route(
                "/jobs/{id}",
                get(api::get_job)
                    .delete(api::delete_job)
                    .patch(camera::patch_job),
            )
            .route("/jobs/{id}/cancel", post(api::cancel_job))
            .route("/jobs/{id}/image.png", get(api::image_png))
            .route("/jobs/{id}/image.exr", get(api::image_exr))
            .route("/jobs/{id}/stream", get(stream_job))
            .route("/jobs/{id}/pixel", get(inspect::pixel))
            .route("/openapi.json", get(openapi))
            .fallback(|| async { ApiError::not_found("no such API route") })
            .method_not_allowed_fallback(|request: Request| async move {
                ApiError::method_not_allowed(format!(
                    "{} is not allowed on {}",
                    request.method(),
                    request.uri().path()
                ))
            })
            // Every route reads its body within its own limit (body.rs); this is
            // the limit of axum's extractors elsewhere.
            .layer(axum::extract::DefaultBodyLimit::max(body::SMALL_BODY_BYTES));
    // Every path under /api, routed or not, is authorised first: a 404
    // tells nothing to a client without the token.
    let api = Router::new()
        .nest("/v1", api)
        .fallback(|| async { ApiError::not_found("no such API route") })
        .layer(middleware::from_fn_with_state(app.clone(), require_token));
    Router::new()
        .nest("/api", api)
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
        let mut response = ApiError::unauthorized().into_response();
        // RFC 6750: a 401 names the scheme it wants.
        response.headers_mut().insert(
            header::WWW_AUTHENTICATE,
            header::HeaderValue::from_static("Bearer realm=\"caustic\""),
        );
        return response;
    }
    next.run(request).await
}

#[utoipa::path(get, path = "/api/v1/jobs/{id}/stream", tag = "jobs",
    params(("id" = String, Path, description = "The job's id (JobInfo.id)"),
           ("view" = Option<String>, Query, description = "`raw` (default) or `denoised`"),
           ("exposure" = Option<f32>, Query, description = "stops applied before the view transform"),
           ("tonemap" = Option<String>, Query, description = "neutral (default), aces, agx, clamp or error"),
           ("channel" = Option<String>, Query, description = "color (default), albedo, normal, depth or variance"),
           ("statistics" = Option<bool>, Query, description = "also send each frame's statistics"),
           ("window" = Option<u64>, Query, description = "bytes of tiles the viewer lets be in flight")),
    responses((status = 101, description = "WebSocket. Text messages are JSON events, each a `StreamEvent` (components.schemas: `progress`, `state`, `checkpoint`, `error` by `type`). Binary messages are tiles: a u32 little-endian length N, N bytes of JSON `TileHeader`, then the tile's PNG. A viewer may send `{\"type\":\"view\", \"exposure\", \"tonemap\", \"channel\", \"denoised\", \"statistics\", \"window\"}` (every tile comes again in that look) and, with a window, `{\"type\":\"ack\", \"bytes\"}`. A finished job's socket closes once its tiles are sent."),
              (status = 400, description = "Not a WebSocket upgrade request", body = error::ErrorBody),
              (status = 404, body = error::ErrorBody),
              (status = 422, description = "A malformed `view`, `tonemap` or `exposure`", body = error::ErrorBody),
              (status = 503, description = "--max-viewers viewers are connected already (Retry-After)", body = error::ErrorBody)))]
async fn stream_job(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
    Query(query): Query<std::collections::HashMap<String, String>>,
    ws: Result<WebSocketUpgrade, axum::extract::ws::rejection::WebSocketUpgradeRejection>,
) -> Result<Response, ApiError> {
    let job = app
        .registry
        .get(&id)
        .ok_or_else(|| ApiError::not_found(format!("no job `{id}`")))?;
    let view = view::ViewChoice::from_query(&query)
        .map_err(|(field, message)| ApiError::invalid(message).with_field(field))?;
    let ws = ws.map_err(|e| {
        ApiError::bad_request(format!(
            "a WebSocket upgrade is required: {}",
            e.body_text()
        ))
    })?;
    if app.viewers.load(Ordering::Relaxed) >= app.config.max_viewers {
        return Err(ApiError::busy(
            format!("{} viewers are connected already", app.config.max_viewers),
            10,
        ));
    }
    // Viewers send a few hundred bytes at most: a larger or unfinished
    // message cannot park memory (server::memory counts what is allowed).
    let ws = ws
        .max_message_size(stream::VIEWER_MESSAGE_BYTES)
        .max_frame_size(stream::VIEWER_MESSAGE_BYTES)
        .read_buffer_size(stream::VIEWER_READ_BUFFER_BYTES);
    Ok(ws.on_upgrade(move |socket| stream::viewer(socket, job, app, view)))
}

async fn openapi(State(app): State<Arc<App>>) -> Json<serde_json::Value> {
    Json(api_doc::document(&app.config))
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
    let cluster = app.remote.as_ref().map(
        |r| serde_json::json!({ "url": r.cluster.config.url, "connected": r.cluster.connected() }),
    );
    let ready = ready && app.remote.as_ref().is_none_or(|r| r.cluster.connected());
    let devices: Vec<serde_json::Value> = app
        .status
        .devices
        .lock()
        .unwrap()
        .iter()
        .map(|d| {
            serde_json::json!({
                "adapter": d.name,
                "lost": d.lost.load(Ordering::SeqCst),
                "units": d.units.load(Ordering::Relaxed),
                "films_read": d.films_read.load(Ordering::Relaxed),
                "samples": d.samples.load(Ordering::Relaxed),
                "samples_per_second": d.samples_per_second(),
            })
        })
        .collect();
    // A pool with every device lost renders nothing.
    let ready = ready && (devices.is_empty() || devices.iter().any(|d| d["lost"] == false));
    // Nothing accepted now could be recorded.
    let disk = app.status.disk_fault.lock().unwrap().clone();
    let ready = ready && disk.is_none();
    let body = serde_json::json!({ "ready": ready, "adapter": adapter, "adapters": devices, "denoiser": denoiser, "oidn": oidn, "cluster": cluster, "disk": disk, "error": failure });
    let status = if ready {
        StatusCode::OK
    } else {
        StatusCode::SERVICE_UNAVAILABLE
    };
    (status, Json(body)).into_response()
}

/// The device pool's adapters, by index (`--adapters`).
fn write_device_metrics(status: &SessionStatus, out: &mut String) {
    use std::fmt::Write;
    let devices = status.devices.lock().unwrap();
    if devices.is_empty() {
        return;
    }
    type Figure = fn(&devices::DeviceStatus) -> f64;
    let figures: [(&str, &str, &str, Figure); 5] = [
        (
            "caustic_adapter_samples_total",
            "counter",
            "Pixel samples an adapter of the device pool rendered.",
            |d| d.samples.load(Ordering::Relaxed) as f64,
        ),
        (
            "caustic_adapter_units_total",
            "counter",
            "Work units an adapter of the device pool rendered.",
            |d| d.units.load(Ordering::Relaxed) as f64,
        ),
        (
            "caustic_adapter_films_read_total",
            "counter",
            "Films an adapter read back (a segment's end or a viewer's copy).",
            |d| d.films_read.load(Ordering::Relaxed) as f64,
        ),
        (
            "caustic_adapter_samples_per_second",
            "gauge",
            "Pixel samples per second of an adapter's time rendering units.",
            |d| d.samples_per_second(),
        ),
        (
            "caustic_adapter_lost",
            "gauge",
            "1 once an adapter's device is lost (its units go to the others).",
            |d| u8::from(d.lost.load(Ordering::SeqCst)) as f64,
        ),
    ];
    for (name, kind, help, figure) in figures {
        let _ = writeln!(out, "# HELP {name} {help}\n# TYPE {name} {kind}");
        for (i, d) in devices.iter().enumerate() {
            let adapter = d.name.replace('"', "'");
            let _ = writeln!(
                out,
                "{name}{{index=\"{i}\",adapter=\"{adapter}\"}} {}",
                figure(d)
            );
        }
    }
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
        "# HELP caustic_results_unwritten Finished images waiting in memory for the disk.\n# TYPE caustic_results_unwritten gauge\ncaustic_results_unwritten {}",
        app.status.unwritten_results.load(Ordering::Relaxed)
    );
    let _ = writeln!(
        out,
        "# HELP caustic_disk_writable Whether the data directory can be written (its probe).\n# TYPE caustic_disk_writable gauge\ncaustic_disk_writable {}",
        u8::from(app.status.disk_fault.lock().unwrap().is_none())
    );
    let _ = writeln!(
        out,
        "# HELP caustic_memory_bound_bytes What the server's memory bounds add up to (server::memory).\n# TYPE caustic_memory_bound_bytes gauge\ncaustic_memory_bound_bytes {}",
        memory::MemoryPlan::of(&app.config).total()
    );
    let _ = writeln!(
        out,
        "# HELP caustic_request_body_bytes Bytes of request bodies held now (read or being read).\n# TYPE caustic_request_body_bytes gauge\ncaustic_request_body_bytes {}",
        app.bodies.in_use()
    );
    let _ = writeln!(
        out,
        "# HELP caustic_viewers Open WebSocket viewers.\n# TYPE caustic_viewers gauge\ncaustic_viewers {}",
        app.viewers.load(Ordering::Relaxed)
    );
    let _ = writeln!(
        out,
        "# HELP caustic_connections Open HTTP connections.\n# TYPE caustic_connections gauge\ncaustic_connections {}",
        app.connections.load(Ordering::Relaxed)
    );
    let _ = writeln!(
        out,
        "# HELP caustic_uploads_parsing Uploads being read or parsed.\n# TYPE caustic_uploads_parsing gauge\ncaustic_uploads_parsing {}",
        app.config.max_parsing.max(1) - app.parsing.available_permits()
    );
    let _ = writeln!(
        out,
        "# HELP caustic_result_cache_bytes Finished images held in memory.\n# TYPE caustic_result_cache_bytes gauge\ncaustic_result_cache_bytes {}",
        app.results.bytes()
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
    write_device_metrics(&app.status, &mut out);
    if let Some(remote) = &app.remote {
        remote.write_metrics(&mut out);
    }
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], out).into_response()
}
