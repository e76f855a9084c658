"""The dancing tempo octave: tracked beats, their half or their double.

A beat tracker may lock onto a metrical level twice or half as fast as the one a listener
(and a dancer) feels: 176 bpm for a country song felt at 88 is a common case. A beat
metric forgives this; a dance at twice the felt tempo does not. This module chooses the
level once, for every consumer (``beats``, ``structure``, ``dance``, the web app):

* :func:`choose_octave` — the rule below, on the tracked beats and the song's onsets;
* :func:`halve_times`, :func:`double_times` — the two moves (keep every other beat, the
  phase with the stronger onsets; insert midpoints);
* :func:`shift_octave` — a :class:`~dancegraph.audio.beats.Beats` moved by whole octaves
  (the user's ``--tempo-octave half|double`` and the web page's ÷2 / ×2 buttons);
* :func:`parse_octave` — ``"auto"``, ``"tracked"``, ``"half"``, ``"double"`` or an integer.

The rule
--------
Each candidate level ``L`` (the tracked beats, their half, their double) gets the score

    ``S(L) = -1/2 (log2(bpm_L / CENTRE_BPM) / SIGMA_OCTAVES)^2 + log E(L)``

a log-normal preference for tempi near :data:`CENTRE_BPM` (110 bpm, σ = 0.5 octave: the
region of preferred and dance tempi, 100–130 bpm), plus the log of the onset evidence
``E`` for the level:

* tracked: ``E = 1`` (the tracker's own level is supported by construction);
* double: the inserted midpoints must carry onsets: ``E = min(1, r / DOUBLE_RATIO)``,
  ``r`` the mean onset strength at the midpoints over that at the beats;
* half: the kept beats must be accented against the dropped ones:
  ``E = min(1, c / HALF_CONTRAST)``, ``c = 1 - weak / strong`` with ``strong`` and
  ``weak`` the mean accent (onset envelope plus low-band flux, each relative to its mean
  at the beats) of the two alternating phases; the stronger phase is kept.

The level with the largest score wins (ties keep the tracked level). With the
evidence saturated the prior alone decides, so the choice moves to the level nearer
110 bpm in log tempo; weak evidence (no onsets between the beats, no accent pattern)
keeps the tracker's level. Measured results per song are in BENCHMARKS.md
(``## tempo octave``).

References
----------
.. [1] D. Moelants, "Preferred tempo reconsidered", ICMPC 2002 (listeners' preferred
   tempo and the tempo distribution of music peak near 100–130 bpm).
.. [2] L. van Noorden, D. Moelants, "Resonance in the perception of musical pulse",
   JNMR 28(1), 1999.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.ndimage import maximum_filter1d

from ..errors import InputError
from .onset import LOW_SPLIT_HZ, OnsetFeatures

__all__ = ["CENTRE_BPM", "SIGMA_OCTAVES", "DOUBLE_RATIO", "HALF_CONTRAST", "OCTAVE_CHOICES",
           "OctaveChoice", "choose_octave", "halve_times", "double_times", "shift_octave",
           "shift_arrays", "parse_octave", "accent_curve"]

#: Centre (bpm) of the log-normal tempo preference.
CENTRE_BPM = 110.0
#: Its standard deviation, in octaves.
SIGMA_OCTAVES = 0.5
#: Midpoint-to-beat onset ratio at which a doubled level is fully supported.
DOUBLE_RATIO = 0.5
#: Strong/weak phase contrast at which a halved level is fully supported.
HALF_CONTRAST = 0.3
#: The named values of ``tempo_octave``.
OCTAVE_CHOICES = ("auto", "tracked", "half", "double")
_EPS = 1e-6
#: Candidate tempi outside this range (bpm) are not considered.
_BPM_LIMITS = (30.0, 300.0)


@dataclass(frozen=True)
class OctaveChoice:
    """The outcome of :func:`choose_octave`.

    Attributes
    ----------
    shift : int
        Octaves moved from the tracked beats: -1 half, 0 tracked, +1 double.
    scores : dict
        ``S(L)`` per candidate (``-1``, ``0``, ``1``; absent when out of range).
    evidence : dict
        ``E(L)`` per candidate.
    bpm : dict
        The candidate tempi.
    """

    shift: int
    scores: dict[int, float]
    evidence: dict[int, float]
    bpm: dict[int, float]


def parse_octave(value: object) -> str | int:
    """Check a ``tempo_octave`` value: a name of :data:`OCTAVE_CHOICES` or an integer.

    An integer is a shift in octaves from the automatic choice (-1 half, +1 double).

    Examples
    --------
    >>> parse_octave("half"), parse_octave(None), parse_octave(-2)
    ('half', 'auto', -2)
    >>> parse_octave("x")
    Traceback (most recent call last):
        ...
    dancegraph.errors.InputError: unknown tempo octave 'x' (auto, tracked, half, double or -3..3)
    """
    if value is None:
        return "auto"
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        if abs(int(value)) > 3:
            raise InputError(f"unknown tempo octave {int(value)} (auto, tracked, half, "
                             "double or -3..3)")
        return int(value)
    if isinstance(value, str) and value in OCTAVE_CHOICES:
        return value
    raise InputError(f"unknown tempo octave {value!r} (" + ", ".join(OCTAVE_CHOICES)
                     + " or -3..3)")


def _peaks(curve: np.ndarray, fps: float) -> np.ndarray:
    """The curve's maximum within ±40 ms of every frame."""
    w = max(1, int(round(0.04 * fps)))
    return maximum_filter1d(np.asarray(curve, dtype=np.float64), size=2 * w + 1,
                            mode="nearest")


