"""Foot contacts and foot locking with analytic two-bone IK.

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

A foot is in contact when its ball or its ankle is. Foot locking pins the
contact point of each contact run (the ball or the ankle, whichever is down for
more of the run) to one floor position (the mean of its
horizontal positions over the run, so the correction stays small), eases that
correction in and out over ``blend`` seconds (default 0.2 s, smoothstep) beside the
run, and solves the legs by two-bone IK (hip and knee rotations; the foot keeps its
world orientation), so the toes follow the ankle rigidly.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import minimum_filter1d

from ..motion import quat
from ..motion.kinematics import forward_kinematics
from ..motion.skeleton import Motion

__all__ = [
    "Leg",
    "find_legs",
    "foot_contacts",
    "contact_runs",
    "two_bone_ik",
    "foot_lock",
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


def find_legs(skeleton) -> list[Leg]:
    """The legs of ``skeleton`` from :func:`dancegraph.motion.joints.find_joints`.

    Returns an empty list when the hip, knee or ankle of a side cannot be found.
    """
    from ..motion.joints import find_joints

    roles = find_joints(skeleton)
    legs = []
    for side in ("left", "right"):
        try:
            legs.append(Leg(roles[f"{side}_hip"], roles[f"{side}_knee"], roles[f"{side}_ankle"],
                            roles.get(f"{side}_toe", -1)))
        except KeyError:
            continue
    return legs


def _speed_xz(p: np.ndarray, fps: float) -> np.ndarray:
    """Horizontal speed (m/s) of points ``p[F, ..., 3]`` by central differences."""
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
    """Half-open ``(start, stop)`` frame ranges where the boolean ``mask`` is true."""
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
    >>> c = foot_contacts(forward_kinematics(m), m.fps, find_legs(m.skeleton))  # doctest: +SKIP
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
        sp = _speed_xz(positions[:, have], fps)
        near = (h - floor[:, None]) <= height_tol
        slow = sp <= speed_tol
        cols = [c for c, i in enumerate(idx) if i >= 0]
        out[:, cols, k] = near & slow
    flat = out.reshape(f, -1)
    return _drop_short(flat, min_frames).reshape(out.shape)


def two_bone_ik(motion: Motion, leg: Leg, targets: np.ndarray, frames: np.ndarray,
                positions: np.ndarray | None = None,
                grotations: np.ndarray | None = None) -> Motion:
    """Move the ankle of ``leg`` to ``targets`` on ``frames`` by two-bone IK.

    The knee bends about the leg's own bend axis to give the hip–ankle distance
    asked for (clamped to 0.1 %..99.9 % of the leg's reach), then the hip swings
    the whole leg by the smallest rotation that points it at the target, so the
    knee stays in its plane as far as possible. The foot keeps its world
    orientation (its local rotation is corrected), so the toes move rigidly with
    the ankle. Bone lengths are unchanged; other joints are untouched.

    Parameters
    ----------
    motion : Motion
    leg : Leg
    targets : ndarray, shape (n, 3)
        Desired world ankle positions (metres) on ``frames``.
    frames : ndarray of int, shape (n,)
    positions, grotations : ndarray, optional
        ``forward_kinematics(motion, return_rotations=True)``, if already computed.

    Returns
    -------
    Motion
        A copy with new local rotations for the hip, knee and ankle joints.

    Examples
    --------
    >>> m2 = two_bone_ik(m, leg, np.array([[0.1, 0.08, 0.3]]), np.array([0]))  # doctest: +SKIP
    """
    frames = np.asarray(frames, dtype=np.int64)
    if len(frames) == 0:
        return motion
    if positions is None or grotations is None:
        positions, grotations = forward_kinematics(motion, return_rotations=True)
    sk = motion.skeleton
    a = positions[frames, leg.hip]
    b = positions[frames, leg.knee]
    c = positions[frames, leg.ankle]
    t = np.asarray(targets, dtype=np.float64)
    ga = grotations[frames, leg.hip]
    gb = grotations[frames, leg.knee]
    gc = grotations[frames, leg.ankle]
    parent_a = sk.parents[leg.hip]
    gpa = grotations[frames, parent_a] if parent_a >= 0 else quat.identity((len(frames),))

    lab = np.linalg.norm(b - a, axis=-1)
    lcb = np.linalg.norm(c - b, axis=-1)
    reach = lab + lcb
    lat = np.clip(np.linalg.norm(t - a, axis=-1), 1e-3 * reach + np.abs(lab - lcb),
                  0.999 * reach)

    def _unit(v: np.ndarray) -> np.ndarray:
        n = np.linalg.norm(v, axis=-1, keepdims=True)
        return v / np.maximum(n, 1e-12)

    u_ba = _unit(a - b)
    u_bc = _unit(c - b)
    cos0 = np.clip(np.sum(u_ba * u_bc, axis=-1), -1.0, 1.0)
    ang0 = np.arccos(cos0)
    cos1 = np.clip((lab ** 2 + lcb ** 2 - lat ** 2) / np.maximum(2 * lab * lcb, 1e-12), -1, 1)
    ang1 = np.arccos(cos1)
    axis = np.cross(u_ba, u_bc)
    n_axis = np.linalg.norm(axis, axis=-1)
    # Straight leg: bend about the knee's own local x axis (the usual knee hinge).
    fallback = quat.qrot(gb, np.array([1.0, 0.0, 0.0]))
    axis = np.where((n_axis > 1e-6)[:, None], axis / np.maximum(n_axis, 1e-12)[:, None],
                    fallback)
    r_knee = quat.from_axis_angle(axis, ang1 - ang0)
    c1 = b + quat.qrot(r_knee, c - b)
    # Swing the leg about the hip so that the ankle points at the target.
    d0 = _unit(c1 - a)
    d1 = _unit(t - a)
    cross = np.cross(d0, d1)
    sin_s = np.linalg.norm(cross, axis=-1)
    cos_s = np.sum(d0 * d1, axis=-1)
    swing_axis = np.where((sin_s > 1e-9)[:, None], cross / np.maximum(sin_s, 1e-12)[:, None],
                          axis)
    r_hip = quat.from_axis_angle(swing_axis, np.arctan2(sin_s, cos_s))

    ga_new = quat.qmul(r_hip, ga)
    gb_new = quat.qmul(r_hip, quat.qmul(r_knee, gb))
    rot = motion.rotations.copy()
    rot[frames, leg.hip] = quat.qnormalize(quat.qmul(quat.qconj(gpa), ga_new))
    rot[frames, leg.knee] = quat.qnormalize(quat.qmul(quat.qconj(ga_new), gb_new))
    rot[frames, leg.ankle] = quat.qnormalize(quat.qmul(quat.qconj(gb_new), gc))
    return motion.with_arrays(rotations=rot)


def _smoothstep(x: np.ndarray) -> np.ndarray:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3 - 2 * x)


def foot_lock(motion: Motion, *, legs: list[Leg] | None = None,
              contacts: np.ndarray | None = None, blend: float = 0.2,
              positions: np.ndarray | None = None, grotations: np.ndarray | None = None,
              **contact_params: float) -> tuple[Motion, np.ndarray]:
    """Remove foot sliding during contacts with two-bone IK, blended in and out.

    Parameters
    ----------
    motion : Motion
    legs : list of Leg, optional
        Default: :func:`find_legs` of the motion's skeleton.
    contacts : ndarray of bool, shape (F, len(legs), 2), optional
        Default: :func:`foot_contacts` of the motion.
    blend : float
        Seconds over which the correction eases in before and out after each run.
    positions, grotations : ndarray, optional
        ``forward_kinematics(motion, return_rotations=True)``, if already computed.
    **contact_params
        Passed to :func:`foot_contacts`.

    Returns
    -------
    motion : Motion
        The locked motion (same frames, skeleton and root path).
    contacts : ndarray of bool
        The contacts used (detected on the input motion).

    Examples
    --------
    >>> locked, contacts = foot_lock(dance)   # doctest: +SKIP
    """
    if legs is None:
        legs = find_legs(motion.skeleton)
    f = motion.n_frames
    if positions is None or grotations is None:
        positions, grotations = forward_kinematics(motion, return_rotations=True)
    grot = grotations
    if contacts is None:
        contacts = foot_contacts(positions, motion.fps, legs, **contact_params)
    if f == 0 or not legs:
        return motion, contacts
    ramp = max(1, int(round(blend * motion.fps)))
    out = motion
    for li, leg in enumerate(legs):
        foot = contacts[:, li, :].any(axis=1)
        runs = contact_runs(foot)
        if not runs:
            continue
        ankle = positions[:, leg.ankle]
        toe = positions[:, leg.toe] if leg.toe >= 0 else ankle
        delta = np.zeros((f, 2))
        weight = np.zeros(f)
        frames_all = np.arange(f)
        for s, e in runs:
            # Lock the foot point that is down for more of the run (ball or ankle).
            toe_down = int(contacts[s:e, li, 1].sum()) if leg.toe >= 0 else -1
            point = toe if toe_down > int(contacts[s:e, li, 0].sum()) else ankle
            lock = point[s:e][:, [0, 2]].mean(axis=0)
            lo, hi = max(0, s - ramp), min(f, e + ramp)
            idx = frames_all[lo:hi]
            edge = np.clip(idx, s, e - 1)
            w = np.ones(len(idx))
            before = idx < s
            after = idx >= e
            w[before] = _smoothstep((idx[before] - (s - ramp - 1)) / (ramp + 1))
            w[after] = _smoothstep(((e - 1 + ramp + 1) - idx[after]) / (ramp + 1))
            d = lock[None, :] - point[edge][:, [0, 2]]
            delta[idx] += w[:, None] * d
            weight[idx] += w
        over = weight > 1
        delta[over] /= weight[over][:, None]
        frames = np.flatnonzero(weight > 0)
        target = ankle[frames].copy()
        target[:, [0, 2]] += delta[frames]
        out = two_bone_ik(out, leg, target, frames, positions, grot)
        # Later legs use the same FK; legs do not share joints, so this stays exact.
    return out, contacts
