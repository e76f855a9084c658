// The timeline under the waveform: the song's sections as labelled bands (top strip) and
// the dance's segments as blocks on the beat grid (colour by kind, label clip · style,
// pinned ones marked), with the playhead shared with the audio and the 3D view.
// Click a block to select it; drag to select a range (shared with the waveform's);
// a click on a band selects its section (for its style).
import { $, state } from './api.js';
import { direct, plan } from './direct.js';

const KIND_COLOURS = { big: '#ff9f43', tiny: '#4aa3ff', calm: '#6c7a89', settle: '#6c7a89' };
const BAND_H = 18;
const cv = () => $('timeline');
const dur = () => (plan() ? plan().duration : (state.song ? state.song.duration : 1)) || 1;
const tx = (t, w) => (t / dur()) * w;

export const tl = { section: null };

function colour(seg) {
  if (seg.transition || seg.fresh) return '#7d5fff';
  return KIND_COLOURS[seg.kind] || '#9aa0aa';
}

export function drawTimeline() {
  const c = cv();
  const dpr = window.devicePixelRatio || 1;
  const w = Math.max(1, Math.round(c.clientWidth * dpr));
  const h = Math.max(1, Math.round(c.clientHeight * dpr));
  if (c.width !== w || c.height !== h) { c.width = w; c.height = h; }
  const g = c.getContext('2d');
  g.fillStyle = '#111318';
  g.fillRect(0, 0, w, h);
  const bandH = BAND_H * dpr;
  // sections
  const sections = (state.analysis && state.analysis.sections) || [];
  g.font = `${11 * dpr}px system-ui, sans-serif`;
  g.textBaseline = 'middle';
  sections.forEach((s, k) => {
    const x0 = tx(s.start, w), x1 = tx(s.end, w);
    const hue = (s.label.charCodeAt(0) - 65) * 67 % 360;
    g.fillStyle = `hsla(${hue}, 45%, 55%, ${tl.section === k ? 0.6 : 0.32})`;
    g.fillRect(x0, 0, Math.max(1, x1 - x0 - dpr), bandH);
    g.fillStyle = '#e6e6e6';
    g.fillText(s.label, x0 + 4 * dpr, bandH / 2);
  });
  const p = plan();
  const y0 = bandH + 3 * dpr, bh = h - y0 - 2 * dpr;
  if (state.sel) {
    g.fillStyle = 'rgba(255, 159, 67, 0.22)';
    const x0 = tx(state.sel.start, w);
    g.fillRect(x0, 0, tx(state.sel.end, w) - x0, h);
  }
  if (p) {
    // beat grid
    g.fillStyle = 'rgba(255,255,255,0.12)';
    for (const t of p.beats) g.fillRect(tx(t, w), y0, dpr, bh);
    for (const s of p.segments) {
      const x0 = tx(s.t_start, w), x1 = tx(s.t_end, w);
      g.fillStyle = colour(s);
      g.globalAlpha = direct.selected === s.i ? 1 : 0.75;
      g.fillRect(x0 + dpr / 2, y0, Math.max(dpr, x1 - x0 - dpr), bh);
      g.globalAlpha = 1;
      if (s.pinned) { // a pin: a white bar on top and a dot
        g.fillStyle = '#ffffff';
        g.fillRect(x0 + dpr / 2, y0, Math.max(dpr, x1 - x0 - dpr), 3 * dpr);
        g.beginPath();
        g.arc(x0 + 5 * dpr, y0 + 9 * dpr, 3 * dpr, 0, 2 * Math.PI);
        g.fill();
      }
      if (direct.selected === s.i) {
        g.strokeStyle = '#ffffff';
        g.lineWidth = 2 * dpr;
        g.strokeRect(x0 + dpr, y0 + dpr, Math.max(dpr, x1 - x0 - 2 * dpr), bh - 2 * dpr);
      }
      const label = s.style ? `${s.clip} · ${s.style}` : s.clip;
      if (x1 - x0 > 30 * dpr) {
        g.save();
        g.beginPath();
        g.rect(x0, y0, x1 - x0, bh);
        g.clip();
        g.fillStyle = '#111';
        g.fillText(label, x0 + 3 * dpr, y0 + bh * 0.62);
        g.restore();
      }
    }
  } else {
    g.fillStyle = '#9aa0aa';
    g.fillText('dance to see its segments here', 8 * dpr, y0 + bh / 2);
  }
  moveTimelineHead();
}

/** Put the timeline's playhead (an element over the canvas) at the audio's time. */
export function moveTimelineHead() {
  const x = tx($('audio').currentTime || 0, cv().clientWidth);
  $('timeline-head').style.transform = `translateX(${x.toFixed(1)}px)`;
}

function timeAt(clientX) {
  const r = cv().getBoundingClientRect();
  return Math.min(1, Math.max(0, (clientX - r.left) / r.width)) * dur();
}

/** The segment index at time ``t`` (or null). */
export function segmentAt(t) {
  const p = plan();
  if (!p) return null;
  const s = p.segments.find((x) => x.t_start <= t && t < x.t_end);
  return s ? s.i : null;
}

export function initTimeline({ onSelectSegment, onSelectRange, onSection }) {
  const c = cv();
  let drag = null;
  c.addEventListener('pointerdown', (ev) => {
    drag = { t0: timeAt(ev.clientX), x0: ev.clientX, y: ev.offsetY };
    c.setPointerCapture(ev.pointerId);
  });
  c.addEventListener('pointermove', (ev) => {
    if (!drag || Math.abs(ev.clientX - drag.x0) < 3) return;
    const t = timeAt(ev.clientX);
    onSelectRange(Math.min(drag.t0, t), Math.max(drag.t0, t));
  });
  c.addEventListener('pointerup', (ev) => {
    if (!drag) return;
    if (Math.abs(ev.clientX - drag.x0) < 3) {
      const t = drag.t0;
      if (drag.y < BAND_H) {
        const sections = (state.analysis && state.analysis.sections) || [];
        const k = sections.findIndex((s) => s.start <= t && t < s.end);
        tl.section = k >= 0 ? k : null;
        onSection(k >= 0 ? sections[k] : null);
      } else {
        onSelectSegment(segmentAt(t));
      }
    }
    drag = null;
    drawTimeline();
  });
  window.addEventListener('resize', drawTimeline);
}
