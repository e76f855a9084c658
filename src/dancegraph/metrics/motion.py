"""Motion metrics of a dance: Beat Align Score (FACT and Bailando), foot skating, jerk, σ.

* :func:`motion_beats`, :func:`bas_fact`, :func:`bas_bailando` -- beat alignment;
* :func:`foot_skate` -- foot sliding during contacts;
* :func:`joint_jerk`, :func:`max_join_jerk` -- smoothness at the joins;
* :func:`sigma_stats`, :func:`distinct_share` -- rescaling and variety;
* :func:`dance_metrics` -- the ``metrics`` block of ``report.json``.

Definitions (also those of ``report.json``):

* **Motion beats** are the local minima of the mean joint speed (all joints that
  are not end sites, world positions, forward differences), after Gaussian smoothing
  with σ = 5/60 s (Bailando smooths by 5 frames at 60 fps), as in FACT/AIST++ and
  Bailando; a two-frame plateau counts once. The kinematic features themselves are
  in :mod:`dancegraph.motion.features`.
* **BAS, FACT** (Li et al. 2021): the mean over *motion* beats of
  ``exp(-d² / (2 σ²))``, d the distance to the nearest music beat.
* **BAS, Bailando** (Siyao et al. 2022): the mean over *music* beats of the same
  kernel, d the distance to the nearest motion beat. σ = 0.05 s in both (the
  published 3 frames at 60 fps). Music beats after the motion's end are ignored.
* **Foot skating**: the mean horizontal speed (m/s) of the foot points in contact
  (see :mod:`dancegraph.motion.contacts`), over all contact samples.
* **Jerk**: the norm of the third time derivative of each joint's world position
  (m/s³, finite differences at the motion's fps).

References
----------
Li, Yang, Ross, Kanazawa (2021), "AI Choreographer: Music Conditioned 3D Dance
Generation with AIST++" (FACT). Siyao et al. (2022), "Bailando: 3D Dance Generation by
Actor-Critic GPT with Choreographic Memory".
"""

from __future__ import annotations

import numpy as np

from ..motion import features
from ..motion.contacts import Leg, foot_contacts
from ..motion.kinematics import forward_kinematics

__all__ = [
    "BAS_SIGMA",
    "MOTION_BEAT_SMOOTH",
    "mean_joint_speed",
    "motion_beats",
    "bas_fact",
    "bas_bailando",
    "foot_skate",
    "joint_jerk",
    "max_join_jerk",
    "sigma_stats",
    "distinct_share",
    "dance_metrics",
]

BAS_SIGMA = 0.05
"""The Beat Align Score kernel width in seconds (3 frames at 60 fps)."""

MOTION_BEAT_SMOOTH = 5.0 / 60.0
"""Gaussian smoothing (s) of the speed before its minima are taken (Bailando's 5 frames
at 60 fps)."""


def mean_joint_speed(positions: np.ndarray, fps: float) -> np.ndarray:
    """Mean joint speed per frame (m/s), ``[F]``, from world positions ``[F, J, 3]``.

    Forward differences (the metrics' convention of
    :func:`dancegraph.motion.features.mean_joint_speed`); frame 0 repeats frame 1's
    speed so the output has one value per frame.
    """
    return features.mean_joint_speed(positions, fps, scheme="forward")


def motion_beats(positions: np.ndarray, fps: float, *,
                 smooth: float = MOTION_BEAT_SMOOTH) -> np.ndarray:
    """Times (s) of the motion's kinematic beats: local minima of smoothed joint speed.

    The metrics' convention (forward differences) of
    :func:`dancegraph.motion.features.kinematic_beats`.

    Parameters
    ----------
    positions : ndarray, shape (F, J, 3)
        World joint positions in metres.
    fps : float
    smooth : float
        Standard deviation in seconds of the Gaussian smoothing of the speed.

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> from dancegraph.motion.kinematics import forward_kinematics
    >>> m = example_motion("warmup")              # a step every 0.5 s
    >>> np.round(motion_beats(forward_kinematics(m), m.fps)[:4], 2)
    array([0.27, 0.77, 1.27, 1.77])
    """
    return features.kinematic_beats(positions, fps, scheme="forward", smooth_seconds=smooth)


