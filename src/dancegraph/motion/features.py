"""Kinematic features of world joint positions: speed, jerk and kinematic beats.

The one implementation of each feature the graph, the search and the metrics use:

* :func:`joint_speed` -- the speed of every joint, ``[F, J]`` m/s;
* :func:`mean_joint_speed` -- its mean over (a subset of) the joints, ``[F]``;
* :func:`body_speed` -- the mean joint speed, Gaussian-smoothed;
* :func:`local_minima` -- the speed-minima rule (a two-frame plateau counts once);
* :func:`kinematic_beats` -- times of the minima of the smoothed mean joint speed;
* :func:`joint_jerk` -- the norm of each joint's third time derivative, m/s³.

Two finite-difference conventions are in use and both are kept, named by ``scheme``:
the motion graph measures speed by ``"central"`` differences (``np.gradient``), the
beat-alignment metrics by ``"forward"`` differences as FACT/AIST++ and Bailando do
(frame 0 repeats frame 1's value). Jerk is the forward third difference in either
case; its ``"iterated"`` (``np.diff(n=3)``, scaled before the norm) and ``"stencil"``
(``p3 - 3 p2 + 3 p1 - p0``, scaled after) forms agree up to rounding and are both
kept so that recorded graphs and reports keep their bytes. Foot contacts and legs are
in :mod:`dancegraph.motion.contacts`.
"""

from __future__ import annotations

from typing import Literal

import numpy as np
from scipy.ndimage import gaussian_filter1d

__all__ = [
    "SpeedScheme",
    "JerkScheme",
    "joint_speed",
    "mean_joint_speed",
    "body_speed",
    "local_minima",
    "kinematic_beats",
    "joint_jerk",
]

SpeedScheme = Literal["central", "forward"]
JerkScheme = Literal["iterated", "stencil"]


def _check(name: str, value: str, allowed: tuple[str, ...]) -> None:
    if value not in allowed:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, allowed))}, got {value!r}")


def _select(positions: np.ndarray, joints: np.ndarray | None) -> np.ndarray:
    p = np.asarray(positions, dtype=np.float64)
    return p if joints is None else p[:, joints]


def joint_speed(positions: np.ndarray, fps: float, *, scheme: SpeedScheme) -> np.ndarray:
    """Speed of every joint, ``[F, J]`` in m/s.

    Parameters
    ----------
    positions : ndarray, shape (F, J, 3)
        World joint positions in metres.
    fps : float
        Frames per second.
    scheme : {"central", "forward"}
        ``"central"``: central differences, one-sided at the ends (``np.gradient``);
        ``"forward"``: ``|p[i] - p[i-1]|`` on frame ``i``, frame 0 repeating frame 1.

    Returns
    -------
    ndarray, shape (F, J)
        Zeros for fewer than two frames.

    Examples
    --------
    >>> p = np.zeros((4, 1, 3)); p[:, 0, 0] = [0, 1, 3, 6]
    >>> joint_speed(p, 10.0, scheme="central")[:, 0].tolist()
    [10.0, 15.0, 25.0, 30.0]
    >>> joint_speed(p, 10.0, scheme="forward")[:, 0].tolist()
    [10.0, 10.0, 20.0, 30.0]
    """
    _check("scheme", scheme, ("central", "forward"))
    p = np.asarray(positions, dtype=np.float64)
    if len(p) < 2:
        return np.zeros(p.shape[:2])
    if scheme == "central":
        return np.linalg.norm(np.gradient(p, axis=0) * float(fps), axis=-1)
    v = np.linalg.norm(np.diff(p, axis=0), axis=-1) * float(fps)
    return np.concatenate([v[:1], v])


def mean_joint_speed(positions: np.ndarray, fps: float, *, scheme: SpeedScheme,
                     joints: np.ndarray | None = None) -> np.ndarray:
    """Mean joint speed per frame, ``[F]`` in m/s: the joints' speeds averaged.

    Parameters
    ----------
    positions : ndarray, shape (F, J, 3)
        World joint positions in metres.
    fps : float
        Frames per second.
    scheme : {"central", "forward"}
        The finite differences, see :func:`joint_speed`.
    joints : ndarray of bool or int, optional
        The joints to average (default all).

    Returns
    -------
    ndarray, shape (F,)
        Zeros for fewer than two frames or no joints.

    Examples
    --------
    >>> p = np.zeros((3, 2, 3)); p[:, 1, 1] = [0.0, 0.1, 0.2]
    >>> mean_joint_speed(p, 30.0, scheme="forward").round(6).tolist()
    [1.5, 1.5, 1.5]
    >>> mean_joint_speed(p, 30.0, scheme="central", joints=np.array([1])).round(6).tolist()
    [3.0, 3.0, 3.0]
    """
    _check("scheme", scheme, ("central", "forward"))
    p = _select(positions, joints)
    if p.ndim != 3 or p.shape[1] == 0 or len(p) < 2:
        return np.zeros(len(p))
    if scheme == "central":
        return joint_speed(p, fps, scheme="central").mean(axis=1)
    # Averaged before scaling by fps (the published BAS code's order of operations).
    v = np.linalg.norm(np.diff(p, axis=0), axis=-1).mean(axis=1) * fps
    return np.concatenate([v[:1], v])


