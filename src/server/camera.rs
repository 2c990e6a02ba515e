//! `PATCH /api/v1/jobs/{id}` with `{"camera": ...}`: moves a queued or
//! running job's camera. The worker restarts the job's accumulation from
//! the new camera at its next pass (other jobs keep their turns); the
//! job's record keeps the camera, so the CLI renders the same image with
//! `--camera` and the record's `camera` as JSON.

use super::App;
use super::error::ApiError;
use super::jobs::{JobInfo, JobSettings};
use crate::scene::CameraSpec;
use axum::Json;
use axum::extract::{Path, Request, State};
use std::sync::Arc;

#[utoipa::path(patch, path = "/api/v1/jobs/{id}", tag = "jobs",
    params(("id" = String, Path, description = "The job's id (JobInfo.id)")),
    request_body(content = Object, description = "`{\"camera\": {position, look_at, up, vfov, aperture_radius, focus_distance}}` (the native scene format's camera), or `{\"camera\": null}` for the scene's own"),
    responses((status = 200, description = "The camera change is accepted; the job's `camera` says it", body = JobInfo),
              (status = 400, description = "The body is not JSON", body = super::error::ErrorBody),
              (status = 404, body = super::error::ErrorBody),
              (status = 408, description = "The body did not arrive within --body-timeout-s", body = super::error::ErrorBody),
              (status = 413, description = "A body over 64 KiB", body = super::error::ErrorBody),
              (status = 409, description = "The job has ended or renders on the cluster", body = super::error::ErrorBody),
              (status = 422, description = "A malformed camera, naming its key", body = super::error::ErrorBody)))]
pub async fn patch_job(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
    request: Request,
) -> Result<Json<JobInfo>, ApiError> {
    // Within the body timeout and at most a small body's bytes, before
    // anything else: an unknown job's PATCH costs no more than a known one's.
    let (body, _charge) = super::body::read_small(&app, request).await?;
    let job = app
        .registry
        .get(&id)
        .ok_or_else(|| ApiError::not_found(format!("no job `{id}`")))?;
    let value: serde_json::Value = serde_json::from_slice(&body)
        .map_err(|e| ApiError::bad_request(format!("the body is not JSON: {e}")))?;
    let Some(object) = value.as_object() else {
        return Err(ApiError::invalid(
            "the body must be a JSON object: {\"camera\": ...}",
        ));
    };
    if let Some(key) = object.keys().find(|k| *k != "camera") {
        let why = if JobSettings::KEYS.contains(&key.as_str()) {
            format!("`{key}` cannot change once a job is submitted (only `camera` can)")
        } else {
            format!(
                "unknown key `{key}`{}: the body is {{\"camera\": ...}}",
                crate::suggest::did_you_mean(key, &["camera"])
            )
        };
        return Err(ApiError::invalid(why).with_field(key.clone()));
    }
    let Some(requested) = object.get("camera") else {
        return Err(
            ApiError::invalid("nothing to change: the body has no `camera`").with_field("camera"),
        );
    };
    let info = job.info();
    if info.state.is_terminal() {
        return Err(ApiError::conflict(format!(
            "job `{id}` is {}: its camera can no longer move",
            info.state.as_str()
        )));
    }
    if app.remote.is_some() {
        return Err(ApiError::conflict(
            "this server renders on the cluster, whose units are fixed sample ranges of one view: cameras move only on jobs rendered here",
        ));
    }
    let camera = match requested {
        serde_json::Value::Null => job
            .scene_camera()
            .ok_or_else(|| ApiError::conflict(format!("job `{id}` has not been prepared yet")))?,
        spec => CameraSpec::from_value(spec.clone())
            .and_then(|s| s.to_camera())
            .map_err(|e| ApiError::invalid(format!("{e:#}")).with_field("camera"))?,
    };
    job.move_camera(camera.clone());
    // The answer shows the camera asked for; the worker records it once
    // the accumulation restarts (a restart before that keeps the old one).
    let mut answer = app.registry.info(&job);
    answer.camera = Some(CameraSpec::of(&camera));
    Ok(Json(answer))
}
