// perf.mjs: frame intervals of the page in headless Chromium for a few renderer settings (a diagnostic, not
// a test). BASE=http://127.0.0.1:PORT BACKEND=webgl2|webgpu [TARGET=face|head|ID] node perf.mjs
import { chromium } from "playwright-core";
import fs from "node:fs";
import os from "node:os";
import path from "node:path";

const base = process.env.BASE;
const backend = process.env.BACKEND || "webgl2";
const baseFlags = ["--no-sandbox", "--disable-quic", "--no-first-run", "--disable-background-networking",
  "--disable-component-update", "--disable-sync"];
const gpuFlags = backend === "webgpu"
  ? ["--enable-unsafe-webgpu", "--enable-features=Vulkan", "--use-vulkan=swiftshader", "--use-angle=swiftshader"]
  : ["--disable-gpu"];
const context = await chromium.launchPersistentContext(fs.mkdtempSync(path.join(os.tmpdir(), "gazeskin-perf-")), {
  executablePath: process.env.CHROMIUM || "/usr/bin/chromium", headless: true,
  args: [...baseFlags, ...gpuFlags], viewport: { width: 1600, height: 900 },
});
const page = context.pages()[0] || (await context.newPage());
const target = process.env.TARGET;
await page.goto(`${base}/?backend=${backend}${target ? `&target=${encodeURIComponent(target)}` : ""}`);
await page.waitForFunction(() => window.gazeskin && window.gazeskin.ready, null, { timeout: 300000 });
const interval = async (n) => page.evaluate(async (n) => {
  const t = [];
  for (let i = 0; i < n; i++) t.push(await new Promise((r) => requestAnimationFrame(r)));
  return (t[t.length - 1] - t[0]) / (n - 1);
}, n);
await interval(5);
console.log(`as loaded: ${(await interval(8)).toFixed(1)} ms per frame`);
const settings = [
  ["lit, lashes, SSS, wrinkles (a frown)", () => { window.gazeskin.app.set_shading("lit"); window.gazeskin.app.set_lashes(true); window.gazeskin.app.set_au(4, 1.0); }],
  ["lit, lashes, no wrinkles", () => { window.gazeskin.app.set_wrinkles(false); }],
  ["lit, lashes, no SSS", () => { window.gazeskin.app.set_sss(false); }],
  ["lit, no lashes, no SSS", () => { window.gazeskin.app.set_lashes(false); }],
  ["roles (no lighting, no eye material), no lashes", () => { window.gazeskin.app.set_shading("roles"); }],
];
console.log(`canvas: ${await page.evaluate(() => { const c = document.getElementById("face"); return `${c.width} x ${c.height}`; })}`);
console.log(`adapter: ${await page.evaluate(() => window.gazeskin.app.adapter_name ? window.gazeskin.app.adapter_name() : "(not reported by this build)")}`);
for (const [label, f] of settings) {
  try { await page.evaluate(f); } catch { console.log(`${label}: not in this build`); continue; }
  await interval(3);
  console.log(`${label}: ${(await interval(8)).toFixed(1)} ms per frame`);
}
await context.close();
