// Validate glTF/GLB files with the Khronos glTF validator.
// Usage: node validate_gltf.mjs FILE [FILE ...]
// Prints one JSON array with, per file: path, numErrors, numWarnings, numInfos,
// numHints and the first messages (code, severity, pointer, message).
// Exits 0 when every file was validated (whatever it found), 2 when one could not be.
import { readFile } from "node:fs/promises";
import validator from "gltf-validator";

const paths = process.argv.slice(2);
if (paths.length === 0) {
  console.error("usage: node validate_gltf.mjs FILE [FILE ...]");
  process.exit(2);
}
const results = [];
for (const path of paths) {
  const bytes = new Uint8Array(await readFile(path));
  const report = await validator.validateBytes(bytes, { uri: path, maxIssues: 50 });
  const { numErrors, numWarnings, numInfos, numHints, messages } = report.issues;
  results.push({
    path,
    validatorVersion: report.validatorVersion,
    numErrors,
    numWarnings,
    numInfos,
    numHints,
    messages: messages.slice(0, 20),
  });
}
console.log(JSON.stringify(results, null, 2));
