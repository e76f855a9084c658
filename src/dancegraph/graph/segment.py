"""Key-pose segmentation of clips, and the big/tiny motion-magnitude label.

Nodes (the paper's 5.2) are placed at *key poses*: local minima of the smoothed
whole-body joint speed, where the dancer momentarily settles between two moves. The
frames between two consecutive nodes form one segment, one complete motion unit,
``min_seconds`` to ``max_seconds`` long (0.25–2.0 s by default). Where no speed minimum
falls in the allowed range, the cut goes to the slowest frame of the range.

Motion magnitude
----------------
A segment's *energy* is its mean joint speed in m/s: the path length travelled by the
joints during the segment, averaged over joints, divided by its duration (end sites
excluded, root travel included). A segment is a **big action** when its energy is at or
above ``energy_threshold``, the ``big_percentile``-th percentile (default 50: the median)
of the energies of all the library's segments; otherwise it is a **tiny action**.
Blended transitions are always tiny.

References
----------
.. [1] K.-M. Chen, S.-T. Shen, S. D. Prior, "Using music and motion analysis to
   construct 3D animations and visualizations", Digital Creativity 19(2), 2008
   (5.2: nodes at key poses; big and tiny actions).
"""

from __future__ import annotations

import numpy as np

from ..motion import features

__all__ = [
    "joint_speed",
    "body_speed",
    "find_nodes",
    "segment_energy",
    "joint_jerk",
    "energy_threshold",
    "label_segments",
]


def joint_speed(positions: np.ndarray, fps: float) -> np.ndarray:
    """Speed of every joint, ``[F, J]`` in m/s (central differences; one-sided at the ends).

    The graph's convention of :func:`dancegraph.motion.features.joint_speed`.

    Examples
    --------
    >>> p = np.zeros((4, 1, 3)); p[:, 0, 0] = [0, 1, 2, 3]
    >>> joint_speed(p, 30.0)[:, 0].tolist()
    [30.0, 30.0, 30.0, 30.0]
    """
    return features.joint_speed(positions, fps, scheme="central")


def body_speed(positions: np.ndarray, fps: float, *, smooth_seconds: float = 0.1,
               joints: np.ndarray | None = None) -> np.ndarray:
    """Whole-body speed ``[F]`` (m/s): the mean joint speed, Gaussian-smoothed.

    The graph's convention (central differences) of
    :func:`dancegraph.motion.features.body_speed`.

    Parameters
    ----------
    positions : ndarray (F, J, 3)
        Joint positions in metres.
    fps : float
    smooth_seconds : float
        Standard deviation of the Gaussian smoothing, seconds.
    joints : ndarray of bool or int, optional
        The joints to average (default: all).
    """
    return features.body_speed(positions, fps, scheme="central",
                               smooth_seconds=smooth_seconds, joints=joints)


