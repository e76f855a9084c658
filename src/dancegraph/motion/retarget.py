"""Retargeting by semantic joints: a clip of one skeleton onto another.

:func:`retarget_semantic` puts a motion on a target skeleton whose joints may have other
names, other rest poses (T-pose against A-pose, a rest pose lying along +X) and other
joints:

* both skeletons' humanoid roles are found (:func:`~dancegraph.motion.joints.map_roles`);
* each mapped target joint gets the *world* rotation of its source joint times a constant
  rest-pose correction ``C``: the rotation that best turns the target's rest-pose bones
  below the joint (towards the next mapped roles: the hips towards the spine and both
  thighs, the knee towards the ankle, ...) onto the source's (Kabsch, or the shortest
  arc for a single bone). A joint with no mapped bone below it (head, wrist, toe) keeps
  its parent role's correction;
* target joints with no role (extra spine joints, fingers, CMU's hip joints) copy the
  local rotation of the source joint of the same name, if there is one, and are held at
  rest (identity local rotation) otherwise; source joints with no role are dropped;
* the root path is the source's hips path scaled by the ratio of leg lengths
  (hip-to-ankle chains), so steps keep their size relative to the body;
* a translation track of the source (:class:`~dancegraph.motion.skeleton.Motion`) on the
  hips or a joint above them is already in that path; one on another joint moves to its
  counterpart (the target joint of its role, else of its name) as the target's rest
  offset plus the source's displacement from its own rest offset, turned from the
  source parent's world frame into the target parent's and scaled like the root path
  (exact when the rest poses agree). A track on a joint with no counterpart is refused
  (LibraryError), not dropped.
"""

from __future__ import annotations

import numpy as np

from ..errors import LibraryError
from . import quat
from .joints import HUMANOID_ROLES, map_roles
from .kinematics import forward_kinematics
from .retarget_byname import chain_length
from .skeleton import Motion, Skeleton

__all__ = ["retarget_semantic", "leg_length", "ROLE_TREE", "twist_means"]

ROLE_TREE: dict[str, tuple[str, ...]] = {
    "hips": ("spine", "left_hip", "right_hip"),
    "spine": ("chest",),
    "chest": ("neck", "left_clavicle", "right_clavicle"),
    "neck": ("head",),
    "head": (),
}
for _side in ("left", "right"):
    ROLE_TREE.update({
        f"{_side}_clavicle": (f"{_side}_shoulder",),
        f"{_side}_shoulder": (f"{_side}_elbow",),
        f"{_side}_elbow": (f"{_side}_wrist",),
        f"{_side}_wrist": (),
        f"{_side}_hip": (f"{_side}_knee",),
        f"{_side}_knee": (f"{_side}_ankle",),
        f"{_side}_ankle": (f"{_side}_toe",),
        f"{_side}_toe": (),
    })
_PARENT_ROLE = {c: p for p, cs in ROLE_TREE.items() for c in cs}


def leg_length(skeleton: Skeleton, roles: dict[str, int] | None = None) -> float | None:
    """Mean hip-to-ankle chain length of the rest pose (metres), or None without legs."""
    roles = map_roles(skeleton).joints if roles is None else roles
    pairs = [(roles.get(f"{side}_hip"), roles.get(f"{side}_ankle")) for side in ("left", "right")]
    pairs = [(h, a) for h, a in pairs if h is not None and a is not None]
    return chain_length(skeleton, pairs)


def _below(role: str, roles: dict[str, int]) -> list[str]:
    """The nearest mapped roles below ``role`` in the role tree."""
    out = []
    for c in ROLE_TREE[role]:
        if c in roles:
            out.append(c)
        else:
            out.extend(_below(c, roles))
    return out


def _align(src: np.ndarray, tgt: np.ndarray) -> np.ndarray:
    """Unit quaternion C with ``C · tgt[k] ≈ src[k]`` (directions; Kabsch / shortest arc)."""
    s = src / np.maximum(np.linalg.norm(src, axis=1, keepdims=True), 1e-12)
    t = tgt / np.maximum(np.linalg.norm(tgt, axis=1, keepdims=True), 1e-12)
    if len(s) == 1:
        a, b = t[0], s[0]
        c = float(a @ b)
        axis = np.cross(a, b)
        if c < -1 + 1e-9:
            perp = np.cross(a, [1.0, 0.0, 0.0])
            if np.linalg.norm(perp) < 1e-6:
                perp = np.cross(a, [0.0, 1.0, 0.0])
            perp /= np.linalg.norm(perp)
            return np.array([0.0, *perp])
        q = np.array([1.0 + c, *axis])
        return q / np.linalg.norm(q)
    h = t.T @ s
    u, _, vt = np.linalg.svd(h)
    d = np.sign(np.linalg.det(vt.T @ u.T)) or 1.0
    r = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return quat.qnormalize(quat.from_matrix(r))


