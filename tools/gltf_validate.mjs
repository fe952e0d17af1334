// Khronos glTF-Validator on one file, with the one documented exception for splats.
//
//   node tools/gltf_validate.mjs FILE.glb|FILE.gltf [--json]
//
// Exit 0 when the report has 0 errors and 0 warnings once exactly the
// MESH_PRIMITIVE_INVALID_ATTRIBUTE messages at pointers containing
// "/attributes/KHR_gaussian_splatting:" are set aside (validator issue #252: it does not
// know the KHR_gaussian_splatting attributes yet). Exit 1 on any other error or warning,
// exit 2 when the validator itself throws or the file cannot be read (a failed validation).
// Prints {"file", "errors", "warnings", "ignored", "messages": [...]} with --json, else text.
import { readFileSync } from 'node:fs';
import { dirname, resolve } from 'node:path';
import validator from 'gltf-validator';

const args = process.argv.slice(2);
const file = args.find((a) => !a.startsWith('--'));
const asJson = args.includes('--json');
if (!file) {
  process.stderr.write('usage: node tools/gltf_validate.mjs FILE.glb|FILE.gltf [--json]\n');
  process.exit(2);
}

const SPLAT = '/attributes/KHR_gaussian_splatting:';
const ignorable = (m) => m.code === 'MESH_PRIMITIVE_INVALID_ATTRIBUTE' && String(m.pointer || '').includes(SPLAT);

let report;
try {
  const bytes = new Uint8Array(readFileSync(file));
  const dir = dirname(resolve(file));
  report = await validator.validateBytes(bytes, {
    uri: file,
    maxIssues: 0,
    externalResourceFunction: (uri) =>
      new Promise((ok, fail) => {
        try {
          ok(new Uint8Array(readFileSync(resolve(dir, decodeURIComponent(uri)))));
        } catch (e) {
          fail(e.toString());
        }
      }),
  });
} catch (e) {
  process.stderr.write(`gltf_validate: validator threw on ${file}: ${e && e.stack ? e.stack : e}\n`);
  process.exit(2);
}

const messages = report.issues.messages || [];
const kept = messages.filter((m) => !ignorable(m));
const errors = kept.filter((m) => m.severity === 0);
const warnings = kept.filter((m) => m.severity === 1);
const ignored = messages.length - kept.length;
if (asJson) {
  process.stdout.write(JSON.stringify({ file, errors: errors.length, warnings: warnings.length, ignored, messages: kept }) + '\n');
} else {
  for (const m of kept.filter((m) => m.severity <= 1)) {
    process.stdout.write(`${m.severity === 0 ? 'error' : 'warning'} ${m.code} at ${m.pointer || '-'}: ${m.message}\n`);
  }
  process.stdout.write(`${file}: ${errors.length} errors, ${warnings.length} warnings (${ignored} splat-attribute messages ignored)\n`);
}
process.exit(errors.length || warnings.length ? 1 : 0);
