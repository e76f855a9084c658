"""Music structure: bars, phrases and labelled sections, from beats and the audio.

Map of the module:

- :func:`bar_grid` — bars from the downbeats (or every ``meter`` beats);
- :func:`bar_features` — beat-synchronous chroma and timbre (cepstral coefficients of the
  log-frequency spectrum), gathered per bar beat by beat, z-scored; per-bar loudness and
  onset density (the music's energy);
- :func:`self_similarity` — the bars' cosine self-similarity matrix, over a two-bar
  time-delay embedding, chroma and timbre averaged;
- :func:`novelty` — Foote's checkerboard-kernel novelty along its diagonal;
  :func:`structure_novelty` — Serrà et al.'s structure-feature novelty;
  :func:`repetition_cues` — where a stripe of the time-lag matrix starts or ends;
- :func:`boundary_cues` — per bar: Foote novelty at 2, 4 and 8 bars, structure features,
  repetition start/end, chroma and timbre novelty, loudness and onset-density steps;
  :func:`boundary_score` — the bar's, the previous and the next bar's cues weighted by
  :data:`CUE_WEIGHTS` (a logistic regression fitted on the training set by
  ``benchmarks/fit_sections.py``);
- :func:`pick_boundaries` — the section starts that maximise the score above a threshold,
  sections at least :data:`SECTION_MIN_BARS` long, with a penalty for sections that are not
  whole 4-bar phrases (dynamic programming); :func:`section_boundaries` is the former peak
  picker on a plain novelty curve;
- :func:`label_sections` — A, B, A, C …: a section takes the label of the most similar
  earlier one (mean similarity along the aligned diagonal, best of small lags) when that
  similarity stands out from the song's own similarity distribution;
- :func:`phrase_grid` — phrases of 4 (or 8) bars, restarting at every section boundary;
- :func:`analyze_structure` — all of it: ``Structure``.

Everything runs at bar level on numpy and scipy (a 3-minute song has ~90 bars), so the
analysis costs far less than decoding and beat tracking.

References
----------
Foote, J. (2000). Automatic audio segmentation using a measure of audio novelty. ICME.
Serrà, J., Müller, M., Grosche, P., Arcos, J. L. (2012). Unsupervised detection of music
boundaries by time series structure features. AAAI.
McFee, B., Ellis, D. P. W. (2014). Analyzing song structure with spectral clustering.
ISMIR.
"""

from __future__ import annotations

import string
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.fft import dct
from scipy.ndimage import gaussian_filter1d
from scipy.signal import find_peaks

from ..errors import InputError
from .onset import OnsetFeatures, chromagram, log_spectrogram, onset_envelope

__all__ = ["Section", "Structure", "analyze_structure", "bar_grid", "bar_features",
           "self_similarity", "novelty", "structure_novelty", "repetition_cues", "boundary_cues",
           "CUE_NAMES", "CUE_WEIGHTS", "CUE_BIAS", "neighbour_cues", "boundary_score",
           "pick_boundaries", "bar_periods", "tempo_steps", "tempo_boundaries", "TEMPO_STEP",
           "section_boundaries",
           "label_sections", "phrase_grid", "MIN_BARS"]

#: Songs with fewer bars get one section and a note.
MIN_BARS = 8


@dataclass(frozen=True)
class Section:
    """One section of a song: ``[start, end)`` seconds and its label (``"A"``, ``"B"``…)."""

    start: float
    end: float
    label: str


@dataclass(frozen=True, eq=False)
class Structure:
    """The structure of a song.

    Attributes
    ----------
    bpm : float
        The beats' tempo.
    meter : int
        Beats per bar.
    beats, downbeats : ndarray
        Beat and downbeat times (s).
    bars : ndarray
        Bar start times (s); bar ``i`` ends where bar ``i + 1`` starts, the last at
        ``end``.
    end : float
        End of the last bar (s).
    phrases : list of (float, float)
        Phrase spans (s).
    sections : list of Section
    phrase_bars : int
        Bars per phrase.
    bar_energy : ndarray
        Music intensity per bar (z-scored loudness plus z-scored onset density).
    ssm : ndarray
        The bars' self-similarity matrix (for plots).
    notes : list of str
        What the analysis could not do as usual (a short song, no downbeats).
    """

    bpm: float
    meter: int
    beats: np.ndarray
    downbeats: np.ndarray
    bars: np.ndarray
    end: float
    phrases: list[tuple[float, float]]
    sections: list[Section]
    phrase_bars: int
    bar_energy: np.ndarray = field(repr=False)
    ssm: np.ndarray = field(repr=False)
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """The JSON of ``dancegraph structure --json`` (seconds)."""
        return {
            "bpm": round(float(self.bpm), 3),
            "meter": int(self.meter),
            "beats": [round(float(t), 4) for t in self.beats],
            "downbeats": [round(float(t), 4) for t in self.downbeats],
            "phrases": [{"start": round(a, 4), "end": round(b, 4)} for a, b in self.phrases],
            "sections": [{"start": round(s.start, 4), "end": round(s.end, 4), "label": s.label}
                         for s in self.sections],
            "notes": list(self.notes),
        }

    def section_at(self, t: float) -> int:
        """Index of the section that holds time ``t`` (s)."""
        starts = np.array([s.start for s in self.sections])
        return int(np.clip(np.searchsorted(starts, t, side="right") - 1, 0,
                           len(self.sections) - 1))


