//! `GET /api/v1/jobs/{id}/pixel?x=&y=`: one pixel of a job's image as the
//! film has it (the viewer's inspector): the linear estimate, its standard
//! error, its samples and the AOVs where the frame has its planes.

use super::App;
use super::error::ApiError;
use super::jobs::{Frame, JobState};
use axum::Json;
use axum::extract::{Path, Query, State};
use serde::Serialize;
use std::collections::HashMap;
use std::sync::Arc;

/// A pixel of the newest published frame.
#[derive(Debug, Serialize, utoipa::ToSchema)]
pub struct PixelValue {
    pub x: u32,
    pub y: u32,
    /// Linear radiance, the mean of the pixel's samples.
    pub rgb: [f32; 3],
    /// Standard error of that mean per channel (null where the frame was
    /// published without the film's planes; a running job publishes them
    /// from its next frame on, once asked).
    pub standard_error: Option<[f32; 3]>,
    /// Samples of this pixel (adaptive sampling stops some early).
    pub spp: u32,
    pub albedo: Option<[f32; 3]>,
    pub normal: Option<[f32; 3]>,
    pub depth: Option<f32>,
    /// Samples per pixel of the frame the value comes from.
    pub frame_spp: u32,
    pub denoised: bool,
}

#[utoipa::path(get, path = "/api/v1/jobs/{id}/pixel", tag = "jobs",
    params(("id" = String, Path, description = "The job's id (JobInfo.id)"),
           ("x" = u32, Query, description = "column, from the left"), ("y" = u32, Query, description = "row, from the top"),
           ("denoised" = Option<bool>, Query, description = "the newest denoised checkpoint instead")),
    responses((status = 200, body = PixelValue), (status = 404, body = super::error::ErrorBody),
              (status = 409, description = "Failed, or no image yet", body = super::error::ErrorBody),
              (status = 422, description = "x or y outside the image, or malformed", body = super::error::ErrorBody)))]
pub async fn pixel(
    State(app): State<Arc<App>>,
    Path(id): Path<String>,
    Query(query): Query<HashMap<String, String>>,
) -> Result<Json<PixelValue>, ApiError> {
    let job = app
        .registry
        .get(&id)
        .ok_or_else(|| ApiError::not_found(format!("no job `{id}`")))?;
    let coordinate = |key: &'static str| -> Result<u32, ApiError> {
        let v = query.get(key).ok_or_else(|| {
            ApiError::invalid(format!("`{key}` (the pixel's {key}) is required")).with_field(key)
        })?;
        v.parse().map_err(|_| {
            ApiError::invalid(format!("`{key}` must be a whole number, not `{v}`")).with_field(key)
        })
    };
    let (x, y) = (coordinate("x")?, coordinate("y")?);
    let denoised = match query.get("denoised").map(String::as_str) {
        None | Some("false") => false,
        Some("true") => true,
        Some(other) => {
            return Err(ApiError::invalid(format!(
                "`denoised` must be true or false, not `{other}`"
            ))
            .with_field("denoised"));
        }
    };
    if job.state() == JobState::Failed {
        return Err(ApiError::conflict(format!(
            "job `{id}` failed: it has no image"
        )));
    }
    job.ask_for_planes();
    let in_memory = if denoised {
        job.denoised()
    } else {
        job.frame()
    };
    let (frame, denoised) = match in_memory {
        Some(f) => (f, denoised),
        None => super::stream::stored_frame(&app, &job, denoised)
            .await
            .ok_or_else(|| match denoised {
                true => ApiError::conflict(format!("job `{id}` has no denoised checkpoint yet")),
                false => ApiError::conflict(format!("job `{id}` has no image yet")),
            })?,
    };
    value_at(&frame, x, y, denoised).map(Json)
}

fn value_at(frame: &Frame, x: u32, y: u32, denoised: bool) -> Result<PixelValue, ApiError> {
    let (w, h) = (frame.image.width, frame.image.height);
    for (key, v, size) in [("x", x, w), ("y", y, h)] {
        if v >= size {
            return Err(
                ApiError::invalid(format!("`{key}` = {v} is outside the {w}x{h} image"))
                    .with_field(key),
            );
        }
    }
    let i = (y * w + x) as usize;
    let planes = frame.planes.as_ref();
    Ok(PixelValue {
        x,
        y,
        rgb: frame.image.pixels[i],
        standard_error: planes.map(|p| p.variance[i].map(|v| v.max(0.0).sqrt())),
        spp: planes.map_or(frame.spp, |p| p.samples[i]),
        albedo: planes.map(|p| p.albedo[i]),
        normal: planes.map(|p| p.normal[i]),
        depth: planes.map(|p| p.depth[i]),
        frame_spp: frame.spp,
        denoised,
    })
}
