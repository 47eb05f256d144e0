// The playground's wiring: gallery -> editor -> /v1/mesh (or /v1/jobs past a resolution) ->
// viewer and stats; download buttons; the API key field; mesh files (button or drop) -> /v1/assets. The page's state is mirrored on
// <body data-state="busy|done|error" data-results="n"> so that people and tests can tell.

import * as api from "./api.js";
import { Editor, pretty } from "./editor.js";
import { Viewer } from "./viewer.js";

const $ = (id) => document.getElementById(id);
const AUTO_DELAY_MS = 500;

const editor = new Editor({ source: $("source"), backdrop: $("backdrop"), gutter: $("gutter"), list: $("errors"),
                            kind: $("doc-kind") });
const viewer = new Viewer($("canvas"));
let cfg = null;
let running = null; // AbortController of the request in flight
let results = 0;
let example = "scene";
let frameNext = true;
let timer = null;

function setState(state, message = "") {
  document.body.dataset.state = state;
  $("status").textContent = message;
  $("status").className = state;
}

function resolution() {
  const value = Math.round(Number($("resolution").value));
  return Number.isFinite(value) ? value : cfg.start_resolution;
}

function setResolution(value) {
  const v = Math.max(2, Math.min(cfg.max_resolution, Math.round(value)));
  $("resolution").value = v;
  $("resolution-range").value = v;
  const viaJobs = v >= cfg.job_resolution;
  $("path-note").textContent = viaJobs ? "long: runs as a job" : "";
  $("path-note").title = `at resolution ${cfg.job_resolution} or more the mesh is made by POST /v1/jobs`;
}

function body(format) {
  const request = editor.request();
  if (!request) return null;
  return { ...request, resolution: resolution(), format };
}

// The file for `format`, through /v1/mesh or (long work) /v1/jobs with the progress bar.
async function fetchMesh(format, signal) {
  const request = body(format);
  if (request.resolution < cfg.job_resolution) return api.mesh(request, { signal });
  $("job").hidden = false;
  $("progress").value = 0;
  try {
    return await api.job(request, {
      signal,
      onProgress: (fraction, status, id) => {
        $("progress").value = fraction;
        $("job-text").textContent = `job ${id.slice(0, 8)}… ${status} ${Math.round(fraction * 100)}%`;
      },
    });
  } finally {
    $("job").dataset.last = $("job-text").textContent;
    $("job").hidden = true;
  }
}

function showProblem(err) {
  if (!(err instanceof api.ApiError)) {
    setState("error", String(err.message || err));
    return;
  }
  const problem = err.problem;
  const errors = Array.isArray(problem.errors) ? problem.errors : [];
  editor.show(errors.map((e) => ({ pointer: e.pointer ?? "", message: e.message ?? "" })));
  if (document.activeElement !== $("source")) editor.reveal(); // never jump while the user types
  if (err.status === 401) $("key-box").hidden = false;
  setState("error", `${err.status} ${problem.title || ""}: ${problem.detail || ""}`);
}

function showStats(file, started) {
  $("vertices").textContent = file.vertices.toLocaleString("en");
  $("triangles").textContent = file.triangles.toLocaleString("en");
  $("elapsed").textContent = `${Math.round(performance.now() - started)} ms` + (file.cache ? ` (cache ${file.cache})` : "");
  $("timing").tBodies[0].replaceChildren(...file.timings.map((t) => {
    const tr = document.createElement("tr");
    tr.innerHTML = "<td></td><td></td>";
    tr.cells[0].textContent = t.desc ? `${t.name} (${t.desc})` : t.name;
    tr.cells[1].textContent = t.ms === null ? "" : t.ms.toFixed(1);
    return tr;
  }));
}

async function run() {
  clearTimeout(timer);
  if (!editor.refresh()) {
    if (document.activeElement !== $("source")) editor.reveal(); // never jump while the user types
    setState("error", "the JSON does not parse: see the marked line");
    return;
  }
  if (!editor.request()?.scene) {
    editor.show([{ pointer: "/scene", message: "the request needs a \"scene\" (or write a bare node with a \"type\")" }]);
    setState("error", "no scene");
    return;
  }
  running?.abort(); // a superseded mesh request is dropped (the server frees its worker), a job deleted
  const controller = new AbortController();
  running = controller;
  const started = performance.now();
  setState("busy", "meshing…");
  try {
    const file = await fetchMesh("glb", controller.signal);
    if (controller.signal.aborted) return;
    await viewer.show(file.bytes, { frame: frameNext });
    frameNext = false;
    editor.show([]);
    showStats(file, started);
    results += 1;
    document.body.dataset.results = results;
    setState("done", "");
  } catch (err) {
    if (controller.signal.aborted) return;
    showProblem(err);
  } finally {
    if (running === controller) running = null;
  }
}

async function download(format, button) {
  if (!editor.refresh() || !editor.request()?.scene) return;
  button.disabled = true;
  try {
    const file = await fetchMesh(format, undefined);
    const url = URL.createObjectURL(new Blob([file.bytes], { type: file.type }));
    const a = document.createElement("a");
    a.href = url;
    a.download = `${example}.${format}`;
    document.body.append(a);
    a.click();
    a.remove();
    setTimeout(() => URL.revokeObjectURL(url), 10_000);
  } catch (err) {
    showProblem(err);
  } finally {
    button.disabled = false;
  }
}

