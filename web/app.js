// caustic web viewer: lists jobs, streams the selected job's tiles over
// WebSockets into image-sized canvases that the viewport zooms and pans,
// inspects pixels, charts convergence and uploads new scenes. No dependencies.
"use strict";

const api = "/api/v1";
// The bearer token of a server started with --token: from the address
// (?token=), or asked for when the server answers 401, kept for the tab.
let token = new URLSearchParams(location.search).get("token") || sessionStorage.getItem("caustic-token");
const $ = (id) => document.getElementById(id);
const canvas = $("canvas");
const denoisedCanvas = $("canvas-denoised");
const viewport = $("viewport");
const stack = $("stack");

// screen = image * scale + (tx, ty), in the viewport's CSS pixels.
const camera2d = { scale: 1, tx: 0, ty: 0 };
const look = { exposure: 0, tonemap: "neutral", channel: "color" };
let split = { on: false, at: 0.5 };
let selected = null;       // the watched job's info
let streams = [];          // TileStreams of the watched job
let lastJobs = [];
let lastProgress = null;
let curve = [];            // [seconds, estimated relMSE] of the watched job
let curveView = 0;         // the camera moves `curve` is of
let chosenFiles = [];

function authHeaders() {
  return token ? { Authorization: `Bearer ${token}` } : {};
}

function withToken(path, params = new URLSearchParams()) {
  if (token) params.set("token", token);
  const q = params.toString();
  return q ? `${path}?${q}` : path;
}

async function getJson(path) {
  const r = await fetch(api + path, { headers: authHeaders() });
  if (!r.ok) throw await apiError(r);
  return r.json();
}

// An error of the API: its message, and the field it concerns.
async function apiError(r) {
  try {
    const e = (await r.json()).error || {};
    const err = new Error(`${r.status}: ${e.message || r.statusText}${e.field ? ` (field ${e.field})` : ""}`);
    err.field = e.field;
    err.status = r.status;
    return err;
  } catch {
    const err = new Error(`${r.status} ${r.statusText}`);
    err.status = r.status;
    return err;
  }
}

// ---- The viewport: zoom about a point, pan, fit, 1:1 ----

function applyTransform() {
  stack.style.transform = `translate(${camera2d.tx}px, ${camera2d.ty}px) scale(${camera2d.scale})`;
  viewport.dataset.scale = String(camera2d.scale);
  viewport.dataset.tx = String(camera2d.tx);
  viewport.dataset.ty = String(camera2d.ty);
  applySplit();
}

function fit() {
  const w = viewport.clientWidth, h = viewport.clientHeight;
  camera2d.scale = Math.min(w / canvas.width, h / canvas.height);
  camera2d.tx = (w - canvas.width * camera2d.scale) / 2;
  camera2d.ty = (h - canvas.height * camera2d.scale) / 2;
  applyTransform();
}

function oneToOne() {
  const w = viewport.clientWidth, h = viewport.clientHeight;
  camera2d.scale = 1;
  camera2d.tx = Math.round((w - canvas.width) / 2);
  camera2d.ty = Math.round((h - canvas.height) / 2);
  applyTransform();
}

// Zooms by `factor` keeping the image point under (px, py) where it is.
function zoomAt(px, py, factor) {
  const scale = Math.min(64, Math.max(1 / 32, camera2d.scale * factor));
  const k = scale / camera2d.scale;
  camera2d.tx = px - (px - camera2d.tx) * k;
  camera2d.ty = py - (py - camera2d.ty) * k;
  camera2d.scale = scale;
  applyTransform();
}

function toImage(clientX, clientY) {
  const r = viewport.getBoundingClientRect();
  return {
    x: Math.floor((clientX - r.left - camera2d.tx) / camera2d.scale),
    y: Math.floor((clientY - r.top - camera2d.ty) / camera2d.scale),
  };
}

viewport.addEventListener("wheel", (e) => {
  e.preventDefault();
  if (cameraMode()) return void moveCamera((c) => dolly(c, e.deltaY));
  const r = viewport.getBoundingClientRect();
  zoomAt(e.clientX - r.left, e.clientY - r.top, Math.exp(-e.deltaY * 0.0015));
}, { passive: false });

