// The playground's wiring: gallery -> editor -> /v1/mesh (or /v1/jobs past a resolution) ->
// viewer and stats; download buttons; the API key field; mesh files (button or drop) -> /v1/assets. The page's state is mirrored on
// <body data-state="busy|done|error" data-results="n"> so that people and tests can tell.
// The view asks for meshopt-compressed GLB; the mesh options are controls; the text, resolution
// and options live in the URL fragment (link.js), so a reload or a copied link reopens them.

import * as api from "./api.js";
import { Editor, pretty } from "./editor.js";
import * as link from "./link.js";
import { meshoptReady, Viewer } from "./viewer.js";

let viewCompression = "meshopt"; // what the view downloads: about 8x smaller than plain GLB
const GLTF = new Set(["glb", "gltf"]);

const $ = (id) => document.getElementById(id);
const AUTO_DELAY_MS = 500;

const editor = new Editor({ source: $("source"), backdrop: $("backdrop"), gutter: $("gutter"), list: $("errors"),
                            kind: $("doc-kind") });
const viewer = new Viewer($("canvas"));
let cfg = null;
let running = null; // AbortController of the request in flight
let results = 0;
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

// The option controls that differ from their defaults, as request keys (they override the text's).
function options() {
  const out = {};
  if ($("opt-booleans").value !== "field") out.booleans = $("opt-booleans").value;
  const decimate = $("opt-decimate").value.trim();
  if (decimate !== "") out.decimate = Number(decimate);
  const smooth = $("opt-smooth").value.trim();
  if (smooth !== "") out.smooth = Math.round(Number(smooth));
  const extractor = cfg.mesh_options?.extractor;
  if (extractor && $("opt-extractor").value !== extractor.default) out.extractor = $("opt-extractor").value;
  return out;
}

function body(format, compression = "none") {
  const request = editor.request();
  if (!request) return null;
  const out = { ...request, ...options(), resolution: resolution(), format };
  if (GLTF.has(format) && compression !== "none") out.compression = compression;
  return out;
}

// What a link to this page keeps: the text as typed, the resolution, every control.
function linkState() {
  const controls = {};
  for (const id of ["opt-booleans", "opt-decimate", "opt-smooth", "opt-extractor", "opt-compression", "shading"]) {
    controls[id] = $(id).value;
  }
  return { text: editor.text, resolution: resolution(), controls };
}

function applyLinkState(state) {
  editor.text = state.text;
  setResolution(Number(state.resolution) || cfg.start_resolution);
  for (const [id, value] of Object.entries(state.controls || {})) {
    const control = $(id);
    if (control && (control.tagName !== "SELECT" || [...control.options].some((o) => o.value === value))) {
      control.value = value;
    }
  }
  viewer.setShading($("shading").value);
}

function saveLink() {
  link.save(linkState()).catch(() => {}); // a browser without CompressionStream keeps no link
}

// The file's name: the scene root's "name", else "scene" (never a gallery entry edited away).
function fileName(format) {
  const name = String(editor.request()?.scene?.name || "scene").replace(/[^\w.-]+/g, "_").slice(0, 80) || "scene";
  return `${name}.${format}`;
}

