"""Meter and downbeats from accents at the beats.

* :func:`estimate_downbeats` — the bar length (2, 3 or 4 beats, 4 unless another is
  clearly better) and its phase that maximise the contrast of bar-start accents at the
  beats: low-band onset strength and harmonic change of a chromagram.
* :func:`_segment_means` — mean feature rows per beat interval.

The accents follow the idea that chord changes and bass onsets mark the bar [1]_.
Measured downbeat scores are in BENCHMARKS.md (``## beats``).

References
----------
.. [1] M. Goto, "An audio-based real-time beat tracking system for music with or
   without drum-sounds", Journal of New Music Research 30(2), 2001 (chord-change
   detection for the bar level).
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import maximum_filter1d

from .onset import HIGH_SPLIT_HZ, LOW_SPLIT_HZ

__all__ = ["estimate_downbeats"]


def _segment_means(x: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean of rows ``edges[k] : max(edges[k] + 1, edges[k + 1])`` of ``x`` for each k."""
    c = np.concatenate([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0, dtype=np.float64)])
    a = np.clip(edges[:-1], 0, len(x) - 1)
    b = np.clip(np.maximum(edges[1:], a + 1), 1, len(x))
    return (c[b] - c[a]) / (b - a)[:, None]


def estimate_downbeats(spec: np.ndarray, flux: np.ndarray, centres: np.ndarray, fps: float,
                       beat_times: np.ndarray, *, meters: tuple[int, ...] = (2, 3, 4),
                       chroma: tuple[np.ndarray, float] | None = None,
                       prefer: int = 4, margin: float = 1.3, min_gain: float = 0.2
                       ) -> tuple[int, np.ndarray]:
    """Bar length and downbeats from accents at the beats.

    For every beat two accent features are measured: the low-band (< 200 Hz) onset
    strength at the beat, and the harmonic change — the cosine distance between the
    mean chroma (60 Hz – 2 kHz folded to 12 pitch classes) of the beat interval
    starting at the beat and of the one before (chords and bass notes tend to change on
    the first beat of a bar).
    Both are z-scored and summed. For each bar length ``m`` and phase ``k`` the contrast
    is the mean accent of beats ``k, k+m, ...`` minus that of the others; the ``(m, k)``
    with the largest contrast wins, with ``prefer`` (4) beats kept unless another
    length's contrast is both ``margin`` times and ``min_gain`` larger.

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
    nf = flux.shape[0]
    if n < 4 or nf == 0:
        return 0, np.zeros(0)
    bf = np.clip(np.round(beat_times * fps).astype(int), 0, nf - 1)
    low = flux[:, centres < LOW_SPLIT_HZ].sum(axis=1)
    w = 2
    low_acc = maximum_filter1d(low, size=2 * w + 1, mode="nearest")[bf]
    if chroma is None:
        sel = (centres >= 60) & (centres < HIGH_SPLIT_HZ)
        pc = np.round(12 * np.log2(centres[sel] / 440.0)).astype(int) % 12
        fold = np.zeros((int(sel.sum()), 12))
        fold[np.arange(int(sel.sum())), pc] = 1.0
        chroma = (spec[:, sel] @ fold, fps)
    cg, cfps = chroma
    cb = np.clip(np.round(beat_times * cfps).astype(int), 0, len(cg) - 1)
    edges = np.append(cb, len(cg))
    seg = _segment_means(cg, edges)
    seg = seg - seg.mean(axis=1, keepdims=True)
    norm = np.linalg.norm(seg, axis=1) + 1e-9
    cos = np.sum(seg[1:] * seg[:-1], axis=1) / (norm[1:] * norm[:-1])
    change = np.concatenate([[0.0], 1.0 - cos])
    change[0] = np.median(change[1:])

    def z(x: np.ndarray) -> np.ndarray:
        s = x.std()
        return (x - x.mean()) / s if s > 0 else np.zeros_like(x)

    acc = z(low_acc) + z(change)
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
