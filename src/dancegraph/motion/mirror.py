"""Mirror a motion left to right: the performance as its reflection would dance it.

- :func:`mirror_pairs`: each joint's counterpart on the other side (by name: ``left``/
  ``right``, ``l``/``r`` prefixes as in CMU's ``lfemur``, ``Left``/``Right``, ``_L``/``_R``
  suffixes; else by topology: a joint at the same depth whose rest position is the
  reflection of this one's). Joints on the mid-plane are their own counterparts.
- :func:`lateral_axis`: the skeleton's left-right axis (``x`` or ``z``), from the rest
  positions of the paired joints.
- :func:`mirror`: the reflected motion. With ``M`` the reflection of the lateral axis
  and ``σ`` the pairing, joint ``j`` of the result takes the local rotation of ``σ(j)``
  reflected (``q = (w, v) -> (w, -M v)``, i.e. ``M R M``) and the root position is
  reflected (``p -> M p``). Because both maps are involutions, ``mirror(mirror(m))``
  is ``m`` to rounding; when the skeleton is symmetric the world positions of the
  result are exactly ``M p_σ(j)``.
"""

from __future__ import annotations

import re

import numpy as np

from ..errors import InputError
from .skeleton import Motion, Skeleton

__all__ = ["mirror", "mirror_pairs", "lateral_axis"]

# (pattern template, one side, the other side): ``template.format(side)`` is searched
# for and replaced by the other side, both ways round.
_SIDE_RULES: tuple[tuple[str, str, str], ...] = (
    ("{}", "left", "right"), ("{}", "Left", "Right"), ("{}", "LEFT", "RIGHT"),
    (r"(?<=[_.\-:]){}(?=[_.\-]|$)", "L", "R"), (r"(?<=[_.\-:]){}(?=[_.\-]|$)", "l", "r"),
    (r"(?<=[a-z0-9]){}$", "L", "R"),
    (r"^{}(?=[a-zA-Z])", "l", "r"), (r"^{}(?=[a-zA-Z])", "L", "R"),
)


def _swaps(name: str) -> list[str]:
    """Names ``name`` could have on the other side (by the side rules, each way)."""
    out = []
    for template, a, b in _SIDE_RULES:
        for x, y in ((a, b), (b, a)):
            pat = template.format(x)
            if re.search(pat, name):
                out.append(re.sub(pat, y, name, count=1))
    return out


def lateral_axis(skeleton: Skeleton, pairs: np.ndarray | None = None) -> int:
    """The left-right axis of ``skeleton``'s rest pose: 0 (``x``) or 2 (``z``).

    The horizontal axis along which paired joints lie furthest apart.

    Raises
    ------
    InputError
        No joints are paired, so there is no left and right.
    """
    pairs = mirror_pairs(skeleton) if pairs is None else pairs
    rest = skeleton.rest_positions()
    sided = np.flatnonzero(pairs != np.arange(len(pairs)))
    if not len(sided):
        raise InputError("cannot mirror: the skeleton has no left and right joints")
    spread = np.abs(rest[sided] - rest[pairs[sided]]).sum(axis=0)
    return 0 if spread[0] >= spread[2] else 2


def mirror_pairs(skeleton: Skeleton) -> np.ndarray:
    """Each joint's counterpart on the other side (itself on the mid-plane).

    Raises
    ------
    InputError
        The pairing does not respect the hierarchy (a joint's counterpart is not the
        child of its parent's counterpart), so the skeleton cannot be mirrored.

    Examples
    --------
    >>> from dancegraph.examples import example_skeleton
    >>> sk = example_skeleton()
    >>> sk.names[mirror_pairs(sk)[sk.index("left_knee")]]
    'right_knee'
    """
    names = skeleton.names
    n = len(names)
    index = {nm: j for j, nm in enumerate(names)}
    pairs = np.full(n, -1, dtype=np.int64)
    for j, nm in enumerate(names):
        if pairs[j] >= 0:
            continue
        for other in _swaps(nm):
            k = index.get(other)
            if k is not None and k != j and pairs[k] < 0 and nm in _swaps(other):
                pairs[j], pairs[k] = k, j
                break
    _pair_by_topology(skeleton, pairs)
    bad = [names[j] for j in range(1, n)
           if pairs[skeleton.parents[j]] != skeleton.parents[pairs[j]]]
    if bad or pairs[0] != 0:
        raise InputError("cannot mirror: the left and right sides of the skeleton differ "
                         f"(joints {', '.join(bad[:4]) or names[0]})")
    return pairs


