"""Beat tracking: the paper's low-pass volume peaks and a stronger default tracker.

``detect_beats(samples, sr, method="default")`` runs

1. :mod:`~dancegraph.audio.onset` — multi-band log-compressed spectral flux with
   low-frequency emphasis, 50 frames per second (the public
   :func:`~dancegraph.audio.onset.onset_envelope`), scaled to a (0, 1) activation;
2. a first, coarse pass (25 fps) of the beat HMM over the whole tempo range
   (55–215 bpm) finds the pulse; its metrical level (half, same or double tempo) is
   chosen by autocorrelation salience times a log-normal tempo prior (120 bpm,
   0.5 octave), and a level is only allowed where its beats are clearly stronger than
   the points between them (a click track at 200 bpm stays at 200); the coarse pass's
   tempo stiffness is scaled to its frame rate (``coarse_lambda``);
3. :func:`~dancegraph.audio.tempo.viterbi_beats` — exact Viterbi decoding of the
   bar-pointer HMM over beat phase and tempo (Krebs, Böck & Widmer 2015, as in madmom's
   DBN tracker, but on the hand-made onset curve) at 50 fps within ±40 % of that tempo,
   so the beats follow tempo changes while keeping the chosen level;
4. the swing check (:func:`_swing_shift`): beats that sit on the short swung note of
   a long-short (shuffle) pattern move one third of a beat later, onto the beat;
5. downbeats: the bar length (2, 3 or 4 beats, 4 unless another is clearly better)
   and its phase that maximise the contrast of bar-start accents (low-band onset
   strength and harmonic change of a chromagram) at the beats
   (:func:`estimate_downbeats`).

No trained model is involved.

``method="paper"`` runs :func:`~dancegraph.audio.paper.paper_beats`.
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError

__all__ = ["Beats", "detect_beats", "read_beats_file", "write_beats_file",
           "onset_envelope", "default_beats", "estimate_downbeats"]

from .onset import onset_envelope  # noqa: E402  (re-exported, public)

#: Below this RMS (about -70 dBFS) the audio counts as silent.
SILENCE_RMS = 3e-4


@dataclass(frozen=True, eq=False)
class Beats:
    """Detected beats of one piece of music.

    Attributes
    ----------
    times : ndarray
        Beat times in seconds, increasing.
    bpm : float
        Global tempo in beats per minute (0 when no beats were found).
    tempo_curve : ndarray
        Local tempo (bpm) at each beat, same length as ``times``.
    downbeats : ndarray
        Times (s) of the first beat of each bar (a subset of ``times``; empty for
        ``method="paper"``).
    strength : ndarray
        Onset strength at each beat, scaled to [0, 1] by the song's maximum.
    method : str
        ``"default"`` or ``"paper"``.
    meter : int
        Beats per bar used for the downbeats (0 when unknown).

    Instances compare by identity (the fields are arrays).
    """

    times: np.ndarray
    bpm: float
    tempo_curve: np.ndarray
    downbeats: np.ndarray
    strength: np.ndarray
    method: str
    meter: int = 0

    def __len__(self) -> int:
        return len(self.times)


def _empty(method: str) -> Beats:
    z = np.zeros(0)
    return Beats(times=z, bpm=0.0, tempo_curve=z.copy(), downbeats=z.copy(),
                 strength=z.copy(), method=method)


def _check_samples(samples: np.ndarray, sr: int) -> np.ndarray:
    y = np.asarray(samples)
    if y.ndim == 2:
        y = y.mean(axis=1)
    if y.ndim != 1:
        raise InputError(f"audio must be [N] or [N, C], got shape {np.shape(samples)}")
    if int(sr) <= 0:
        raise InputError(f"sample rate must be positive, got {sr}")
    y = y.astype(np.float32, copy=False)
    if y.size and not np.all(np.isfinite(y)):
        raise InputError("audio holds NaN or infinite samples")
    return y


def detect_beats(samples: np.ndarray, sr: int, *, method: str = "default",
                 **params: object) -> Beats:
    """Find the beats of a piece of music.

    Parameters
    ----------
    samples : ndarray
        Audio, ``[N]`` or ``[N, C]`` (channels are averaged), full scale ±1.
    sr : int
        Sample rate in Hz (any; analysis runs at a fixed internal rate).
    method : {"default", "paper"}
        ``"default"``: spectral-flux onsets + tempo prior + HMM decoding, with downbeats;
        ``"paper"``: the published low-pass dB-volume peak picker
        (:func:`dancegraph.audio.paper.paper_beats`; parameters go there).
    **params
        Parameters of the chosen method (see :func:`default_beats` and
        :func:`dancegraph.audio.paper.paper_beats`).

    Returns
    -------
    Beats
        Zero beats (and a ``UserWarning``) for silent audio or audio too short to hold
        two beats.

    Raises
    ------
    InputError
        NaN/inf samples, a bad shape or rate, an unknown method or parameter.

    Examples
    --------
    >>> sr = 22050
    >>> y = np.zeros(sr * 8, dtype=np.float32)
    >>> y[(np.arange(16) * 0.5 * sr).astype(int)] = 1.0        # clicks at 120 bpm
    >>> b = detect_beats(y, sr)
    >>> round(b.bpm)
    120
    """
    y = _check_samples(samples, sr)
    if method not in ("default", "paper"):
        raise InputError(f"unknown beat tracking method {method!r} (use 'default' or 'paper')")
    if y.size == 0 or float(np.sqrt(np.mean(y.astype(np.float64) ** 2))) < SILENCE_RMS:
        warnings.warn("audio is silent (RMS below -70 dBFS): no beats", UserWarning,
                      stacklevel=2)
        return _empty(method)
    dur = y.size / float(sr)
    if dur < 1.0:
        warnings.warn(f"audio is {dur:.2f} s long: too short to hold two beats (need 1 s)",
                      UserWarning, stacklevel=2)
        return _empty(method)
    try:
        if method == "paper":
            from .paper import paper_beats

            return paper_beats(y, int(sr), **params)  # type: ignore[arg-type]
        return default_beats(y, int(sr), **params)  # type: ignore[arg-type]
    except InputError:
        raise
    except (TypeError, ValueError) as exc:
        raise InputError(f"bad parameter for method {method!r}: {exc}") from None


def default_beats(samples: np.ndarray, sr: int, *, min_bpm: float = 55.0,
                  max_bpm: float = 215.0, prior_bpm: float = 120.0,
                  prior_octaves: float = 0.5, tempo_band: float = 1.4,
                  transition_lambda: float = 100.0, observation_lambda: int = 16,
                  activation_scale: float = 1.0, low_weight: float = 1.5,
                  fps: float = 50.0, tempo_harmonics: int = 1, coarse_pass: bool = True,
                  level_contrast: float = 0.1, tempo_spread: float = 0.0,
                  silence_db: float = 50.0, coarse_lambda: float | None = None,
                  swing_check: bool = True,
                  swing_ratio: float = 0.5, downbeats: bool = True) -> Beats:
    """The default tracker (see the module docstring for the steps).

    Parameters
    ----------
    samples : ndarray
        Mono audio, full scale ±1.
    sr : int
        Sample rate (Hz).
    min_bpm, max_bpm : float
        Overall tempo range (bpm).
    prior_bpm, prior_octaves : float
        Log-normal tempo prior of the global tempo estimate.
    coarse_pass : bool
        Find the pulse with a first full-range HMM pass on a 25 fps grid, then pick
        its octave (half, same, double) by prior-weighted tempo salience; otherwise the
        global tempo is the salience maximum alone.
    level_contrast : float
        A metrical level keeps its full score only when its beats carry at least this
        much more onset strength than the positions halfway between them (relative
        contrast, see ``_level_contrast``); below, its score is scaled down linearly
        (0 disables the check).
    tempo_harmonics : int
        Number of lag multiples in the tempo comb.
    tempo_band : float
        The HMM's tempo range is ``[bpm / tempo_band, bpm * tempo_band]`` around the
        estimate (clipped to ``[min_bpm, max_bpm]``).
    tempo_spread : float
        If positive, a soft log-normal preference (this standard deviation in octaves)
        for tempi near the estimate, paid at every beat, on top of the hard band.
    silence_db : float
        Beats are dropped before the first and after the last 20 ms block that is
        within this many dB of the loudest block (and above -70 dBFS).
    transition_lambda, observation_lambda : float
        HMM tempo stiffness and beat-region fraction (see
        :func:`~dancegraph.audio.tempo.viterbi_beats`).
    coarse_lambda : float, optional
        Tempo stiffness of the coarse pass. Default ``transition_lambda`` scaled by the
        coarse grid's frame-rate ratio (50 at 25 fps for 100 at 50 fps): on a coarser
        grid neighbouring beat intervals differ by a larger ratio, so the same lambda
        would make the small tempo changes needed to follow a tempo between two grid
        intervals far costlier (swung 90 bpm, for one, then locks to a wrong tempo).
    activation_scale : float
        The onset envelope is divided by ``its 99th percentile / activation_scale``
        and clipped to (0, 1) to serve as the beat activation.
    low_weight : float
        Low-band weight of the onset envelope.
    fps : float
        Frame rate of the analysis (frames per second).
    swing_check, swing_ratio : bool, float
        Swing / shuffle phase check (:func:`_swing_shift`): when the onsets one third
        of a beat after the decoded beats carry at least ``swing_ratio`` of the beats'
        strength while two thirds and halfway are quiet, the decoded beats sit on the
        short swung note and move one third of a beat later, onto the long note.
    downbeats : bool
        Also estimate the meter and downbeats.

    Returns
    -------
    Beats
    """
    from .onset import envelope_from_flux, log_spectrogram, spectral_flux
    from .tempo import estimate_tempo, tempo_strengths, viterbi_beats

    spec, centres, fps = log_spectrogram(samples, sr, fps=fps)
    flux = spectral_flux(spec)
    env = envelope_from_flux(flux, centres, fps, low_weight=low_weight)
    if env.size < 4 or not np.any(env > 0):
        warnings.warn("no onsets found: no beats", UserWarning, stacklevel=3)
        return _empty("default")
    ref = np.percentile(env, 99)
    act = env / (ref / activation_scale) if ref > 0 else env
    act = np.clip(act, 0.0, 1.0) * 0.98 + 0.01
    bpm0 = 0.0
    if coarse_pass:
        # pass 1: full tempo range on a coarse (max-pooled) grid finds the pulse family
        q = max(1, int(round(fps / 25.0)))
        n = (len(act) // q) * q
        ca = act[:n].reshape(-1, q).max(axis=1)
        cf, _ = viterbi_beats(ca, fps / q, min_bpm=min_bpm, max_bpm=max_bpm,
                              transition_lambda=(transition_lambda / q if coarse_lambda
                                                 is None else coarse_lambda),
                              observation_lambda=observation_lambda, correct=False)
        if len(cf) >= 3:
            th = 60.0 * fps / q / float(np.median(np.diff(cf)))
            cands = [c for c in (th / 2, th, th * 2) if min_bpm <= c <= max_bpm] or [th]
            # the octave of the pulse with the best prior-weighted salience; a level
            # needs evidence: its beats must be stronger than the points between them
            bpm_grid, sal = tempo_strengths(env, fps, min_bpm=min_bpm / 1.2,
                                            max_bpm=max_bpm * 1.2, prior_bpm=prior_bpm,
                                            prior_octaves=prior_octaves,
                                            harmonics=tempo_harmonics)
            score = [float(np.interp(-c, -bpm_grid, sal)) for c in cands]
            if level_contrast > 0:
                lc = dict(zip((th / 2, th, th * 2), _level_contrast(env, cf * q, fps),
                              strict=True))
                score = [sc * float(np.clip(lc[c] / level_contrast, 0.0, 1.0))
                         for sc, c in zip(score, cands, strict=True)]
            bpm0 = cands[int(np.argmax(score))]
    if bpm0 <= 0:
        bpm0 = estimate_tempo(env, fps, min_bpm=min_bpm, max_bpm=max_bpm,
                              prior_bpm=prior_bpm, prior_octaves=prior_octaves,
                              harmonics=tempo_harmonics)
    if bpm0 <= 0:
        bpm0 = prior_bpm
    lo = max(min_bpm, bpm0 / tempo_band)
    hi = min(max_bpm, bpm0 * tempo_band)
    if hi <= lo:
        lo, hi = min_bpm, max_bpm
    logprior = None
    if tempo_spread:
        def logprior(b: np.ndarray) -> np.ndarray:
            return -0.5 * (np.log2(b / bpm0) / tempo_spread) ** 2
    frames, ints = viterbi_beats(act, fps, min_bpm=lo, max_bpm=hi,
                                 transition_lambda=transition_lambda,
                                 observation_lambda=observation_lambda,
                                 tempo_logprior=logprior)
    if swing_check and len(frames) >= 8:
        frames, ints = _swing_shift(env, frames, ints, fps, ratio=swing_ratio)
    # no beats in silence before the music starts or after it ends
    t_on, t_off = _active_span(samples, sr, silence_db)
    keep = (frames / fps >= t_on - 0.05) & (frames / fps <= t_off + 0.05)
    frames, ints = frames[keep], ints[keep]
    times = frames / fps
    if len(times) == 0:
        return _empty("default")
    curve = 60.0 * fps / ints.astype(float)
    if len(times) > 1:
        bpm = float(60.0 / np.median(np.diff(times)))
    else:
        bpm = float(curve[0])
    emax = float(env.max())
    strength = env[frames] / emax if emax > 0 else np.zeros(len(frames))
    meter, dbs = 0, np.zeros(0)
    if downbeats and len(times) >= 4:
        from .onset import chromagram

        meter, dbs = estimate_downbeats(spec, flux, centres, fps, times,
                                        chroma=chromagram(samples, sr))
    return Beats(times=times.astype(float), bpm=bpm, tempo_curve=curve,
                 downbeats=dbs, strength=strength.astype(float), method="default",
                 meter=meter)


def _swing_shift(env: np.ndarray, frames: np.ndarray, ints: np.ndarray, fps: float, *,
                 ratio: float = 0.5, quiet: float = 0.35
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Move beats that sit on the short note of a swing / shuffle pattern.

    In swing the beat is divided long-short (about 2/3 + 1/3): onsets fall on the beat
    and about two thirds into it. A tracker with the right period may lock onto the
    swung note instead; its beats then see a strong onset about one third of a beat
    *later* (the real beat) and nothing two thirds later, while on the real beats the
    pattern is the reverse. With ``s(a, b)`` the mean over beat intervals of the
    envelope maximum between phases ``a`` and ``b`` of the interval, the beats move
    when the swung window ``s(0.29, 0.43)`` holds at least ``ratio`` of the beats' own
    ``s(-0.04, 0.04)`` while the sixteenth ``s(0.19, 0.27)``, the half ``s(0.46, 0.54)``
    and the two-thirds ``s(0.6, 0.73)`` windows stay below ``quiet`` times the swung
    window (which rules out straight eighths and sixteenths, full triplets, echoes
    right after a hit, and a half-tempo lock). Every beat then moves to the envelope
    maximum in its swung window (and a beat is added before the first when it fits).
    Otherwise the beats are returned unchanged. Returns ``(frames, intervals)``.
    """
    n = len(env)
    e = np.asarray(env, dtype=np.float64)
    f = np.asarray(frames, dtype=int)
    ints = np.asarray(ints)
    gaps = np.diff(f).astype(float)
    if len(gaps) == 0 or np.any(gaps < 6):
        return f, ints

    def window(a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
        """Per-interval envelope maximum and its frame within phases [a, b]."""
        lo = np.clip(f[:-1] + np.round(a * gaps).astype(int), 0, n - 1)
        hi = np.clip(f[:-1] + np.round(b * gaps).astype(int), lo, n - 1)
        width = int((hi - lo).max()) + 1
        idx = np.minimum(lo[:, None] + np.arange(width)[None, :], hi[:, None])
        vals = e[idx]
        k = vals.argmax(axis=1)
        return vals[np.arange(len(lo)), k], idx[np.arange(len(lo)), k]

    s0 = float(window(-0.04, 0.04)[0].mean())
    sw_v, sw_at = window(0.29, 0.43)
    sw = float(sw_v.mean())
    others = [float(window(a, b)[0].mean()) for a, b in ((0.19, 0.27), (0.46, 0.54),
                                                          (0.6, 0.73))]
    if not (s0 > 0 and sw >= ratio * s0 and max(others) < quiet * sw):
        return f, ints
    last_gap = float(gaps[-1])
    lo = int(min(n - 1, f[-1] + round(0.29 * last_gap)))
    hi = int(min(n, f[-1] + round(0.43 * last_gap) + 1))
    tail = [lo + int(np.argmax(e[lo:hi]))] if hi > lo else []
    target = np.concatenate([sw_at, tail]).astype(int)
    out_ints = ints[:len(target)]
    first = int(target[0] - ints[0])
    if first >= 1:                           # the real beat before the first swung note
        w = max(1, int(round(0.04 * fps)))
        a, b = max(0, first - w), min(n, first + w + 1)
        target = np.concatenate([[a + int(np.argmax(e[a:b]))], target])
        out_ints = np.concatenate([ints[:1], out_ints])
    return np.maximum.accumulate(target), out_ints


def _active_span(samples: np.ndarray, sr: int, silence_db: float) -> tuple[float, float]:
    """First and last time (s) of a 20 ms block louder than the silence floor."""
    y = np.asarray(samples, dtype=np.float32)
    if y.ndim == 2:
        y = y.mean(axis=1)
    blk = max(1, int(0.02 * sr))
    n = (len(y) // blk) * blk
    if n == 0:
        return 0.0, len(y) / float(sr)
    rms = np.sqrt(np.mean(y[:n].reshape(-1, blk).astype(np.float64) ** 2, axis=1))
    floor = max(SILENCE_RMS, float(rms.max()) * 10.0 ** (-silence_db / 20.0))
    on = np.nonzero(rms > floor)[0]
    if len(on) == 0:
        return 0.0, len(y) / float(sr)
    return on[0] * blk / float(sr), (on[-1] + 1) * blk / float(sr)


def _level_contrast(env: np.ndarray, beat_frames: np.ndarray, fps: float
                    ) -> tuple[float, float, float]:
    """How much stronger the beats of the half, same and double metrical level of a beat
    sequence are than the positions halfway between them.

    For a level with beats ``b`` and in-between positions ``m`` the contrast is
    ``1 - sum(onset at m) / sum(onset at b)`` (onset = envelope maximum within 40 ms),
    clipped to [0, 1]: 0 means the in-between positions are as strong as the beats, so
    the level is not supported by the music.
    """
    n = len(env)
    w = max(1, int(round(0.04 * fps)))
    bf = np.clip(np.asarray(beat_frames, dtype=int), 0, n - 1)

    from scipy.ndimage import maximum_filter1d

    env_max = maximum_filter1d(np.asarray(env, dtype=np.float64), size=2 * w + 1,
                               mode="nearest")

    def peak(fr: np.ndarray) -> float:
        return float(env_max[np.clip(fr, 0, n - 1)].sum())

    def contrast(on: float, off: float) -> float:
        return float(np.clip(1.0 - off / on, 0.0, 1.0)) if on > 0 else 0.0

    if len(bf) < 3:
        return 1.0, 1.0, 1.0
    mids = (bf[:-1] + bf[1:]) // 2
    quarters = np.concatenate([(3 * bf[:-1] + bf[1:]) // 4, (bf[:-1] + 3 * bf[1:]) // 4])
    even, odd = peak(bf[0::2]), peak(bf[1::2])
    on, mid, qu = even + odd, peak(mids), peak(quarters)
    c_half = contrast(max(even, odd), min(even, odd))
    return c_half, contrast(on, mid * len(bf) / max(len(mids), 1)), \
        contrast(on + mid, qu * (len(bf) + len(mids)) / max(len(quarters), 1))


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
    """
    from .onset import _HIGH_SPLIT_HZ, _LOW_SPLIT_HZ

    beat_times = np.asarray(beat_times, dtype=float)
    n = len(beat_times)
    nf = flux.shape[0]
    if n < 4 or nf == 0:
        return 0, np.zeros(0)
    bf = np.clip(np.round(beat_times * fps).astype(int), 0, nf - 1)
    low = flux[:, centres < _LOW_SPLIT_HZ].sum(axis=1)
    w = 2
    from scipy.ndimage import maximum_filter1d

    low_acc = maximum_filter1d(low, size=2 * w + 1, mode="nearest")[bf]
    if chroma is None:
        sel = (centres >= 60) & (centres < _HIGH_SPLIT_HZ)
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


def read_beats_file(path: str | os.PathLike[str]) -> np.ndarray:
    """Read beat times: one time in seconds per line (extra columns ignored).

    Blank lines and lines starting with ``#`` are skipped.

    Parameters
    ----------
    path : path-like
        A text file.

    Returns
    -------
    ndarray of float
        The times, in file order.

    Raises
    ------
    InputError
        Missing file, or a line whose first field is not a finite number (with its
        line number).

    Examples
    --------
    >>> read_beats_file("song.beats")   # doctest: +SKIP
    array([0.52, 1.04, ...])
    """
    p = Path(path)
    if not p.is_file():
        raise InputError("no such beats file", path=p)
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise InputError("not a text file", path=p) from None
    out: list[float] = []
    for i, line in enumerate(text.splitlines(), start=1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        tok = s.replace(",", " ").split()[0]
        try:
            v = float(tok)
        except ValueError:
            raise InputError(f"expected a time in seconds, got {tok!r}", path=p,
                             line=i) from None
        if not np.isfinite(v):
            raise InputError(f"time is not finite: {tok!r}", path=p, line=i)
        out.append(v)
    return np.asarray(out, dtype=float)


def write_beats_file(path: str | os.PathLike[str], times: np.ndarray, *,
                     force: bool = False) -> Path:
    """Write beat times, one per line, in seconds with millisecond-and-better precision.

    Parameters
    ----------
    path : path-like
        Output text file (written atomically).
    times : array-like
        Beat times (s).
    force : bool
        Overwrite an existing file.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``force`` is false.
    """
    from .._util import atomic_write_text

    text = "".join(f"{float(t):.6f}\n" for t in np.asarray(times, dtype=float).ravel())
    return atomic_write_text(path, text, force=force)
