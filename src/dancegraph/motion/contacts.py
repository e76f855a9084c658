"""Legs and foot contacts of world joint positions.

* :class:`Leg` and :func:`find_legs` -- the hip, knee, ankle and ball-of-foot joints;
* :func:`foot_contacts` -- which foot points touch the floor on each frame;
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
(:mod:`dancegraph.metrics.motion`) both use these contacts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import minimum_filter1d

from .joints import find_joints
from .skeleton import Skeleton

__all__ = [
    "Leg",
    "find_legs",
    "horizontal_speed",
    "foot_contacts",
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


def _local_floor(heights: np.ndarray, fps: float, window: float) -> np.ndarray:
    """Lowest of ``heights[F, K]`` over all K and within ±window seconds, per frame."""
    low = heights.min(axis=1)
    size = max(1, int(round(2 * window * fps)) + 1)
    return minimum_filter1d(low, size=size, mode="nearest")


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
    f = positions.shape[0]
    out = np.zeros((f, len(legs), 2), dtype=bool)
    if f == 0 or not legs:
        return out
    for k, attr in enumerate(("ankle", "toe")):
        idx = [getattr(leg, attr) for leg in legs]
        have = [i for i in idx if i >= 0]
        if not have:
            continue
        h = positions[:, have, 1]
        floor = _local_floor(h, fps, floor_window)
        sp = horizontal_speed(positions[:, have], fps)
        near = (h - floor[:, None]) <= height_tol
        slow = sp <= speed_tol
        cols = [c for c, i in enumerate(idx) if i >= 0]
        out[:, cols, k] = near & slow
    flat = out.reshape(f, -1)
    return _drop_short(flat, min_frames).reshape(out.shape)