def _nearest_sq(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Squared distance from each of ``a`` to the nearest of sorted ``b``."""
    b = np.sort(np.asarray(b, dtype=np.float64))
    a = np.asarray(a, dtype=np.float64)
    i = np.clip(np.searchsorted(b, a), 1, len(b) - 1) if len(b) > 1 else np.zeros(len(a), int)
    d = np.abs(a - b[i])
    if len(b) > 1:
        d = np.minimum(d, np.abs(a - b[i - 1]))
    return d ** 2


def bas_fact(motion_beat_times: np.ndarray, music_beat_times: np.ndarray, *,
             sigma: float = BAS_SIGMA) -> float:
    """Beat Align Score as FACT defines it: averaged over motion beats.

    Examples
    --------
    >>> round(bas_fact(np.array([1.0, 2.0]), np.array([1.0, 2.05])), 3)
    0.803
    """
    mb = np.asarray(motion_beat_times, dtype=np.float64)
    yb = np.asarray(music_beat_times, dtype=np.float64)
    if len(mb) == 0 or len(yb) == 0:
        return 0.0
    return float(np.mean(np.exp(-_nearest_sq(mb, yb) / (2 * sigma ** 2))))


def bas_bailando(motion_beat_times: np.ndarray, music_beat_times: np.ndarray, *,
                 sigma: float = BAS_SIGMA, duration: float | None = None) -> float:
    """Beat Align Score as Bailando defines it: averaged over music beats.

    Music beats after ``duration`` (the motion's length, seconds) are ignored.

    Examples
    --------
    >>> round(bas_bailando(np.array([1.0, 2.0, 3.1]), np.array([1.0, 2.05])), 3)
    0.803
    """
    mb = np.asarray(motion_beat_times, dtype=np.float64)
    yb = np.asarray(music_beat_times, dtype=np.float64)
    if duration is not None:
        yb = yb[yb <= duration]
    if len(mb) == 0 or len(yb) == 0:
        return 0.0
    return float(np.mean(np.exp(-_nearest_sq(yb, mb) / (2 * sigma ** 2))))


def foot_skate(positions: np.ndarray, fps: float, legs: list[Leg],
               contacts: np.ndarray) -> float:
    """Mean horizontal speed (m/s) of the foot points while in contact.

    Parameters
    ----------
    positions : ndarray, shape (F, J, 3)
    fps : float
    legs : list of :class:`~dancegraph.motion.contacts.Leg`
    contacts : ndarray of bool, shape (F, len(legs), 2)
        Ankle and ball-of-foot contacts (e.g. detected on the unlocked motion, so
        that before and after are measured on the same frames).

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> from dancegraph.motion.kinematics import forward_kinematics
    >>> from dancegraph.motion.contacts import find_legs, foot_contacts
    >>> m = example_motion("warmup")
    >>> pos, legs = forward_kinematics(m), find_legs(m.skeleton)
    >>> round(foot_skate(pos, m.fps, legs, foot_contacts(pos, m.fps, legs)), 3)
    0.026
    """
    total, count = 0.0, 0
    for li, leg in enumerate(legs):
        for k, j in enumerate((leg.ankle, leg.toe)):
            if j < 0:
                continue
            mask = contacts[:, li, k]
            if not mask.any():
                continue
            p = positions[:, j, :][:, [0, 2]]
            v = np.linalg.norm(np.gradient(p, axis=0), axis=-1) * fps if len(p) > 1 else 0 * p[:, 0]
            total += float(v[mask].sum())
            count += int(mask.sum())
    return total / count if count else 0.0


def joint_jerk(positions: np.ndarray, fps: float) -> np.ndarray:
    """Jerk magnitude (m/s³) of every joint, ``[F-3, J]``; row i spans frames i..i+3.

    The metrics' form (``"iterated"``) of :func:`dancegraph.motion.features.joint_jerk`.
    """
    return features.joint_jerk(positions, fps, scheme="iterated")


def max_join_jerk(positions: np.ndarray, fps: float, join_frames: np.ndarray, *,
                  radius: int = 1) -> float:
    """Largest joint jerk (m/s³) in the third differences that cross a join.

    A join at frame k (the first frame of a new segment) is crossed by the jerk rows
    ``k-3 .. k-1`` (each spans four frames); ``radius`` more rows are taken each side.
    """
    jerk = joint_jerk(positions, fps)
    if not len(jerk) or len(join_frames) == 0:
        return 0.0
    rows = np.unique(np.concatenate(
        [np.arange(int(k) - 3 - radius, int(k) + radius) for k in join_frames]))
    rows = rows[(rows >= 0) & (rows < len(jerk))]
    return float(jerk[rows].max()) if len(rows) else 0.0


def sigma_stats(sigmas: np.ndarray, durations: np.ndarray,
                transition: np.ndarray) -> dict[str, object]:
    """Rescaling statistics of a dance.

    Parameters
    ----------
    sigmas : ndarray
        Rescaling ratio σ of each segment (played duration / natural duration).
    durations : ndarray
        Played duration of each segment (s), the weights.
    transition : ndarray of bool
        Whether each segment is a blended transition.

    Returns
    -------
    dict
        ``rescale`` (the paper's table 4: mean σ of transition segments, of other
        segments, and their count-weighted average), ``mean_abs_sigma_minus_1``
        (duration-weighted), ``share_sigma_within_10pct`` (duration share of
        segments with ``|σ - 1| <= 0.1``).

    Examples
    --------
    >>> sigma_stats(np.array([1.0, 1.2]), np.array([1.0, 1.0]),
    ...             np.array([False, True]))["rescale"]["average"]
    1.1
    """
    s = np.asarray(sigmas, dtype=np.float64)
    w = np.asarray(durations, dtype=np.float64)
    tr = np.asarray(transition, dtype=bool)
    if len(s) == 0:
        return {"rescale": {"transition": None, "other": None, "average": None},
                "mean_abs_sigma_minus_1": None, "share_sigma_within_10pct": None}
    rt = float(s[tr].mean()) if tr.any() else None
    ro = float(s[~tr].mean()) if (~tr).any() else None
    wsum = max(float(w.sum()), 1e-12)
    return {
        "rescale": {"transition": rt, "other": ro, "average": float(s.mean())},
        "mean_abs_sigma_minus_1": float(np.sum(w * np.abs(s - 1)) / wsum),
        "share_sigma_within_10pct": float(np.sum(w * (np.abs(s - 1) <= 0.1 + 1e-9)) / wsum),
    }


def distinct_share(segment_ids: np.ndarray) -> float:
    """Share of the segment uses whose segment is used exactly once in the dance.

    Examples
    --------
    >>> distinct_share(np.array([3, 4, 3, 5]))
    0.5
    """
    ids = np.asarray(segment_ids)
    if len(ids) == 0:
        return 0.0
    _, inv, counts = np.unique(ids, return_inverse=True, return_counts=True)
    return float(np.mean(counts[inv] == 1))


def dance_metrics(unlocked, locked, legs, contacts, music_beats: np.ndarray, graph, *,
                  sigmas: np.ndarray, durations: np.ndarray, transition: np.ndarray,
                  join_times: np.ndarray, segment_ids: np.ndarray,
                  sets_filled: float,
                  positions_before: np.ndarray | None = None) -> dict[str, object]:
    """The ``metrics`` block of ``report.json`` for one dance.

    Parameters
    ----------
    unlocked, locked : Motion
        The warped dance before and after foot locking (same frames).
    legs : list of Leg
    contacts : ndarray of bool or None
        Contacts detected on ``unlocked`` (None: detect them here).
    music_beats : ndarray
        Beat times (s).
    graph : MotionGraph
        For ``stats["jerk_p95"]``.
    sigmas, durations, transition : ndarray
        Per segment inside the beat sets, see :func:`sigma_stats`.
    join_times : ndarray
        Times (s) where one segment hands over to the next.
    segment_ids : ndarray
        Graph segments played, in order.
    sets_filled : float
        Share of beat sets filled.
    positions_before : ndarray, optional
        ``forward_kinematics(unlocked)``, if already computed.
    """
    fps = locked.fps
    pos_before = forward_kinematics(unlocked) if positions_before is None else positions_before
    pos_after = forward_kinematics(locked) if locked is not unlocked else pos_before
    if contacts is None:
        contacts = foot_contacts(pos_before, fps, legs)
    keep = ~locked.skeleton.end_sites
    beats_m = motion_beats(pos_after[:, keep], fps)
    duration = locked.n_frames / fps
    out: dict[str, object] = dict(sigma_stats(sigmas, durations, transition))
    out["beat_sets_filled"] = float(sets_filled)
    out["bas_fact"] = bas_fact(beats_m, music_beats)
    out["bas_bailando"] = bas_bailando(beats_m, music_beats, duration=duration)
    out["foot_skate_before"] = foot_skate(pos_before, fps, legs, contacts)
    out["foot_skate"] = foot_skate(pos_after, fps, legs, contacts)
    join_frames = np.round(np.asarray(join_times) * fps).astype(np.int64)
    jerk = max_join_jerk(pos_after[:, keep], fps, join_frames)
    p95 = float(getattr(graph, "stats", {}).get("jerk_p95", 0.0) or 0.0)
    out["max_join_jerk_ratio"] = jerk / p95 if p95 > 0 else None
    out["distinct_segments"] = distinct_share(segment_ids)
    return out