def _axes(skeleton: Skeleton, roles: dict[str, int]) -> dict[int, np.ndarray]:
    """Per joint, the rest-pose bone axis its twist is measured about (unit vectors): the
    direction to the next mapped role below it when that is its child, else (no role
    below) to its largest child. Joints whose next role is further down get none."""
    rest = skeleton.rest_positions()
    out: dict[int, np.ndarray] = {}
    by_joint = {j: r for r, j in roles.items()}
    for j in range(1, skeleton.n_joints):
        r = by_joint.get(j)
        target = None
        if r is not None:
            kids = _below(r, roles) if r in ROLE_TREE else []
            if len(kids) == 1:
                if int(skeleton.parents[roles[kids[0]]]) != j:
                    continue      # a roll would move the next role through the joints between
                target = rest[roles[kids[0]]]
            elif kids:
                continue
        if target is None:
            ch = skeleton.children(j)
            if not ch:
                continue
            c = max(ch, key=lambda c: float(np.linalg.norm(skeleton.offsets[c])))
            target = rest[c]
        d = target - rest[j]
        if np.linalg.norm(d) > 1e-9:
            out[j] = d / np.linalg.norm(d)
    return out


def _twist(q: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """Twist angle (radians) of ``q`` (``[F, 4]``) about ``axis`` (``q = swing · twist``)."""
    q = np.where((q[:, :1] < 0), -q, q)
    return 2.0 * np.arctan2(q[:, 1:] @ axis, q[:, 0])


def _circmean(a: np.ndarray) -> float:
    return float(np.arctan2(np.sin(a).mean(), np.cos(a).mean())) if len(a) else 0.0


def twist_means(motions: list[Motion], skeleton: Skeleton) -> dict[int, float]:
    """Per joint of ``skeleton``, the circular mean twist (radians) of its local rotations
    about its bone axis over ``motions`` (clips on ``skeleton``): what
    :func:`retarget_semantic` matches so that blends between native and retargeted clips
    slerp between rotations of the same twist convention."""
    axes = _axes(skeleton, map_roles(skeleton).joints)
    out = {}
    for j, a in axes.items():
        angles = np.concatenate([_twist(m.rotations[:, j], a) for m in motions]) \
            if motions else np.zeros(0)
        out[j] = _circmean(angles)
    return out


def retarget_semantic(motion: Motion, skeleton: Skeleton, *,
                      twist: dict[int, float] | None = None) -> Motion:
    """Put ``motion`` on ``skeleton`` by semantic joints (see the module docstring).

    Parameters
    ----------
    motion : Motion
    skeleton : Skeleton
        The target; its humanoid roles must include the hips.
    twist : dict of int to float, optional
        Per target joint, the mean twist (radians) about its bone axis of the target's
        own clips (:func:`twist_means`). A joint whose correction comes from a single bone
        (the limbs, neck, head) gets the constant twist about that bone that makes its
        retargeted local rotations' mean twist equal this (0 when not given): rest poses
        fix a bone's direction, not its roll, and matching it keeps blends between native
        and retargeted clips from swinging a limb.

    Returns
    -------
    Motion
        On ``skeleton``; same fps, frames and name; the source's translation tracks
        below the hips on their counterparts.

    Raises
    ------
    LibraryError
        A translation track on a source joint with no counterpart on ``skeleton``.

    Examples
    --------
    >>> ref = read_asf("60.asf").skeleton                       # doctest: +SKIP
    >>> m = retarget_semantic(read_bvh("bandai_walk.bvh"), ref)  # doctest: +SKIP
    """
    src = motion.skeleton
    rs, rt = map_roles(src).joints, map_roles(skeleton).joints
    shared = {r for r in HUMANOID_ROLES if r in rs and r in rt}
    shared.add("hips")
    rs = {r: rs.get(r, 0) for r in shared}
    rt = {r: rt.get(r, 0) for r in shared}
    rest_s, rest_t = src.rest_positions(), skeleton.rest_positions()
    corr: dict[str, np.ndarray] = {}
    full: set[str] = set()           # corrections fixed by two or more bones (no roll)
    order = [r for r in HUMANOID_ROLES if r in shared]
    for r in order:                       # parents before children in HUMANOID_ROLES
        kids = _below(r, rs)
        if kids:
            vs = np.array([rest_s[rs[k]] - rest_s[rs[r]] for k in kids])
            vt = np.array([rest_t[rt[k]] - rest_t[rt[r]] for k in kids])
            good = (np.linalg.norm(vs, axis=1) > 1e-9) & (np.linalg.norm(vt, axis=1) > 1e-9)
            if good.any():
                corr[r] = _align(vs[good], vt[good])
                if good.sum() >= 2:
                    full.add(r)
                continue
        p = _PARENT_ROLE.get(r)
        while p is not None and p not in corr:
            p = _PARENT_ROLE.get(p)
        corr[r] = corr[p] if p is not None else quat.identity()
    n = motion.n_frames
    pos_s, g_s = forward_kinematics(motion, return_rotations=True)  # type: ignore[misc]
    g_t = np.empty((n, skeleton.n_joints, 4))
    by_joint = {rt[r]: r for r in order}
    src_index = {name: k for k, name in enumerate(src.names)}
    parents = skeleton.parents
    local = quat.identity((n, skeleton.n_joints))
    axes = _axes(skeleton, rt)
    for j in range(skeleton.n_joints):
        r = by_joint.get(j)
        if r is not None:
            g_t[:, j] = quat.qmul(g_s[:, rs[r]], np.broadcast_to(corr[r], (n, 4)))
            if j == 0:
                local[:, 0] = g_t[:, 0]
            else:
                local[:, j] = quat.qmul(quat.qconj(g_t[:, parents[j]]), g_t[:, j])
                if r not in full and j in axes and n:
                    psi = (twist or {}).get(j, 0.0) - _circmean(_twist(local[:, j], axes[j]))
                    roll = quat.from_axis_angle(axes[j], np.array(psi))
                    g_t[:, j] = quat.qmul(g_t[:, j], np.broadcast_to(roll, (n, 4)))
                    local[:, j] = quat.qmul(local[:, j], np.broadcast_to(roll, (n, 4)))
        elif skeleton.names[j] in src_index and j > 0:
            # an unmapped joint both skeletons have (CMU's upperback, fingers): copied
            local[:, j] = motion.rotations[:, src_index[skeleton.names[j]]]
            g_t[:, j] = quat.qmul(g_t[:, parents[j]], local[:, j])
        else:
            g_t[:, j] = g_t[:, parents[j]] if j > 0 else quat.identity((n,))
    local = quat.qnormalize(local)
    ls, lt = leg_length(src, rs), leg_length(skeleton, rt)
    if ls and lt:
        scale = lt / ls
    else:
        hs, ht = src.height(), skeleton.height()
        scale = ht / hs if hs > 0 and ht > 0 else 1.0
    root = pos_s[:, rs["hips"]] * scale
    if rt["hips"] != 0:       # a target root above its hips: keep the hips on the path
        root = root - quat.qrot(g_t[:, 0], rest_t[rt["hips"]])
    tj, tr = _carry_tracks(motion, skeleton, rs, rt, g_s, g_t, scale)
    return Motion(skeleton=skeleton, fps=motion.fps, root_positions=root, rotations=local,
                  name=motion.name, translation_joints=tj, translations=tr)


def _carry_tracks(motion: Motion, skeleton: Skeleton, rs: dict[str, int], rt: dict[str, int],
                  g_s: np.ndarray, g_t: np.ndarray, scale: float
                  ) -> tuple[tuple[int, ...], np.ndarray | None]:
    """The source's translation tracks on the target (see the module docstring)."""
    if not motion.translation_joints:
        return (), None
    src = motion.skeleton
    above_hips = set()
    j = rs["hips"]
    while j >= 0:
        above_hips.add(j)
        j = int(src.parents[j])
    role_of = {v: r for r, v in rs.items()}
    t_index = {n: k for k, n in enumerate(skeleton.names)}
    out: dict[int, np.ndarray] = {}
    for k, s in enumerate(motion.translation_joints):
        if s in above_hips:
            continue                               # in the root path already
        r = role_of.get(s)
        j = rt[r] if r is not None else t_index.get(src.names[s], -1)
        if j <= 0 or j in out:
            raise LibraryError(f"{motion.name or 'motion'}: the translation track of joint "
                               f"{src.names[s]!r} has no counterpart on the reference "
                               "skeleton (no joint of its role or name)")
        # the displacement from the source's rest offset, in the world, then in the
        # target parent's frame, scaled like the root path
        d = quat.qrot(g_s[:, src.parents[s]], motion.translations[:, k] - src.offsets[s])
        out[j] = skeleton.offsets[j] + scale * quat.qrot(
            quat.qconj(g_t[:, skeleton.parents[j]]), d)
    if not out:
        return (), None
    joints = tuple(sorted(out))
    return joints, np.stack([out[j] for j in joints], axis=1)