# --------------------------------------------------------------------------- bars

def bar_grid(beats: np.ndarray, downbeats: np.ndarray, meter: int
             ) -> tuple[np.ndarray, np.ndarray, float]:
    """Bars of a song: the beat index of each bar's first beat, its time, and the end.

    Bars start at the downbeats; beats before the first downbeat form a pickup that joins
    the first bar. Without downbeats a bar is every ``meter`` (default 4) beats from the
    first beat.

    Parameters
    ----------
    beats : ndarray
        Beat times (s), increasing.
    downbeats : ndarray
        Downbeat times (s), a subset of ``beats`` (may be empty).
    meter : int
        Beats per bar (0: unknown, taken as 4).

    Returns
    -------
    first_beat : ndarray of int
        Index into ``beats`` of each bar's first beat.
    starts : ndarray
        Bar start times (s).
    end : float
        End of the last bar: its last beat plus one beat interval.

    Examples
    --------
    >>> b = np.arange(10) * 0.5
    >>> idx, starts, end = bar_grid(b, b[1::4], 4)
    >>> idx.tolist(), end
    ([0, 5, 9], 5.0)
    """
    beats = np.asarray(beats, dtype=float)
    n = len(beats)
    if n == 0:
        return np.zeros(0, int), np.zeros(0), 0.0
    ibi = float(np.median(np.diff(beats))) if n > 1 else 0.5
    end = float(beats[-1] + ibi)
    down = np.asarray(downbeats, dtype=float)
    m = int(meter) if meter and meter > 0 else 4
    if len(down):
        idx = np.unique(np.clip(np.searchsorted(beats, down - 1e-6), 0, n - 1))
        if idx[0] != 0:
            idx[0] = 0 if idx[0] < m else idx[0]
            if idx[0] != 0:
                idx = np.concatenate([[0], idx])
    else:
        idx = np.arange(0, n, m)
    return idx.astype(int), beats[idx], end


# --------------------------------------------------------------------------- features

def _frame_means(x: np.ndarray, fps: float, edges_s: np.ndarray) -> np.ndarray:
    fr = np.clip(np.round(edges_s * fps).astype(int), 0, len(x))
    fr = np.maximum.accumulate(fr)
    cs = np.vstack([np.zeros((1, x.shape[1])), np.cumsum(x, axis=0)])
    cnt = np.maximum(fr[1:] - fr[:-1], 1)
    out = (cs[fr[1:]] - cs[fr[:-1]]) / cnt[:, None]
    empty = fr[1:] <= fr[:-1]
    if np.any(empty):       # an interval shorter than a frame: the frame it falls in
        j = np.clip(fr[:-1][empty], 0, len(x) - 1)
        out[empty] = x[j]
    return out


def _z(x: np.ndarray) -> np.ndarray:
    mu = x.mean(axis=0, keepdims=True)
    sd = x.std(axis=0, keepdims=True)
    return (x - mu) / np.where(sd > 1e-9, sd, 1.0)


