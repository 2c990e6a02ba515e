//! REST handlers of `/api/v1`: submitting, listing, reading and cancelling jobs.

use super::error::{ApiError, ErrorBody};
use super::jobs::{Job, JobInfo, JobSettings, JobState, QueueFull, new_job_id, unix_seconds};
use super::limits::{Limits, apply_settings, check_render, check_settings};
use super::upload::{self, Upload, json_upload, read_multipart};
use super::worker::{Command, Submission};
use super::{App, body, persist};
use crate::output::Tonemap;
use crate::render::{DEFAULT_BINDING_BYTES, LayoutOptions, RenderSettings, SceneLayout};
use crate::scene::assets::Uploads;
use crate::scene::budget::Budget;
use crate::scene::{SceneFormat, load_scene_within, validate};
use axum::Json;
use axum::extract::rejection::QueryRejection;
use axum::extract::{Path, Query, Request, State};
use axum::http::{HeaderMap, StatusCode, header};
use axum::response::{IntoResponse, Response};
use serde::Deserialize;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, SystemTime};
use tokio::sync::SemaphorePermit;

#[utoipa::path(post, path = "/api/v1/jobs", tag = "jobs",
    request_body(content(
            (upload::JsonSubmission = "application/json", example = json!({"scene": {"camera": {"position": [0, 1, 3.4], "look_at": [0, 1, 0], "vfov": 40}, "materials": {"white": {"type": "diffuse", "albedo": [0.7, 0.7, 0.7]}, "light": {"type": "emissive", "emission": [10, 10, 10]}}, "shapes": [{"type": "sphere", "center": [0, 1, 0], "radius": 0.5, "material": "white"}, {"type": "quad", "corner": [-0.5, 2, -0.5], "edge_u": [1, 0, 0], "edge_v": [0, 0, 1], "material": "light"}]}, "settings": {"width": 256, "height": 256, "spp": 64}})),
            (upload::MultipartSubmission = "multipart/form-data", example = json!({"scene": "(the bytes of model.gltf)", "settings": "{\"width\": 256, \"height\": 256, \"spp\": 64}", "model.bin": "(the bytes of model.bin)", "textures/wood.png": "(the bytes of textures/wood.png)"}))),
        description = "A scene with its settings: JSON, or multipart with the scene as a file part (.json, .gltf, .glb), an optional `settings` JSON part and a .gltf's external files as parts named by their relative URI"),
    responses(
        (status = 201, description = "Job created (Location header)", body = JobInfo),
        (status = 400, description = "A body that does not parse: malformed JSON or multipart", body = ErrorBody),
        (status = 408, description = "The body did not arrive within --body-timeout-s", body = ErrorBody),
        (status = 413, description = "Upload over --max-upload-mb, or its parse over --max-parse-mb", body = ErrorBody),
        (status = 415, description = "Neither JSON nor multipart", body = ErrorBody),
        (status = 422, description = "The body parsed, but its scene (any bytes that are no scene caustic reads, a truncated GLB, a missing file, a value out of range) or settings are invalid; `field` names the culprit", body = ErrorBody),
        (status = 503, description = "Queue full or no GPU session", body = ErrorBody)))]
pub async fn create_job(
    State(app): State<Arc<App>>,
    request: Request,
) -> Result<Response, ApiError> {
    if let Some(why) = app.status.failure.lock().unwrap().clone() {
        return Err(ApiError::unavailable(format!("no GPU session: {why}")));
    }
    if app.draining.load(Ordering::SeqCst) {
        return Err(ApiError::busy("the server is shutting down", 10));
    }
    // An early refusal that saves reading the body; the binding check is
    // the atomic one at enqueueing.
    if app.registry.queue_len() >= app.config.max_queue {
        return Err(queue_full(&app));
    }
    let _in_flight = InFlight::count(&app);
    // A drain answers a submission still being read or parsed at once
    // instead of leaving it to the exit; one being recorded is not cut.
    let ready = tokio::select! {
        ready = read_and_prepare(&app, request) => ready?,
        _ = app.drained() => return Err(ApiError::busy("the server is shutting down", 10)),
    };
    if app.draining.load(Ordering::SeqCst) {
        return Err(ApiError::busy("the server is shutting down", 10));
    }
    accept(&app, ready).await
}

