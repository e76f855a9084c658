// dancegraph web app: song picker and waveform with beats, tempo editing, Dance jobs,
// and a three.js viewer whose animation clock is the <audio> element's currentTime.
import * as THREE from 'three';
import { BVHLoader } from '/static/vendor/BVHLoader.js';
import { OrbitControls } from '/static/vendor/OrbitControls.js';

const $ = (id) => document.getElementById(id);
const audio = $('audio');
const wave = $('waveform');
const view = $('view');

const state = {
  config: null, songs: [], song: null, analysis: null,
  sel: null, // {start, end} seconds
  job: null, files: null, dance: null, playUntil: null,
  frame: -1, renderedTime: 0, renders: 0, error: null,
};

// ---------------------------------------------------------------------------- helpers
function setStatus(text, isError = false) {
  const el = $('status');
  el.textContent = text || '';
  el.classList.toggle('error', !!isError);
  if (isError) state.error = text;
}

async function api(path, options = {}) {
  const res = await fetch(path, options);
  const ctype = res.headers.get('Content-Type') || '';
  const body = ctype.includes('json') ? await res.json() : await res.text();
  if (!res.ok) throw new Error((body && body.error) || `${res.status} ${res.statusText}`);
  return body;
}

const postJSON = (path, obj) => api(path, {
  method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(obj),
});

const fmt = (s) => `${Math.floor(s / 60)}:${(s % 60).toFixed(1).padStart(4, '0')}`;

// ------------------------------------------------------------------------------ songs
async function loadSongs(selectId) {
  const { songs } = await api('/api/songs');
  state.songs = songs;
  const select = $('song-select');
  select.innerHTML = '';
  for (const s of songs) {
    const opt = document.createElement('option');
    opt.value = s.id;
    opt.textContent = `${s.name} (${fmt(s.duration)})`;
    select.appendChild(opt);
  }
  const id = selectId || (state.song && state.song.id) || (songs[0] && songs[0].id);
  if (id) {
    select.value = id;
    await selectSong(id);
  }
}

async function selectSong(id) {
  const song = state.songs.find((s) => s.id === id);
  if (!song) return;
  state.song = song;
  state.sel = null;
  clearDance(); // a dance belongs to its song
  state.files = null;
  $('downloads').innerHTML = '';
  state.analysis = null;
  updateSelection();
  audio.src = `/api/songs/${id}/audio`;
  $('song-info').textContent = `${fmt(song.duration)}, ${song.sr} Hz` +
    (song.edits.length ? `, tempo edits: ${song.edits.join('; ')}` : '');
  $('dance-btn').disabled = false;
  drawWaveform();
  setStatus('analysing beats…');
  try {
    const a = await api(`/api/songs/${id}/analysis`);
    if (state.song && state.song.id === id) {
      state.analysis = a;
      setStatus(a.bpm ? `${a.beats.length} beats, ${a.bpm.toFixed(1)} bpm` :
        (a.beat_error || 'no beats found'));
      drawWaveform();
    }
  } catch (e) {
    setStatus(`analysis failed: ${e.message}`, true);
  }
}

async function upload(file) {
  if (!file) return;
  const cap = state.config ? state.config.max_upload_mb : Infinity;
  if (file.size > cap * 1048576) {
    setStatus(`upload refused: ${file.name} is larger than ${cap} MiB`, true);
    return;
  }
  setStatus(`uploading ${file.name}…`);
  try {
    const { song } = await api('/api/upload', {
      method: 'POST', body: file,
      headers: { 'X-Filename': encodeURIComponent(file.name),
        'Content-Type': 'application/octet-stream' },
    });
    await loadSongs(song.id);
  } catch (e) {
    setStatus(`upload refused: ${e.message}`, true);
  }
}

// --------------------------------------------------------------------------- waveform
function waveX(t) { return (t / (state.song ? state.song.duration : 1)) * wave.width; }
function waveT(clientX) {
  const r = wave.getBoundingClientRect();
  const f = Math.min(1, Math.max(0, (clientX - r.left) / r.width));
  return f * (state.song ? state.song.duration : 0);
}

