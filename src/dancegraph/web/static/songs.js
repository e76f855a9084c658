// The song list, picking a song (its audio and beat analysis) and uploads.
import { $, api, fmt, setStatus, state } from './api.js';

const hooks = { onSelect: () => {}, onAnalysis: () => {} };

/** The Beats control as query parameters (set by jobs.js). */
export const beatsQuery = { get: () => '' };

/** Fetch the current song's analysis for the current Beats choice. */
let analysisRequest = 0;

export async function refreshAnalysis() {
  if (!state.song) return;
  const id = state.song.id;
  const q = beatsQuery.get();
  const mine = ++analysisRequest; // an older answer arriving late is dropped
  setStatus('analysing beats…');
  try {
    const a = await api(`/api/songs/${id}/analysis${q ? `?${q}` : ''}`);
    if (mine !== analysisRequest) return;
    if (state.song && state.song.id === id) {
      state.analysis = a;
      if (a.duration && (!state.song.duration || !state.song.sr)) {
        state.song.duration = a.duration; state.song.sr = a.sr; // header without a length
      }
      $('song-info').textContent = `${fmt(a.duration)}, ${a.sr} Hz` +
        (state.song.edits.length ? `, tempo edits: ${state.song.edits.join('; ')}` : '');
      setStatus(a.beats.length >= 2 ? `${a.beats.length} beats, ${a.downbeats.length} downbeats, ` +
        `${a.bpm.toFixed(1)} bpm` : (a.beat_error || 'no beats found'), !!a.beat_error);
      hooks.onAnalysis(a);
    }
  } catch (e) {
    if (mine === analysisRequest && state.song && state.song.id === id) {
      setStatus(`analysis failed: ${e.message}`, true);
      hooks.onAnalysis(null, e);
    }
  }
}

/** Called with the song when one is picked (the dance panel resets) / analysed. */
export function onSongChange(select, analysis) {
  hooks.onSelect = select;
  hooks.onAnalysis = analysis;
}

function fillSongs(songs) {
  state.songs = songs;
  const select = $('song-select');
  select.innerHTML = '';
  for (const s of songs) {
    const opt = document.createElement('option');
    opt.value = s.id;
    opt.textContent = `${s.name} (${fmt(s.duration)})`;
    select.appendChild(opt);
  }
}

/** A retime made song ``id`` from the danced one: show it, keeping the dance. */
export async function adoptSong(id) {
  fillSongs((await api('/api/songs')).songs);
  await selectSong(id, { keepDance: true });
}

export async function loadSongs(selectId) {
  const { songs } = await api('/api/songs');
  fillSongs(songs);
  const select = $('song-select');
  const known = (id) => id && songs.some((s) => s.id === id);
  const current = state.song && state.song.id;
  const id = [selectId, current, songs[0] && songs[0].id].find(known);
  if (id) {
    select.value = id;
    if (id !== current || selectId) await selectSong(id);
  }
}

export async function selectSong(id, { keepDance = false } = {}) {
  const song = state.songs.find((s) => s.id === id);
  if (!song) return;
  if (keepDance) { // a retime: the dance stays, the audio and waveform follow the new song
    state.song = song;
    $('song-select').value = id;
    const audio = $('audio');
    const t = audio.currentTime, playing = !audio.paused;
    audio.src = `/api/songs/${id}/audio`;
    audio.currentTime = Math.min(t, song.duration);
    if (playing) audio.play().catch(() => {});
    state.danceSong = id;
    await refreshAnalysis();
    return;
  }
  state.song = song;
  state.sel = null;
  state.analysis = null;
  hooks.onSelect(song); // a dance belongs to its song
  $('audio').src = `/api/songs/${id}/audio`;
  $('song-info').textContent = `${fmt(song.duration)}, ${song.sr} Hz` +
    (song.edits.length ? `, tempo edits: ${song.edits.join('; ')}` : '');
  $('dance-btn').disabled = false;
  await refreshAnalysis();
}

const FORMATS = 'WAV, FLAC, Ogg or MP3';

export async function upload(file) {
  if (!file) return;
  const cap = state.config ? state.config.max_upload_mb : Infinity;
  if (file.size === 0) {
    setStatus(`upload refused: ${file.name} is empty; choose an audio file (${FORMATS})`, true);
    return;
  }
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

export function initSongs() {
  $('song-select').addEventListener('change', (ev) => selectSong(ev.target.value));
  const input = $('upload');
  input.addEventListener('change', (ev) => {
    upload(ev.target.files[0]);
    input.value = ''; // the same file again is a new upload
  });
  $('upload-btn').addEventListener('click', () => input.click()); // keyboard-reachable
}