/// A submission parsed, prepared and (on the cluster) stored: what is left
/// is to record and queue it.
struct Ready {
    prepared: Prepared,
    job_settings: JobSettings,
    scene_bytes: Arc<Vec<u8>>,
    files: Arc<Uploads>,
    digest: Option<String>,
}

/// A submission between its first byte and its answer (Server::stop waits
/// for none to be left).
struct InFlight<'a>(&'a App);

impl<'a> InFlight<'a> {
    fn count(app: &'a App) -> Self {
        app.submissions.fetch_add(1, Ordering::SeqCst);
        InFlight(app)
    }
}

impl Drop for InFlight<'_> {
    fn drop(&mut self) {
        self.0.submissions.fetch_sub(1, Ordering::SeqCst);
    }
}

async fn read_and_prepare(app: &Arc<App>, request: Request) -> Result<Ready, ApiError> {
    // The body is read before any parse permit is taken (a client that
    // trickles it holds only its bytes, charged to the body budget).
    let (request, _body_charge) = body::metered(app, request);
    let content_type = request
        .headers()
        .get(header::CONTENT_TYPE)
        .and_then(|v| v.to_str().ok())
        .unwrap_or("")
        .to_ascii_lowercase();
    let reading = async {
        if content_type.starts_with("application/json") {
            json_upload(app, request).await
        } else if content_type.starts_with("multipart/form-data") {
            read_multipart(request, app.config.max_upload_bytes).await
        } else {
            Err(ApiError::unsupported_media_type(format!(
                "send application/json or multipart/form-data, not `{content_type}`"
            )))
        }
    };
    let upload = body::within_timeout(app, reading).await?;
    let _parsing = parse_permit(app, &upload).await?;
    let mut job_settings: JobSettings = match upload.settings {
        None => JobSettings::default(),
        Some(v) => serde_path_to_error::deserialize(v).map_err(|e| {
            let field = format!("settings.{}", e.path());
            ApiError::invalid(format!("{field}: {}", e.inner())).with_field(field)
        })?,
    };
    // A set of sample counts: the order they are given in does not matter.
    if let Some(c) = &mut job_settings.checkpoints {
        c.sort_unstable();
    }
    check_settings(&job_settings)?;
    if app.remote.is_some() && job_settings.noise_threshold.is_some() {
        // Work units are sample ranges of every pixel, merged by range.
        return Err(ApiError::invalid(
            "settings.noise_threshold: adaptive sampling is not available for cluster jobs",
        )
        .with_field("settings.noise_threshold"));
    }
    let limits = app.config.limits.clone();
    let (scene_bytes, files) = (Arc::new(upload.scene), Arc::new(upload.files));
    let (bytes, assets, for_prepare) = (scene_bytes.clone(), files.clone(), job_settings.clone());
    let prepared =
        tokio::task::spawn_blocking(move || prepare(&limits, &bytes, &assets, &for_prepare))
            .await
            .map_err(|e| ApiError::internal(format!("scene preparation panicked: {e}")))??;
    // A buffer over the device's binding would fail the job at its start.
    let binding = app.status.device_binding.lock().unwrap().clone();
    if let Some((max, adapter)) = binding {
        prepared
            .layout
            .check_binding(max, &adapter)
            .map_err(|e| ApiError::invalid(format!("{e:#}")).with_field("scene"))?;
    }

    // A cluster job's scene goes to the object store before it is accepted.
    let digest = match &app.remote {
        Some(remote) => Some(
            remote
                .store_submission(&scene_bytes, &files)
                .await
                .map_err(|e| {
                    ApiError::busy(format!("the cluster cannot store the scene: {e:#}"), 10)
                })?,
        ),
        None => None,
    };
    Ok(Ready {
        prepared,
        job_settings,
        scene_bytes,
        files,
        digest,
    })
}

