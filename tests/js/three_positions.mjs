// Joint positions per frame of a BVH or GLB as three.js reads and plays it.
// Usage: node three_positions.mjs bvh|glb FILE FRAMES FPS [THREE_DIR [SKIN_FRAMES]]
// Prints JSON {"names": [...], "positions": [[[x, y, z] per joint] per frame]}
// in the file's own axes and units (three.js converts nothing); for a GLB and
// a comma-separated SKIN_FRAMES, also "skinned": {frame: [[x, y, z] per vertex]},
// the mesh's vertices as three.js skins them.
import fs from 'fs';
import path from 'path';
import { fileURLToPath, pathToFileURL } from 'url';

const [kind, file, framesArg, fpsArg, dirArg, skinArg] = process.argv.slice(2);
const here = path.dirname(fileURLToPath(import.meta.url));
const threeDir = dirArg || path.join(here, '..', '..', 'tools', 'js', 'node_modules', 'three');
const load = (rel) => import(pathToFileURL(path.join(threeDir, rel)).href);
const THREE = await load('build/three.module.js');
const frames = parseInt(framesArg, 10);
const fps = parseFloat(fpsArg);

let root, clip, bones, skinnedMesh = null;
if (kind === 'bvh') {
  const { BVHLoader } = await load('examples/jsm/loaders/BVHLoader.js');
  const result = new BVHLoader().parse(fs.readFileSync(file, 'utf8'));
  bones = result.skeleton.bones.filter((b) => b.name !== 'ENDSITE');
  root = result.skeleton.bones[0];
  clip = result.clip;
} else {
  const { GLTFLoader } = await load('examples/jsm/loaders/GLTFLoader.js');
  const data = fs.readFileSync(file);
  const buf = data.buffer.slice(data.byteOffset, data.byteOffset + data.byteLength);
  const gltf = await new Promise((resolve, reject) => new GLTFLoader().parse(buf, '', resolve, reject));
  root = gltf.scene;
  clip = gltf.animations[0];
  bones = [];
  gltf.scene.traverse((o) => { if (o.isBone) bones.push(o); if (o.isSkinnedMesh) skinnedMesh = o; });
}
const mixer = new THREE.AnimationMixer(root);
const action = mixer.clipAction(clip);
action.setLoop(THREE.LoopOnce);  // a looping clip would show frame 0 at its last frame's time
action.clampWhenFinished = true;
action.play();
const positions = [];
const skinned = {};
const skinFrames = new Set((skinArg || '').split(',').filter((s) => s !== '').map((s) => parseInt(s, 10)));
const v = new THREE.Vector3();
for (let i = 0; i < frames; i++) {
  mixer.setTime(i / fps);
  root.updateMatrixWorld(true);
  positions.push(bones.map((b) => b.getWorldPosition(v).toArray()));
  if (skinnedMesh && skinFrames.has(i)) {
    skinnedMesh.skeleton.update();
    const n = skinnedMesh.geometry.attributes.position.count;
    const verts = [];
    for (let k = 0; k < n; k++) {
      skinnedMesh.getVertexPosition(k, v);
      verts.push(v.clone().applyMatrix4(skinnedMesh.matrixWorld).toArray());
    }
    skinned[i] = verts;
  }
}
process.stdout.write(JSON.stringify({ names: bones.map((b) => b.name), positions, skinned }));
