// dancegraph web app, the entry module: wires the song list (songs.js), the waveform and
// tempo edits (waveform.js), dance / MP4 jobs (jobs.js) and the three.js view (viewer.js),
// and exposes window.dancegraph for the browser tests.
import { $, api, setStatus, state } from './api.js';
import {
  candidates, canEdit, direct, edit, onPlanChange, plan, redo, reroll, setSelected, togglePin, undo,
} from './direct.js';
import { initJobs, resetDance, showTempo } from './jobs.js';
import { adoptSong, initSongs, loadSongs, onSongChange } from './songs.js';
import { drawTimeline, initTimeline, moveTimelineHead, tl } from './timeline.js';
import { initViewer, onFrame, requestRender, software } from './viewer.js';
import { drawWaveform, initWaveform, moveWaveHead, updateSelection } from './waveform.js';

const audio = $('audio');
const KIND_NAMES = { big: 'big move', tiny: 'small move' };

function redraw() { drawWaveform(); drawTimeline(); }

onSongChange(() => { resetDance(); updateSelection(); drawTimeline(); },
  (a) => { showTempo(a); redraw(); });
// after each drawn frame only the playheads move (the canvases redraw on changes)
onFrame(() => { moveWaveHead(); moveTimelineHead(); });

// ------------------------------------------------------------------ directing the dance
function refreshControls() {
  const p = plan();
  const ok = canEdit();
  $('reroll-btn').disabled = !ok || !state.sel;
  $('pin-btn').disabled = !ok || direct.selected === null;
  $('cand-btn').disabled = !ok || direct.selected === null;
  $('undo-btn').disabled = !ok || direct.at <= 0;
  $('redo-btn').disabled = !ok || direct.at < 0 || direct.at >= direct.history.length - 1;
  $('style-btn').disabled = !ok || tl.section === null || !$('style-select').value;
  const styles = p ? p.styles : [];
  const sel = $('style-select');
  if (sel.dataset.styles !== styles.join(',')) {
    sel.dataset.styles = styles.join(',');
    // the names come from the library's library.json: set as text, never as markup
    sel.replaceChildren(new Option('any', ''), ...styles.map((x) => new Option(x, x)));
    sel.title = styles.length ? '' : 'the library has no style tags';
  }
  const seg = p && direct.selected !== null ? p.segments[direct.selected] : null;
  const kind = seg ? (seg.transition ? 'transition' : KIND_NAMES[seg.kind] || seg.kind) : '';
  $('seg-info').textContent = seg ? `segment ${seg.i}: ${seg.clip} (${kind}${seg.style ?
    `, ${seg.style}` : ''}) ${seg.t_start.toFixed(2)}–${seg.t_end.toFixed(2)} s, σ ` +
    `${seg.sigma.toFixed(2)}` + (seg.pinned ? ' · pinned' : '') :
    (p ? `${p.segments.length} segments, plan v${p.version}` : '');
  redraw();
}

onPlanChange(refreshControls, (songId) => adoptSong(songId));

async function doReroll(ev) {
  if (!canEdit() || !state.sel) return;
  await reroll(state.sel.start, state.sel.end, ev && ev.timeStamp ? ev.timeStamp : null);
}

async function doPin() {
  if (canEdit() && direct.selected !== null) await togglePin(direct.selected);
}

async function showCandidates() {
  const menu = $('cand-menu');
  if (!menu.hidden) { menu.hidden = true; return; }
  const i = direct.selected;
  if (i === null) return;
  menu.innerHTML = '<li class="muted">finding what fits…</li>';
  menu.hidden = false;
  try {
    const { candidates: list, total } = await candidates(i);
    menu.innerHTML = '';
    const seg = plan().segments[i];
    if (list.length) {
      const head = document.createElement('li');
      head.className = 'muted';
      head.setAttribute('role', 'presentation');
      const n = list.length;
      const shown = total > n ? `the best ${n} of the ${total} segments that fit there` :
        `${n} ${n === 1 ? 'segment fits' : 'segments fit'} there`;
      head.textContent = `replace segment ${i} (${seg.clip}): ${shown} ` +
        '(σ: its time stretch to the beats, 1 = its own speed):';
      menu.appendChild(head);
    } else {
      menu.innerHTML = '<li class="muted">nothing else fits between its neighbours: '
        + 'select a range around it and Re-roll (R) instead</li>';
    }
    for (const c of list) {
      const li = document.createElement('li');
      const b = document.createElement('button');
      b.type = 'button';
      b.setAttribute('role', 'menuitem');
      const at = c.clip_time ? ` ${c.clip_time[0].toFixed(1)}–${c.clip_time[1].toFixed(1)} s` : '';
      b.textContent = `${c.clip}${at} (${KIND_NAMES[c.kind] || c.kind}) · σ ${Number(c.sigma).toFixed(2)}`
        + ` · ${c.join === 'edge' ? 'joins along the graph' : 'joins through a fresh blend'}`;
      b.addEventListener('click', async () => {
        menu.hidden = true;
        await edit('replace', { i, segment: c.segment });
      });
      li.appendChild(b);
      menu.appendChild(li);
    }
  } catch (e) {
    menu.hidden = true;
    setStatus(`candidates: ${e.message}`, true);
  }
}