/// Records `ready` durably, queues it and answers 201.
async fn accept(app: &Arc<App>, ready: Ready) -> Result<Response, ApiError> {
    let Ready {
        prepared,
        job_settings,
        scene_bytes,
        files,
        digest,
    } = ready;
    let id = new_job_id();
    let info = JobInfo {
        id: id.clone(),
        state: JobState::Queued,
        queue_position: None,
        width: prepared.settings.width,
        height: prepared.settings.height,
        spp_done: 0,
        spp_target: prepared.settings.spp,
        elapsed_ms: 0,
        samples_per_second: 0.0,
        scene_format: format_name(prepared.format).into(),
        error: None,
        warnings: prepared.warnings.clone(),
        variants: prepared
            .scene
            .variant_names()
            .into_iter()
            .map(str::to_owned)
            .collect(),
        denoiser: None,
        denoised_spp: None,
        adaptive: None,
        integrator: None,
        camera: Some(crate::scene::CameraSpec::of(&prepared.scene.camera)),
        camera_moves: 0,
        workers: Vec::new(),
        convergence: Vec::new(),
        unwritten: None,
        created: unix_seconds(SystemTime::now()),
        settings: job_settings.clone(),
    };
    // Recorded durably before it is accepted: a restart from here on runs it.
    let dir = persist::job_dir(&app.config.data_dir, &id);
    let (record_dir, record_info) = (dir.clone(), info.clone());
    tokio::task::spawn_blocking(move || {
        let recorded = persist::record_new(&record_dir, &record_info, &scene_bytes, &files);
        if recorded.is_err() {
            let _ = std::fs::remove_dir_all(&record_dir);
        }
        recorded
    })
    .await
    .map_err(|e| ApiError::internal(e.to_string()))?
    // Not the client's fault, and maybe passing (a full disk): retry later.
    // The server's paths stay in its log.
    .map_err(|e| {
        tracing::error!(job = %id, "recording the job: {e:#}");
        ApiError::busy(
            format!("the job could not be recorded: {}", persist::fault(&e)),
            60,
        )
    })?;
    let job = Job::durable(info, dir.clone());
    let bytes = prepared.memory_bytes();
    let queued = app.registry.try_enqueue(
        job.clone(),
        bytes,
        app.config.max_queue,
        app.config.max_queued_bytes,
    );
    if let Err(full) = queued {
        let _ = tokio::fs::remove_dir_all(&dir).await;
        return Err(match full {
            QueueFull::Jobs => queue_full(app),
            QueueFull::Bytes(queued) => ApiError::busy(
                format!(
                    "the queued scenes hold {} MiB; this one needs {} MiB more than the {} MiB the queue may hold",
                    queued >> 20,
                    bytes >> 20,
                    app.config.max_queued_bytes >> 20
                ),
                30,
            ),
        });
    }
    app.send(Command::Submit(Box::new(
        Submission::new(job.clone(), prepared, &job_settings, None).on_cluster(digest),
    )))?;
    tracing::info!(job = %id, "job queued");
    let location = format!("/api/v1/jobs/{id}");
    Ok((
        StatusCode::CREATED,
        [(header::LOCATION, location)],
        Json(app.registry.info(&job)),
    )
        .into_response())
}

/// How long a submission waits for a free parser before a 503.
const PARSE_WAIT: Duration = Duration::from_secs(10);

/// The permits to parse `upload`: one of `max_parsing`, and its estimated
/// parse memory from `max_parse_bytes` (413 when it alone is more).
async fn parse_permit<'a>(
    app: &'a App,
    upload: &Upload,
) -> Result<(SemaphorePermit<'a>, SemaphorePermit<'a>), ApiError> {
    let cost = upload.parse_cost();
    let budget = app.config.max_parse_bytes;
    if cost > budget {
        return Err(ApiError::too_large(format!(
            "parsing this upload of {} MiB takes about {} MiB; the server parses at most {} MiB at once (--max-parse-mb)",
            upload.bytes() >> 20,
            cost >> 20,
            budget >> 20
        ))
        .with_field("scene"));
    }
    let busy = || {
        ApiError::busy(
            format!(
                "{} uploads are being parsed; try again shortly",
                app.config.max_parsing
            ),
            5,
        )
    };
    let count = tokio::time::timeout(PARSE_WAIT, app.parsing.acquire())
        .await
        .map_err(|_| busy())?
        .expect("the semaphore is never closed");
    let memory = tokio::time::timeout(
        PARSE_WAIT,
        app.parse_memory.acquire_many(parse_memory_units(cost)),
    )
    .await
    .map_err(|_| busy())?
    .expect("the semaphore is never closed");
    Ok((count, memory))
}

/// The parse-memory semaphore counts KiB (its permits are u32 per acquire).
pub(super) fn parse_memory_units(bytes: u64) -> u32 {
    bytes.div_ceil(1024).min(u32::MAX as u64) as u32
}

fn queue_full(app: &App) -> ApiError {
    ApiError::busy(
        format!("the queue is full ({} jobs waiting)", app.config.max_queue),
        30,
    )
}

