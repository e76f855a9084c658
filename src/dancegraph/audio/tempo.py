"""Tempo estimation and globally optimal beat decoding (an HMM over beat phase and tempo).

* :func:`estimate_tempo` — autocorrelation of the onset envelope, a comb over the first
  multiples of each lag (so a lag is supported by its own harmonics), weighted by a
  log-normal prior on tempo (centre 120 bpm, one octave standard deviation, as in
  Ellis 2007 / librosa).
* :func:`viterbi_beats` — the beat-tracking state space of Krebs, Böck & Widmer (2015,
  "An efficient state-space model for joint tempo and meter tracking", used by madmom's
  DBNBeatTrackingProcessor): a state is (tempo ``i``, position ``p``) with
  ``p = 0 .. L_i - 1`` frames inside the beat, ``L_i`` the beat interval in frames. Inside
  a beat the position advances by one frame; at the end of a beat the tempo may change
  with probability ``exp(-lambda * |L_j / L_i - 1|)`` (normalised). The observation
  model rewards onsets in the first ``1 / observation_lambda`` of the beat. Decoding is
  an exact Viterbi pass, vectorised over states (numpy), with back-pointers stored only
  for beat-start states (the others have a unique predecessor).
"""

from __future__ import annotations

import numpy as np

__all__ = ["estimate_tempo", "viterbi_beats", "tempo_strengths"]


def _autocorr(x: np.ndarray, max_lag: int) -> np.ndarray:
    x = np.asarray(x, dtype=np.float64)
    x = x - x.mean()
    n = len(x)
    nfft = 1 << int(np.ceil(np.log2(2 * n + 1)))
    f = np.fft.rfft(x, nfft)
    ac = np.fft.irfft(f * np.conj(f), nfft)[: max_lag + 1]
    # unbiased-ish: compensate for the shrinking overlap at long lags
    ac = ac / np.maximum(n - np.arange(len(ac)), 1) * n
    return ac


