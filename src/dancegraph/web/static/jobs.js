// Dance and MP4 jobs: start, poll (stages and their share), cancel, show the result.
// A result belongs to the song it was made for: switching song drops a running job's
// result (the job is cancelled) instead of loading it under another song's waveform.
import { $, api, postJSON, setStatus, state } from './api.js';
import { clearDance, loadBVH } from './viewer.js';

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

/** Forget the current dance and cancel its job (the song changed). */
export function resetDance() {
  const job = state.job;
  if (job) api(`/api/jobs/${job}`, { method: 'DELETE' }).catch(() => {});
  state.job = null;
  state.jobSong = null;
  state.files = null;
  state.danceSong = null;
  state.stages = [];
  clearDance();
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
    const { job } = await postJSON('/api/dance', { song: songId, seed });
    state.job = job;
    state.jobSong = songId;
    state.lastSeed = seed;
    $('cancel-btn').hidden = false;
    const st = await pollJob(job, $('progress'), $('job-msg'), songId);
    await showDance(st, songId);
  } catch (e) {
    if (e.stale) return; // a result for a song no longer shown
    if (e.cancelled) setStatus('dance cancelled');
    else setStatus(`dance failed: ${e.message}`, true);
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
  $('dance-btn').addEventListener('click', dance);
  $('cancel-btn').addEventListener('click', cancel);
}
