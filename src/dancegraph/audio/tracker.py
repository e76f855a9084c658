"""The default beat tracker: onset features in, beat times, tempo and strength out.

* :class:`TrackerParams` — its parameters, validated (one set of defaults).
* :func:`track_beats` — the stages: a beat activation from the onset envelope; a coarse
  full-range HMM pass that finds the pulse, whose metrical level is chosen by
  prior-weighted tempo salience and beat/off-beat contrast (:func:`_level_contrast`);
  the fine HMM pass within ``tempo_band`` of that tempo
  (:func:`~dancegraph.audio.tempo.viterbi_beats`); the swing check
  (:func:`_swing_shift`, and on stretches of the song :func:`_swing_shift_local`); no
  beats in leading or trailing silence
  (:func:`_active_span`).

The tracker returns arrays; :func:`dancegraph.audio.beats.detect_beats` adds the
downbeats (:mod:`dancegraph.audio.downbeats`) and builds the
:class:`~dancegraph.audio.beats.Beats`. No trained model is involved. Measured scores
and the tuning history are in BENCHMARKS.md (``## beats``).

References
----------
.. [1] F. Krebs, S. Böck, G. Widmer, "An efficient state-space model for joint tempo
   and meter tracking", ISMIR 2015 (the bar-pointer HMM, as in madmom's DBN tracker).
.. [2] D. P. W. Ellis, "Beat tracking by dynamic programming", JNMR 36(1), 2007 (the
   log-normal tempo prior on autocorrelation salience).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import maximum_filter1d, uniform_filter1d

from .._params import Params
from .onset import OnsetFeatures
from .tempo import estimate_tempo, tempo_strengths, viterbi_beats

__all__ = ["TrackerParams", "track_beats", "SILENCE_RMS"]

#: Below this RMS (about -70 dBFS) the audio counts as silent.
SILENCE_RMS = 3e-4


def _is_bool(v: object) -> bool:
    return isinstance(v, (bool, np.bool_))


@dataclass(frozen=True)
class TrackerParams(Params):
    """Parameters of the default tracker (the keyword arguments of ``detect_beats``).

    Attributes
    ----------
    min_bpm, max_bpm : float
        Overall tempo range (bpm): ``10 <= min_bpm < max_bpm <= 15 * fps`` (a beat at
        least 4 frames long).
    prior_bpm, prior_octaves : float
        Log-normal tempo prior of the global tempo estimate.
    tempo_band : float
        The fine pass's tempo range is ``[bpm / tempo_band, bpm * tempo_band]`` around
        the estimate (clipped to ``[min_bpm, max_bpm]``).
    transition_lambda, observation_lambda : float, int
        HMM tempo stiffness and beat-region fraction (see
        :func:`~dancegraph.audio.tempo.viterbi_beats`).
    activation_scale : float
        The onset envelope is divided by ``its 99th percentile / activation_scale``
        and clipped to (0, 1) to serve as the beat activation.
    low_weight : float
        Low-band weight of the onset envelope.
    fps : float
        Frame rate of the analysis (frames per second), 10 to 400.
    tempo_harmonics : int
        Number of lag multiples in the tempo comb.
    coarse_pass : bool
        Find the pulse with a first full-range HMM pass on a 25 fps grid, then pick
        its octave (half, same, double) by prior-weighted tempo salience; otherwise the
        global tempo is the salience maximum alone.
    level_contrast : float
        A metrical level keeps its full score only when its beats carry at least this
        much more onset strength than the positions halfway between them (relative
        contrast, see :func:`_level_contrast`); below, its score is scaled down
        linearly (0 disables the check).
    tempo_spread : float
        If positive, a soft log-normal preference (this standard deviation in octaves)
        for tempi near the estimate, paid at every beat, on top of the hard band.
    silence_db : float
        Beats are dropped before the first and after the last 20 ms block that is
        within this many dB of the loudest block (and above -70 dBFS).
    coarse_lambda : float, optional
        Tempo stiffness of the coarse pass. Default ``transition_lambda`` scaled by the
        coarse grid's frame-rate ratio (50 at 25 fps for 100 at 50 fps): on a coarser
        grid neighbouring beat intervals differ by a larger ratio, so the same lambda
        would make small tempo changes costlier.
    swing_check, swing_ratio : bool, float
        Swing / shuffle phase check (:func:`_swing_shift`).
    swing_local : bool
        When the whole-song swing check does not fire, also check stretches of the song
        (:func:`_swing_shift_local`): the beats of a stretch of at least
        ``swing_window`` beats that sits on the swung note move to the beat.
    swing_window, swing_local_ratio, swing_local_quiet : int, float, float
        The local check's window (beats), and its ``ratio`` and ``quiet`` thresholds
        (see :func:`_swing_shift`), applied to means over the window.
    downbeats : bool
        Also estimate the meter and downbeats.
    """

    kind = "beat tracker"

    min_bpm: float = 55.0
    max_bpm: float = 215.0
    prior_bpm: float = 120.0
    prior_octaves: float = 0.5
    tempo_band: float = 1.4
    transition_lambda: float = 100.0
    observation_lambda: int = 16
    activation_scale: float = 1.0
    low_weight: float = 1.5
    fps: float = 50.0
    tempo_harmonics: int = 1
    coarse_pass: bool = True
    level_contrast: float = 0.1
    tempo_spread: float = 0.0
    silence_db: float = 50.0
    coarse_lambda: float | None = None
    swing_check: bool = True
    swing_ratio: float = 0.5
    swing_local: bool = True
    swing_window: int = 16
    swing_local_ratio: float = 0.3
    swing_local_quiet: float = 0.6
    downbeats: bool = True

    def __post_init__(self) -> None:
        self.number("fps", 10.0, 400.0)
        self.number("min_bpm", 10.0)
        self.number("max_bpm", self.min_bpm, 15.0 * self.fps, lo_open=True)
        self.number("prior_bpm", 0.0, lo_open=True)
        self.number("prior_octaves", 0.0, lo_open=True)
        self.number("tempo_band", 1.0)
        self.number("transition_lambda", 0.0)
        self.number("observation_lambda", 2, integer=True)
        self.number("activation_scale", 0.0, lo_open=True)
        self.number("low_weight", 0.0)
        self.number("tempo_harmonics", 1, integer=True)
        self.number("level_contrast", 0.0)
        self.number("tempo_spread", 0.0)
        self.number("silence_db", 0.0, lo_open=True)
        self.number("coarse_lambda", 0.0, optional=True)
        self.number("swing_ratio", 0.0, lo_open=True)
        self.number("swing_window", 4, integer=True)
        self.number("swing_local_ratio", 0.0, lo_open=True)
        self.number("swing_local_quiet", 0.0, lo_open=True)
        for name in ("coarse_pass", "swing_check", "swing_local", "downbeats"):
            self.check(name, _is_bool(getattr(self, name)), "true or false")


def _activation(env: np.ndarray, scale: float) -> np.ndarray:
    """The onset envelope scaled by its 99th percentile into (0.01, 0.99)."""
    ref = np.percentile(env, 99)
    act = env / (ref / scale) if ref > 0 else env
    return np.clip(act, 0.0, 1.0) * 0.98 + 0.01


def _pulse_bpm(env: np.ndarray, act: np.ndarray, fps: float, p: TrackerParams) -> float:
    """The global tempo: the coarse pass's pulse at its best metrical level (0 if none).

    The coarse pass decodes the whole tempo range on a max-pooled 25 fps grid; of the
    half, same and double tempo of its pulse, the one with the best prior-weighted
    salience wins, a level's score scaled down when its beats are not clearly stronger
    than the points between them.
    """
    q = max(1, int(round(fps / 25.0)))
    n = (len(act) // q) * q
    ca = act[:n].reshape(-1, q).max(axis=1)
    cf, _ = viterbi_beats(ca, fps / q, min_bpm=p.min_bpm, max_bpm=p.max_bpm,
                          transition_lambda=(p.transition_lambda / q if p.coarse_lambda
                                             is None else p.coarse_lambda),
                          observation_lambda=p.observation_lambda, correct=False)
    if len(cf) < 3:
        return 0.0
    th = 60.0 * fps / q / float(np.median(np.diff(cf)))
    cands = [c for c in (th / 2, th, th * 2) if p.min_bpm <= c <= p.max_bpm] or [th]
    bpm_grid, sal = tempo_strengths(env, fps, min_bpm=p.min_bpm / 1.2,
                                    max_bpm=p.max_bpm * 1.2, prior_bpm=p.prior_bpm,
                                    prior_octaves=p.prior_octaves,
                                    harmonics=p.tempo_harmonics)
    score = [float(np.interp(-c, -bpm_grid, sal)) for c in cands]
    if p.level_contrast > 0:
        lc = dict(zip((th / 2, th, th * 2), _level_contrast(env, cf * q, fps), strict=True))
        score = [sc * float(np.clip(lc[c] / p.level_contrast, 0.0, 1.0))
                 for sc, c in zip(score, cands, strict=True)]
    return cands[int(np.argmax(score))]


def track_beats(samples: np.ndarray, sr: int, features: OnsetFeatures,
                params: TrackerParams) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Beat times of a song from its onset features.

    Parameters
    ----------
    samples : ndarray
        Mono audio, full scale ±1 (for the silence span).
    sr : int
        Sample rate (Hz).
    features : OnsetFeatures
        The song's onset analysis (:func:`~dancegraph.audio.onset.onset_features`).
    params : TrackerParams
        The tracker's parameters.

    Returns
    -------
    times : ndarray
        Beat times (s), increasing (empty, with a ``UserWarning``, when there are no
        onsets).
    tempo_curve : ndarray
        Local tempo (bpm) at each beat.
    strength : ndarray
        Onset envelope at each beat, scaled by the envelope's maximum.
    """
    env, fps = features.envelope, features.fps
    z = np.zeros(0)
    if env.size < 4 or not np.any(env > 0):
        warnings.warn("no onsets found: no beats", UserWarning, stacklevel=3)
        return z, z.copy(), z.copy()
    act = _activation(env, params.activation_scale)
    bpm0 = _pulse_bpm(env, act, fps, params) if params.coarse_pass else 0.0
    if bpm0 <= 0:
        bpm0 = estimate_tempo(env, fps, min_bpm=params.min_bpm, max_bpm=params.max_bpm,
                              prior_bpm=params.prior_bpm, prior_octaves=params.prior_octaves,
                              harmonics=params.tempo_harmonics)
    if bpm0 <= 0:
        bpm0 = params.prior_bpm
    lo = max(params.min_bpm, bpm0 / params.tempo_band)
    hi = min(params.max_bpm, bpm0 * params.tempo_band)
    if hi <= lo:
        lo, hi = params.min_bpm, params.max_bpm
    logprior = None
    if params.tempo_spread:
        spread = params.tempo_spread

        def logprior(b: np.ndarray) -> np.ndarray:
            return -0.5 * (np.log2(b / bpm0) / spread) ** 2
    frames, ints = viterbi_beats(act, fps, min_bpm=lo, max_bpm=hi,
                                 transition_lambda=params.transition_lambda,
                                 observation_lambda=params.observation_lambda,
                                 tempo_logprior=logprior)
    if params.swing_check and len(frames) >= 8:
        shifted, ints2 = _swing_shift(env, frames, ints, fps, ratio=params.swing_ratio)
        if params.swing_local and np.array_equal(shifted, frames):
            shifted, ints2 = _swing_shift_local(env, frames, ints, window=params.swing_window,
                                                ratio=params.swing_local_ratio,
                                                quiet=params.swing_local_quiet)
        frames, ints = shifted, ints2
    t_on, t_off = _active_span(samples, sr, params.silence_db)
    keep = (frames / fps >= t_on - 0.05) & (frames / fps <= t_off + 0.05)
    frames, ints = frames[keep], ints[keep]
    if len(frames) == 0:
        return z, z.copy(), z.copy()
    times = frames / fps
    curve = 60.0 * fps / ints.astype(float)
    emax = float(env.max())
    strength = env[frames] / emax if emax > 0 else np.zeros(len(frames))
    return times.astype(float), curve, strength.astype(float)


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
        return _phase_window(e, f, a, b)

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


