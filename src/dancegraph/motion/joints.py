"""Semantic joints of a humanoid skeleton: by name for the common exporters, else by topology.

The humanoid role set (:data:`HUMANOID_ROLES`, 21 roles)::

    hips, spine, chest, neck, head,
    left_/right_ clavicle, shoulder, elbow, wrist, hip, knee, ankle, toe

``shoulder`` is the upper-arm joint (the shoulder's ball joint), ``clavicle`` the
shoulder girdle before it; ``hip`` is the thigh joint. A role names the joint whose
*position* is that anatomical point (``left_knee`` is the joint at the knee, whose
offset is the thigh bone).

Names are matched case-insensitively, ignoring a namespace prefix before ``:``
(``mixamorig:``) and the characters ``_``, ``-``, ``.`` and spaces; sides may be
spelled ``Left``/``L`` as a prefix or a suffix (``LeftUpLeg``, ``lThigh``,
``UpperLeg_L``, ``thigh_l``). Name tables cover CMU ASF (``lfemur``, ``ltibia``,
``lfoot``, ``ltoes``, ``lhumerus``, ``lradius``, ``lwrist``, ``thorax``) and its BVH
conversions (``LeftUpLeg``, ``LowerBack``, ``Spine1``), Mixamo (``mixamorig:LeftArm``),
DAZ (``lThigh``, ``lShin``, ``lShldr``, ``lCollar``, ``abdomen``), Bandai Namco
(``UpperLeg_L``, ``LowerArm_R``, ``Toes_L``), MotionBuilder / HumanIK
(``LeftUpLeg``, ``LeftForeArm``, ``LeftToeBase``), Unreal (``thigh_l``, ``calf_l``,
``ball_l``, ``upperarm_l``, ``spine_01``, ``neck_01``) and Unity humanoid names
(``LeftUpperLeg``, ``LeftLowerArm``, ``UpperChest``).

Roles no name matches are found from the topology: the hips are the first joint from the
root with three or more branches; of its branches the one with the most end points is the
spine, the two others the legs; along the spine the first joint with three branches is the
chest, its two largest branches the arms and the remaining one the neck and head; along a
leg the two longest consecutive bones are the thigh and the shin (so the knee and ankle),
along an arm the upper arm and forearm. Left is ``up × forward`` of the rest pose (up from
the hips to the chest, forward from the ankles to the toes).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

from .skeleton import Skeleton

__all__ = ["find_joints", "map_roles", "RoleMap", "ROLES", "HUMANOID_ROLES"]

ROLES = ("hips", "left_hip", "right_hip", "left_knee", "right_knee", "left_ankle",
         "right_ankle", "left_toe", "right_toe", "head", "left_hand", "right_hand")
"""The roles :func:`find_joints` returns (its historical set; ``*_hand`` is the wrist)."""

_SIDED_PARTS = ("clavicle", "shoulder", "elbow", "wrist", "hip", "knee", "ankle", "toe")
HUMANOID_ROLES = ("hips", "spine", "chest", "neck", "head") + tuple(
    f"{side}_{part}" for part in _SIDED_PARTS for side in ("left", "right"))
"""The humanoid role set of :func:`map_roles` (21 roles)."""

# --- find_joints' own tables (kept exactly: CMU results must not change) ------------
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

# --- the humanoid name tables: bases, each tried with every side spelling -----------
_CENTRE_NAMES: dict[str, tuple[str, ...]] = {
    "hips": ("hips", "hip", "pelvis", "root"),
    "spine": ("spine", "spine01", "abdomenlower", "abdomen", "lowerback", "abdomen1",
              "spine1", "torso"),
    "chest": ("upperchest", "chest", "chestupper", "thorax", "spine2", "spine03", "spine3",
              "chestlower", "upperback", "spine02", "abdomen2"),
    "neck": ("neck", "neck01", "necklower", "lowerneck", "neck1"),
    "head": ("head",),
}
_SIDED_NAMES: dict[str, tuple[str, ...]] = {
    "clavicle": ("clavicle", "collar", "shoulder"),
    "shoulder": ("arm", "upperarm", "humerus", "shldr", "shldrbend", "uparm"),
    "elbow": ("forearm", "lowerarm", "radius", "forearmbend", "elbow"),
    "wrist": ("wrist", "hand"),
    "hip": ("upleg", "upperleg", "femur", "thigh", "thighbend"),
    "knee": ("leg", "lowerleg", "tibia", "shin", "calf", "knee"),
    "ankle": ("foot", "ankle"),
    "toe": ("toebase", "toes", "toe", "ball"),
}
_SIDE_FORMS = {"left": ("left{b}", "l{b}", "{b}left", "{b}l", "lft{b}"),
               "right": ("right{b}", "r{b}", "{b}right", "{b}r", "rgt{b}")}


def _norm(name: str) -> str:
    base = name.rsplit(":", 1)[-1].lower()
    return re.sub(r"[\s_.\-]", "", base)


def find_joints(skeleton: Skeleton) -> dict[str, int]:
    """Map the feet, legs, head and hands to joint indices.

    Parameters
    ----------
    skeleton : Skeleton

    Returns
    -------
    dict of str to int
        Keys among :data:`ROLES` (``hips``, ``left_hip`` … ``right_toe``, ``head``,
        ``left_hand``, ``right_hand``); roles that cannot be found are absent. Names are
        matched first (as they always were); roles no name matches come from
        :func:`map_roles` (``*_hand`` from its wrist), so an unnamed humanoid still has
        legs. ``hips`` falls back to the root joint (index 0); a missing toe falls back
        to the ankle's only child when that is an end site (DAZ ``lFoot`` → its End Site).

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
    missing = [r for r in ROLES if r not in out]
    if missing and skeleton.n_joints:
        full = map_roles(skeleton).joints
        for r in missing:
            src = r.replace("_hand", "_wrist")
            if src in full and full[src] not in out.values():
                out[r] = full[src]
    for side in ("left", "right"):
        ankle = out.get(f"{side}_ankle")
        if f"{side}_toe" not in out and ankle is not None:
            kids = skeleton.children(ankle)
            if len(kids) == 1 and not skeleton.children(kids[0]):
                out[f"{side}_toe"] = kids[0]  # e.g. DAZ lFoot -> its End Site
    return {r: out[r] for r in ROLES if r in out}


