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

    choose_file(&mut browser, &glb).await;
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

    // Material variants: a file that has them lists them for the next
    // render of the chosen files, and the chosen one renders.
    let variants = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/scenes/variants.gltf");
    choose_file(&mut browser, &variants).await;
    browser
        .eval(
            "document.querySelector('[name=spp]').value = 4;
             document.querySelector('[name=noise_threshold]').value = '';
             document.querySelector('#submit button').click(); true",
        )
        .await;
    let listed = until(
        &mut browser,
        "(() => { const f = document.getElementById('variant-field');
          return !f.hidden && [...document.getElementById('variant').options].map((o) => o.value).join(','); })()",
    )
    .await;
    assert_eq!(listed, ",red,blue");
    browser
        .eval(
            "document.getElementById('variant').value = 'red';
             document.querySelector('#submit button').click(); true",
        )
        .await;
    // Until the new job's image is done and red (the grey one was before it).
    let centre = until(
        &mut browser,
        "(() => { if (!document.getElementById('progress-text').textContent.startsWith('done')) return false;
          const c = document.getElementById('canvas');
          const d = c.getContext('2d').getImageData(c.width / 2, c.height / 2, 1, 1).data;
          return d[0] > 2 * d[2] && [d[0], d[1], d[2]]; })()",
    )
    .await;
    println!("the red variant's centre pixel: {centre}");
    screenshot(&mut browser, "variants").await;
    drop(browser);
    server.stop().await.unwrap();
}

/// Sets the look control `id` to `value` and waits until the image's six
/// tiles have been drawn again in the new look.
async fn relook(browser: &mut Browser, id: &str, value: &str) {
    let tiles = "Number(document.getElementById('canvas').dataset.tiles)";
    let before = browser
        .eval(&format!(
            "(() => {{ const e = document.getElementById('{id}'); e.value = '{value}'; e.dispatchEvent(new Event('input')); return {tiles}; }})()"
        ))
        .await
        .as_u64()
        .unwrap();
    until(browser, &format!("{tiles} >= {}", before + 6)).await;
    tokio::time::sleep(Duration::from_millis(300)).await;
}

/// Puts `path` into the page's file input, as a user choosing it would.
async fn choose_file(browser: &mut Browser, path: &Path) {
    let document = browser.call("DOM.getDocument", json!({})).await;
    let input = browser
        .call(
            "DOM.querySelector",
            json!({ "nodeId": document["root"]["nodeId"], "selector": "#file" }),
        )
        .await;
    let file = path.canonicalize().unwrap();
    browser
        .call(
            "DOM.setFileInputFiles",
            json!({ "nodeId": input["nodeId"], "files": [file.to_str().unwrap()] }),
        )
        .await;
}

/// Saves a screenshot of the page into the test's output folder and
/// returns it decoded.
async fn screenshot(browser: &mut Browser, name: &str) -> image::RgbImage {
    use base64::Engine;
    let shot = browser
        .call("Page.captureScreenshot", json!({ "format": "png" }))
        .await;
    let bytes = base64::engine::general_purpose::STANDARD
        .decode(shot["data"].as_str().unwrap())
        .unwrap();
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("browser");
    std::fs::create_dir_all(&dir).unwrap();
    std::fs::write(dir.join(format!("{name}.png")), &bytes).unwrap();
    image::load_from_memory(&bytes).unwrap().to_rgb8()
}

