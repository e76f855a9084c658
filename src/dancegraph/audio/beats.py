"""Beats: the result type, ``detect_beats`` (the one entry point), beat files.

* :class:`Beats` — beat times, tempo, downbeats and strength of one song;
  :func:`make_beats` builds one from arrays (the trackers return arrays).
* :func:`detect_beats` — checks the audio and the parameters, then runs a tracker:
  ``"default"`` (:func:`~dancegraph.audio.tracker.track_beats` on the
  :class:`~dancegraph.audio.onset.OnsetFeatures`, then
  :func:`~dancegraph.audio.downbeats.estimate_downbeats`) or ``"paper"``
  (:func:`~dancegraph.audio.paper.paper_beats`, the published low-pass volume peaks).
* :class:`PaperParams` — the paper tracker's parameters, validated
  (:class:`~dancegraph.audio.tracker.TrackerParams` is the default tracker's).
* :func:`read_beats_file`, :func:`write_beats_file` — one time (s) per line.

Scores on the shared annotated set are in BENCHMARKS.md (``## beats``).
"""

from __future__ import annotations

import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._params import Params
from .._util import atomic_write_text
from ..errors import InputError
from .downbeats import estimate_downbeats
from .octave import choose_octave, parse_octave, shift_arrays, shift_octave
from .onset import LOW_SPLIT_HZ, OnsetFeatures, chromagram, onset_envelope, onset_features
from .paper import paper_beats
from .tracker import SILENCE_RMS, TrackerParams, track_beats

__all__ = ["Beats", "detect_beats", "make_beats", "read_beats_file", "write_beats_file",
           "PaperParams", "TrackerParams", "OnsetFeatures", "onset_features",
           "onset_envelope", "estimate_downbeats", "SILENCE_RMS", "METHODS"]