@dataclass(frozen=True)
class RoleMap:
    """The humanoid roles of a skeleton (see :func:`map_roles`).

    Attributes
    ----------
    joints : dict of str to int
        Role → joint index, for the roles found (keys among :data:`HUMANOID_ROLES`).
    how : dict of str to str
        Role → ``"name"`` or ``"topology"``: how it was found.
    names : tuple of str
        The skeleton's joint names (for :meth:`describe`).
    """

    joints: dict[str, int]
    how: dict[str, str]
    names: tuple[str, ...]

    @property
    def missing(self) -> list[str]:
        """Roles not found."""
        return [r for r in HUMANOID_ROLES if r not in self.joints]

    def describe(self) -> dict[str, str]:
        """Role → ``"joint name (name|topology)"``, in role order (JSON-ready)."""
        return {r: f"{self.names[self.joints[r]]} ({self.how[r]})" for r in HUMANOID_ROLES
                if r in self.joints}


def _name_roles(skeleton: Skeleton) -> dict[str, int]:
    index: dict[str, int] = {}
    for j, n in enumerate(skeleton.names):
        index.setdefault(_norm(n), j)
    out: dict[str, int] = {}
    used: set[int] = set()
    for role, cands in _CENTRE_NAMES.items():
        for c in cands:
            j = index.get(c)
            if j is not None and j not in used:
                out[role] = j
                used.add(j)
                break
    for part, bases in _SIDED_NAMES.items():
        for side, forms in _SIDE_FORMS.items():
            hit = None
            for b in bases:
                for f in forms:
                    j = index.get(f.format(b=b))
                    if j is not None and j not in used:
                        hit = j
                        break
                if hit is not None:
                    break
            if hit is not None:
                out[f"{side}_{part}"] = hit
                used.add(hit)
    return out