/// A submission parsed, validated against the limits and laid out for the
/// GPU: everything that can refuse it has run.
pub struct Prepared {
    pub scene: crate::scene::Scene,
    pub format: SceneFormat,
    pub settings: RenderSettings,
    pub layout: SceneLayout,
    /// The loader's warnings and what would render black.
    pub warnings: Vec<crate::scene::Warning>,
}

impl Prepared {
    /// What the prepared job holds in memory while it waits: the scene's
    /// geometry and texels and its GPU layout.
    pub fn memory_bytes(&self) -> u64 {
        self.scene.memory_bytes() + self.layout.memory_bytes()
    }
}

/// Parses and checks a submission (blocking: run it off the async threads).
/// The same steps serve new jobs and jobs restored after a restart.
pub fn prepare(
    limits: &Limits,
    scene_bytes: &[u8],
    files: &Uploads,
    job_settings: &JobSettings,
) -> Result<Prepared, ApiError> {
    let budget = Budget::texels(limits.max_texture_bytes);
    let (mut scene, format) =
        load_scene_within(scene_bytes, files, &budget).map_err(scene_error)?;
    if let Some(camera) = &job_settings.camera {
        scene
            .select_camera(camera)
            .map_err(|e| ApiError::invalid(format!("{e:#}")).with_field("settings.camera"))?;
    }
    if let Some(variant) = &job_settings.variant {
        scene
            .select_variant(variant)
            .map_err(|e| ApiError::invalid(format!("{e:#}")).with_field("settings.variant"))?;
    }
    if let Some(lighting) = job_settings.lighting {
        scene.set_lighting(lighting);
    }
    let mut settings = RenderSettings::for_scene(&scene);
    apply_settings(&mut settings, job_settings);
    check_render(limits, &settings)?;
    scene.frame_for_aspect(settings.width as f64 / settings.height as f64);
    // Memory is what the limit protects: shared meshes are stored once.
    if scene.stored_triangle_count() > limits.max_triangles {
        return Err(ApiError::invalid(format!(
            "the scene has {} triangles, the server accepts at most {}",
            scene.stored_triangle_count(),
            limits.max_triangles
        ))
        .with_field("scene"));
    }
    // The device is not known here: laid out for the binding size every
    // adapter offers (RenderJob::from_layout lays it out again where the
    // device's differs and that changes the textures).
    let options = LayoutOptions::for_settings(&settings, DEFAULT_BINDING_BYTES);
    let layout = crate::render::lay_out(&scene, &options)
        .map_err(|e| ApiError::invalid(format!("{e:#}")).with_field("scene"))?;
    let mut warnings = scene.warnings.clone();
    warnings.extend(validate::emptiness_warnings(
        &scene,
        (settings.width, settings.height),
        None,
    ));
    let unread = files.unread();
    if !unread.is_empty() {
        warnings.push(crate::scene::Warning::new(
            crate::scene::WarningKind::UnusedUpload,
            format!(
                "uploaded parts the scene does not use: {}",
                unread.join(", ")
            ),
        ));
    }
    Ok(Prepared {
        scene,
        format,
        settings,
        layout,
        warnings,
    })
}

fn format_name(f: SceneFormat) -> &'static str {
    match f {
        SceneFormat::Native => "caustic",
        SceneFormat::Cis565 => "cis565",
        SceneFormat::Gltf => "gltf",
        SceneFormat::Mesh => "mesh",
    }
}

/// A scene that fails to load: over the memory budget 413, else 422 (the
/// request itself parsed: a part or value that is no scene caustic reads,
/// a truncated GLB, a missing file, a value out of range, each named).
fn scene_error(e: anyhow::Error) -> ApiError {
    let message = format!("{e:#}");
    if e.downcast_ref::<crate::scene::budget::OverBudget>()
        .is_some()
    {
        return ApiError::too_large(message).with_field("scene");
    }
    ApiError::invalid(message).with_field("scene")
}

fn job_or_404(app: &App, id: &str) -> Result<Arc<Job>, ApiError> {
    app.registry
        .get(id)
        .ok_or_else(|| ApiError::not_found(format!("no job `{id}`")))
}

#[utoipa::path(get, path = "/api/v1/jobs", tag = "jobs", responses((status = 200, body = [JobInfo])))]
pub async fn list_jobs(State(app): State<Arc<App>>) -> Json<Vec<JobInfo>> {
    Json(app.registry.list())
}

