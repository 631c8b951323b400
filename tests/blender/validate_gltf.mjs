// Validate a .glb / .gltf with the Khronos glTF validator and print its report as JSON.
//   node tests/blender/validate_gltf.mjs FILE [NODE_MODULES]
// NODE_MODULES defaults to build/node/node_modules (npm install --prefix build/node gltf-validator).
import { readFile } from "node:fs/promises";
import { createRequire } from "node:module";
import path from "node:path";

const [file, modules = path.join(process.cwd(), "build", "node", "node_modules")] = process.argv.slice(2);
if (!file) {
  console.error("usage: node tests/blender/validate_gltf.mjs FILE [NODE_MODULES]");
  process.exit(2);
}
const require = createRequire(path.join(path.resolve(modules), "noop.js"));
const validator = require("gltf-validator");
const data = new Uint8Array(await readFile(file));
const report = await validator.validateBytes(data, {
  uri: path.basename(file),
  maxIssues: 0,
  // a .gltf's buffers and images sit beside it
  externalResourceFunction: (uri) =>
    readFile(path.join(path.dirname(file), decodeURIComponent(uri))).then((b) => new Uint8Array(b)),
});
console.log(JSON.stringify(report, null, 1));