function load(entry) {
  example = entry.name;
  const { resolution: res, ...request } = entry.request;
  const keys = Object.keys(request);
  const doc = keys.length === 1 && keys[0] === "scene" ? request.scene : request;
  editor.text = pretty(doc);
  setResolution(res ?? cfg.start_resolution);
  for (const b of $("gallery").children) b.classList.toggle("current", b.dataset.name === entry.name);
  frameNext = true;
  run();
}

// A mesh file (the button, or dropped anywhere on the page) is uploaded to /v1/assets and becomes
// {"type": "mesh", "asset": id}: it replaces the scene (what dropping a file means: show me this),
// or, with "add" checked, joins the current scene in a union (the request's other keys are kept).
function mediaTypeOf(name) {
  const ext = name.toLowerCase().split(".").pop();
  return Object.entries(cfg.asset_media_types).find(([, format]) => format === ext)?.[0] ?? null;
}

async function uploadMesh(file) {
  const media = mediaTypeOf(file.name);
  const known = Object.values(cfg.asset_media_types).map((f) => `.${f}`).join(", ");
  if (!media) {
    setState("error", `${file.name}: not a mesh file this server reads (${known})`);
    return;
  }
  setState("busy", `uploading ${file.name}…`);
  let asset;
  try {
    asset = await api.uploadAsset(file, media);
  } catch (err) {
    if (err instanceof api.ApiError) {
      if (err.status === 401) $("key-box").hidden = false;
      setState("error", `${file.name}: ${err.status} ${err.problem.title || ""}: ${err.problem.detail || ""}`);
    } else {
      setState("error", `${file.name}: ${err.message || err}`);
    }
    return;
  }
  const node = { type: "mesh", asset: asset.id };
  const current = editor.refresh() ? editor.request() : null;
  let doc = node;
  if ($("mesh-add").checked && current?.scene) {
    const scene = { type: "union", children: [current.scene, node] };
    doc = editor.parsed.prefix ? scene : { ...current, scene };
  }
  editor.text = pretty(doc);
  $("asset-note").textContent = `${file.name}: ${asset.triangles.toLocaleString("en")} triangles, ` +
    (asset.closed ? `closed, volume ${asset.volume.toPrecision(4)}`
      : "open (its inside: where the winding number is above ½)");
  example = file.name.replace(/\.[^.]*$/, "") || "mesh";
  for (const b of $("gallery").children) b.classList.remove("current");
  frameNext = true;
  run();
}

function acceptDrops() {
  let depth = 0;
  const files = (e) => Array.from(e.dataTransfer?.types || []).includes("Files");
  document.addEventListener("dragenter", (e) => {
    if (!files(e)) return;
    e.preventDefault();
    depth += 1;
    $("drop").hidden = false;
  });
  document.addEventListener("dragover", (e) => {
    if (!files(e)) return;
    e.preventDefault();
    e.dataTransfer.dropEffect = "copy";
  });
  document.addEventListener("dragleave", (e) => {
    if (!files(e)) return;
    depth = Math.max(0, depth - 1);
    if (!depth) $("drop").hidden = true;
  });
  document.addEventListener("drop", (e) => {
    if (!files(e)) return;
    e.preventDefault();
    depth = 0;
    $("drop").hidden = true;
    const file = e.dataTransfer.files[0];
    if (file) uploadMesh(file);
  });
  $("mesh-file").addEventListener("change", () => {
    const file = $("mesh-file").files[0];
    $("mesh-file").value = "";
    if (file) uploadMesh(file);
  });
}

function schedule() {
  clearTimeout(timer);
  if ($("auto").checked) timer = setTimeout(run, AUTO_DELAY_MS);
}

async function start() {
  try {
    cfg = await api.config();
  } catch (err) {
    setState("error", `cannot read /playground/config.json: ${err.message}`);
    return;
  }
  $("resolution").max = cfg.max_resolution;
  $("resolution-range").max = cfg.max_resolution;
  $("key-box").hidden = !cfg.api_key_required;
  $("api-key").value = api.apiKey.get();
  $("api-key").addEventListener("change", () => { api.apiKey.set($("api-key").value.trim()); run(); });
  for (const entry of cfg.examples) {
    const b = document.createElement("button");
    b.textContent = entry.summary;
    b.title = entry.description;
    b.dataset.name = entry.name;
    b.addEventListener("click", () => load(entry));
    $("gallery").append(b);
  }
  for (const format of cfg.formats) {
    const b = document.createElement("button");
    b.textContent = format;
    b.dataset.format = format;
    b.addEventListener("click", () => download(format, b));
    $("downloads").append(b);
  }
  $("source").addEventListener("input", schedule);
  window.addEventListener("pagehide", () => running?.abort()); // leaving the page cancels its job
  $("source").addEventListener("keydown", (e) => { if (e.key === "Enter" && (e.ctrlKey || e.metaKey)) run(); });
  $("run").addEventListener("click", run);
  $("resolution-range").addEventListener("input", () => setResolution(Number($("resolution-range").value)));
  $("resolution-range").addEventListener("change", run);
  $("resolution").addEventListener("change", () => { setResolution(resolution()); run(); });
  $("wireframe").addEventListener("change", () => { viewer.wireframe = $("wireframe").checked; });
  $("reset-view").addEventListener("click", () => viewer.frame());
  acceptDrops();
  const first = cfg.examples.find((e) => e.name === cfg.default_example) || cfg.examples[0];
  if (first) load(first);
  else {
    editor.text = pretty({ type: "sphere", radius: 1 });
    setResolution(cfg.start_resolution);
    run();
  }
}

start();
