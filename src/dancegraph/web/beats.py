"""The page's "Beats" control: where a dance's beats come from, as one request object.

:class:`BeatsChoice` is what the dance panel sends (and the analysis endpoint takes as
query parameters): the preset (``default`` or ``paper``), the beat source (detected by
either tracker, a steady bpm grid, or an uploaded beats file), the paper tracker's
options, foot locking and the tempo octave (the ×2 / ÷2 buttons). The same object gives
the beats the waveform shows (:meth:`BeatsChoice.beats`, through
:func:`dancegraph.audio.sources.song_beats`, the function
:func:`~dancegraph.pipeline.run_dance` uses) and the keyword arguments of the dance
(:meth:`BeatsChoice.dance_kwargs`), so the markers are the beats the dance will follow.

:class:`BeatsFiles` keeps the beats files the page uploaded (server-named files, LRU).
"""

from __future__ import annotations

import secrets
import threading
from collections import OrderedDict
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..audio.beats import Beats, read_beats_file
from ..audio.onset import onset_features
from ..audio.sources import song_beats
from ..errors import InputError
from ..limits import BPM_RANGE, describe, in_range
from ..synth.params import PRESETS, preset
from .handler import HTTPError

__all__ = ["BeatsChoice", "BeatsFiles", "BEATS_FIELDS", "SOURCES"]

#: Where the beats come from.
SOURCES = ("detected", "grid", "file")
#: The keys of a beats choice (dance request fields, analysis query parameters).
BEATS_FIELDS = ("preset", "source", "tracker", "order", "cutoff_hz", "zero_phase", "bpm",
                "beats_file", "octave", "foot_lock")
TRACKERS = ("default", "paper")


def _flag(value: Any, name: str) -> bool | None:
    if value is None or value == "":
        return None
    if isinstance(value, bool):
        return value
    if isinstance(value, str) and value.lower() in ("true", "1", "on", "yes"):
        return True
    if isinstance(value, str) and value.lower() in ("false", "0", "off", "no"):
        return False
    raise HTTPError(400, f"field {name!r} must be true or false, got {value!r}")


def _num(value: Any, name: str) -> float | None:
    if value is None or value == "":
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise HTTPError(400, f"field {name!r} must be a number")
    try:
        out = float(value)
    except ValueError:
        raise HTTPError(400, f"field {name!r} must be a number, got {value!r}") from None
    if not np.isfinite(out):
        raise HTTPError(400, f"field {name!r}: {value} is not a finite number")
    return out


