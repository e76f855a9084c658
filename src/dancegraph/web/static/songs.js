// The song list, picking a song (its audio and beat analysis) and uploads.
import { $, api, fmt, setStatus, state } from './api.js';

const hooks = { onSelect: () => {}, onAnalysis: () => {} };

/** Called with the song when one is picked (the dance panel resets) / analysed. */
export function onSongChange(select, analysis) {
  hooks.onSelect = select;
  hooks.onAnalysis = analysis;
}

export async function loadSongs(selectId) {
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
  const known = (id) => id && songs.some((s) => s.id === id);
  const current = state.song && state.song.id;
  const id = [selectId, current, songs[0] && songs[0].id].find(known);
  if (id) {
    select.value = id;
    if (id !== current || selectId) await selectSong(id);
  }
}

export async function selectSong(id) {
  const song = state.songs.find((s) => s.id === id);
  if (!song) return;
  state.song = song;
  state.sel = null;
  state.analysis = null;
  hooks.onSelect(song); // a dance belongs to its song
  $('audio').src = `/api/songs/${id}/audio`;
  $('song-info').textContent = `${fmt(song.duration)}, ${song.sr} Hz` +
    (song.edits.length ? `, tempo edits: ${song.edits.join('; ')}` : '');
  $('dance-btn').disabled = false;
  setStatus('analysing beats…');
  try {
    const a = await api(`/api/songs/${id}/analysis`);
    if (state.song && state.song.id === id) {
      state.analysis = a;
      setStatus(a.bpm ? `${a.beats.length} beats, ${a.bpm.toFixed(1)} bpm` :
        (a.beat_error || 'no beats found'));
      hooks.onAnalysis(a);
    }
  } catch (e) {
    if (state.song && state.song.id === id) setStatus(`analysis failed: ${e.message}`, true);
  }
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
