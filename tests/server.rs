//! The server end to end on a random local port, with real HTTP and
//! WebSocket clients; renders on lavapipe in CI.

use caustic::server::protocol::{StreamEvent, TileHeader};
use caustic::server::{ServeConfig, Server};
use futures_util::StreamExt;
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::time::Duration;
use tokio_tungstenite::tungstenite::Message;

/// One server at a time: each owns a GPU device, and lavapipe shares two cores.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

fn repo(p: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

fn test_data(p: &str) -> PathBuf {
    let path = repo("tests/data").join(p);
    assert!(path.exists(), "test data missing: {}", path.display());
    path
}

async fn start(config: ServeConfig) -> Server {
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    Server::start(config, listener).await.unwrap()
}

/// A server keeping its jobs in `data` (removed when the test ends).
fn config(data: &tempfile::TempDir) -> ServeConfig {
    ServeConfig {
        data_dir: data.path().to_path_buf(),
        ..Default::default()
    }
}

fn small_scene() -> Value {
    serde_json::from_str(&std::fs::read_to_string(repo("scenes/cornell_box.json")).unwrap())
        .unwrap()
}

struct Client {
    http: reqwest::Client,
    base: String,
    token: Option<String>,
}

impl Client {
    fn new(server: &Server) -> Self {
        Client {
            // No connection reuse: after a 413 the server drops the connection
            // without reading the rest of the body, and a pooled connection
            // would fail the next request.
            http: reqwest::Client::builder()
                .pool_max_idle_per_host(0)
                .build()
                .unwrap(),
            base: format!("http://{}", server.addr),
            token: None,
        }
    }

    fn get(&self, path: &str) -> reqwest::RequestBuilder {
        let r = self.http.get(format!("{}{path}", self.base));
        match &self.token {
            Some(t) => r.bearer_auth(t),
            None => r,
        }
    }

    async fn submit(&self, scene: Value, settings: Value) -> Value {
        let r = self
            .post_json(json!({ "scene": scene, "settings": settings }))
            .await;
        assert_eq!(r.status(), 201, "{}", r.text().await.unwrap());
        r.json().await.unwrap()
    }

    async fn post_json(&self, body: Value) -> reqwest::Response {
        let mut r = self
            .http
            .post(format!("{}/api/v1/jobs", self.base))
            .json(&body);
        if let Some(t) = &self.token {
            r = r.bearer_auth(t);
        }
        r.send().await.unwrap()
    }

    /// A multipart submission: the scene's part, its settings, its files.
    async fn post_form(&self, form: reqwest::multipart::Form) -> reqwest::Response {
        let mut r = self
            .http
            .post(format!("{}/api/v1/jobs", self.base))
            .multipart(form);
        if let Some(t) = &self.token {
            r = r.bearer_auth(t);
        }
        r.send().await.unwrap()
    }

    async fn job(&self, id: &str) -> Value {
        self.get(&format!("/api/v1/jobs/{id}"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap()
    }

    async fn wait_for(&self, id: &str, state: &str) -> Value {
        for _ in 0..1200 {
            let job = self.job(id).await;
            if job["state"] == state {
                return job;
            }
            assert!(
                !["failed", "cancelled", "done"].contains(&job["state"].as_str().unwrap()),
                "job ended as {job}"
            );
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        panic!("job {id} never reached {state}");
    }

    async fn png(&self, id: &str) -> image::RgbImage {
        let r = self
            .get(&format!("/api/v1/jobs/{id}/image.png"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        image::load_from_memory(&r.bytes().await.unwrap())
            .unwrap()
            .to_rgb8()
    }

    async fn exr(&self, id: &str) -> image::Rgb32FImage {
        let r = self
            .get(&format!("/api/v1/jobs/{id}/image.exr"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        image::load_from_memory_with_format(&r.bytes().await.unwrap(), image::ImageFormat::OpenExr)
            .unwrap()
            .to_rgb32f()
    }
}

/// Everything a viewer received until the job ended.
#[derive(Default)]
struct Watched {
    canvas: Option<image::RgbImage>,
    tiles: usize,
    progress_events: usize,
    states: Vec<String>,
    tiles_after_done: usize,
    denoised_tiles: usize,
    checkpoints: Vec<u64>,
}

async fn watch(server: &Server, id: &str, width: u32, height: u32, token: Option<&str>) -> Watched {
    let q = token.map(|t| format!("?token={t}")).unwrap_or_default();
    watch_url(
        format!("ws://{}/api/v1/jobs/{id}/stream{q}", server.addr),
        id,
        width,
        height,
    )
    .await
}

/// Reads a stream to its end, pasting tiles (raw or denoised, whichever it
/// sends) onto a canvas.
async fn watch_url(url: String, id: &str, width: u32, height: u32) -> Watched {
    let (mut ws, _) = tokio_tungstenite::connect_async(url)
        .await
        .expect("WebSocket connects");
    let mut seen = Watched {
        canvas: Some(image::RgbImage::new(width, height)),
        ..Default::default()
    };
    let deadline = tokio::time::Instant::now() + Duration::from_secs(120);
    while let Ok(Some(msg)) = tokio::time::timeout_at(deadline, ws.next()).await {
        match msg.expect("a WebSocket message") {
            Message::Binary(bytes) => {
                // Decoded by the protocol's own types: a field renamed or
                // retyped on one side fails here.
                let (header, png) = TileHeader::split(&bytes).unwrap();
                assert_eq!(header.job, id);
                if header.denoised {
                    seen.denoised_tiles += 1;
                }
                let tile = image::load_from_memory(png).unwrap().to_rgb8();
                assert_eq!((tile.width(), tile.height()), (header.w, header.h));
                let (x, y) = (header.x as i64, header.y as i64);
                image::imageops::replace(seen.canvas.as_mut().unwrap(), &tile, x, y);
                seen.tiles += 1;
                if seen.states.last().is_some_and(|s| s == "done") {
                    seen.tiles_after_done += 1;
                }
            }
            Message::Text(text) => {
                let event: StreamEvent = serde_json::from_str(&text)
                    .unwrap_or_else(|e| panic!("not a stream event ({e}): {text}"));
                match event {
                    StreamEvent::Progress(p) => {
                        assert_eq!(p.job, id);
                        seen.progress_events += 1
                    }
                    StreamEvent::State { state, .. } => {
                        let name = serde_json::to_value(state).unwrap();
                        seen.states.push(name.as_str().unwrap().to_owned())
                    }
                    StreamEvent::Checkpoint { spp, .. } => seen.checkpoints.push(spp as u64),
                    StreamEvent::Error { .. } => {}
                }
            }
            Message::Close(_) => break,
            _ => {}
        }
    }
    seen
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tiles_streamed_over_the_websocket_assemble_into_the_final_image() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = start(config(&data)).await;
    let client = Client::new(&server);
    let job = client
        .submit(
            small_scene(),
            json!({"width": 40, "height": 24, "spp": 6, "tile_size": 16, "stream_interval_ms": 10}),
        )
        .await;
    let id = job["id"].as_str().unwrap();
    let watched = watch(&server, id, 40, 24, None).await;
    assert_eq!(
        watched.states.last().map(String::as_str),
        Some("done"),
        "states {:?}",
        watched.states
    );
    assert_eq!(
        watched.tiles_after_done, 0,
        "the final tiles come before the done event"
    );
    assert!(
        watched.tiles >= 6,
        "at least every tile once (3 x 2 tiles), got {}",
        watched.tiles
    );
    assert!(watched.progress_events >= 1);
    let final_image = client.png(id).await;
    assert_eq!(
        watched.canvas.unwrap(),
        final_image,
        "the assembled tiles equal image.png"
    );
    let done = client.job(id).await;
    assert_eq!(
        (done["spp_done"].as_u64(), done["spp_target"].as_u64()),
        (Some(6), Some(6))
    );

    // A viewer that connects after the end still gets the whole image.
    let late = watch(&server, id, 40, 24, None).await;
    assert_eq!(late.tiles, 6);
    assert_eq!(late.canvas.unwrap(), final_image);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_glb_upload_renders_and_its_exr_is_linear_radiance() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = start(config(&data)).await;
    let client = Client::new(&server);
    let glb = std::fs::read(test_data("scenes/cornell_lambert.glb")).unwrap();
    let form = reqwest::multipart::Form::new()
        .part(
            "scene",
            reqwest::multipart::Part::bytes(glb).file_name("cornell_lambert.glb"),
        )
        .text("settings", r#"{"width": 32, "height": 32, "spp": 4}"#);
    let r = client.post_form(form).await;
    assert_eq!(r.status(), 201);
    let location = r.headers()["location"].to_str().unwrap().to_owned();
    let job: Value = r.json().await.unwrap();
    assert_eq!(
        location,
        format!("/api/v1/jobs/{}", job["id"].as_str().unwrap())
    );
    assert_eq!(job["scene_format"], "gltf");
    let id = job["id"].as_str().unwrap();
    client.wait_for(id, "done").await;
    let img = client.exr(id).await;
    let mean: f32 = img.pixels().map(|p| p.0[0]).sum::<f32>() / (32.0 * 32.0);
    assert!(mean > 0.2 && mean < 1.0, "mean red {mean}");
    server.stop().await.unwrap();
}

/// A job lists its scene's material variants and renders the one its
/// settings name; a name the scene lacks is a 422 on settings.variant.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_gltf_variant_is_listed_and_chosen_by_the_settings() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = start(config(&data)).await;
    let client = Client::new(&server);
    let gltf = std::fs::read(test_data("scenes/variants.gltf")).unwrap();
    let submit = |variant: &str| {
        let form = reqwest::multipart::Form::new()
            .part(
                "scene",
                reqwest::multipart::Part::bytes(gltf.clone()).file_name("variants.gltf"),
            )
            .text(
                "settings",
                json!({"width": 16, "height": 16, "spp": 2, "variant": variant}).to_string(),
            );
        client.post_form(form)
    };
    let r = submit("blue").await;
    assert_eq!(r.status(), 201);
    let job: Value = r.json().await.unwrap();
    assert_eq!(job["variants"], json!(["red", "blue"]), "{job}");
    assert_eq!(job["settings"]["variant"], "blue", "{job}");
    let kinds: Vec<&str> = job["warnings"]
        .as_array()
        .unwrap()
        .iter()
        .map(|w| w["kind"].as_str().unwrap())
        .collect();
    assert!(!kinds.contains(&"default_variant"), "{job}");
    let id = job["id"].as_str().unwrap();
    client.wait_for(id, "done").await;
    let img = client.exr(id).await;
    let centre = img.get_pixel(8, 8).0;
    assert!(centre[2] > 4.0 * centre[0], "the cube is blue: {centre:?}");

    let r = submit("green").await;
    assert_eq!(r.status(), 422, "a variant the scene lacks");
    let body: Value = r.json().await.unwrap();
    let error = &body["error"];
    assert_eq!(error["field"], "settings.variant", "{error}");
    assert!(
        error["message"].as_str().unwrap().contains("red, blue"),
        "{error}"
    );
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cancelled_jobs_stop_and_the_server_keeps_rendering_others() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = start(config(&data)).await;
    let client = Client::new(&server);
    let long = client
        .submit(
            small_scene(),
            json!({"width": 64, "height": 64, "spp": 1000000}),
        )
        .await;
    let id = long["id"].as_str().unwrap();
    client.wait_for(id, "running").await;
    let r = client
        .http
        .post(format!("{}/api/v1/jobs/{id}/cancel", client.base))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(client.job(id).await["state"], "cancelled");
    let short = client
        .submit(small_scene(), json!({"width": 16, "height": 16, "spp": 2}))
        .await;
    client.wait_for(short["id"].as_str().unwrap(), "done").await;
    assert_eq!(client.job(id).await["state"], "cancelled");
    // A DELETE removes a job, running or ended: its id answers 404 after.
    let running = client
        .submit(
            small_scene(),
            json!({"width": 16, "height": 16, "spp": 1000000}),
        )
        .await;
    let running = running["id"].as_str().unwrap();
    client.wait_for(running, "running").await;
    for gone in [running, id] {
        let r = client
            .http
            .delete(format!("{}/api/v1/jobs/{gone}", client.base))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 204);
        for path in ["", "/image.png", "/cancel"] {
            let request = if path == "/cancel" {
                client
                    .http
                    .post(format!("{}/api/v1/jobs/{gone}{path}", client.base))
            } else {
                client
                    .http
                    .get(format!("{}/api/v1/jobs/{gone}{path}", client.base))
            };
            assert_eq!(request.send().await.unwrap().status(), 404, "{path}");
        }
    }
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_restarted_server_serves_finished_jobs_from_its_data_dir() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let cfg = config(&data);
    let server = start(cfg.clone()).await;
    let client = Client::new(&server);
    let job = client
        .submit(small_scene(), json!({"width": 24, "height": 24, "spp": 3}))
        .await;
    let id = job["id"].as_str().unwrap().to_owned();
    client.wait_for(&id, "done").await;
    let before = client.png(&id).await;
    server.stop().await.unwrap();

    let server = start(cfg).await;
    let client = Client::new(&server);
    let jobs: Vec<Value> = client
        .get("/api/v1/jobs")
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let restored = jobs
        .iter()
        .find(|j| j["id"] == id)
        .expect("the finished job is listed after a restart");
    assert_eq!(restored["state"], "done");
    assert_eq!(restored["spp_done"], 3);
    assert_eq!(client.png(&id).await, before);
    let watched = watch(&server, &id, 24, 24, None).await;
    assert_eq!(watched.states, vec!["done"]);
    assert!(watched.tiles >= 1);
    server.stop().await.unwrap();
}

/// An oversized body is refused from its Content-Length before the server
/// reads it, and the connection closes: a client still writing the body may
/// see the reset before the 413. Either is a refusal (the test goes on to
/// check that the server keeps serving); a response must be the 413.
fn refused_as_too_large(
    result: reqwest::Result<reqwest::Response>,
    what: &str,
) -> Option<reqwest::Response> {
    match result {
        Ok(r) => {
            assert_eq!(r.status().as_u16(), 413, "{what}");
            Some(r)
        }
        Err(e) => {
            let chain = format!("{e:?}");
            assert!(
                e.is_request()
                    && (chain.contains("BrokenPipe") || chain.contains("ConnectionReset")),
                "{what}: {e:?}"
            );
            None
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn bad_input_gets_the_documented_status_and_the_server_keeps_serving() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = start(ServeConfig {
        max_upload_bytes: 1 << 20,
        ..config(&data)
    })
    .await;
    let client = Client::new(&server);
    let url = format!("{}/api/v1/jobs", client.base);
    let post_raw = |ct: &'static str, body: Vec<u8>| {
        client
            .http
            .post(&url)
            .header("content-type", ct)
            .body(body)
            .send()
    };

    let expect = |status: u16, r: &reqwest::Response, what: &str| {
        assert_eq!(r.status().as_u16(), status, "{what}")
    };
    let error_of = |v: Value| v["error"].clone();

    let r = post_raw("application/json", b"{\"scene\": ".to_vec())
        .await
        .unwrap();
    expect(400, &r, "malformed JSON");
    assert_eq!(error_of(r.json().await.unwrap())["code"], "bad_request");

    let r = post_raw(
        "application/json",
        br#"{"scene": {"camera": {"position": [NaN, 0, 0]}}}"#.to_vec(),
    )
    .await
    .unwrap();
    expect(400, &r, "NaN is not JSON");

    let r = post_raw("text/plain", b"hello".to_vec()).await.unwrap();
    expect(415, &r, "wrong content type");

    let r = post_raw("application/json", vec![b' '; 2 << 20]).await;
    if let Some(r) = refused_as_too_large(r, "oversized JSON") {
        assert_eq!(
            error_of(r.json().await.unwrap())["code"],
            "payload_too_large"
        );
    }

    let big = reqwest::multipart::Form::new().part(
        "scene",
        reqwest::multipart::Part::bytes(vec![0u8; 2 << 20]).file_name("x.glb"),
    );
    let r = client.http.post(&url).multipart(big).send().await;
    refused_as_too_large(r, "oversized multipart");

    let body = json!({ "scene": small_scene(), "settings": { "checkpoints": [4, 2, 4] } });
    let r = client.http.post(&url).json(&body).send().await.unwrap();
    expect(422, &r, "a checkpoint twice");
    assert_eq!(
        error_of(r.json().await.unwrap())["field"],
        "settings.checkpoints"
    );

    let body = json!({ "scene": small_scene(), "settings": { "camera": "2" } });
    let r = client.http.post(&url).json(&body).send().await.unwrap();
    expect(422, &r, "a camera the scene does not have");
    let error = error_of(r.json().await.unwrap());
    assert_eq!(error["field"], "settings.camera", "{error}");
    // An index or a camera object, read as the native camera; errors named.
    for (camera, says) in [
        (json!(2), "defines no cameras"),
        (json!(-1), "a whole number"),
        (json!(true), "expected a camera object"),
        (
            json!({"position": [0, 1, 3], "look_at": [0, 1, 0], "fov": 40}),
            "fov",
        ),
    ] {
        let body = json!({ "scene": small_scene(), "settings": { "camera": camera } });
        let r = client.http.post(&url).json(&body).send().await.unwrap();
        expect(422, &r, says);
        let error = error_of(r.json().await.unwrap());
        assert_eq!(error["field"], "settings.camera", "{error}");
        assert!(error["message"].as_str().unwrap().contains(says), "{error}");
    }

    let glb = std::fs::read(test_data("scenes/cornell_lambert.glb")).unwrap();
    let truncated = reqwest::multipart::Form::new().part(
        "scene",
        reqwest::multipart::Part::bytes(glb[..glb.len() / 2].to_vec()).file_name("t.glb"),
    );
    let r = client.post_form(truncated).await;
    expect(422, &r, "truncated GLB");

    let escaping = json!({
        "asset": {"version": "2.0"},
        "buffers": [{"uri": "../../etc/passwd", "byteLength": 12}],
    });
    let form = reqwest::multipart::Form::new().part(
        "scene",
        reqwest::multipart::Part::bytes(serde_json::to_vec(&escaping).unwrap()).file_name("s.gltf"),
    );
    let r = client.post_form(form).await;
    expect(422, &r, "a glTF URI escaping the upload");
    let body: Value = r.json().await.unwrap();
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("outside"),
        "{body}"
    );

    let mut scene = small_scene();
    scene["shapes"][0]["type"] = json!("mesh");
    scene["shapes"][0]["file"] = json!("/etc/passwd.obj");
    let r = client.post_json(json!({"scene": scene})).await;
    expect(422, &r, "a native scene naming a server path");

    let r = client
        .post_json(json!({"scene": small_scene(), "settings": {"width": 100000}}))
        .await;
    expect(422, &r, "absurd resolution");
    assert_eq!(error_of(r.json().await.unwrap())["field"], "settings.width");

    let r = client
        .post_json(json!({"scene": small_scene(), "settings": {"frobnicate": 1}}))
        .await;
    expect(422, &r, "unknown settings key");
    let e = error_of(r.json().await.unwrap());
    assert!(e["message"].as_str().unwrap().contains("frobnicate"), "{e}");

    let r = client
        .post_json(json!({"scene": small_scene(), "extra": 1}))
        .await;
    expect(422, &r, "unknown top-level key");

    let mut scene = small_scene();
    scene["materials"]["white"]["albedo"] = json!([0.5, -1.0, 0.5]);
    let r = client.post_json(json!({"scene": scene})).await;
    expect(422, &r, "negative albedo");

    let r = client.get("/api/v1/jobs/nope").send().await.unwrap();
    expect(404, &r, "unknown job");
    assert_eq!(error_of(r.json().await.unwrap())["code"], "not_found");

    // Valid, but its film does not fit the device: the job fails alone.
    let huge = client
        .submit(
            small_scene(),
            json!({"width": 8192, "height": 8192, "spp": 1}),
        )
        .await;
    let huge_id = huge["id"].as_str().unwrap();
    for _ in 0..400 {
        if client.job(huge_id).await["state"] != "queued"
            && client.job(huge_id).await["state"] != "running"
        {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    let failed = client.job(huge_id).await;
    assert_eq!(failed["state"], "failed", "{failed}");
    assert!(
        failed["error"].as_str().unwrap().contains("MiB"),
        "{failed}"
    );
    let r = client
        .get(&format!("/api/v1/jobs/{huge_id}/image.png"))
        .send()
        .await
        .unwrap();
    expect(409, &r, "image of a failed job");

    let ok = client
        .submit(small_scene(), json!({"width": 16, "height": 16, "spp": 2}))
        .await;
    client.wait_for(ok["id"].as_str().unwrap(), "done").await;
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_token_guards_the_api_but_not_health_or_the_viewer() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    // A token with characters a browser percent-encodes in `?token=`.
    let token = "s3cret+/=";
    let server = start(ServeConfig {
        token: Some(token.into()),
        ..config(&data)
    })
    .await;
    let mut client = Client::new(&server);
    // Unknown API paths are authorised before they are routed: without the
    // token a client learns nothing of which routes exist.
    for path in ["/api/v1/jobs", "/api/v1/no-such-route", "/api/v2/x"] {
        let r = client.get(path).send().await.unwrap();
        assert_eq!(r.status(), 401, "{path}");
        let challenge = r
            .headers()
            .get("www-authenticate")
            .map(|v| v.to_str().unwrap().to_owned());
        assert!(
            challenge
                .as_deref()
                .is_some_and(|c| c.starts_with("Bearer")),
            "{path}: {challenge:?}"
        );
        let body: Value = r.json().await.unwrap();
        assert_eq!(body["error"]["code"], "unauthorized");
    }
    let encoded = client
        .get("/api/v1/jobs?token=s3cret%2B%2F%3D")
        .send()
        .await
        .unwrap();
    assert_eq!(encoded.status(), 200, "a percent-encoded token");
    let unknown = client
        .get("/api/v2/x?token=s3cret%2B%2F%3D")
        .send()
        .await
        .unwrap();
    assert_eq!(unknown.status(), 404, "an unknown path, with the token");
    let raw = client
        .get("/api/v1/jobs?token=s3cret+/=")
        .send()
        .await
        .unwrap();
    assert_eq!(raw.status(), 401, "`+` in a query is a space");
    for open in ["/healthz", "/metrics", "/", "/app.js"] {
        assert_eq!(
            client.get(open).send().await.unwrap().status(),
            200,
            "{open}"
        );
    }
    // Ready once the worker has its GPU device; never behind the token.
    let mut ready = false;
    for _ in 0..200 {
        let r = client.get("/readyz").send().await.unwrap();
        assert_ne!(r.status(), 401);
        let body: Value = r.json().await.unwrap();
        if body["ready"] == true {
            assert!(body["adapter"].is_string());
            ready = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(ready, "the GPU session never became ready");
    let ws = tokio_tungstenite::connect_async(format!("ws://{}/api/v1/jobs/x/stream", server.addr))
        .await;
    assert!(ws.is_err(), "a WebSocket without the token is refused");
    client.token = Some(token.into());
    let job = client
        .submit(small_scene(), json!({"width": 16, "height": 16, "spp": 2}))
        .await;
    let id = job["id"].as_str().unwrap();
    let watched = watch(&server, id, 16, 16, Some("s3cret%2B%2F%3D")).await;
    assert_eq!(watched.states.last().map(String::as_str), Some("done"));
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn twenty_viewers_and_four_jobs_all_complete() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = start(config(&data)).await;
    let client = Client::new(&server);
    let mut ids = Vec::new();
    for seed in 0..4 {
        let job = client
            .submit(small_scene(), json!({"width": 32, "height": 32, "spp": 8, "seed": seed, "tile_size": 16, "stream_interval_ms": 20}))
            .await;
        ids.push(job["id"].as_str().unwrap().to_owned());
    }
    let viewers: Vec<_> = (0..20)
        .map(|i| {
            let id = ids[i % 4].clone();
            let addr = server.addr;
            tokio::spawn(async move {
                watch_url(format!("ws://{addr}/api/v1/jobs/{id}/stream"), &id, 32, 32).await
            })
        })
        .collect();
    for v in viewers {
        let w = v.await.unwrap();
        assert_eq!(
            w.states.last().map(String::as_str),
            Some("done"),
            "a viewer saw {:?}",
            w.states
        );
        assert!(w.tiles >= 4, "each viewer gets every tile");
    }
    for id in &ids {
        assert_eq!(client.job(id).await["state"], "done");
        let final_image = client.png(id).await;
        assert_eq!((final_image.width(), final_image.height()), (32, 32));
    }
    let metrics = client
        .get("/metrics")
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    assert!(
        metrics.contains("caustic_jobs{state=\"done\"} 4"),
        "{metrics}"
    );
    let openapi: Value = client
        .get("/api/v1/openapi.json")
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert!(
        openapi["paths"]["/api/v1/jobs/{id}/stream"].is_object(),
        "OpenAPI lists the stream"
    );
    // Every schema the document refers to is in it.
    fn refs(v: &Value, out: &mut Vec<String>) {
        match v {
            Value::Object(map) => {
                for (k, v) in map {
                    match (k.as_str(), v) {
                        ("$ref", Value::String(r)) => out.push(r.clone()),
                        _ => refs(v, out),
                    }
                }
            }
            Value::Array(items) => items.iter().for_each(|v| refs(v, out)),
            _ => {}
        }
    }
    // The document is valid OpenAPI (openapi-spec-validator, which
    // scripts/test.sh installs into target/ and names here).
    let validator = std::env::var("CAUSTIC_OPENAPI_VALIDATOR_PATH").expect(
        "CAUSTIC_OPENAPI_VALIDATOR_PATH names openapi-spec-validator's folder (scripts/test.sh sets it)",
    );
    let document = data.path().join("openapi.json");
    std::fs::write(&document, openapi.to_string()).unwrap();
    let checked = std::process::Command::new("python3")
        .args(["-m", "openapi_spec_validator"])
        .arg(&document)
        .env("PYTHONPATH", &validator)
        .output()
        .expect("running python3");
    assert!(
        checked.status.success(),
        "the OpenAPI document is not valid: {}{}",
        String::from_utf8_lossy(&checked.stdout),
        String::from_utf8_lossy(&checked.stderr)
    );
    // Every templated path declares its parameter, and the submission's
    // example is itself a submission the server accepts.
    for (path, item) in openapi["paths"].as_object().unwrap() {
        for (method, operation) in item.as_object().unwrap() {
            if path.contains("{id}") {
                let declared = operation["parameters"]
                    .as_array()
                    .is_some_and(|ps| ps.iter().any(|p| p["name"] == "id" && p["in"] == "path"));
                assert!(declared, "{method} {path} does not declare `id`");
            }
        }
    }
    let submission = &openapi["paths"]["/api/v1/jobs"]["post"]["requestBody"]["content"];
    assert!(
        submission["multipart/form-data"]["schema"].is_object(),
        "{submission}"
    );
    let example = submission["application/json"]["example"].clone();
    let r = client.post_json(example).await;
    assert_eq!(
        r.status(),
        201,
        "the document's example: {}",
        r.text().await.unwrap()
    );
    let mut found = Vec::new();
    refs(&openapi, &mut found);
    assert!(
        found.iter().any(|r| r.ends_with("/ConvergencePoint")),
        "{found:?}"
    );
    for r in found {
        let name = r.strip_prefix("#/components/schemas/").unwrap_or(&r);
        assert!(
            openapi["components"]["schemas"][name].is_object(),
            "the OpenAPI document refers to {r}, which it lacks"
        );
    }
    server.stop().await.unwrap();
}

/// scripts/test.sh provides OIDN, so the server must find and use it.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn denoised_checkpoints_stream_on_request_and_are_kept_with_the_result() {
    let data = tempfile::tempdir().unwrap();
    denoised_checkpoints(config(&data), "oidn", None).await;
}

/// Without OIDN the server says why and falls back to the a-trous filter;
/// the job's own checkpoints replace the default 1, 4, 16, ...
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn without_oidn_the_checkpoints_use_the_atrous_filter() {
    let data = tempfile::tempdir().unwrap();
    let no_oidn = ServeConfig {
        oidn: false,
        ..config(&data)
    };
    denoised_checkpoints(no_oidn, "atrous", Some(vec![3])).await;
}

async fn denoised_checkpoints(config: ServeConfig, expected: &str, at: Option<Vec<u32>>) {
    let _serial = SERIAL.lock().await;
    let server = start(config).await;
    let client = Client::new(&server);
    let mut settings =
        json!({"width": 32, "height": 32, "spp": 8, "tile_size": 16, "stream_interval_ms": 10});
    if let Some(at) = &at {
        settings["checkpoints"] = json!(at);
    }
    let job = client.submit(small_scene(), settings).await;
    let id = job["id"].as_str().unwrap();
    let url = format!("ws://{}/api/v1/jobs/{id}/stream?view=denoised", server.addr);
    let watched = watch_url(url, id, 32, 32).await;
    let (checkpoints, denoised_tiles) = (watched.checkpoints, watched.denoised_tiles);
    let done = watched.states.last().is_some_and(|s| s == "done");
    assert!(done);
    assert!(
        denoised_tiles >= 4,
        "denoised tiles arrive flagged: {denoised_tiles}"
    );
    assert_eq!(
        checkpoints.last(),
        Some(&8),
        "the final checkpoint is at the target spp: {checkpoints:?}"
    );
    let first = *checkpoints.first().unwrap();
    match &at {
        // The first pass renders one sample: the default denoises it.
        None => assert_eq!(first, 1, "{checkpoints:?}"),
        Some(at) => assert!(
            first >= at[0] as u64,
            "{checkpoints:?} for checkpoints {at:?}"
        ),
    }
    let raw = client.png(id).await;
    let r = client
        .get(&format!("/api/v1/jobs/{id}/image.png?denoised=true"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let denoised = image::load_from_memory(&r.bytes().await.unwrap())
        .unwrap()
        .to_rgb8();
    assert_eq!(denoised.dimensions(), raw.dimensions());
    assert_ne!(denoised, raw, "the denoised view differs from the raw one");
    let ready: Value = client
        .get("/readyz")
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(ready["denoiser"], expected, "{ready}");
    assert_eq!(ready["oidn"]["available"], expected == "oidn", "{ready}");
    if expected == "atrous" {
        assert!(
            ready["oidn"]["reason"]
                .as_str()
                .unwrap()
                .contains("--no-oidn"),
            "{ready}"
        );
    }
    let info = client.job(id).await;
    assert_eq!(
        (info["denoiser"].as_str(), info["denoised_spp"].as_u64()),
        (Some(expected), Some(8))
    );
    server.stop().await.unwrap();
}

/// A job with a noise threshold stops its converged tiles and reports it;
/// bad adaptive settings are refused naming the field.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn adaptive_jobs_report_their_tiles_and_bad_thresholds_are_refused() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = start(config(&data)).await;
    let client = Client::new(&server);
    for (settings, field) in [
        (json!({"noise_threshold": -1.0}), "settings.noise_threshold"),
        (json!({"noise_threshold": 0.0}), "settings.noise_threshold"),
        (json!({"min_spp": 8}), "settings.min_spp"),
        (
            json!({"noise_threshold": 0.01, "min_spp": 1}),
            "settings.min_spp",
        ),
        (json!({"adaptive_goal": "image"}), "settings.adaptive_goal"),
        (
            json!({"noise_threshold": 0.01, "adaptive_goal": "pixels"}),
            "settings.adaptive_goal",
        ),
        (json!({"adaptive_tile": 8}), "settings.adaptive_tile"),
        (
            json!({"noise_threshold": 0.01, "adaptive_tile": 12}),
            "settings.adaptive_tile",
        ),
        (
            json!({"noise_threshold": 0.01, "adaptive_tile": -8}),
            "settings.adaptive_tile",
        ),
    ] {
        let r = client
            .post_json(json!({"scene": small_scene(), "settings": settings}))
            .await;
        assert_eq!(r.status(), 422, "{settings}");
        let body: Value = r.json().await.unwrap();
        assert_eq!(body["error"]["field"], field, "{body}");
    }
    // Half the view black (the box's open front is outside it): those tiles
    // stop at the first check.
    let settings =
        json!({"width": 32, "height": 32, "spp": 64, "noise_threshold": 0.05, "min_spp": 4});
    let job = client.submit(small_scene(), settings).await;
    let id = job["id"].as_str().unwrap();
    let done = client.wait_for(id, "done").await;
    let adaptive = &done["adaptive"];
    assert_eq!(adaptive["tiles"], 4, "{done}");
    assert!(adaptive["checks"].as_u64().unwrap() >= 1, "{done}");
    let spent = adaptive["samples_spent"].as_u64().unwrap();
    assert!(spent > 0 && spent < 32 * 32 * 64, "{done}");
    assert!(
        adaptive["estimated_rel_mse"].as_f64().unwrap() > 0.0,
        "{done}"
    );
    assert_eq!(done["settings"]["noise_threshold"], 0.05);
    server.stop().await.unwrap();
}
