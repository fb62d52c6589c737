// Validates a glTF or GLB file with the Khronos glTF validator (the gltf-validator npm
// package) and prints its JSON report: node gltf_validate.js <validator dir> <file>
const fs = require("fs");
const path = require("path");
const validator = require(path.resolve(process.argv[2]));
const file = process.argv[3];
validator
  .validateBytes(new Uint8Array(fs.readFileSync(file)), { uri: path.basename(file), maxIssues: 0 })
  .then((report) => console.log(JSON.stringify(report)))
  .catch((error) => {
    console.error(String(error));
    process.exit(1);
  });