def _at(curve: np.ndarray, frames: np.ndarray) -> np.ndarray:
    return curve[np.clip(np.round(frames).astype(int), 0, len(curve) - 1)]


def accent_curve(envelope: np.ndarray, fps: float, low: np.ndarray | None = None,
                 beat_times: np.ndarray | None = None) -> np.ndarray:
    """The accent of :func:`choose_octave`: onset envelope (+ low-band flux), peak-held.

    Each curve is held at its ±40 ms maximum and divided by its mean at ``beat_times``
    (when given and positive), so the envelope and the low band weigh alike.
    """
    env = _peaks(envelope, fps)
    parts = [env] + ([_peaks(low, fps)] if low is not None else [])
    out = np.zeros_like(env)
    for c in parts:
        ref = float(_at(c, np.asarray(beat_times) * fps).mean()) \
            if beat_times is not None and len(beat_times) else float(c.mean())
        if ref > 0:
            out += c / ref
    return out


def halve_times(times: np.ndarray, accent: np.ndarray, fps: float,
                keep: np.ndarray | None = None) -> tuple[np.ndarray, int, float]:
    """Every other beat: the phase (0 or 1) whose beats carry more accent.

    Parameters
    ----------
    times : ndarray
        Beat times (s).
    accent : ndarray
        A per-frame accent curve (:func:`accent_curve`).
    fps : float
        Its frame rate.
    keep : ndarray, optional
        Times that must survive (downbeats): the phase holding more of them wins.

    Returns
    -------
    times : ndarray
        The kept beats.
    phase : int
        0 or 1.
    contrast : float
        ``1 - weak / strong`` of the two phases' mean accents (0 with no accent).

    Examples
    --------
    >>> acc = np.zeros(500); acc[[50, 150, 250, 350]] = 1.0; acc[[100, 200, 300, 400]] = .2
    >>> t, phase, c = halve_times(np.arange(1.0, 9.0), acc, 50.0)
    >>> t.tolist(), phase, round(c, 2)
    ([1.0, 3.0, 5.0, 7.0], 0, 0.8)
    """
    t = np.asarray(times, dtype=np.float64)
    if len(t) < 2:
        return t.copy(), 0, 0.0
    a = _at(accent, t * fps)
    m = [float(a[0::2].mean()), float(a[1::2].mean())]
    strong, weak = max(m), min(m)
    contrast = float(1.0 - weak / strong) if strong > 0 else 0.0
    phase = int(np.argmax(m))
    if keep is not None and len(keep):
        k = np.asarray(keep, dtype=np.float64)
        hits = [int(np.sum(np.min(np.abs(t[p::2][:, None] - k[None, :]), axis=0) < 1e-3))
                for p in (0, 1)]
        if hits[0] != hits[1]:
            phase = int(np.argmax(hits))
    return t[phase::2].copy(), phase, contrast


def double_times(times: np.ndarray) -> np.ndarray:
    """The beats with their midpoints inserted (the doubled sequence ends on the last
    beat: no beat is guessed beyond it).

    Examples
    --------
    >>> double_times(np.array([1.0, 2.0, 4.0])).tolist()
    [1.0, 1.5, 2.0, 3.0, 4.0]
    """
    t = np.asarray(times, dtype=np.float64)
    if len(t) < 2:
        return t.copy()
    out = np.empty(2 * len(t) - 1)
    out[0::2] = t
    out[1::2] = 0.5 * (t[:-1] + t[1:])
    return out


def _prior(bpm: float) -> float:
    return -0.5 * (np.log2(bpm / CENTRE_BPM) / SIGMA_OCTAVES) ** 2


