"""A monotone piecewise-linear map between original and edited (tempo-changed) time.

A :class:`TimeMap` is what a tempo edit does to the clock: it takes a time in the
original song to the time at which the same sound plays in the edited song, and back.
Beat times pass through it, so a dance follows the edited music.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["TimeMap"]

_MERGE = 1e-9  # breakpoints closer than a nanosecond are merged


@dataclass(frozen=True)
class TimeMap:
    """Monotone piecewise-linear map between original and edited time (seconds).

    Parameters
    ----------
    original : ndarray
        Breakpoints in the original song (seconds), strictly increasing, at least two.
    edited : ndarray
        The edited time of each breakpoint (seconds), strictly increasing.

    Notes
    -----
    Between breakpoints the map is linear; the local playback rate of piece ``i`` is
    ``(original[i+1] - original[i]) / (edited[i+1] - edited[i])`` (1.25 = 25 % faster).
    Outside ``[original[0], original[-1]]`` the first/last piece is extended, so beat
    times slightly past the end still map sensibly.

    Examples
    --------
    >>> m = TimeMap.constant(2.0, 10.0)     # the whole 10 s song twice as fast
    >>> float(m.to_edited(4.0)), float(m.to_original(2.0))
    (2.0, 4.0)
    """

    original: np.ndarray
    edited: np.ndarray

    def __post_init__(self) -> None:
        o = np.asarray(self.original, dtype=np.float64).reshape(-1)
        e = np.asarray(self.edited, dtype=np.float64).reshape(-1)
        if o.shape != e.shape or o.size < 2:
            raise InputError("a time map needs two equally long breakpoint arrays (>= 2 points)")
        if not (np.all(np.isfinite(o)) and np.all(np.isfinite(e))):
            raise InputError("time map breakpoints must be finite")
        if np.any(np.diff(o) <= 0) or np.any(np.diff(e) <= 0):
            raise InputError("time map breakpoints must be strictly increasing")
        o.flags.writeable = False
        e.flags.writeable = False
        object.__setattr__(self, "original", o)
        object.__setattr__(self, "edited", e)

    # -- constructors ---------------------------------------------------------------
    @classmethod
    def identity(cls, duration: float) -> TimeMap:
        """The map of an unedited song of ``duration`` seconds."""
        d = max(float(duration), 1e-9)
        return cls(np.array([0.0, d]), np.array([0.0, d]))

    @classmethod
    def constant(cls, rate: float, duration: float) -> TimeMap:
        """The map of a whole song of ``duration`` s played ``rate`` times as fast.

        Parameters
        ----------
        rate : float
            Tempo factor (> 0; 1.25 plays 25 % faster).
        duration : float
            Length of the original song, seconds.

        Examples
        --------
        >>> float(TimeMap.constant(1.25, 10.0).to_edited(5.0))
        4.0
        """
        d = max(float(duration), 1e-9)
        return cls(np.array([0.0, d]), np.array([0.0, d / float(rate)]))

    @classmethod
    def from_segments(cls, duration: float,
                      segments: Sequence[tuple[float, float, float]]) -> TimeMap:
        """The map of a song whose ``(start, end, rate)`` segments change tempo.

        Segments are in original seconds, sorted and non-overlapping; the rest of the
        song keeps rate 1. Breakpoints less than a nanosecond apart are merged.

        Parameters
        ----------
        duration : float
            Length of the original song, seconds.
        segments : sequence of (float, float, float)
            ``(start, end, rate)``: original seconds and the tempo factor (> 0).

        Raises
        ------
        InputError
            An empty or overlapping segment, or a rate <= 0.

        Examples
        --------
        >>> m = TimeMap.from_segments(10.0, [(2.0, 4.0, 2.0)])
        >>> m.edited.tolist()
        [0.0, 2.0, 3.0, 9.0]
        """
        d = max(float(duration), 1e-9)
        pts: list[tuple[float, float]] = [(0.0, 1.0)]  # (breakpoint, rate of the piece after)
        for start, end, rate in segments:
            if not (end > start + _MERGE and start >= pts[-1][0] - _MERGE and rate > 0):
                raise InputError(f"time map segment {start:g}-{end:g} (rate {rate:g}) is "
                                 "empty, overlaps the previous one or has a rate <= 0")
            if start > pts[-1][0] + _MERGE:
                pts.append((float(start), float(rate)))
            else:
                pts[-1] = (pts[-1][0], float(rate))
            pts.append((float(end), 1.0))
        if pts[-1][0] >= d - _MERGE:
            pts.pop()
        orig = [p for p, _ in pts] + [d]
        edit = [0.0]
        for i in range(len(pts)):
            edit.append(edit[-1] + (orig[i + 1] - orig[i]) / pts[i][1])
        return cls(np.array(orig), np.array(edit))

    # -- evaluation -------------------------------------------------------------------
    @staticmethod
    def _interp(t: np.ndarray | float, xp: np.ndarray, fp: np.ndarray) -> np.ndarray | float:
        x = np.asarray(t, dtype=np.float64)
        i = np.clip(np.searchsorted(xp, x, side="right") - 1, 0, xp.size - 2)
        slope = (fp[i + 1] - fp[i]) / (xp[i + 1] - xp[i])
        y = fp[i] + (x - xp[i]) * slope
        return float(y) if y.ndim == 0 else y

    def to_edited(self, t: np.ndarray | float) -> np.ndarray | float:
        """Edited time (s) of original time(s) ``t`` (scalar or array, vectorised)."""
        return self._interp(t, self.original, self.edited)

    def to_original(self, t: np.ndarray | float) -> np.ndarray | float:
        """Original time (s) of edited time(s) ``t`` (inverse of :meth:`to_edited`)."""
        return self._interp(t, self.edited, self.original)

    def rate_at(self, t: np.ndarray | float) -> np.ndarray | float:
        """Playback rate at original time(s) ``t`` (1.25 = 25 % faster)."""
        x = np.asarray(t, dtype=np.float64)
        i = np.clip(np.searchsorted(self.original, x, side="right") - 1, 0,
                    self.original.size - 2)
        r = np.diff(self.original)[i] / np.diff(self.edited)[i]
        return float(r) if r.ndim == 0 else r

    @property
    def duration_original(self) -> float:
        """Length of the original song covered by the map (s)."""
        return float(self.original[-1] - self.original[0])

    @property
    def duration_edited(self) -> float:
        """Length of the edited song (s)."""
        return float(self.edited[-1] - self.edited[0])

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, TimeMap):
            return NotImplemented
        return bool(np.array_equal(self.original, other.original)
                    and np.array_equal(self.edited, other.edited))

    def __hash__(self) -> int:
        return hash((self.original.tobytes(), self.edited.tobytes()))
