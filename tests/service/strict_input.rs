//! Input that is accepted must render; input that cannot is refused with a
//! 4xx naming the field, before anything is queued.

use crate::support::*;
use caustic::server::ServeConfig;
use serde_json::{Value, json};

/// Posts `body` and expects `status`, an error body whose message contains
/// `says`; returns the body.
async fn refused(client: &Client, body: Value, status: u16, says: &str) -> Value {
    expect_error(client.post(body).await, status, says).await
}

fn multipart(parts: Vec<(&str, Vec<u8>)>) -> reqwest::multipart::Form {
    // Names as browsers send them (reqwest would write `a/b` as `name*=`).
    let mut form = reqwest::multipart::Form::new().percent_encode_noop();
    for (name, bytes) in parts {
        form = form.part(
            name.to_owned(),
            reqwest::multipart::Part::bytes(bytes).file_name(name.to_owned()),
        );
    }
    form
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn out_of_range_numbers_are_refused_in_every_format() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = start(config(data.path())).await;
    let client = Client::new(server.addr);

    // 70 requests with an absurd time limit: refused, so the queue stays free.
    for _ in 0..70 {
        let body = refused(
            &client,
            json!({"scene": small_scene(), "settings": {"time_limit_s": 1e20}}),
            422,
            "time_limit_s",
        )
        .await;
        assert_eq!(body["error"]["field"], "settings.time_limit_s");
    }

    let mut s = small_scene();
    s["camera"]["position"] = json!([1e39, 0, 0]);
    refused(&client, json!({ "scene": s }), 422, "camera: position").await;

    let mut s = small_scene();
    let sphere = s["shapes"]
        .as_array_mut()
        .unwrap()
        .iter_mut()
        .find(|sh| sh["type"] == "sphere")
        .unwrap();
    sphere["center"] = json!([1e300, 0, 0]);
    refused(&client, json!({ "scene": s }), 422, "sphere bounds").await;

    let mut s = small_scene();
    s["materials"]["light"]["emission"] = json!([3e38, 3e38, 3e38]);
    refused(&client, json!({ "scene": s }), 422, "emission").await;

    let mut s = small_scene();
    s["materials"]["white"]["albedo"] = json!([5, 5, 5]);
    refused(
        &client,
        json!({ "scene": s }),
        422,
        "albedo must be in [0, 1]",
    )
    .await;

    let mut s = small_scene();
    s["camera"]["up"] = json!([0, 0, -1]);
    refused(&client, json!({ "scene": s }), 422, "parallel").await;

    // CIS 565: an emittance beyond the radiance bound.
    let mut cis: Value =
        serde_json::from_str(&std::fs::read_to_string(repo("scenes/cornell_cis565.json")).unwrap())
            .unwrap();
    cis["Materials"]["light"]["EMITTANCE"] = json!(1e30);
    refused(&client, json!({ "scene": cis }), 422, "emission").await;

    // An OBJ vertex outside f32's range, uploaded beside a native scene.
    let mut s = small_scene();
    s["shapes"] = json!([{ "type": "mesh", "file": "m.obj", "material": "white" }]);
    let obj = b"v 0 0 0\nv 1e39 0 0\nv 0 1 0\nf 1 2 3\n".to_vec();
    let form = multipart(vec![
        ("scene", serde_json::to_vec(&s).unwrap()),
        ("m.obj", obj),
    ]);
    expect_error(client.post_multipart(form).await, 422, "m.obj").await;

    // An environment map with a NaN pixel.
    let mut pixels = vec![0.5f32; 4 * 2 * 3];
    pixels[7] = f32::NAN;
    let exr = image::Rgb32FImage::from_raw(4, 2, pixels).unwrap();
    let mut bytes = std::io::Cursor::new(Vec::new());
    exr.write_to(&mut bytes, image::ImageFormat::OpenExr)
        .unwrap();
    let mut s = small_scene();
    s["environment"] = json!({ "type": "map", "file": "sky.exr" });
    let form = multipart(vec![
        ("scene", serde_json::to_vec(&s).unwrap()),
        ("sky.exr", bytes.into_inner()),
    ]);
    expect_error(client.post_multipart(form).await, 422, "pixel (2, 0)").await;

    // Nothing above was queued; a valid job renders at once.
    let jobs = client.list().await;
    assert!(jobs.is_empty(), "{jobs:?}");
    let id = client
        .submit(small_scene(), json!({"width": 16, "height": 16, "spp": 2}))
        .await;
    client.wait_for(&id, "done").await;
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn scenes_that_render_black_are_accepted_with_a_warning() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = start(config(data.path())).await;
    let client = Client::new(server.addr);

    let mut dark = small_scene();
    dark["materials"]["light"]["emission"] = json!([0, 0, 0]);
    let id = client
        .submit(dark, json!({"width": 8, "height": 8, "spp": 1}))
        .await;
    let job = client.wait_for(&id, "done").await;
    assert!(job["warnings"].to_string().contains("no light"), "{job}");

    let mut away = small_scene();
    away["camera"]["look_at"] = json!([0, 1, 10]);
    let id = client
        .submit(away, json!({"width": 8, "height": 8, "spp": 1}))
        .await;
    let job = client.wait_for(&id, "done").await;
    assert!(
        job["warnings"]
            .to_string()
            .contains("no geometry is in the camera's view"),
        "{job}"
    );

    // An uploaded file the scene never names is reported, not ignored.
    let form = multipart(vec![
        ("scene", serde_json::to_vec(&small_scene()).unwrap()),
        ("extra.bin", vec![1, 2, 3]),
    ]);
    let r = client.post_multipart(form).await;
    assert_eq!(r.status(), 201);
    let job: Value = r.json().await.unwrap();
    assert_eq!(
        job["warnings"],
        json!([{"kind": "unused_upload", "message": "uploaded parts the scene does not use: extra.bin"}]),
        "{job}"
    );

    let id = client
        .submit(small_scene(), json!({"width": 8, "height": 8, "spp": 1}))
        .await;
    let job = client.wait_for(&id, "done").await;
    assert_eq!(job["warnings"], json!([]), "{job}");
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn ambiguous_or_malformed_requests_get_json_errors() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = start(ServeConfig {
        token: Some("s3cret".into()),
        ..config(data.path())
    })
    .await;
    let client = Client::new(server.addr);
    let url = client.url("/api/v1/jobs");
    let scene = serde_json::to_vec(&small_scene()).unwrap();
    let post = |form: reqwest::multipart::Form| {
        client
            .http
            .post(&url)
            .header("authorization", "bearer s3cret")
            .multipart(form)
            .send()
    };

    for (what, parts) in [
        (
            "scene",
            vec![("scene", scene.clone()), ("scene", scene.clone())],
        ),
        (
            "settings",
            vec![
                ("scene", scene.clone()),
                ("settings", b"{}".to_vec()),
                ("settings", b"{\"spp\": 2}".to_vec()),
            ],
        ),
    ] {
        let r = post(multipart(parts)).await.unwrap();
        assert_eq!(r.status(), 400, "two {what} parts");
        let body: Value = r.json().await.unwrap();
        assert_eq!(body["error"]["field"], what, "{body}");
        assert!(
            body["error"]["message"].as_str().unwrap().contains("two"),
            "{body}"
        );
    }

    // Parts whose names no disk can hold side by side, or at all: a 422
    // naming the part, and none of the server's paths in the message.
    let long = format!("textures/{}.png", "x".repeat(300));
    for (names, field) in [
        (vec!["a", "a/b.bin"], "a/b.bin"),
        (vec![long.as_str()], long.as_str()),
    ] {
        let mut parts = vec![("scene", scene.clone())];
        parts.extend(names.iter().map(|n| (*n, vec![1u8])));
        let r = post(multipart(parts)).await.unwrap();
        let status = r.status();
        let body: Value = r.json().await.unwrap();
        assert_eq!(status, 422, "{names:?}: {body}");
        assert_eq!(body["error"]["field"], field, "{body}");
        let message = body["error"]["message"].as_str().unwrap();
        assert!(!message.contains(&*data.path().to_string_lossy()), "{body}");
    }

    // A GLB whose header says it is shorter than it is.
    let mut short = glb(&json!({"asset": {"version": "2.0"}}));
    let declared = short.len() as u32 - 8;
    short[8..12].copy_from_slice(&declared.to_le_bytes());
    let r = post(multipart(vec![("scene", short)])).await.unwrap();
    assert_eq!(r.status(), 422);
    let body: Value = r.json().await.unwrap();
    assert!(
        body["error"]["message"]
            .as_str()
            .unwrap()
            .contains("GLB header declares"),
        "{body}"
    );

    // The scheme is case-insensitive (RFC 9110); the token is not.
    for (header, status) in [
        ("bearer s3cret", 200),
        ("BEARER   s3cret", 200),
        ("Bearer S3CRET", 401),
        ("Basic s3cret", 401),
    ] {
        let r = client
            .http
            .get(client.url("/api/v1/jobs"))
            .header("authorization", header)
            .send()
            .await
            .unwrap();
        assert_eq!(r.status().as_u16(), status, "{header}");
    }

    let id = {
        let r = client
            .http
            .post(&url)
            .bearer_auth("s3cret")
            .json(&json!({"scene": small_scene(), "settings": {"width": 8, "height": 8, "spp": 1}}))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 201);
        r.json::<Value>().await.unwrap()["id"]
            .as_str()
            .unwrap()
            .to_owned()
    };
    let r = client
        .http
        .get(client.url(&format!("/api/v1/jobs/{id}/image.png?denoised=maybe")))
        .bearer_auth("s3cret")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["error"]["code"], "bad_request", "{body}");

    let r = client
        .http
        .put(client.url("/api/v1/jobs"))
        .bearer_auth("s3cret")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 405);
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["error"]["code"], "method_not_allowed", "{body}");

    let r = client
        .http
        .get(client.url(&format!("/api/v1/jobs/{id}/stream")))
        .bearer_auth("s3cret")
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 400, "a stream without a WebSocket upgrade");
    let body: Value = r.json().await.unwrap();
    assert_eq!(body["error"]["code"], "bad_request", "{body}");
    server.stop().await.unwrap();
}