#: The beat tracking methods of :func:`detect_beats`.
METHODS = ("default", "paper")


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
        ``"default"`` or ``"paper"`` (``"file"`` or ``"grid"`` for the beat sources of
        :mod:`dancegraph.audio.sources`).
    meter : int
        Beats per bar used for the downbeats (0 when unknown).
    octave : int
        Octaves the beats were moved from the tracker's own level by the tempo octave
        choice (:mod:`dancegraph.audio.octave`) and the user's override: -1 halved,
        +1 doubled, 0 as tracked (or not from a tracker).

    Instances compare by identity (the fields are arrays).
    """

    times: np.ndarray
    bpm: float
    tempo_curve: np.ndarray
    downbeats: np.ndarray
    strength: np.ndarray
    method: str
    meter: int = 0
    octave: int = 0

    def __len__(self) -> int:
        return len(self.times)


def make_beats(times: np.ndarray, tempo_curve: np.ndarray, strength: np.ndarray, *,
               method: str, downbeats: np.ndarray | None = None, meter: int = 0,
               octave: int = 0) -> Beats:
    """A :class:`Beats` from arrays; ``bpm`` is 60 over the median inter-beat interval.

    With one beat ``bpm`` is its ``tempo_curve`` value, with none 0.

    Examples
    --------
    >>> b = make_beats([0.5, 1.0, 1.5], [120.0] * 3, [1.0] * 3, method="grid")
    >>> round(b.bpm, 6), len(b), b.downbeats.size
    (120.0, 3, 0)
    """
    t = np.asarray(times, dtype=np.float64)
    curve = np.asarray(tempo_curve, dtype=np.float64)
    if len(t) > 1:
        bpm = float(60.0 / np.median(np.diff(t)))
    else:
        bpm = float(curve[0]) if len(t) else 0.0
    down = np.zeros(0) if downbeats is None else np.asarray(downbeats, dtype=np.float64)
    return Beats(times=t, bpm=bpm, tempo_curve=curve, downbeats=down,
                 strength=np.asarray(strength, dtype=np.float64), method=method,
                 meter=int(meter), octave=int(octave))


@dataclass(frozen=True)
class PaperParams(Params):
    """Parameters of :func:`~dancegraph.audio.paper.paper_beats`, validated.

    The defaults are those of ``paper_beats`` (a test holds them equal); see it for
    their meaning.
    """

    kind = "paper tracker"

    cutoff_hz: float = 150.0
    order: int = 4
    frame_size: int = 1024
    overlap: int = 128
    analysis_sr: int = 22050
    volume_step_db: float = 0.5
    time_step: float = 0.01
    threshold_db: float = 2.0
    shift_db: float = 1.0
    period_fraction: float = 0.4
    min_bpm: float = 60.0
    max_bpm: float = 200.0
    zero_phase: bool = True

    def __post_init__(self) -> None:
        self.number("analysis_sr", 1000, integer=True)
        self.number("cutoff_hz", 0.0, self.analysis_sr / 2, lo_open=True, hi_open=True)
        self.number("order", 1, 16, integer=True)
        self.number("frame_size", 2, integer=True)
        self.number("overlap", 0, self.frame_size - 1, integer=True)
        self.number("volume_step_db", 0.0)
        self.number("time_step", 0.0)
        self.number("threshold_db")
        self.number("shift_db", 0.0)
        self.number("period_fraction", 0.0, lo_open=True)
        self.number("min_bpm", 0.0, lo_open=True)
        self.number("max_bpm", self.min_bpm, lo_open=True)
        self.check("zero_phase", isinstance(self.zero_phase, (bool, np.bool_)),
                   "true or false")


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


def _tracker_params(method: str, params: object, kwargs: dict[str, object]
                    ) -> TrackerParams | PaperParams:
    cls = PaperParams if method == "paper" else TrackerParams
    return cls.from_kwargs(params, **kwargs)  # type: ignore[arg-type]


def _check_features(features: OnsetFeatures, y: np.ndarray, sr: int,
                    p: TrackerParams) -> None:
    if not isinstance(features, OnsetFeatures):
        raise InputError(f"features must be OnsetFeatures, got {type(features).__name__}")
    got = {"n_samples": features.n_samples, "sr": features.sr,
           "fps": features.requested_fps, "low_weight": features.low_weight}
    want = {"n_samples": len(y), "sr": int(sr), "fps": p.fps, "low_weight": p.low_weight}
    for k, v in got.items():
        if v != want[k]:
            raise InputError(f"onset features were computed with {k}={v:g}, "
                             f"the tracker needs {k}={want[k]:g}")


def detect_beats(samples: np.ndarray, sr: int, *, method: str = "default",
                 features: OnsetFeatures | None = None,
                 params: TrackerParams | PaperParams | None = None,
                 tempo_octave: str | int | None = "auto", **kwargs: object) -> Beats:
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
        (:func:`dancegraph.audio.paper.paper_beats`).
    features : OnsetFeatures, optional
        The song's onset analysis (:func:`~dancegraph.audio.onset.onset_features` of
        the same ``samples`` and ``sr``), so it is not computed again; default tracker
        only.
    params : TrackerParams or PaperParams, optional
        The tracker's parameters as an object (default: its defaults).
    tempo_octave : {"auto", "tracked", "half", "double"} or int
        The dancing tempo octave (:mod:`dancegraph.audio.octave`): ``"auto"`` chooses
        among the tracked beats, their half and their double
        (:func:`~dancegraph.audio.octave.choose_octave`; default tracker only, the paper
        tracker keeps its beats); ``"tracked"`` keeps the tracker's level; ``"half"``,
        ``"double"`` or an integer shift (octaves, -1 half) move the automatic choice,
        the user's override. The downbeats are estimated on the final beats.
    **kwargs
        Parameters of the chosen method, overriding ``params``: the fields of
        :class:`~dancegraph.audio.tracker.TrackerParams` (``"default"``) or
        :class:`PaperParams` (``"paper"``).

    Returns
    -------
    Beats
        Zero beats (and a ``UserWarning``) for silent audio (a constant DC offset
        counts as silence) or audio too short to hold two beats.

    Raises
    ------
    InputError
        NaN/inf samples, a bad shape or rate, an unknown method, an unknown parameter
        (named, with the nearest valid one) or a bad value, features of other audio.

    Examples
    --------
    >>> sr = 22050
    >>> y = np.zeros(sr * 8, dtype=np.float32)
    >>> y[(np.arange(16) * 0.5 * sr).astype(int)] = 1.0        # clicks at 120 bpm
    >>> b = detect_beats(y, sr)
    >>> round(b.bpm)
    120

    The demo song, with its onset analysis computed once and passed in:

    >>> from dancegraph.audio.demo import demo_song
    >>> song, sr = demo_song()
    >>> f = onset_features(song, sr)
    >>> b = detect_beats(song, sr, features=f)
    >>> b.meter, b.times[:3].round(2).tolist()
    (4, [0.5, 1.1, 1.7])

    Parameters are checked by name and value:

    >>> detect_beats(y, sr, min_bmp=60)
    Traceback (most recent call last):
        ...
    dancegraph.errors.InputError: unknown beat tracker parameter 'min_bmp' (did you mean 'min_bpm'?)
    """
    y = _check_samples(samples, sr)
    octave = parse_octave(tempo_octave)
    if method not in METHODS:
        raise InputError(f"unknown beat tracking method {method!r} (use 'default' or 'paper')")
    p = _tracker_params(method, params, kwargs)
    if features is not None and isinstance(p, TrackerParams):
        _check_features(features, y, sr, p)
    if y.size == 0 or float(np.sqrt(np.mean(y.astype(np.float64) ** 2))) < SILENCE_RMS:
        warnings.warn("audio is silent (RMS below -70 dBFS): no beats", UserWarning,
                      stacklevel=2)
        return make_beats([], [], [], method=method)
    dur = y.size / float(sr)
    if dur < 1.0:
        warnings.warn(f"audio is {dur:.2f} s long: too short to hold two beats (need 1 s)",
                      UserWarning, stacklevel=2)
        return make_beats([], [], [], method=method)
    if float(np.std(y.astype(np.float64))) < SILENCE_RMS:
        # a constant (a DC offset) holds no beats however loud it is
        warnings.warn(f"audio is silent: a constant {float(np.mean(y)):+.3f} (a DC offset, "
                      "no sound): no beats", UserWarning, stacklevel=2)
        return make_beats([], [], [], method=method)
    if isinstance(p, PaperParams):
        times, curve, strength = paper_beats(y, int(sr), **p.as_dict())
        beats = make_beats(times, curve, strength, method="paper")
        user = {"half": -1, "double": 1}.get(octave, octave) if octave not in (
            "auto", "tracked") else 0
        return shift_octave(beats, int(user), onset_envelope(y, int(sr))) if user else beats
    if features is None:
        features = onset_features(y, int(sr), fps=p.fps, low_weight=p.low_weight)
    times, curve, strength = track_beats(y, int(sr), features, p)
    shift = 0 if octave == "tracked" else choose_octave(times, features).shift
    shift += {"half": -1, "double": 1}.get(octave, 0) if isinstance(octave, str) else octave
    if shift:
        low = features.flux[:, features.centres < LOW_SPLIT_HZ].sum(axis=1)
        times, curve, strength = shift_arrays(times, curve, strength, shift,
                                              features.onset, low=low)
    meter, down = 0, np.zeros(0)
    if p.downbeats and len(times) >= 4:
        meter, down = estimate_downbeats(features.spec, features.flux, features.centres,
                                         features.fps, times,
                                         chroma=features.chroma or chromagram(y, int(sr)))
    return make_beats(times, curve, strength, method="default", downbeats=down, meter=meter,
                      octave=shift)


