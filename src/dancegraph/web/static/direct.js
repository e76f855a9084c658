// Directing a finished dance: its plan, edits (Re-roll, pin, replace, style, retime),
// and undo / redo over the plan history kept here. The motion is the server's float32 BVH
// channel values (dancegraph/web/direct.py); an edit answers only the frames it changed,
// written in place (viewer.js patchMotion); undo and redo reuse the frames kept here and
// send no request. The 3D view keeps playing at the audio element's time throughout.
import { $, api, setStatus, state } from './api.js';
import { patchMotion, requestRender, setMotion } from './viewer.js';

const hooks = { changed: () => {}, song: async () => {} };

/** ``changed()`` after every plan change; ``song(id)`` when a retime made a new song. */
export function onPlanChange(changed, song) { hooks.changed = changed; hooks.song = song; }

export const direct = {
  dance: null,     // dance (job) id
  layout: null, channels: null, stride: 0, nFrames: 0, fps: 30,
  history: [],     // [{version, plan, song, delta: {f0, f1, old, new} | null}]
  at: -1,          // index into history
  selected: null,  // segment index
  seed: 0,
  busy: false,
  timings: [],     // per edit: {op, server_ms, request_ms, page_ms, total_ms, ...} (edit())
  hash: null,
};

export const current = () => (direct.at >= 0 ? direct.history[direct.at] : null);
export const plan = () => { const h = current(); return h ? h.plan : null; };

/** Parse a packed motion answer: uint32 header length, JSON header, float32 values. */
export function unpack(buf) {
  const n = new DataView(buf).getUint32(0, true);
  const header = JSON.parse(new TextDecoder().decode(new Uint8Array(buf, 4, n)));
  const data = new Float32Array(buf, 4 + n);
  return { header, data };
}

async function fetchBinary(path, options = {}) {
  const headers = Object.assign({}, options.headers || {});
  const method = (options.method || 'GET').toUpperCase();
  if (method !== 'GET' && state.config) headers[state.config.token_header] = state.config.token;
  const res = await fetch(path, Object.assign({}, options, { headers }));
  if (!res.ok) {
    let msg = `${res.status} ${res.statusText}`;
    let remedy = null;
    try { const b = await res.json(); msg = b.error || msg; remedy = b.remedy || null; } catch (e) { /* keep */ }
    throw Object.assign(new Error(msg), { remedy });
  }
  return res.arrayBuffer();
}

async function sha256(arr) {
  const d = await crypto.subtle.digest('SHA-256', arr.buffer.slice(arr.byteOffset,
    arr.byteOffset + arr.byteLength));
  return Array.from(new Uint8Array(d)).map((b) => b.toString(16).padStart(2, '0')).join('');
}

async function rehash() { direct.hash = await sha256(direct.channels); }

/** Load the editable dance ``id`` (after its BVH built the figure). */
export async function loadSession(id, seed) {
  const { header, data } = unpack(await fetchBinary(`/api/dances/${id}/motion`));
  direct.dance = id;
  direct.layout = header.layout;
  direct.stride = header.layout.reduce((a, j) => a + j.channels.length, 0);
  direct.nFrames = header.n_frames;
  direct.fps = header.fps;
  direct.channels = new Float32Array(data); // our own copy
  direct.history = [{ version: header.version, plan: header.plan, song: header.plan.song, delta: null }];
  direct.at = 0;
  direct.selected = null;
  direct.seed = seed || 0;
  setMotion(direct.layout, direct.channels, direct.nFrames, direct.fps);
  await rehash();
  if (direct.hash !== header.hash) setStatus('motion hash mismatch after load', true);
  hooks.changed();
}

export function clearSession() {
  Object.assign(direct, { dance: null, layout: null, channels: null, history: [], at: -1,
    selected: null, hash: null });
  hooks.changed();
}

function applyFrames(f0, f1, values) {
  direct.channels.set(values, f0 * direct.stride);
  patchMotion(f0, f1, values);
}

/** The Resource Timing entry of the last request to ``url`` (its network times and the
 * server's Server-Timing figures), or null. */
function lastTiming(url) {
  const all = performance.getEntriesByType('resource').filter((e) => e.name === url);
  const e = all.length ? all[all.length - 1] : null;
  performance.clearResourceTimings(); // keep the buffer from filling over a long session
  return e;
}

// the next drawn frame's time (a hidden tab draws none: then after at most a second)
const nextFrame = () => new Promise((r) => {
  const done = () => r(performance.now());
  requestAnimationFrame(done);
  setTimeout(done, 1000);
});