#[utoipa::path(get, path = "/api/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "The job's id (JobInfo.id)")),
    responses((status = 200, body = JobInfo), (status = 404, body = ErrorBody)))]
pub async fn get_job(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
) -> Result<Json<JobInfo>, ApiError> {
    let job = job_or_404(&app, &id)?;
    Ok(Json(app.registry.info(&job)))
}

#[utoipa::path(post, path = "/api/v1/jobs/{id}/cancel", tag = "jobs",
    params(("id" = String, Path, description = "The job's id (JobInfo.id)")),
    responses((status = 200, description = "The job is cancelled (it stays listed, with its image so far); one that had ended is as it was", body = JobInfo),
              (status = 404, body = ErrorBody),
              (status = 503, description = "The cancel could not be recorded (the server's disk); the job goes on", body = ErrorBody)))]
pub async fn cancel_job(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
) -> Result<Json<JobInfo>, ApiError> {
    let job = job_or_404(&app, &id)?;
    cancel(&app, &job, &id).await?;
    Ok(Json(app.registry.info(&job)))
}

#[utoipa::path(delete, path = "/api/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "The job's id (JobInfo.id)")),
    responses((status = 204, description = "The job is gone with its files (a queued or running one is cancelled first); its id answers 404 from now on"),
              (status = 404, body = ErrorBody),
              (status = 503, description = "The cancel could not be recorded (the server's disk); the job goes on", body = ErrorBody)))]
pub async fn delete_job(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
) -> Result<StatusCode, ApiError> {
    let job = job_or_404(&app, &id)?;
    // Recorded as cancelled first: a crash while its folder is removed
    // leaves a cancelled job, never one that renders again.
    cancel(&app, &job, &id).await?;
    let app = app.clone();
    tokio::task::spawn_blocking(move || super::restore::remove_job(&app, &id))
        .await
        .map_err(|e| ApiError::internal(e.to_string()))?;
    Ok(StatusCode::NO_CONTENT)
}

/// Cancels a queued or running job once its record says so (a restart
/// must not undo a cancel the API reported); an ended job is left as it is.
async fn cancel(app: &App, job: &Arc<Job>, id: &str) -> Result<(), ApiError> {
    let cancel = job.clone();
    let moved = tokio::task::spawn_blocking(move || cancel.cancel_recorded())
        .await
        .map_err(|e| ApiError::internal(e.to_string()))?
        .map_err(|e| {
            tracing::error!(job = %id, "recording the cancel: {e:#}");
            ApiError::busy(
                format!(
                    "the cancel could not be recorded ({}); the job goes on",
                    persist::fault(&e)
                ),
                30,
            )
        })?;
    if moved {
        app.registry.dequeue(id);
        app.send(Command::Cancel(id.to_owned()))?;
    }
    Ok(())
}

#[derive(Clone, Copy)]
enum ImageKind {
    Png,
    Exr,
}

/// `?denoised=true` asks for the newest denoised checkpoint (other query
/// keys, such as a browser's `token`, are ignored here).
#[derive(Deserialize, Default)]
pub struct ImageQuery {
    #[serde(default)]
    denoised: bool,
}

async fn image(app: &App, id: &str, kind: ImageKind, denoised: bool) -> Result<Response, ApiError> {
    let job = job_or_404(app, id)?;
    match job.state() {
        JobState::Failed => {
            return Err(ApiError::conflict(format!(
                "job `{id}` failed: it has no image"
            )));
        }
        JobState::Cancelled
            if job.frame().is_none() && job.result_dir.lock().unwrap().is_none() =>
        {
            return Err(ApiError::conflict(format!(
                "job `{id}` was cancelled before its first image"
            )));
        }
        _ => {}
    }
    let (file, mime) = match (kind, denoised) {
        (ImageKind::Png, false) => (persist::PNG, "image/png"),
        (ImageKind::Exr, false) => (persist::EXR, "image/x-exr"),
        (ImageKind::Png, true) => (persist::DENOISED_PNG, "image/png"),
        (ImageKind::Exr, true) => (persist::DENOISED_EXR, "image/x-exr"),
    };
    let dir = job.result_dir.lock().unwrap().clone();
    let in_memory = if denoised {
        job.denoised()
    } else {
        job.frame()
    };
    // A finished job's files are the result (encoded once, at the end).
    if denoised && in_memory.is_none() && dir.as_ref().is_none_or(|d| !d.join(file).exists()) {
        return Err(ApiError::conflict(format!(
            "job `{id}` has no denoised checkpoint yet"
        )));
    }
    let bytes = match (dir, in_memory) {
        (Some(dir), _) => tokio::fs::read(dir.join(file))
            .await
            .map_err(|e| ApiError::internal(format!("reading the result: {e}")))?,
        (None, Some(frame)) => tokio::task::spawn_blocking(move || encode(&frame.image, kind))
            .await
            .map_err(|e| ApiError::internal(e.to_string()))??,
        (None, None) => {
            return Err(ApiError::conflict(format!(
                "job `{id}` has no image yet (it is queued)"
            )));
        }
    };
    Ok((
        [
            (header::CONTENT_TYPE, mime),
            (header::CACHE_CONTROL, "no-store"),
        ],
        bytes,
    )
        .into_response())
}