END_TOLERANCE = 1e-3
"""Seconds a beat file's time may lie after the song's end (rounding)."""


def read_beats_file(path: str | os.PathLike[str], *, end: float | None = None) -> np.ndarray:
    """Read beat times: one time in seconds per line (extra columns ignored).

    Blank lines and lines starting with ``#`` are skipped.

    Parameters
    ----------
    path : path-like
        A text file.
    end : float, optional
        The song's duration (s): a time after it (by more than 1 ms) is an error.

    Returns
    -------
    ndarray of float
        The times, in file order.

    Raises
    ------
    InputError
        Missing file, or a line whose first field is not a finite number, is negative,
        or does not come after the previous time, or comes after ``end`` (with its line
        number).

    Examples
    --------
    >>> _ = write_beats_file("song.beats", [0.52, 1.04, 1.56])
    >>> read_beats_file("song.beats")
    array([0.52, 1.04, 1.56])
    """
    p = Path(path)
    if not p.is_file():
        raise InputError("no such beats file", path=p)
    try:
        text = p.read_text(encoding="utf-8-sig")      # a BOM (Notepad) is fine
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
        if v < 0:
            raise InputError(f"time is negative: {tok!r}", path=p, line=i)
        if out and v <= out[-1]:
            raise InputError(f"times must increase: {tok!r} after {out[-1]:g}", path=p,
                             line=i)
        if end is not None and v > end + END_TOLERANCE:
            raise InputError(f"time {tok} s is after the end of the song ({end:.3f} s): "
                             "the beats of another song?", path=p, line=i)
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

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputExistsError
        ``path`` exists and ``force`` is false.

    Examples
    --------
    >>> write_beats_file("song.beats", [0.5, 1.0]).read_text().split()
    ['0.500000', '1.000000']
    """
    text = "".join(f"{float(t):.6f}\n" for t in np.asarray(times, dtype=float).ravel())
    return atomic_write_text(path, text, force=force)
