// caustic web viewer: lists jobs, streams the selected job's tiles over a
// WebSocket onto the canvas, and uploads new scenes. No dependencies.
"use strict";

const api = "/api/v1";
const token = new URLSearchParams(location.search).get("token");
const $ = (id) => document.getElementById(id);
const canvas = $("canvas");
const ctx2d = canvas.getContext("2d");
let selected = null;
let socket = null;
let chosenFiles = [];
let lastProgress = null;

function authHeaders() {
  return token ? { Authorization: `Bearer ${token}` } : {};
}

async function getJson(path) {
  const r = await fetch(api + path, { headers: authHeaders() });
  if (!r.ok) throw new Error(await errorText(r));
  return r.json();
}

async function errorText(r) {
  try {
    const body = await r.json();
    const e = body.error || {};
    return `${r.status}: ${e.message || r.statusText}${e.field ? ` (field ${e.field})` : ""}`;
  } catch {
    return `${r.status} ${r.statusText}`;
  }
}

// Adaptive sampling: the tiles still sampled, one mask pixel per tile
// (the stream's `active_tiles`: one bit per tile, hex, least significant first).
function showActiveTiles(p) {
  const mask = $("mask");
  const tiles = p.active_tiles;
  mask.hidden = !tiles || !$("show-tiles").checked;
  if (!tiles) return;
  mask.width = tiles.tiles_x;
  mask.height = tiles.tiles_y;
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

function showProgress(p) {
  showActiveTiles(p);
  const done = p.spp_done || 0, target = p.spp_target || 1;
  // An adaptive job may end before its spp once every tile converged.
  $("progress").value = p.state === "done" ? 1 : done / target;
  const sps = p.samples_per_second || 0;
  const remaining = sps > 0 ? ((target - done) * canvas.width * canvas.height) / sps : NaN;
  const eta = Number.isFinite(remaining) && p.state === "running" ? `, ETA ${remaining.toFixed(0)} s` : "";
  const a = p.adaptive;
  const adaptive = a ? ` · ${a.active_tiles}/${a.tiles} tiles active, est. relMSE ${a.estimated_rel_mse.toExponential(2)}` : "";
  $("progress-text").textContent =
    `${p.state} · ${done}/${target} spp · ${(sps / 1e6).toFixed(2)} Msamples/s${eta}${adaptive}`;
}

function showDownloads(job) {
  const q = token ? `?token=${encodeURIComponent(token)}` : "";
  const d = q ? `${q}&denoised=true` : "?denoised=true";
  const denoised = job && job.denoised_spp
    ? `<a href="${api}/jobs/${job.id}/image.png${d}" download>denoised PNG</a>` : "";
  $("downloads").innerHTML = job && job.state !== "failed" && job.state !== "queued"
    ? `<a href="${api}/jobs/${job.id}/image.png${q}" download>PNG</a><a href="${api}/jobs/${job.id}/image.exr${q}" download>EXR</a>${denoised}`
    : "";
}

async function drawTile(buffer) {
  const view = new DataView(buffer);
  const n = view.getUint32(0, true);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buffer, 4, n)));
  if (header.job !== selected) return;
  const png = new Blob([new Uint8Array(buffer, 4 + n)], { type: "image/png" });
  const bitmap = await createImageBitmap(png);
  ctx2d.drawImage(bitmap, header.x, header.y);
  bitmap.close();
  canvas.dataset.tiles = String(Number(canvas.dataset.tiles || 0) + 1);
}

function watch(job) {
  if (socket) socket.close();
  selected = job.id;
  lastProgress = null;
  $("mask").hidden = true;
  canvas.width = job.width;
  canvas.height = job.height;
  canvas.dataset.tiles = "0";
  ctx2d.fillStyle = "#000";
  ctx2d.fillRect(0, 0, canvas.width, canvas.height);
  showProgress(job);
  showDownloads(job);
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const params = new URLSearchParams();
  if (token) params.set("token", token);
  params.set("view", $("denoised").checked ? "denoised" : "raw");
  socket = new WebSocket(`${scheme}://${location.host}${api}/jobs/${job.id}/stream?${params}`);
  socket.binaryType = "arraybuffer";
  socket.onmessage = (m) => {
    if (typeof m.data !== "string") return void drawTile(m.data);
    const event = JSON.parse(m.data);
    if (event.job !== selected) return;
    if (event.type === "progress") { lastProgress = event; showProgress(event); }
    if (event.type === "state") { refreshJobs(); if (event.state !== "running") getJson(`/jobs/${job.id}`).then(showDownloads); }
    if (event.type === "error") $("error").textContent = event.message;
    if (event.type === "checkpoint") getJson(`/jobs/${job.id}`).then(showDownloads);
  };
  renderJobList(lastJobs);
}

let lastJobs = [];
function renderJobList(jobs) {
  lastJobs = jobs;
  const list = $("jobs");
  list.innerHTML = "";
  for (const job of [...jobs].reverse()) {
    const li = document.createElement("li");
    li.className = job.id === selected ? "selected" : "";
    li.innerHTML = `<span>${job.id.slice(-6)} · ${job.scene_format} · ${job.width}×${job.height}</span>` +
      `<span class="state-${job.state}">${job.state}${job.queue_position ? " #" + job.queue_position : ""}</span>`;
    li.title = job.error || "";
    li.onclick = () => watch(job);
    list.appendChild(li);
  }
}

async function refreshJobs() {
  try {
    const jobs = await getJson("/jobs");
    renderJobList(jobs);
    if (!selected && jobs.length) watch(jobs[jobs.length - 1]);
  } catch (e) {
    $("error").textContent = String(e.message || e);
  }
}

function choose(files) {
  chosenFiles = [...files];
  $("chosen").textContent = chosenFiles.map((f) => f.name).join(", ");
}

$("file").onchange = (e) => choose(e.target.files);
$("show-tiles").onchange = () => { if (lastProgress) showActiveTiles(lastProgress); };
$("denoised").onchange = () => {
  const job = lastJobs.find((j) => j.id === selected);
  if (job) watch(job);
};
const drop = $("drop");
drop.ondragover = (e) => { e.preventDefault(); drop.classList.add("over"); };
drop.ondragleave = () => drop.classList.remove("over");
drop.ondrop = (e) => { e.preventDefault(); drop.classList.remove("over"); choose(e.dataTransfer.files); };

$("submit").onsubmit = async (e) => {
  e.preventDefault();
  $("error").textContent = "";
  const scene = chosenFiles.find((f) => /\.(glb|gltf|json)$/i.test(f.name));
  if (!scene) return void ($("error").textContent = "choose a .glb, .gltf or .json scene first");
  const form = new FormData(e.target);
  const settings = {};
  for (const key of ["width", "height", "spp", "noise_threshold"]) if (form.get(key)) settings[key] = Number(form.get(key));
  if (form.get("integrator")) settings.integrator = form.get("integrator");
  const body = new FormData();
  body.append("scene", scene, scene.name);
  body.append("settings", new Blob([JSON.stringify(settings)], { type: "application/json" }));
  for (const f of chosenFiles) if (f !== scene) body.append(f.name, f, f.name);
  const r = await fetch(`${api}/jobs`, { method: "POST", body, headers: authHeaders() });
  if (!r.ok) return void ($("error").textContent = await errorText(r));
  const job = await r.json();
  await refreshJobs();
  watch(job);
};

fetch("/readyz").then((r) => r.json()).then((s) => {
  $("adapter").textContent = s.adapter ? `GPU: ${s.adapter}` : (s.error || "GPU starting…");
}).catch(() => {});
refreshJobs();
setInterval(refreshJobs, 3000);
