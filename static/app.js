// app.js: the browser client's page logic. Downloads the subject model, the character (target) and its
// textures once (content-addressed, immutable URLs: a reload is served from the HTTP cache), hands the bytes
// to the wasm renderer (pkg/, built by `cargo xtask wasm`), then animates offline on every animation frame.
// window.gazeskin exposes the state for the end-to-end tests (tests/browser/e2e.mjs).
import init, { App, action_units_json, expressions_json } from "./pkg/gazeskin_client.js";

const $ = (id) => document.getElementById(id);
const state = { ready: false, frames: 0, errors: [], backend: null, target: null, app: null, lastFrameMs: 0 };
window.gazeskin = state;

const params = new URLSearchParams(location.search);
const subjectId = params.get("subject") || "default";

async function getJson(url) {
  const r = await fetch(url);
  if (!r.ok) throw new Error(`${url}: ${r.status} ${(await r.text()).slice(0, 200)}`);
  // sw.js marks what it answers from its cache because the server could not be reached.
  if (r.headers.get("x-gazeskin-offline")) setOffline(true);
  return r.json();
}

function setOffline(offline) {
  state.offline = offline;
  $("status").textContent = offline ? "offline: from this browser's cache" : state.offlineReady ? "offline-ready" : "online";
  $("status").classList.toggle("offline", offline);
}

// Registers sw.js and waits (at most 5 s) until it controls the page, so that the wasm, the models and the
// textures are fetched through it and a reload works with the server stopped.
async function startOffline() {
  if (!("serviceWorker" in navigator)) return;
  try {
    // No registration: the browser does not run workers for this page (blocked by a policy or a test).
    const registration = await navigator.serviceWorker.register("sw.js");
    if (registration && !navigator.serviceWorker.controller) {
      await Promise.race([
        new Promise((r) => navigator.serviceWorker.addEventListener("controllerchange", r, { once: true })),
        new Promise((r) => setTimeout(r, 5000)),
      ]);
    }
    state.offlineReady = Boolean(navigator.serviceWorker.controller);
  } catch (e) {
    state.errors.push(`service worker: ${e}`);
  }
}

// Downloads every file, reporting overall progress by bytes (sizes come from the descriptions).
async function downloadAll(files, onProgress) {
  const total = files.reduce((s, f) => s + (f.bytes || 0), 0) || 1;
  let done = 0;
  const out = [];
  for (const f of files) {
    const r = await fetch(f.url);
    if (!r.ok) throw new Error(`${f.url}: ${r.status}`);
    const reader = r.body.getReader();
    const chunks = [];
    let got = 0;
    for (;;) {
      const { done: end, value } = await reader.read();
      if (end) break;
      chunks.push(value);
      got += value.length;
      onProgress(Math.min(1, (done + got) / total));
    }
    done += f.bytes || got;
    const bytes = new Uint8Array(got);
    let at = 0;
    for (const c of chunks) { bytes.set(c, at); at += c.length; }
    out.push(bytes);
  }
  onProgress(1);
  return out;
}

// The subject's characters, once `wanted` is among them or no job is still building it (then any character).
async function waitForTargets(wanted) {
  for (;;) {
    // Ask only for what exists (a 404 would show as a console error while the server still builds).
    const { subjects } = await getJson("/api/subjects");
    const { jobs } = await getJson("/api/jobs");
    const running = jobs.filter((j) => j.state === "queued" || j.state === "running");
    if (subjects.some((s) => s.id === subjectId)) {
      const { targets } = await getJson(`/api/subjects/${subjectId}/targets`);
      const building = running.some((j) => j.subject_id === wanted);
      if (targets.some((t) => t.id === wanted) || (targets.length && !building)) return targets;
    }
    if (!running.length) throw new Error(`subject ${subjectId} has no character; upload one (see the README)`);
    const j = running[0];
    $("loading-text").textContent = `the server is building ${j.subject_id}: ${j.stage}`;
    $("progress").value = j.fraction;
    await new Promise((r) => setTimeout(r, 1000));
  }
}