@dataclass(frozen=True)
class BeatsChoice:
    """The beats of a dance as the page chose them.

    Attributes
    ----------
    preset : str
        ``"default"`` or ``"paper"`` (:data:`dancegraph.synth.params.PRESETS`).
    source : str
        ``"detected"``, ``"grid"`` (a steady ``bpm`` grid) or ``"file"``.
    tracker : str or None
        ``"default"`` or ``"paper"`` for detected beats (None: the preset's).
    order, cutoff_hz, zero_phase
        The paper tracker's options (None: the preset's / the tracker's default).
    bpm : float or None
        The grid's tempo (source ``grid``).
    beats_file : str or None
        Id of an uploaded beats file (source ``file``).
    octave : int
        Octaves from the automatic tempo choice: -1 (÷2), 0, +1 (×2).
    foot_lock : bool or None
        None: the preset's.
    """

    preset: str = "default"
    source: str = "detected"
    tracker: str | None = None
    order: int | None = None
    cutoff_hz: float | None = None
    zero_phase: bool | None = None
    bpm: float | None = None
    beats_file: str | None = None
    octave: int = 0
    foot_lock: bool | None = None

    @classmethod
    def parse(cls, obj: Mapping[str, Any]) -> BeatsChoice:
        """Check a request's beats fields (HTTP 400 naming the bad one)."""
        name = obj.get("preset") or "default"
        if not isinstance(name, str) or name not in PRESETS:
            raise HTTPError(400, f"field 'preset': unknown preset {name!r} (use "
                                 f"{' or '.join(PRESETS)})")
        source = obj.get("source") or "detected"
        if source not in SOURCES:
            raise HTTPError(400, f"field 'source' must be one of {', '.join(SOURCES)}")
        tracker = obj.get("tracker") or None
        if tracker is not None and tracker not in TRACKERS:
            raise HTTPError(400, f"field 'tracker' must be 'default' or 'paper', "
                                 f"got {tracker!r}")
        order = _num(obj.get("order"), "order")
        if order is not None and (not order.is_integer() or not 1 <= order <= 8):
            raise HTTPError(400, "field 'order' must be a whole number from 1 to 8")
        cutoff = _num(obj.get("cutoff_hz"), "cutoff_hz")
        if cutoff is not None and not 10 <= cutoff <= 2000:
            raise HTTPError(400, "field 'cutoff_hz' must be in 10-2000 Hz")
        zero_phase = _flag(obj.get("zero_phase"), "zero_phase")
        bpm = _num(obj.get("bpm"), "bpm")
        if source == "grid":
            if bpm is None or not in_range(bpm, BPM_RANGE):
                raise HTTPError(400, f"field 'bpm': give the tempo, {describe(BPM_RANGE)} bpm")
        elif bpm is not None:
            raise HTTPError(400, "field 'bpm' goes with source 'grid'")
        beats_file = obj.get("beats_file") or None
        if source == "file":
            if not isinstance(beats_file, str) or not beats_file.startswith("bt-"):
                raise HTTPError(400, "field 'beats_file': upload a beats file first")
        elif beats_file is not None:
            raise HTTPError(400, "field 'beats_file' goes with source 'file'")
        octave = _num(obj.get("octave"), "octave") or 0.0
        if not octave.is_integer() or not -2 <= octave <= 2:
            raise HTTPError(400, "field 'octave' must be -2, -1, 0, 1 or 2")
        choice = cls(preset=name, source=source, tracker=tracker,
                     order=None if order is None else int(order), cutoff_hz=cutoff,
                     zero_phase=zero_phase, bpm=bpm, beats_file=beats_file,
                     octave=int(octave), foot_lock=_flag(obj.get("foot_lock"), "foot_lock"))
        if choice.tracker_params() and choice.resolved_tracker() != "paper":
            raise HTTPError(400, "the filter order, cutoff and zero-phase choice are options "
                                 "of the paper tracker (choose tracker 'paper')")
        return choice

    def resolved_tracker(self) -> str:
        """The tracker used for detected beats (the preset's when not chosen)."""
        return self.tracker or preset(self.preset).tracker

    def tracker_params(self) -> dict[str, Any]:
        """The paper tracker's options that were set."""
        out: dict[str, Any] = {}
        if self.order is not None:
            out["order"] = self.order
        if self.cutoff_hz is not None:
            out["cutoff_hz"] = self.cutoff_hz
        if self.zero_phase is not None:
            out["zero_phase"] = self.zero_phase
        return out

    def _tracker_args(self) -> tuple[str, dict[str, Any]]:
        """Tracker and its parameters exactly as :func:`run_dance` resolves them."""
        conf = preset(self.preset)
        tracker = self.resolved_tracker()
        params = self.tracker_params()
        if not params:
            params = dict(conf.tracker_params) if tracker == conf.tracker else {}
        return tracker, params

    def key(self) -> tuple:
        """What the beats depend on (foot locking does not change them)."""
        tracker, params = self._tracker_args()
        if self.source == "detected":
            return ("detected", tracker, tuple(sorted(params.items())), self.octave)
        if self.source == "grid":
            return ("grid", self.bpm, self.octave)
        return ("file", self.beats_file, self.octave)

    def beats(self, samples: np.ndarray, sr: int, files: BeatsFiles, name: str) -> Beats:
        """The beats the dance will follow (detection may find fewer than two)."""
        tracker, params = self._tracker_args()
        return song_beats(samples, sr, bpm=self.bpm if self.source == "grid" else None,
                          beats_file=files.path(self.beats_file) if self.source == "file"
                          else None, audio_name=name, features=onset_features(samples, sr),
                          tracker=tracker, tracker_params=params, tempo_octave=self.octave,
                          require=False)

    def dance_kwargs(self, files: BeatsFiles) -> dict[str, Any]:
        """Keyword arguments of :func:`~dancegraph.pipeline.run_dance` for this choice."""
        kw: dict[str, Any] = {}
        if self.preset != "default":
            kw["preset"] = self.preset
        if self.source == "detected":
            if self.tracker is not None:
                kw["tracker"] = self.tracker
            if self.tracker_params():
                kw["tracker_params"] = self.tracker_params()
        elif self.source == "grid":
            kw["bpm"] = self.bpm
        else:
            kw["beats_file"] = files.path(self.beats_file)
        if self.octave:
            kw["tempo_octave"] = self.octave
        if self.foot_lock is not None:
            kw["foot_lock"] = self.foot_lock
        return kw

    def lock_feet(self) -> bool:
        """Whether the dance locks its feet."""
        return preset(self.preset).foot_lock if self.foot_lock is None else self.foot_lock


class BeatsFiles:
    """Beats files uploaded by the page: ``bt-<hex>.beats`` under ``root`` (LRU, ``limit``).

    Parameters
    ----------
    root : Path
    limit : int
        Files kept at most (the least recently used go first).
    """

    def __init__(self, root: Path, limit: int = 100) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.limit = int(limit)
        self._files: OrderedDict[str, tuple[Path, str, list[float]]] = OrderedDict()
        self._lock = threading.Lock()

    def add(self, raw: bytes, name: str) -> dict[str, Any]:
        """Store and check an upload; ``{"id", "name", "times"}``.

        Raises
        ------
        InputError
            (remedy ``beats_file``) naming the file by ``name`` and the bad line.
        """
        fid = "bt-" + secrets.token_hex(8)
        path = self.root / f"{fid}.beats"
        path.write_bytes(raw)
        try:
            times = read_beats_file(path)
            if len(times) < 2 or np.any(np.diff(times) <= 0):
                raise InputError("needs at least two increasing beat times (seconds, "
                                 "one per line)")
        except InputError as exc:
            path.unlink(missing_ok=True)
            where = f"{name}:{exc.line}: " if exc.line else f"{name}: "
            raise InputError(where + exc.reason, remedy="beats_file") from None
        info = {"id": fid, "name": name, "times": np.round(times, 4).tolist()}
        with self._lock:
            self._files[fid] = (path, name, info["times"])
            while len(self._files) > self.limit:
                _, (old, _n, _t) = self._files.popitem(last=False)
                old.unlink(missing_ok=True)
        return info

    def name(self, fid: str | None) -> str:
        """The name the page gave upload ``fid`` (its file name; ``fid`` when unknown)."""
        with self._lock:
            item = self._files.get(fid or "")
        return item[1] if item is not None else str(fid)

    def path(self, fid: str | None) -> Path:
        """The file of upload ``fid`` (HTTP 404 when unknown or expired)."""
        with self._lock:
            item = self._files.get(fid or "")
            if item is None:
                raise HTTPError(404, f"no such beats file: {fid} (upload it again)")
            self._files.move_to_end(fid)
            return item[0]
