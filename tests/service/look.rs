//! What a viewer chooses to see (issue 24): looks of the streamed tiles
//! (exposure, tonemap, channel) chosen in the URL or by a `view` message,
//! and the pixel endpoint, checked against the job's EXR.

use crate::support::{Client, SERIAL, config, expect_error, small_scene, start};
use caustic::server::protocol::{StreamEvent, TileHeader};
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::time::Duration;
use tokio_tungstenite::tungstenite::Message;

const SIZE: u32 = 32;

fn srgb_byte(linear: f32) -> u8 {
    let x = linear.clamp(0.0, 1.0);
    let s = if x <= 0.0031308 {
        12.92 * x
    } else {
        1.055 * x.powf(1.0 / 2.4) - 0.055
    };
    (s * 255.0 + 0.5) as u8
}

/// Tiles of one stream pasted together, and its events.
#[derive(Default)]
struct Stream {
    canvas: Option<image::RgbImage>,
    tiles_by_view: std::collections::BTreeMap<u64, usize>,
    errors: Vec<String>,
}

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// Reads until the socket closes, or until `until` holds.
async fn read(ws: &mut Socket, seen: &mut Stream, until: impl Fn(&Stream) -> bool) {
    seen.canvas
        .get_or_insert_with(|| image::RgbImage::new(SIZE, SIZE));
    let deadline = tokio::time::Instant::now() + Duration::from_secs(120);
    while !until(seen) {
        let Ok(Some(msg)) = tokio::time::timeout_at(deadline, ws.next()).await else {
            return;
        };
        match msg.expect("a WebSocket message") {
            Message::Binary(bytes) => {
                let (header, png) = TileHeader::split(&bytes).unwrap();
                let tile = image::load_from_memory(png).unwrap().to_rgb8();
                let (x, y) = (header.x as i64, header.y as i64);
                image::imageops::replace(seen.canvas.as_mut().unwrap(), &tile, x, y);
                *seen.tiles_by_view.entry(header.view).or_default() += 1;
            }
            Message::Text(text) => {
                let event: StreamEvent = serde_json::from_str(&text).unwrap();
                if let StreamEvent::Error { message, .. } = event {
                    seen.errors.push(message);
                }
            }
            Message::Close(_) => return,
            _ => {}
        }
    }
}

async fn connect(client: &Client, id: &str, query: &str) -> Socket {
    let url = client
        .url(&format!("/api/v1/jobs/{id}/stream?{query}"))
        .replacen("http", "ws", 1);
    tokio_tungstenite::connect_async(url)
        .await
        .expect("WebSocket connects")
        .0
}