def _subtree_sizes(skeleton: Skeleton) -> tuple[np.ndarray, np.ndarray]:
    """Joints and leaves below (and including) each joint."""
    n = skeleton.n_joints
    size = np.ones(n, dtype=np.int64)
    leaves = np.zeros(n, dtype=np.int64)
    kids = np.zeros(n, dtype=np.int64)
    for j in range(1, n):
        kids[skeleton.parents[j]] += 1
    leaves[kids == 0] = 1
    for j in range(n - 1, 0, -1):
        p = skeleton.parents[j]
        size[p] += size[j]
        leaves[p] += leaves[j]
    return size, leaves


def _chain(skeleton: Skeleton, start: int, size: np.ndarray) -> list[int]:
    """``start`` and then, at each joint, its largest child, down to a leaf."""
    out = [start]
    while True:
        kids = skeleton.children(out[-1])
        if not kids:
            return out
        out.append(max(kids, key=lambda c: (size[c], -c)))


def _long_pair(skeleton: Skeleton, chain: list[int]) -> int | None:
    """Index ``k`` in ``chain`` maximising the bone lengths of chain[k] and chain[k+1]."""
    if len(chain) < 2:
        return None
    lengths = np.linalg.norm(skeleton.offsets[chain], axis=1)
    pair = lengths[:-1] + lengths[1:]
    if not np.any(pair > 0):
        return None
    return int(np.argmax(pair))


