// Shared page state, DOM helpers and the JSON API client (every POST / DELETE carries the
// server's request token, read from /api/config: see dancegraph/web/handler.py).
export const $ = (id) => document.getElementById(id);

export const state = {
  config: null, songs: [], song: null, analysis: null,
  sel: null, // {start, end} seconds
  job: null, jobSong: null, files: null, dance: null, danceSong: null, playUntil: null,
  frame: -1, renderedTime: 0, renders: 0, error: null, stages: [], lastSeed: null,
};

export function setStatus(text, isError = false) {
  const el = $('status');
  el.textContent = text || '';
  el.classList.toggle('error', !!isError);
  state.error = isError ? text : null;
}

export async function api(path, options = {}) {
  const headers = Object.assign({}, options.headers || {});
  const method = (options.method || 'GET').toUpperCase();
  if (method !== 'GET' && method !== 'HEAD' && state.config) {
    headers[state.config.token_header] = state.config.token;
  }
  const res = await fetch(path, Object.assign({}, options, { headers }));
  const ctype = res.headers.get('Content-Type') || '';
  const body = ctype.includes('json') ? await res.json() : await res.text();
  if (!res.ok) throw new Error((body && body.error) || `${res.status} ${res.statusText}`);
  return body;
}

export const postJSON = (path, obj) => api(path, {
  method: 'POST', headers: { 'Content-Type': 'application/json' }, body: JSON.stringify(obj),
});

export const fmt = (s) => `${Math.floor(s / 60)}:${(s % 60).toFixed(1).padStart(4, '0')}`;
