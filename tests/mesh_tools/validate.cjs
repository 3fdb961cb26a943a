// Validates a .glb or .gltf with the Khronos glTF validator (npm gltf-validator) and prints its
// report's summary as one JSON line: {"numErrors":..,"numWarnings":..,"numInfos":..,
// "messages":[first 20 issues]}. Usage: node validate.cjs FILE. Exit 2 when it cannot run.
const fs = require('fs');
const path = require('path');
const validator = require('gltf-validator');

const file = process.argv[2];
if (!file) {
    console.error('usage: node validate.cjs FILE.glb|FILE.gltf');
    process.exit(2);
}
const data = new Uint8Array(fs.readFileSync(file));
const opts = {
    uri: path.basename(file),
    maxIssues: 1000,
    externalResourceFunction: (uri) =>
        new Promise((resolve, reject) => {
            fs.readFile(path.join(path.dirname(file), decodeURIComponent(uri)), (err, d) =>
                err ? reject(err.toString()) : resolve(new Uint8Array(d)));
        }),
};
validator.validateBytes(data, opts).then((report) => {
    const s = report.issues;
    console.log(JSON.stringify({
        numErrors: s.numErrors,
        numWarnings: s.numWarnings,
        numInfos: s.numInfos,
        messages: s.messages.slice(0, 20),
        info: report.info,
    }));
}).catch((e) => {
    console.error('validator failed: ' + e);
    process.exit(2);
});
