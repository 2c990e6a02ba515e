//! The memory bounds hold against the worst of every bounded input at once:
//! the server's resident memory grows by no more than what it reports as
//! its bound (`caustic_memory_bound_bytes`, logged at start-up).

use crate::support::*;
use futures_util::SinkExt;
use serde_json::{Value, json};
use std::time::Duration;
use tokio::io::AsyncWriteExt;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::tungstenite::protocol::frame::Frame;
use tokio_tungstenite::tungstenite::protocol::frame::coding::{Data, OpCode};

/// The child's resident memory.
fn rss_bytes(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).unwrap();
    let kib: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        .expect("VmRSS in /proc/PID/status");
    kib << 10
}

/// A native scene of `quads` quads, as JSON text: about 120 bytes a quad.
fn many_quads(quads: usize) -> String {
    let shapes: Vec<Value> = (0..quads)
        .map(|i| {
            let x = (i % 1000) as f64 * 0.001;
            json!({"type": "quad", "corner": [x, 0.0, -1.0], "edge_u": [0.001, 0.0, 0.0],
                   "edge_v": [0.0, 0.001, 0.0], "material": "white"})
        })
        .collect();
    json!({
        "camera": {"position": [0, 1, 3.4], "look_at": [0, 1, 0], "vfov": 40},
        "materials": {"white": {"type": "diffuse", "albedo": [0.7, 0.7, 0.7]}},
        "shapes": shapes,
    })
    .to_string()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_worst_of_every_bounded_input_at_once_stays_within_the_reported_bound() {
    let _serial = SERIAL.lock().await;
    let data = tempfile::tempdir().unwrap();
    let server = Process::start_with(
        data.path(),
        &[
            "--max-upload-mb",
            "8",
            "--max-parsing",
            "2",
            "--max-parse-mb",
            "64",
            "--max-texture-mb",
            "1",
            "--max-queued-mb",
            "16",
            "--max-viewers",
            "20",
            // Every big scene below is refused after it is parsed.
            "--max-triangles",
            "1000",
        ],
        &[],
    );
    let client = server.client();
    let addr: std::net::SocketAddr = server.addr.parse().unwrap();
    // A running job for the viewers (a finished one's stream ends), so
    // that the GPU's pipelines are in the baseline.
    let id = client
        .submit(
            small_scene(),
            json!({"width": 8, "height": 8, "spp": 1000000}),
        )
        .await;
    client
        .wait_until(&id, |j| j["spp_done"].as_u64() > Some(2))
        .await;
    let bound = metric(&client, "caustic_memory_bound_bytes").await as u64;
    let pid = server.child.id();
    let baseline = rss_bytes(pid);

    // Twenty viewers each park an unfinished fragmented message of 24 MiB
    // (the socket library allowed 64 MiB).
    let viewers = (0..20).map(|_| {
        let url = format!("ws://{addr}/api/v1/jobs/{id}/stream");
        async move {
            let Ok((mut ws, _)) = tokio_tungstenite::connect_async(url).await else {
                return;
            };
            let chunk = vec![b'x'; 64 << 10];
            let first = Frame::message(chunk.clone(), OpCode::Data(Data::Text), false);
            if ws.send(Message::Frame(first)).await.is_err() {
                return;
            }
            for _ in 0..383 {
                let more = Frame::message(chunk.clone(), OpCode::Data(Data::Continue), false);
                if ws.send(Message::Frame(more)).await.is_err() {
                    return;
                }
            }
            tokio::time::sleep(Duration::from_secs(3)).await;
        }
    });
    let viewers = futures_util::future::join_all(viewers);
    // Two JSON scenes at the parse budget's largest, parsed at once (then
    // refused: too many triangles), and one over it (413 before parsing).
    let just_fits = many_quads(20_000);
    let over = many_quads(52_000);
    assert!(just_fits.len() * 20 < 64 << 20 && just_fits.len() * 20 > 40 << 20);
    assert!(over.len() * 20 > 64 << 20 && over.len() < 8 << 20);
    let uploads = [just_fits.clone(), just_fits, over].map(|scene| {
        let client = &client;
        async move {
            let body = format!(r#"{{"scene": {scene}}}"#);
            let r = client
                .http
                .post(client.url("/api/v1/jobs"))
                .header("content-type", "application/json")
                .body(body)
                .send()
                .await
                .unwrap();
            r.status().as_u16()
        }
    });
    // Bodies held: PATCHes of 60 KiB with their last bytes never sent, and
    // two uploads 7 MiB into their 8.
    let held = async {
        let mut streams = Vec::new();
        for _ in 0..20 {
            let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
            let head = "PATCH /api/v1/jobs/nope HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\ncontent-length: 65000\r\n\r\n";
            s.write_all(head.as_bytes()).await.unwrap();
            let _ = s.write_all(&vec![b' '; 60 << 10]).await;
            streams.push(s);
        }
        for _ in 0..2 {
            let mut s = tokio::net::TcpStream::connect(addr).await.unwrap();
            let head = format!(
                "POST /api/v1/jobs HTTP/1.1\r\nhost: x\r\ncontent-type: application/json\r\ncontent-length: {}\r\n\r\n",
                8 << 20
            );
            s.write_all(head.as_bytes()).await.unwrap();
            // The server may stop reading while the body budget is spent.
            let _ = tokio::time::timeout(Duration::from_secs(5), s.write_all(&vec![b' '; 7 << 20]))
                .await;
            streams.push(s);
        }
        tokio::time::sleep(Duration::from_secs(3)).await;
        streams
    };
    // The server's resident memory, sampled while all of it is in flight.
    let sampling = async {
        let mut peak = 0;
        for _ in 0..300 {
            peak = peak.max(rss_bytes(pid));
            tokio::time::sleep(Duration::from_millis(20)).await;
        }
        peak
    };
    let (_, statuses, streams, peak) = tokio::join!(
        viewers,
        futures_util::future::join_all(uploads),
        held,
        sampling
    );
    drop(streams);
    assert_eq!(
        statuses,
        [422, 422, 413],
        "parsed and refused; over the parse budget"
    );
    let grown = peak.saturating_sub(baseline);
    eprintln!(
        "resident memory grew {} MiB under a bound of {} MiB",
        grown >> 20,
        bound >> 20
    );
    assert!(
        grown <= bound,
        "resident memory grew {} MiB, past the reported bound of {} MiB",
        grown >> 20,
        bound >> 20
    );
    // And the server still serves.
    let r = client
        .http
        .get(client.url("/healthz"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    server.kill();
}
