//! Measures the server's streaming costs: time from POST to the first tile on
//! a WebSocket, and samples/s of one job watched by 0 and by 20 viewers.
//!
//! cargo run --release --example stream_overhead -- [WIDTH HEIGHT SPP]
//! Prints one JSON object; docs/benchmarks.md records the results.

use caustic::server::{ServeConfig, Server};
use futures_util::StreamExt;
use serde_json::{Value, json};
use std::time::{Duration, Instant};
use tokio_tungstenite::tungstenite::Message;

const SCENE: &str = include_str!("../scenes/cornell_box.json");

async fn submit(http: &reqwest::Client, base: &str, settings: Value) -> String {
    let scene: Value = serde_json::from_str(SCENE).unwrap();
    let job: Value = http
        .post(format!("{base}/api/v1/jobs"))
        .json(&json!({ "scene": scene, "settings": settings }))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    job["id"].as_str().unwrap().to_owned()
}

async fn wait_done(http: &reqwest::Client, base: &str, id: &str) -> Value {
    loop {
        let job: Value = http
            .get(format!("{base}/api/v1/jobs/{id}"))
            .send()
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        if job["state"] == "done" {
            return job;
        }
        assert_ne!(job["state"], "failed", "{job}");
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
}

/// Reads a job's stream to the end; returns the bytes received.
async fn view(addr: std::net::SocketAddr, id: String) -> usize {
    let (mut ws, _) =
        tokio_tungstenite::connect_async(format!("ws://{addr}/api/v1/jobs/{id}/stream"))
            .await
            .unwrap();
    let mut bytes = 0;
    while let Some(Ok(msg)) = ws.next().await {
        match msg {
            Message::Binary(b) => bytes += b.len(),
            Message::Text(t) => bytes += t.len(),
            Message::Close(_) => break,
            _ => {}
        }
    }
    bytes
}

#[tokio::main]
async fn main() {
    let args: Vec<u32> = std::env::args()
        .skip(1)
        .map(|a| a.parse().expect("WIDTH HEIGHT SPP"))
        .collect();
    let (width, height, spp) = match args.as_slice() {
        [w, h, s] => (*w, *h, *s),
        _ => (512, 512, 64),
    };
    let data_dir =
        std::env::temp_dir().join(format!("caustic-stream-bench-{}", std::process::id()));
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let server = Server::start(
        ServeConfig {
            data_dir: data_dir.clone(),
            ..Default::default()
        },
        listener,
    )
    .await
    .unwrap();
    let addr = server.addr;
    let base = format!("http://{addr}");
    let http = reqwest::Client::new();
    let settings = json!({ "width": width, "height": height, "spp": spp });

    // Warm-up: pipeline compilation and first-use costs.
    let id = submit(&http, &base, json!({ "width": 16, "height": 16, "spp": 1 })).await;
    wait_done(&http, &base, &id).await;

    // Time to first tile, measured by a viewer connected right after the POST.
    let t0 = Instant::now();
    let id = submit(&http, &base, settings.clone()).await;
    let (mut ws, _) =
        tokio_tungstenite::connect_async(format!("ws://{addr}/api/v1/jobs/{id}/stream"))
            .await
            .unwrap();
    let mut first_tile = None;
    while let Some(Ok(msg)) = ws.next().await {
        if matches!(msg, Message::Binary(_)) {
            first_tile = Some(t0.elapsed());
            break;
        }
    }
    drop(ws);
    let job = wait_done(&http, &base, &id).await;
    let unwatched = job["samples_per_second"].as_f64().unwrap();

    let id = submit(&http, &base, settings.clone()).await;
    let viewers: Vec<_> = (0..20)
        .map(|_| tokio::spawn(view(addr, id.clone())))
        .collect();
    let job = wait_done(&http, &base, &id).await;
    let mut streamed = 0;
    for v in viewers {
        streamed += v.await.unwrap();
    }
    let watched = job["samples_per_second"].as_f64().unwrap();
    let adapter: Value = http
        .get(format!("{base}/readyz"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    println!(
        "{}",
        json!({
            "width": width, "height": height, "spp": spp,
            "adapter": adapter["adapter"],
            "time_to_first_tile_ms": first_tile.map(|d| d.as_secs_f64() * 1e3),
            "samples_per_second_0_viewers": unwatched,
            "samples_per_second_20_viewers": watched,
            "overhead_percent": 100.0 * (1.0 - watched / unwatched),
            "bytes_streamed_20_viewers": streamed,
        })
    );
    server.stop().await.unwrap();
    let _ = std::fs::remove_dir_all(data_dir);
}