def tempo_strengths(env: np.ndarray, fps: float, *, min_bpm: float = 30.0,
                    max_bpm: float = 300.0, prior_bpm: float = 120.0,
                    prior_octaves: float = 1.0, harmonics: int = 4
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Tempo salience over a grid of tempi.

    Parameters
    ----------
    env : ndarray
        Onset strength envelope.
    fps : float
        Frames per second of ``env``.
    min_bpm, max_bpm : float
        Tempo range scanned (beats per minute).
    prior_bpm, prior_octaves : float
        Centre and standard deviation (in octaves) of the log-normal tempo prior;
        ``prior_octaves=inf`` switches the prior off.
    harmonics : int
        Number of lag multiples summed by the comb.

    Returns
    -------
    bpm : ndarray
        Tempo grid (bpm), descending.
    strength : ndarray
        Prior-weighted comb salience at each tempo (non-negative).
    """
    min_lag = max(1, int(np.floor(60.0 * fps / max_bpm)))
    max_lag = int(np.ceil(60.0 * fps / min_bpm))
    ac = _autocorr(env, max_lag * harmonics + 2)
    ac = np.maximum(ac, 0.0)
    if ac[0] > 0:
        ac = ac / ac[0]
    lags = np.arange(min_lag, max_lag + 1, 0.25)
    idx = np.arange(len(ac))
    comb = np.zeros(len(lags))
    for k in range(1, harmonics + 1):
        comb += np.interp(k * lags, idx, ac, right=0.0) / k ** 0.5
    bpm = 60.0 * fps / lags
    if np.isfinite(prior_octaves):
        comb = comb * np.exp(-0.5 * (np.log2(bpm / prior_bpm) / prior_octaves) ** 2)
    return bpm, comb


def estimate_tempo(env: np.ndarray, fps: float, **kwargs: float) -> float:
    """The most salient tempo of an onset envelope, in bpm.

    Parameters
    ----------
    env : ndarray
        Onset strength envelope.
    fps : float
        Its frame rate (frames per second).
    **kwargs
        Passed to :func:`tempo_strengths` (``min_bpm``, ``max_bpm``, ``prior_bpm``,
        ``prior_octaves``, ``harmonics``).

    Returns
    -------
    float
        Tempo in beats per minute (0 when the envelope has no periodicity).

    Examples
    --------
    >>> env = np.zeros(1000); env[::50] = 1.0          # a pulse every 0.5 s at 100 fps
    >>> round(estimate_tempo(env, 100.0))
    120
    """
    bpm, s = tempo_strengths(env, fps, **kwargs)
    if not np.any(s > 0):
        return 0.0
    i = int(np.argmax(s))
    # parabolic refinement on the lag grid
    if 0 < i < len(s) - 1:
        a, b, c = s[i - 1], s[i], s[i + 1]
        den = a - 2 * b + c
        if den < 0:
            off = 0.5 * (a - c) / den
            lag = 60.0 * fps / bpm[i] + 0.25 * off
            return float(60.0 * fps / lag)
    return float(bpm[i])


def _intervals(fps: float, min_bpm: float, max_bpm: float, num_tempi: int | None) -> np.ndarray:
    lo = max(2, int(np.floor(60.0 * fps / max_bpm)))
    hi = max(lo + 1, int(np.ceil(60.0 * fps / min_bpm)))
    if num_tempi is None or hi - lo + 1 <= num_tempi:
        return np.arange(lo, hi + 1)
    iv = np.unique(np.round(np.exp(np.linspace(np.log(lo), np.log(hi), num_tempi))).astype(int))
    return iv


def viterbi_beats(activation: np.ndarray, fps: float, *, min_bpm: float = 55.0,
                  max_bpm: float = 215.0, num_tempi: int | None = 80,
                  transition_lambda: float = 100.0, observation_lambda: int = 16,
                  tempo_prior: np.ndarray | None = None, correct: bool = True
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Decode the most likely beat sequence.

    Parameters
    ----------
    activation : ndarray
        Beat activation in (0, 1) per frame (a probability-like onset curve).
    fps : float
        Frames per second.
    min_bpm, max_bpm : float
        Tempo range of the state space.
    num_tempi : int or None
        Number of (log-spaced) beat intervals; ``None`` uses every integer interval.
    transition_lambda : float
        Tempo-change stiffness: higher values make tempo changes less likely.
    observation_lambda : int
        The first ``1 / observation_lambda`` of each beat is the "beat" region.
    tempo_prior : ndarray, optional
        Log-prior added to the initial state of each tempo (length = number of
        intervals); default uniform.
    correct : bool
        Move each beat to the activation maximum inside its beat region.

    Returns
    -------
    frames : ndarray of int
        Beat frame indices.
    intervals : ndarray of int
        The beat interval (frames) of the tempo state at each beat.
    """
    act = np.clip(np.asarray(activation, dtype=np.float64), 1e-6, 1 - 1e-6)
    T = len(act)
    iv = _intervals(fps, min_bpm, max_bpm, num_tempi)
    n_t = len(iv)
    first = np.concatenate([[0], np.cumsum(iv)[:-1]])
    last = first + iv - 1
    S = int(iv.sum())
    tempo_of = np.repeat(np.arange(n_t), iv)
    pos = np.arange(S) - first[tempo_of]
    beat_region = pos < np.maximum(1, iv[tempo_of] / observation_lambda)
    beat_idx = np.nonzero(beat_region)[0]
    # tempo transitions at beat boundaries
    ratio = iv[None, :] / iv[:, None]
    logA = -transition_lambda * np.abs(ratio - 1.0)
    logA = logA - np.log(np.exp(logA).sum(axis=1, keepdims=True))
    lb = np.log(act)
    ln = np.log((1.0 - act) / (observation_lambda - 1))
    delta = np.full(S, -np.log(S))
    if tempo_prior is not None:
        delta = delta + np.asarray(tempo_prior, dtype=np.float64)[tempo_of]
    delta = delta + ln[0]
    delta[beat_idx] += lb[0] - ln[0]
    bp = np.zeros((T, n_t), dtype=np.int16)
    new = np.empty(S)
    for t in range(1, T):
        new[1:] = delta[:-1]
        cand = delta[last][:, None] + logA
        arg = np.argmax(cand, axis=0)
        new[first] = cand[arg, np.arange(n_t)]
        bp[t] = arg
        new += ln[t]
        new[beat_idx] += lb[t] - ln[t]
        delta, new = new, delta
    # backtrack
    s = int(np.argmax(delta))
    path = np.empty(T, dtype=np.int64)
    is_first = np.zeros(S, dtype=bool)
    is_first[first] = True
    for t in range(T - 1, -1, -1):
        path[t] = s
        if t == 0:
            break
        if is_first[s]:
            s = int(last[bp[t, tempo_of[s]]])
        else:
            s -= 1
    ppos = pos[path]
    starts = np.nonzero(ppos == 0)[0]
    if len(starts) == 0:
        return np.zeros(0, dtype=int), np.zeros(0, dtype=int)
    ints = iv[tempo_of[path[starts]]]
    if correct:
        inb = beat_region[path]
        out = []
        for b in starts:
            e = b
            while e + 1 < T and inb[e + 1] and ppos[e + 1] != 0:
                e += 1
            lo = b
            # also look back a little (symmetric window) for the activation peak
            w = e - b
            lo = max(0, b - w)
            out.append(lo + int(np.argmax(act[lo:e + 1])))
        frames = np.asarray(out, dtype=int)
    else:
        frames = starts
    return frames, ints