let drag = null;
viewport.addEventListener("pointerdown", (e) => {
  if (e.target === $("divider")) return;
  drag = { x: e.clientX, y: e.clientY };
  viewport.setPointerCapture(e.pointerId);
});
viewport.addEventListener("pointermove", (e) => {
  if (drag) {
    const [dx, dy] = [e.clientX - drag.x, e.clientY - drag.y];
    drag = { x: e.clientX, y: e.clientY };
    if (cameraMode()) {
      moveCamera((c) => (e.shiftKey ? pan(c, dx, dy) : orbit(c, dx, dy)));
    } else {
      camera2d.tx += dx;
      camera2d.ty += dy;
      applyTransform();
    }
  }
  inspectAt(toImage(e.clientX, e.clientY));
});
viewport.addEventListener("pointerup", () => { drag = null; });
viewport.addEventListener("keydown", (e) => {
  const c = { x: viewport.clientWidth / 2, y: viewport.clientHeight / 2 };
  const step = 40;
  const keys = {
    "+": () => zoomAt(c.x, c.y, 2), "=": () => zoomAt(c.x, c.y, 2), "-": () => zoomAt(c.x, c.y, 0.5),
    f: fit, 1: oneToOne,
    ArrowLeft: () => { camera2d.tx += step; applyTransform(); },
    ArrowRight: () => { camera2d.tx -= step; applyTransform(); },
    ArrowUp: () => { camera2d.ty += step; applyTransform(); },
    ArrowDown: () => { camera2d.ty -= step; applyTransform(); },
  };
  if (keys[e.key]) { e.preventDefault(); keys[e.key](); }
});
$("fit").onclick = fit;
$("one-to-one").onclick = oneToOne;
window.addEventListener("resize", () => { if (selected) fit(); });


// ---- The job's camera: orbit, pan and dolly about its look_at ----

const v3 = {
  add: (a, b) => a.map((x, i) => x + b[i]),
  sub: (a, b) => a.map((x, i) => x - b[i]),
  scale: (a, s) => a.map((x) => x * s),
  len: (a) => Math.hypot(...a),
  cross: (a, b) => [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]],
  norm: (a) => v3.scale(a, 1 / v3.len(a)),
};
let camera = null;         // the watched job's camera as last sent or reported
// Once the viewer moved the camera its own copy leads (reports lag the
// worker); a reset follows the reports again.
let cameraTouched = false;
let cameraSending = null, cameraWanted;

function cameraMode() {
  const state = (lastProgress || selected || {}).state;
  return $("camera-mode").checked && selected && camera && !["done", "failed", "cancelled"].includes(state);
}

// Turns about the target around world +y (yaw) and the camera's right (pitch).
function orbit(c, dx, dy) {
  const off = v3.sub(c.position, c.look_at);
  const r = v3.len(off);
  const yaw = Math.atan2(off[0], off[2]) - dx * 0.01;
  const pitch = Math.min(1.5, Math.max(-1.5, Math.asin(off[1] / r) + dy * 0.01));
  const moved = [r * Math.cos(pitch) * Math.sin(yaw), r * Math.sin(pitch), r * Math.cos(pitch) * Math.cos(yaw)];
  return { ...c, position: v3.add(c.look_at, moved), up: [0, 1, 0], focus_distance: r };
}

// Moves camera and target together, by the drag's length on the image plane
// at the target's distance.
function pan(c, dx, dy) {
  const forward = v3.norm(v3.sub(c.look_at, c.position));
  const right = v3.norm(v3.cross(forward, c.up));
  const up = v3.cross(right, forward);
  const r = v3.len(v3.sub(c.look_at, c.position));
  const perPixel = (2 * r * Math.tan((c.vfov * Math.PI) / 360)) / (canvas.height * camera2d.scale);
  const shift = v3.add(v3.scale(right, -dx * perPixel), v3.scale(up, dy * perPixel));
  return { ...c, position: v3.add(c.position, shift), look_at: v3.add(c.look_at, shift) };
}

function dolly(c, deltaY) {
  const off = v3.sub(c.position, c.look_at);
  const k = Math.exp(deltaY * 0.001);
  return { ...c, position: v3.add(c.look_at, v3.scale(off, k)), focus_distance: v3.len(off) * k };
}

// Applies `change` to the camera and sends it: one request in flight, the
// newest change sent next (a drag coalesces).
function moveCamera(change) {
  cameraTouched = true;
  camera = change(camera);
  sendCamera(camera);
}