function drawWaveform() {
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(wave.clientWidth * dpr));
  const h = Math.max(1, Math.round(wave.clientHeight * dpr));
  if (wave.width !== w || wave.height !== h) { wave.width = w; wave.height = h; }
  const g = wave.getContext('2d');
  g.fillStyle = '#111318';
  g.fillRect(0, 0, w, h);
  const a = state.analysis;
  if (state.sel) {
    g.fillStyle = 'rgba(255, 159, 67, 0.22)';
    const x0 = waveX(state.sel.start);
    g.fillRect(x0, 0, waveX(state.sel.end) - x0, h);
  }
  if (!a) return;
  const peaks = a.peaks;
  const mid = h / 2;
  g.fillStyle = '#8d96a8';
  for (let i = 0; i < peaks.length; i++) {
    const x = (i / peaks.length) * w;
    const y0 = mid - peaks[i][1] * mid * 0.95;
    const y1 = mid - peaks[i][0] * mid * 0.95;
    g.fillRect(x, y0, Math.max(1, w / peaks.length), Math.max(1, y1 - y0));
  }
  g.fillStyle = '#4aa3ff';
  for (const t of a.beats) g.fillRect(waveX(t) - dpr / 2, h * 0.72, dpr, h * 0.28);
  g.fillStyle = '#ff5470';
  for (const t of a.downbeats) g.fillRect(waveX(t) - dpr, 0, 2 * dpr, h * 0.2);
  g.fillStyle = '#ffffff';
  g.fillRect(waveX(audio.currentTime || 0), 0, dpr, h);
}

let drag = null;
wave.addEventListener('pointerdown', (ev) => {
  if (!state.song) return;
  drag = { t0: waveT(ev.clientX), x0: ev.clientX };
  wave.setPointerCapture(ev.pointerId);
});
wave.addEventListener('pointermove', (ev) => {
  if (!drag || Math.abs(ev.clientX - drag.x0) < 3) return;
  const t = waveT(ev.clientX);
  state.sel = { start: Math.min(drag.t0, t), end: Math.max(drag.t0, t) };
  updateSelection();
});
wave.addEventListener('pointerup', (ev) => {
  if (!drag) return;
  if (Math.abs(ev.clientX - drag.x0) < 3) { audio.currentTime = drag.t0; }
  drag = null;
});

function updateSelection() {
  const s = state.sel;
  $('sel-text').textContent = s ? `${s.start.toFixed(2)}–${s.end.toFixed(2)} s` : 'none';
  $('apply-tempo').disabled = !s || s.end - s.start < 0.25;
  $('play-sel').disabled = !s;
  drawWaveform();
}

$('play-sel').addEventListener('click', () => {
  if (!state.sel) return;
  audio.currentTime = state.sel.start;
  state.playUntil = state.sel.end;
  audio.play();
});

$('apply-tempo').addEventListener('click', async () => {
  if (!state.song || !state.sel) return;
  const bpm = $('tempo-bpm').value;
  const body = { start: state.sel.start, end: state.sel.end };
  if (bpm) body.bpm = parseFloat(bpm); else body.rate = parseFloat($('tempo-rate').value);
  setStatus('stretching the region (WSOLA)…');
  $('apply-tempo').disabled = true;
  try {
    const { song } = await postJSON(`/api/songs/${state.song.id}/tempo`, body);
    const region = state.sel;
    await loadSongs(song.id);
    setStatus(`new song: ${song.name}`);
    const rate = body.rate || null;
    if (rate) { // select the stretched region in the new song, ready to play
      state.sel = { start: region.start, end: region.start + (region.end - region.start) / rate };
      updateSelection();
    }
  } catch (e) {
    setStatus(`tempo edit failed: ${e.message}`, true);
    updateSelection();
  }
});

// ------------------------------------------------------------------------------ dance
$('dance-btn').addEventListener('click', async () => {
  if (!state.song) return;
  $('dance-btn').disabled = true;
  $('downloads').innerHTML = '';
  try {
    const seed = parseInt($('seed').value || '0', 10) || 0;
    const { job } = await postJSON('/api/dance', { song: state.song.id, seed });
    state.job = job;
    const st = await pollJob(job);
    await showDance(st);
  } catch (e) {
    setStatus(`dance failed: ${e.message}`, true);
  } finally {
    $('dance-btn').disabled = false;
  }
});

async function pollJob(id) {
  for (;;) {
    const st = await api(`/api/jobs/${id}`);
    $('progress').value = st.progress;
    $('job-msg').textContent = `${Math.round(st.progress * 100)} % ${st.message || ''}`;
    if (st.status === 'done') return st;
    if (st.status === 'error') throw new Error(st.error || 'job failed');
    await new Promise((r) => setTimeout(r, 250));
  }
}

function link(href, text, download) {
  const a = document.createElement('a');
  a.href = href; a.textContent = text;
  if (download) a.download = download;
  return a;
}