async function loadTarget(app, targetId) {
  $("loading").classList.remove("done");
  $("loading-text").textContent = "downloading the model, the character and its textures";
  const subject = await getJson(`/api/subjects/${subjectId}`);
  const target = await getJson(`/api/subjects/${subjectId}/targets/${targetId}`);
  const model = subject.artifacts.find((a) => a.name === "model.gzm");
  // The client form (format version 3, or 2 stored before: quantized, no B) where the server stored one, else
  // the full document.
  const targetModel = target.artifacts.find((a) => a.name === "client.gzt")
    || target.artifacts.find((a) => a.name === "target.gzt");
  const images = target.artifacts.filter((a) => a.name.endsWith(".png") || a.name.endsWith(".jpg"));
  const wanted = [model, targetModel, ...images].map((a) => ({ url: a.immutable_url || a.url, bytes: a.bytes, hash: a.hash || a.url }));
  // Files with the same bytes (the two globe maps of a symmetric head) have one hash: fetch each hash once.
  const hashes = [...new Set(wanted.map((f) => f.hash))];
  const files = hashes.map((h) => wanted.find((f) => f.hash === h));
  const fetched = await downloadAll(files, (f) => { $("progress").value = f; });
  const bytes = wanted.map((f) => fetched[hashes.indexOf(f.hash)]);
  app.load(bytes[0], bytes[1], JSON.stringify(target.textures), images.map((p) => p.name), bytes.slice(2));
  state.target = targetId;
  state.downloadBytes = files.reduce((s, f) => s + (f.bytes || 0), 0);
  setOffline(Boolean(state.offline));
  $("loading").classList.add("done");
}

function setupControls(app, canvas) {
  const num = (id) => parseFloat($(id).value);
  const mode = () => document.querySelector("input[name=mode]:checked").value;
  let pointer = { x: 0.5, y: 0.5 };
  const fixation = () => {
    const d = num("distance");
    if (mode() === "camera") {
      const c = app.camera_position();
      app.set_fixation(c[0], c[1], c[2]);
    } else if (mode() === "pointer") {
      // The pointer on a window plane at the fixation distance: up to about 30 degrees either way.
      const half = d * 0.58;
      app.set_fixation((pointer.x - 0.5) * 2 * half * (16 / 9) * 0.6, (0.5 - pointer.y) * 2 * half * 0.6, d);
    } else {
      app.set_gaze_angles(num("gaze-h"), num("gaze-v"), d);
    }
  };
  const onPointer = (e) => {
    const r = canvas.getBoundingClientRect();
    pointer = { x: (e.clientX - r.left) / r.width, y: (e.clientY - r.top) / r.height };
    fixation();
  };
  canvas.addEventListener("pointermove", onPointer);
  canvas.addEventListener("pointerdown", onPointer);
  for (const el of document.querySelectorAll("input[name=mode], #gaze-h, #gaze-v, #distance")) el.addEventListener("input", fixation);
  // The closing factor closes both eyes, or one of them (the character's own left or right: a wink) while the
  // other stays open.
  const closing = () => {
    const c = num("closing"), eyes = $("closing-eyes").value;
    app.set_closing(eyes === "right" ? 1 : c, eyes === "left" ? 1 : c);
  };
  $("closing").addEventListener("input", closing);
  $("closing-eyes").addEventListener("change", closing);
  // The action units and expressions come from the model's tables (gazeskin_shared::gaze, through the wasm
  // module), so the page offers exactly what the model applies.
  for (const au of JSON.parse(action_units_json())) {
    const label = document.createElement("label");
    label.title = `${au.name} ${au.label}`;
    label.textContent = `${au.name} ${au.label} `;
    const input = document.createElement("input");
    Object.assign(input, { type: "range", min: 0, max: 1, step: 0.01, value: 0, id: `au${au.facs_number}` });
    input.addEventListener("input", () => app.set_au(au.facs_number, parseFloat(input.value)));
    label.appendChild(input);
    $("aus").appendChild(label);
  }
  for (const e of JSON.parse(expressions_json())) {
    const o = document.createElement("option");
    o.value = o.textContent = e.name;
    o.title = e.action_units.map((n) => `AU${n}`).join(" + ");
    $("expression").appendChild(o);
  }
  const expr = () => app.set_expression($("expression").value, num("intensity"));
  $("expression").addEventListener("change", expr);
  $("intensity").addEventListener("input", expr);
  const head = () => { app.set_head(num("head-yaw"), num("head-pitch")); fixation(); };
  $("head-yaw").addEventListener("input", head);
  $("head-pitch").addEventListener("input", head);
  $("deformation").addEventListener("change", () => app.set_deformation($("deformation").checked));
  $("lashes").addEventListener("change", () => app.set_lashes($("lashes").checked));
  $("sss").addEventListener("change", () => app.set_sss($("sss").checked));
  $("wrinkles").addEventListener("change", () => app.set_wrinkles($("wrinkles").checked));
  $("pupil").addEventListener("input", () => app.set_pupil_mm(num("pupil")));
  state.pointerTo = (x, y) => { pointer = { x, y }; fixation(); };
  fixation();
  showSliderValues();
}

