// End-to-end test of the browser client in real headless Chromium (Debian's /usr/bin/chromium, driven by
// playwright-core). Run by `cargo xtask test` once per backend, against a running server:
//   BASE=http://127.0.0.1:PORT SERVER_PID=PID BACKEND=webgl2|webgpu ARTIFACTS=dir node e2e.mjs
// Checks: a first visit fetches no artifact twice (and its bytes over the wire and time to the first frame are
// printed), the page loads, the download completes, frames render with no console errors, a reload is served
// from the caches, moving the pointer changes pixels in the eye region and not elsewhere, the page keeps
// animating (and following the pointer) after the server is stopped, and a reload then works offline (the
// service worker, static/sw.js). The page's controls: every slider shows its value, the closing factor reads
// "1 open", and they all fit a 900 px high window; the drivers' overlay: the cut-scene's legend and time axis,
// the saliency map's colour map, and an unplayable video's message. Screenshots go to ARTIFACTS.
import { chromium } from "playwright-core";
import fs from "node:fs";
import path from "node:path";
import os from "node:os";

const base = process.env.BASE;
const serverPid = Number(process.env.SERVER_PID);
const backend = process.env.BACKEND || "webgl2";
const artifacts = process.env.ARTIFACTS || "artifacts";
// The real recordings of tests/data (MANIFEST.md) and the repository's static/ samples.
const dataDir = process.env.DATA_DIR || path.resolve("../data");
const staticDir = path.resolve("../../static");
if (!base || !serverPid) throw new Error("set BASE and SERVER_PID");
fs.mkdirSync(artifacts, { recursive: true });

// PLATFORM.md: the base flags for headless Chromium as root; WebGPU needs the four Vulkan/SwiftShader flags
// instead of --disable-gpu.
const baseFlags = ["--no-sandbox", "--disable-quic", "--no-first-run", "--disable-background-networking",
  "--disable-component-update", "--disable-sync"];
const gpuFlags = backend === "webgpu"
  ? ["--enable-unsafe-webgpu", "--enable-features=Vulkan", "--use-vulkan=swiftshader", "--use-angle=swiftshader"]
  : ["--disable-gpu"];
const userDataDir = fs.mkdtempSync(path.join(os.tmpdir(), "gazeskin-chromium-"));

let failures = 0;
function check(ok, what) {
  console.log(`${ok ? "ok" : "FAILED"}: [${backend}] ${what}`);
  if (!ok) failures += 1;
}

const context = await chromium.launchPersistentContext(userDataDir, {
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
  headless: true,
  args: [...baseFlags, ...gpuFlags],
  viewport: { width: 1600, height: 900 },
});
const page = context.pages()[0] || (await context.newPage());
const consoleErrors = [];
page.on("console", (m) => { if (m.type() === "error") consoleErrors.push(m.text()); });
page.on("pageerror", (e) => consoleErrors.push(String(e)));
page.on("console", (m) => { if (process.env.GAZESKIN_CONSOLE) console.log(`console.${m.type()}: ${m.text()}`); });

const framesAfter = async (n) => {
  const start = await page.evaluate(() => window.gazeskin.frames);
  await page.waitForFunction((s) => window.gazeskin.frames >= s, start + n, { timeout: 60000 });
};
const shot = async (name) => {
  await page.locator("#face").screenshot({ path: path.join(artifacts, `${backend}-${name}.png`) });
};
const pageShot = async (name) => {
  await page.screenshot({ path: path.join(artifacts, `${backend}-page-${name}.png`) });
};
// The controls fit the window: nothing to scroll, the last line inside it.
const controlsFit = async () => page.evaluate(() => {
  const c = document.getElementById("controls");
  return { scroll: c.scrollHeight, client: c.clientHeight, bottom: document.getElementById("status").getBoundingClientRect().bottom,
    window: window.innerHeight };
});
const fits = (f) => f.scroll <= f.client && f.bottom <= f.window;
const moveTo = async (fx, fy) => {
  const box = await page.locator("#face").boundingBox();
  await page.mouse.move(box.x + fx * box.width, box.y + fy * box.height, { steps: 4 });
  await framesAfter(8);
};