function sendCamera(c) {
  cameraWanted = c;
  if (cameraSending) return;
  cameraSending = (async () => {
    while (cameraWanted !== undefined) {
      const body = JSON.stringify({ camera: cameraWanted });
      cameraWanted = undefined;
      const r = await fetch(`${api}/jobs/${selected.id}`, {
        method: "PATCH", body, headers: { "Content-Type": "application/json", ...authHeaders() },
      });
      if (!r.ok) $("error").textContent = (await apiError(r)).message;
    }
    cameraSending = null;
  })();
}

$("camera-reset").onclick = () => {
  if (!selected) return;
  cameraTouched = false;
  sendCamera(null);
};

// ---- Split view: raw left of the divider, denoised right ----

function applySplit() {
  const divider = $("divider");
  denoisedCanvas.hidden = !split.on;
  divider.hidden = !split.on;
  if (!split.on) return;
  const screenX = split.at * viewport.clientWidth;
  divider.style.left = `${screenX}px`;
  const imageX = Math.max(0, (screenX - camera2d.tx) / camera2d.scale);
  denoisedCanvas.style.clipPath = `inset(0 0 0 ${imageX}px)`;
}

{
  const divider = $("divider");
  let moving = false;
  divider.addEventListener("pointerdown", (e) => { moving = true; divider.setPointerCapture(e.pointerId); e.stopPropagation(); });
  divider.addEventListener("pointermove", (e) => {
    if (!moving) return;
    const r = viewport.getBoundingClientRect();
    split.at = Math.min(1, Math.max(0, (e.clientX - r.left) / r.width));
    applySplit();
  });
  divider.addEventListener("pointerup", () => { moving = false; });
  divider.addEventListener("keydown", (e) => {
    const d = { ArrowLeft: -0.05, ArrowRight: 0.05 }[e.key];
    if (d) { e.preventDefault(); split.at = Math.min(1, Math.max(0, split.at + d)); applySplit(); }
  });
}

// ---- Tile streams ----

// One WebSocket of the watched job: tiles of one image (raw or denoised)
// in the current look, drawn onto `target`; reconnects with backoff while
// the job may still change (a server restart), not once it has ended.
class TileStream {
  constructor(job, denoised, target, statistics) {
    this.job = job;
    this.denoised = denoised;
    this.target = target;
    this.statistics = statistics;
    this.views = 0;
    this.ended = false;
    this.closedByUs = false;
    this.backoff = 500;
    this.connect();
  }

  url() {
    const p = new URLSearchParams();
    if (this.denoised) p.set("view", "denoised");
    p.set("exposure", String(look.exposure));
    p.set("tonemap", look.tonemap);
    p.set("channel", look.channel);
    if (this.statistics) p.set("statistics", "true");
    // Flow control: at most 1 MiB of tiles unacknowledged, so that a new
    // view's tiles never wait behind a socket's worth of old ones.
    p.set("window", String(1 << 20));
    const scheme = location.protocol === "https:" ? "wss" : "ws";
    return `${scheme}://${location.host}${withToken(`${api}/jobs/${this.job.id}/stream`, p)}`;
  }

  connect() {
    this.views = 0;
    this.received = 0;
    this.socket = new WebSocket(this.url());
    this.socket.binaryType = "arraybuffer";
    this.socket.onopen = () => { this.backoff = 500; connection(""); };
    this.socket.onmessage = (m) => this.receive(m);
    this.socket.onclose = () => {
      if (this.closedByUs || this.ended) return;
      connection("connection lost: reconnecting…");
      setTimeout(() => { if (!this.closedByUs) this.connect(); }, this.backoff);
      this.backoff = Math.min(8000, this.backoff * 2);
    };
  }

  receive(m) {
    if (typeof m.data !== "string") {
      this.received += m.data.byteLength;
      this.socket.send(JSON.stringify({ type: "ack", bytes: this.received }));
      return void this.drawTile(m.data);
    }
    const event = JSON.parse(m.data);
    if (event.job !== this.job.id) return;
    if (event.type === "state" && ["done", "failed", "cancelled"].includes(event.state)) this.ended = true;
    // The split view's second stream draws only: the first reports.
    if (this.statistics) onEvent(event, this);
  }