// Each slider's value beside it, in its unit; `state.refreshSliders()` after setting values from a script.
const sliderFormat = {
  "gaze-h": (v) => `${v.toFixed(1)}°`, "gaze-v": (v) => `${v.toFixed(1)}°`, distance: (v) => `${v.toFixed(0)} mm`,
  closing: (v) => (v >= 1 ? "1 open" : v <= 0 ? "0 shut" : v.toFixed(2)),
  "head-yaw": (v) => `${v.toFixed(1)}°`, "head-pitch": (v) => `${v.toFixed(1)}°`,
  pupil: (v) => (v < 2 ? "by light" : `${v.toFixed(1)} mm`),
};
function showSliderValues() {
  const outputs = [];
  for (const input of document.querySelectorAll("#controls input[type=range]")) {
    const label = input.closest("label");
    // The label's text is its first grid cell (CSS: #controls label.range).
    const text = document.createElement("span");
    while (label.firstChild && label.firstChild !== input) text.appendChild(label.firstChild);
    text.textContent = text.textContent.trim();
    label.prepend(text);
    label.classList.add("range");
    const out = document.createElement("output");
    out.htmlFor = input.id;
    label.appendChild(out);
    const format = sliderFormat[input.id] || ((v) => v.toFixed(2));
    const update = () => { out.value = format(parseFloat(input.value)); };
    input.addEventListener("input", update);
    outputs.push(update);
    update();
  }
  state.refreshSliders = () => outputs.forEach((u) => u());
}

