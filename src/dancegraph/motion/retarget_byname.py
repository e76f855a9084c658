"""Retargeting by joint name: a clip onto a skeleton with the same joints.

:func:`retarget` maps local rotations joint by joint (by name), corrected for the
difference of the two rest poses (:func:`rest_corrections`; two CMU subjects share their
joint names but not their rest bone directions), and scales the root path by
:func:`retarget_scale` (the ratio of leg lengths, :func:`leg_length`);
:func:`retarget_incompatibility` says why two skeletons do not qualify (then
:func:`dancegraph.motion.retarget.retarget_semantic` is used instead).

Rest-pose correction. A joint's rest frame is the world frame (offsets are rest-pose bone
vectors; an ASF's ``axis`` frames are folded into the rotations when it is read), so the
bones hanging from joint ``j`` point along ``G_j · offset_c`` in world space, ``G_j`` the
joint's world rotation. Each target joint gets the world rotation of its source joint
times a constant ``C_j``, the rotation that turns the target's rest bones below ``j``
onto the source's (the shortest arc when they all point one way, as every joint of an ASF
skeleton does; Kabsch otherwise)::

    G_tgt[j] = G_src[j] · C_j,   so   q_tgt[j] = C_parent⁻¹ · q_src[j] · C_j

and every bone keeps its world direction (exactly for a single bone direction, the best
rigid fit for several). A joint with no bone below it keeps its parent's correction. Where
the rest poses agree (every ``C`` the identity) the rotations are copied unchanged.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from ..errors import LibraryError
from . import quat
from .joints import find_joints
from .skeleton import Motion, Skeleton

__all__ = ["retarget", "retarget_scale", "retarget_incompatibility", "leg_length",
           "rest_corrections"]

_MIN_BONE = 1e-9
"""Bones shorter than this (metres) have no direction."""
_SAME_DIRECTION = 1e-6
"""Rest bone directions closer than this (radians) need no correction (the identity,
exactly): below the precision of a BVH's six-decimal offsets on a 1 cm bone (two releases
of one dataset's skeleton differ by such rounding)."""


def _leg_joints(skeleton: Skeleton) -> list[tuple[int, int]]:
    """(hip, ankle) joint index pairs of the legs found in ``skeleton`` (by role)."""
    roles = find_joints(skeleton)
    pairs = []
    for side in ("left", "right"):
        h, a = roles.get(f"{side}_hip"), roles.get(f"{side}_ankle")
        if h is not None and a is not None:
            pairs.append((int(h), int(a)))
    return pairs


def leg_length(skeleton: Skeleton) -> float | None:
    """Hip-to-ankle chain length in metres (mean of both legs), or None if no legs.

    The chain is the sum of the bone lengths from the hip joint down to the ankle joint
    in the rest pose (for CMU: femur + tibia).

    Examples
    --------
    >>> leg_length(read_asf("05.asf").skeleton)   # doctest: +SKIP
    0.8199...
    """
    return chain_length(skeleton, _leg_joints(skeleton))


def chain_length(skeleton: Skeleton, chains) -> float | None:
    """Mean rest length (metres) of the joint chains given as ``(top, bottom)`` joint
    pairs: the sum of the bone offsets from each ``bottom`` up to its ``top``. Pairs
    whose ``bottom`` does not hang below ``top`` (or of length 0) are left out; None if
    none is left."""
    lengths = []
    for top, bottom in chains:
        total, j = 0.0, bottom
        while j != top and j > 0:
            total += float(np.linalg.norm(skeleton.offsets[j]))
            j = int(skeleton.parents[j])
        if j == top and total > 0:
            lengths.append(total)
    return float(np.mean(lengths)) if lengths else None


def _moving(skeleton: Skeleton) -> dict[str, str | None]:
    """Non-end-site joints → their parent's name."""
    ends = skeleton.end_sites
    out: dict[str, str | None] = {}
    for j, n in enumerate(skeleton.names):
        if not ends[j]:
            p = int(skeleton.parents[j])
            out[n] = skeleton.names[p] if p >= 0 else None
    return out


def retarget_incompatibility(source: Skeleton, target: Skeleton) -> str | None:
    """Why rotations of ``source`` cannot be copied onto ``target`` (None if they can)."""
    a, b = _moving(source), _moving(target)
    if a == b:
        return None
    only_src = sorted(set(a) - set(b))
    only_tgt = sorted(set(b) - set(a))
    parts = []
    if only_src:
        parts.append(f"joints missing from the reference: {', '.join(only_src[:6])}"
                     + (" ..." if len(only_src) > 6 else ""))
    if only_tgt:
        parts.append(f"reference joints it lacks: {', '.join(only_tgt[:6])}"
                     + (" ..." if len(only_tgt) > 6 else ""))
    if not parts:
        diff = [n for n in a if a[n] != b[n]]
        parts.append(f"different hierarchy at {', '.join(diff[:6])}")
    return "; ".join(parts)


