// Calls to this server only (relative URLs): /v1/mesh, or /v1/jobs + polling for long work;
// /v1/assets for an uploaded mesh file.
// Every answer that is not a file becomes an ApiError carrying the problem+json body.

const KEY = "sdf-playground-api-key";
const POLL_MS = 200;

export class ApiError extends Error {
  constructor(status, problem) {
    super(problem?.detail || `HTTP ${status}`);
    this.status = status;
    this.problem = problem || {};
  }
}

export const apiKey = {
  get: () => localStorage.getItem(KEY) || "",
  set: (value) => (value ? localStorage.setItem(KEY, value) : localStorage.removeItem(KEY)),
};

function headers(json = true) {
  const out = json ? { "Content-Type": "application/json" } : {};
  const key = apiKey.get();
  if (key) out["X-API-Key"] = key;
  return out;
}

async function problemOf(response) {
  const type = response.headers.get("Content-Type") || "";
  if (type.includes("json")) {
    try { return await response.json(); } catch { /* fall through */ }
  }
  return { title: response.statusText, detail: `HTTP ${response.status} ${response.statusText}` };
}

async function call(url, options) {
  const response = await fetch(url, options);
  if (!response.ok) throw new ApiError(response.status, await problemOf(response));
  return response;
}

// "mesh;dur=12.3, export;desc=x;dur=1" -> [{name, desc, ms}]
export function serverTiming(header) {
  if (!header) return [];
  return header.split(",").map((part) => {
    const [name, ...params] = part.trim().split(";");
    const entry = { name: name.trim(), desc: "", ms: null };
    for (const p of params) {
      const [k, v = ""] = p.trim().split("=");
      if (k === "dur") entry.ms = Number(v);
      if (k === "desc") entry.desc = v.replace(/^"|"$/g, "");
    }
    return entry;
  }).filter((e) => e.name);
}

async function asFile(response) {
  return {
    bytes: await response.arrayBuffer(),
    type: response.headers.get("Content-Type"),
    vertices: Number(response.headers.get("X-Mesh-Vertices")),
    triangles: Number(response.headers.get("X-Mesh-Triangles")),
    cache: response.headers.get("X-Cache"),
    timings: serverTiming(response.headers.get("Server-Timing")),
  };
}

// GET /v1/nodes with the API key: the catalogue's JSON text.
export async function catalogue() {
  return (await call("/v1/nodes", { headers: headers(false) })).text();
}

export async function config() {
  return (await call("/playground/config.json", { headers: headers(false) })).json();
}

export async function mesh(body, { signal } = {}) {
  const response = await call("/v1/mesh", { method: "POST", headers: headers(), body: JSON.stringify(body), signal });
  return asFile(response);
}

const sleep = (ms, signal) => new Promise((resolve, reject) => {
  const timer = setTimeout(resolve, ms);
  signal?.addEventListener("abort", () => { clearTimeout(timer); reject(signal.reason); }, { once: true });
});

// DELETE a job that is no longer wanted (its worker stops); keepalive: it survives leaving the page.
export function cancelJob(location) {
  return fetch(location, { method: "DELETE", headers: headers(false), keepalive: true }).catch(() => {});
}

// POST /v1/jobs, poll its Location (onProgress(fraction, status, id)), then fetch the result.
// Aborting `signal` (a superseded request, the page left) cancels the job on the server.
export async function job(body, { signal, onProgress } = {}) {
  const created = await (await call("/v1/jobs", {
    method: "POST", headers: headers(), body: JSON.stringify(body), signal,
  })).json();
  const location = created.location || `/v1/jobs/${created.id}`;
  let ended = created.status === "done";
  const abandon = () => { if (!ended) { ended = true; cancelJob(location); } };
  signal?.addEventListener("abort", abandon, { once: true });
  try {
    onProgress?.(0, created.status, created.id);
    for (;;) {
      const state = await (await call(location, { headers: headers(false), signal })).json();
      onProgress?.(state.progress ?? 0, state.status, created.id);
      if (state.status === "done") break;
      if (state.status === "failed" || state.status === "cancelled") {
        ended = true;
        throw new ApiError(state.error?.status || 409, state.error || { detail: `job ${state.status}` });
      }
      await sleep(POLL_MS, signal);
    }
    ended = true;
    return { ...(await asFile(await call(`${location}/result`, { headers: headers(false), signal }))), job: created.id };
  } finally {
    signal?.removeEventListener("abort", abandon);
    if (signal?.aborted) abandon();
  }
}

// POST /v1/assets: the file's bytes as its media type -> {id, vertices, triangles, closed, volume, …}.
export async function uploadAsset(file, mediaType, { signal } = {}) {
  const response = await call("/v1/assets", {
    method: "POST", headers: { ...headers(false), "Content-Type": mediaType }, body: file, signal,
  });
  return response.json();
}