// The drivers: files chosen by the user, all played offline by the wasm side.
function setupDrivers(app) {
  const overlay = $("overlay");
  const box = $("overlay-box");
  const octx = overlay.getContext("2d");
  const status = (t) => { $("driver-status").textContent = t; };
  const show = (name) => {
    for (const el of document.querySelectorAll(".driver-input")) el.hidden = el.id !== `driver-${name}`;
  };
  // The legend under the overlay, redrawn only when what it names changes.
  let legendKey = "";
  const legend = (key, fill) => {
    if (key === legendKey) return;
    legendKey = key;
    $("overlay-legend").replaceChildren();
    fill($("overlay-legend"));
  };
  const text = (input) => input.files[0].text();
  let stimulus = null;   // tracker: the image the recording was made on
  let source = null;     // saliency: a <video> or an <img>
  let sampler = null;    // saliency: the canvas frames are read from
  let lastFeed = -1;
  // A file that cannot be played stops the driver playing before it (the page says why, the face goes back
  // to the interactive driver) rather than leave an older recording running under the new file's name.
  const run = async (what, f) => {
    try { await f(); status(`${what}: playing`); state.driver = app.driver_name(); }
    catch (e) {
      app.drive_interactive();
      state.driver = "interactive";
      source = sampler = null;
      status(`${what}: ${e.message || e}`);
      state.errors.push(`driver ${what}: ${e.message || e}`);
    }
  };
  $("driver").addEventListener("change", () => {
    const d = $("driver").value;
    show(d);
    if (d === "interactive") { app.drive_interactive(); state.driver = "interactive"; status("interactive"); }
  });
  $("sample-cutscene").addEventListener("click", () => run("cut-scene", async () => {
    app.drive_cutscene(await (await fetch("samples/cutscene.json")).text());
  }));
  $("file-cutscene").addEventListener("change", (e) => run("cut-scene", async () => app.drive_cutscene(await text(e.target))));
  $("file-tracker").addEventListener("change", (e) => run("eye tracker", async () => app.drive_tracker(await text(e.target))));
  $("file-stimulus").addEventListener("change", (e) => {
    const img = new Image();
    img.onload = () => { stimulus = img; };
    img.src = URL.createObjectURL(e.target.files[0]);
  });
  $("file-livelink").addEventListener("change", (e) => run("Live Link", async () => app.drive_live_link(await text(e.target))));
  $("file-saliency").addEventListener("change", (e) => run("saliency", async () => {
    const file = e.target.files[0];
    const url = URL.createObjectURL(file);
    if (file.type.startsWith("video/") || /\.(avi|mkv|mov|wmv|flv|mpe?g)$/i.test(file.name)) {
      const v = document.createElement("video");
      Object.assign(v, { src: url, muted: true, loop: true, playsInline: true });
      // Chromium plays MP4 (H.264), WebM (VP8/VP9/AV1) and Ogg; AVI, XviD and most QuickTime files fail here.
      const unplayable = () => new Error(`this browser cannot play ${file.name} (${file.type || "unknown type"}): `
        + `use an MP4 (H.264) or WebM video, e.g. ffmpeg -i ${file.name} -c:v libx264 -pix_fmt yuv420p -an clip.mp4`);
      try {
        await Promise.race([v.play(), new Promise((_, no) => setTimeout(() => no(new Error("timeout")), 10000))]);
      } catch {
        throw unplayable();
      }
      if (!v.videoWidth) throw unplayable();
      source = v;
    } else {
      const img = new Image();
      img.src = url;
      await img.decode();
      source = img;
    }
    const w = source.videoWidth || source.naturalWidth, h = source.videoHeight || source.naturalHeight;
    // 360 pixels wide: the benchmarked size (BENCHMARKS.md), well above 30 fps on one core.
    sampler = document.createElement("canvas");
    sampler.width = 360;
    sampler.height = Math.max(32, Math.round(360 * h / w));
    app.drive_saliency(sampler.width, sampler.height, file.type.startsWith("video/"));
    lastFeed = -1;
  }));
  // Per animation frame: feed saliency frames (about 15 a second) and draw the overlay.
  return (now) => {
    const d = app.driver_name();
    if (d === "saliency" && sampler && now - lastFeed > 66) {
      const sctx = sampler.getContext("2d", { willReadFrequently: true });
      sctx.drawImage(source, 0, 0, sampler.width, sampler.height);
      app.saliency_frame(new Uint8Array(sctx.getImageData(0, 0, sampler.width, sampler.height).data.buffer));
      lastFeed = now;
    }
    // The overlay shows only while a driver with something to draw plays: no empty box.
    box.hidden = !(d === "cutscene" || d === "livelink" || (d === "tracker" && stimulus) || (d === "saliency" && sampler));
    if (box.hidden) { legend("", () => {}); return; }
    octx.fillStyle = "#000";
    octx.fillRect(0, 0, overlay.width, overlay.height);
    // A cut-scene's channels, or a Live Link take's eye and blink channels, as curves with a playhead.
    const c = d === "cutscene" ? JSON.parse(app.cutscene_curves()) : d === "livelink" ? JSON.parse(app.live_link_curves()) : null;
    if (c) {
      drawCurves(octx, overlay, c);
      legend(`${d} ${c.curves.map((k) => k.name).join()}`, (el) => c.curves.forEach((k, i) => {
        const item = document.createElement("span");
        item.className = "key";
        item.style.setProperty("--swatch", CURVE_COLORS[i % CURVE_COLORS.length]);
        item.textContent = k.name;
        el.appendChild(item);
      }));
    }
    if (d === "tracker") {
      legend("tracker", (el) => { el.textContent = "green ring: the recorded gaze on the stimulus"; });
      const p = app.tracker_pixel();
      if (stimulus) octx.drawImage(stimulus, 0, 0, overlay.width, overlay.height);
      if (p.length && stimulus) dot(octx, p[0] / stimulus.naturalWidth * overlay.width, p[1] / stimulus.naturalHeight * overlay.height, "#0f0");
    }
    if (d === "saliency" && sampler) {
      legend("saliency", (el) => {
        const bar = document.createElement("span");
        bar.className = "colorbar";
        bar.style.background = `linear-gradient(to right, ${[0, 0.25, 0.5, 0.75, 1].map((v) => `rgb(${saliencyColor(v * 255)})`).join(", ")})`;
        const scale = document.createElement("span");
        scale.append("saliency: low ", bar, " high");
        el.append(scale, "green ring: the eyes' target");
      });
      // The image dimmed to grey, so that the colour map reads the same on any image.
      octx.filter = "grayscale(1) brightness(0.5)";
      octx.drawImage(source, 0, 0, overlay.width, overlay.height);
      octx.filter = "none";
      const [mw, mh] = app.saliency_map_size();
      const map = app.saliency_map();
      if (mw) {
        const img = octx.createImageData(mw, mh);
        for (let i = 0; i < mw * mh; i++) {
          const [r, g, b] = saliencyColor(map[i]);
          img.data.set([r, g, b, Math.min(255, map[i] * 2.5)], 4 * i);
        }
        const tmp = document.createElement("canvas");
        tmp.width = mw; tmp.height = mh;
        tmp.getContext("2d").putImageData(img, 0, 0);
        octx.drawImage(tmp, 0, 0, overlay.width, overlay.height);
      }
      const f = app.saliency_fixation();
      if (f.length) dot(octx, f[0] * overlay.width, f[1] * overlay.height, "#0f0");
    }
  };
}

