"""Meter and downbeats from accents at the beats.

* :func:`estimate_downbeats` — the bar length (2, 3 or 4 beats) and its phase: the
  best-scoring (length, phase) candidate under weights fitted on a training set.
* :func:`downbeat_cues` — per-beat bar-start cues: low-band onset strength, low-band
  loudness of the beat interval, harmonic change of a chromagram, the beat-level novelty
  of a self-similarity matrix (section and phrase starts fall on downbeats), the
  low-band flux just before the beat and the rise of low-band loudness;
  :func:`downbeat_evidence` — their weighted sum.
* :func:`lag_similarity`, :func:`bar_candidates`, :func:`bar_weights` — the features
  and fitted weights of the candidates (``benchmarks/fit_downbeats.py`` re-fits them).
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

__all__ = ["estimate_downbeats", "downbeat_evidence", "downbeat_cues", "beat_novelty",
           "lag_similarity", "bar_candidates", "bar_weights", "CUE_NAMES", "CUE_WEIGHTS",
           "METER_BIAS", "LAG_WEIGHTS"]

#: Half-widths (beats) of the novelty kernels of :func:`beat_novelty`.
NOVELTY_HALF_BEATS = (4, 8)
#: The per-beat bar-start cues of :func:`downbeat_cues`, in order.
CUE_NAMES = ("low_onset", "low_loudness", "harmonic_change", "novelty", "low_before",
             "low_rise")
# The weights below were fitted by ``python benchmarks/fit_downbeats.py --train A --train B``
# (a conditional logit over the (bar length, phase) candidates of the 80 training pieces of
# benchmarks/structure_train.py, default seed and --seed 720261216, and the constructed
# set's 12 tuning pieces, each with its reference and its detected beats; L2 penalty 3
# towards the previous hand-set rule: equal cue weights 6, no lag term). Re-fit with that
# script; the fit and its checks are in BENCHMARKS.md ``## structure``.
#: Weight of each cue's contrast (:data:`CUE_NAMES` order).
CUE_WEIGHTS = (4.847, 4.175, 4.025, 6.631, -0.660, -2.317)
#: Log-prior of a bar length (4 is the reference).
METER_BIAS = {2: -2.600, 3: -0.497, 4: 0.0}
#: Weights of the lag similarity (chroma, timbre) of a bar length.
LAG_WEIGHTS = (0.017, 0.167)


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


def downbeat_cues(spec: np.ndarray, flux: np.ndarray, centres: np.ndarray, fps: float,
                  beat_times: np.ndarray,
                  chroma: tuple[np.ndarray, float] | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The per-beat bar-start cues of :data:`CUE_NAMES`, each z-scored over the song.

    1. ``low_onset``: the low-band (< 200 Hz) spectral flux at the beat (maximum over
       ±2 frames) — kick drums and bass notes;
    2. ``low_loudness``: the mean low-band log magnitude over the beat interval — a bass
       note held from the bar's start;
    3. ``harmonic_change``: the cosine distance between the mean chroma of the beat
       interval and of the one before (each minus its mean) — chords change on the bar;
    4. ``novelty``: :func:`beat_novelty` of the beat-synchronous chroma and timbre
       (cepstral coefficients 1–12 of the log spectrum and its mean) — phrases and
       sections start on downbeats;
    5. ``low_before``: the mean low-band flux over the half beat before the beat (its own
       ±2 frames excluded) — a bass or kick pushed ahead of a beat (an anticipation);
    6. ``low_rise``: the low-band loudness of the beat interval minus that of the one
       before (0 for the first beat).

    The signs and sizes of their effects are the fitted :data:`CUE_WEIGHTS` (``low_before``
    and ``low_rise`` came out negative: a beat after a low-band push or after a loud bass
    interval is less often the bar's first in the training pieces).

    Parameters
    ----------
    spec, flux, centres, fps, beat_times, chroma
        As for :func:`estimate_downbeats`.

    Returns
    -------
    cues : ndarray ``[len(CUE_NAMES), beats]``
        The z-scored cues.
    beat_chroma : ndarray ``[beats, 12]``
        Mean chroma per beat interval.
    beat_timbre : ndarray ``[beats, 13]``
        Mean timbre per beat interval (cepstra 1–12 and the mean log magnitude).
    """
    beat_times = np.asarray(beat_times, dtype=float)
    nf = flux.shape[0]
    bf = np.clip(np.round(beat_times * fps).astype(int), 0, nf - 1)
    lows = centres < LOW_SPLIT_HZ
    low = flux[:, lows].sum(axis=1)
    low_acc = maximum_filter1d(low, size=5, mode="nearest")[bf]
    seg = _segment_means(spec, np.append(bf, nf))
    low_loud = seg[:, lows].sum(axis=1)
    period = float(np.median(np.diff(beat_times))) if len(beat_times) > 1 else 0.5
    pre = np.clip(bf - max(1, int(round(0.5 * period * fps))), 0, nf - 1)
    stop = np.maximum(bf - 2, pre + 1)
    csum = np.concatenate([[0.0], np.cumsum(low, dtype=np.float64)])
    low_before = (csum[np.minimum(stop, nf)] - csum[pre]) / (stop - pre)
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
    if len(change) > 1:
        change[0] = np.median(change[1:])
    timbre = np.hstack([dct(seg, type=2, norm="ortho", axis=1)[:, 1:13],
                        seg.mean(axis=1, keepdims=True)])
    nov = beat_novelty(bc, timbre)
    low_rise = np.concatenate([[0.0], np.diff(low_loud)])
    cues = np.vstack([_z(c) for c in (low_acc, low_loud, change, nov, low_before, low_rise)])
    return cues, bc, timbre


