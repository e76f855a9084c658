"""Retargeting by joint name: a clip onto a skeleton with the same joints.

:func:`retarget` copies local rotations joint by joint (by name) and scales the root path
by :func:`retarget_scale` (the ratio of leg lengths, :func:`leg_length`);
:func:`retarget_incompatibility` says why two skeletons do not qualify (then
:func:`dancegraph.motion.retarget.retarget_semantic` is used instead).
"""

from __future__ import annotations

import numpy as np

from ..errors import LibraryError
from . import quat
from .joints import find_joints
from .skeleton import Motion, Skeleton

__all__ = ["retarget", "retarget_scale", "retarget_incompatibility", "leg_length"]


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
    lengths = []
    for hip, ankle in _leg_joints(skeleton):
        total, j = 0.0, ankle
        while j != hip and j > 0:
            total += float(np.linalg.norm(skeleton.offsets[j]))
            j = int(skeleton.parents[j])
        if j == hip and total > 0:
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


def retarget(motion: Motion, skeleton: Skeleton) -> Motion:
    """Put ``motion`` on ``skeleton``, a skeleton with the same joint names.

    Local joint rotations are copied joint by joint (by name) and the root path is
    scaled by the ratio of leg lengths (hip-to-ankle chain, :func:`leg_length`) of the
    target to the source, so steps keep their size relative to the body (a translation
    track moves to the joint of the same name, scaled alike). Without legs on either
    skeleton the ratio of rest-pose heights is used. Joints of the target
    missing from the source may only be end sites (they get identity rotations).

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
    index = {n: i for i, n in enumerate(src.names)}
    rot = quat.identity((motion.n_frames, skeleton.n_joints))
    ends = skeleton.end_sites
    tgt = [j for j, n in enumerate(skeleton.names) if not ends[j] and n in index]
    rot[:, tgt] = motion.rotations[:, [index[skeleton.names[j]] for j in tgt]]
    # A translation track moves with its joint, scaled like the root path.
    tindex = {skeleton.names[j]: j for j in range(skeleton.n_joints)}
    pairs = sorted((tindex[src.names[j]], k) for k, j in enumerate(motion.translation_joints)
                   if src.names[j] in tindex and tindex[src.names[j]] > 0)
    tr = (motion.translations[:, [k for _, k in pairs]] * ratio  # type: ignore[index]
          if pairs else None)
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