  async drawTile(buffer) {
    const view = new DataView(buffer);
    const n = view.getUint32(0, true);
    const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, n)));
    if (header.job !== this.job.id || header.view !== this.views) return;
    // Tiles of a view from before a camera change that arrive late.
    if (header.camera < (this.camera || 0)) return;
    this.camera = header.camera;
    const png = new Blob([new Uint8Array(buffer, 4 + n)], { type: "image/png" });
    const bitmap = await createImageBitmap(png);
    this.target.getContext("2d").drawImage(bitmap, header.x, header.y);
    bitmap.close();
    this.target.dataset.tiles = String(Number(this.target.dataset.tiles || 0) + 1);
    this.target.dataset.view = String(header.view);
    this.target.dataset.camera = String(header.camera);
  }

  // The look changed: told over the open socket, or in a new one's URL (a
  // finished job's socket closes once its tiles are sent).
  relook() {
    if (this.socket.readyState === WebSocket.OPEN) {
      this.views += 1;
      this.socket.send(JSON.stringify({
        type: "view", ...look, denoised: this.denoised, statistics: this.statistics, window: 1 << 20,
      }));
    } else {
      this.ended = false;
      this.socket.onclose = null;
      this.socket.close();
      this.connect();
    }
  }

  close() {
    this.closedByUs = true;
    this.socket.close();
  }
}

function connection(text) {
  $("connection").textContent = text;
}

function onEvent(event, stream) {
  if (event.type === "progress") {
    lastProgress = event;
    if (event.camera && !cameraTouched) camera = event.camera;
    showProgress(event);
    // A moved camera starts the view's curve again.
    if (event.camera_moves !== curveView) {
      curveView = event.camera_moves;
      curve = [];
    }
    if (event.estimated_rel_mse > 0 && event.elapsed_ms > 0) {
      const t = event.elapsed_ms / 1000;
      if (!curve.length || curve[curve.length - 1][0] < t) curve.push([t, event.estimated_rel_mse]);
      drawChart();
    }
  }
  if (event.type === "state") {
    refreshJobs();
    if (event.state !== "running") getJson(`/jobs/${stream.job.id}`).then(showDownloads).catch(() => {});
  }
  if (event.type === "error") $("error").textContent = event.message;
  if (event.type === "checkpoint") getJson(`/jobs/${stream.job.id}`).then(showDownloads).catch(() => {});
}

function openStreams() {
  for (const s of streams) s.close();
  const wantDenoised = $("denoised").checked && !split.on;
  streams = [new TileStream(selected, wantDenoised, canvas, true)];
  if (split.on) streams.push(new TileStream(selected, true, denoisedCanvas, false));
}

function watch(job) {
  const same = selected && selected.id === job.id;
  selected = job;
  lastProgress = null;
  $("mask").hidden = true;
  $("error").textContent = "";
  if (!same) {
    // The record's history (checkpoints and frames read with their
    // planes), so a job finished or started before the page opened has
    // its whole curve; progress events extend it.
    curve = (job.convergence || [])
      .filter((p) => p.elapsed_ms > 0 && p.estimated_rel_mse > 0)
      .map((p) => [p.elapsed_ms / 1000, p.estimated_rel_mse]);
    curveView = job.camera_moves || 0;
    $("inspector").textContent = ""; // it read the previous job's film
    camera = job.camera || null;
    cameraTouched = false;
    for (const c of [canvas, denoisedCanvas]) {
      c.width = job.width;
      c.height = job.height;
      c.dataset.tiles = "0";
      const g = c.getContext("2d");
      g.fillStyle = "#000";
      g.fillRect(0, 0, c.width, c.height);
    }
    fit();
    drawChart();
  }
  showProgress(job);
  showDownloads(job);
  showVariants(job);
  openStreams();
  renderJobList(lastJobs);
}

function relook() {
  look.exposure = Number($("exposure").value);
  look.tonemap = $("tonemap").value;
  look.channel = $("channel").value;
  $("exposure-value").textContent = (look.exposure > 0 ? "+" : "") + look.exposure;
  for (const s of streams) s.relook();
}
for (const id of ["exposure", "tonemap", "channel"]) $(id).addEventListener("input", relook);
$("denoised").onchange = () => { if (selected) openStreams(); };
$("split").onchange = () => { split.on = $("split").checked; applySplit(); if (selected) openStreams(); };

// ---- Pixel inspector ----

