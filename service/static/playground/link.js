// The page's state in its URL fragment, so that a copied link (or a reload) reopens exactly what
// was being edited: #v1=<base64url of the deflate-raw of {text, resolution, options}>. The
// fragment never reaches the server. CompressionStream is the browser's own zlib.

const PREFIX = "#v1=";

async function pipe(bytes, stream) {
  const out = new Response(new Blob([bytes]).stream().pipeThrough(stream));
  return new Uint8Array(await out.arrayBuffer());
}

function toBase64Url(bytes) {
  let text = "";
  for (let i = 0; i < bytes.length; i += 0x8000) text += String.fromCharCode(...bytes.subarray(i, i + 0x8000));
  return btoa(text).replaceAll("+", "-").replaceAll("/", "_").replace(/=+$/, "");
}

function fromBase64Url(text) {
  const raw = atob(text.replaceAll("-", "+").replaceAll("_", "/"));
  return Uint8Array.from(raw, (c) => c.charCodeAt(0));
}

// state -> "#v1=…"
export async function encode(state) {
  const json = new TextEncoder().encode(JSON.stringify(state));
  return PREFIX + toBase64Url(await pipe(json, new CompressionStream("deflate-raw")));
}

// "#v1=…" -> state, or null (no state, or one that does not decode).
export async function decode(hash) {
  if (!hash || !hash.startsWith(PREFIX)) return null;
  try {
    const json = await pipe(fromBase64Url(hash.slice(PREFIX.length)), new DecompressionStream("deflate-raw"));
    const state = JSON.parse(new TextDecoder().decode(json));
    return state && typeof state.text === "string" ? state : null;
  } catch {
    return null;
  }
}

// Writes the state into the address bar without a new history entry (and without a reload).
export async function save(state) {
  const hash = await encode(state);
  if (location.hash !== hash) history.replaceState(null, "", hash);
  return hash;
}