def bar_features(samples: np.ndarray, sr: int, beats: np.ndarray, bar_first: np.ndarray,
                 end: float, meter: int, features: OnsetFeatures | None = None
                 ) -> dict[str, np.ndarray]:
    """Per-bar features: chroma and timbre beat by beat, loudness and onset density.

    Parameters
    ----------
    samples : ndarray
        Audio.
    sr : int
        Sample rate (Hz).
    beats : ndarray
        Beat times (s).
    bar_first : ndarray of int
        Each bar's first beat (:func:`bar_grid`).
    end : float
        End of the last bar (s).
    meter : int
        Beats per bar: each bar's features are its first ``meter`` beats' features in
        order (shorter bars repeat their last beat).
    features : OnsetFeatures, optional
        The song's onset analysis (:func:`~dancegraph.audio.onset.onset_features`), so its
        spectrogram, envelope and chromagram are not computed again.

    Returns
    -------
    dict
        ``chroma`` ``[bars, meter*12]``, ``timbre`` ``[bars, meter*12]`` (z-scored per
        dimension over the song), ``loudness`` (dB per bar), ``onsets`` (onset density,
        envelope mean per bar).
    """
    beats = np.asarray(beats, dtype=float)
    edges = np.append(beats, end)
    if features is not None:
        spec, sfps = features.spec, features.fps
    else:
        spec, _, sfps = log_spectrogram(samples, sr)
    ceps = dct(spec, type=2, norm="ortho", axis=1)[:, 1:13]
    chroma, cfps = (features.chroma if features is not None and features.chroma is not None
                    else chromagram(samples, sr))
    ch = _frame_means(chroma, cfps, edges)
    ch = ch / (np.linalg.norm(ch, axis=1, keepdims=True) + 1e-9)
    tb = _frame_means(ceps, sfps, edges)
    ch, tb = _z(ch), _z(tb)
    m = max(1, int(meter) if meter else 4)
    nb = len(bar_first)
    bar_last = np.append(bar_first[1:], len(beats))
    cols = np.minimum(bar_first[:, None] + np.arange(m)[None, :], bar_last[:, None] - 1)
    cols = np.clip(cols, 0, len(beats) - 1)
    chroma_bar = ch[cols].reshape(nb, -1)
    timbre_bar = tb[cols].reshape(nb, -1)
    bar_edges = np.append(beats[bar_first], end)
    y = np.asarray(samples, dtype=np.float64)
    if y.ndim == 2:
        y = y.mean(axis=1)
    idx = np.clip(np.round(bar_edges * sr).astype(int), 0, len(y))
    c2 = np.concatenate([[0.0], np.cumsum(y * y)])
    n = np.maximum(idx[1:] - idx[:-1], 1)
    loud = 10 * np.log10(np.maximum((c2[idx[1:]] - c2[idx[:-1]]) / n, 1e-12))
    env, efps = ((features.envelope, features.fps) if features is not None
                 else onset_envelope(samples, sr))
    ons = _frame_means(env[:, None], efps, bar_edges)[:, 0]
    return {"chroma": chroma_bar, "timbre": timbre_bar, "loudness": loud, "onsets": ons}


def _cosine(x: np.ndarray) -> np.ndarray:
    xn = x / (np.linalg.norm(x, axis=1, keepdims=True) + 1e-9)
    return xn @ xn.T


def self_similarity(chroma: np.ndarray, timbre: np.ndarray, *, embed: int = 2,
                    chroma_weight: float = 0.5) -> np.ndarray:
    """The bars' self-similarity: cosine similarity over a time-delay embedding.

    Parameters
    ----------
    chroma, timbre : ndarray ``[bars, d]``
        Per-bar features (:func:`bar_features`).
    embed : int
        Bars stacked per row (bar ``i`` with bars ``i+1 … i+embed-1``; the last rows
        repeat the final bar), so a match needs a run of similar bars.
    chroma_weight : float
        Weight of the chroma similarity; timbre gets the rest.

    Returns
    -------
    ndarray ``[bars, bars]``
        Similarities in [-1, 1], 1 on the diagonal.

    Examples
    --------
    >>> x = np.tile(np.eye(3), (2, 1))            # bars 0-2 repeat as bars 3-5
    >>> S = self_similarity(x, x, embed=1)
    >>> round(float(S[0, 3]), 6), round(float(S[0, 1]), 6)
    (1.0, 0.0)
    """
    nb = chroma.shape[0]

    def emb(x: np.ndarray) -> np.ndarray:
        idx = np.minimum(np.arange(nb)[:, None] + np.arange(max(1, embed))[None, :], nb - 1)
        return x[idx].reshape(nb, -1)

    return chroma_weight * _cosine(emb(chroma)) + (1 - chroma_weight) * _cosine(emb(timbre))


def novelty(S: np.ndarray, half: int = 4) -> np.ndarray:
    """Foote's novelty: a Gaussian-tapered checkerboard kernel slid along the diagonal.

    Parameters
    ----------
    S : ndarray ``[n, n]``
        Self-similarity.
    half : int
        Half the kernel's width (bars).

    Returns
    -------
    ndarray ``[n]``
        Novelty at the start of each bar, >= 0 (0 at the first bar).

    Examples
    --------
    >>> S = np.kron(np.eye(2), np.ones((8, 8)))      # two blocks of 8 bars
    >>> int(np.argmax(novelty(S, 4)))
    8
    """
    n = S.shape[0]
    h = max(1, int(half))
    r = np.arange(-h, h) + 0.5
    g = np.exp(-0.5 * (r / (0.5 * h)) ** 2)
    sign = np.sign(r)
    kern = np.outer(g, g) * np.outer(sign, sign)
    pad = np.pad(S, h, mode="constant", constant_values=0.0)
    nov = np.zeros(n)
    for i in range(n):
        win = pad[i:i + 2 * h, i:i + 2 * h]
        nov[i] = np.sum(win * kern)
    nov = np.maximum(nov, 0.0)
    nov[0] = 0.0
    return nov