/// Polls `expression` until it is truthy (at most a minute).
async fn until(browser: &mut Browser, expression: &str) -> Value {
    let mut last = Value::Null;
    for _ in 0..600 {
        last = browser.eval(expression).await;
        if last.as_bool() != Some(false) && !last.is_null() {
            return last;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    panic!("never held: {expression} (last {last})");
}

async fn mouse(browser: &mut Browser, kind: &str, x: f64, y: f64, extra: Value) {
    let mut params =
        json!({ "type": kind, "x": x, "y": y, "button": "left", "buttons": 1, "clickCount": 1 });
    for (k, v) in extra.as_object().unwrap() {
        params[k] = v.clone();
    }
    browser.call("Input.dispatchMouseEvent", params).await;
}

/// GET /api/v1/jobs/{id}.
async fn job_record(http: &reqwest::Client, addr: std::net::SocketAddr, id: &str) -> Value {
    http.get(format!("http://{addr}/api/v1/jobs/{id}"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

fn srgb_to_linear(byte: u8) -> f64 {
    let s = byte as f64 / 255.0;
    if s <= 0.04045 {
        s / 12.92
    } else {
        ((s + 0.055) / 1.055).powf(2.4)
    }
}

async fn start_server(dir: &Path, port: u16) -> Server {
    let listener = tokio::net::TcpListener::bind(("127.0.0.1", port))
        .await
        .unwrap();
    Server::start(
        ServeConfig {
            data_dir: dir.join("data"),
            oidn: false,
            ..Default::default()
        },
        listener,
    )
    .await
    .unwrap()
}

/// Issue 24's viewer: zoom and pan as computed, the inspector against
/// image.exr, exposure +1 doubling the displayed value, the split view,
/// a field's error next to it, and reconnection after a restart.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_viewer_zooms_inspects_relooks_and_reconnects() {
    let temp = tempfile::tempdir().unwrap();
    let dir = temp.path();
    let mut server = start_server(dir, 0).await;
    let port = server.addr.port();
    let http = reqwest::Client::new();
    let scene: Value = serde_json::from_str(
        &std::fs::read_to_string(
            Path::new(env!("CARGO_MANIFEST_DIR")).join("scenes/cornell_box.json"),
        )
        .unwrap(),
    )
    .unwrap();
    let job: Value = http
        .post(format!("http://{}/api/v1/jobs", server.addr))
        .json(&json!({ "scene": scene, "settings": { "width": 48, "height": 32, "spp": 256, "tile_size": 16 } }))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let id = job["id"].as_str().unwrap().to_owned();

    let mut browser = Browser::launch(&dir.join("profile")).await;
    browser.call("Page.enable", json!({})).await;
    browser
        .call(
            "Emulation.setDeviceMetricsOverride",
            json!({ "width": 1200, "height": 900, "deviceScaleFactor": 1, "mobile": false }),
        )
        .await;
    browser
        .call(
            "Page.navigate",
            json!({ "url": format!("http://{}/", server.addr) }),
        )
        .await;
    until(
        &mut browser,
        "document.readyState === 'complete' && !!document.getElementById('progress')",
    )
    .await;
    until(
        &mut browser,
        "document.getElementById('progress').value === 1 && Number(document.getElementById('canvas').dataset.tiles) >= 6",
    )
    .await;
    let exr_bytes = http
        .get(format!("http://{}/api/v1/jobs/{id}/image.exr", server.addr))
        .send()
        .await
        .unwrap()
        .bytes()
        .await
        .unwrap();
    let exr = image::load_from_memory(&exr_bytes).unwrap().to_rgb32f();
    let fitted = screenshot(&mut browser, "1-fitted").await;
    let box_of = |b: &Value| {
        (
            b["x"].as_f64().unwrap(),
            b["y"].as_f64().unwrap(),
            b["w"].as_f64().unwrap(),
        )
    };
    let vp = browser
        .eval("(() => { const r = document.getElementById('viewport').getBoundingClientRect(); return { x: r.left, y: r.top, w: r.width, h: r.height }; })()")
        .await;
    let (vx, vy, _) = box_of(&vp);
    let state = "(() => { const d = document.getElementById('viewport').dataset; return [Number(d.scale), Number(d.tx), Number(d.ty)]; })()";
    let before: Vec<f64> = serde_json::from_value(browser.eval(state).await).unwrap();
    // The fitted image is drawn where the transform puts it: inside that
    // rectangle (and the viewport) most screen pixels are the lit box.
    let (vw, vh) = (vp["w"].as_f64().unwrap(), vp["h"].as_f64().unwrap());
    let lit_share = |shot: &image::RgbImage, x0: f64, y0: f64, x1: f64, y1: f64| {
        let (mut lit, mut all) = (0u32, 0u32);
        for y in (y0.max(vy) as u32 + 2..y1.min(vy + vh) as u32 - 2).step_by(3) {
            for x in (x0.max(vx) as u32 + 2..x1.min(vx + vw) as u32 - 2).step_by(3) {
                all += 1;
                let p = shot.get_pixel(x, y).0;
                lit += (p.iter().map(|&c| c as u32).sum::<u32>() > 60) as u32;
            }
        }
        lit as f64 / all.max(1) as f64
    };
    let (s, tx, ty) = (before[0], vx + before[1], vy + before[2]);
    let share = lit_share(&fitted, tx, ty, tx + 48.0 * s, ty + 32.0 * s);
    assert!(
        share > 0.6,
        "the fitted screenshot shows the render ({share} lit)"
    );

    // Zoom: the wheel at a point keeps the image point under it.
    // Mouse events carry whole CSS pixels: points relative to the viewport
    // are taken from whole screen coordinates.
    let (px, py) = ((vx + 300.0).round() - vx, (vy + 200.0).round() - vy);
    mouse(
        &mut browser,
        "mouseWheel",
        vx + px,
        vy + py,
        json!({ "deltaX": 0, "deltaY": -600 }),
    )
    .await;
    let zoomed: Vec<f64> = serde_json::from_value(
        until(
            &mut browser,
            &format!(
                "(() => {{ const s = {state}; return s[0] !== {} ? s : false; }})()",
                before[0]
            ),
        )
        .await,
    )
    .unwrap();
    let k = zoomed[0] / before[0];
    assert!(
        (k - (0.0015f64 * 600.0).exp()).abs() < 1e-6,
        "zoom factor {k}"
    );
    for (axis, p) in [(1, px), (2, py)] {
        let image_before = (p - before[axis]) / before[0];
        let image_after = (p - zoomed[axis]) / zoomed[0];
        assert!(
            (image_before - image_after).abs() < 1e-6,
            "{image_before} {image_after}"
        );
    }
    // Pan: a drag moves the image by the drag.
    mouse(
        &mut browser,
        "mousePressed",
        vx + 400.0,
        vy + 300.0,
        json!({}),
    )
    .await;
    mouse(
        &mut browser,
        "mouseMoved",
        vx + 350.0,
        vy + 320.0,
        json!({}),
    )
    .await;
    mouse(
        &mut browser,
        "mouseReleased",
        vx + 350.0,
        vy + 320.0,
        json!({}),
    )
    .await;
    let panned: Vec<f64> = serde_json::from_value(browser.eval(state).await).unwrap();
    assert!(
        (panned[1] - (zoomed[1] - 50.0)).abs() < 1e-6
            && (panned[2] - (zoomed[2] + 20.0)).abs() < 1e-6,
        "{panned:?} after {zoomed:?}"
    );
    let zoomed_shot = screenshot(&mut browser, "2-zoomed").await;
    // Nearest-neighbour magnification: at 2.46 screen pixels per image pixel
    // most screen pixels equal their right neighbour.
    let (mut same, mut total) = (0, 0);
    for y in (vy as u32 + 10..vy as u32 + 400).step_by(7) {
        for x in (vx as u32 + 10..vx as u32 + 700).step_by(5) {
            total += 1;
            same += (zoomed_shot.get_pixel(x, y) == zoomed_shot.get_pixel(x + 1, y)) as u32;
        }
    }
    assert!(
        same * 10 > total * 5,
        "{same} of {total} pixels equal their neighbour"
    );
    let share = lit_share(&zoomed_shot, vx, vy, vx + vw, vy + vh);
    assert!(
        share > 0.6,
        "the zoomed screenshot shows the render ({share} lit)"
    );

    // The inspector shows the EXR's value of the pixel under the pointer.
    let (sx, sy) = ((vx + 360.0).round(), (vy + 230.0).round());
    let expect_x = ((sx - vx - panned[1]) / panned[0]).floor() as u32;
    let expect_y = ((sy - vy - panned[2]) / panned[0]).floor() as u32;
    mouse(&mut browser, "mouseMoved", sx, sy, json!({ "buttons": 0 })).await;
    let shown = until(&mut browser, &format!("(() => {{ const d = document.getElementById('inspector').dataset; return d.x === '{expect_x}' && d.y === '{expect_y}' ? Object.assign({{}}, d) : false; }})()")).await;
    let px_exr = exr.get_pixel(expect_x, expect_y).0;
    for (c, key) in ["r", "g", "b"].iter().enumerate() {
        let v: f32 = shown[key].as_str().unwrap().parse().unwrap();
        assert!(
            (v - px_exr[c]).abs() <= 1e-6 * px_exr[c].abs().max(1.0),
            "{key}: {v} against {}",
            px_exr[c]
        );
    }
    assert!(
        browser
            .eval("document.getElementById('inspector').textContent")
            .await
            .as_str()
            .unwrap()
            .contains("±")
    );

    // Exposure +1 under the clamp tonemap doubles the displayed linear value.
    let (tx, ty) = (0..48u32)
        .flat_map(|x| (0..32u32).map(move |y| (x, y)))
        .find(|&(x, y)| {
            let p = exr.get_pixel(x, y).0;
            p.iter().all(|&v| v > 0.08 && v < 0.35)
        })
        .expect("a mid-grey pixel");
    let displayed = format!(
        "Array.from(document.getElementById('canvas').getContext('2d').getImageData({tx}, {ty}, 1, 1).data.slice(0, 3))"
    );
    relook(&mut browser, "tonemap", "clamp").await;
    let at_zero: Vec<u8> = serde_json::from_value(browser.eval(&displayed).await).unwrap();
    relook(&mut browser, "exposure", "1").await;
    let at_one: Vec<u8> = serde_json::from_value(browser.eval(&displayed).await).unwrap();
    for c in 0..3 {
        let (a, b) = (srgb_to_linear(at_zero[c]), srgb_to_linear(at_one[c]));
        assert!(
            (b / a - 2.0).abs() < 0.06,
            "channel {c}: {a} -> {b} ({at_zero:?} -> {at_one:?})"
        );
    }
    relook(&mut browser, "exposure", "0").await;
    relook(&mut browser, "tonemap", "neutral").await;

    // The split view: the denoised image right of the divider.
    browser.eval("document.getElementById('fit').click(); document.getElementById('split').click(); true").await;
    until(
        &mut browser,
        "Number(document.getElementById('canvas-denoised').dataset.tiles) >= 6",
    )
    .await;
    let split = browser
        .eval("(() => { const d = document.getElementById('canvas-denoised'); return { hidden: d.hidden, clip: d.style.clipPath, divider: !document.getElementById('divider').hidden }; })()")
        .await;
    assert_eq!(split["hidden"], false, "{split}");
    assert!(
        split["clip"].as_str().unwrap().starts_with("inset"),
        "{split}"
    );
    assert_eq!(split["divider"], true);
    let differs = browser
        .eval("(() => { const a = document.getElementById('canvas').getContext('2d').getImageData(0, 0, 48, 32).data;
                 const b = document.getElementById('canvas-denoised').getContext('2d').getImageData(0, 0, 48, 32).data;
                 let n = 0; for (let i = 0; i < a.length; i++) n += a[i] !== b[i]; return n; })()")
        .await;
    assert!(
        differs.as_u64() > Some(100),
        "the denoised image differs from the raw one: {differs}"
    );
    screenshot(&mut browser, "3-split").await;
    browser
        .eval("document.getElementById('split').click(); true")
        .await;

    // An invalid setting's error appears next to its field.
    let glb =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/gltf/BoxTextured/BoxTextured.glb");
    choose_file(&mut browser, &glb).await;
    browser
        .eval("document.querySelector('[name=width]').value = 0; document.querySelector('#submit button').click(); true")
        .await;
    let error = until(
        &mut browser,
        "document.querySelector('[data-error-for=width]').textContent || false",
    )
    .await;
    assert!(error.as_str().unwrap().contains("width"), "{error}");
    screenshot(&mut browser, "4-field-error").await;

    // Camera mode: a drag orbits the job's camera by the computed angle,
    // and the canvas shows tiles of the new view.
    let long: Value = http
        .post(format!("http://{}/api/v1/jobs", server.addr))
        .json(&json!({ "scene": scene, "settings": { "width": 48, "height": 32, "spp": 1000000, "tile_size": 16, "stream_interval_ms": 20 } }))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    let long_id = long["id"].as_str().unwrap().to_owned();
    until(
        &mut browser,
        &format!("(() => {{ const b = Array.from(document.querySelectorAll('#jobs li .open')).find(b => b.textContent.includes('{}')); if (b) b.click(); return !!b; }})()", &long_id[long_id.len() - 6..]),
    )
    .await;
    until(&mut browser, "Number(document.getElementById('canvas').dataset.tiles) >= 6 && document.getElementById('progress-text').textContent.startsWith('running')").await;
    let start: Value = job_record(&http, server.addr, &long_id).await;
    browser
        .eval("document.getElementById('fit').click(); document.getElementById('camera-mode').click(); true")
        .await;
    let (cx, cy) = ((vx + 300.0).round(), (vy + 250.0).round());
    mouse(&mut browser, "mousePressed", cx, cy, json!({})).await;
    mouse(&mut browser, "mouseMoved", cx + 60.0, cy, json!({})).await;
    mouse(&mut browser, "mouseReleased", cx + 60.0, cy, json!({})).await;
    until(
        &mut browser,
        "Number(document.getElementById('canvas').dataset.camera) >= 1",
    )
    .await;
    let moved: Value = job_record(&http, server.addr, &long_id).await;
    let v = |j: &Value, k: &str| -> [f64; 3] {
        serde_json::from_value(j["camera"][k].clone()).unwrap()
    };
    let (p0, t) = (v(&start, "position"), v(&start, "look_at"));
    let off = [p0[0] - t[0], p0[1] - t[1], p0[2] - t[2]];
    let r = (off[0] * off[0] + off[1] * off[1] + off[2] * off[2]).sqrt();
    let (yaw, pitch) = (off[0].atan2(off[2]) - 0.6, (off[1] / r).asin());
    let expected = [
        t[0] + r * pitch.cos() * yaw.sin(),
        t[1] + r * pitch.sin(),
        t[2] + r * pitch.cos() * yaw.cos(),
    ];
    let got = v(&moved, "position");
    for c in 0..3 {
        assert!(
            (got[c] - expected[c]).abs() < 1e-9,
            "{got:?} against {expected:?}"
        );
    }
    assert!(moved["camera_moves"].as_u64() >= Some(1), "{moved}");
    screenshot(&mut browser, "5-camera-moved").await;
    browser
        .eval("document.getElementById('camera-mode').click(); true")
        .await;
    http.post(format!(
        "http://{}/api/v1/jobs/{long_id}/cancel",
        server.addr
    ))
    .send()
    .await
    .unwrap();

    // A restart: the page says it lost the server, then lists the restored job.
    server.stop().await.unwrap();
    until(&mut browser, "document.getElementById('connection').textContent.includes('unreachable') || document.getElementById('connection').textContent.includes('lost')").await;
    screenshot(&mut browser, "6-server-gone").await;
    server = start_server(dir, port).await;
    until(
        &mut browser,
        "document.getElementById('connection').textContent === ''",
    )
    .await;
    until(&mut browser, &format!("Array.from(document.querySelectorAll('#jobs li')).some(li => li.textContent.includes('{}') && li.textContent.includes('done'))", &id[id.len() - 6..])).await;
    screenshot(&mut browser, "7-reconnected").await;
    // Opening the finished job draws its whole convergence curve from the
    // record (a finished job's stream adds no points).
    let record: Value = job_record(&http, server.addr, &id).await;
    let points = record["convergence"].as_array().unwrap().len();
    assert!(points >= 2, "{record}");
    browser
        .eval(&format!("Array.from(document.querySelectorAll('#jobs li .open')).find(b => b.textContent.includes('{}')).click(); true", &id[id.len() - 6..]))
        .await;
    until(
        &mut browser,
        &format!("Number(document.getElementById('chart').dataset.points) === {points}"),
    )
    .await;
    screenshot(&mut browser, "8-finished-job-chart").await;
    drop(browser);
    server.stop().await.unwrap();
}

/// A server started with --token: the viewer asks for the token (not
/// "unreachable"), and once it is entered lists and streams the jobs.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_viewer_asks_a_guarded_server_for_its_token() {
    let temp = tempfile::tempdir().unwrap();
    let dir = temp.path();
    let listener = tokio::net::TcpListener::bind("127.0.0.1:0").await.unwrap();
    let server = Server::start(
        ServeConfig {
            data_dir: dir.join("data"),
            oidn: false,
            token: Some("s3cret".into()),
            initial_scene: Some(caustic::scene::DEFAULT_SCENE.into()),
            ..Default::default()
        },
        listener,
    )
    .await
    .unwrap();
    let mut browser = Browser::launch(&dir.join("profile")).await;
    browser.call("Page.enable", json!({})).await;
    browser
        .call(
            "Page.navigate",
            json!({ "url": format!("http://{}/", server.addr) }),
        )
        .await;
    until(
        &mut browser,
        "document.getElementById('token-form')?.hidden === false",
    )
    .await;
    let said = browser
        .eval("document.getElementById('connection').textContent")
        .await;
    assert!(
        said.as_str().unwrap().contains("token") && !said.as_str().unwrap().contains("unreachable"),
        "{said}"
    );
    screenshot(&mut browser, "token-asked").await;
    browser
        .eval(
            "document.getElementById('token-input').value = 's3cret';
             document.querySelector('#token-form button').click(); true",
        )
        .await;
    until(&mut browser, "document.getElementById('token-form').hidden").await;
    // The default scene's job is listed and watched through the token.
    until(
        &mut browser,
        "document.querySelectorAll('#jobs li').length === 1",
    )
    .await;
    until(
        &mut browser,
        "document.getElementById('progress-text').textContent.includes('spp')",
    )
    .await;
    screenshot(&mut browser, "token-accepted").await;
    server.stop().await.unwrap();
}