def _topology_roles(skeleton: Skeleton) -> dict[str, int]:
    n = skeleton.n_joints
    if n < 8:
        return {}
    size, leaves = _subtree_sizes(skeleton)
    # The pelvis: the first joint from the root with >= 3 branches.
    hips = 0
    while True:
        kids = skeleton.children(hips)
        if len(kids) >= 3 or not kids:
            break
        hips = max(kids, key=lambda c: size[c])
    kids = skeleton.children(hips)
    if len(kids) < 3:
        return {}
    kids = sorted(kids, key=lambda c: (-leaves[c], -size[c], c))
    spine_root, legs = kids[0], sorted(kids[1:], key=lambda c: (-size[c], c))[:2]
    out: dict[str, int] = {"hips": hips}
    # Spine: walk to the first joint with >= 3 branches (the chest).
    chest = spine_root
    path = [spine_root]
    while len(skeleton.children(chest)) < 3:
        ck = skeleton.children(chest)
        if not ck:
            chest = -1
            break
        chest = max(ck, key=lambda c: (leaves[c], size[c]))
        path.append(chest)
    rest = skeleton.rest_positions()
    arm_pair: list[int] = []
    if chest > 0:
        out["chest"] = chest
        if len(path) >= 2:
            out["spine"] = path[0]
        ck = sorted(skeleton.children(chest), key=lambda c: (-size[c], c))
        arm_pair = ck[:2]
        head_branch = ck[2]
        hchain = [j for j in _chain(skeleton, head_branch, size) if skeleton.children(j)]
        if hchain:
            out["head"] = hchain[-1]
            if len(hchain) >= 2:
                out["neck"] = hchain[0]
    # Left: up x forward of the rest pose.
    up = rest[chest] - rest[hips] if chest > 0 else np.array([0.0, 1.0, 0.0])
    up = up / np.linalg.norm(up) if np.linalg.norm(up) > 0 else np.array([0.0, 1.0, 0.0])

    def limb(start: int, parts: tuple[str, str, str, str]) -> dict[str, int]:
        ch = _chain(skeleton, start, size)
        k = _long_pair(skeleton, ch)
        res: dict[str, int] = {}
        if k is None or k == 0:
            return res
        # ch[k] is at the end of the first long bone, ch[k+1] at the end of the second
        res[parts[2]] = ch[k]
        res[parts[3]] = ch[k + 1]
        res[parts[1]] = ch[k - 1]
        if k >= 2:
            res[parts[0]] = ch[k - 2]
        if k + 2 < len(ch):
            res["next"] = ch[k + 2]
        return res

    leg_roles = [limb(c, ("pre", "hip", "knee", "ankle")) for c in legs]
    fwd = np.zeros(3)
    for lr in leg_roles:
        if "ankle" in lr and "next" in lr:
            fwd += rest[lr["next"]] - rest[lr["ankle"]]
    fwd -= up * float(fwd @ up)
    if np.linalg.norm(fwd) < 1e-9:
        fwd = np.array([0.0, 0.0, 1.0]) - up * up[2]
        if np.linalg.norm(fwd) < 1e-9:
            fwd = np.array([1.0, 0.0, 0.0])
    left_dir = np.cross(up, fwd / np.linalg.norm(fwd))

    def assign(pair_roles: list[dict[str, int]], starts: list[int], mapping: dict[str, str]
               ) -> None:
        if len(pair_roles) != 2:
            return
        d = rest[starts[0]] - rest[starts[1]]
        sides = ("left", "right") if float(d @ left_dir) >= 0 else ("right", "left")
        for side, roles in zip(sides, pair_roles, strict=True):
            for part, role in mapping.items():
                if part in roles:
                    out[f"{side}_{role}"] = roles[part]

    leg_starts = [lr.get("hip", c) for lr, c in zip(leg_roles, legs, strict=True)]
    assign(leg_roles, leg_starts, {"hip": "hip", "knee": "knee", "ankle": "ankle",
                                   "next": "toe"})
    if len(arm_pair) == 2:
        arm_roles = [limb(c, ("clavicle", "shoulder", "elbow", "wrist")) for c in arm_pair]
        for ar in arm_roles:
            if ar.get("clavicle") == chest:
                ar.pop("clavicle")
        starts = [ar.get("shoulder", c) for ar, c in zip(arm_roles, arm_pair, strict=True)]
        assign(arm_roles, starts, {"clavicle": "clavicle", "shoulder": "shoulder",
                                   "elbow": "elbow", "wrist": "wrist"})
    return out


def map_roles(skeleton: Skeleton) -> RoleMap:
    """Find the humanoid roles of ``skeleton``: by name, then by topology.

    Parameters
    ----------
    skeleton : Skeleton

    Returns
    -------
    RoleMap
        ``joints`` (role → index) and ``how`` (``"name"`` or ``"topology"``) for each
        role of :data:`HUMANOID_ROLES` found. A role is taken from the topology only when
        no name matches it and the topology's joint is not already another role's.

    Examples
    --------
    >>> rm = map_roles(load_motion("05_02.amc").skeleton)   # doctest: +SKIP
    >>> rm.describe()["left_knee"]                          # doctest: +SKIP
    'ltibia (name)'
    """
    named = _name_roles(skeleton)
    how = {r: "name" for r in named}
    joints = dict(named)
    if len(named) < len(HUMANOID_ROLES):
        topo = _topology_roles(skeleton)
        used = set(joints.values())
        for r in HUMANOID_ROLES:
            if r not in joints and r in topo and topo[r] not in used:
                joints[r] = topo[r]
                how[r] = "topology"
                used.add(topo[r])
    if skeleton.n_joints and "hips" not in joints:
        joints["hips"], how["hips"] = 0, "topology"
    order = {r: i for i, r in enumerate(HUMANOID_ROLES)}
    keys = sorted(joints, key=lambda r: order[r])
    return RoleMap(joints={r: joints[r] for r in keys}, how={r: how[r] for r in keys},
                   names=skeleton.names)
