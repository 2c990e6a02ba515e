//! A submission's body as it arrives: JSON (`{"scene", "settings"}`) or
//! multipart (a `scene` part, a `settings` part, a .gltf's files), read
//! into an `Upload` with what parsing it will cost; the API document's
//! schemas of both bodies.

use super::error::ApiError;
use super::jobs::JobSettings;
use super::{App, body};
use crate::scene::assets::{Uploads, confined_path};
use axum::extract::{FromRequest, Multipart, Request};
use axum::http::StatusCode;
use serde::Deserialize;

/// `POST /api/v1/jobs` as `application/json`. The scene stays text (a
/// borrowed raw value): the loader parses it once, typed, instead of a JSON
/// tree of the whole body being built first.
#[derive(Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JsonSubmission<'a> {
    /// A native or CIS 565 scene (scenes/caustic-scene.schema.json).
    #[serde(borrow)]
    #[schema(value_type = Object)]
    scene: &'a serde_json::value::RawValue,
    #[schema(value_type = Option<JobSettings>)]
    settings: Option<serde_json::Value>,
}

/// `POST /api/v1/jobs` as `multipart/form-data`: read part by part
/// (read_multipart), so this type only describes it.
#[derive(utoipa::ToSchema)]
#[expect(dead_code, reason = "the API document's schema of a multipart body")]
pub struct MultipartSubmission {
    /// The scene file: .json (native or CIS 565), .gltf or .glb.
    #[schema(value_type = String, format = Binary)]
    scene: Vec<u8>,
    /// The job's settings as JSON text.
    #[schema(value_type = Option<JobSettings>)]
    settings: Option<String>,
    // The scene's files, each a part named by its relative URI
    // (`textures/wood.png`), are the schema's additionalProperties
    // (api_doc.rs).
}

/// The parts of a submission before validation.
pub(crate) struct Upload {
    pub scene: Vec<u8>,
    pub settings: Option<serde_json::Value>,
    pub files: Uploads,
}

/// Memory a parse and layout take per byte of JSON text (a scene's numbers
/// become typed values, meshes, the BVH; measured in docs/benchmarks.md,
/// "Parse memory").
pub(super) const JSON_PARSE_FACTOR: u64 = 20;
/// The same per byte of binary data (GLB and .bin buffers, images, whose
/// decoded texels the texture budget bounds besides).
pub(super) const BINARY_PARSE_FACTOR: u64 = 12;

impl Upload {
    /// Bytes uploaded.
    pub fn bytes(&self) -> u64 {
        self.scene.len() as u64 + self.files.0.values().map(|f| f.len() as u64).sum::<u64>()
    }

    /// The memory parsing and laying out this upload may take, from its
    /// bytes: JSON text costs more per byte than binary buffers.
    pub fn parse_cost(&self) -> u64 {
        let cost = |bytes: &[u8]| {
            let text = bytes
                .first()
                .is_some_and(|&b| b == b'{' || b.is_ascii_whitespace());
            let factor = if text {
                JSON_PARSE_FACTOR
            } else {
                BINARY_PARSE_FACTOR
            };
            bytes.len() as u64 * factor
        };
        cost(&self.scene) + self.files.0.values().map(|f| cost(f)).sum::<u64>()
    }
}

pub async fn json_upload(app: &App, request: Request) -> Result<Upload, ApiError> {
    let bytes = body::read_all(request.into_body(), app.config.max_upload_bytes).await?;
    // The scene stays text (a borrowed raw value): the loader parses it once,
    // typed, instead of a JSON tree of the whole body being built first.
    let de = &mut serde_json::Deserializer::from_slice(&bytes);
    let body: JsonSubmission = serde_path_to_error::deserialize(de).map_err(|e| {
        let field = e.path().to_string();
        let inner = e.into_inner();
        if inner.is_syntax() || inner.is_eof() {
            ApiError::bad_request(format!("malformed JSON: {inner}"))
        } else {
            ApiError::invalid(format!("request body: {inner}")).with_field(field)
        }
    })?;
    if !body.scene.get().starts_with('{') {
        return Err(
            ApiError::invalid("`scene` must be a JSON object (native or CIS 565 scene)")
                .with_field("scene"),
        );
    }
    Ok(Upload {
        scene: body.scene.get().as_bytes().to_vec(),
        settings: body.settings,
        files: Uploads::default(),
    })
}

/// The parts of a multipart submission: one `scene`, at most one
/// `settings`, and files named by their confined relative paths.
pub(crate) async fn read_multipart(
    request: Request,
    max_upload_bytes: usize,
) -> Result<Upload, ApiError> {
    let mut multipart = Multipart::from_request(request, &())
        .await
        .map_err(|e| ApiError::bad_request(format!("malformed multipart: {e}")))?;
    let mut scene = None;
    let mut settings = None;
    let mut files = Uploads::default();
    loop {
        let field = match multipart.next_field().await {
            Ok(Some(f)) => f,
            Ok(None) => break,
            Err(e) => return Err(multipart_error(max_upload_bytes, e)),
        };
        let name = field.name().unwrap_or("").to_owned();
        let bytes = field
            .bytes()
            .await
            .map_err(|e| multipart_error(max_upload_bytes, e))?;
        let duplicate = || {
            ApiError::bad_request(format!("the multipart body has two `{name}` parts"))
                .with_field(name.clone())
        };
        match name.as_str() {
            "scene" if scene.is_some() => return Err(duplicate()),
            "scene" => scene = Some(bytes.to_vec()),
            "settings" if settings.is_some() => return Err(duplicate()),
            "settings" => {
                let v = serde_json::from_slice(&bytes).map_err(|e| {
                    ApiError::bad_request(format!("the settings part is malformed JSON: {e}"))
                        .with_field("settings")
                })?;
                settings = Some(v);
            }
            "" => return Err(ApiError::bad_request("a multipart part has no name")),
            other => {
                let key = confined_path(other).map_err(|e| {
                    ApiError::invalid(format!("part `{other}`: {e:#}")).with_field(other.to_owned())
                })?;
                if files.0.insert(key, bytes.to_vec()).is_some() {
                    return Err(duplicate());
                }
            }
        }
    }
    if let Some((file, inside)) = files.folder_clash() {
        return Err(ApiError::invalid(format!(
            "parts `{file}` and `{inside}`: `{file}` cannot be a file and a folder"
        ))
        .with_field(inside.to_owned()));
    }
    let scene = scene.ok_or_else(|| {
        ApiError::invalid("the multipart body has no `scene` part").with_field("scene")
    })?;
    Ok(Upload {
        scene,
        settings,
        files,
    })
}

fn multipart_error(
    max_upload_bytes: usize,
    e: axum::extract::multipart::MultipartError,
) -> ApiError {
    if e.status() == StatusCode::PAYLOAD_TOO_LARGE {
        body::too_large(max_upload_bytes)
    } else {
        ApiError::bad_request(format!("malformed multipart: {}", e.body_text()))
    }
}
