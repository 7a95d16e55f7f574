#!/usr/bin/env node
// Validates a .glb/.gltf with the Khronos glTF-Validator (npm gltf-validator, installed into
// tools/ by scripts/setup) and prints its JSON report. Exit 0 when the report has no errors,
// 1 when it has, 2 when the file could not be read.
'use strict';
const fs = require('fs');
const path = require('path');
const validator = require(path.join(__dirname, 'node_modules', 'gltf-validator'));

const file = process.argv[2];
if (!file) {
  console.error('usage: validate_gltf.js FILE.glb');
  process.exit(2);
}
let bytes;
try {
  bytes = new Uint8Array(fs.readFileSync(file));
} catch (e) {
  console.error(`cannot read ${file}: ${e.message}`);
  process.exit(2);
}
validator.validateBytes(bytes, {uri: path.basename(file), maxIssues: 200})
    .then((report) => {
      process.stdout.write(JSON.stringify(report, null, 1) + '\n');
      process.exit(report.issues.numErrors === 0 ? 0 : 1);
    })
    .catch((e) => {
      console.error(`validator failed on ${file}: ${e}`);
      process.exit(2);
    });