def structure_novelty(S: np.ndarray, *, neighbours: float = 0.15, smooth: float = 1.0
                      ) -> np.ndarray:
    """Serrà et al.'s structure-feature novelty: where the pattern of repetitions changes.

    The similarity is turned into a recurrence plot (each bar keeps its
    ``neighbours`` share of most similar bars, mutually), read as a circular time-lag matrix
    (row ``i``: which lags repeat bar ``i``), smoothed with a Gaussian of ``smooth`` bars
    along time; the novelty is the squared change of consecutive rows. It finds the start
    of a repeated section even where the music continues smoothly (A | A).

    Returns
    -------
    ndarray ``[n]``
        Novelty at the start of each bar (0 at the first bar).

    Examples
    --------
    >>> lab, pos = np.repeat([0, 0, 1, 0], 8), np.tile(np.arange(8), 4)   # A A B A
    >>> key = 8 * lab + pos                     # bar i of A repeats bar i of the first A
    >>> S = (key[:, None] == key[None, :]).astype(float)
    >>> c = structure_novelty(S)
    >>> int(np.argmax(c[4:12])) + 4, int(np.argmax(c[12:20])) + 12
    (8, 16)
    """
    n = S.shape[0]
    if n < 4:
        return np.zeros(n)
    k = max(2, int(round(neighbours * n)))
    order = np.argsort(-S, axis=1, kind="stable")[:, :k]
    R = np.zeros_like(S, dtype=bool)
    R[np.repeat(np.arange(n), k), order.ravel()] = True
    R &= R.T
    lag = np.arange(n)
    L = R[np.arange(n)[:, None], (np.arange(n)[:, None] + lag[None, :]) % n].astype(float)
    P = gaussian_filter1d(L, sigma=max(smooth, 1e-3), axis=0, mode="nearest")
    c = np.zeros(n)
    c[1:] = np.sum((P[1:] - P[:-1]) ** 2, axis=1)
    return c


