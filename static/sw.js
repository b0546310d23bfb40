// sw.js: the page's service worker, so a reload works with the server stopped. app.js registers it and waits
// until it controls the page before it loads the wasm and downloads anything, so everything the first visit
// fetches passes through here once:
// - /api/artifacts/{hash}/{name} (models, maps, textures: content-addressed, immutable): cache first, kept
//   forever in ARTIFACTS;
// - every other GET of this origin (the page, app.js, the wasm, the samples, the API's JSON descriptions):
//   network first, a copy kept in SHELL; when the network fails, the copy, marked with the header
//   `x-gazeskin-offline: 1` so the page can say it is offline.
// Not handled (the browser does them as usual): other origins, non-GET requests, byte ranges, event streams,
// the health check and requests made with `cache: "no-store"`.
// The files the page loaded before this worker took over (the page, app.js, app.css, the wasm's JavaScript)
// and the samples are put in SHELL at install, from the HTTP cache where the page left them.

const SHELL = "gazeskin-shell-v1";
const ARTIFACTS = "gazeskin-artifacts-v1";
const PRECACHE = ["./", "app.js", "app.css", "pkg/gazeskin_client.js", "samples/cutscene.json"];

self.addEventListener("install", (event) => {
  event.waitUntil((async () => {
    const cache = await caches.open(SHELL);
    // force-cache: take what the page just loaded from the HTTP cache instead of downloading it again.
    await Promise.all(PRECACHE.map(async (path) => {
      const r = await fetch(new Request(path, { cache: "force-cache" }));
      if (r.ok) await cache.put(path, r);
    }));
    await self.skipWaiting();
  })());
});

self.addEventListener("activate", (event) => {
  event.waitUntil((async () => {
    for (const name of await caches.keys()) {
      if (name !== SHELL && name !== ARTIFACTS) await caches.delete(name);
    }
    await self.clients.claim();
  })());
});

function offline(cached) {
  const headers = new Headers(cached.headers);
  headers.set("x-gazeskin-offline", "1");
  return new Response(cached.body, { status: cached.status, statusText: cached.statusText, headers });
}

async function artifact(request) {
  const cache = await caches.open(ARTIFACTS);
  const hit = await cache.match(request);
  if (hit) return hit;
  const r = await fetch(request);
  if (r.ok) await cache.put(request, r.clone());
  return r;
}

async function networkFirst(request) {
  const cache = await caches.open(SHELL);
  try {
    const r = await fetch(request);
    if (r.ok) await cache.put(request, r.clone());
    return r;
  } catch (e) {
    // A reload with a query (?backend=webgl2) finds the page stored without one.
    const hit = await cache.match(request) || (request.mode === "navigate" && await cache.match(request, { ignoreSearch: true }));
    if (hit) return offline(hit);
    throw e;
  }
}

self.addEventListener("fetch", (event) => {
  const request = event.request;
  const url = new URL(request.url);
  if (request.method !== "GET" || url.origin !== self.location.origin || request.headers.has("range")) return;
  // Live answers only: event streams, the health check, and whatever asks not to be stored.
  if (url.pathname.endsWith("/events") || url.pathname === "/api/health" || request.cache === "no-store") return;
  event.respondWith(url.pathname.startsWith("/api/artifacts/") ? artifact(request) : networkFirst(request));
});