/** Send an edit of the current version; apply the changed frames it answers.
 * ``keyAt`` is the triggering event's time stamp (the key press), for the timings. */
export async function edit(op, args = {}, keyAt = null) {
  const cur = current();
  if (!cur || direct.busy) return false;
  direct.busy = true;
  hooks.changed();
  const t0 = performance.now();
  const path = `/api/dances/${direct.dance}/edit`;
  try {
    const buf = await fetchBinary(path, {
      method: 'POST', headers: { 'Content-Type': 'application/json' },
      body: JSON.stringify(Object.assign({ base: cur.version, op }, args)),
    });
    const t1 = performance.now();
    const { header, data } = unpack(buf);
    const [f0, f1] = header.changed;
    let delta;
    if (header.full) { // another length (a retime): the whole motion
      delta = { full: true, old: direct.channels, oldN: direct.nFrames, new: new Float32Array(data),
        newN: header.n_frames };
      direct.channels = delta.new;
      direct.nFrames = header.n_frames;
      setMotion(direct.layout, direct.channels, direct.nFrames, direct.fps);
    } else {
      const s = direct.stride;
      delta = { f0, f1, old: direct.channels.slice(f0 * s, f1 * s), new: new Float32Array(data) };
      applyFrames(f0, f1, delta.new);
    }
    direct.history = direct.history.slice(0, direct.at + 1);
    direct.history.push({ version: header.version, plan: header.plan, song: header.plan.song, delta });
    direct.at = direct.history.length - 1;
    if (header.plan.song !== cur.song) await hooks.song(header.plan.song);
    const t2 = performance.now();
    hooks.changed();
    const t3 = await nextFrame(); // the first frame drawn with the new motion
    // key press -> request on the wire (page) -> answer received (server and loopback)
    // -> frame drawn with the new motion (page)
    const rt = lastTiming(new URL(path, location.href).href);
    const key = keyAt === null ? t0 : keyAt;
    const sent = rt && rt.requestStart > 0 ? rt.requestStart : t0;
    const got = rt && rt.responseEnd > 0 ? rt.responseEnd : t1;
    const st = {};
    for (const x of (rt && rt.serverTiming) || []) st[x.name] = x.duration;
    direct.timings.push({ op, server_ms: header.server_ms, server_cpu_ms: header.server_cpu_ms,
      server_timing: st, fetch_ms: t1 - t0, request_ms: got - sent, before_ms: sent - key,
      deliver_ms: t1 - got, apply_ms: t2 - t1, after_ms: t3 - got,
      page_ms: (sent - key) + (t3 - got), total_ms: t3 - key,
      changed: [f0, f1], frames: f1 - f0, bytes: buf.byteLength });
    await rehash();
    if (direct.hash !== header.hash) setStatus('motion hash mismatch after an edit', true);
    return true;
  } catch (e) {
    setStatus(`edit refused: ${e.message}`, true); // history and plan unchanged
    return false;
  } finally {
    direct.busy = false;
    hooks.changed();
  }
}

async function step(to) {
  if (to < 0 || to >= direct.history.length || to === direct.at || direct.busy) return;
  const dir = to < direct.at ? -1 : 1;
  while (direct.at !== to) {
    const entry = dir < 0 ? direct.history[direct.at] : direct.history[direct.at + 1];
    const d = entry.delta;
    if (d.full) {
      direct.channels = dir < 0 ? d.old : d.new;
      direct.nFrames = dir < 0 ? d.oldN : d.newN;
      setMotion(direct.layout, direct.channels, direct.nFrames, direct.fps);
    } else {
      applyFrames(d.f0, d.f1, dir < 0 ? d.old : d.new);
    }
    const before = current();
    direct.at += dir;
    if (current().song !== before.song) await hooks.song(current().song);
  }
  requestRender();
  hooks.changed();
  await rehash();
}

export const undo = () => step(direct.at - 1);
export const redo = () => step(direct.at + 1);

export async function reroll(t0, t1, keyAt = null) {
  direct.seed += 1;
  return edit('regenerate', { t0, t1, seed: direct.seed }, keyAt);
}

export async function togglePin(i) {
  const p = plan();
  if (!p || i === null || i === undefined) return false;
  return edit(p.segments[i].pinned ? 'unpin' : 'pin', { i: [i] });
}

export async function candidates(i) {
  const cur = current();
  return api(`/api/dances/${direct.dance}/candidates?v=${cur.version}&i=${i}`);
}

export function setSelected(i) {
  direct.selected = i;
  hooks.changed();
}

export function canEdit() { return !!direct.dance && !direct.busy; }