// The colour map of the saliency overlay: magma-like, dark purple to pale yellow, monotonic in lightness
// (readable in grey too), for a map value 0..255: nine stops, close to matplotlib's "magma" (CC0).
const MAGMA = [[0, 0, 4], [28, 16, 68], [79, 18, 123], [129, 37, 129], [181, 54, 122], [229, 80, 100],
  [251, 135, 97], [254, 194, 135], [252, 253, 191]];
function saliencyColor(v) {
  const x = Math.max(0, Math.min(1, v / 255)) * (MAGMA.length - 1);
  const k = Math.min(MAGMA.length - 2, Math.floor(x)), f = x - k;
  return MAGMA[k].map((c, i) => Math.round(c + (MAGMA[k + 1][i] - c) * f));
}
state.saliencyColor = saliencyColor;

function dot(ctx, x, y, color) {
  ctx.strokeStyle = color;
  ctx.lineWidth = 3;
  ctx.beginPath();
  ctx.arc(x, y, 9, 0, 2 * Math.PI);
  ctx.stroke();
}

// A driver's curves (a cut-scene's channels, a Live Link take's eyes and blinks), each normalized to its own
// range, over a time axis in seconds, with the playhead (the paper's second app). The legend under the
// canvas names them in these colours.
const CURVE_COLORS = ["#f66", "#6f6", "#69f", "#fd4", "#f6f", "#4ff", "#fa6", "#aaa"];
function drawCurves(ctx, canvas, c) {
  if (!c) return;
  const axis = 22;                                   // pixels below the plot: ticks and their labels
  const plot = { top: 8, bottom: canvas.height - axis - 4 };
  const xAt = (t) => t / c.duration_s * canvas.width;
  // Ticks at 1, 2 or 5 times a power of ten seconds, 4 to 10 of them.
  const step = [1, 2, 5].map((m) => m * 10 ** Math.floor(Math.log10(c.duration_s / 5)))
    .find((s) => c.duration_s / s <= 10) || c.duration_s / 5;
  ctx.font = "12px system-ui, sans-serif";
  ctx.textBaseline = "alphabetic";
  ctx.strokeStyle = "#555";
  ctx.fillStyle = "#ccc";
  ctx.lineWidth = 1;
  const ticks = [];
  for (let t = 0; t <= c.duration_s + 1e-9; t += step) {
    const x = Math.round(xAt(t)) + 0.5;
    ctx.beginPath(); ctx.moveTo(x, plot.top); ctx.lineTo(x, plot.bottom + 4); ctx.stroke();
    const label = `${+t.toFixed(2)}${ticks.length ? "" : " s"}`;
    ctx.textAlign = x < 10 ? "left" : x > canvas.width - 10 ? "right" : "center";
    ctx.fillText(label, x, canvas.height - 6);
    ticks.push(label);
  }
  state.overlayTicks = ticks;
  c.curves.forEach((curve, k) => {
    const vs = curve.points.map((p) => p[1]);
    const lo = Math.min(...vs), hi = Math.max(...vs), span = hi - lo || 1;
    ctx.strokeStyle = CURVE_COLORS[k % CURVE_COLORS.length];
    ctx.lineWidth = 2;
    ctx.beginPath();
    curve.points.forEach(([t, v], i) => {
      const x = xAt(t), y = plot.bottom - (v - lo) / span * (plot.bottom - plot.top);
      if (i) ctx.lineTo(x, y); else ctx.moveTo(x, y);
    });
    ctx.stroke();
  });
  const x = xAt(c.time_s);
  ctx.strokeStyle = "#fff";
  ctx.lineWidth = 1.5;
  ctx.beginPath(); ctx.moveTo(x, 0); ctx.lineTo(x, plot.bottom + 4); ctx.stroke();
}

