//! The API document (`GET /api/v1/openapi.json`): the operations and
//! schemas utoipa derives from the handlers, and what only the running
//! server knows or what applies to every route: this server's limits as
//! the settings' bounds, the token's 401, the links from a created job to
//! its operations. Schemathesis holds the server to it (scripts/schemathesis.sh).

use super::jobs::{JobInfo, JobSettings, JobState};
use super::{ServeConfig, api, camera, convergence, error, inspect, protocol, upload};
use serde_json::{Value, json};
use utoipa::OpenApi;

#[derive(OpenApi)]
#[openapi(
    info(title = "caustic", description = "GPU path-tracing render server"),
    paths(
        api::create_job,
        api::list_jobs,
        api::get_job,
        api::cancel_job,
        api::delete_job,
        camera::patch_job,
        api::image_png,
        api::image_exr,
        inspect::pixel,
        super::stream_job
    ),
    components(schemas(
        protocol::StreamEvent,
        protocol::TileHeader,
        JobInfo,
        JobSettings,
        JobState,
        convergence::ConvergencePoint,
        inspect::PixelValue,
        error::ErrorBody,
        error::ErrorDetail,
        upload::JsonSubmission,
        upload::MultipartSubmission,
        crate::scene::CameraSpec
    ))
)]
struct ApiDoc;

/// The operations a created job's id leads to (OpenAPI links, which
/// client generators and Schemathesis's stateful phase follow).
const JOB_OPERATIONS: &[&str] = &[
    "get_job",
    "cancel_job",
    "delete_job",
    "patch_job",
    "image_png",
    "image_exr",
    "pixel",
    "stream_job",
];

/// The document this server serves.
pub fn document(config: &ServeConfig) -> Value {
    let mut doc = serde_json::to_value(ApiDoc::openapi()).expect("the document serialises");
    let schemas = &mut doc["components"]["schemas"];
    bound_settings(&mut schemas["JobSettings"], config);
    bound_camera(&mut schemas["CameraSpec"]);
    // Parts besides `scene` and `settings` are the scene's files, one part
    // each, named by the relative path the scene uses.
    schemas["MultipartSubmission"]["additionalProperties"] = json!({
        "type": "string", "format": "binary",
        "description": "A file the scene names (a .gltf's buffers and images), the part named by its relative path"
    });
    // A part's name is a header parameter: no control characters or quotes.
    schemas["MultipartSubmission"]["propertyNames"] =
        json!({"minLength": 1, "pattern": "^[^\\u0000-\\u001f\\u007f\"\\\\]+$"});
    for (path, item) in doc["paths"].as_object_mut().expect("paths").iter_mut() {
        for (_, operation) in item.as_object_mut().expect("path item").iter_mut() {
            every_route(operation, config.token.is_some());
            if path == "/api/v1/jobs" && operation["operationId"] == "create_job" {
                link_to_job(&mut operation["responses"]["201"]);
            }
        }
    }
    doc["components"]["securitySchemes"] = json!({
        "bearer": {"type": "http", "scheme": "bearer",
                   "description": "The --token the server was started with (also `?token=` for browsers' WebSockets)"}
    });
    doc
}

/// What any route may answer besides its own responses.
fn every_route(operation: &mut Value, token: bool) {
    let error = json!({"application/json": {"schema": {"$ref": "#/components/schemas/ErrorBody"}}});
    let responses = operation["responses"].as_object_mut().expect("responses");
    responses.entry("401").or_insert(json!({
        "description": "The server was started with --token and the request does not carry it (WWW-Authenticate: Bearer)",
        "content": error,
    }));
    // Optional where the server has no token, required where it has one.
    operation["security"] = if token {
        json!([{"bearer": []}])
    } else {
        json!([{}, {"bearer": []}])
    };
}

fn link_to_job(created: &mut Value) {
    let links: serde_json::Map<String, Value> = JOB_OPERATIONS
        .iter()
        .map(|op| {
            (
                op.to_string(),
                json!({"operationId": op, "parameters": {"id": "$response.body#/id"}}),
            )
        })
        .collect();
    created["links"] = Value::Object(links);
}

/// The settings' bounds: fixed ones (limits::check_settings) and this
/// server's configured ceilings (limits::check_render).
fn bound_settings(schema: &mut Value, config: &ServeConfig) {
    let limits = &config.limits;
    let bounds = [
        ("width", json!({"minimum": 1, "maximum": limits.max_width})),
        (
            "height",
            json!({"minimum": 1, "maximum": limits.max_height}),
        ),
        ("spp", json!({"minimum": 1, "maximum": limits.max_spp})),
        (
            "max_depth",
            json!({"minimum": 0, "maximum": super::limits::MAX_DEPTH}),
        ),
        ("seed", json!({"minimum": 0, "maximum": u32::MAX})),
        (
            "time_limit_s",
            json!({"exclusiveMinimum": 0, "maximum": super::limits::MAX_TIME_LIMIT_S}),
        ),
        ("tile_size", json!({"minimum": 16, "maximum": 1024})),
        (
            "stream_interval_ms",
            json!({"minimum": 10, "maximum": 60_000}),
        ),
        (
            "noise_threshold",
            json!({"minimum": crate::render::adaptive::MIN_NOISE_THRESHOLD, "maximum": crate::render::adaptive::MAX_NOISE_THRESHOLD}),
        ),
        ("min_spp", json!({"minimum": 2, "maximum": u32::MAX})),
        (
            "adaptive_tile",
            json!({"enum": crate::render::adaptive::TILE_SIDES}),
        ),
    ];
    for (key, bound) in bounds {
        let property = &mut schema["properties"][key];
        for (k, v) in bound.as_object().expect("bounds") {
            property[k] = v.clone();
        }
        if let Some(o) = property.as_object_mut() {
            o.remove("format");
        }
    }
    schema["properties"]["checkpoints"]["items"] =
        json!({"type": "integer", "minimum": 1, "maximum": u32::MAX});
    schema["properties"]["checkpoints"]["uniqueItems"] = json!(true);
    // Adaptive sampling's keys apply with its threshold only.
    schema["dependentRequired"] = json!({
        "min_spp": ["noise_threshold"],
        "adaptive_goal": ["noise_threshold"],
        "adaptive_tile": ["noise_threshold"],
    });
}

/// A camera's ranges (scene::validate::check_camera): `position` inside
/// the renderable range; `look_at` and `up` only give directions (any
/// finite numbers), and that they differ from `position` and from the view
/// direction is the server's 422 to say.
fn bound_camera(schema: &mut Value) {
    let max = crate::scene::validate::MAX_COORDINATE;
    let vector =
        |item: Value| json!({"type": "array", "minItems": 3, "maxItems": 3, "items": item});
    schema["properties"]["position"] =
        vector(json!({"type": "number", "minimum": -max, "maximum": max}));
    for key in ["look_at", "up"] {
        schema["properties"][key] = vector(json!({"type": "number"}));
    }
    schema["properties"]["vfov"] =
        json!({"type": "number", "exclusiveMinimum": 0, "exclusiveMaximum": 180});
    schema["properties"]["aperture_radius"] =
        json!({"type": "number", "minimum": 0, "maximum": max});
    schema["properties"]["focus_distance"] = json!({"type": ["number", "null"], "exclusiveMinimum": 0,
        "maximum": crate::scene::validate::MAX_FOCUS_DISTANCE});
}
