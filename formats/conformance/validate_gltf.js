#!/usr/bin/env node
// Validate one .gltf or .glb file with the Khronos glTF validator and print its JSON report.
// Usage: node validate_gltf.js FILE
//        node validate_gltf.js -   (the file's path on stdin: the validator loads while it is written)
// Exit status: 0 = no errors and no warnings, 1 = errors or warnings, 2 = the file could not be read.
'use strict';
const fs = require('fs');
const path = require('path');
const validator = require('gltf-validator');

let file = process.argv[2];
if (file === '-') {
  file = fs.readFileSync(0, 'utf8').trim();
}
if (!file) {
  process.stderr.write('usage: node validate_gltf.js FILE (or - and the path on stdin)\n');
  process.exit(2);
}
let data;
try {
  data = new Uint8Array(fs.readFileSync(file));
} catch (err) {
  process.stderr.write(`cannot read ${file}: ${err.message}\n`);
  process.exit(2);
}
const folder = path.dirname(path.resolve(file));
validator
  .validateBytes(data, {
    uri: path.basename(file),
    maxIssues: 0,
    externalResourceFunction: (uri) =>
      new Promise((resolve, reject) => {
        fs.readFile(path.join(folder, decodeURIComponent(uri)), (err, buf) =>
          err ? reject(err.toString()) : resolve(new Uint8Array(buf)));
      }),
  })
  .then((report) => {
    // exitCode, not exit(): exit() would cut a piped report longer than the pipe's buffer
    process.exitCode = report.issues.numErrors + report.issues.numWarnings > 0 ? 1 : 0;
    process.stdout.write(JSON.stringify(report, null, 2) + '\n');
  })
  .catch((err) => {
    process.stderr.write(`validator failed on ${file}: ${err}\n`);
    process.exit(2);
  });