// A first visit as a user's network panel sums it: every request of the page (the document, the js, the
// wasm, the API's JSON, the model, the character and its textures), bytes over the wire (headers and
// compressed bodies), in a fresh browser profile. The service worker is blocked there: it downloads nothing of
// its own (its install reads what the page loaded from the HTTP cache), and the page's timing entries would
// not show what it fetches on the page's behalf.
async function firstVisit() {
  const browser = await chromium.launch({ executablePath: process.env.CHROMIUM || "/usr/bin/chromium", headless: true, args: [...baseFlags, ...gpuFlags] });
  try {
    const ctx = await browser.newContext({ serviceWorkers: "block", viewport: { width: 1600, height: 900 } });
    const p = await ctx.newPage();
    const start = Date.now();
    await p.goto(`${base}/?backend=${backend}`);
    await p.waitForFunction(() => window.gazeskin && (window.gazeskin.frames > 0 || window.gazeskin.errors.length), null, { timeout: 300000 });
    const firstFrameMs = Date.now() - start;
    return { firstFrameMs, ...(await p.evaluate(() => {
      const nav = performance.getEntriesByType("navigation");
      const all = [...nav, ...performance.getEntriesByType("resource")].map((e) => ({ url: e.name, bytes: e.transferSize,
        encoded: e.encodedBodySize, decoded: e.decodedBodySize }));
      return { all, errors: window.gazeskin.errors, target: window.gazeskin.target };
    })) };
  } finally {
    await browser.close();
  }
}

// The server binds its built-in characters after its first start; the first visit is measured once the
// default one (`face`) is there, as a user who opens the page after the server's first start sees it.
async function waitForFace() {
  const deadline = Date.now() + 600000;
  while (Date.now() < deadline) {
    try {
      const r = await fetch(`${base}/api/subjects/default/targets`);
      if (r.ok && (await r.json()).targets.some((t) => t.id === "face" && t.report)) return;
    } catch (e) { /* not up yet */ }
    await new Promise((f) => setTimeout(f, 1000));
  }
  throw new Error("the server did not bind its default character `face` within 10 minutes");
}