fn encode(image: &crate::output::Image, kind: ImageKind) -> Result<Vec<u8>, ApiError> {
    match kind {
        ImageKind::Png => Ok(super::jobs::encode_png_fast(
            &image.to_srgb8(0.0, Tonemap::default()),
        )),
        ImageKind::Exr => image
            .encode_exr()
            .map_err(|e| ApiError::internal(format!("{e:#}"))),
    }
}

#[utoipa::path(get, path = "/api/v1/jobs/{id}/image.png", tag = "jobs",
    params(("id" = String, Path, description = "The job's id (JobInfo.id)"),
           ("denoised" = Option<bool>, Query, description = "the newest denoised checkpoint instead")),
    responses((status = 200, description = "Current accumulation, tonemapped sRGB", content_type = "image/png"),
              (status = 400, description = "A malformed query (`denoised` not true or false)", body = ErrorBody),
              (status = 404, body = ErrorBody), (status = 409, description = "Failed, or no image yet", body = ErrorBody)))]
pub async fn image_png(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
    query: Result<Query<ImageQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    image(&app, &id, ImageKind::Png, image_query(query)?.denoised).await
}

#[utoipa::path(get, path = "/api/v1/jobs/{id}/image.exr", tag = "jobs",
    params(("id" = String, Path, description = "The job's id (JobInfo.id)"),
           ("denoised" = Option<bool>, Query, description = "the newest denoised checkpoint instead")),
    responses((status = 200, description = "Current accumulation, linear radiance", content_type = "image/x-exr"),
              (status = 400, description = "A malformed query (`denoised` not true or false)", body = ErrorBody),
              (status = 404, body = ErrorBody), (status = 409, body = ErrorBody)))]
pub async fn image_exr(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
    query: Result<Query<ImageQuery>, QueryRejection>,
) -> Result<Response, ApiError> {
    image(&app, &id, ImageKind::Exr, image_query(query)?.denoised).await
}

/// A malformed query (`?denoised=maybe`) is a 400 with the usual JSON body.
fn image_query(query: Result<Query<ImageQuery>, QueryRejection>) -> Result<ImageQuery, ApiError> {
    query.map(|Query(q)| q).map_err(|e| {
        ApiError::bad_request(format!("the query string: {}", e.body_text())).with_field("denoised")
    })
}

/// Bearer token check for `/api/` routes (header, or `?token=` for browsers' WebSockets).
pub fn authorized(expected: &str, headers: &HeaderMap, query: Option<&str>) -> bool {
    // RFC 9110: the scheme is case-insensitive, followed by one or more spaces.
    let header_ok = headers
        .get(header::AUTHORIZATION)
        .and_then(|v| v.to_str().ok())
        .and_then(|v| v.split_once(' '))
        .filter(|(scheme, _)| scheme.eq_ignore_ascii_case("bearer"))
        .is_some_and(|(_, t)| constant_time_eq(t.trim_start().as_bytes(), expected.as_bytes()));
    // The query is percent-decoded: a browser encodes a token's `+`, `/` or `=`.
    let query_ok = query.is_some_and(|q| {
        form_urlencoded::parse(q.as_bytes())
            .any(|(k, v)| k == "token" && constant_time_eq(v.as_bytes(), expected.as_bytes()))
    });
    header_ok || query_ok
}

fn constant_time_eq(a: &[u8], b: &[u8]) -> bool {
    a.len() == b.len() && a.iter().zip(b).fold(0u8, |acc, (x, y)| acc | (x ^ y)) == 0
}
