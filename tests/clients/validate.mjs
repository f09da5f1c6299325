// Run the Khronos glTF-Validator over each file given on the command line.
// Prints one JSON line per file:
//   {"file", "errors", "warnings", "infos", "hints", "codes": [{code, severity, pointer, message}]}
// (severity: 0 error, 1 warning, 2 info, 3 hint) and exits 1 if any file has
// an error or cannot be read. External resources are refused: deformd only
// reads and writes self-contained files (GLB, or .gltf with data URIs).
import { readFile } from 'node:fs/promises';
import validator from 'gltf-validator';

const files = process.argv.slice(2);
if (files.length === 0) {
  console.error('usage: node validate.mjs FILE...');
  process.exit(2);
}

let failed = false;
for (const file of files) {
  try {
    const bytes = new Uint8Array(await readFile(file));
    const report = await validator.validateBytes(bytes, {
      uri: file,
      maxIssues: 0,
      externalResourceFunction: (uri) =>
        Promise.reject(new Error(`external resource refused: ${uri}`)),
    });
    const issues = report.issues;
    const codes = issues.messages.map((m) => ({
      code: m.code,
      severity: m.severity,
      pointer: m.pointer ?? null,
      message: m.message,
    }));
    console.log(JSON.stringify({
      file,
      errors: issues.numErrors,
      warnings: issues.numWarnings,
      infos: issues.numInfos,
      hints: issues.numHints,
      codes,
    }));
    if (issues.numErrors > 0) failed = true;
  } catch (e) {
    console.log(JSON.stringify({ file, errors: 1, warnings: 0, infos: 0, hints: 0,
      codes: [{ code: 'UNREADABLE', severity: 0, pointer: null, message: String(e) }] }));
    failed = true;
  }
}
process.exit(failed ? 1 : 0);