def _child_pairs(source: Skeleton, target: Skeleton, j: int, sj: int
                 ) -> list[tuple[int, int]]:
    """(target child, source child) pairs below target joint ``j`` / source joint ``sj``:
    by name, and the lone end site of each side with the other's lone end site."""
    s_kids = source.children(sj)
    by_name = {source.names[c]: c for c in s_kids}
    out, t_left = [], []
    for c in target.children(j):
        if target.names[c] in by_name:
            out.append((c, by_name.pop(target.names[c])))
        else:
            t_left.append(c)
    s_left = list(by_name.values())
    if (len(t_left) == 1 and len(s_left) == 1 and target.end_sites[t_left[0]]
            and source.end_sites[s_left[0]]):
        out.append((t_left[0], s_left[0]))
    return out


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _shortest_arc(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Unit quaternion of the smallest rotation turning unit ``a`` onto unit ``b``."""
    c = float(a @ b)
    if c < -1 + 1e-12:
        perp = np.cross(a, [1.0, 0.0, 0.0])
        if np.linalg.norm(perp) < 1e-6:
            perp = np.cross(a, [0.0, 1.0, 0.0])
        return np.array([0.0, *_unit(perp)])
    q = np.array([1.0 + c, *np.cross(a, b)])
    return q / np.linalg.norm(q)


def _fit(t_dirs: np.ndarray, s_dirs: np.ndarray) -> np.ndarray:
    """Rotation ``C`` (unit quaternion) with ``C · t_dirs[k] ≈ s_dirs[k]`` (unit rows)."""
    if len(t_dirs) == 1 or (np.linalg.norm(np.cross(t_dirs[0], t_dirs), axis=1).max() < 1e-9
                            and np.linalg.norm(np.cross(s_dirs[0], s_dirs), axis=1).max()
                            < 1e-9):
        # one direction (an ASF joint's children all start at its bone's tip): no roll
        # is fixed by the rest pose, the smallest rotation is taken
        return _shortest_arc(_unit(t_dirs.sum(axis=0)), _unit(s_dirs.sum(axis=0)))
    u, _, vt = np.linalg.svd(t_dirs.T @ s_dirs)
    d = 1.0 if np.linalg.det(vt.T @ u.T) >= 0 else -1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return quat.qnormalize(quat.from_matrix(r))


def rest_corrections(source: Skeleton, target: Skeleton,
                     tracked: Iterable[int] = ()) -> np.ndarray | None:
    """Per target joint, the rest-pose correction ``C_j`` of :func:`retarget`.

    Parameters
    ----------
    source, target : Skeleton
        Skeletons with the same moving joints (:func:`retarget_incompatibility` is None).
    tracked : iterable of int, optional
        Source joints with a translation track: their offsets are not fixed bones (the
        track, carried to the target, gives the bone frame by frame), so they take no part
        in the rest-pose comparison.

    Returns
    -------
    ndarray of float64, shape (J, 4), or None
        Unit quaternions (w first), one per target joint: the rotation that turns the
        target's rest bones below the joint onto the source's (module docstring); a joint
        whose rest bones point as the source's (to 1e-6 rad) gets the identity exactly, a
        joint with no
        bone below it (or a target joint the source lacks) its parent's correction. None
        when every correction is the identity (the rest poses agree up to bone lengths).

    Examples
    --------
    >>> s05, s60 = read_asf("05.asf").skeleton, read_asf("60.asf").skeleton  # doctest: +SKIP
    >>> c = rest_corrections(s05, s60)                                      # doctest: +SKIP
    >>> float(np.degrees(quat.qangle(c[s60.index("upperneck")], quat.identity())))  # doctest: +SKIP
    14.28...
    """
    index = {n: i for i, n in enumerate(source.names)}
    moving = set(tracked)
    corr = quat.identity((target.n_joints,))
    same = np.ones(target.n_joints, dtype=bool)
    for j in range(target.n_joints):         # parents come before their children
        p = int(target.parents[j])
        sj = index.get(target.names[j])
        pairs = [] if sj is None else [
            (c, sc) for c, sc in _child_pairs(source, target, j, sj) if sc not in moving]
        t = np.array([target.offsets[c] for c, _ in pairs]).reshape(-1, 3)
        s = np.array([source.offsets[c] for _, c in pairs]).reshape(-1, 3)
        keep = (np.linalg.norm(t, axis=1) > _MIN_BONE) & (np.linalg.norm(s, axis=1) > _MIN_BONE)
        if not keep.any():
            if p >= 0:
                corr[j], same[j] = corr[p], same[p]
            continue
        t, s = _unit(t[keep]), _unit(s[keep])
        if np.linalg.norm(t - s, axis=1).max() <= _SAME_DIRECTION:
            continue
        corr[j], same[j] = _fit(t, s), False
    return None if same.all() else corr


def retarget(motion: Motion, skeleton: Skeleton) -> Motion:
    """Put ``motion`` on ``skeleton``, a skeleton with the same joint names.

    Local joint rotations are mapped joint by joint (by name) with the rest-pose
    correction of :func:`rest_corrections`, ``q_tgt[j] = C_parent⁻¹ · q_src[j] · C_j``, so
    every bone keeps its world direction; where the rest poses agree they are copied
    unchanged. The root path is scaled by the ratio of leg lengths (hip-to-ankle chain,
    :func:`leg_length`) of the target to the source, so steps keep their size relative to
    the body (a translation track moves to the joint of the same name, scaled alike and
    turned by its parent's correction). Without legs on either skeleton the ratio of
    rest-pose heights is used. Joints of the target missing from the source may only be
    end sites (they get identity rotations).

    Parameters
    ----------
    motion : Motion
    skeleton : Skeleton
        The target. Its moving (non-end-site) joints must have the same names and
        parents as the source's.

    Returns
    -------
    Motion
        On ``skeleton``, same fps, frames and name.

    Raises
    ------
    LibraryError
        If the skeletons do not share their joint names and hierarchy.

    Examples
    --------
    >>> m60 = retarget(load_motion("05_02.amc"), read_asf("60.asf").skeleton)  # doctest: +SKIP
    """
    src = motion.skeleton
    if src is skeleton:
        return motion
    why = retarget_incompatibility(src, skeleton)
    if why is not None:
        raise LibraryError(f"{motion.name or 'motion'}: cannot retarget: {why}")
    ratio = retarget_scale(src, skeleton)
    corr = rest_corrections(src, skeleton, motion.translation_joints)
    index = {n: i for i, n in enumerate(src.names)}
    rot = quat.identity((motion.n_frames, skeleton.n_joints))
    ends = skeleton.end_sites
    tgt = [j for j, n in enumerate(skeleton.names) if not ends[j] and n in index]
    rot[:, tgt] = motion.rotations[:, [index[skeleton.names[j]] for j in tgt]]
    if corr is not None:
        ident = np.all(corr == quat.identity(), axis=1)
        for j in tgt:
            p = int(skeleton.parents[j])
            if not ident[j]:
                rot[:, j] = quat.qmul(rot[:, j], corr[j])
            if p >= 0 and not ident[p]:
                rot[:, j] = quat.qmul(quat.qconj(corr[p]), rot[:, j])
            if not (ident[j] and (p < 0 or ident[p])):
                rot[:, j] = quat.qnormalize(rot[:, j])
    # A translation track moves with its joint, scaled like the root path (and turned
    # into its parent's corrected frame).
    tindex = {skeleton.names[j]: j for j in range(skeleton.n_joints)}
    pairs = sorted((tindex[src.names[j]], k) for k, j in enumerate(motion.translation_joints)
                   if src.names[j] in tindex and tindex[src.names[j]] > 0)
    tr = (motion.translations[:, [k for _, k in pairs]] * ratio  # type: ignore[index]
          if pairs else None)
    if tr is not None and corr is not None:
        for i, (j, _) in enumerate(pairs):
            cp = corr[int(skeleton.parents[j])]
            if not np.all(cp == quat.identity()):
                tr[:, i] = quat.qrot(quat.qconj(cp), tr[:, i])
    return Motion(skeleton=skeleton, fps=motion.fps, root_positions=motion.root_positions * ratio,
                  rotations=rot, name=motion.name,
                  translation_joints=tuple(j for j, _ in pairs), translations=tr)


def retarget_scale(source: Skeleton, target: Skeleton) -> float:
    """Root-path scale for :func:`retarget`: target leg length over source leg length
    (rest-pose heights if either skeleton has no recognisable legs)."""
    if source is target:
        return 1.0
    a, b = leg_length(source), leg_length(target)
    if a and b:
        return b / a
    ha, hb = source.height(), target.height()
    return hb / ha if ha > 0 and hb > 0 else 1.0
