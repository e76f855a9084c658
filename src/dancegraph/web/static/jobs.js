// Dance and MP4 jobs: start, poll (stages and their share), cancel, show the result.
// A result belongs to the song it was made for: switching song drops a running job's
// result (the job is cancelled) instead of loading it under another song's waveform.
import { $, api, postJSON, setStatus, state } from './api.js';
import { clearSession, loadSession } from './direct.js';
import { beatsQuery, refreshAnalysis } from './songs.js';
import { clearDance, loadBVH } from './viewer.js';

// ------------------------------------------------------------------ the Beats control
export const beats = { octave: 0, file: null, fileName: '' };

/** The Beats control's fields, as the dance request and the analysis take them. */
export function beatsChoice() {
  const source = $('beats-source').value;
  const c = { preset: $('preset').value, source, octave: beats.octave };
  if (source === 'detected' && $('tracker').value) c.tracker = $('tracker').value;
  const tracker = c.tracker || ($('preset').value === 'paper' ? 'paper' : 'default');
  if (source === 'detected' && tracker === 'paper') {
    if ($('paper-order').value) c.order = Number($('paper-order').value);
    if ($('paper-cutoff').value) c.cutoff_hz = Number($('paper-cutoff').value);
    if ($('paper-zero').checked) c.zero_phase = true;
  }
  if (source === 'grid') c.bpm = $('grid-bpm').value ? Number($('grid-bpm').value) : null;
  if (source === 'file') c.beats_file = beats.file;
  const lockDefault = $('preset').value !== 'paper';
  if ($('foot-lock').checked !== lockDefault) c.foot_lock = $('foot-lock').checked;
  return c;
}

function choiceQuery() {
  const c = beatsChoice();
  if ((c.source === 'grid' && !c.bpm) || (c.source === 'file' && !c.file && !c.beats_file)) {
    return null; // not complete yet
  }
  delete c.foot_lock; // does not change the beats
  return Object.entries(c).filter(([, v]) => v !== undefined && v !== null && v !== '')
    .map(([k, v]) => `${k}=${encodeURIComponent(v)}`).join('&');
}

/** The library's styles for the style choice (none listed when it has no tags). */
async function loadStyles() {
  try {
    const { styles } = await api('/api/styles');
    const sel = $('dance-style');
    for (const s of styles) {
      const o = document.createElement('option');
      o.value = s; o.textContent = s;
      sel.appendChild(o);
    }
    sel.disabled = !styles.length;
    sel.title = styles.length ? '' : 'the library has no style tags';
  } catch (e) { /* the first dance reports a missing library */ }
}

function showBeatsFields() {
  $('dance-style').parentElement.hidden = $('preset').value !== 'default';
  $('repeats').parentElement.hidden = $('preset').value !== 'default';
  const source = $('beats-source').value;
  const tracker = $('tracker').value || ($('preset').value === 'paper' ? 'paper' : 'default');
  $('tracker-label').hidden = source !== 'detected';
  $('paper-opts').hidden = source !== 'detected' || tracker !== 'paper';
  $('grid-label').hidden = source !== 'grid';
  $('file-label').hidden = source !== 'file';
}

async function beatsChanged() {
  showBeatsFields();
  const q = choiceQuery();
  if (q === null) return;
  state.danceBeats = null; // the markers follow the choice until the next dance
  await refreshAnalysis();
}

/** The bpm beside the Dance button (the analysis of the current choice). */
export function showTempo(a) {
  $('dance-bpm').textContent = a && a.bpm ? a.bpm.toFixed(1) : '—';
  if (a && a.remedy) showRemedy(a.remedy, a.beat_error);
}

// ------------------------------------------------------------------ remedies
const REMEDY_TEXT = {
  bpm: 'type the tempo in the bpm field below (a steady grid) and dance again',
  beats_file: 'choose a beats file: one beat time in seconds per line',
  audio_file: 'choose another audio file (WAV, FLAC, Ogg or MP3)',
  search: 'try another seed, the other preset, or other beats',
  parameter: 'correct the field the message names',
  library: 'this server has no usable motion library (see dancegraph doctor)',
  install_ffmpeg: 'MP4 export needs ffmpeg on the server',
};