async fn pixel(client: &Client, id: &str, query: &str) -> reqwest::Response {
    client
        .http
        .get(client.url(&format!("/api/v1/jobs/{id}/pixel?{query}")))
        .send()
        .await
        .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn looks_and_pixels_read_the_film_as_the_exr_has_it() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let server = start(config(data.path())).await;
    let client = Client::new(server.addr);
    let id = client
        .submit(
            small_scene(),
            json!({"width": SIZE, "height": SIZE, "spp": 16, "tile_size": 16}),
        )
        .await;
    client.wait_for(&id, "done").await;
    let exr = client.exr(&id).await;

    // Exposure +1 and the clamp tonemap, chosen in the URL: every byte is
    // the sRGB of twice the EXR's value, clipped.
    let mut ws = connect(&client, &id, "exposure=1&tonemap=clamp").await;
    let mut seen = Stream::default();
    read(&mut ws, &mut seen, |_| false).await;
    assert_eq!(seen.tiles_by_view.get(&0), Some(&4), "every tile once");
    let canvas = seen.canvas.take().unwrap();
    for (i, p) in canvas.pixels().enumerate() {
        let expected = exr[i].map(|v| srgb_byte(2.0 * v));
        for c in 0..3 {
            assert!(
                (p.0[c] as i32 - expected[c] as i32).abs() <= 1,
                "pixel {i}: {:?} against {expected:?}",
                p.0
            );
        }
    }

    // The pixel endpoint: the EXR's value, its standard error and samples.
    let (x, y) = (11u32, 20u32);
    let r = pixel(&client, &id, &format!("x={x}&y={y}")).await;
    assert_eq!(r.status(), 200);
    let v: Value = r.json().await.unwrap();
    let rgb: Vec<f32> = serde_json::from_value(v["rgb"].clone()).unwrap();
    assert_eq!(rgb, exr[(y * SIZE + x) as usize].to_vec(), "{v}");
    assert_eq!(v["spp"], 16);
    let se: Vec<f32> = serde_json::from_value(v["standard_error"].clone()).unwrap();
    assert!(se.iter().all(|s| s.is_finite() && *s >= 0.0), "{v}");
    assert!(
        se.iter().any(|s| *s > 0.0),
        "16 samples of a lit wall vary: {v}"
    );
    let albedo: Vec<f32> = serde_json::from_value(v["albedo"].clone()).unwrap();

    // The albedo channel's tile at that pixel is the endpoint's albedo.
    let mut ws = connect(&client, &id, "channel=albedo&tonemap=clamp").await;
    let mut seen = Stream::default();
    read(&mut ws, &mut seen, |_| false).await;
    assert!(seen.errors.is_empty(), "{:?}", seen.errors);
    let shown = seen.canvas.unwrap().get_pixel(x, y).0;
    for c in 0..3 {
        assert!((shown[c] as i32 - srgb_byte(albedo[c]) as i32).abs() <= 1);
    }

    // Bad requests name their parameter.
    for (query, field) in [
        ("x=32&y=0", "x"),
        ("x=0&y=-1", "y"),
        ("x=a&y=0", "x"),
        ("x=0", "y"),
        ("x=0&y=0&denoised=maybe", "denoised"),
    ] {
        let body = expect_error(pixel(&client, &id, query).await, 422, "").await;
        assert_eq!(body["error"]["field"], field, "{query}: {body}");
    }
    for (query, field) in [
        ("tonemap=reinhard", "tonemap"),
        ("channel=alpha", "channel"),
        ("exposure=bright", "exposure"),
        ("exposure=99", "exposure"),
    ] {
        let r = client
            .http
            .get(client.url(&format!("/api/v1/jobs/{id}/stream?{query}")))
            .send()
            .await
            .unwrap();
        let body = expect_error(r, 422, "").await;
        assert_eq!(body["error"]["field"], field, "{query}: {body}");
    }
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_view_message_resends_every_tile_in_the_new_look() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let server = start(config(data.path())).await;
    let client = Client::new(server.addr);
    let id = client
        .submit(
            small_scene(),
            json!({"width": SIZE, "height": SIZE, "spp": 100000, "tile_size": 16, "stream_interval_ms": 20}),
        )
        .await;
    let mut ws = connect(&client, &id, "").await;
    let mut seen = Stream::default();
    read(&mut ws, &mut seen, |s| s.tiles_by_view.get(&0) >= Some(&4)).await;

    // A malformed message is answered with an error; the stream goes on.
    ws.send(Message::Text(r#"{"type":"view","gamma":2}"#.into()))
        .await
        .unwrap();
    read(&mut ws, &mut seen, |s| !s.errors.is_empty()).await;
    assert!(seen.errors[0].contains("gamma"), "{:?}", seen.errors);

    // The normal channel needs the film's planes: the worker publishes
    // them from its next frame, and all four tiles come in view 1.
    ws.send(Message::Text(
        r#"{"type":"view","channel":"normal"}"#.into(),
    ))
    .await
    .unwrap();
    read(&mut ws, &mut seen, |s| s.tiles_by_view.get(&1) >= Some(&4)).await;
    assert!(
        seen.tiles_by_view.get(&1) >= Some(&4),
        "{:?}",
        seen.tiles_by_view
    );
    // The back wall faces the camera (+z in the Cornell box's frame is
    // toward the viewer): its normal's blue is high, (n + 1) / 2.
    let centre = seen
        .canvas
        .as_ref()
        .unwrap()
        .get_pixel(SIZE / 2, SIZE / 2)
        .0;
    assert!(centre[2] > 200, "{centre:?}");
    let r = client.cancel(&id).await;
    assert!(r.status().is_success());
    server.stop().await.unwrap();
}

/// A finished job read back from disk keeps its planes (planes.exr): the
/// inspector's standard error and the other channels; without the file,
/// the pixel has no standard error and a channel view says why.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_result_read_back_from_disk_keeps_its_planes() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    // No result cache: every read goes to the files.
    let server = start(caustic::server::ServeConfig {
        result_cache_bytes: 0,
        ..config(data.path())
    })
    .await;
    let client = Client::new(server.addr);
    let id = client
        .submit(
            small_scene(),
            json!({"width": SIZE, "height": SIZE, "spp": 4, "tile_size": 16}),
        )
        .await;
    client.wait_for(&id, "done").await;
    let exr = client.exr(&id).await;
    let v: Value = pixel(&client, &id, "x=3&y=4").await.json().await.unwrap();
    let rgb: Vec<f32> = serde_json::from_value(v["rgb"].clone()).unwrap();
    assert_eq!(rgb, exr[(4 * SIZE + 3) as usize].to_vec(), "{v}");
    assert!(
        v["standard_error"].is_array() && v["albedo"].is_array(),
        "{v}"
    );
    assert_eq!(v["spp"], 4, "{v}");
    let mut ws = connect(&client, &id, "channel=depth").await;
    let mut seen = Stream::default();
    read(&mut ws, &mut seen, |_| false).await;
    assert_eq!(seen.tiles_by_view.get(&0), Some(&4), "{:?}", seen.errors);

    std::fs::remove_file(data.path().join("jobs").join(&id).join("planes.exr")).unwrap();
    let v: Value = pixel(&client, &id, "x=3&y=4").await.json().await.unwrap();
    assert!(
        v["standard_error"].is_null() && v["albedo"].is_null(),
        "{v}"
    );
    let mut ws = connect(&client, &id, "channel=depth").await;
    let mut seen = Stream::default();
    read(&mut ws, &mut seen, |_| false).await;
    assert!(seen.tiles_by_view.is_empty());
    assert!(
        seen.errors.iter().any(|e| e.contains("without its planes")),
        "{:?}",
        seen.errors
    );
    server.stop().await.unwrap();
}

/// A finished job's record keeps its convergence curve (the checkpoints'
/// and the last frame's estimated relMSE, no viewer needed), across a
/// restart; a cancelled job keeps the planes of its image so far.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn records_keep_the_convergence_curve_and_a_cancelled_image_its_planes() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let server = start(config(data.path())).await;
    let client = Client::new(server.addr);
    // Enough samples for passes of fewer than the checkpoints' 4x steps.
    let finished = client
        .submit(
            small_scene(),
            json!({"width": SIZE, "height": SIZE, "spp": 512}),
        )
        .await;
    let done = client.wait_for(&finished, "done").await;
    let curve = done["convergence"].as_array().unwrap().clone();
    let spp: Vec<u64> = curve.iter().map(|p| p["spp"].as_u64().unwrap()).collect();
    let error: Vec<f64> = curve
        .iter()
        .map(|p| p["estimated_rel_mse"].as_f64().unwrap())
        .collect();
    assert!(curve.len() >= 2, "{done}");
    assert!(spp.windows(2).all(|w| w[0] < w[1]), "{spp:?}");
    assert_eq!(*spp.last().unwrap(), 512, "{done}");
    // The estimate falls with the samples, slower than 1/spp here (about
    // spp^-0.45: with few samples the glass's rare caustic paths are
    // missing from the variance too), but surely faster than spp^-0.25.
    // Where the first point lies depends on the passes' timing.
    assert!(error.windows(2).all(|w| w[1] < w[0]), "{spp:?} {error:?}");
    let bound = error[0] * (spp[0] as f64 / 512.0).powf(0.25);
    assert!(error[error.len() - 1] < bound, "{spp:?} {error:?}");

    let cancelled = client
        .submit(
            small_scene(),
            json!({"width": SIZE, "height": SIZE, "spp": 1000000}),
        )
        .await;
    let running = client
        .wait_until(&cancelled, |j| j["spp_done"].as_u64() >= Some(4))
        .await;
    let r = client.cancel(&cancelled).await;
    assert!(r.status().is_success());
    let planes = data.path().join("jobs").join(&cancelled).join("planes.exr");
    let deadline = std::time::Instant::now() + Duration::from_secs(60);
    while !planes.exists() {
        assert!(
            std::time::Instant::now() < deadline,
            "no planes.exr for the cancelled job"
        );
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    server.stop().await.unwrap();

    let server = start(config(data.path())).await;
    let client = Client::new(server.addr);
    let restored = client.job(&finished).await;
    assert_eq!(restored["convergence"], done["convergence"], "{restored}");
    let v: Value = pixel(&client, &cancelled, "x=3&y=4")
        .await
        .json()
        .await
        .unwrap();
    assert!(v["standard_error"].is_array(), "{v}");
    assert!(v["spp"].as_u64() >= running["spp_done"].as_u64(), "{v}");
    server.stop().await.unwrap();
}

/// Flow control: without acks the server stops at the window; each ack
/// lets more through, and acking everything delivers the whole image.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_viewer_with_a_window_gets_no_more_than_it_acknowledged() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let server = start(config(data.path())).await;
    let client = Client::new(server.addr);
    let id = client
        .submit(
            small_scene(),
            json!({"width": 256, "height": 256, "spp": 2, "tile_size": 16}),
        )
        .await;
    client.wait_for(&id, "done").await;
    let window = 65536u64;
    let mut ws = connect(&client, &id, &format!("window={window}")).await;
    let (mut bytes, mut tiles) = (0u64, 0usize);
    // Without acks: tiles until the window is full, then nothing.
    loop {
        match tokio::time::timeout(Duration::from_millis(1500), ws.next()).await {
            Err(_) => break,
            Ok(Some(Ok(Message::Binary(b)))) => {
                bytes += b.len() as u64;
                tiles += 1;
            }
            Ok(Some(Ok(Message::Close(_)))) | Ok(None) => panic!("closed before acks"),
            Ok(_) => {}
        }
    }
    assert!(
        tiles > 0 && tiles < 256,
        "{tiles} of 256 tiles without an ack"
    );
    assert!(bytes <= window + 4096, "{bytes} bytes unacknowledged");
    // Acking every tile as it comes: the rest of the 256 tiles, then close.
    let ack = |n: u64| Message::Text(json!({"type": "ack", "bytes": n}).to_string().into());
    ws.send(ack(bytes)).await.unwrap();
    let deadline = tokio::time::Instant::now() + Duration::from_secs(60);
    loop {
        match tokio::time::timeout_at(deadline, ws.next())
            .await
            .expect("tiles flow")
        {
            Some(Ok(Message::Binary(b))) => {
                bytes += b.len() as u64;
                tiles += 1;
                // The server closes after the last tile: a late ack may
                // find the socket gone.
                let _ = ws.send(ack(bytes)).await;
            }
            Some(Ok(Message::Close(_))) | None => break,
            Some(Ok(_)) => {}
            Some(Err(e)) => panic!("{e}"),
        }
    }
    assert_eq!(tiles, 256, "every tile once");
    server.stop().await.unwrap();
}
