"""Legs and foot contacts of world joint positions.

* :class:`Leg` and :func:`find_legs` -- the hip, knee, ankle and ball-of-foot joints;
* :func:`foot_contacts` -- which foot points touch the floor on each frame;
* :func:`foot_windows` -> :class:`FootWindows` -- the same test of a frame's neighbours
  inside its own floor window (what foot locking's lock window uses);
* :func:`contact_runs` -- the runs of a contact mask;
* :func:`horizontal_speed` -- the floor-plane speed the contacts are judged by.

A foot point (ankle or ball of the foot) is *in contact* on a frame when it is
near the floor and slow:

* **near the floor**: its height is at most ``height_tol`` (default 0.05 m) above
  the *local floor* of that point type, the lowest height reached by the same
  point of either foot within ``floor_window`` seconds (default ±1 s) of the frame;
  a local floor, rather than one global height, tolerates clips whose floors differ
  by a few centimetres after the graph's alignment;
* **slow**: its horizontal speed is at most ``speed_tol`` (default 0.5 m/s,
  central differences at the motion's fps);
* runs shorter than ``min_frames`` (default 3 frames) are dropped.

Foot locking (:mod:`dancegraph.synth.footlock`) and the foot-skating metric
(:mod:`dancegraph.metrics.motion`) both use these contacts. A contact depends on the frames
within the floor window and ``min_frames - 1`` more (the short-run filter; the speed's
central difference looks one frame, which lies inside): :func:`contact_reach`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.ndimage import minimum_filter1d

from .joints import find_joints
from .skeleton import Skeleton

__all__ = [
    "Leg",
    "find_legs",
    "horizontal_speed",
    "foot_contacts",
    "foot_windows",
    "FootWindows",
    "floor_radius",
    "contact_reach",
    "contact_runs",
    "HEIGHT_TOL",
    "SPEED_TOL",
]

HEIGHT_TOL = 0.05
"""Metres above the local floor within which a foot point can be in contact."""
SPEED_TOL = 0.5
"""Horizontal speed in m/s below which a foot point near the floor is in contact."""


@dataclass(frozen=True)
class Leg:
    """Joint indices of one leg: hip, knee, ankle and (optionally, -1) ball of the foot."""

    hip: int
    knee: int
    ankle: int
    toe: int = -1


def find_legs(skeleton: Skeleton) -> list[Leg]:
    """The legs of ``skeleton`` from :func:`dancegraph.motion.joints.find_joints`.

    Parameters
    ----------
    skeleton : Skeleton

    Returns
    -------
    list of Leg
        Left, then right; a side whose hip, knee or ankle cannot be found is left
        out (so the list may be empty).
    """
    roles = find_joints(skeleton)
    legs = []
    for side in ("left", "right"):
        try:
            legs.append(Leg(roles[f"{side}_hip"], roles[f"{side}_knee"], roles[f"{side}_ankle"],
                            roles.get(f"{side}_toe", -1)))
        except KeyError:
            continue
    return legs


def horizontal_speed(points: np.ndarray, fps: float) -> np.ndarray:
    """Floor-plane (x, z) speed in m/s of points ``[F, ..., 3]``, by central differences.

    Parameters
    ----------
    points : ndarray, shape (F, ..., 3)
        World positions in metres, Y up.
    fps : float
        Frames per second.

    Returns
    -------
    ndarray, shape (F, ...)
        Zeros for fewer than two frames.

    Examples
    --------
    >>> p = np.zeros((3, 1, 3)); p[:, 0] = [[0, 5, 0], [0.3, 0, 0.4], [0.6, 9, 0.8]]
    >>> horizontal_speed(p, 2.0)[:, 0].round(6).tolist()
    [1.0, 1.0, 1.0]
    """
    p = np.asarray(points, dtype=np.float64)
    if len(p) < 2:
        return np.zeros(p.shape[:-1])
    v = np.gradient(p[..., [0, 2]], axis=0) * fps
    return np.linalg.norm(v, axis=-1)


def floor_radius(fps: float, window: float = 1.0) -> int:
    """Frames each side of a frame that its local floor (``±window`` seconds) covers.

    Examples
    --------
    >>> floor_radius(30.0), floor_radius(30.0, 0.5), floor_radius(24.0)
    (30, 15, 24)
    """
    return max(1, int(round(2 * window * fps)) + 1) // 2


def contact_reach(fps: float, *, floor_window: float = 1.0, min_frames: int = 3) -> int:
    """Frames around a frame that its contact (:func:`foot_contacts`) depends on: the floor
    window and the short-run filter's ``min_frames - 1`` (the speed's central difference,
    one frame, lies inside).

    Examples
    --------
    >>> contact_reach(30.0)
    32
    """
    return floor_radius(fps, floor_window) + max(0, min_frames - 1)


def _local_floor(heights: np.ndarray, fps: float, window: float) -> np.ndarray:
    """Lowest of ``heights[F, K]`` over all K and within ±window seconds, per frame."""
    low = heights.min(axis=1)
    size = max(1, int(round(2 * window * fps)) + 1)
    return minimum_filter1d(low, size=size, mode="nearest")


@dataclass(frozen=True)
class FootWindows:
    """The contact test of every foot point, each frame judging its neighbours inside its
    own floor window (:func:`foot_windows`).

    Attributes
    ----------
    heights, speeds : ndarray, shape (F, L, 2)
        Height (m) and horizontal speed (m/s) of each leg's ankle (``[..., 0]``) and ball
        of the foot (``[..., 1]``; ``inf`` height where a leg has no toe joint).
    floors : ndarray, shape (F, 2)
        Each frame's local floor of the ankles and of the balls (0 where no leg has that
        point).
    height_tol, speed_tol : float
    size : int
        Frames of a floor window (``[t - size // 2, t + size - 1 - size // 2]``).
    """

    heights: np.ndarray
    speeds: np.ndarray
    floors: np.ndarray
    height_tol: float
    speed_tol: float
    size: int
    #: Memo of the overlaps' floors and of :meth:`judged` (one lock asks per leg).
    _floors: dict = field(default_factory=dict, compare=False, repr=False)

    @property
    def radius(self) -> int:
        """Frames each side that a frame's floor window covers (:func:`floor_radius`)."""
        return self.size // 2

    def overlap_floors(self, k: int) -> np.ndarray:
        """``out[t]``: the lowest ankle and ball heights over the frames both frame ``t``'s
        and frame ``t + k``'s floor windows cover, shape (F, 2) (``floors`` for 0)."""
        if k == 0:
            return self.floors
        if k not in self._floors:
            a = self.size // 2
            n = max(1, self.size - abs(k))
            start = k - a if k > 0 else -a          # the overlap's first frame, from t
            f = len(self.heights)
            if "low" not in self._floors:
                low = self.heights.min(axis=1) if self.heights.shape[1] else np.zeros((f, 2))
                self._floors["low"] = np.where(np.isfinite(low), low, 0.0)
            low = self._floors["low"]
            # out[t] = min(low[t + start : t + start + n]), ends as the floor's ("nearest").
            pad = np.pad(low, ((n, n), (0, 0)), mode="edge")
            run = minimum_filter1d(pad, size=n, axis=0, mode="nearest")
            at = np.clip(n + np.arange(f) + start + n // 2, 0, len(pad) - 1)
            self._floors[k] = run[at]
        return self._floors[k]

    def judged(self, k: int) -> np.ndarray:
        """``out[t]``: frame ``t + k``'s foot points are near the floor and slow, the floor
        being the lowest height over the frames both frames' windows cover (what frame
        ``t`` sees of ``t + k``'s own floor window); false where ``t + k`` lies beyond the
        motion.

        Returns
        -------
        ndarray of bool, shape (F, L, 2)
            ``judged(0)`` is :func:`foot_contacts` before the short-run filter.
        """
        key = ("judged", k)
        if key in self._floors:
            return self._floors[key]
        f = len(self.heights)
        out = np.zeros(self.heights.shape, dtype=bool)
        if abs(k) < f:
            t = slice(max(0, -k), f - max(0, k))       # frames t with t + k inside
            s = slice(max(0, k), f - max(0, -k))
            floor = self.overlap_floors(k)
            near = (self.heights[s] - floor[t][:, None, :]) <= self.height_tol
            out[t] = near & (self.speeds[s] <= self.speed_tol)
        out.flags.writeable = False
        self._floors[key] = out
        return out

    def contacts(self, min_frames: int = 3) -> np.ndarray:
        """:func:`foot_contacts`: each frame against its own floor, runs shorter than
        ``min_frames`` dropped."""
        raw = self.judged(0)
        f = len(raw)
        return _drop_short(raw.reshape(f, -1), min_frames).reshape(raw.shape)

    def sliced(self, lo: int, hi: int) -> FootWindows:
        """The frames ``lo:hi`` (each keeps its own floor, as found on the whole motion;
        the overlaps' floors are those of the whole motion wherever both windows lie
        inside the slice)."""
        return FootWindows(self.heights[lo:hi], self.speeds[lo:hi], self.floors[lo:hi],
                           self.height_tol, self.speed_tol, self.size)


def foot_windows(positions: np.ndarray, fps: float, legs: list[Leg], *,
                 height_tol: float = HEIGHT_TOL, speed_tol: float = SPEED_TOL,
                 floor_window: float = 1.0) -> FootWindows:
    """The foot points' heights, speeds and local floors behind :func:`foot_contacts`.

    Parameters
    ----------
    positions : ndarray, shape (F, J, 3)
    fps : float
    legs : list of Leg
    height_tol, speed_tol, floor_window
        As for :func:`foot_contacts`.

    Returns
    -------
    FootWindows

    Examples
    --------
    >>> pos = np.zeros((10, 4, 3)); pos[6:, 2:, 1] = 0.3   # a still foot, lifted at frame 6
    >>> w = foot_windows(pos, 30.0, [Leg(0, 1, 2, 3)])
    >>> bool(np.array_equal(w.contacts(), foot_contacts(pos, 30.0, [Leg(0, 1, 2, 3)])))
    True
    >>> w.judged(-6)[6:9, 0, 0].tolist()      # frames 0..2 seen from frames 6..8: down
    [True, True, True]
    """
    f = positions.shape[0]
    n = len(legs)
    heights = np.full((f, n, 2), np.inf)
    speeds = np.zeros((f, n, 2))
    floors = np.zeros((f, 2))
    for k, attr in enumerate(("ankle", "toe")):
        idx = [getattr(leg, attr) for leg in legs]
        have = [i for i in idx if i >= 0]
        if not have or f == 0:
            continue
        h = positions[:, have, 1]
        cols = [c for c, i in enumerate(idx) if i >= 0]
        floors[:, k] = _local_floor(h, fps, floor_window)
        heights[:, cols, k] = h
        speeds[:, cols, k] = horizontal_speed(positions[:, have], fps)
    return FootWindows(heights, speeds, floors, float(height_tol), float(speed_tol),
                       max(1, int(round(2 * floor_window * fps)) + 1))


def _drop_short(mask: np.ndarray, min_frames: int) -> np.ndarray:
    out = mask.copy()
    for col in range(mask.shape[1]):
        for s, e in contact_runs(mask[:, col]):
            if e - s < min_frames:
                out[s:e, col] = False
    return out


def contact_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Half-open ``(start, stop)`` frame ranges where the boolean ``mask`` is true.

    Examples
    --------
    >>> contact_runs(np.array([0, 1, 1, 0, 1], bool))
    [(1, 3), (4, 5)]
    """
    m = np.concatenate([[False], np.asarray(mask, dtype=bool), [False]])
    d = np.diff(m.astype(np.int8))
    starts = np.flatnonzero(d == 1)
    stops = np.flatnonzero(d == -1)
    return [(int(a), int(b)) for a, b in zip(starts, stops, strict=True)]


def foot_contacts(positions: np.ndarray, fps: float, legs: list[Leg], *,
                  height_tol: float = HEIGHT_TOL, speed_tol: float = SPEED_TOL,
                  floor_window: float = 1.0, min_frames: int = 3) -> np.ndarray:
    """Foot contacts per frame and foot point.

    Parameters
    ----------
    positions : ndarray, shape (F, J, 3)
        World joint positions in metres (Y up), e.g. from ``forward_kinematics``.
    fps : float
        Frames per second.
    legs : list of Leg
    height_tol, speed_tol, floor_window, min_frames
        Thresholds, see the module docstring (metres, m/s, seconds, frames).

    Returns
    -------
    ndarray of bool, shape (F, len(legs), 2)
        ``[..., 0]`` the ankle, ``[..., 1]`` the ball of the foot (all false when a
        leg has no toe joint) is in contact.

    Examples
    --------
    >>> pos = np.zeros((10, 4, 3)); pos[6:, 2:, 1] = 0.3   # a still foot, lifted at frame 6
    >>> foot_contacts(pos, 30.0, [Leg(0, 1, 2, 3)])[:, 0, 0].tolist()
    [True, True, True, True, True, True, False, False, False, False]
    """
    windows = foot_windows(positions, fps, legs, height_tol=height_tol, speed_tol=speed_tol,
                           floor_window=floor_window)
    return windows.contacts(min_frames)
