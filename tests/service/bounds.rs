//! Bounded memory and connections: one client cannot stop the server
//! serving the others.

use crate::support::*;
use caustic::server::{Retention, ServeConfig};
use futures_util::StreamExt;
use serde_json::{Value, json};
use std::time::{Duration, Instant};
use tokio::io::{AsyncReadExt, AsyncWriteExt};

/// Reads from `stream` until it closes; returns how long that took.
async fn time_until_closed(stream: &mut tokio::net::TcpStream, limit: Duration) -> Duration {
    let start = Instant::now();
    let mut buf = [0u8; 4096];
    loop {
        match tokio::time::timeout(limit, stream.read(&mut buf)).await {
            Ok(Ok(0)) | Ok(Err(_)) => return start.elapsed(),
            Ok(Ok(_)) => {}
            Err(_) => panic!("the connection stayed open for {limit:?}"),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn idle_and_slow_clients_are_cut_off_and_a_flood_leaves_healthz_answering() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = start(ServeConfig {
        max_connections: 8,
        header_timeout: Duration::from_secs(1),
        body_timeout: Duration::from_secs(1),
        ..config(data.path())
    })
    .await;
    let client = Client::new(server.addr);

    // A connection that never sends its headers is closed.
    let mut silent = tokio::net::TcpStream::connect(server.addr).await.unwrap();
    let took = time_until_closed(&mut silent, Duration::from_secs(10)).await;
    assert!(took >= Duration::from_millis(900), "{took:?}");

    // So is a keep-alive connection left idle after a request.
    let mut kept = tokio::net::TcpStream::connect(server.addr).await.unwrap();
    kept.write_all(b"GET /healthz HTTP/1.1\r\nhost: x\r\n\r\n")
        .await
        .unwrap();
    time_until_closed(&mut kept, Duration::from_secs(10)).await;

    // A body that stops arriving gets a 408 with the JSON error body.
    let mut slow = tokio::net::TcpStream::connect(server.addr).await.unwrap();
    slow.write_all(
        b"POST /api/v1/jobs HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\ncontent-length: 1000\r\n\r\n{\"scene\":",
    )
    .await
    .unwrap();
    let mut reply = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(10), slow.read_to_end(&mut reply)).await;
    let reply = String::from_utf8_lossy(&reply);
    assert!(reply.starts_with("HTTP/1.1 408"), "{reply}");
    assert!(reply.contains("\"code\":\"timeout\""), "{reply}");

    // So does a PATCH body, even for a job that does not exist.
    let mut slow = tokio::net::TcpStream::connect(server.addr).await.unwrap();
    slow.write_all(
        b"PATCH /api/v1/jobs/nope HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\ncontent-length: 100\r\n\r\n{",
    )
    .await
    .unwrap();
    let mut reply = Vec::new();
    let _ = tokio::time::timeout(Duration::from_secs(10), slow.read_to_end(&mut reply)).await;
    let reply = String::from_utf8_lossy(&reply);
    assert!(reply.starts_with("HTTP/1.1 408"), "{reply}");

    // A PATCH body is a camera: 64 KiB at most.
    let big = format!("{{\"camera\": \"{}\"}}", "x".repeat(100 << 10));
    let r = client
        .http
        .patch(client.url("/api/v1/jobs/nope"))
        .header("content-type", "application/json")
        .body(big)
        .send()
        .await
        .unwrap();
    expect_error(r, 413, "64 KiB").await;

    // Forty idle connections against a limit of eight: the newest evict
    // the oldest, and /healthz keeps answering.
    let mut flood = Vec::new();
    for _ in 0..40 {
        flood.push(tokio::net::TcpStream::connect(server.addr).await.unwrap());
    }
    for _ in 0..10 {
        let r = client
            .http
            .get(client.url("/healthz"))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
    }
    let open = metric(&client, "caustic_connections").await;
    assert!(open <= 8.0, "{open} connections open");
    drop(flood);
    server.stop().await.unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_viewer_that_stops_reading_is_dropped() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = start(ServeConfig {
        viewer_send_timeout: Duration::from_secs(1),
        ..config(data.path())
    })
    .await;
    let client = Client::new(server.addr);
    // A noisy 1 spp image of 1024x1024: megabytes of PNG tiles.
    let id = client
        .submit(
            small_scene(),
            json!({"width": 1024, "height": 1024, "spp": 1, "tile_size": 32}),
        )
        .await;
    client.wait_for(&id, "done").await;

    let socket = tokio::net::TcpSocket::new_v4().unwrap();
    socket.set_recv_buffer_size(4096).unwrap();
    let stream = socket.connect(server.addr).await.unwrap();
    let (ws, _) = tokio_tungstenite::client_async(
        format!("ws://{}/api/v1/jobs/{id}/stream", server.addr),
        stream,
    )
    .await
    .unwrap();
    let mut viewers = 0.0;
    for _ in 0..100 {
        viewers = metric(&client, "caustic_viewers").await;
        if viewers == 0.0 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(viewers, 0.0, "the stalled viewer is still counted");
    drop(ws);
    // A viewer that reads gets the whole image.
    let (mut reader, _) =
        tokio_tungstenite::connect_async(format!("ws://{}/api/v1/jobs/{id}/stream", server.addr))
            .await
            .unwrap();
    let mut tiles = 0;
    while let Some(Ok(m)) = reader.next().await {
        if m.is_binary() {
            tiles += 1;
        }
    }
    assert_eq!(tiles, 32 * 32);
    server.stop().await.unwrap();
}

/// A glTF whose one image declares `side` x `side` pixels.
fn gltf_with_image(side: u32) -> Vec<u8> {
    let img = image::GrayImage::new(side, side);
    let mut png = std::io::Cursor::new(Vec::new());
    img.write_to(&mut png, image::ImageFormat::Png).unwrap();
    use base64::Engine;
    let uri = format!(
        "data:image/png;base64,{}",
        base64::engine::general_purpose::STANDARD.encode(png.into_inner())
    );
    serde_json::to_vec(&json!({
        "asset": {"version": "2.0"},
        "images": [{"uri": uri}],
        "textures": [{"source": 0}],
    }))
    .unwrap()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn over_budget_textures_full_queues_and_old_results_are_refused_or_removed() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = start(ServeConfig {
        max_queue: 2,
        max_running: 1,
        retention: Retention {
            max_jobs: 2,
            check_every: Duration::from_millis(100),
            ..Default::default()
        },
        ..config(data.path())
    })
    .await;
    let client = Client::new(server.addr);

    // 11000 x 11000 texels (464 MiB decoded) in a small upload: refused
    // from the image's header, before decoding.
    let form = reqwest::multipart::Form::new().part(
        "scene",
        reqwest::multipart::Part::bytes(gltf_with_image(11000)).file_name("big.gltf"),
    );
    expect_error(client.post_multipart(form).await, 413, "texture budget").await;

    // Concurrent submissions never overfill the queue, and refusals say
    // when to come back.
    let long = json!({"width": 64, "height": 64, "spp": 1000000});
    let sends = (0..8).map(|_| client.post(json!({"scene": small_scene(), "settings": long})));
    let replies = futures_util::future::join_all(sends).await;
    let mut accepted = Vec::new();
    for r in replies {
        match r.status().as_u16() {
            201 => accepted.push(
                r.json::<Value>().await.unwrap()["id"]
                    .as_str()
                    .unwrap()
                    .to_owned(),
            ),
            503 => assert!(r.headers().contains_key("retry-after"), "{:?}", r.headers()),
            other => panic!("unexpected {other}"),
        }
    }
    let jobs = client.list().await;
    // In the queue (a job the worker is starting has left it).
    let queued = jobs.iter().filter(|j| j["queue_position"].is_u64()).count();
    assert!(queued <= 2, "{queued} queued");
    assert!(accepted.len() <= 3, "{} accepted", accepted.len());
    for id in &accepted {
        client.cancel(id).await;
    }

    // Deleting a finished job removes it and its files.
    let id = client
        .submit(small_scene(), json!({"width": 8, "height": 8, "spp": 1}))
        .await;
    client.wait_for(&id, "done").await;
    let folder = data.path().join("jobs").join(&id);
    assert!(folder.join("image.exr").exists());
    let r = client.delete(&id).await;
    assert_eq!(r.status(), 204);
    assert_eq!(client.job_status(&id).await, 404);
    assert!(!folder.exists());

    // The retention policy keeps the two newest finished jobs.
    let mut ids = Vec::new();
    for _ in 0..4 {
        let id = client
            .submit(small_scene(), json!({"width": 8, "height": 8, "spp": 1}))
            .await;
        client.wait_for(&id, "done").await;
        ids.push(id);
    }
    tokio::time::sleep(Duration::from_millis(500)).await;
    let jobs = client.list().await;
    let listed: Vec<&str> = jobs.iter().map(|j| j["id"].as_str().unwrap()).collect();
    assert_eq!(listed, &[ids[2].as_str(), ids[3].as_str()], "{jobs:?}");
    assert!(!data.path().join("jobs").join(&ids[0]).exists());
    server.stop().await.unwrap();
}

/// Opens a connection and sends `head` and the first bytes of a body that
/// then stops arriving.
async fn trickle(addr: std::net::SocketAddr, head: &str) -> tokio::net::TcpStream {
    let mut stream = tokio::net::TcpStream::connect(addr).await.unwrap();
    stream.write_all(head.as_bytes()).await.unwrap();
    stream
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn trickled_bodies_hold_no_parse_permit_and_crawling_connections_make_room() {
    let data = tempfile::tempdir().unwrap();
    let _serial = SERIAL.lock().await;
    let server = start(ServeConfig {
        max_connections: 16,
        max_parsing: 2,
        body_timeout: Duration::from_secs(60),
        ..config(data.path())
    })
    .await;
    let client = Client::new(server.addr);
    // Two uploads trickled (as many as there are parse permits), then
    // PATCH bodies for a job that does not exist, beyond the connection
    // limit: each holds its connection with a request in progress.
    let mut held = Vec::new();
    for _ in 0..2 {
        held.push(
            trickle(
                server.addr,
                "POST /api/v1/jobs HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\ncontent-length: 100000\r\n\r\n{\"scene\": {",
            )
            .await,
        );
    }
    for _ in 0..20 {
        held.push(
            trickle(
                server.addr,
                "PATCH /api/v1/jobs/nope HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\ncontent-length: 1000\r\n\r\n{",
            )
            .await,
        );
    }
    // Past the grace, the slowest bodies (the PATCHes: one byte each) crawl.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    for _ in 0..5 {
        let r = client
            .http
            .get(client.url("/healthz"))
            .send()
            .await
            .expect("/healthz answers while every connection trickles a body");
        assert_eq!(r.status(), 200);
    }
    // The trickled uploads hold no parse permit: a submission is parsed at
    // once (it waited 10 s and got 503 when they did).
    let started = Instant::now();
    let r = client
        .post(json!({"scene": small_scene(), "settings": {"width": 8, "height": 8, "spp": 1}}))
        .await;
    assert_eq!(r.status(), 201, "{:?}", r.text().await);
    assert!(
        started.elapsed() < Duration::from_secs(5),
        "{:?}",
        started.elapsed()
    );
    // The uploads were not the ones evicted: they still send.
    for upload in &mut held[..2] {
        upload
            .write_all(b" ")
            .await
            .expect("the upload is still open");
    }
    // An evicted connection's task ends a moment after the connection that
    // evicted it is counted.
    let mut open = f64::INFINITY;
    for _ in 0..40 {
        open = metric(&client, "caustic_connections").await;
        if open <= 16.0 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    assert!(open <= 16.0, "{open} connections open");
    drop(held);
    server.stop().await.unwrap();
}