def _pair_by_topology(skeleton: Skeleton, pairs: np.ndarray) -> None:
    """Pair the joints the names left alone: children of counterpart parents whose rest
    offsets reflect each other (on either horizontal axis); the rest pair with
    themselves."""
    off = skeleton.offsets
    scale = max(skeleton.height(), 1e-9)
    for j in range(skeleton.n_joints):
        if pairs[j] >= 0:
            continue
        p = skeleton.parents[j]
        if p < 0:
            pairs[j] = j
            continue
        q = pairs[p] if pairs[p] >= 0 else p
        best, best_d = j, np.inf
        for k in skeleton.children(int(q)):
            if k == j or pairs[k] >= 0:
                continue
            for axis in (0, 2):
                m = off[k].copy()
                m[axis] = -m[axis]
                d = float(np.linalg.norm(m - off[j]))
                sided = q != p or abs(off[j, axis]) > 0.02 * scale
                if sided and d < min(best_d, 0.05 * scale):
                    best, best_d = k, d
        pairs[j] = best
        pairs[best] = j


def mirror(motion: Motion, *, axis: int | None = None) -> Motion:
    """The motion reflected left to right (same skeleton, same frames).

    Parameters
    ----------
    motion : Motion
    axis : int, optional
        The axis to reflect (0 = x, 2 = z); default :func:`lateral_axis`.

    Returns
    -------
    Motion
        Named ``<name>-mirror``; ``mirror(mirror(m))`` equals ``m`` to 1e-12.

    Raises
    ------
    InputError
        The skeleton has no left and right, its two sides differ in structure, or a
        joint without a counterpart lies off the mid-plane (a one-armed skeleton).

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> from dancegraph.motion.kinematics import forward_kinematics
    >>> m = example_motion()
    >>> back = mirror(mirror(m))
    >>> float(np.abs(back.rotations - m.rotations).max()) < 1e-12
    True
    >>> sk = m.skeleton
    >>> left, right = sk.index("left_wrist"), sk.index("right_wrist")
    >>> p, q = forward_kinematics(m), forward_kinematics(mirror(m))
    >>> bool(np.allclose(q[:, left] * [-1, 1, 1], p[:, right]))
    True
    """
    sk = motion.skeleton
    pairs = mirror_pairs(sk)
    if axis is None:
        axis = lateral_axis(sk, pairs)
    if axis not in (0, 2):
        raise InputError(f"mirror: axis must be 0 (x) or 2 (z), got {axis}")
    rest = sk.rest_positions()
    alone = np.flatnonzero(pairs == np.arange(sk.n_joints))
    off_plane = alone[np.abs(rest[alone, axis]) > 0.05 * max(sk.height(), 1e-9)]
    if len(off_plane):
        raise InputError("cannot mirror: joints without a counterpart lie off the "
                         f"mid-plane ({', '.join(sk.names[j] for j in off_plane[:4])})")
    flip = np.ones(3)
    flip[axis] = -1.0
    rot = motion.rotations[:, pairs].copy()
    # (w, v) -> (w, -M v): the rotation M R M of a reflection M.
    rot[..., 1:] *= -flip
    root = motion.root_positions * flip
    name = motion.name[:-7] if motion.name.endswith("-mirror") else f"{motion.name}-mirror"
    # a translation track moves to the joint's counterpart, reflected like the offsets
    own = {j: k for k, j in enumerate(motion.translation_joints)}
    tj = tuple(sorted({int(pairs[j]) for j in own}))
    tr = (np.stack([motion.translations[:, own[int(pairs[i])]] * flip  # type: ignore[index]
                    for i in tj], axis=1) if tj else None)
    return motion.with_arrays(root_positions=root, rotations=rot, name=name,
                              translation_joints=tj, translations=tr)
