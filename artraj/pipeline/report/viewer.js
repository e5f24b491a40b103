// artraj report: the interactive 3D view (three.js, copied next to report.html).
// Plays motion.glb with GLTFLoader + AnimationMixer when the report found one,
// otherwise animates the joints of motion.json. Writes what happened into
// #viewer-status (data-state "ok" or "error"), which the test suite reads.
import * as THREE from 'three';
import { OrbitControls } from 'three/addons/controls/OrbitControls.js';
import { GLTFLoader } from 'three/addons/loaders/GLTFLoader.js';

const statusEl = document.getElementById('viewer-status');
function setStatus(state, text) {
  if (statusEl.dataset.state === 'error') return;  // the first error stays visible
  statusEl.dataset.state = state;
  statusEl.textContent = state + ': ' + text;
}
window.addEventListener('error', (e) => setStatus('error', String(e.message)));
window.addEventListener('unhandledrejection', (e) => setStatus('error', String(e.reason)));

const data = JSON.parse(document.getElementById('motion-data').textContent);
const canvas = document.getElementById('view3d');
const slider = document.getElementById('frame-slider');
const label = document.getElementById('frame-label');
const playButton = document.getElementById('play');

let renderer;
try {
  renderer = new THREE.WebGLRenderer({ canvas, antialias: true, preserveDrawingBuffer: true });
} catch (e) {
  setStatus('error', 'WebGL unavailable: ' + e.message);
  throw e;
}
const gl = renderer.getContext();
const webgl = (typeof WebGL2RenderingContext !== 'undefined' && gl instanceof WebGL2RenderingContext) ? 'webgl2' : 'webgl1';
renderer.setPixelRatio(window.devicePixelRatio || 1);
renderer.setSize(canvas.clientWidth, canvas.clientHeight, false);

const scene = new THREE.Scene();
scene.background = new THREE.Color(0x20242c);
scene.add(new THREE.HemisphereLight(0xffffff, 0x404050, 2.0));
const sun = new THREE.DirectionalLight(0xffffff, 1.5);
sun.position.set(3, 6, 4);
scene.add(sun);

const camera = new THREE.PerspectiveCamera(40, canvas.clientWidth / canvas.clientHeight, 0.01, 200);
const controls = new OrbitControls(camera, canvas);

// Joint positions, Y-up metres (rotated from the world's up by the report).
const F = data.n_frames, J = data.joints.length;
const P = data.positions;  // F * J * 3, null where unknown
function jointAt(f, j, out) {
  const k = (f * J + j) * 3;
  if (P[k] === null) return false;
  out.set(P[k], P[k + 1], P[k + 2]);
  return true;
}
const box = new THREE.Box3();
const v = new THREE.Vector3();
for (let f = 0; f < F; f++) for (let j = 0; j < J; j++) if (jointAt(f, j, v)) box.expandByPoint(v);
const centre = box.getCenter(new THREE.Vector3());
const size = box.getSize(new THREE.Vector3()).length() || 2;
const floorY = box.isEmpty() ? 0 : box.min.y;
const grid = new THREE.GridHelper(Math.ceil(size * 2), Math.ceil(size * 2), 0x667788, 0x3a4250);
grid.position.set(centre.x, floorY, centre.z);
scene.add(grid);
camera.position.set(centre.x + 0.9 * size, centre.y + 0.5 * size, centre.z + 0.9 * size);
controls.target.copy(centre);
controls.update();

// The joints of motion.json: spheres and bones, always drawn (thin when a GLB plays).
const jointMeshes = [];
const sphere = new THREE.SphereGeometry(data.glb ? 0.012 : 0.03, 12, 8);
for (let j = 0; j < J; j++) {
  const colour = data.joints[j].startsWith('l_') ? 0xffd54f : data.joints[j].startsWith('r_') ? 0x4fc3f7 : 0xef5350;
  const m = new THREE.Mesh(sphere, new THREE.MeshStandardMaterial({ color: colour }));
  scene.add(m);
  jointMeshes.push(m);
}
const bonePairs = data.parents.map((p, j) => [j, p]).filter(([, p]) => p >= 0);
const boneGeometry = new THREE.BufferGeometry();
boneGeometry.setAttribute('position', new THREE.Float32BufferAttribute(new Float32Array(bonePairs.length * 6), 3));
const bones = new THREE.LineSegments(boneGeometry, new THREE.LineBasicMaterial({ color: 0xffffff }));
scene.add(bones);

function showJoints(f) {
  const pos = boneGeometry.attributes.position;
  for (let j = 0; j < J; j++) {
    const known = jointAt(f, j, v);
    jointMeshes[j].visible = known;
    if (known) jointMeshes[j].position.copy(v);
  }
  bonePairs.forEach(([j, p], b) => {
    const a = new THREE.Vector3(), c = new THREE.Vector3();
    if (jointAt(f, j, a) && jointAt(f, p, c)) {
      pos.setXYZ(2 * b, a.x, a.y, a.z);
      pos.setXYZ(2 * b + 1, c.x, c.y, c.z);
    } else {
      pos.setXYZ(2 * b, 0, 0, 0);
      pos.setXYZ(2 * b + 1, 0, 0, 0);
    }
  });
  pos.needsUpdate = true;
}

let mixer = null, clipDuration = 0, mode = 'joints';
let playing = true, frame = 0, lastTime = null;
slider.max = String(Math.max(F - 1, 0));
playButton.addEventListener('click', () => { playing = !playing; playButton.textContent = playing ? 'pause' : 'play'; });
slider.addEventListener('input', () => { frame = Number(slider.value); playing = false; playButton.textContent = 'play'; });

function draw(f) {
  showJoints(f);
  if (mixer) mixer.setTime(Math.min(f / data.fps, clipDuration));
  slider.value = String(f);
  label.textContent = 'frame ' + f + ' / ' + (F - 1);
  renderer.render(scene, camera);
}

let frames_drawn = 0;
function loop(now) {
  if (lastTime === null) lastTime = now;
  if (playing) {
    frame = Math.floor(((now - lastTime) / 1000) * data.fps) % Math.max(F, 1);
  }
  controls.update();
  draw(frame);
  frames_drawn++;
  if (frames_drawn === 2) {
    const calls = renderer.info.render.calls;
    setStatus('ok', webgl + ', ' + mode + ', ' + F + ' frames, ' + calls + ' draw calls');
  }
  requestAnimationFrame(loop);
}

function start() { requestAnimationFrame(loop); }

if (data.glb) {
  new GLTFLoader().load(data.glb, (gltf) => {
    scene.add(gltf.scene);
    gltf.scene.traverse((o) => { if (o.isSkinnedMesh) o.frustumCulled = false; });
    const helper = new THREE.SkeletonHelper(gltf.scene);
    scene.add(helper);
    if (gltf.animations.length) {
      mixer = new THREE.AnimationMixer(gltf.scene);
      for (const clip of gltf.animations) {
        mixer.clipAction(clip).play();
        clipDuration = Math.max(clipDuration, clip.duration);
      }
    }
    mode = 'glb (' + gltf.animations.length + ' animation' + (gltf.animations.length === 1 ? '' : 's') + ')';
    start();
  }, undefined, (err) => setStatus('error', 'could not load ' + data.glb + ': ' + (err.message || err)));
} else {
  start();
}