// The drawing buffer follows the canvas's CSS size times the device's pixel ratio (capped at 2), scaled by the
// quality setting: "high" 1, "low" 0.5, "auto" 0.5 on a software adapter (SwiftShader, llvmpipe) and 1
// otherwise. ?quality= sets it at load.
function fitCanvas(app, canvas) {
  const quality = $("quality").value;
  const scale = quality === "low" || (quality === "auto" && app.software()) ? 0.5 : 1;
  const css = canvas.getBoundingClientRect();
  const dpr = Math.min(window.devicePixelRatio || 1, 2);
  const w = Math.max(1, Math.round(css.width * dpr * scale)), h = Math.max(1, Math.round(css.height * dpr * scale));
  if (w !== canvas.width || h !== canvas.height) {
    canvas.width = w;
    canvas.height = h;
    app.resize(w, h);
  }
}

async function main() {
  window.addEventListener("error", (e) => state.errors.push(String(e.message)));
  window.addEventListener("unhandledrejection", (e) => state.errors.push(String(e.reason)));
  await startOffline();
  await init();
  const canvas = $("face");
  const app = await App.create(canvas, params.get("backend") || "auto");
  state.app = app;
  state.backend = app.backend();
  if (["auto", "high", "low"].includes(params.get("quality"))) $("quality").value = params.get("quality");
  fitCanvas(app, canvas);
  new ResizeObserver(() => fitCanvas(app, canvas)).observe(canvas);
  $("quality").addEventListener("change", () => fitCanvas(app, canvas));
  // Framing: the whole face first, the eye region close up on request (?framing=eyes too).
  if (["face", "eyes"].includes(params.get("framing"))) $("framing").value = params.get("framing");
  app.set_framing($("framing").value);
  $("framing").addEventListener("change", () => app.set_framing($("framing").value));
  $("backend").textContent = state.backend;
  // The ICT-FaceKit face first; `?target=ID` picks another character.
  const wanted = params.get("target") || "face";
  const targets = await waitForTargets(wanted);
  const select = $("target");
  for (const t of targets) {
    const o = document.createElement("option");
    o.value = t.id;
    o.textContent = t.name || t.id;
    select.appendChild(o);
  }
  const first = targets.find((t) => t.id === wanted) || targets[0];
  select.value = first.id;
  await loadTarget(app, first.id);
  select.addEventListener("change", () => loadTarget(app, select.value).catch(fail));
  setupControls(app, canvas);
  const drawDriver = setupDrivers(app);
  state.driver = "interactive";
  state.gaze = () => app.current_gaze();
  state.ready = true;
  let last = performance.now();
  let smooth = 0;
  const snaps = new Map();
  let pendingSnap = null;
  // Test hooks: copy the canvas right after a frame is drawn (same task, so WebGL2 and WebGPU canvases both
  // still hold it) and compare two copies inside and outside the eye region (pixels that differ by more
  // than `tolerance` in a channel).
  state.snap = (name) => new Promise((resolve) => { pendingSnap = { name, resolve }; });
  // Pixels of a snap whose colour is exactly (r, g, b): the roles render's parts.
  state.countColor = (name, r, g, b) => {
    const x = snaps.get(name);
    let n = 0;
    for (let k = 0; k < x.length; k += 4) if (x[k] === r && x[k + 1] === g && x[k + 2] === b) n++;
    return n;
  };
  // Mean colour of a snap over a box of canvas pixels, [r, g, b] in 0..255.
  state.meanColor = (name, x0, y0, x1, y1) => {
    const x = snaps.get(name);
    const sum = [0, 0, 0];
    let n = 0;
    for (let j = Math.max(0, Math.round(y0)); j <= Math.min(canvas.height - 1, Math.round(y1)); j++) {
      for (let i = Math.max(0, Math.round(x0)); i <= Math.min(canvas.width - 1, Math.round(x1)); i++) {
        const k = 4 * (j * canvas.width + i);
        for (let c = 0; c < 3; c++) sum[c] += x[k + c];
        n++;
      }
    }
    return sum.map((v) => v / Math.max(n, 1));
  };
  state.compare = (a, b, tolerance = 3) => {
    const [x, y] = [snaps.get(a), snaps.get(b)];
    const w = canvas.width, h = canvas.height;
    const eyes = app.eye_pixels();
    const span = Math.abs(eyes[2] - eyes[0]);
    // The eye region: both eyes with 0.75 of the interocular distance around them sideways, 0.6 up (brows)
    // and 0.45 down (lower lids and cheeks): where the skin model moves skin.
    const region = { x0: Math.min(eyes[0], eyes[2]) - 0.75 * span, x1: Math.max(eyes[0], eyes[2]) + 0.75 * span,
      y0: Math.min(eyes[1], eyes[3]) - 0.6 * span, y1: Math.max(eyes[1], eyes[3]) + 0.45 * span };
    let inside = 0, outside = 0;
    for (let j = 0; j < h; j++) {
      for (let i = 0; i < w; i++) {
        const k = 4 * (j * w + i);
        const diff = Math.max(Math.abs(x[k] - y[k]), Math.abs(x[k + 1] - y[k + 1]), Math.abs(x[k + 2] - y[k + 2]));
        if (diff <= tolerance) continue;
        if (i >= region.x0 && i <= region.x1 && j >= region.y0 && j <= region.y1) inside++; else outside++;
      }
    }
    return { inside, outside, region };
  };
  const tick = (now) => {
    try {
      const t0 = performance.now();
      drawDriver(now);
      app.frame(now);
      if (pendingSnap) {
        const copy = document.createElement("canvas");
        copy.width = canvas.width;
        copy.height = canvas.height;
        const ctx = copy.getContext("2d");
        ctx.drawImage(canvas, 0, 0);
        snaps.set(pendingSnap.name, ctx.getImageData(0, 0, copy.width, copy.height).data);
        pendingSnap.resolve(true);
        pendingSnap = null;
      }
      state.lastFrameMs = performance.now() - t0;
      smooth = smooth * 0.9 + (now - last) * 0.1;
      last = now;
      state.frames += 1;
      if (state.frames % 15 === 0) $("frame-time").textContent = `${smooth.toFixed(1)} (CPU ${state.lastFrameMs.toFixed(2)})`;
    } catch (e) {
      state.errors.push(String(e));
    }
    requestAnimationFrame(tick);
  };
  requestAnimationFrame(tick);
}

function fail(e) {
  state.errors.push(String(e));
  $("loading").classList.remove("done");
  $("loading-text").textContent = `cannot start: ${e.message || e}`;
  console.error(e);
}

main().catch(fail);