def find_nodes(speed: np.ndarray, fps: float, *, min_seconds: float = 0.25,
               max_seconds: float = 2.0, margin: int = 0) -> np.ndarray:
    """Node frames of one clip: key poses cutting it into segments.

    Walks through the clip from the first key pose: the next node is the first local
    minimum of ``speed`` at least ``min_seconds`` after the current one; if there is none
    within ``max_seconds``, the slowest frame in that range. A tail with no key pose
    before the end of the clip is left out. Nodes stay within
    ``[margin, F - margin]`` (the graph keeps ``margin`` frames at each end of a clip for
    the transition windows).

    Parameters
    ----------
    speed : ndarray (F,)
        Smoothed whole-body speed (see :func:`body_speed`).
    fps : float
    min_seconds, max_seconds : float
        Allowed segment length.
    margin : int
        Frames kept free at each end of the clip.

    Returns
    -------
    ndarray of int
        Increasing node frames; consecutive nodes bound one segment. Fewer than two nodes
        (an empty result) means the clip is too short for one segment.

    Examples
    --------
    >>> t = np.arange(300) / 30.0
    >>> nodes = find_nodes(1.0 + np.cos(2 * np.pi * t), 30.0)   # a pause every second
    >>> np.diff(nodes).tolist()
    [30, 30, 30, 30, 30, 30, 30, 30, 30]
    """
    speed = np.asarray(speed, dtype=np.float64)
    f = len(speed)
    lo, hi = int(margin), f - int(margin)
    min_len = max(1, int(round(min_seconds * fps)))
    max_len = max(min_len, int(round(max_seconds * fps)))
    if hi - lo < min_len:
        return np.zeros(0, dtype=np.int64)
    minima = features.local_minima(speed)
    minima = minima[(minima >= lo) & (minima <= hi)]
    # first node: the first key pose early in the usable range, else its start
    early = minima[minima <= lo + max_len - min_len]
    cur = int(early[0]) if len(early) else lo
    nodes = [cur]
    while True:
        a, b = cur + min_len, min(cur + max_len, hi)
        if a > b:
            break
        cand = minima[(minima >= a) & (minima <= b)]
        if len(cand):
            nxt = int(cand[0])
        elif cur + max_len <= hi:
            nxt = a + int(np.argmin(speed[a:b + 1]))
        else:  # the clip ends before the next key pose: leave the tail out
            break
        nodes.append(nxt)
        cur = nxt
    if len(nodes) < 2:
        return np.zeros(0, dtype=np.int64)
    return np.asarray(nodes, dtype=np.int64)


def segment_energy(speed: np.ndarray, starts: np.ndarray, stops: np.ndarray) -> np.ndarray:
    """Mean joint speed (m/s) of each segment ``[start, stop)`` from per-frame speeds.

    ``speed`` is the unsmoothed mean joint speed ``[F]`` of one clip, so the result is the
    joints' average path length per second over the segment.

    Parameters
    ----------
    speed : ndarray (F,)
        Per-frame mean joint speed, m/s.
    starts, stops : ndarray of int (S,)
        Half-open frame ranges of the segments.

    Returns
    -------
    ndarray (S,)
        Mean speed of each segment, m/s.

    Examples
    --------
    >>> segment_energy(np.array([1.0, 1.0, 3.0, 3.0]), np.array([0, 2]), np.array([2, 4]))
    array([1., 3.])
    """
    c = np.concatenate([[0.0], np.cumsum(speed)])
    starts = np.asarray(starts, dtype=np.int64)
    stops = np.asarray(stops, dtype=np.int64)
    return (c[stops] - c[starts]) / np.maximum(stops - starts, 1)


def joint_jerk(positions: np.ndarray, fps: float) -> np.ndarray:
    """Jerk magnitude of every joint, ``[F-3, J]`` in m/s³ (third finite difference).

    The graph's form (``"stencil"``) of :func:`dancegraph.motion.features.joint_jerk`.
    """
    return features.joint_jerk(positions, fps, scheme="stencil")


def energy_threshold(energies: np.ndarray, big_percentile: float = 50.0) -> float:
    """The big/tiny threshold: the ``big_percentile``-th percentile of segment energies.

    Parameters
    ----------
    energies : ndarray
        Segment energies (mean joint speed, m/s) of the whole library.
    big_percentile : float
        Percentile in [0, 100]; segments at or above it are big (default the median).

    Returns
    -------
    float
        The threshold in m/s (NaN for no segments).

    Examples
    --------
    >>> energy_threshold(np.array([0.2, 0.4, 0.6]))
    0.4
    """
    e = np.asarray(energies, dtype=np.float64)
    if e.size == 0:
        return float("nan")
    return float(np.percentile(e, big_percentile))


def label_segments(energies: np.ndarray, threshold: float) -> list[str]:
    """``"big"`` where the energy is at least ``threshold`` m/s, else ``"tiny"``."""
    return ["big" if e >= threshold else "tiny" for e in np.asarray(energies, dtype=float)]