// The file for `format`, through /v1/mesh or (long work) /v1/jobs with the progress bar.
async function fetchMesh(format, signal, compression = "none") {
  const request = body(format, compression);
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

function markStale() {
  viewer.stale = document.body.dataset.results > 0; // nothing shown yet: nothing to call stale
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
  saveLink();
  if (!editor.refresh()) {
    if (document.activeElement !== $("source")) editor.reveal(); // never jump while the user types
    setState("error", "the JSON does not parse: see the marked line");
    markStale();
    return;
  }
  if (!editor.request()?.scene) {
    editor.show([{ pointer: "/scene", message: "the request needs a \"scene\" (or write a bare node with a \"type\")" }]);
    setState("error", "no scene");
    markStale();
    return;
  }
  running?.abort(); // a superseded mesh request is dropped (the server frees its worker), a job deleted
  const controller = new AbortController();
  running = controller;
  const started = performance.now();
  setState("busy", "meshing…");
  try {
    const file = await fetchMesh("glb", controller.signal, viewCompression);
    if (controller.signal.aborted) return;
    await viewer.show(file.bytes, { frame: frameNext });
    viewer.stale = false;
    $("shading").disabled = !viewer.hasColors;
    frameNext = false;
    editor.show([]);
    showStats(file, started);
    results += 1;
    document.body.dataset.results = results;
    setState("done", "");
  } catch (err) {
    if (controller.signal.aborted) return;
    showProblem(err);
    markStale();
  } finally {
    if (running === controller) running = null;
  }
}

async function download(format, button) {
  if (!editor.refresh() || !editor.request()?.scene) return;
  button.disabled = true;
  try {
    const file = await fetchMesh(format, undefined, $("opt-compression").value);
    const url = URL.createObjectURL(new Blob([file.bytes], { type: file.type }));
    const a = document.createElement("a");
    a.href = url;
    a.download = fileName(format);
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

let loaded = null; // the text a gallery click last put in the editor: anything else is the user's

function load(entry) {
  const { resolution: res, ...request } = entry.request;
  const keys = Object.keys(request);
  const doc = keys.length === 1 && keys[0] === "scene" ? request.scene : request;
  const edited = editor.text.trim() !== "" && editor.text !== loaded;
  editor.replace(pretty(doc)); // undoable: Ctrl+Z in the editor brings the edits back
  loaded = editor.text;
  $("asset-note").textContent = edited ? "your edits were replaced: Ctrl+Z in the editor brings them back" : "";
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
  editor.replace(pretty(doc));
  $("asset-note").textContent = `${file.name}: ${asset.triangles.toLocaleString("en")} triangles, ` +
    (asset.closed ? `closed, volume ${asset.volume.toPrecision(4)}`
      : "open (its inside: where the winding number is above ½)");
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

// The selects' choices from the server (config.json's mesh_options): booleans, compression and,
// where the server has it, extractor.
function fillOptions() {
  const choices = cfg.mesh_options || {};
  for (const [name, id] of [["booleans", "opt-booleans"], ["compression", "opt-compression"], ["extractor", "opt-extractor"]]) {
    const option = choices[name];
    if (!option) continue;
    $(id).replaceChildren(...option.choices.map((value) => new Option(value, value, false, value === option.default)));
  }
  $("opt-extractor-box").hidden = !choices.extractor;
}

// The catalogue with the API key: fetched with the key's header and shown as a JSON document
// (a plain link cannot send the header, and the server answers it 401).
async function openCatalogue(e) {
  if (!api.apiKey.get()) return; // no key: the plain link works
  e.preventDefault();
  const tab = window.open("", "_blank");
  try {
    const text = await api.catalogue();
    const url = URL.createObjectURL(new Blob([text], { type: "application/json" }));
    if (tab) tab.location.href = url;
    else location.href = url;
    setTimeout(() => URL.revokeObjectURL(url), 60_000);
  } catch (err) {
    tab?.close();
    showProblem(err);
  }
}

function schedule() {
  clearTimeout(timer);
  saveLink(); // every keystroke is in the link: a reload keeps it even before it is meshed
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
  $("shading").addEventListener("change", () => { viewer.setShading($("shading").value); saveLink(); });
  fillOptions();
  for (const id of ["opt-booleans", "opt-decimate", "opt-smooth", "opt-extractor"]) $(id).addEventListener("change", run);
  $("opt-compression").addEventListener("change", saveLink);
  $("nodes-link").addEventListener("click", openCatalogue);
  $("reset-view").addEventListener("click", () => viewer.frame());
  acceptDrops();
  if (!(await meshoptReady)) viewCompression = "none";
  const saved = await link.decode(location.hash);
  if (saved) {
    applyLinkState(saved);
    run();
    return;
  }
  const first = cfg.examples.find((e) => e.name === cfg.default_example) || cfg.examples[0];
  if (first) load(first);
  else {
    editor.text = pretty({ type: "sphere", radius: 1 });
    setResolution(cfg.start_resolution);
    run();
  }
}

start();