/** Show the page's own remedy for an error's remedy key (a field to fill, a file). */
export function showRemedy(key, message) {
  const el = $('remedy');
  if (!key) { el.hidden = true; el.textContent = ''; return; }
  el.hidden = false;
  el.dataset.remedy = key;
  el.textContent = `${message ? `${message} — ` : ''}${REMEDY_TEXT[key] || ''}`;
  if (key === 'bpm') {
    $('beats-source').value = 'grid';
    showBeatsFields();
    $('grid-bpm').focus();
  } else if (key === 'beats_file') {
    $('beats-source').value = 'file';
    showBeatsFields();
    $('beats-upload-btn').focus();
  }
}

async function uploadBeats(file) {
  if (!file) return;
  try {
    const info = await api('/api/beats', {
      method: 'POST', body: file,
      headers: { 'X-Filename': encodeURIComponent(file.name), 'Content-Type': 'text/plain' },
    });
    beats.file = info.id;
    beats.fileName = info.name;
    $('beats-file-name').textContent = `${info.name}: ${info.times.length} beats`;
    showRemedy(null);
    await beatsChanged();
  } catch (e) {
    setStatus(`beats file refused: ${e.message}`, true);
    showRemedy('beats_file');
  }
}

/** The seed field as an integer in [0, 2**32), or an error naming what is wrong. */
export function readSeed() {
  const text = $('seed').value.trim();
  if (text === '') return 0;
  const n = Number(text);
  if (!Number.isInteger(n) || n < 0 || n >= 2 ** 32) {
    throw new Error(`seed must be a whole number from 0 to ${2 ** 32 - 1}, got "${text}"`);
  }
  return n;
}

function showProgress(bar, msg, st) {
  bar.value = st.progress;
  const stage = st.stage || st.message || '';
  msg.textContent = `${Math.round(st.progress * 100)} % ${stage}`;
  if (st.stages && bar.id === 'progress') { // each stage with its share of the work
    const ol = $('stages');
    ol.innerHTML = '';
    for (const s of st.stages) {
      const li = document.createElement('li');
      li.textContent = `${s.name} ${Math.round(s.share * 100)} %`;
      li.className = s.done ? 'done' : 'running';
      ol.appendChild(li);
    }
  }
}

async function pollJob(id, bar, msg, songId) {
  for (;;) {
    const st = await api(`/api/jobs/${id}`);
    if (songId && (!state.song || state.song.id !== songId)) {
      throw Object.assign(new Error('the song changed'), { stale: true });
    }
    showProgress(bar, msg, st);
    if (st.stages) state.stages = st.stages;
    if (st.status === 'done') return st;
    if (st.status === 'cancelled') throw Object.assign(new Error('cancelled'), { cancelled: true });
    if (st.status === 'error') throw Object.assign(new Error(st.error || 'job failed'), { remedy: st.remedy });
    await new Promise((r) => setTimeout(r, 250));
  }
}

function link(href, text, download) {
  const a = document.createElement('a');
  a.href = href; a.textContent = text;
  if (download) a.download = download;
  return a;
}

/** Forget the current dance and cancel its job (the song changed). */
export function resetDance() {
  const job = state.job;
  if (job) api(`/api/jobs/${job}`, { method: 'DELETE' }).catch(() => {});
  state.job = null;
  state.jobSong = null;
  state.files = null;
  state.danceSong = null;
  state.stages = [];
  state.danceBeats = null;
  beats.octave = 0;
  clearSession();
  clearDance();
  $('stages').innerHTML = '';
  $('downloads').innerHTML = '';
  $('progress').value = 0;
  $('job-msg').textContent = '';
  $('cancel-btn').hidden = true;
  $('dance-btn').disabled = !state.song;
}

async function cancel() {
  if (!state.job) return;
  try {
    await api(`/api/jobs/${state.job}`, { method: 'DELETE' });
  } catch (e) {
    setStatus(`cancel failed: ${e.message}`, true);
  }
}