def body_speed(positions: np.ndarray, fps: float, *, scheme: SpeedScheme,
               smooth_seconds: float, joints: np.ndarray | None = None) -> np.ndarray:
    """Whole-body speed ``[F]`` (m/s): the mean joint speed, Gaussian-smoothed.

    Parameters
    ----------
    positions : ndarray, shape (F, J, 3)
        World joint positions in metres.
    fps : float
        Frames per second.
    scheme : {"central", "forward"}
        The finite differences, see :func:`joint_speed`.
    smooth_seconds : float
        Standard deviation of the Gaussian smoothing in seconds (0: none); edges
        repeat the nearest value.
    joints : ndarray of bool or int, optional
        The joints to average (default all).

    Returns
    -------
    ndarray, shape (F,)

    Examples
    --------
    >>> p = np.zeros((5, 1, 3)); p[:, 0, 0] = [0, 0, 1, 1, 1]
    >>> body_speed(p, 1.0, scheme="central", smooth_seconds=0.0).tolist()
    [0.0, 0.5, 0.5, 0.0, 0.0]
    """
    speed = mean_joint_speed(positions, fps, scheme=scheme, joints=joints)
    sigma = smooth_seconds * fps
    if sigma > 0 and len(speed) > 1:
        speed = gaussian_filter1d(speed, sigma, mode="nearest")
    return speed


def local_minima(x: np.ndarray) -> np.ndarray:
    """Indices of the local minima of ``x``: lower than the previous value, not higher
    than the next, so a two-sample plateau counts once, at its first sample.

    The first and last samples are never minima.

    Parameters
    ----------
    x : ndarray, shape (F,)

    Returns
    -------
    ndarray of int64
        Increasing indices.

    Examples
    --------
    >>> local_minima(np.array([3.0, 1.0, 1.0, 2.0, 0.5, 4.0])).tolist()
    [1, 4]
    """
    x = np.asarray(x)
    if len(x) < 3:
        return np.zeros(0, dtype=np.int64)
    inner = (x[1:-1] < x[:-2]) & (x[1:-1] <= x[2:])
    return np.flatnonzero(inner) + 1


def kinematic_beats(positions: np.ndarray, fps: float, *, scheme: SpeedScheme,
                    smooth_seconds: float, joints: np.ndarray | None = None) -> np.ndarray:
    """Times (s) of the motion's kinematic beats: the local minima of its body speed.

    Parameters
    ----------
    positions : ndarray, shape (F, J, 3)
        World joint positions in metres.
    fps : float
        Frames per second.
    scheme : {"central", "forward"}
        The finite differences, see :func:`joint_speed`.
    smooth_seconds : float
        Gaussian smoothing of the speed, see :func:`body_speed`.
    joints : ndarray of bool or int, optional
        The joints to average (default all).

    Returns
    -------
    ndarray
        Frame index of each beat divided by ``fps``.

    Examples
    --------
    >>> t = np.arange(60) / 30.0
    >>> p = np.zeros((60, 1, 3)); p[:, 0, 0] = np.sin(2 * np.pi * t) / 10  # still at ±1
    >>> kinematic_beats(p, 30.0, scheme="forward", smooth_seconds=0.0).round(2).tolist()
    [0.27, 0.77, 1.27, 1.77]
    """
    speed = body_speed(positions, fps, scheme=scheme, smooth_seconds=smooth_seconds,
                       joints=joints)
    return local_minima(speed) / float(fps)


def joint_jerk(positions: np.ndarray, fps: float, *, scheme: JerkScheme) -> np.ndarray:
    """Jerk magnitude of every joint, ``[F-3, J]`` in m/s³; row i spans frames i..i+3.

    Parameters
    ----------
    positions : ndarray, shape (F, J, 3)
        World joint positions in metres.
    fps : float
        Frames per second.
    scheme : {"iterated", "stencil"}
        The same forward third difference computed as ``np.diff(p, n=3)`` scaled by
        ``fps³`` before the norm (``"iterated"``), or as ``p3 - 3 p2 + 3 p1 - p0``
        scaled after it (``"stencil"``); the two agree up to rounding.

    Returns
    -------
    ndarray, shape (max(F - 3, 0), J)

    Examples
    --------
    >>> p = np.zeros((5, 1, 3)); p[:, 0, 2] = np.arange(5.0) ** 3   # z = t³ at 1 fps
    >>> joint_jerk(p, 1.0, scheme="stencil")[:, 0].tolist()
    [6.0, 6.0]
    """
    _check("scheme", scheme, ("iterated", "stencil"))
    p = np.asarray(positions, dtype=np.float64)
    if len(p) < 4:
        return np.zeros((0,) + p.shape[1:2])
    if scheme == "iterated":
        return np.linalg.norm(np.diff(p, n=3, axis=0) * fps ** 3, axis=-1)
    d3 = p[3:] - 3.0 * p[2:-1] + 3.0 * p[1:-2] - p[:-3]
    return np.linalg.norm(d3, axis=-1) * float(fps) ** 3