let inspecting = null, inspectWanted = null;
function inspectAt(p) {
  if (!selected || p.x < 0 || p.y < 0 || p.x >= canvas.width || p.y >= canvas.height) return;
  inspectWanted = p;
  if (inspecting) return;
  inspecting = (async () => {
    while (inspectWanted) {
      const q = inspectWanted;
      inspectWanted = null;
      try {
        const params = new URLSearchParams({ x: q.x, y: q.y });
        const v = await getJson(withToken(`/jobs/${selected.id}/pixel`, params));
        showPixel(v);
      } catch (e) {
        $("inspector").textContent = String(e.message || e);
      }
    }
    inspecting = null;
  })();
}

function showPixel(v) {
  const f = (x) => x.toPrecision(4);
  const se = v.standard_error ? ` ± ${v.standard_error.map(f).join(" ")}` : "";
  $("inspector").textContent = `(${v.x}, ${v.y})  RGB ${v.rgb.map(f).join(" ")}${se}  · ${v.spp} spp`;
  Object.assign($("inspector").dataset, { x: v.x, y: v.y, r: v.rgb[0], g: v.rgb[1], b: v.rgb[2], spp: v.spp });
}

// ---- Progress, chart, downloads ----

// Adaptive sampling: the tiles still sampled, one mask pixel per tile
// (the stream's `active_tiles`: one bit per tile, hex, least significant first).
function showActiveTiles(p) {
  const mask = $("mask");
  const tiles = p.active_tiles;
  mask.hidden = !tiles || !$("show-tiles").checked;
  if (!tiles) return;
  mask.width = tiles.tiles_x;
  mask.height = tiles.tiles_y;
  mask.style.width = `${canvas.width}px`;
  mask.style.height = `${canvas.height}px`;
  const m = mask.getContext("2d");
  const img = m.createImageData(tiles.tiles_x, tiles.tiles_y);
  let active = 0;
  for (let t = 0; t < tiles.tiles_x * tiles.tiles_y; t++) {
    const byte = parseInt(tiles.bits.substr(2 * (t >> 3), 2), 16);
    const on = (byte >> (t & 7)) & 1;
    active += on;
    img.data.set(on ? [240, 165, 58, 255] : [0, 0, 0, 0], 4 * t);
  }
  m.putImageData(img, 0, 0);
  mask.dataset.active = String(active);
}

function seconds(s) {
  return s < 90 ? `${s.toFixed(1)} s` : `${Math.floor(s / 60)} min ${Math.round(s % 60)} s`;
}

function showProgress(p) {
  showActiveTiles(p);
  const done = p.spp_done || 0, target = p.spp_target || 1;
  // An adaptive job may end before its spp once every tile converged.
  $("progress").value = p.state === "done" ? 1 : done / target;
  const sps = p.samples_per_second || 0;
  const remaining = sps > 0 ? ((target - done) * canvas.width * canvas.height) / sps : NaN;
  const eta = Number.isFinite(remaining) && p.state === "running" ? `, ETA ${seconds(remaining)}` : "";
  const a = p.adaptive;
  const adaptive = a ? ` · ${a.active_tiles}/${a.tiles} tiles active, est. relMSE ${a.estimated_rel_mse.toExponential(2)}` : "";
  $("progress-text").textContent =
    `${p.state} · ${done}/${target} spp · ${(sps / 1e6).toFixed(2)} Msamples/s${eta}${adaptive}`;
  const parts = [];
  if (p.elapsed_ms) parts.push(`elapsed ${seconds(p.elapsed_ms / 1000)}`);
  if (p.integrator) parts.push(`integrator ${p.integrator}`);
  if (p.workers && p.workers.length) {
    const rate = p.workers.reduce((sum, w) => sum + w.samples_per_second, 0);
    parts.push(`${p.workers.length} worker${p.workers.length > 1 ? "s" : ""} at ${(rate / 1e6).toFixed(2)} Msamples/s`);
  }
  if (p.denoiser) parts.push(`denoiser ${p.denoiser}`);
  if (p.estimated_rel_mse) parts.push(`est. relMSE ${p.estimated_rel_mse.toExponential(2)}`);
  if ($("adapter").dataset.name) parts.push($("adapter").dataset.name);
  $("details").textContent = parts.join(" · ");
}