def choose_octave(times: np.ndarray, features: OnsetFeatures) -> OctaveChoice:
    """Choose the dancing level among the tracked beats, their half and their double.

    Parameters
    ----------
    times : ndarray
        The tracked beat times (s).
    features : OnsetFeatures
        The song's onset analysis (:func:`~dancegraph.audio.onset.onset_features`).

    Returns
    -------
    OctaveChoice
        ``shift`` -1, 0 or +1 and the scores of the module docstring's rule.

    Examples
    --------
    A click track whose loud clicks come every other beat at 176 bpm (soft ones between)
    is felt, and danced, at 88:

    >>> from dancegraph.audio.onset import onset_features
    >>> sr = 22050; period = 60 / 176
    >>> y = np.zeros(int(sr * 12), dtype=np.float32)
    >>> for i in range(int(12 / period) - 1):
    ...     y[int(i * period * sr)] = 1.0 if i % 2 == 0 else 0.25
    >>> f = onset_features(y, sr)
    >>> choose_octave(np.arange(int(12 / period) - 1) * period, f).shift
    -1
    """
    t = np.asarray(times, dtype=np.float64)
    if len(t) < 4:
        return OctaveChoice(0, {0: 0.0}, {0: 1.0}, {0: 0.0})
    fps = float(features.fps)
    bpm = float(60.0 / np.median(np.diff(t)))
    low = features.flux[:, features.centres < LOW_SPLIT_HZ].sum(axis=1) \
        if np.any(features.centres < LOW_SPLIT_HZ) else None
    acc = accent_curve(features.envelope, fps, low, t)
    env = _peaks(features.envelope, fps)
    on = float(_at(env, t * fps).mean())
    mids = 0.5 * (t[:-1] + t[1:])
    ratio = float(_at(env, mids * fps).mean() / on) if on > 0 else 0.0
    _, _, contrast = halve_times(t, acc, fps)
    evidence = {0: 1.0, 1: min(1.0, ratio / DOUBLE_RATIO),
                -1: min(1.0, contrast / HALF_CONTRAST)}
    cand = {k: bpm * 2.0 ** k for k in (-1, 0, 1)}
    scores = {k: _prior(b) + float(np.log(max(evidence[k], _EPS)))
              for k, b in cand.items() if _BPM_LIMITS[0] <= b <= _BPM_LIMITS[1] or k == 0}
    best = max(scores, key=lambda k: (scores[k], k == 0))
    return OctaveChoice(int(best), scores, {k: evidence[k] for k in scores},
                        {k: cand[k] for k in scores})


def shift_arrays(times: np.ndarray, curve: np.ndarray, strength: np.ndarray, shift: int,
                 envelope: tuple[np.ndarray, float], *, low: np.ndarray | None = None,
                 keep: np.ndarray | None = None
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Beat arrays moved by ``shift`` octaves (negative: halve, positive: double).

    Halving keeps the phase with more accent (or the one holding ``keep``); doubling
    inserts midpoints, whose tempo is interpolated and whose strength is the envelope's
    ±40 ms maximum scaled like the beats' (by the envelope's maximum).

    Returns
    -------
    times, tempo_curve, strength : ndarray
    """
    t = np.asarray(times, dtype=np.float64)
    c = np.asarray(curve, dtype=np.float64)
    s = np.asarray(strength, dtype=np.float64)
    env, fps = envelope
    env = np.asarray(env, dtype=np.float64)
    for _ in range(abs(int(shift))):
        if len(t) < 2:
            break
        if shift < 0:
            acc = accent_curve(env, fps, low, t)
            new, phase, _ = halve_times(t, acc, fps, keep)
            c = c[phase::2] / 2.0
            s = s[phase::2]
            t = new
        else:
            new = double_times(t)
            mid_c = 0.5 * (c[:-1] + c[1:]) * 2.0
            c2 = np.empty(len(new))
            c2[0::2] = c * 2.0
            c2[1::2] = mid_c
            peak = _peaks(env, fps)
            top = float(env.max()) if len(env) else 0.0
            s2 = np.empty(len(new))
            s2[0::2] = s
            s2[1::2] = _at(peak, new[1::2] * fps) / top if top > 0 else 0.0
            t, c, s = new, c2, s2
    return t, c, s


def shift_octave(beats, shift: int, envelope: tuple[np.ndarray, float]):
    """A :class:`~dancegraph.audio.beats.Beats` moved by ``shift`` octaves.

    Downbeats that are still beats are kept (halving keeps the phase holding them);
    ``meter`` is kept when halving or doubling leaves the downbeats a subset of the
    beats, else the downbeats are dropped (``meter`` 0). ``octave`` adds ``shift``.

    Examples
    --------
    >>> from dancegraph.audio.beats import make_beats
    >>> b = make_beats(np.arange(8) * 0.5, [120.0] * 8, [1.0] * 8, method="file",
    ...                downbeats=np.array([0.0, 2.0]), meter=4)
    >>> h = shift_octave(b, -1, (np.ones(400), 50.0))
    >>> h.bpm, h.downbeats.tolist(), h.octave
    (60.0, [0.0, 2.0], -1)
    """
    if shift == 0 or len(beats.times) < 2:
        return beats
    keep = np.asarray(beats.downbeats) if len(beats.downbeats) else None
    t, c, s = shift_arrays(beats.times, beats.tempo_curve, beats.strength, shift, envelope,
                           keep=keep)
    down = np.asarray(beats.downbeats, dtype=np.float64)
    if len(down):
        d = np.abs(down[:, None] - t[None, :]).min(axis=1) if len(t) else np.ones(len(down))
        down = down[d < 1e-3]
    meter = beats.meter if len(down) else 0
    return _rebuild(beats, t, c, s, down, meter, beats.octave + int(shift))


def _rebuild(beats, t, c, s, down, meter, octave):
    bpm = float(60.0 / np.median(np.diff(t))) if len(t) > 1 else float(c[0]) if len(t) else 0.0
    return replace(beats, times=t, tempo_curve=c, strength=s, downbeats=down, meter=int(meter),
                   bpm=bpm, octave=int(octave))
