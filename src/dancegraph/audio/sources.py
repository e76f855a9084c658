"""Where a dance's beats come from: a beats file, a steady grid, or the tracker.

* :func:`song_beats` — the one choice the CLI, the web app and the pipeline make:
  ``--beats FILE`` (:func:`beats_from_file`), ``--bpm B`` (:func:`grid_beats`), or
  :func:`~dancegraph.audio.beats.detect_beats`.
* :func:`beats_from_times` — a :class:`~dancegraph.audio.beats.Beats` from given times
  (tempo curve and bpm from the intervals).
* :func:`strength_at` — the onset strength at given times.
* :func:`map_beats` — beats moved through a tempo edit's time map.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InputError
from ..limits import BPM_RANGE, in_range
from .beats import Beats, detect_beats, make_beats, read_beats_file
from .octave import parse_octave, shift_octave
from .onset import OnsetFeatures, onset_features
from .timemap import TimeMap

__all__ = ["song_beats", "beats_from_file", "grid_beats", "beats_from_times", "strength_at",
           "map_beats"]

Envelope = tuple[np.ndarray, float]


def beats_from_times(times: np.ndarray, downbeats: np.ndarray, strength: np.ndarray,
                     method: str) -> Beats:
    """A :class:`Beats` of given times; the tempo at a beat is 60 over the next interval.

    The last beat takes the last interval's tempo; one beat or none gives bpm 0.

    Examples
    --------
    >>> b = beats_from_times([1.0, 1.5, 2.0], [1.0], [1.0, 0.5, 0.5], "file")
    >>> b.bpm, b.tempo_curve.tolist()
    (120.0, [120.0, 120.0, 120.0])
    """
    times = np.asarray(times, dtype=np.float64)
    ibi = np.diff(times)
    curve = 60.0 / np.concatenate([ibi, ibi[-1:]]) if len(ibi) else np.zeros(len(times))
    return make_beats(times, curve, strength, method=method, downbeats=downbeats)


def map_beats(beats: Beats, timemap: TimeMap) -> Beats:
    """``beats`` (found on the original song) at their times in the edited song.

    Times and downbeats go through :meth:`~dancegraph.audio.timemap.TimeMap.to_edited`;
    the strength is kept, tempo curve and bpm follow the new intervals
    (:func:`beats_from_times`), ``method`` is kept.

    Examples
    --------
    >>> from dancegraph.audio.timemap import TimeMap
    >>> slow = TimeMap(np.array([0.0, 10.0]), np.array([0.0, 20.0]))   # half speed
    >>> b = beats_from_times([1.0, 1.5, 2.0], [1.0], [1, 1, 1], "file")
    >>> m = map_beats(b, slow)
    >>> m.times.tolist(), m.downbeats.tolist(), m.bpm
    ([2.0, 3.0, 4.0], [2.0], 60.0)
    """
    times = np.atleast_1d(np.asarray(timemap.to_edited(beats.times), dtype=np.float64))
    down = np.atleast_1d(np.asarray(timemap.to_edited(beats.downbeats), dtype=np.float64)) \
        if len(beats.downbeats) else np.zeros(0)
    out = beats_from_times(times, down, np.asarray(beats.strength), beats.method)
    return replace(out, meter=beats.meter, octave=beats.octave)


def strength_at(times: np.ndarray, envelope: Envelope) -> np.ndarray:
    """Onset strength at each time (the envelope's maximum within ±50 ms), scaled to [0, 1].

    Parameters
    ----------
    times : array-like
        Times (s).
    envelope : (ndarray, float)
        An onset envelope and its frame rate
        (:func:`~dancegraph.audio.onset.onset_envelope`).

    Returns
    -------
    ndarray
        One value per time; all zero when the envelope is.
    """
    env, efps = envelope
    env = np.asarray(env, dtype=np.float64)
    if not len(times) or not len(env):
        return np.zeros(len(times))
    w = max(1, int(round(0.05 * efps)))
    idx = np.clip(np.round(np.asarray(times) * efps).astype(int), 0, len(env) - 1)
    vals = np.array([env[max(0, i - w):i + w + 1].max() for i in idx])
    top = vals.max()
    return vals / top if top > 0 else vals


def beats_from_file(path: str | os.PathLike[str], envelope: Envelope, *,
                    end: float | None = None) -> Beats:
    """Beats read from a beats file (:func:`~dancegraph.audio.beats.read_beats_file`).

    A sibling file with the suffix ``.downbeats`` (``song.beats`` → ``song.downbeats``)
    supplies downbeats when present; strength comes from ``envelope``
    (:func:`strength_at`). ``method`` is ``"file"``. ``end``: the song's duration (s), no
    time may lie after it.
    """
    times = read_beats_file(path, end=end)
    p = Path(path)
    sib = p.with_suffix(".downbeats")
    down = read_beats_file(sib, end=end) if (sib != p and sib.is_file()) else np.zeros(0)
    return beats_from_times(times, down, strength_at(times, envelope), "file")


def grid_beats(bpm: float, duration: float, envelope: Envelope, *,
               audio_name: str = "the song") -> Beats:
    """A steady grid at ``bpm`` from the song's first onset to ``duration`` (s).

    The grid's phase is the one whose beats catch the most onset strength over the whole
    song (the envelope, capped at the typical strong peak, summed at the grid's frames,
    every frame of one period tried). The grid starts at its first beat no earlier than
    a quarter of a period before the first onset peak reaching half the typical strong
    peak (the 90th percentile of the peaks), so one loud transient (a final hit, a clap)
    neither moves the phase nor cuts the grid short, and a pickup before the first beat
    does not become one. Downbeats fall every four beats. ``method`` is ``"grid"``.

    Raises
    ------
    InputError
        ``bpm`` outside :data:`~dancegraph.limits.BPM_RANGE` (20–400), or an envelope
        without onsets.

    Examples
    --------
    >>> env = np.zeros(500); env[np.arange(35, 500, 25)] = 1.0; env[490] = 50.0
    >>> b = grid_beats(120, 10.0, (env, 50.0))
    >>> b.times[:3].tolist(), len(b.times)
    ([0.7, 1.2, 1.7], 19)
    """
    if not in_range(bpm, BPM_RANGE):
        raise InputError(f"--bpm must be between {BPM_RANGE[0]:g} and {BPM_RANGE[1]:g}, "
                         f"got {bpm}")
    env, efps = envelope
    env = np.asarray(env, dtype=np.float64)
    if not len(env) or env.max() <= 0:
        raise InputError(f"{audio_name}: no onsets to start a --bpm grid from (silent?)")
    peaks = np.flatnonzero((env[1:-1] >= env[:-2]) & (env[1:-1] >= env[2:])) + 1
    peaks = peaks[env[peaks] > 0]
    if len(peaks):
        typical = float(np.percentile(env[peaks], 90))
        first = float(peaks[env[peaks] >= 0.5 * typical][0] / efps)
    else:
        typical, first = float(env.max()), float(np.argmax(env) / efps)
    capped = np.minimum(env, typical)                 # a loud transient counts as one onset
    period = 60.0 / float(bpm)
    step = max(1, int(round(period * efps)))
    span = np.arange(0.0, len(env) / efps, period)
    phases = np.arange(step) / efps
    frames = np.round((phases[:, None] + span[None, :]) * efps).astype(np.int64)
    score = np.where(frames < len(env), capped[np.minimum(frames, len(env) - 1)], 0.0).sum(1)
    phase = float(phases[int(np.argmax(score))])
    t0 = phase + period * np.ceil((first - 0.25 * period - phase) / period)
    t0 = max(t0, phase)
    times = t0 + period * np.arange(int(np.floor((duration - t0) / period)) + 1)
    times = times[times <= duration]
    return beats_from_times(times, times[::4], strength_at(times, envelope), "grid")


def song_beats(samples: np.ndarray, sr: int, *, beats_file: str | os.PathLike | None = None,
               bpm: float | None = None, audio_name: str = "the song",
               envelope: Envelope | None = None,
               features: OnsetFeatures | None = None, tracker: str = "default",
               tracker_params: Mapping[str, Any] | None = None,
               tempo_octave: str | int | None = "auto", require: bool = True) -> Beats:
    """The beats of a song: from ``beats_file``, a steady ``bpm`` grid, or detection.

    Parameters
    ----------
    samples : ndarray
        The song, ``[N]`` or ``[N, C]``.
    sr : int
        Its sample rate (Hz).
    beats_file : path, optional
        Beat times, one per line (:func:`beats_from_file`).
    bpm : float, optional
        A steady grid at this tempo (:func:`grid_beats`).
    audio_name : str
        The song's name in messages.
    envelope : (ndarray, float), optional
        The onset envelope for the strength of file and grid beats (default: that of
        ``features``).
    features : OnsetFeatures, optional
        The song's onset analysis (:func:`~dancegraph.audio.onset.onset_features`),
        shared with the tracker; computed when not given.
    tracker : {"default", "paper"}
        The beat tracker (:func:`~dancegraph.audio.beats.detect_beats` ``method``).
    tracker_params : mapping, optional
        Its parameters (e.g. the paper tracker's ``order``, ``cutoff_hz``, ``zero_phase``).
    tempo_octave : {"auto", "tracked", "half", "double"} or int
        The dancing tempo octave (:mod:`dancegraph.audio.octave`). Detected beats: as
        :func:`~dancegraph.audio.beats.detect_beats` (``"auto"`` chooses, the others
        override; the paper tracker's beats are not re-chosen). Beats from a file or a
        grid are the user's and are not re-chosen either: ``"half"``, ``"double"`` or a
        shift moves them (:func:`~dancegraph.audio.octave.shift_octave`), ``"auto"`` and
        ``"tracked"`` keep them.
    require : bool
        Raise when detection finds fewer than two beats (else return them).

    Returns
    -------
    Beats
        Strength at each beat is the onset envelope's maximum within ±50 ms, scaled to
        [0, 1], when the beats do not come from the tracker.

    Raises
    ------
    InputError
        No beats (the message suggests ``--bpm``), a bad ``bpm``, or a beats file with a
        time after the end of the song.

    Examples
    --------
    >>> from dancegraph.audio.demo import demo_song
    >>> y, sr = demo_song()
    >>> song_beats(y, sr, bpm=100).method, round(song_beats(y, sr).bpm)
    ('grid', 125)
    """
    octave = parse_octave(tempo_octave)
    if features is None and (envelope is None or (beats_file is None and bpm is None)):
        features = onset_features(samples, sr)
    if envelope is None:
        envelope = features.onset  # type: ignore[union-attr]
    if beats_file is not None or bpm is not None:
        duration = len(samples) / float(sr)
        given = beats_from_file(beats_file, envelope, end=duration) \
            if beats_file is not None else \
            grid_beats(bpm, duration, envelope, audio_name=audio_name)
        shift = {"half": -1, "double": 1}.get(octave, 0) if isinstance(octave, str) \
            else octave
        return shift_octave(given, shift, envelope)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        beats = detect_beats(samples, sr, method=tracker, features=features,
                             tempo_octave=octave, **dict(tracker_params or {}))
    if require and len(beats.times) < 2:
        raise InputError(
            f"{audio_name}: no beats detected (silent, too short, or no steady pulse); "
            "give the tempo with --bpm B (or beat times with --beats FILE)", remedy="bpm")
    return beats
