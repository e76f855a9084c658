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
  const p = plan();
  sections.forEach((s, k) => {
    const x0 = tx(s.start, w), x1 = tx(s.end, w);
    const hue = (s.label.charCodeAt(0) - 65) * 67 % 360;
    const chosen = tl.section === k;
    g.fillStyle = `hsla(${hue}, 45%, 55%, ${chosen ? 0.7 : 0.32})`;
    g.fillRect(x0 + dpr, 0, Math.max(1, x1 - x0 - 2 * dpr), bandH);
    if (chosen) {
      g.strokeStyle = '#ffffff';
      g.lineWidth = 1.5 * dpr;
      g.strokeRect(x0 + 1.75 * dpr, 0.75 * dpr, Math.max(1, x1 - x0 - 3.5 * dpr), bandH - 1.5 * dpr);
    }
    // the label, its times and the style its segments dance (when they share one)
    const style = sectionStyle(p, s);
    const full = `${s.label}  ${s.start.toFixed(1)}–${s.end.toFixed(1)} s${style ? `  · ${style}` : ''}`;
    const short = `${s.label}${style ? ` · ${style}` : ''}`;
    const room = x1 - x0 - 8 * dpr;
    const text = g.measureText(full).width <= room ? full : short;
    g.save();
    g.beginPath();
    g.rect(x0, 0, Math.max(1, x1 - x0 - dpr), bandH);
    g.clip();
    g.fillStyle = '#f2f2f2';
    g.fillText(text, x0 + 5 * dpr, bandH / 2);
    g.restore();
  });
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
      if (s.style) { // a styled segment: a strip of its style's colour at the bottom
        g.fillStyle = styleColour(s.style);
        g.fillRect(x0 + dpr / 2, y0 + bh - 5 * dpr, Math.max(dpr, x1 - x0 - dpr), 5 * dpr);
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
        g.fillText(label, x0 + 3 * dpr, y0 + bh * 0.55);
        g.restore();
      }
      if (s.pinned) pinMark(g, x0, x1, y0, dpr);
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

/** A pinned block: a white bar along its top and a pin head at its top left. */
function pinMark(g, x0, x1, y0, dpr) {
  g.fillStyle = '#ffffff';
  g.fillRect(x0 + dpr / 2, y0, Math.max(dpr, x1 - x0 - dpr), 4 * dpr);
  const cx = x0 + Math.min(7 * dpr, Math.max(3 * dpr, (x1 - x0) / 2)), cy = y0 + 9 * dpr;
  g.beginPath();
  g.arc(cx, cy, 4 * dpr, 0, 2 * Math.PI);
  g.fill();
  g.strokeStyle = '#111318';
  g.lineWidth = 1.5 * dpr;
  g.stroke();
}

const STYLE_COLOURS = ['#2ed573', '#ffd32a', '#ff6b81', '#1dd1a1', '#c8d6e5'];
/** A colour per style name (stable: from the name's characters). */
export function styleColour(name) {
  let h = 0;
  for (const ch of name) h = (h * 31 + ch.charCodeAt(0)) >>> 0;
  return STYLE_COLOURS[h % STYLE_COLOURS.length];
}

/** The style the danced (non-transition) segments inside section ``s`` share, or null;
 * "mixed styles" when they differ. */
function sectionStyle(p, s) {
  if (!p) return null;
  const inside = p.segments.filter((x) => !x.transition && x.set >= 0 &&
    x.t_start >= s.start - 0.05 && x.t_end <= s.end + 0.05);
  const styles = new Set(inside.map((x) => x.style || ''));
  if (!inside.length || (styles.size === 1 && styles.has(''))) return null;
  return styles.size === 1 ? [...styles][0] : 'mixed styles';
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