def repetition_cues(S: np.ndarray, *, width: int = 4, min_lag: int = 4
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Where a repetition starts and where one ends: the edges of the SSM's stripes.

    The time-lag matrix ``D[i, l] = S[i, i - l]`` holds a stripe along ``i`` wherever the
    bars from ``i`` repeat the bars ``l`` earlier. A section that repeats an earlier one
    (A | A, where the music may continue smoothly) makes such a stripe *start* at its
    first bar; a repeat that stops makes one *end*. For each bar, the cue is the largest
    step over lags ``l >= min_lag`` between the mean of ``D`` over the ``width`` bars
    after it and over the ``width`` bars before it (lags reaching before the song count as
    the song's mean similarity).

    Returns
    -------
    start, end : ndarray ``[n]``
        Stripe-start and stripe-end cues per bar, >= 0 (0 at the first bar).

    Examples
    --------
    >>> lab, pos = np.repeat([0, 1, 1, 2], 8), np.tile(np.arange(8), 4)   # A B B C
    >>> key = 8 * lab + pos
    >>> S = (key[:, None] == key[None, :]).astype(float)
    >>> st, en = repetition_cues(S)
    >>> int(np.argmax(st)), int(np.argmax(en))
    (16, 24)
    """
    n = S.shape[0]
    start, end = np.zeros(n), np.zeros(n)
    if n <= min_lag + 1:
        return start, end
    mu = float(S.mean())
    i = np.arange(n)[:, None]
    lags = np.arange(min_lag, n)[None, :]
    j = i - lags
    D = np.where(j >= 0, S[i, np.clip(j, 0, n - 1)], mu)        # [n, lags]
    c = np.vstack([np.zeros((1, D.shape[1])), np.cumsum(D, axis=0)])
    w = max(1, int(width))
    idx = np.arange(n)
    a1 = np.minimum(idx + w, n)
    b0 = np.maximum(idx - w, 0)
    after = (c[a1] - c[idx]) / np.maximum(a1 - idx, 1)[:, None]
    before = (c[idx] - c[b0]) / np.maximum(idx - b0, 1)[:, None]
    ok = (a1 - idx >= 2) & (idx - b0 >= 2)
    start[ok] = np.maximum((after - before)[ok].max(axis=1), 0.0)
    end[ok] = np.maximum((before - after)[ok].max(axis=1), 0.0)
    start[0] = end[0] = 0.0
    return start, end


def _step(x: np.ndarray, w: int = 2) -> np.ndarray:
    """|mean of the ``w`` values from i - mean of the ``w`` before i| per index."""
    n = len(x)
    c = np.concatenate([[0.0], np.cumsum(x)])
    idx = np.arange(n)
    a1, b0 = np.minimum(idx + w, n), np.maximum(idx - w, 0)
    after = (c[a1] - c[idx]) / np.maximum(a1 - idx, 1)
    before = (c[idx] - c[b0]) / np.maximum(idx - b0, 1)
    out = np.abs(after - before)
    out[(a1 == idx) | (b0 == idx)] = 0.0
    return out


#: Names of the per-bar boundary cues of :func:`boundary_cues`, in column order.
CUE_NAMES = ("foote2", "foote4", "foote8", "sf", "rep_start", "rep_end", "chroma4",
             "timbre4", "loudness", "onsets")


def boundary_cues(feats: dict[str, np.ndarray], S: np.ndarray) -> np.ndarray:
    """Per-bar evidence that a section starts there, one column per :data:`CUE_NAMES`.

    Foote novelty of the self-similarity with kernels of half-width 2, 4 and 8 bars; the
    structure-feature novelty (:func:`structure_novelty`); the repetition start and end
    cues (:func:`repetition_cues`); Foote novelty (4 bars) of chroma alone and of timbre
    alone; and the step in loudness and in onset density (z-scored, 2 bars after against 2
    before). Each column is divided by its maximum over the song (so in [0, 1]).

    Parameters
    ----------
    feats : dict
        :func:`bar_features`'s output.
    S : ndarray ``[bars, bars]``
        :func:`self_similarity` of ``feats``.

    Returns
    -------
    ndarray ``[bars, len(CUE_NAMES)]``
    """
    Sc = self_similarity(feats["chroma"], feats["timbre"], chroma_weight=1.0)
    St = self_similarity(feats["chroma"], feats["timbre"], chroma_weight=0.0)
    rs, re_ = repetition_cues(S)
    cols = [novelty(S, 2), novelty(S, 4), novelty(S, 8), structure_novelty(S), rs, re_,
            novelty(Sc, 4), novelty(St, 4),
            _step(_z(feats["loudness"][:, None])[:, 0]),
            _step(_z(feats["onsets"][:, None])[:, 0])]
    X = np.stack(cols, axis=1)
    X[0] = 0.0
    top = X.max(axis=0)
    return X / np.where(top > 1e-12, top, 1.0)


def section_boundaries(nov: np.ndarray, *, min_section_bars: int = 4, grid: int = 4,
                       threshold: float = 0.35) -> np.ndarray:
    """Section starts (bar indices, beginning with 0) from a novelty curve.

    Peaks at least ``min_section_bars`` apart whose height is at least ``threshold`` of
    the curve's maximum (and above its median) are boundaries. A boundary one bar off the
    ``grid``-bar grid counted from the previous boundary moves onto it when the novelty
    there is at least 0.8 of the peak's (sections are usually whole phrases).

    Returns
    -------
    ndarray of int
    """
    n = len(nov)
    if n == 0:
        return np.zeros(0, int)
    top = float(nov.max())
    if top <= 0:
        return np.zeros(1, int)
    height = max(threshold * top, float(np.median(nov)))
    peaks, _ = find_peaks(np.concatenate([nov, [0.0]]), height=height,
                          distance=max(1, min_section_bars))
    peaks = peaks[(peaks >= min_section_bars) & (peaks <= n - min_section_bars)]
    out = [0]
    for p in peaks:
        q = int(p)
        off = (q - out[-1]) % grid
        for cand in ((q - off) if off == 1 else None, (q + grid - off) if off == grid - 1
                     else None):
            if cand is not None and 0 < cand < n and nov[cand] >= 0.8 * nov[q]:
                q = cand
                break
        if q - out[-1] >= min_section_bars and n - q >= min_section_bars:
            out.append(q)
    return np.asarray(out, dtype=int)


def neighbour_cues(X: np.ndarray) -> np.ndarray:
    """Each bar's cues beside those of the bar before and the bar after it.

    The two-bar embedding of :func:`self_similarity` blurs a boundary over the bar before
    it, so the score of a bar reads its neighbours' cues too (zeros beyond the ends).

    Returns
    -------
    ndarray ``[bars, 3 * cues]``
        Columns: the bar's cues, the previous bar's, the next bar's.
    """
    z = np.zeros((1, X.shape[1]))
    return np.hstack([X, np.vstack([z, X[:-1]]), np.vstack([X[1:], z])])


#: Weights of the boundary cues, rows: the bar's own :data:`CUE_NAMES` cues, the bar
#: before's, the bar after's (:func:`neighbour_cues`); and the bias. A logistic regression
#: of "a section starts at this bar" fitted on the training set
#: (``benchmarks/structure_train.py``, 40 pieces) and the constructed set's tuning half
#: (12), each with its reference and with its detected beats, positives weighted to balance
#: the classes, L2 3e-3. Re-fit with ``python benchmarks/fit_sections.py``.
CUE_WEIGHTS = np.array([
    [0.960, 0.698, 0.502, 1.632, 1.040, 0.638, 0.722, 0.659, 1.337, 1.254],
    [0.741, 0.324, 0.106, 1.310, -0.095, -0.656, 0.070, 0.576, -0.581, -0.566],
    [-0.063, -0.492, 0.249, -0.936, -0.450, 0.215, -0.364, -0.365, -0.263, -0.819],
])
CUE_BIAS = -4.501
#: Boundary choice (:func:`pick_boundaries`), chosen with the L2 weight by grid on the same
#: pieces (boundary F at 3 s and phrase F, averaged per group of pieces and beat source, then
#: over the groups): a bar's score must exceed ``SECTION_THRESHOLD`` (logit; at least even
#: odds), sections are at least ``SECTION_MIN_BARS`` long, and a section (but the last)
#: whose length is not a whole number of 4-bar phrases costs ``GRID_PENALTY``.
SECTION_THRESHOLD = 0.0
SECTION_MIN_BARS = 3
#: ... and at least this many beats (the shortest section of the training pieces is 4 bars
#: of 3/4), so a song tracked in 2/4 does not get 6-beat sections.
SECTION_MIN_BEATS = 0
GRID_PENALTY = 1.0


#: A change of tempo by more than this factor between the bars before and after a bar
#: line (the mean beat period over up to :data:`TEMPO_BARS` bars on each side, at least
#: two) opens a section there, whatever the sound says: a song that changes tempo changes
#: section, and the fitted cues (chroma, timbre, loudness) do not see tempo. The
#: constructed and training sets' sections of one piece differ in tempo by at most ±3 %
#: each, so the rule does not fire between them.
TEMPO_STEP = 1.1
TEMPO_BARS = 4
#: The boundary logit given to a tempo change (far above :data:`SECTION_THRESHOLD`).
TEMPO_LOGIT = 10.0


def bar_periods(beats: np.ndarray, first_beat: np.ndarray, end: float) -> np.ndarray:
    """Mean beat period (s) inside each bar of :func:`bar_grid` (a pickup or a last bar
    that is not whole counts its own beats)."""
    beats = np.asarray(beats, dtype=float)
    first = np.asarray(first_beat, dtype=int)
    t = np.append(beats[first], end)
    counts = np.diff(np.append(first, len(beats)))
    return np.diff(t) / np.maximum(counts, 1)


def tempo_steps(periods: np.ndarray, *, bars: int = TEMPO_BARS) -> np.ndarray:
    """Per bar line, ``|log|`` of the mean beat period after it over the mean before it.

    ``periods`` is :func:`bar_periods`; each side's mean is over up to ``bars`` bars and
    needs at least two (0 otherwise).

    Examples
    --------
    >>> p = np.array([0.6] * 6 + [60 / 128] * 8)        # 6 bars at 100 bpm, then 128
    >>> np.round(tempo_steps(p), 2)[4:9].tolist()
    [0.12, 0.18, 0.25, 0.19, 0.13]
    """
    d = np.asarray(periods, dtype=float)
    out = np.zeros(len(d))
    for b in range(2, len(d) - 1):
        before, after = d[max(0, b - bars):b], d[b:b + bars]
        if before.mean() > 0 and after.mean() > 0:
            out[b] = abs(float(np.log(after.mean() / before.mean())))
    return out


def tempo_boundaries(periods: np.ndarray, *, step: float = TEMPO_STEP) -> np.ndarray:
    """Bars (indices) where the tempo changes by more than ``step``: :func:`tempo_steps`
    above ``log(step)`` and the largest of its neighbours.

    Examples
    --------
    >>> tempo_boundaries(np.array([0.6] * 6 + [60 / 128] * 8)).tolist()
    [6]
    >>> tempo_boundaries(np.array([0.6, 0.61, 0.59, 0.62] * 4)).tolist()   # steady
    []
    """
    s = tempo_steps(periods)
    left = np.concatenate([[0.0], s[:-1]])
    right = np.concatenate([s[1:], [0.0]])
    return np.flatnonzero((s > np.log(step)) & (s >= left) & (s > right))


def boundary_score(X: np.ndarray) -> np.ndarray:
    """The fitted boundary logit per bar from :func:`boundary_cues`'s matrix."""
    return neighbour_cues(X) @ CUE_WEIGHTS.ravel() + CUE_BIAS


def pick_boundaries(score: np.ndarray, *, threshold: float = SECTION_THRESHOLD,
                    min_section_bars: int = SECTION_MIN_BARS, grid: int = 4,
                    grid_penalty: float = GRID_PENALTY) -> np.ndarray:
    """Section starts (bar indices, beginning with 0) that best explain a boundary score.

    Dynamic programming over the bars: the chosen starts maximise the sum of
    ``score[b] - threshold`` over the starts ``b`` (bar 0 excluded) minus ``grid_penalty``
    for every section but the last whose length is not a multiple of ``grid`` bars, with
    every section at least ``min_section_bars`` long. So a bar is a boundary where its
    evidence is above the threshold, and a boundary whose evidence is close to a grid
    bar's moves onto the phrase grid of the section before it (the penalty never makes
    more sections: splitting 8 bars into 4 + 4 costs nothing and gains nothing).

    Parameters
    ----------
    score : ndarray ``[bars]``
        Boundary evidence per bar (a logit, :func:`boundary_score`).

    Returns
    -------
    ndarray of int

    Examples
    --------
    >>> s = np.full(16, -3.0); s[8] = 2.0; s[7] = 2.2     # bar 7 a little stronger
    >>> pick_boundaries(s, grid_penalty=1.0).tolist()     # ... but 8 is on the grid
    [0, 8]
    """
    n = len(score)
    m = max(1, int(min_section_bars))
    if n < 2 * m:
        return np.zeros(1, int)
    best = np.full(n + 1, -np.inf)
    prev = np.full(n + 1, -1)
    best[0] = 0.0
    for j in range(m, n + 1):
        i = np.arange(0, j - m + 1)
        if j == n:
            v = best[i]
        else:
            v = (best[i] + float(score[j]) - threshold
                 - np.where((j - i) % grid != 0, grid_penalty, 0.0))
        k = int(np.argmax(v))
        if np.isfinite(v[k]):
            best[j], prev[j] = v[k], i[k]
    out = []
    j = int(prev[n])
    while j > 0:
        out.append(j)
        j = int(prev[j])
    return np.asarray([0] + out[::-1], dtype=int)


def _pair_similarity(S: np.ndarray, a0: int, a1: int, b0: int, b1: int, lags: int = 1
                     ) -> float:
    la, lb = a1 - a0, b1 - b0
    best = -np.inf
    for lag in range(-lags, lags + 1):
        t = np.arange(min(la, lb))
        i, j = a0 + t, b0 + t + lag
        ok = (j >= b0) & (j < b1)
        if ok.sum() >= max(2, min(la, lb) // 2):
            best = max(best, float(S[i[ok], j[ok]].mean()))
    return best


def label_sections(S: np.ndarray, bounds: np.ndarray, *, z_threshold: float = 1.0
                   ) -> list[str]:
    """Labels A, B, A, C … for the sections starting at ``bounds`` (bar indices).

    A section takes the label of the earlier section it resembles most when the mean
    similarity along their aligned diagonal (best of lags -1, 0, 1) is at least
    ``z_threshold`` standard deviations above the mean similarity of all pairs of bars
    more than two bars apart; otherwise it gets a new letter.

    Returns
    -------
    list of str
    """
    n = S.shape[0]
    ends = np.append(bounds[1:], n)
    iu = np.triu_indices(n, k=3)
    vals = S[iu] if len(iu[0]) else S.ravel()
    mu, sd = float(vals.mean()), float(vals.std()) or 1.0
    labels: list[str] = []
    letters = iter(string.ascii_uppercase + string.ascii_lowercase)
    for k, (a0, a1) in enumerate(zip(bounds, ends, strict=True)):
        best, who = -np.inf, -1
        for j in range(k):
            s = _pair_similarity(S, int(bounds[j]), int(ends[j]), int(a0), int(a1))
            if s > best:
                best, who = s, j
        if who >= 0 and (best - mu) / sd >= z_threshold:
            labels.append(labels[who])
        else:
            labels.append(next(letters))
    return labels


def phrase_grid(bounds: np.ndarray, n_bars: int, phrase_bars: int) -> list[tuple[int, int]]:
    """Phrases as (first bar, end bar): every ``phrase_bars`` bars from each section start.

    A remainder shorter than half a phrase joins the phrase before it.

    Examples
    --------
    >>> phrase_grid(np.array([0, 8]), 17, 4)
    [(0, 4), (4, 8), (8, 12), (12, 17)]
    """
    ends = np.append(bounds[1:], n_bars)
    out: list[tuple[int, int]] = []
    for a, b in zip(bounds, ends, strict=True):
        starts = list(range(int(a), int(b), phrase_bars))
        if len(starts) > 1 and b - starts[-1] < phrase_bars / 2:
            starts.pop()
        for i, s in enumerate(starts):
            out.append((s, starts[i + 1] if i + 1 < len(starts) else int(b)))
    return out


def _choose_phrase_bars(nov: np.ndarray, bounds: np.ndarray, n_bars: int) -> int:
    """4 bars per phrase, or 8 when the novelty at 8-bar phrase starts clearly beats the
    novelty at the 4-bar starts between them."""
    ends = np.append(bounds[1:], n_bars)
    on8, mid = [], []
    for a, b in zip(bounds, ends, strict=True):
        for s in range(int(a) + 4, int(b), 4):
            (on8 if (s - a) % 8 == 0 else mid).append(nov[s])
    if len(on8) >= 2 and len(mid) >= 2 and np.mean(on8) > 1.5 * np.mean(mid) + 1e-9:
        return 8
    return 4


# --------------------------------------------------------------------------- entry

def analyze_structure(samples: np.ndarray, sr: int, beats: Any, *,
                      phrase_bars: int | None = None,
                      min_section_bars: int | None = None,
                      threshold: float = SECTION_THRESHOLD,
                      features: OnsetFeatures | None = None) -> Structure:
    """Bars, phrases and labelled sections of a song, from its beats.

    Parameters
    ----------
    samples : ndarray
        Audio ``[N]`` or ``[N, C]``.
    sr : int
        Sample rate (Hz).
    beats : Beats
        The song's beats (``times``, ``downbeats``, ``meter``, ``bpm``), used as they are:
        the tempo octave is chosen before (:mod:`dancegraph.audio.beats`).
    phrase_bars : int, optional
        Bars per phrase (default: 4, or 8 when the song's novelty says so).
    min_section_bars : int, optional
        Shortest section (bars); default :data:`SECTION_MIN_BARS`, and at least
        :data:`SECTION_MIN_BEATS` beats (so 6 bars of 2/4, 4 of 3/4).
    threshold : float
        Boundary threshold on the fitted boundary score (a logit), see
        :func:`pick_boundaries`.
    features : OnsetFeatures, optional
        The song's onset analysis, shared with the beat tracker (computed otherwise).

    Returns
    -------
    Structure

    Raises
    ------
    InputError
        Fewer than two beats.

    Examples
    --------
    >>> from dancegraph.examples import example_beats, example_song
    >>> y, sr = example_song()
    >>> st = analyze_structure(y, sr, example_beats())
    >>> st.meter, len(st.sections), st.sections[0].label
    (4, 1, 'A')
    """
    times = np.asarray(beats.times, dtype=float)
    if len(times) < 2:
        raise InputError(f"structure needs at least two beats, got {len(times)}")
    if phrase_bars is not None and phrase_bars < 1:
        raise InputError(f"phrase_bars must be at least 1, got {phrase_bars}")
    meter = int(getattr(beats, "meter", 0) or 0)
    down = np.asarray(getattr(beats, "downbeats", ()), dtype=float)
    notes: list[str] = []
    if len(down) == 0:
        notes.append("no downbeats: bars of 4 beats from the first beat")
    meter = meter or 4
    first, starts, end = bar_grid(times, down, meter)
    nb = len(first)
    bpm = float(getattr(beats, "bpm", 0.0) or 60.0 / float(np.median(np.diff(times))))
    feats = bar_features(samples, sr, times, first, end, meter, features=features)
    energy = _z(feats["loudness"][:, None])[:, 0] + _z(feats["onsets"][:, None])[:, 0]
    S = self_similarity(feats["chroma"], feats["timbre"])
    if nb < MIN_BARS:
        notes.append(f"the song has {nb} bars (fewer than {MIN_BARS}): one section, "
                     "phrases of its whole length")
        bounds = np.zeros(1, int)
        nov = np.zeros(nb)
        labels = ["A"]
        pb = phrase_bars or max(1, nb)
    else:
        nov = boundary_score(boundary_cues(feats, S))
        steps = tempo_boundaries(bar_periods(times, first, end))
        nov[steps] = np.maximum(nov[steps], TEMPO_LOGIT)
        bounds = pick_boundaries(nov, threshold=threshold,
                                 min_section_bars=min_section_bars or max(
                                     SECTION_MIN_BARS, -(-SECTION_MIN_BEATS // meter)))
        labels = label_sections(S, bounds)
        pb = phrase_bars or _choose_phrase_bars(1.0 / (1.0 + np.exp(-nov)), bounds, nb)
    # the last bar ends a beat after the last beat, or where the song does if sooner
    bar_t = np.append(starts, max(min(end, len(samples) / float(sr)), float(starts[-1])))
    sec_ends = np.append(bounds[1:], nb)
    sections = [Section(float(bar_t[a]), float(bar_t[b]), lab)
                for a, b, lab in zip(bounds, sec_ends, labels, strict=True)]
    phrases = [(float(bar_t[a]), float(bar_t[b])) for a, b in phrase_grid(bounds, nb, pb)]
    return Structure(bpm=bpm, meter=meter, beats=times,
                     downbeats=down.copy() if len(down) else starts.copy(),
                     bars=starts, end=end, phrases=phrases, sections=sections,
                     phrase_bars=int(pb), bar_energy=energy, ssm=S, notes=notes)
