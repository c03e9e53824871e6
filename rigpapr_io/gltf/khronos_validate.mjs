// Run the Khronos glTF validator on one .glb/.gltf file and print its report as JSON on stdout.
// Usage: node khronos_validate.mjs NODE_MODULES FILE [MAX_ISSUES]
// NODE_MODULES: the node_modules folder holding gltf-validator (rigpapr_io.node_tools finds it).
// External resources (a sidecar .bin, images) are read relative to FILE.
// Exit status: 0 when the validator ran (whatever it found), 2 on usage or I/O errors.
import fs from "node:fs";
import path from "node:path";
import { createRequire } from "node:module";

const [modules, file, maxIssuesArg] = process.argv.slice(2);
if (!modules || !file) {
  console.error("usage: node khronos_validate.mjs NODE_MODULES FILE [MAX_ISSUES]");
  process.exit(2);
}
// resolve gltf-validator from the folder that holds NODE_MODULES, not from this script's location
const validator = createRequire(path.join(path.resolve(modules), "..", "resolve-from-here.js"))("gltf-validator");
const full = path.resolve(file);
let bytes;
try {
  bytes = new Uint8Array(fs.readFileSync(full));
} catch (err) {
  console.error(`cannot read ${full}: ${err}`);
  process.exit(2);
}
const options = {
  uri: path.basename(full),
  maxIssues: maxIssuesArg ? Number(maxIssuesArg) : 200,
  writeTimestamp: false,
  externalResourceFunction: (uri) =>
    new Promise((resolve, reject) => {
      const p = path.resolve(path.dirname(full), decodeURIComponent(uri));
      fs.readFile(p, (err, data) => (err ? reject(err.toString()) : resolve(new Uint8Array(data))));
    }),
};
try {
  const report = await validator.validateBytes(bytes, options);
  process.stdout.write(JSON.stringify(report));
} catch (err) {
  // the validator rejects only when it cannot even detect the format
  process.stdout.write(JSON.stringify({ fatal: String(err), issues: { numErrors: 1, numWarnings: 0, numInfos: 0, numHints: 0, messages: [{ code: "FATAL", message: String(err), severity: 0, pointer: "" }] } }));
}
