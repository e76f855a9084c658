"""Meter and downbeats from accents at the beats.

* :func:`estimate_downbeats` — the bar length (2, 3 or 4 beats, 4 unless another is
  clearly better) and its phase that maximise the contrast of bar-start evidence at the
  beats (:func:`downbeat_evidence`).
* :func:`downbeat_evidence` — per-beat evidence of a bar start: low-band onset strength,
  low-band loudness of the beat interval, harmonic change of a chromagram, and the
  beat-level novelty of a self-similarity matrix (section and phrase starts fall on
  downbeats).
* :func:`beat_novelty` — Foote's checkerboard novelty over beat-synchronous chroma and
  timbre, at several kernel sizes.
* :func:`_segment_means` — mean feature rows per beat interval.

The accents follow the idea that chord changes and bass onsets mark the bar [1]_; the
novelty term follows Foote's audio novelty [2]_, read at beat resolution.
Measured downbeat scores are in BENCHMARKS.md (``## structure``).

References
----------
.. [1] M. Goto, "An audio-based real-time beat tracking system for music with or
   without drum-sounds", Journal of New Music Research 30(2), 2001 (chord-change
   detection for the bar level).
.. [2] J. Foote, "Automatic audio segmentation using a measure of audio novelty",
   ICME 2000.
"""

from __future__ import annotations

import numpy as np
from scipy.fft import dct
from scipy.ndimage import maximum_filter1d

from .onset import HIGH_SPLIT_HZ, LOW_SPLIT_HZ

__all__ = ["estimate_downbeats", "downbeat_evidence", "beat_novelty"]

#: Half-widths (beats) of the novelty kernels of :func:`beat_novelty`.
NOVELTY_HALF_BEATS = (4, 8)