async function dance() {
  if (!state.song) return;
  let seed;
  try { seed = readSeed(); } catch (e) { setStatus(e.message, true); return; }
  const songId = state.song.id;
  $('dance-btn').disabled = true;
  $('downloads').innerHTML = '';
  try {
    showRemedy(null);
    const choice = beatsChoice();
    if (choice.source === 'grid' && !choice.bpm) throw Object.assign(new Error('no bpm given'), { remedy: 'bpm' });
    if (choice.source === 'file' && !choice.beats_file) throw Object.assign(new Error('no beats file chosen'), { remedy: 'beats_file' });
    const params = {};
    if ($('preset').value === 'default') { // the paper preset ignores the song's structure
      if ($('dance-style').value) params.style = [$('dance-style').value];
      if ($('repeats').value !== 'vary') params.repeats = $('repeats').value;
    }
    const { job } = await postJSON('/api/dance', Object.assign({ song: songId, seed, params }, choice));
    state.job = job;
    state.jobSong = songId;
    state.lastSeed = seed;
    $('cancel-btn').hidden = false;
    const st = await pollJob(job, $('progress'), $('job-msg'), songId);
    await showDance(st, songId);
  } catch (e) {
    if (e.stale) return; // a result for a song no longer shown
    if (e.cancelled) setStatus('dance cancelled');
    else {
      setStatus(`dance failed: ${e.message}`, true);
      if (e.remedy) showRemedy(e.remedy, e.message);
    }
  } finally {
    if (state.jobSong === songId) {
      $('cancel-btn').hidden = true;
      state.job = null;
    }
    $('dance-btn').disabled = !state.song;
  }
}

async function showDance(st, songId) {
  const text = await (await fetch(st.files.bvh)).text();
  if (!state.song || state.song.id !== songId) return;
  state.files = st.files;
  const dl = $('downloads');
  dl.innerHTML = '';
  dl.appendChild(link(st.files.bvh, 'dance.bvh', 'dance.bvh'));
  if (st.files.report) dl.appendChild(link(st.files.report, 'report.json', 'report.json'));
  if (state.config && state.config.video) dl.appendChild(videoButton(st.id, songId));
  loadBVH(text);
  state.danceSong = songId;
  state.danceBeats = st.report && Array.isArray(st.report.beats) ? st.report.beats : null;
  if (st.editable) await loadSession(st.id, state.lastSeed);
  const src = st.files.audio;
  const audio = $('audio');
  if (src && !audio.src.endsWith(src)) audio.src = src;
  audio.currentTime = 0;
  setStatus(`dance ready: ${state.dance.nFrames} frames at ${state.dance.fps.toFixed(1)} fps` +
    ' — press play');
}

function videoButton(danceJob, songId) {
  const b = document.createElement('button');
  b.textContent = 'Make MP4';
  b.addEventListener('click', async () => {
    b.disabled = true;
    const bar = $('video-progress'), msg = $('video-msg');
    bar.hidden = false;
    try {
      const { job } = await postJSON(`/api/jobs/${danceJob}/video`, {});
      const vs = await pollJob(job, bar, msg, songId);
      b.replaceWith(link(vs.files.mp4, 'dance.mp4', 'dance.mp4'));
    } catch (e) {
      if (!e.stale) setStatus(`video failed: ${e.message}`, true);
      b.disabled = false;
    } finally {
      bar.hidden = true;
      msg.textContent = '';
    }
  });
  return b;
}

export function initJobs() {
  beatsQuery.get = () => choiceQuery() || '';
  for (const id of ['preset', 'beats-source', 'tracker', 'paper-order', 'paper-cutoff',
    'paper-zero', 'grid-bpm']) $(id).addEventListener('change', beatsChanged);
  $('preset').addEventListener('change', () => { $('foot-lock').checked = $('preset').value !== 'paper'; });
  $('half-btn').addEventListener('click', () => { beats.octave = Math.max(-2, beats.octave - 1); beatsChanged(); });
  $('double-btn').addEventListener('click', () => { beats.octave = Math.min(2, beats.octave + 1); beatsChanged(); });
  const input = $('beats-upload');
  input.addEventListener('change', (ev) => { uploadBeats(ev.target.files[0]); input.value = ''; });
  $('beats-upload-btn').addEventListener('click', () => input.click());
  showBeatsFields();
  loadStyles();
  $('dance-btn').addEventListener('click', dance);
  $('cancel-btn').addEventListener('click', cancel);
}