// The user's own time-against-error curve: log10 relMSE over log10 seconds.
function drawChart() {
  const c = $("chart"), g = c.getContext("2d");
  g.fillStyle = "#101214";
  g.fillRect(0, 0, c.width, c.height);
  g.fillStyle = "#8b919a";
  g.font = "11px system-ui";
  c.dataset.points = String(curve.length);
  if (curve.length < 2) return void g.fillText("estimated relMSE against time (log-log)", 8, 16);
  const lx = curve.map((p) => Math.log10(p[0])), ly = curve.map((p) => Math.log10(p[1]));
  const [x0, x1] = [Math.min(...lx), Math.max(...lx)], [y0, y1] = [Math.min(...ly), Math.max(...ly)];
  const pad = 28, w = c.width - pad - 8, h = c.height - pad - 8;
  const X = (v) => pad + (w * (v - x0)) / Math.max(1e-9, x1 - x0);
  const Y = (v) => 8 + h - (h * (v - y0)) / Math.max(1e-9, y1 - y0);
  g.strokeStyle = "#f0a53a";
  g.beginPath();
  lx.forEach((x, i) => (i ? g.lineTo(X(x), Y(ly[i])) : g.moveTo(X(x), Y(ly[i]))));
  g.stroke();
  g.fillText(`${curve[curve.length - 1][1].toExponential(1)}`, pad + 2, 8 + h - 2);
  g.fillText(`${Math.pow(10, y1).toExponential(1)}`, pad + 2, 18);
  g.fillText(`${Math.pow(10, x0).toFixed(1)} s`, pad, c.height - 6);
  g.fillText(`${Math.pow(10, x1).toFixed(1)} s`, c.width - 50, c.height - 6);
}

function links(job) {
  if (!job || job.state === "failed" || job.state === "queued") return "";
  const d = new URLSearchParams({ denoised: "true" });
  const denoised = job.denoised_spp
    ? `<a href="${withToken(`${api}/jobs/${job.id}/image.png`, d)}" download>denoised PNG</a>` +
      `<a href="${withToken(`${api}/jobs/${job.id}/image.exr`, new URLSearchParams(d))}" download>denoised EXR</a>` : "";
  return `<a href="${withToken(`${api}/jobs/${job.id}/image.png`)}" download>PNG</a>` +
    `<a href="${withToken(`${api}/jobs/${job.id}/image.exr`)}" download>EXR</a>${denoised}`;
}

function showDownloads(job) {
  $("downloads").innerHTML = links(job);
}

// ---- Jobs ----

function renderJobList(jobs) {
  lastJobs = jobs;
  const list = $("jobs");
  list.innerHTML = "";
  for (const job of [...jobs].reverse()) {
    const li = document.createElement("li");
    li.className = selected && job.id === selected.id ? "selected" : "";
    const thumb = job.state === "done"
      ? `<img class="thumb" alt="" src="${withToken(`${api}/jobs/${job.id}/image.png`)}">` : `<span class="thumb"></span>`;
    const cancel = job.state === "queued" || job.state === "running"
      ? `<button type="button" class="cancel" aria-label="cancel job ${job.id}">cancel</button>` : "";
    li.innerHTML = `${thumb}<span class="job-text"><button type="button" class="open">${job.id.slice(-6)} · ${job.scene_format} · ${job.width}×${job.height}</button>` +
      `<span class="state-${job.state}">${job.state}${job.queue_position ? " #" + job.queue_position : ""}` +
      `${job.state === "running" ? ` ${job.spp_done}/${job.spp_target}` : ""}</span>` +
      `<span class="job-links">${links(job)}${cancel}</span></span>`;
    li.title = job.error || "";
    li.querySelector(".open").onclick = () => watch(job);
    const c = li.querySelector(".cancel");
    if (c) c.onclick = () => fetch(`${api}/jobs/${job.id}/cancel`, { method: "POST", headers: authHeaders() }).then(refreshJobs);
    list.appendChild(li);
  }
}

let listBackoff = 3000;
async function refreshJobs() {
  try {
    const jobs = await getJson("/jobs");
    if (listBackoff > 3000) connection("");
    listBackoff = 3000;
    $("token-form").hidden = true;
    renderJobList(jobs);
    if (!selected && jobs.length) watch(jobs[jobs.length - 1]);
  } catch (e) {
    if (e.status === 401) {
      // Not unreachable: it wants the token it was started with.
      listBackoff = 3000;
      $("token-form").hidden = false;
      connection(token ? "the token was refused: enter the server's --token" : "this server needs its --token to be entered");
      return;
    }
    listBackoff = Math.min(30000, listBackoff * 2);
    connection(`server unreachable: retrying in ${listBackoff / 1000} s`);
  }
}