def _phase_window(e: np.ndarray, f: np.ndarray, a: float, b: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Per beat interval ``f[i]..f[i+1]`` of envelope ``e``, the maximum within phases
    [a, b] of the interval and the frame where it is."""
    n = len(e)
    gaps = np.diff(f).astype(float)
    lo = np.clip(f[:-1] + np.round(a * gaps).astype(int), 0, n - 1)
    hi = np.clip(f[:-1] + np.round(b * gaps).astype(int), lo, n - 1)
    width = int((hi - lo).max()) + 1
    idx = np.minimum(lo[:, None] + np.arange(width)[None, :], hi[:, None])
    vals = e[idx]
    k = vals.argmax(axis=1)
    return vals[np.arange(len(lo)), k], idx[np.arange(len(lo)), k]


def _swing_windows(env: np.ndarray, frames: np.ndarray
                   ) -> tuple[dict[tuple[float, float], np.ndarray], np.ndarray]:
    """Per beat interval, the envelope maximum within the phase windows of
    :func:`_swing_shift`, and the frame of the maximum in the swung window."""
    e = np.asarray(env, dtype=np.float64)
    f = np.asarray(frames, dtype=int)

    def window(a: float, b: float) -> tuple[np.ndarray, np.ndarray]:
        return _phase_window(e, f, a, b)

    out = {w: window(*w)[0] for w in ((-0.04, 0.04), (0.19, 0.27), (0.46, 0.54), (0.6, 0.73))}
    out[(0.29, 0.43)], at = window(0.29, 0.43)
    return out, at


def _swing_shift_local(env: np.ndarray, frames: np.ndarray, ints: np.ndarray, *,
                       window: int = 16, ratio: float = 0.3, quiet: float = 0.6
                       ) -> tuple[np.ndarray, np.ndarray]:
    """The swing check of :func:`_swing_shift` on stretches of the song.

    A song may change its accents: in a shuffle whose later part plays the swung note
    louder than the beat, the tracker slides onto the swung note there while the
    whole-song check (which averages over both parts) does not fire. Here the five
    window means of :func:`_swing_shift` are moving means over ``window`` beat
    intervals; an interval counts as on the swung note when the swung window holds at
    least ``ratio`` of the beat window and the other three stay below ``quiet`` times
    the swung window (looser than the whole-song thresholds: the accent of the swung
    note may dominate, only the long-short gap pattern is asked for). Every run of at
    least ``window`` such intervals moves its beats to the envelope maximum in their
    swung window (a moved beat that lands on the next beat's frame is merged with it).
    Returns ``(frames, intervals)``, unchanged when no run is found.
    """
    f = np.asarray(frames, dtype=int)
    ints = np.asarray(ints)
    gaps = np.diff(f)
    if len(gaps) < window or np.any(gaps < 6):
        return f, ints
    vals, sw_at = _swing_windows(env, f)

    def mean(v: np.ndarray) -> np.ndarray:
        return uniform_filter1d(v, window, mode="nearest")

    s0, sw = mean(vals[(-0.04, 0.04)]), mean(vals[(0.29, 0.43)])
    others = np.max([mean(vals[w]) for w in ((0.19, 0.27), (0.46, 0.54), (0.6, 0.73))],
                    axis=0)
    fire = (s0 > 0) & (sw >= ratio * s0) & (others < quiet * sw)
    out = f.copy()
    edges = np.flatnonzero(np.diff(np.concatenate([[0], fire.astype(int), [0]])))
    moved = False
    for a, b in zip(edges[0::2], edges[1::2], strict=True):
        if b - a >= window:
            out[a:b] = sw_at[a:b]
            moved = True
    if not moved:
        return f, ints
    out = np.maximum.accumulate(out)
    keep = np.concatenate([[True], np.diff(out) > 0])    # a moved beat may meet the next
    return out[keep], ints[keep]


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