async function setSectionStyle() {
  const sections = (state.analysis && state.analysis.sections) || [];
  const s = sections[tl.section];
  const style = $('style-select').value;
  if (!s || !style) return;
  direct.seed += 1;
  await edit('regenerate', { t0: s.start, t1: s.end, seed: direct.seed, style });
}

function initDirect() {
  initTimeline({
    onSelectSegment: (i) => { setSelected(i); $('cand-menu').hidden = true; },
    onSelectRange: (a, b) => { state.sel = { start: a, end: b }; updateSelection(); refreshControls(); },
    onSection: (s) => {
      if (s) { state.sel = { start: s.start, end: s.end }; updateSelection(); }
      refreshControls();
    },
  });
  $('reroll-btn').addEventListener('click', doReroll);
  $('pin-btn').addEventListener('click', doPin);
  $('cand-btn').addEventListener('click', showCandidates);
  $('undo-btn').addEventListener('click', undo);
  $('redo-btn').addEventListener('click', redo);
  $('style-btn').addEventListener('click', setSectionStyle);
  $('style-select').addEventListener('change', refreshControls);
  $('waveform').addEventListener('pointerup', () => setTimeout(refreshControls, 0));
  document.addEventListener('keydown', (ev) => {
    const tag = (ev.target && ev.target.tagName) || '';
    if (['INPUT', 'SELECT', 'TEXTAREA'].includes(tag)) return;
    const k = ev.key.toLowerCase();
    if ((ev.ctrlKey || ev.metaKey) && k === 'z') {
      ev.preventDefault();
      if (ev.shiftKey) redo(); else undo();
    } else if (!ev.ctrlKey && !ev.metaKey && !ev.altKey && k === 'r') {
      ev.preventDefault();
      doReroll(ev);
    } else if (!ev.ctrlKey && !ev.metaKey && !ev.altKey && k === 'p') {
      ev.preventDefault();
      doPin();
    }
  });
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
  softwareRendering: () => software,
  pixelRatio: () => state.pixelRatio,
  song: () => (state.song ? state.song.id : null),
  danceSong: () => state.danceSong,
  job: () => state.job,
  lastSeed: () => state.lastSeed,
  stages: () => state.stages,
  analysis: () => state.analysis,
  files: () => state.files,
  error: () => state.error,
  ready: () => !!state.dance,
  // directing (timeline, edits, undo): the plan shown, its version, the motion's hash
  editable: () => !!direct.dance && !!direct.channels,
  plan: () => plan(),
  version: () => (direct.at >= 0 ? direct.history[direct.at].version : null),
  historyLength: () => direct.history.length,
  historyAt: () => direct.at,
  motionHash: () => direct.hash,
  channelsSlice: (f0, f1) => (direct.channels ?
    Array.from(direct.channels.slice(f0 * direct.stride, f1 * direct.stride)) : null),
  stride: () => direct.stride,
  busy: () => direct.busy,
  editTimings: () => direct.timings,
  selectedSegment: () => direct.selected,
  markers: () => state.markers || [],
  setSelection: (a, b) => { state.sel = { start: a, end: b }; updateSelection(); refreshControls(); },
  sections: () => (state.analysis ? state.analysis.sections : []),
  loaded: () => state.loaded === true,
  requestRender,
};

// ----------------------------------------------------------------------------- start
initSongs();
initWaveform();
initJobs();
initViewer();
initDirect();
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