def _segment_means(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean of rows ``edges[k] : max(edges[k] + 1, edges[k + 1])`` of ``x`` for each k."""
    c = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0, dtype=np.float64)])
    a = np.clip(edges[:-1], 0, len(x) - 1)
    b = np.clip(np.maximum(edges[1:], a + 1), 1, len(x))
    return (c[b] - c[a]) / (b - a)[:, None]


def _z(x: np.ndarray) -> np.ndarray:
    s = x.std()
    return (x - x.mean()) / s if s > 0 else np.zeros_like(x)


def _unit_rows(x: np.ndarray) -> np.ndarray:
    return x / (np.linalg.norm(x, axis=1, keepdims=True) + 1e-9)


def _foote(S: np.ndarray, half: int) -> np.ndarray:
    """Checkerboard-kernel novelty (Gaussian taper) along the diagonal of ``S``."""
    n = len(S)
    r = np.arange(-half, half) + 0.5
    g = np.exp(-0.5 * (r / (0.5 * half)) ** 2)
    kern = np.outer(g * np.sign(r), g * np.sign(r))
    pad = np.pad(S, half)
    w = np.lib.stride_tricks.sliding_window_view(pad, (2 * half, 2 * half))
    idx = np.arange(n)
    return np.maximum(np.einsum("nij,ij->n", w[idx, idx], kern), 0.0)


def beat_novelty(beat_chroma: np.ndarray, beat_timbre: np.ndarray,
                 halves: tuple[int, ...] = NOVELTY_HALF_BEATS) -> np.ndarray:
    """Novelty at each beat: Foote's checkerboard kernel on a beat self-similarity.

    The similarity is the sum of the cosine similarities of the beats' chroma (each row
    minus its mean) and of their timbre (z-scored per dimension); the novelty is the sum,
    over kernel half-widths ``halves`` (beats), of each kernel's curve divided by its
    maximum.

    Parameters
    ----------
    beat_chroma : ndarray ``[beats, 12]``
        Mean chroma of each beat interval.
    beat_timbre : ndarray ``[beats, d]``
        Mean timbre (e.g. cepstral coefficients and loudness) of each beat interval.
    halves : tuple of int
        Kernel half-widths (beats).

    Returns
    -------
    ndarray ``[beats]``
        Novelty at the start of each beat interval, >= 0.

    Examples
    --------
    >>> c = np.repeat(np.eye(12)[[0, 7]], 16, axis=0)      # a chord change at beat 16
    >>> t = np.repeat([[0.0], [1.0]], 16, axis=0)
    >>> int(np.argmax(beat_novelty(c, t)))
    16
    """
    ch = beat_chroma - beat_chroma.mean(axis=1, keepdims=True)
    tb = beat_timbre - beat_timbre.mean(axis=0)
    sd = tb.std(axis=0)
    tb = tb / np.where(sd > 1e-9, sd, 1.0)
    S = _unit_rows(ch) @ _unit_rows(ch).T + _unit_rows(tb) @ _unit_rows(tb).T
    out = np.zeros(len(S))
    for h in halves:
        nov = _foote(S, max(1, int(h)))
        out += nov / (nov.max() or 1.0)
    return out


def downbeat_evidence(spec: np.ndarray, flux: np.ndarray, centres: np.ndarray, fps: float,
                      beat_times: np.ndarray,
                      chroma: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """Per-beat evidence that a bar starts at the beat (the sum of four z-scored cues).

    1. low-band onset: the low-band (< 200 Hz) spectral flux at the beat (maximum over
       ±2 frames) — kick drums and bass notes;
    2. low-band loudness: the mean low-band log magnitude over the beat interval — a bass
       note held from the bar's start;
    3. harmonic change: the cosine distance between the mean chroma of the beat interval
       and of the one before (each minus its mean) — chords change on the bar;
    4. novelty: :func:`beat_novelty` of the beat-synchronous chroma and timbre (cepstral
       coefficients 1–12 of the log spectrum and its mean) — phrases and sections start
       on downbeats.

    Parameters
    ----------
    spec, flux, centres, fps, beat_times, chroma
        As for :func:`estimate_downbeats`.

    Returns
    -------
    ndarray ``[beats]``
    """
    beat_times = np.asarray(beat_times, dtype=float)
    nf = flux.shape[0]
    bf = np.clip(np.round(beat_times * fps).astype(int), 0, nf - 1)
    lows = centres < LOW_SPLIT_HZ
    low = flux[:, lows].sum(axis=1)
    low_acc = maximum_filter1d(low, size=5, mode="nearest")[bf]
    seg = _segment_means(spec, np.append(bf, nf))
    low_loud = seg[:, lows].sum(axis=1)
    if chroma is None:
        sel = (centres >= 60) & (centres < HIGH_SPLIT_HZ)
        pc = np.round(12 * np.log2(centres[sel] / 440.0)).astype(int) % 12
        fold = np.zeros((int(sel.sum()), 12))
        fold[np.arange(int(sel.sum())), pc] = 1.0
        chroma = (spec[:, sel] @ fold, fps)
    cg, cfps = chroma
    cb = np.clip(np.round(beat_times * cfps).astype(int), 0, len(cg) - 1)
    bc = _segment_means(cg, np.append(cb, len(cg)))
    cen = _unit_rows(bc - bc.mean(axis=1, keepdims=True))
    change = np.concatenate([[0.0], 1.0 - np.sum(cen[1:] * cen[:-1], axis=1)])
    change[0] = np.median(change[1:])
    timbre = np.hstack([dct(seg, type=2, norm="ortho", axis=1)[:, 1:13],
                        seg.mean(axis=1, keepdims=True)])
    nov = beat_novelty(bc, timbre)
    return _z(low_acc) + _z(low_loud) + _z(change) + _z(nov)


def estimate_downbeats(spec: np.ndarray, flux: np.ndarray, centres: np.ndarray, fps: float,
                       beat_times: np.ndarray, *, meters: tuple[int, ...] = (2, 3, 4),
                       chroma: tuple[np.ndarray, float] | None = None,
                       prefer: int = 4, margin: float = 1.3, min_gain: float = 0.2
                       ) -> tuple[int, np.ndarray]:
    """Bar length and downbeats from bar-start evidence at the beats.

    The evidence of every beat is :func:`downbeat_evidence` (low-band onset and
    loudness, harmonic change, beat-level novelty). For each bar length ``m`` and phase
    ``k`` the contrast is the mean evidence of beats ``k, k+m, ...`` minus that of the
    others; the ``(m, k)`` with the largest contrast wins, with ``prefer`` (4) beats kept
    unless another length's contrast is both ``margin`` times and ``min_gain`` larger.
    The phase is one for the whole song (a bar-position Viterbi that lets the phase jump
    scored lower on the tuning half of the constructed set, BENCHMARKS.md).

    Parameters
    ----------
    spec, flux : ndarray ``[frames, bands]``
        Log spectrogram and its spectral flux (:mod:`dancegraph.audio.onset`).
    centres : ndarray
        Band centre frequencies (Hz).
    fps : float
        Frame rate of ``spec``.
    beat_times : ndarray
        Beat times (s).
    meters : tuple of int
        Candidate bar lengths (beats).
    chroma : (ndarray ``[frames, 12]``, fps), optional
        A chromagram (:func:`~dancegraph.audio.onset.chromagram`); default: one folded
        from ``spec`` (coarser at low frequencies).
    prefer, margin, min_gain : int, float, float
        The preferred bar length and how much clearer another must be to replace it
        (most music is in 4; a 2-beat answer for a 4-beat bar doubles the downbeats).

    Returns
    -------
    meter : int
        Beats per bar (0 with fewer than 4 beats).
    downbeats : ndarray
        Downbeat times (s), a subset of ``beat_times``.

    Examples
    --------
    >>> rng = np.random.default_rng(0)
    >>> fps, centres = 50.0, np.array([100.0, 500.0, 3000.0])
    >>> flux = np.zeros((500, 3)); spec = rng.random((500, 3))
    >>> beats = np.arange(0.2, 9.8, 0.5)
    >>> flux[np.round(beats[1::4] * fps).astype(int), 0] = 1.0    # accents on beats 1, 5, ...
    >>> meter, down = estimate_downbeats(spec, flux, centres, fps, beats)
    >>> meter, down[:2].round(2).tolist()
    (4, [0.7, 2.7])
    """
    beat_times = np.asarray(beat_times, dtype=float)
    n = len(beat_times)
    if n < 4 or flux.shape[0] == 0:
        return 0, np.zeros(0)
    acc = downbeat_evidence(spec, flux, centres, fps, beat_times, chroma)
    best: dict[int, tuple[float, int]] = {}
    for m in meters:
        if n < 2 * m:
            continue
        scores = []
        for k in range(m):
            sel = np.zeros(n, dtype=bool)
            sel[k::m] = True
            scores.append(acc[sel].mean() - acc[~sel].mean())
        k = int(np.argmax(scores))
        best[m] = (float(scores[k]), k)
    if not best:
        return 0, np.zeros(0)
    pref = prefer if prefer in best else max(best)
    meter = pref
    for m, (sc, _) in best.items():
        if m != pref and sc > margin * best[meter][0] and sc > best[meter][0] + min_gain:
            meter = m
    k = best[meter][1]
    return meter, beat_times[k::meter].copy()
