// The waveform with its beats, the region selection (drag; click seeks) and tempo edits.
import { $, fmt, postJSON, setStatus, state } from './api.js';
import { direct, edit } from './direct.js';
import { loadSongs } from './songs.js';
import { drawTimeline } from './timeline.js';

const wave = () => $('waveform');
const audio = () => $('audio');

function waveX(t) { return (t / (state.song ? state.song.duration : 1)) * wave().width; }
function waveT(clientX) {
  const r = wave().getBoundingClientRect();
  const f = Math.min(1, Math.max(0, (clientX - r.left) / r.width));
  return f * (state.song ? state.song.duration : 0);
}

export function drawWaveform() {
  const cv = wave();
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(cv.clientWidth * dpr));
  const h = Math.max(1, Math.round(cv.clientHeight * dpr));
  if (cv.width !== w || cv.height !== h) { cv.width = w; cv.height = h; }
  const g = cv.getContext('2d');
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
  // the beats in use: the dance's (report.json / its plan) once danced, else the choice's
  const danced = state.danceBeats && state.danceSong === (state.song && state.song.id);
  const planBeats = direct.at >= 0 ? direct.history[direct.at].plan.beats : null;
  const beats = planBeats || (danced ? state.danceBeats : a.beats);
  state.markers = beats;
  g.fillStyle = '#4aa3ff';
  for (const t of beats) g.fillRect(waveX(t) - dpr / 2, h * 0.72, dpr, h * 0.28);
  g.fillStyle = '#ff5470';
  const downs = direct.at >= 0 ? direct.history[direct.at].plan.downbeats : a.downbeats;
  for (const t of downs) g.fillRect(waveX(t) - dpr, 0, 2 * dpr, h * 0.2);
  moveWaveHead();
}

/** Put the waveform's playhead (an element over the canvas) at the audio's time. */
export function moveWaveHead() {
  const d = state.song ? state.song.duration : 0;
  const x = d > 0 ? ((audio().currentTime || 0) / d) * wave().clientWidth : 0;
  $('wave-head').style.transform = `translateX(${x.toFixed(1)}px)`;
}

export function updateSelection() {
  const s = state.sel;
  $('sel-text').textContent = s ? `${s.start.toFixed(2)}–${s.end.toFixed(2)} s` : 'none';
  $('apply-tempo').disabled = !s || s.end - s.start < 0.25;
  $('play-sel').disabled = !s;
  drawWaveform();
  drawTimeline();
}

async function applyTempo() {
  if (!state.song || !state.sel) return;
  const bpm = $('tempo-bpm').value;
  const body = { start: state.sel.start, end: state.sel.end };
  if (bpm) body.bpm = Number(bpm); else body.rate = Number($('tempo-rate').value);
  setStatus('stretching the region (WSOLA)…');
  $('apply-tempo').disabled = true;
  if (direct.dance && state.danceSong === state.song.id) {
    // a dance is loaded: keep it and retime it onto the edited song's beats
    const ok = await edit('retime', body);
    if (ok) setStatus(`tempo edited; the dance was kept and retimed (${state.song.name})`);
    updateSelection();
    return;
  }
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
}

export function initWaveform() {
  const cv = wave();
  let drag = null;
  cv.addEventListener('pointerdown', (ev) => {
    if (!state.song) return;
    drag = { t0: waveT(ev.clientX), x0: ev.clientX };
    cv.setPointerCapture(ev.pointerId);
  });
  cv.addEventListener('pointermove', (ev) => {
    if (!drag || Math.abs(ev.clientX - drag.x0) < 3) return;
    const t = waveT(ev.clientX);
    state.sel = { start: Math.min(drag.t0, t), end: Math.max(drag.t0, t) };
    updateSelection();
  });
  cv.addEventListener('pointerup', (ev) => {
    if (!drag) return;
    if (Math.abs(ev.clientX - drag.x0) < 3) { audio().currentTime = drag.t0; }
    drag = null;
  });
  $('play-sel').addEventListener('click', () => {
    if (!state.sel) return;
    audio().currentTime = state.sel.start;
    state.playUntil = state.sel.end;
    audio().play();
  });
  $('apply-tempo').addEventListener('click', applyTempo);
  window.addEventListener('resize', drawWaveform);
}

export { fmt };