$("token-form").addEventListener("submit", (event) => {
  event.preventDefault();
  token = $("token-input").value.trim();
  sessionStorage.setItem("caustic-token", token);
  refreshJobs();
});
function pollJobs() {
  refreshJobs().finally(() => setTimeout(pollJobs, listBackoff));
}

// ---- Uploads ----

function choose(files) {
  chosenFiles = [...files];
  $("chosen").textContent = chosenFiles.map((f) => f.name).join(", ");
}

// Files of dropped folders too (their relative paths are the names the
// scene refers to them by).
async function droppedFiles(items) {
  const out = [];
  const walk = async (entry, prefix) => {
    if (entry.isFile) {
      const file = await new Promise((ok, fail) => entry.file(ok, fail));
      out.push(new File([file], prefix + file.name, { type: file.type }));
    } else if (entry.isDirectory) {
      const reader = entry.createReader();
      for (;;) {
        const batch = await new Promise((ok, fail) => reader.readEntries(ok, fail));
        if (!batch.length) break;
        for (const e of batch) await walk(e, `${prefix}${entry.name}/`);
      }
    }
  };
  const entries = [...items].map((i) => i.webkitGetAsEntry && i.webkitGetAsEntry()).filter(Boolean);
  for (const e of entries) await walk(e, "");
  // A single dropped folder: names relative to it.
  const top = entries.length === 1 && entries[0].isDirectory ? `${entries[0].name}/` : "";
  return out.map((f) => (top && f.name.startsWith(top) ? new File([f], f.name.slice(top.length), { type: f.type }) : f));
}

// The watched job's material variants, to render the chosen files again in
// another one (the select keeps the job's own).
function showVariants(job) {
  const variants = job.variants || [];
  const select = $("variant");
  select.replaceChildren(new Option("default", ""), ...variants.map((v) => new Option(v, v)));
  select.value = variants.includes(job.settings.variant) ? job.settings.variant : "";
  $("variant-field").hidden = variants.length === 0;
}

function clearFieldErrors() {
  for (const el of document.querySelectorAll(".field-error")) el.textContent = "";
  $("error").textContent = "";
}

function showSubmitError(e) {
  $("error").textContent = String(e.message || e);
  const name = (e.field || "").replace(/^settings\./, "");
  const slot = document.querySelector(`[data-error-for="${name}"]`) || document.querySelector('[data-error-for="scene"]');
  if (e.field) slot.textContent = String(e.message || e);
}

$("file").onchange = (e) => choose(e.target.files);
$("show-tiles").onchange = () => { if (lastProgress) showActiveTiles(lastProgress); };
const drop = $("drop");
drop.ondragover = (e) => { e.preventDefault(); drop.classList.add("over"); };
drop.ondragleave = () => drop.classList.remove("over");
drop.ondrop = async (e) => {
  e.preventDefault();
  drop.classList.remove("over");
  const files = e.dataTransfer.items ? await droppedFiles(e.dataTransfer.items) : [];
  choose(files.length ? files : e.dataTransfer.files);
};

$("submit").onsubmit = async (e) => {
  e.preventDefault();
  clearFieldErrors();
  const scene = chosenFiles.find((f) => /\.(glb|gltf|json)$/i.test(f.name));
  if (!scene) {
    return void showSubmitError(Object.assign(new Error("choose a .glb, .gltf or .json scene first"), { field: "scene" }));
  }
  const form = new FormData(e.target);
  const settings = {};
  for (const key of ["width", "height", "spp", "noise_threshold"]) if (form.get(key)) settings[key] = Number(form.get(key));
  if (form.get("integrator")) settings.integrator = form.get("integrator");
  if (form.get("variant")) settings.variant = form.get("variant");
  const body = new FormData();
  body.append("scene", scene, scene.name);
  body.append("settings", new Blob([JSON.stringify(settings)], { type: "application/json" }));
  for (const f of chosenFiles) if (f !== scene) body.append(f.name, f, f.name);
  const r = await fetch(`${api}/jobs`, { method: "POST", body, headers: authHeaders() });
  if (!r.ok) return void showSubmitError(await apiError(r));
  const job = await r.json();
  await refreshJobs();
  watch(job);
};

fetch("/readyz").then((r) => r.json()).then((s) => {
  const name = s.adapter ? `GPU: ${s.adapter}` : (s.error || "GPU starting…");
  $("adapter").textContent = name;
  $("adapter").dataset.name = name;
}).catch(() => {});
applyTransform();
drawChart();
pollJobs();
