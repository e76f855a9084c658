"""Find the semantic joints (hips, knees, ankles, toes, head, hands) of a skeleton by name.

Works for CMU/Acclaim names (``lfemur``, ``ltibia``, ``lfoot``, ``ltoes``), the common
BVH names (``Hips``, ``LeftUpLeg``, ``LeftLeg``, ``LeftFoot``, ``LeftToeBase``),
DAZ names (``hip``, ``lThigh``, ``lShin``, ``lFoot``, ``lToe``) and Mixamo-style
prefixed names (``mixamorig:LeftFoot``). Matching is case-insensitive and ignores a
namespace prefix before ``:`` and the characters ``_``, ``-``, ``.`` and spaces.
"""

from __future__ import annotations

import re

from .skeleton import Skeleton

__all__ = ["find_joints", "ROLES"]

# Candidate names per role, most specific first; ``{s}`` is the side spelled as
# "left"/"l" (or "right"/"r").
_SIDED: dict[str, tuple[str, ...]] = {
    "hip": ("{S}upleg", "{s}femur", "{s}thigh", "{S}thigh", "{S}hip", "{s}hip", "{S}upperleg",
            "{S}femur"),
    "knee": ("{S}leg", "{s}tibia", "{s}shin", "{S}shin", "{S}knee", "{s}knee", "{S}lowerleg",
             "{S}calf", "{s}calf", "{S}tibia"),
    "ankle": ("{s}foot", "{S}foot", "{S}ankle", "{s}ankle"),
    "toe": ("{S}toebase", "{s}toes", "{s}toe", "{S}toe", "{S}toes", "{s}toebase", "{S}ball",
            "{s}ball", "{S}footend"),
    "hand": ("{s}hand", "{S}hand", "{S}wrist", "{s}wrist"),
}
_CENTRE: dict[str, tuple[str, ...]] = {
    "hips": ("hips", "hip", "pelvis", "root"),
    "head": ("head",),
}
ROLES = ("hips", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
         "right_ankle", "left_toe", "right_toe", "head", "left_hand", "right_hand")


def _norm(name: str) -> str:
    base = name.rsplit(":", 1)[-1].lower()
    return re.sub(r"[\s_.\-]", "", base)


def find_joints(skeleton: Skeleton) -> dict[str, int]:
    """Map semantic roles to joint indices.

    Parameters
    ----------
    skeleton : Skeleton

    Returns
    -------
    dict of str to int
        Keys among ``hips``, ``left_hip``, ``right_hip``, ``left_knee``,
        ``right_knee``, ``left_ankle``, ``right_ankle``, ``left_toe``, ``right_toe``,
        ``head``, ``left_hand``, ``right_hand``; roles that cannot be found are absent.
        ``hips`` falls back to the root joint (index 0); a missing toe falls back to
        the ankle's only child when that is an end site (DAZ ``lFoot`` → its End Site).

    Examples
    --------
    >>> from dancegraph.examples import example_skeleton
    >>> roles = find_joints(example_skeleton())     # on CMU's skeleton: 'lfoot'
    >>> example_skeleton().names[roles["left_ankle"]], len(roles)
    ('left_ankle', 12)
    """
    index: dict[str, int] = {}
    for j, n in enumerate(skeleton.names):
        index.setdefault(_norm(n), j)
    out: dict[str, int] = {}
    for role, cands in _CENTRE.items():
        for c in cands:
            if c in index:
                out[role] = index[c]
                break
    if skeleton.n_joints:
        out.setdefault("hips", 0)
    for part, cands in _SIDED.items():
        for side, short in (("left", "l"), ("right", "r")):
            for c in cands:
                key = c.format(S=side, s=short)
                if key in index:
                    out[f"{side}_{part}"] = index[key]
                    break
    for side in ("left", "right"):
        ankle = out.get(f"{side}_ankle")
        if f"{side}_toe" not in out and ankle is not None:
            kids = skeleton.children(ankle)
            if len(kids) == 1 and not skeleton.children(kids[0]):
                out[f"{side}_toe"] = kids[0]  # e.g. DAZ lFoot -> its End Site
    return {r: out[r] for r in ROLES if r in out}