try {
  {
    await waitForFace();
    const v = await firstVisit();
    const total = v.all.reduce((s, e) => s + e.bytes, 0);
    const top = [...v.all].sort((a, b) => b.bytes - a.bytes).slice(0, 6)
      .map((e) => `${new URL(e.url).pathname.split("/").pop() || "/"} ${e.bytes}`).join(", ");
    console.log(`info: first visit (${v.target}): ${v.all.length} requests, ${total} bytes over the wire, first frame after ${v.firstFrameMs} ms; largest: ${top}`);
    // /api/artifacts/{hash}/{name}: the same bytes under two names are one download too many.
    const artifactHashes = v.all.filter((e) => e.url.includes("/api/artifacts/")).map((e) => new URL(e.url).pathname.split("/")[3]);
    const twice = artifactHashes.filter((h, i) => artifactHashes.indexOf(h) !== i);
    check(v.target === "face" && v.errors.length === 0 && artifactHashes.length >= 4 && twice.length === 0,
      `the first visit fetches each of its ${artifactHashes.length} artifacts once (twice: ${twice.join(", ") || "none"}) ${v.errors.join("; ")}`);
    // Over the wire, not through the service worker (which hands the page decoded bytes).
    const wasm = v.all.filter((e) => e.url.endsWith(".wasm"));
    check(wasm.length === 1 && wasm[0].encoded < wasm[0].decoded / 2,
      `the wasm client arrives compressed (${wasm.map((w) => `${w.encoded} of ${w.decoded} bytes`).join()})`);
  }
  const t0 = Date.now();
  // The checks below read the eye region: the page opens close up on it (its first view is the whole face).
  await page.goto(`${base}/?backend=${backend}&framing=eyes&target=head`);
  await page.waitForFunction(() => window.gazeskin && (window.gazeskin.ready || window.gazeskin.errors.length), null, { timeout: 300000 });
  const st = await page.evaluate(() => ({ ready: window.gazeskin.ready, errors: window.gazeskin.errors, backend: window.gazeskin.backend, bytes: window.gazeskin.downloadBytes }));
  check(st.ready, `page loaded and the download completed (${st.bytes} bytes in ${Date.now() - t0} ms, backend ${st.backend}) ${st.errors.join("; ")}`);
  check(backend === "webgpu" ? st.backend === "BrowserWebGpu" : st.backend === "Gl", `runs on the requested backend (${st.backend})`);
  await framesAfter(10);
  await shot("loaded");
  await pageShot("loaded");
  // The controls fit a 900 px high window (the viewport) without scrolling.
  const fit = await controlsFit();
  check(fits(fit) && fit.window === 900, `the controls fit the ${fit.window} px high window (${fit.scroll} px of controls in ${fit.client}, the last line ends at ${fit.bottom.toFixed(0)})`);
  // Every slider shows its value beside it, and follows it; the closing factor reads 1 as open.
  const sliders = await page.evaluate(() => {
    const ranges = [...document.querySelectorAll("#controls input[type=range]")];
    const shown = (id) => document.querySelector(`output[for="${id}"]`)?.value ?? null;
    const closing = document.getElementById("closing");
    const atOpen = shown("closing");
    closing.value = "0";
    closing.dispatchEvent(new Event("input"));
    const atShut = shown("closing");
    closing.value = "1";
    closing.dispatchEvent(new Event("input"));
    return { n: ranges.length, missing: ranges.filter((r) => shown(r.id) === null).map((r) => r.id), h: shown("gaze-h"), atOpen, atShut,
      closingLabel: closing.closest("label").textContent + " / " + closing.closest("fieldset").querySelector("legend").textContent };
  });
  check(sliders.n >= 13 && sliders.missing.length === 0 && sliders.h === "0.0°",
    `each of the ${sliders.n} sliders shows its value (missing: ${sliders.missing.join(", ") || "none"}; horizontal at ${sliders.h})`);
  const gazeShown = await page.evaluate(() => {
    const h = document.getElementById("gaze-h");
    h.value = "12.5";
    h.dispatchEvent(new Event("input"));
    const v = document.querySelector('output[for="gaze-h"]').value;
    h.value = "0";
    h.dispatchEvent(new Event("input"));
    return v;
  });
  check(gazeShown === "12.5°", `moving the horizontal slider to 12.5 shows "${gazeShown}"`);
  check(/open/.test(sliders.closingLabel) && /open/.test(sliders.atOpen) && /shut|closed/.test(sliders.atShut),
    `the closing factor reads "${sliders.atOpen}" at 1 and "${sliders.atShut}" at 0 ("${sliders.closingLabel}")`);
  console.log(`info: frame time ${await page.evaluate(() => document.getElementById("frame-time").textContent)} ms on ${await page.evaluate(() => window.gazeskin.app.adapter_name())}`);
  // The whole face's framing shows the eyes smaller than the eye region's.
  const span = async () => page.evaluate(() => { const e = window.gazeskin.app.eye_pixels(); return Math.abs(e[2] - e[0]); });
  const closeUp = await span();
  await page.evaluate(() => window.gazeskin.app.set_framing("face"));
  const whole = await span();
  await page.evaluate(() => window.gazeskin.app.set_framing("eyes"));
  check(whole > 0 && whole < 0.8 * closeUp, `the eyes are ${whole.toFixed(0)} pixels apart framing the face, ${closeUp.toFixed(0)} close up`);
  // The drawing buffer follows the canvas's CSS size (device pixel ratio 1 here), halved on a software adapter.
  const size = await page.evaluate(() => {
    const c = document.getElementById("face");
    return { w: c.width, h: c.height, css: c.getBoundingClientRect().width, software: window.gazeskin.app.software() };
  });
  check(size.w === Math.round(size.css * (size.software ? 0.5 : 1)),
    `the canvas draws ${size.w} x ${size.h} at ${size.css} CSS pixels across (software adapter: ${size.software})`);

  // A reload is served from the caches: the content-addressed artifacts are immutable.
  await page.reload();
  await page.waitForFunction(() => window.gazeskin && window.gazeskin.ready, null, { timeout: 120000 });
  const fetched = await page.evaluate(() => performance.getEntriesByType("resource")
    .filter((e) => e.name.includes("/api/artifacts/")).map((e) => ({ name: e.name, transferSize: e.transferSize })));
  check(fetched.length >= 4 && fetched.every((e) => e.transferSize === 0),
    `a reload takes every artifact from a cache (the service worker's) (${fetched.length} artifacts, transferred ${fetched.map((e) => e.transferSize).join(",")})`);
  await framesAfter(5);

  // Gaze moves pixels in the eye region only.
  await moveTo(0.5, 0.45);
  await page.evaluate(() => window.gazeskin.snap("centre"));
  await shot("gaze-centre");
  await moveTo(0.02, 0.45);
  await page.evaluate(() => window.gazeskin.snap("left"));
  await shot("gaze-left");
  const d = await page.evaluate(() => window.gazeskin.compare("centre", "left"));
  check(d.inside > 300, `looking left changes ${d.inside} pixels in the eye region`);
  check(d.outside <= Math.max(20, d.inside * 0.01), `and ${d.outside} outside it (eye region ${JSON.stringify(d.region)})`);
  // The lash pass draws: blue lash pixels in the roles render, none with the lashes off; the lit frame
  // changes near the eyes when they go.
  // At full size (the automatic quality halves the canvas on a software adapter): a lash is a few pixels wide.
  const quality = async (q) => page.evaluate((q) => {
    const s = document.getElementById("quality");
    s.value = q;
    s.dispatchEvent(new Event("change"));
  }, q);
  await quality("high");
  await page.evaluate(() => window.gazeskin.app.set_shading("roles"));
  await framesAfter(3);
  await page.evaluate(() => window.gazeskin.snap("roles"));
  await page.evaluate(() => window.gazeskin.app.set_lashes(false));
  await framesAfter(3);
  await page.evaluate(() => window.gazeskin.snap("roles-no-lashes"));
  const lashPx = await page.evaluate(() => [window.gazeskin.countColor("roles", 0, 0, 255), window.gazeskin.countColor("roles-no-lashes", 0, 0, 255)]);
  check(lashPx[0] > 200 && lashPx[1] === 0, `the roles render shows ${lashPx[0]} lash pixels, ${lashPx[1]} with the lashes off`);
  await quality("auto");
  await page.evaluate(() => window.gazeskin.app.set_shading("lit"));
  await framesAfter(3);
  await page.evaluate(() => window.gazeskin.snap("lit-no-lashes"));
  await page.evaluate(() => window.gazeskin.app.set_lashes(true));
  await framesAfter(3);
  await page.evaluate(() => window.gazeskin.snap("lit-lashes"));
  await shot("lashes");
  const lashDiff = await page.evaluate(() => window.gazeskin.compare("lit-no-lashes", "lit-lashes"));
  check(lashDiff.inside > 200 && lashDiff.outside <= Math.max(20, lashDiff.inside * 0.01),
    `the lashes change ${lashDiff.inside} lit pixels in the eye region and ${lashDiff.outside} outside it`);
  // The scattering pass softens the skin's light: the frame changes with it off, on the skin only (the
  // eyes, lashes and background do not scatter).
  await page.evaluate(() => window.gazeskin.app.set_sss(false));
  await framesAfter(3);
  await page.evaluate(() => window.gazeskin.snap("lit-no-sss"));
  await page.evaluate(() => window.gazeskin.app.set_sss(true));
  await framesAfter(3);
  await page.evaluate(() => window.gazeskin.snap("lit-sss"));
  const sss = await page.evaluate(() => window.gazeskin.compare("lit-no-sss", "lit-sss", 1));
  check(sss.inside + sss.outside > 500, `subsurface scattering changes ${sss.inside + sss.outside} pixels of skin`);
  // Wrinkles: a frown (AU4) folds the glabella; without wrinkles it does not.
  await page.evaluate(() => window.gazeskin.app.set_wrinkles(false));
  await page.evaluate(() => window.gazeskin.app.set_au(4, 1.0));
  await framesAfter(3);
  await page.evaluate(() => window.gazeskin.snap("frown-smooth"));
  await page.evaluate(() => window.gazeskin.app.set_wrinkles(true));
  await framesAfter(3);
  await page.evaluate(() => window.gazeskin.snap("frown-wrinkled"));
  await shot("frown-wrinkles");
  const wr = await page.evaluate(() => window.gazeskin.compare("frown-smooth", "frown-wrinkled"));
  await page.evaluate(() => window.gazeskin.app.set_au(4, 0.0));
  check(wr.inside > 100 && wr.outside <= Math.max(20, wr.inside * 0.05),
    `the glabella's wrinkles change ${wr.inside} pixels in the eye region and ${wr.outside} outside it`);
  check(consoleErrors.length === 0, `no console errors (${consoleErrors.join(" | ")})`);

  // A first visit without parameters (a second tab) shows the ICT-FaceKit face, whole, with its painted
  // albedo: lips redder than the cheek, brows darker than the forehead.
  const tab = await context.newPage();
  await tab.goto(`${base}/?backend=${backend}`);
  await tab.waitForFunction(() => window.gazeskin && (window.gazeskin.ready || window.gazeskin.errors.length), null, { timeout: 300000 });
  const tabFrames = await tab.evaluate(() => window.gazeskin.frames);
  await tab.waitForFunction((s) => window.gazeskin.frames >= s, tabFrames + 5, { timeout: 60000 });
  await tab.evaluate(() => window.gazeskin.snap("face"));
  await tab.locator("#face").screenshot({ path: path.join(artifacts, `${backend}-face.png`) });
  const face = await tab.evaluate(() => {
    const g = window.gazeskin;
    const e = g.app.eye_pixels();
    const span = Math.abs(e[2] - e[0]);
    const [cx, cy] = [(e[0] + e[2]) / 2, (e[1] + e[3]) / 2];
    const box = (x, y, w, h) => g.meanColor("face", x - w, y - h, x + w, y + h);
    return { target: document.getElementById("target").value, span, errors: g.errors,
      lips: box(cx, cy + 1.1 * span, 0.12 * span, 0.02 * span), cheek: box(e[0], cy + 0.6 * span, 0.05 * span, 0.05 * span),
      brow: box(e[0], cy - 0.45 * span, 0.08 * span, 0.02 * span), forehead: box(cx, cy - 0.7 * span, 0.1 * span, 0.04 * span) };
  });
  await tab.close();
  const red = (c) => c[0] / Math.max(c[1], 1);
  const lum = (c) => c[0] + c[1] + c[2];
  const rgb = (c) => c.map((v) => v.toFixed(0)).join(",");
  check(face.target === "face" && face.errors.length === 0 && red(face.lips) > 1.08 * red(face.cheek) && lum(face.brow) < 0.85 * lum(face.forehead),
    `the first visit shows ${face.target}: lips ${rgb(face.lips)} against cheek ${rgb(face.cheek)}, brow ${rgb(face.brow)} against forehead ${rgb(face.forehead)} (eyes ${face.span.toFixed(0)} px apart) ${face.errors.join("; ")}`);

  // The server goes away; the page keeps animating offline.
  process.kill(serverPid, "SIGTERM");
  let down = false;
  for (let i = 0; i < 100 && !down; i++) {
    down = await page.evaluate(async (u) => { try { await fetch(u, { cache: "no-store" }); return false; } catch { return true; } }, `${base}/api/health`);
    if (!down) await new Promise((r) => setTimeout(r, 200));
  }
  check(down, "the server is stopped");
  // Frames keep coming: six more, however slowly a loaded machine draws them (up to 30 s).
  const before = await page.evaluate(() => window.gazeskin.frames);
  let after = before;
  for (let i = 0; i < 300 && after <= before + 5; i++) {
    await new Promise((r) => setTimeout(r, 100));
    after = await page.evaluate(() => window.gazeskin.frames);
  }
  check(after > before + 5, `frames keep coming with the server stopped (${before} -> ${after})`);
  await moveTo(0.98, 0.45);
  await page.evaluate(() => window.gazeskin.snap("right"));
  await shot("offline-gaze-right");
  const off = await page.evaluate(() => window.gazeskin.compare("left", "right"));
  check(off.inside > 300, `offline, looking right changes ${off.inside} pixels in the eye region`);
  // Every driver, from files, still offline: the face moves as the file says.
  // The range of the left eye's horizontal gaze over `seconds`, sampled every 100 ms; on a loaded machine
  // (fewer frames, so less animation time) it keeps sampling until the range reaches `minDeg`, up to four
  // times as long.
  const range = async (seconds, minDeg) => {
    const hs = [];
    const spread = () => Math.max(...hs) - Math.min(...hs);
    for (let i = 0; i < seconds * 40 && (i < seconds * 10 || spread() < minDeg); i++) {
      hs.push(await page.evaluate(() => window.gazeskin.gaze()[0] * 180 / Math.PI));
      await new Promise((r) => setTimeout(r, 100));
    }
    return spread();
  };
  const drive = async (value, files, what, minRangeDeg, seconds) => {
    await page.selectOption("#driver", value);
    for (const [input, file] of files) await page.setInputFiles(input, file);
    await page.waitForFunction((v) => window.gazeskin.driver === v || window.gazeskin.errors.length, value, { timeout: 30000 });
    await framesAfter(3);
    const f = await controlsFit();
    check(fits(f), `${what}: the controls still fit with the driver's inputs shown (${f.scroll} px in ${f.client})`);
    await page.evaluate(() => window.gazeskin.snap("driver-start"));
    const r = await range(seconds, minRangeDeg);
    await page.evaluate(() => window.gazeskin.snap("driver-end"));
    const px = await page.evaluate(() => window.gazeskin.compare("driver-start", "driver-end"));
    await shot(`driver-${value}`);
    await pageShot(`driver-${value}`);
    const driver = await page.evaluate(() => window.gazeskin.driver);
    check(driver === value && r >= minRangeDeg && px.inside > 0,
      `${what}: the driver is ${driver}, the left eye swept ${r.toFixed(1)} degrees (at least ${minRangeDeg}) and ${px.inside} eye-region pixels changed`);
  };
  // The sample cut-scene swings from 0 to +18 to -22 degrees in its first 4 s.
  await drive("cutscene", [["#file-cutscene", path.join(staticDir, "samples/cutscene.json")]], "cut-scene", 15, 4);
  const curves = await page.evaluate(() => JSON.parse(window.gazeskin.app.cutscene_curves()));
  check(curves && curves.curves.length >= 2 && curves.time_s >= 0, `the cut-scene's curves are drawn (${curves && curves.curves.length} curves, playhead at ${curves && curves.time_s.toFixed(2)} s)`);
  // Its legend names each curve in the curve's colour, in the page's own text, and a time axis in seconds
  // spans the clip.
  const key = await page.evaluate(() => {
    const box = document.getElementById("overlay-box");
    const keys = [...document.querySelectorAll("#overlay-legend .key")];
    return { shown: !box.hidden, names: keys.map((k) => k.textContent), swatches: new Set(keys.map((k) => k.style.getPropertyValue("--swatch"))).size,
      fontPx: keys.length ? parseFloat(getComputedStyle(keys[0]).fontSize) : 0, ticks: window.gazeskin.overlayTicks || [] };
  });
  const names = curves ? curves.curves.map((c) => c.name) : [];
  const lastTick = parseFloat(key.ticks[key.ticks.length - 1]);
  check(key.shown && key.names.join() === names.join() && key.swatches === Math.min(names.length, 8) && key.fontPx >= 12,
    `the cut-scene's legend names its ${key.names.length} curves (${key.names.join(", ")}) in ${key.swatches} colours at ${key.fontPx} px`);
  check(key.ticks.length >= 4 && key.ticks[0] === "0 s" && lastTick <= curves.duration_s && lastTick >= curves.duration_s / 2,
    `a time axis spans the ${curves.duration_s} s clip (ticks ${key.ticks.join(", ")})`);
  // Lund 2013: a viewer's saccades across the Rome image (several degrees within two seconds).
  const lund = path.join(dataDir, "gaze/lund2013");
  await drive("tracker", [["#file-stimulus", path.join(lund, "Rome1024x768.png")], ["#file-tracker", path.join(lund, "UH21_img_Rome_labelled_RA.csv")]], "eye tracker", 2, 3);
  const px = await page.evaluate(() => window.gazeskin.app.tracker_pixel());
  check(px.length === 2 && px[0] >= 0 && px[0] <= 1024 && px[1] >= 0 && px[1] <= 768, `the tracker's gaze point lies on the stimulus (${px.map((v) => v.toFixed(0)).join(", ")})`);
  // Live Link Face: the actor's eyes move by a degree or more within its 5 s.
  await drive("livelink", [["#file-livelink", path.join(dataDir, "capture/livelink-jmtechart/MySlate_3_Jason_Millers_iPhone.csv")]], "Live Link", 1, 4);
  // Its overlay draws the take's eye and blink channels as curves with a playhead (not an empty box).
  const ll = await page.evaluate(() => {
    const o = document.getElementById("overlay");
    const px = o.getContext("2d").getImageData(0, 0, o.width, o.height).data;
    let lit = 0;
    for (let k = 0; k < px.length; k += 4) if (px[k] + px[k + 1] + px[k + 2] > 60) lit++;
    const c = JSON.parse(window.gazeskin.app.live_link_curves());
    return { shown: !document.getElementById("overlay-box").hidden, lit, curves: c ? c.curves.map((k) => `${k.name} (${k.points.length})`) : [],
      keys: document.querySelectorAll("#overlay-legend .key").length, time: c ? c.time_s : -1, duration: c ? c.duration_s : 0 };
  });
  check(ll.shown && ll.curves.length === 6 && ll.keys === 6 && ll.lit > 1000 && ll.time >= 0 && ll.time <= ll.duration,
    `the Live Link overlay draws ${ll.curves.join(", ")} with ${ll.keys} legend keys (${ll.lit} lit pixels, playhead at ${ll.time.toFixed(2)} of ${ll.duration.toFixed(2)} s)`);
  // Saliency of an image: winner-take-all with inhibition of return moves the eyes between salient spots.
  await drive("saliency", [["#file-saliency", path.join(lund, "konijntjes1024x768.png")]], "saliency", 2, 4);
  const map = await page.evaluate(() => window.gazeskin.app.saliency_map_size());
  check(map.length === 2 && map[0] > 0, `the saliency map is shown (${map.join("x")})`);
  // The map is drawn in a colour map over the image dimmed to grey: its most salient place in the map's top
  // colour, the corner (the map fades out at the border) in grey, whatever the image's colours.
  const colours = await page.evaluate(() => {
    const g = window.gazeskin;
    const [mw, mh] = g.app.saliency_map_size();
    const m = g.app.saliency_map();
    let best = 0;
    for (let i = 0; i < m.length; i++) if (m[i] > m[best]) best = i;
    const o = document.getElementById("overlay");
    const px = (fx, fy) => [...o.getContext("2d").getImageData(Math.floor(fx * o.width), Math.floor(fy * o.height), 1, 1).data.slice(0, 3)];
    return { top: px(((best % mw) + 0.5) / mw, (Math.floor(best / mw) + 0.5) / mh), want: g.saliencyColor(m[best]), value: m[best],
      corner: px(0.01, 0.02), cornerValue: m[mw * Math.floor(0.02 * mh) + Math.floor(0.01 * mw)] };
  });
  const near = (a, b, tol) => a.every((v, i) => Math.abs(v - b[i]) <= tol);
  const grey = (c) => Math.max(...c) - Math.min(...c) <= 6;
  // 30 per channel: the map is scaled up to the overlay with bilinear filtering, which blends the peak's
  // colour with its neighbours'.
  // At most 8 of 255 at the corner: drawn with an alpha of 20, it leaves the grey within 6 levels.
  check(colours.value > 100 && near(colours.top, colours.want, 30) && colours.cornerValue <= 8 && grey(colours.corner),
    `the saliency map's peak (${colours.value}) shows in the colour map's ${colours.want.join(",")} (drawn ${colours.top.join(",")}), its corner (${colours.cornerValue}) in grey (${colours.corner.join(",")})`);
  const errs = await page.evaluate(() => window.gazeskin.errors);
  check(errs.length === 0, `no errors while offline (${errs.join(" | ")})`);
  // A video Chromium cannot play (AVI/XviD) says what to use instead and stops the driver that played before
  // it (the saliency of the image above).
  await page.setInputFiles("#file-saliency", { name: "clip.avi", mimeType: "video/x-msvideo",
    buffer: Buffer.concat([Buffer.from("RIFF"), Buffer.alloc(4), Buffer.from("AVI LIST"), Buffer.alloc(500)]) });
  await page.waitForFunction(() => window.gazeskin.driver === "interactive", null, { timeout: 30000 });
  await framesAfter(2);
  await pageShot("avi");
  const avi = await page.evaluate(() => ({ status: document.getElementById("driver-status").textContent, driver: window.gazeskin.app.driver_name(),
    overlay: !document.getElementById("overlay-box").hidden }));
  check(avi.driver === "interactive" && /MP4/.test(avi.status) && /WebM/.test(avi.status) && !avi.overlay,
    `an AVI video stops the saliency driver (now ${avi.driver}, overlay shown: ${avi.overlay}) and says "${avi.status}"`);

  // A reload with the server stopped: the service worker answers with the page, the wasm, the API's JSON,
  // the model and the textures it kept, the page says it is offline, and the face animates.
  await page.reload();
  await page.waitForFunction(() => window.gazeskin && (window.gazeskin.ready || window.gazeskin.errors.length), null, { timeout: 120000 });
  const re = await page.evaluate(() => ({ ready: window.gazeskin.ready, errors: window.gazeskin.errors, offline: window.gazeskin.offline,
    status: document.getElementById("status").textContent }));
  check(re.ready && re.offline && re.status.includes("offline"),
    `a reload with the server stopped loads (ready ${re.ready}; status "${re.status}") ${re.errors.join("; ")}`);
  await framesAfter(5);
  await moveTo(0.5, 0.45);
  await page.evaluate(() => window.gazeskin.snap("offline-centre"));
  await moveTo(0.02, 0.45);
  await page.evaluate(() => window.gazeskin.snap("offline-left"));
  await shot("offline-reload");
  const reloaded = await page.evaluate(() => window.gazeskin.compare("offline-centre", "offline-left"));
  check(reloaded.inside > 300, `after the offline reload the face draws and looking left changes ${reloaded.inside} eye-region pixels`);
  // The sample cut-scene comes from the worker's cache too.
  await page.selectOption("#driver", "cutscene");
  await page.click("#sample-cutscene");
  await page.waitForFunction(() => window.gazeskin.driver === "cutscene" || window.gazeskin.errors.length, null, { timeout: 30000 });
  const sample = await page.evaluate(() => ({ driver: window.gazeskin.driver, errors: window.gazeskin.errors }));
  check(sample.driver === "cutscene" && sample.errors.length === 0, `offline, "play the sample" plays the cut-scene (${sample.driver}) ${sample.errors.join("; ")}`);

} catch (e) {
  check(false, `exception: ${e.stack || e}`);
  await page.screenshot({ path: path.join(artifacts, `${backend}-failure.png`) }).catch(() => {});
} finally {
  await context.close();
  fs.rmSync(userDataDir, { recursive: true, force: true });
}
console.log(failures ? `${failures} browser checks failed` : `all browser checks passed (${backend})`);
process.exit(failures ? 1 : 0);
