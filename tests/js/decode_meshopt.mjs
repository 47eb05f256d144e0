// Undo EXT_meshopt_compression with meshoptimizer's own decoder (the npm package), for the tests.
// Usage: node decode_meshopt.mjs IN.glb|IN.gltf OUT.glb
// Writes a plain GLB: every compressed buffer view decoded into the fallback buffer's layout, that
// buffer made the GLB's binary chunk, the extension removed. KHR_mesh_quantization stays, so
// another reader (trimesh in the tests) does the dequantization. Exits 2 on a file it cannot read.
import { readFile, writeFile } from "node:fs/promises";
import { MeshoptDecoder } from "meshoptimizer";

const EXT = "EXT_meshopt_compression";
const [input, output] = process.argv.slice(2);
if (!input || !output) {
  console.error("usage: node decode_meshopt.mjs IN OUT.glb");
  process.exit(2);
}

function parse(bytes) {
  const view = new DataView(bytes.buffer, bytes.byteOffset, bytes.byteLength);
  if (view.getUint32(0, true) !== 0x46546c67) {
    const doc = JSON.parse(new TextDecoder().decode(bytes));
    const buffers = doc.buffers.map((b) =>
      b.uri ? Buffer.from(b.uri.split(",")[1], "base64") : null);
    return { doc, buffers };
  }
  const jsonLength = view.getUint32(12, true);
  const doc = JSON.parse(new TextDecoder().decode(bytes.subarray(20, 20 + jsonLength)));
  const binStart = 20 + jsonLength + 8;
  const bin = bytes.subarray(binStart, binStart + view.getUint32(20 + jsonLength, true));
  return { doc, buffers: doc.buffers.map((b, i) => (i === 0 && !b.uri ? bin : null)) };
}

await MeshoptDecoder.ready;
const { doc, buffers } = parse(new Uint8Array(await readFile(input)));
const fallback = doc.buffers.findIndex((b) => b.extensions?.[EXT]?.fallback);
if (fallback < 0) {
  console.error(`${input}: no ${EXT} fallback buffer`);
  process.exit(2);
}
const plain = new Uint8Array(doc.buffers[fallback].byteLength);
for (const view of doc.bufferViews) {
  const ext = view.extensions?.[EXT];
  if (!ext) continue;
  const source = buffers[ext.buffer].subarray(ext.byteOffset ?? 0, (ext.byteOffset ?? 0) + ext.byteLength);
  const target = new Uint8Array(ext.count * ext.byteStride);
  MeshoptDecoder.decodeGltfBuffer(target, ext.count, ext.byteStride, source, ext.mode, ext.filter ?? "NONE");
  plain.set(target, view.byteOffset ?? 0);
  view.buffer = 0;
  delete view.extensions;
}
doc.buffers = [{ byteLength: plain.byteLength }];
for (const key of ["extensionsUsed", "extensionsRequired"]) {
  doc[key] = (doc[key] ?? []).filter((name) => name !== EXT);
  if (doc[key].length === 0) delete doc[key];
}
let json = new TextEncoder().encode(JSON.stringify(doc));
const padded = new Uint8Array(json.length + ((4 - (json.length % 4)) % 4)).fill(0x20);
padded.set(json);
json = padded;
const binLength = plain.length + ((4 - (plain.length % 4)) % 4);
const out = new Uint8Array(12 + 8 + json.length + 8 + binLength);
const dv = new DataView(out.buffer);
dv.setUint32(0, 0x46546c67, true);
dv.setUint32(4, 2, true);
dv.setUint32(8, out.length, true);
dv.setUint32(12, json.length, true);
dv.setUint32(16, 0x4e4f534a, true);
out.set(json, 20);
dv.setUint32(20 + json.length, binLength, true);
dv.setUint32(24 + json.length, 0x004e4942, true);
out.set(plain, 28 + json.length);
await writeFile(output, out);
