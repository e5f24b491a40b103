// Validate a glTF/GLB file with the Khronos glTF validator (npm gltf-validator)
// and print its report as JSON. Usage: node validate_gltf.cjs FILE [VALIDATOR_DIR]
// VALIDATOR_DIR defaults to tools/js/node_modules/gltf-validator of this repo.
const fs = require('fs');
const path = require('path');
const file = process.argv[2];
const dir = process.argv[3] || path.join(__dirname, '..', '..', 'tools', 'js', 'node_modules', 'gltf-validator');
const validator = require(dir);
const data = new Uint8Array(fs.readFileSync(file));
validator.validateBytes(data, { uri: path.basename(file), maxIssues: 1000 })
  .then((report) => { process.stdout.write(JSON.stringify(report)); })
  .catch((err) => { process.stderr.write(String(err) + '\n'); process.exit(1); });
