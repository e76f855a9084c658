"""Unit and up axis of a motion file, from the motion itself.

Rules, first that decides wins (each result says which rule decided and why):

**Up axis** (Y or Z)

1. *standing frame*: over the clip, the head is highest and the feet lowest along
   the up axis: the axis (Y or Z) along which the vector from the feet to the head
   lies within about 45° (cosine > 0.7) in at least 3 frames of 4 (the dancer is
   upright for most of the clip);
2. *rest pose*: the axis the rest-pose vector from the feet to the hips lies along
   most (or, without feet, the axis along which the rest skeleton is tallest).

**Unit** (metres per file unit, snapped to :data:`UNITS`: metre, centimetre,
millimetre, inch and the CMU Acclaim unit 1/0.45 inch)

1. *standing frame*: the standing height (see :func:`standing_height_file`: the head
   top and the hip, knee and shoulder joints over the feet, against a human prior) of
   an upright clip;
2. *bone lengths*: thigh, shin, upper arm and forearm lengths against a human prior
   (thigh ≈ 0.245, shin ≈ 0.246, upper arm ≈ 0.186, forearm ≈ 0.146 of the
   stature), median of their estimates;
3. *rest pose*: the rest skeleton's vertical extent.

The unit chosen is the candidate that brings the estimated stature nearest to
1.7 m on a log scale.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .joints import map_roles
from .quat import to_matrix
from .skeleton import Motion

__all__ = ["UNITS", "UNIT_NAMES", "BONE_PRIOR", "Convention", "snap_unit", "detect",
           "standing_height", "standing_height_file", "JOINT_HEIGHT_PRIOR"]

UNITS = {"metre": 1.0, "centimetre": 0.01, "millimetre": 0.001, "inch": 0.0254,
         "acclaim": 0.0254 / 0.45}
UNIT_NAMES = {"m": "metre", "cm": "centimetre", "mm": "millimetre", "in": "inch",
              "inch": "inch", "cmu": "acclaim", "acclaim": "acclaim", "metre": "metre",
              "meter": "metre", "centimetre": "centimetre", "centimeter": "centimetre",
              "millimetre": "millimetre", "millimeter": "millimetre"}
"""Spellings accepted by ``--unit`` (besides a number of metres per file unit)."""

BONE_PRIOR = {("hip", "knee"): 0.245, ("knee", "ankle"): 0.246,
              ("shoulder", "elbow"): 0.186, ("elbow", "wrist"): 0.146}
"""Bone length (between the two roles) as a fraction of the stature."""

JOINT_HEIGHT_PRIOR = {"hip": 0.530, "knee": 0.285, "shoulder": 0.818}
"""Height of a standing person's hip, knee and shoulder joints as a fraction of the
stature (Drillis & Contini's segment proportions)."""

_TARGET = 1.7
_MAX_FRAMES = 100


@dataclass(frozen=True)
class Convention:
    """What :func:`detect` found.

    Attributes
    ----------
    up : str
        ``"y"`` or ``"z"``.
    up_rule : str
        ``"standing frame"``, ``"rest pose"`` or ``"given"``, then ``": "`` and why.
    unit : float
        Metres per file unit.
    unit_name : str
        A key of :data:`UNITS`, or ``"given"``.
    unit_rule : str
        ``"standing frame"``, ``"bone lengths"``, ``"rest pose"`` or ``"given"``, with why.
    height_file : float
        The stature estimate the unit was snapped from, file units (nan if given).
    """

    up: str
    up_rule: str
    unit: float
    unit_name: str
    unit_rule: str
    height_file: float


def snap_unit(height: float) -> tuple[str, float]:
    """The unit of :data:`UNITS` that makes ``height`` file units nearest 1.7 m.

    Examples
    --------
    >>> snap_unit(170.0), snap_unit(1.8)[1], snap_unit(68.0)[0]
    (('centimetre', 0.01), 1.0, 'inch')
    """
    if not height > 0 or not math.isfinite(height):
        return "metre", 1.0
    name = min(UNITS, key=lambda k: abs(math.log(height * UNITS[k] / _TARGET)))
    return name, UNITS[name]


def _axis(up: str) -> int:
    return 1 if up == "y" else 2


def _groups(motion: Motion) -> tuple[list[int], list[int], dict[str, int]]:
    """Head-group joints (head and everything below it) and foot-group joints."""
    sk = motion.skeleton
    roles = map_roles(sk).joints
    below: dict[int, list[int]] = {}

    def subtree(j: int) -> list[int]:
        if j not in below:
            out = [j]
            for c in sk.children(j):
                out.extend(subtree(c))
            below[j] = out
        return below[j]

    head = subtree(roles["head"]) if "head" in roles else []
    feet: list[int] = []
    for side in ("left", "right"):
        for part in ("ankle", "toe"):
            j = roles.get(f"{side}_{part}")
            if j is not None:
                feet.extend(subtree(j))
    return head, sorted(set(feet)), roles


def _positions(motion: Motion) -> np.ndarray:
    """World joint positions ``[F, J, 3]`` by rotation matrices: the same as
    :func:`~dancegraph.motion.kinematics.forward_kinematics` to rounding, but with less
    per-joint overhead (a detection looks at a few frames of every clip it reads)."""
    sk = motion.skeleton
    n, j_count = motion.n_frames, sk.n_joints
    r = to_matrix(motion.rotations)                  # [F, J, 3, 3]
    off = motion.local_offsets() if motion.translation_joints else None
    g = np.empty_like(r)
    pos = np.empty((n, j_count, 3))
    g[:, 0] = r[:, 0]
    pos[:, 0] = motion.root_positions
    parents = sk.parents
    for j in range(1, j_count):
        p = parents[j]
        o = sk.offsets[j] if off is None else off[:, j]
        pos[:, j] = pos[:, p] + (g[:, p] @ o[..., None])[..., 0] if off is not None \
            else pos[:, p] + g[:, p] @ o
        g[:, j] = g[:, p] @ r[:, j]
    return pos


def _frames(motion: Motion) -> np.ndarray:
    """Up to ``_MAX_FRAMES`` evenly spread finite frames."""
    ok = np.flatnonzero(np.isfinite(motion.root_positions).all(axis=1)
                        & np.isfinite(motion.rotations).all(axis=(1, 2)))
    if motion.translations is not None and len(ok):
        ok = ok[np.isfinite(motion.translations[ok]).all(axis=(1, 2))]
    if len(ok) == 0:
        return ok
    pick = np.unique(np.linspace(0, len(ok) - 1, min(len(ok), _MAX_FRAMES)).round())
    return ok[pick.astype(np.int64)]


def standing_height_file(motion: Motion, up: str, pos: np.ndarray | None = None,
                         groups: tuple[list[int], list[int], dict[str, int]] | None = None
                         ) -> float | None:
    """Standing height (stature) in the motion's own units along ``up``; None without
    a head and feet.

    The floor of each frame is the lowest joint of the feet (ankles, toes and below).
    Heights above the floor are 90th percentiles over the clip. When the head group (the
    head joint and everything below it) rises more than 6% of the stature above the head
    joint (a head end site at the crown), the stature is the top of the head. Many
    skeletons end at a head joint at the top of the neck, or at the eyes; then the
    stature is the median of the hip, knee and shoulder joints' heights divided by their
    share of the stature (:data:`JOINT_HEIGHT_PRIOR`).
    """

    head, feet, roles = _groups(motion) if groups is None else groups
    if not head or not feet or motion.n_frames == 0:
        return None
    if pos is None:
        idx = _frames(motion)
        if len(idx) == 0:
            return None
        pos = _positions(motion[idx])  # type: ignore[assignment]
    a = _axis(up)
    floor = pos[:, feet, a].min(axis=1)
    ests = []
    for part, frac in JOINT_HEIGHT_PRIOR.items():
        js = [roles[f"{side}_{part}"] for side in ("left", "right")
              if f"{side}_{part}" in roles]
        if js:
            h = float(np.percentile(pos[:, js, a].mean(axis=1) - floor, 90)) / frac
            if h > 0:
                ests.append(h)
    top = float(np.percentile(pos[:, head, a].max(axis=1) - floor, 90))
    above = float(np.percentile(pos[:, head, a].max(axis=1) - pos[:, roles["head"], a], 50))
    if not ests or above > 0.06 * float(np.median(ests)):
        h = top   # a real head top (an end site a head's length above the head joint)
    else:
        h = float(np.median(ests))
    return h if h > 0 else None


def standing_height(motion: Motion) -> float | None:
    """Standing height of a loaded (Y-up, metres) motion, metres; None without roles."""
    return standing_height_file(motion, "y")


def _bone_height(motion: Motion, roles: dict[str, int]) -> float | None:
    sk = motion.skeleton
    ests = []
    for (a, b), frac in BONE_PRIOR.items():
        for side in ("left", "right"):
            ja, jb = roles.get(f"{side}_{a}"), roles.get(f"{side}_{b}")
            if ja is None or jb is None:
                continue
            total, j = 0.0, jb
            while j != ja and j > 0:
                total += float(np.linalg.norm(sk.offsets[j]))
                j = int(sk.parents[j])
            if j == ja and total > 0:
                ests.append(total / frac)
    return float(np.median(ests)) if ests else None


def detect(motion: Motion, *, up: str | None = None, unit: float | None = None
           ) -> Convention:
    """Up axis and unit of ``motion``, a clip read in its file's own units and axes.

    Parameters
    ----------
    motion : Motion
        As read from the file: file units, the file's axes (not converted).
    up : {"y", "z"}, optional
        Given up axis (then ``up_rule`` is ``"given"``).
    unit : float, optional
        Given metres per file unit.

    Returns
    -------
    Convention
    """
    sk = motion.skeleton
    head, feet, roles = _groups(motion)
    pos = None
    idx = _frames(motion)
    if head and feet and len(idx):
        pos = _positions(motion[idx])
    up_rule = "given: --up/up="
    upright = False
    if up is None and pos is not None:
        # The head-to-feet vector per frame; upright along an axis when it lies within
        # ~45 degrees of it in at least 3 frames of 4.
        v = pos[:, roles["head"]] - pos[:, feet].mean(axis=1)
        norm = np.linalg.norm(v, axis=1)
        ok = norm > 0
        share = {ax: float(np.mean(v[ok, _axis(ax)] > 0.7 * norm[ok])) if ok.any() else 0.0
                 for ax in ("y", "z")}
        best = max(share, key=lambda k: share[k])
        if share[best] >= 0.75:
            up, upright = best, True
            up_rule = (f"standing frame: the head is above the feet along {best.upper()} "
                       f"in {100 * share[best]:.0f}% of the frames")
        else:
            up_rule = (f"rest pose: the clip does not stand upright along Y or Z (head above "
                       f"the feet in {100 * share['y']:.0f}% / {100 * share['z']:.0f}% of "
                       "the frames)")
    elif up is None:
        up_rule = "rest pose: no head or feet found"
    if up is None:
        rest = sk.rest_positions()
        hips = roles.get("hips", 0)
        if feet and hips not in feet:
            dv = rest[hips] - rest[feet].mean(axis=0)
            up = "z" if abs(dv[2]) > abs(dv[1]) else "y"
            up_rule += "; the rest pose's feet-to-hips vector"
        else:
            ext = rest.max(axis=0) - rest.min(axis=0) if len(rest) else np.zeros(3)
            up = "z" if ext[2] > ext[1] else "y"
            up_rule += "; the rest pose's tallest axis"
    elif up is not None and not up_rule.startswith("standing") and pos is not None:
        v = pos[:, roles["head"]] - pos[:, feet].mean(axis=1)
        norm = np.linalg.norm(v, axis=1)
        upright = bool(np.mean(v[:, _axis(up)] > 0.7 * norm) >= 0.75)
    if unit is not None:
        return Convention(up, up_rule, float(unit), "given", "given: --unit/unit=",
                          float("nan"))
    height = None
    bones = _bone_height(motion, roles)
    if upright and pos is not None:
        height = standing_height_file(motion, up, pos, (head, feet, roles))
    if height is not None:
        name, u = snap_unit(height)
        rule = f"standing frame: standing height {height:.4g} file units"
        if bones is not None:
            bname, _ = snap_unit(bones)
            if bname != name:
                # An upright clip whose limbs disagree: trust the bones (a crouching clip)
                rule += f" gives {name}, but the limb bones ({bones:.4g}) give {bname}"
                name, u = bname, UNITS[bname]
                return Convention(up, up_rule, u, name, "bone lengths: " + rule, bones)
        return Convention(up, up_rule, u, name, rule + f" -> {name}", height)
    if bones is not None:
        name, u = snap_unit(bones)
        why = "the clip never stands upright" if pos is not None else "no head or feet"
        return Convention(up, up_rule, u, name,
                          f"bone lengths ({why}): stature {bones:.4g} file units from the "
                          f"thigh, shin and arm bones -> {name}", bones)
    rest = sk.rest_positions()
    h = float(np.ptp(rest[:, _axis(up)])) if len(rest) else 0.0
    name, u = snap_unit(h)
    return Convention(up, up_rule, u, name,
                      f"rest pose (no limbs found): rest height {h:.4g} file units -> {name}",
                      h)
