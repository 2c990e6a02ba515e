//! The web viewer in headless Chromium, driven over the DevTools protocol:
//! load `/`, upload a GLB through the file input, and watch the canvas fill
//! and the progress bar reach 100%. Chromium must be installed
//! (scripts/test.sh installs Debian's `chromium`); without it the test fails.

use caustic::server::{ServeConfig, Server};
use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;
use tokio_tungstenite::tungstenite::Message;

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

struct Browser {
    child: Child,
    socket: Socket,
    next_id: u64,
}

impl Drop for Browser {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

impl Browser {
    async fn launch(profile: &Path) -> Browser {
        let binary = ["chromium", "chromium-browser", "google-chrome"]
            .into_iter()
            .find(|b| {
                Command::new(b)
                    .arg("--version")
                    .stdout(Stdio::null())
                    .stderr(Stdio::null())
                    .status()
                    .is_ok()
            })
            .expect(
                "headless Chromium is required (apt-get install chromium; scripts/test.sh does it)",
            );
        let _ = std::fs::remove_dir_all(profile);
        std::fs::create_dir_all(profile).unwrap();
        let child = Command::new(binary)
            .args([
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--remote-debugging-port=0",
            ])
            .arg(format!("--user-data-dir={}", profile.display()))
            .arg("about:blank")
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .expect("starting Chromium");
        // Chromium writes the port it picked into the profile folder.
        let port_file = profile.join("DevToolsActivePort");
        let mut port = None;
        for _ in 0..300 {
            if let Ok(text) = std::fs::read_to_string(&port_file)
                && let Some(p) = text
                    .lines()
                    .next()
                    .and_then(|l| l.trim().parse::<u16>().ok())
            {
                port = Some(p);
                break;
            }
            tokio::time::sleep(Duration::from_millis(100)).await;
        }
        let port = port.expect("Chromium did not open its DevTools port");
        let targets: Vec<Value> = reqwest::get(format!("http://127.0.0.1:{port}/json/list"))
            .await
            .unwrap()
            .json()
            .await
            .unwrap();
        let page = targets
            .iter()
            .find(|t| t["type"] == "page")
            .expect("a page target");
        let (socket, _) =
            tokio_tungstenite::connect_async(page["webSocketDebuggerUrl"].as_str().unwrap())
                .await
                .unwrap();
        Browser {
            child,
            socket,
            next_id: 1,
        }
    }

    /// Sends a DevTools command and returns its result.
    async fn call(&mut self, method: &str, params: Value) -> Value {
        let id = self.next_id;
        self.next_id += 1;
        let msg = json!({ "id": id, "method": method, "params": params }).to_string();
        self.socket.send(Message::Text(msg.into())).await.unwrap();
        loop {
            let reply = tokio::time::timeout(Duration::from_secs(30), self.socket.next())
                .await
                .expect("DevTools replies")
                .unwrap()
                .unwrap();
            if let Message::Text(text) = reply {
                let v: Value = serde_json::from_str(&text).unwrap();
                if v["id"] == id {
                    assert!(v.get("error").is_none(), "{method}: {v}");
                    return v["result"].clone();
                }
            }
        }
    }

    async fn eval(&mut self, expression: &str) -> Value {
        let r = self
            .call(
                "Runtime.evaluate",
                json!({ "expression": expression, "returnByValue": true, "awaitPromise": true }),
            )
            .await;
        assert!(r.get("exceptionDetails").is_none(), "{expression}: {r}");
        r["result"]["value"].clone()
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_viewer_uploads_a_glb_and_shows_it_converge() {
    let temp = tempfile::tempdir().unwrap();
    let dir = temp.path();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let server = Server::start(
        ServeConfig {
            data_dir: dir.join("data"),
            ..Default::default()
        },
        listener,
    )
    .await
    .unwrap();
    let glb: PathBuf =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/gltf/BoxTextured/BoxTextured.glb");
    assert!(glb.exists(), "test data missing: {}", glb.display());

    let mut browser = Browser::launch(&dir.join("profile")).await;
    browser.call("Page.enable", json!({})).await;
    browser
        .call(
            "Page.navigate",
            json!({ "url": format!("http://{}/", server.addr) }),
        )
        .await;
    for _ in 0..100 {
        if browser.eval("document.readyState").await == "complete" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(browser.eval("document.title").await, "caustic");

    let document = browser.call("DOM.getDocument", json!({})).await;
    let input = browser
        .call(
            "DOM.querySelector",
            json!({ "nodeId": document["root"]["nodeId"], "selector": "#file" }),
        )
        .await;
    browser
        .call("DOM.setFileInputFiles", json!({ "nodeId": input["nodeId"], "files": [glb.canonicalize().unwrap().to_str().unwrap()] }))
        .await;
    browser
        .eval(
            "document.querySelector('[name=width]').value = 48; document.querySelector('[name=height]').value = 32;
             document.querySelector('[name=spp]').value = 8; document.querySelector('#submit button').click(); true",
        )
        .await;

    let mut last = Value::Null;
    let mut finished = false;
    for _ in 0..600 {
        last = browser
            .eval(
                "(() => { const c = document.getElementById('canvas');
                  const d = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
                  let lit = 0; for (let i = 0; i < d.length; i += 4) lit += d[i] + d[i + 1] + d[i + 2];
                  return { progress: document.getElementById('progress').value, tiles: Number(c.dataset.tiles || 0),
                           width: c.width, lit, text: document.getElementById('progress-text').textContent,
                           error: document.getElementById('error').textContent }; })()",
            )
            .await;
        assert_eq!(last["error"], "", "the viewer shows an error: {last}");
        if last["progress"].as_f64() == Some(1.0)
            && last["tiles"].as_u64() > Some(0)
            && last["lit"].as_f64() > Some(0.0)
        {
            finished = true;
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(finished, "the canvas never filled to 100%: {last}");
    assert_eq!(last["width"], 48);

    // Adaptive sampling: the threshold field, and the overlay of the tiles
    // still sampled (3 x 2 tiles of 16 pixels at 48 x 32).
    browser
        .eval(
            "document.querySelector('[name=spp]').value = 64;
             document.querySelector('[name=noise_threshold]').value = 0.05;
             document.getElementById('show-tiles').click();
             document.querySelector('#submit button').click(); true",
        )
        .await;
    let mut adaptive = Value::Null;
    for _ in 0..600 {
        adaptive = browser
            .eval(
                "(() => { const m = document.getElementById('mask');
                  return { text: document.getElementById('progress-text').textContent, hidden: m.hidden,
                           tiles: m.width * m.height, active: m.dataset.active,
                           error: document.getElementById('error').textContent }; })()",
            )
            .await;
        assert_eq!(
            adaptive["error"], "",
            "the viewer shows an error: {adaptive}"
        );
        let text = adaptive["text"].as_str().unwrap_or("");
        if text.starts_with("done") && text.contains("tiles active") {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert!(
        adaptive["text"]
            .as_str()
            .unwrap()
            .contains("/6 tiles active"),
        "{adaptive}"
    );
    assert_eq!(adaptive["hidden"], false, "{adaptive}");
    assert_eq!(adaptive["tiles"], 6, "{adaptive}");
    assert!(adaptive["active"].is_string(), "{adaptive}");
    drop(browser);
    server.stop().await.unwrap();
}
