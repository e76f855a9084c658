// dancegraph web app, the entry module: wires the song list (songs.js), the waveform and
// tempo edits (waveform.js), dance / MP4 jobs (jobs.js) and the three.js view (viewer.js),
// and exposes window.dancegraph for the browser tests.
import { $, api, setStatus, state } from './api.js';
import { initJobs, resetDance } from './jobs.js';
import { initSongs, loadSongs, onSongChange } from './songs.js';
import { initViewer, onFrame, requestRender } from './viewer.js';
import { drawWaveform, initWaveform, updateSelection } from './waveform.js';

const audio = $('audio');

onSongChange(() => { resetDance(); updateSelection(); }, () => drawWaveform());
onFrame((playing) => { if (playing && state.analysis) drawWaveform(); });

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
  danceSong: () => state.danceSong,
  job: () => state.job,
  lastSeed: () => state.lastSeed,
  stages: () => state.stages,
  analysis: () => state.analysis,
  files: () => state.files,
  error: () => state.error,
  ready: () => !!state.dance,
  loaded: () => state.loaded === true,
  requestRender,
};

// ----------------------------------------------------------------------------- start
initSongs();
initWaveform();
initJobs();
initViewer();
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