async function showDance(st) {
  state.files = st.files;
  const dl = $('downloads');
  dl.innerHTML = '';
  dl.appendChild(link(st.files.bvh, 'dance.bvh', 'dance.bvh'));
  if (st.files.report) dl.appendChild(link(st.files.report, 'report.json', 'report.json'));
  if (state.config && state.config.video) {
    const b = document.createElement('button');
    b.textContent = 'Make MP4';
    b.addEventListener('click', async () => {
      b.disabled = true;
      try {
        const { job } = await postJSON(`/api/jobs/${st.id}/video`, {});
        const vs = await pollJob(job);
        b.replaceWith(link(vs.files.mp4, 'dance.mp4', 'dance.mp4'));
      } catch (e) {
        setStatus(`video failed: ${e.message}`, true);
        b.disabled = false;
      }
    });
    dl.appendChild(b);
  }
  const text = await (await fetch(st.files.bvh)).text();
  loadBVH(text);
  const src = st.files.audio;
  if (src && !audio.src.endsWith(src)) audio.src = src;
  audio.currentTime = 0;
  setStatus(`dance ready: ${state.dance.nFrames} frames at ${state.dance.fps.toFixed(1)} fps` +
    ' — press play');
}

// ------------------------------------------------------------------------------- 3D
const renderer = new THREE.WebGLRenderer({ canvas: view, antialias: true });
renderer.setPixelRatio(Math.min(2, window.devicePixelRatio || 1));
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
  tex.anisotropy = renderer.capabilities.getMaxAnisotropy();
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

function loadBVH(text) {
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
}

function clearDance() {
  if (!state.dance) return;
  figure.remove(state.dance.root);
  for (const m of state.dance.meshes) scene.remove(m.mesh, m.joint);
  state.dance = null;
  state.frame = -1;
  $('hud').textContent = '';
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
  $('hud').textContent = `frame ${state.frame} / ${d.nFrames}   t ${t.toFixed(2)} s`;
}

function resize() {
  const w = view.clientWidth, h = view.clientHeight;
  if (view.width !== Math.round(w * renderer.getPixelRatio()) ||
      view.height !== Math.round(h * renderer.getPixelRatio())) {
    renderer.setSize(w, h, false);
    camera.aspect = w / Math.max(1, h);
    camera.updateProjectionMatrix();
  }
}

function tick() {
  requestAnimationFrame(tick);
  const t = audio.currentTime || 0;
  if (state.playUntil !== null && t >= state.playUntil) {
    audio.pause();
    state.playUntil = null;
  }
  resize();
  if (state.dance) poseAt(t); // the animation clock is the audio element's clock
  controls.update();
  renderer.render(scene, camera);
  state.renders += 1;
  if (state.analysis) drawWaveform();
}

// ---------------------------------------------------------------------- test hooks
window.dancegraph = {
  frame: () => state.frame,
  audioTime: () => audio.currentTime,
  fps: () => (state.dance ? state.dance.fps : null),
  nFrames: () => (state.dance ? state.dance.nFrames : 0),
  boneCount: () => (state.dance ? state.dance.bones.length : 0),
  boneNames: () => (state.dance ? state.dance.boneNames : []),
  rootPosition: () => (state.dance ? state.dance.root.position.toArray() : null),
  renderedTime: () => state.renderedTime,
  poseAge: () => performance.now() - (state.poseAt || 0), // ms since the pose was computed
  renders: () => state.renders,
  song: () => (state.song ? state.song.id : null),
  analysis: () => state.analysis,
  files: () => state.files,
  error: () => state.error,
  ready: () => !!state.dance,
  loaded: () => state.loaded === true,
};

// ----------------------------------------------------------------------------- start
$('song-select').addEventListener('change', (ev) => selectSong(ev.target.value));
$('upload').addEventListener('change', (ev) => upload(ev.target.files[0]));
window.addEventListener('resize', drawWaveform);
audio.addEventListener('play', () => { if (state.dance) setStatus('dancing'); });
audio.addEventListener('ended', () => { if (state.dance) setStatus('the end — play again?'); });
(async () => {
  try {
    state.config = await api('/api/config');
    if (state.config.assets_missing.length) {
      setStatus(`three.js assets missing: ${state.config.assets_missing.join(', ')}`, true);
    }
    await loadSongs();
    state.loaded = true;
  } catch (e) {
    setStatus(`cannot reach the server: ${e.message}`, true);
  }
})();
tick();
