// The three.js view: the figure from a BVH, posed at the audio element's currentTime.
// Frames are drawn only when something changes: while the audio plays, while the camera
// moves (orbit controls and their damping), or once on request (a seek, a new dance, a
// resize); an idle page draws nothing.
import * as THREE from 'three';
import { BVHLoader } from '/static/vendor/BVHLoader.js';
import { OrbitControls } from '/static/vendor/OrbitControls.js';
import { $, state } from './api.js';

const audio = $('audio');
const view = $('view');

/** Whether WebGL is rasterised in software (SwiftShader, llvmpipe: a headless browser or
 * a machine without a usable GPU). There every frame costs the CPU the server shares,
 * and a full-quality frame of this scene blocks the page's main thread for hundreds of
 * milliseconds on a loaded machine; so the view then draws without multisampling or
 * anisotropic filtering, and at half resolution while it moves (playing, orbiting). */
function softwareGL() {
  try {
    const gl = document.createElement('canvas').getContext('webgl2') ||
      document.createElement('canvas').getContext('webgl');
    if (!gl) return false;
    const info = gl.getExtension('WEBGL_debug_renderer_info');
    const name = String(gl.getParameter(info ? info.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
    const lose = gl.getExtension('WEBGL_lose_context');
    if (lose) lose.loseContext();
    return /swiftshader|llvmpipe|softpipe|software/i.test(name);
  } catch (e) {
    return false;
  }
}
export const software = softwareGL();
const fullRatio = Math.min(2, window.devicePixelRatio || 1);
const movingRatio = software ? 0.5 * fullRatio : fullRatio;
const renderer = new THREE.WebGLRenderer({ canvas: view, antialias: !software });
renderer.setPixelRatio(fullRatio);
renderer.shadowMap.enabled = true;
renderer.shadowMap.type = THREE.PCFShadowMap;
const scene = new THREE.Scene();
scene.background = new THREE.Color(0x0d0f13);
scene.fog = new THREE.Fog(0x0d0f13, 12, 30);
const camera = new THREE.PerspectiveCamera(45, 16 / 9, 0.05, 100);
camera.position.set(2.2, 1.6, 3.2);
const controls = new OrbitControls(camera, view);
controls.target.set(0, 0.9, 0);
controls.enableDamping = true;
scene.add(new THREE.HemisphereLight(0xdfe8ff, 0x30261c, 1.1));
const sun = new THREE.DirectionalLight(0xffffff, 2.2);
sun.position.set(3, 6, 2);
sun.castShadow = true;
sun.shadow.mapSize.set(1024, 1024);
Object.assign(sun.shadow.camera, { left: -3, right: 3, top: 3, bottom: -3, near: 0.5, far: 20 });
scene.add(sun, sun.target);
// floor: a tiled texture with 1 m grid lines (line primitives crossing the camera plane
// are dropped by some software rasterisers, so the grid is drawn into the texture)
function gridTexture() {
  const c = document.createElement('canvas');
  c.width = c.height = 256;
  const g = c.getContext('2d');
  g.fillStyle = '#262b36';
  g.fillRect(0, 0, 256, 256);
  g.fillStyle = '#3a4252';
  g.fillRect(0, 126, 256, 4);
  g.fillRect(126, 0, 4, 256);
  g.fillStyle = '#59637a';
  g.fillRect(0, 0, 256, 3);
  g.fillRect(0, 0, 3, 256);
  const tex = new THREE.CanvasTexture(c);
  tex.wrapS = tex.wrapT = THREE.RepeatWrapping;
  tex.repeat.set(60, 60);
  tex.colorSpace = THREE.SRGBColorSpace;
  tex.anisotropy = software ? 1 : renderer.capabilities.getMaxAnisotropy();
  return tex;
}
const floor = new THREE.Mesh(new THREE.PlaneGeometry(60, 60),
  new THREE.MeshStandardMaterial({ map: gridTexture(), roughness: 0.95 }));
floor.rotation.x = -Math.PI / 2;
floor.receiveShadow = true;
scene.add(floor);

const boneMat = new THREE.MeshStandardMaterial({ color: 0xff9f43, roughness: 0.5, metalness: 0.1 });
const jointMat = new THREE.MeshStandardMaterial({ color: 0xf2f2f2, roughness: 0.4 });
const unitLimb = new THREE.CylinderGeometry(0.8, 1, 1, 12); // scaled per bone
const unitSphere = new THREE.SphereGeometry(1, 12, 8);
const figure = new THREE.Group(); // BVH units -> metres-ish (scaled to 1.75 m tall)
scene.add(figure);
const tmpA = new THREE.Vector3(), tmpB = new THREE.Vector3(), up = new THREE.Vector3(0, 1, 0);

export function loadBVH(text) {
  const result = new BVHLoader().parse(text);
  const bones = result.skeleton.bones;
  const root = bones[0];
  clearDance();
  figure.scale.setScalar(1);
  figure.add(root);
  figure.updateMatrixWorld(true);
  let minY = Infinity, maxY = -Infinity;
  for (const b of bones) {
    b.getWorldPosition(tmpA);
    minY = Math.min(minY, tmpA.y - root.position.y);
    maxY = Math.max(maxY, tmpA.y - root.position.y);
  }
  const height = Math.max(1e-6, maxY - minY);
  const scale = 1.75 / height;
  figure.scale.setScalar(scale);
  const meshes = [];
  for (const b of bones) {
    if (!(b.parent && b.parent.isBone)) continue;
    const len = b.position.length() * scale;
    if (len < 1e-4) continue;
    const r = Math.min(0.055, Math.max(0.018, len * 0.16));
    const mesh = new THREE.Mesh(unitLimb, boneMat);
    mesh.castShadow = true;
    mesh.userData = { r, len };
    scene.add(mesh);
    const joint = new THREE.Mesh(unitSphere, jointMat);
    joint.scale.setScalar(r * 1.15);
    joint.castShadow = true;
    scene.add(joint); // a ball at the bone's parent end
    meshes.push({ bone: b, parent: b.parent, mesh, joint });
  }
  const mixer = new THREE.AnimationMixer(root);
  const action = mixer.clipAction(result.clip);
  action.play();
  const track = result.clip.tracks.find((tr) => tr.name === `${root.name}.position`);
  const times = track ? track.times : [0];
  const frameTime = times.length > 1 ? times[1] - times[0] : 1 / 30;
  state.dance = {
    root, bones, meshes, mixer, clip: result.clip, scale, frameTime, fps: 1 / frameTime,
    nFrames: times.length, duration: result.clip.duration,
    follow: new THREE.Vector3(0, 0.9, 0), parsed: true,
    boneNames: bones.map((b) => b.name),
  };
  state.frame = -1;
  poseAt(0);
  requestRender();
}

// ------------------------------------------------------------- motion from channels
// The page's copy of the motion is the server's float32 BVH channel values
// (dancegraph/web/direct.py); the animation tracks are derived from them exactly as
// BVHLoader derives them from the file's text (offset + position channels; rotations
// multiplied in channel order), so a delta of frames is written in place.
const AXES = { X: new THREE.Vector3(1, 0, 0), Y: new THREE.Vector3(0, 1, 0), Z: new THREE.Vector3(0, 0, 1) };
const qTmp = new THREE.Quaternion(), qAcc = new THREE.Quaternion();

function trackMap(d) {
  const m = {};
  for (const tr of d.clip.tracks) m[tr.name] = tr;
  return m;
}

function writeFrames(d, f0, f1, data, stride, srcStart) {
  const tracks = d.tracks;
  for (let f = f0; f < f1; f++) {
    let c = (f - srcStart) * stride;
    for (const j of d.layout) {
      const pos = [0, 0, 0];
      qAcc.identity();
      for (const ch of j.channels) {
        const v = data[c++];
        if (ch.endsWith('position')) pos['XYZ'.indexOf(ch[0])] = v;
        else { qTmp.setFromAxisAngle(AXES[ch[0]], v * Math.PI / 180); qAcc.multiply(qTmp); }
      }
      const tp = tracks[`${j.name}.position`], tq = tracks[`${j.name}.quaternion`];
      if (tp) {
        tp.values[3 * f] = pos[0] + j.offset[0];
        tp.values[3 * f + 1] = pos[1] + j.offset[1];
        tp.values[3 * f + 2] = pos[2] + j.offset[2];
      }
      if (tq) {
        tq.values[4 * f] = qAcc.x; tq.values[4 * f + 1] = qAcc.y;
        tq.values[4 * f + 2] = qAcc.z; tq.values[4 * f + 3] = qAcc.w;
      }
    }
  }
}

/** Replace the whole motion (the layout's joints, n frames at fps) from channels. */
export function setMotion(layout, data, nFrames, fps) {
  const d = state.dance;
  const stride = layout.reduce((a, j) => a + j.channels.length, 0);
  const times = new Float32Array(nFrames);
  for (let i = 0; i < nFrames; i++) times[i] = i / fps;
  const tracks = [];
  for (const j of layout) {
    tracks.push(new THREE.VectorKeyframeTrack(`${j.name}.position`, times, new Float32Array(3 * nFrames)));
    tracks.push(new THREE.QuaternionKeyframeTrack(`${j.name}.quaternion`, times, new Float32Array(4 * nFrames)));
  }
  const clip = new THREE.AnimationClip('animation', -1, tracks);
  d.mixer.stopAllAction();
  d.mixer.uncacheRoot(d.root);
  d.clip = clip;
  d.layout = layout;
  d.stride = stride;
  d.tracks = trackMap(d);
  writeFrames(d, 0, nFrames, data, stride, 0);
  d.mixer.clipAction(clip).play();
  d.frameTime = 1 / fps; d.fps = fps; d.nFrames = nFrames; d.duration = clip.duration;
  state.frame = -1;
  requestRender();
}

/** Write frames [f0, f1) of the motion in place (``data`` holds those frames only). */
export function patchMotion(f0, f1, data) {
  const d = state.dance;
  writeFrames(d, f0, f1, data, d.stride, f0);
  requestRender();
}

export function clearDance() {
  if (!state.dance) return;
  figure.remove(state.dance.root);
  for (const m of state.dance.meshes) scene.remove(m.mesh, m.joint);
  state.dance = null;
  state.frame = -1;
  $('hud').textContent = '';
  requestRender();
}

function poseAt(t) {
  const d = state.dance;
  const tc = Math.min(Math.max(0, t), Math.max(0, d.duration - 1e-6));
  d.mixer.setTime(tc);
  figure.updateMatrixWorld(true);
  for (const m of d.meshes) {
    m.parent.getWorldPosition(tmpA);
    m.bone.getWorldPosition(tmpB);
    const dir = tmpB.clone().sub(tmpA);
    const len = dir.length();
    m.mesh.position.copy(tmpA).add(tmpB).multiplyScalar(0.5);
    if (len > 1e-6) m.mesh.quaternion.setFromUnitVectors(up, dir.multiplyScalar(1 / len));
    const r = m.mesh.userData.r;
    m.mesh.scale.set(r, Math.max(1e-3, len), r); // a tapered limb from parent to child
    m.joint.position.copy(tmpA);
  }
  state.frame = Math.min(d.nFrames - 1, Math.round(tc / d.frameTime));
  state.renderedTime = t;
  state.poseAt = performance.now();
  // camera follows the root smoothly on the floor plane
  d.root.getWorldPosition(tmpA);
  const goal = new THREE.Vector3(tmpA.x, 0.9, tmpA.z);
  const delta = goal.sub(d.follow).multiplyScalar(0.08);
  d.follow.add(delta);
  controls.target.add(delta);
  camera.position.add(delta);
  sun.position.set(d.follow.x + 3, 6, d.follow.z + 2);
  sun.target.position.copy(d.follow);
  $('hud').textContent = `frame ${state.frame} / ${d.nFrames}   t ${t.toFixed(2)} s` +
    (software ? '   (software rendering: half resolution while playing)' : '');
}

function resize(ratio) {
  if (renderer.getPixelRatio() !== ratio) renderer.setPixelRatio(ratio);
  const w = view.clientWidth, h = view.clientHeight;
  if (view.width !== Math.round(w * renderer.getPixelRatio()) ||
      view.height !== Math.round(h * renderer.getPixelRatio())) {
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(1, h);
    camera.updateProjectionMatrix();
  }
}

let scheduled = false;
const afterFrame = [];

/** Draw one more frame (the loop keeps going while playing or the camera moves). */
export function requestRender() {
  if (scheduled) return;
  scheduled = true;
  requestAnimationFrame(frame);
}

/** Call ``fn(playing)`` after each drawn frame (the waveform's playhead uses it). */
export function onFrame(fn) { afterFrame.push(fn); }

function frame() {
  scheduled = false;
  const t = audio.currentTime || 0;
  if (state.playUntil !== null && t >= state.playUntil) {
    audio.pause();
    state.playUntil = null;
  }
  const playing = !audio.paused && !audio.ended;
  if (state.dance) poseAt(t); // the animation clock is the audio element's clock
  const moving = controls.update();
  // software rasteriser: half resolution while moving; the frame once still is full
  const again = playing || moving;
  resize(again ? movingRatio : fullRatio);
  renderer.render(scene, camera);
  state.renders += 1;
  state.pixelRatio = renderer.getPixelRatio();
  for (const fn of afterFrame) fn(playing);
  if (again) requestRender();
}

export function initViewer() {
  controls.addEventListener('change', requestRender);
  for (const ev of ['play', 'pause', 'seeked', 'seeking', 'loadedmetadata', 'ended']) {
    audio.addEventListener(ev, requestRender);
  }
  window.addEventListener('resize', requestRender);
  requestRender();
}