def downbeat_evidence(spec: np.ndarray, flux: np.ndarray, centres: np.ndarray, fps: float,
                      beat_times: np.ndarray,
                      chroma: tuple[np.ndarray, float] | None = None) -> np.ndarray:
    """Per-beat evidence that a bar starts at the beat: :data:`CUE_WEIGHTS` times the
    cues of :func:`downbeat_cues`.

    Parameters
    ----------
    spec, flux, centres, fps, beat_times, chroma
        As for :func:`estimate_downbeats`.

    Returns
    -------
    ndarray ``[beats]``
        Zero-mean evidence (a weighted sum of z-scores).
    """
    cues, _, _ = downbeat_cues(spec, flux, centres, fps, beat_times, chroma)
    return np.asarray(CUE_WEIGHTS) @ cues


def lag_similarity(beat_chroma: np.ndarray, beat_timbre: np.ndarray,
                   max_lag: int = 12) -> np.ndarray:
    """Mean cosine similarity of beat intervals ``L`` beats apart, ``L = 1 .. max_lag``.

    Returns
    -------
    ndarray ``[max_lag, 2]``
        Per lag: chroma (each row minus its mean) and timbre (z-scored per dimension)
        similarity; 0 where the song has fewer than ``L + 3`` beats.
    """
    ch = _unit_rows(beat_chroma - beat_chroma.mean(axis=1, keepdims=True))
    tb = beat_timbre - beat_timbre.mean(axis=0)
    sd = tb.std(axis=0)
    tb = _unit_rows(tb / np.where(sd > 1e-9, sd, 1.0))
    out = np.zeros((max_lag, 2))
    for lag in range(1, max_lag + 1):
        if len(ch) > lag + 2:
            out[lag - 1] = (np.mean(np.sum(ch[lag:] * ch[:-lag], axis=1)),
                            np.mean(np.sum(tb[lag:] * tb[:-lag], axis=1)))
    return out


def bar_candidates(cues: np.ndarray, lags: np.ndarray, meters: tuple[int, ...] = (2, 3, 4)
                   ) -> tuple[list[tuple[int, int]], np.ndarray]:
    """The features of every (bar length, phase) candidate, for :func:`bar_scores`.

    Per candidate ``(m, k)`` (downbeats at beats ``k, k+m, ...``): the contrast of each
    cue (its mean at those beats minus its mean at the others), indicators of ``m == 2``
    and ``m == 3`` (the bar-length prior, 4 the reference), and the lag similarity of
    ``m`` and ``2m`` beats (chroma, timbre) minus twice its mean over lags 2–8 (bars
    repeat at their length). Candidates with fewer than ``2m`` beats are left out.

    Returns
    -------
    candidates : list of (int, int)
    features : ndarray ``[candidates, cues + 4]``
    """
    n = cues.shape[1]
    base = lags[1:8].mean(axis=0)
    cands, rows = [], []
    for m in meters:
        if n < 2 * m:
            continue
        lag_m = lags[m - 1] + lags[min(2 * m, len(lags)) - 1] - 2.0 * base
        for k in range(m):
            sel = np.zeros(n, dtype=bool)
            sel[k::m] = True
            con = cues[:, sel].mean(axis=1) - cues[:, ~sel].mean(axis=1)
            cands.append((m, k))
            rows.append(np.concatenate([con, [m == 2, m == 3], lag_m]))
    return cands, np.array(rows, dtype=float).reshape(len(rows), cues.shape[0] + 4)


def bar_weights() -> np.ndarray:
    """The fitted weights of :func:`bar_candidates`' features, in their order."""
    return np.concatenate([CUE_WEIGHTS, [METER_BIAS[2], METER_BIAS[3]], LAG_WEIGHTS])


def estimate_downbeats(spec: np.ndarray, flux: np.ndarray, centres: np.ndarray, fps: float,
                       beat_times: np.ndarray, *, meters: tuple[int, ...] = (2, 3, 4),
                       chroma: tuple[np.ndarray, float] | None = None
                       ) -> tuple[int, np.ndarray]:
    """Bar length and downbeats from bar-start cues at the beats.

    Every (bar length ``m``, phase ``k``) candidate gets the score ``w · x`` of its
    features ``x`` (:func:`bar_candidates`: the contrast of each cue of
    :func:`downbeat_cues` between the beats ``k, k+m, ...`` and the others, a bar-length
    prior and the lag similarity of ``m`` beats) with the weights ``w`` of
    :func:`bar_weights`, fitted as a conditional logit over the candidates on a
    training set (``benchmarks/fit_downbeats.py``, BENCHMARKS.md ``## structure``); the
    best candidate wins. The phase is one for the whole song (a bar-position Viterbi
    that lets the phase jump scored lower on the tuning half of the constructed set).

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
        Candidate bar lengths (beats); lengths other than 2 and 3 get the prior of 4 (the
        fit saw 2, 3 and 4 only).
    chroma : (ndarray ``[frames, 12]``, fps), optional
        A chromagram (:func:`~dancegraph.audio.onset.chromagram`); default: one folded
        from ``spec`` (coarser at low frequencies).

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
    cues, bc, timbre = downbeat_cues(spec, flux, centres, fps, beat_times, chroma)
    cands, x = bar_candidates(cues, lag_similarity(bc, timbre), tuple(meters))
    if not cands:
        return 0, np.zeros(0)
    meter, k = cands[int(np.argmax(x @ bar_weights()))]
    return meter, beat_times[k::meter].copy()
