"""How each bone of a skeleton is drawn: capsule radius, colour and shadow.

* :class:`BoneStyle` -- one drawable bone;
* :func:`bone_styles` -- the styles of a whole skeleton, guessed from its rest pose
  (spine, legs, arms, head; small extremities merged into one capsule).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..motion.skeleton import Skeleton

__all__ = ["BoneStyle", "bone_styles"]

# Figure colours (sRGB 0-255).
_SHIRT = (214, 74, 64)
_SKIN = (232, 190, 156)
_TROUSERS = (52, 72, 136)
_SHOES = (44, 44, 52)

@dataclass(frozen=True)
class BoneStyle:
    """How one bone is drawn.

    Attributes
    ----------
    parent, child : int
        Joint indices of the bone's two ends.
    radius : float
        Capsule radius in metres.
    colour : tuple of float
        Base colour, sRGB 0-255.
    shrink : float
        Fraction by which both ends are pulled towards the middle (a head is a
        near-sphere around its bone).
    shadow : bool
        Whether the bone casts a shadow (tiny finger bones do not).
    """

    parent: int
    child: int
    radius: float
    colour: tuple[float, float, float]
    shrink: float = 0.0
    shadow: bool = True

def _tint(colour: tuple[int, int, int], k: float) -> tuple[float, float, float]:
    return tuple(float(min(255.0, c * k)) for c in colour)  # type: ignore[return-value]


def bone_styles(skeleton: Skeleton) -> list[BoneStyle]:
    """Radius and colour of every drawable bone of ``skeleton``, from its rest pose.

    The spine chain is the path from the root to the highest end site; other chains
    hanging off it are legs (they reach below the root) or arms. Radii taper along
    each limb; the top bone of the spine is the head. Works for any hierarchy (CMU,
    common BVH naming, or none), since it only looks at the geometry.

    Parameters
    ----------
    skeleton : Skeleton

    Returns
    -------
    list of BoneStyle
        One per bone with non-zero rest length, in joint order.
    """
    rest = skeleton.rest_positions()
    parents = skeleton.parents
    n = skeleton.n_joints
    if n < 2:
        return []
    height = skeleton.height()
    if not height > 0:
        height = float(np.ptp(rest, axis=0).max()) or 1.75
    s = height / 1.75
    floor_y = rest[:, 1].min()
    rel_y = (rest[:, 1] - floor_y) / height

    children: list[list[int]] = [[] for _ in range(n)]
    for j in range(1, n):
        children[int(parents[j])].append(j)
    leaves = [j for j in range(n) if not children[j]]
    top = max(leaves, key=lambda j: rest[j, 1])
    spine: list[int] = []
    j = top
    while j >= 0:
        spine.append(j)
        j = int(parents[j])
    spine_set = set(spine)

    # For each joint: the spine joint its limb hangs from, and the chain length to it.
    attach = np.full(n, -1)
    dist = np.zeros(n)
    for j in range(n):
        if j in spine_set:
            attach[j] = j
        else:
            p = int(parents[j])
            attach[j] = attach[p]
            dist[j] = dist[p] + float(np.linalg.norm(skeleton.offsets[j]))
    # Per limb (keyed by its first joint below the spine): length and lowest point.
    limb_of = np.full(n, -1)
    for j in range(n):
        if j in spine_set:
            continue
        p = int(parents[j])
        limb_of[j] = j if p in spine_set else limb_of[p]
    limb_len: dict[int, float] = {}
    limb_low: dict[int, float] = {}
    limb_x: dict[int, float] = {}
    for j in range(n):
        if limb_of[j] < 0:
            continue
        k = int(limb_of[j])
        limb_len[k] = max(limb_len.get(k, 0.0), dist[j])
        limb_low[k] = min(limb_low.get(k, np.inf), rest[j, 1])
        limb_x[k] = limb_x.get(k, 0.0) + rest[j, 0] - rest[0, 0]

    # Small extremities (a hand of five finger bones, say) become one capsule from the
    # extremity's root joint to its farthest descendant.
    descendants: list[list[int]] = [[] for _ in range(n)]
    for j in range(n - 1, 0, -1):
        p = int(parents[j])
        descendants[p].extend([j, *descendants[j]])
    merged: dict[int, int] = {}  # bone child joint -> replacement end joint
    skip: set[int] = set()
    for j in range(1, n):
        if j in spine_set or j in skip or not descendants[j] or len(children[j]) < 2:
            continue
        ext = np.linalg.norm(rest[descendants[j]] - rest[j], axis=1)
        if ext.max() <= 0.1 * height:
            far = descendants[j][int(np.argmax(ext))]
            merged[j] = far
            skip.update(descendants[j])

    # The head: the highest spine joint whose whole subtree (eyes, a head-top end
    # site...) stays within 0.085 of the height; drawn as one near-sphere from it to
    # its farthest descendant.
    head = int(parents[top]) if parents[top] >= 0 else top
    while parents[head] > 0:
        up = int(parents[head])
        ext = np.linalg.norm(rest[descendants[up]] - rest[up], axis=1).max()
        if ext > 0.085 * height:
            break
        head = up
    head_far = top
    if descendants[head]:
        ext = np.linalg.norm(rest[descendants[head]] - rest[head], axis=1)
        head_far = descendants[head][int(np.argmax(ext))]
        skip.update(descendants[head])

    pairs: list[tuple[int, int]] = []
    for j0 in range(1, n):
        if j0 in skip:
            continue
        pairs.append((int(parents[j0]), j0))
        if j0 in merged:
            pairs.append((j0, merged[j0]))
        if j0 == head and head_far != head:
            pairs.append((head, head_far))

    styles: list[BoneStyle] = []
    for p, j in pairs:
        length = float(np.linalg.norm(rest[j] - rest[p]))
        if length < 1e-3 * height:
            continue
        if p == head and j == head_far:
            styles.append(BoneStyle(p, j, 0.092 * s, _SKIN, shrink=0.42))
            continue
        if j in spine_set:
            if rel_y[p] > 0.8:
                styles.append(BoneStyle(p, j, 0.05 * s, _SKIN))
            else:
                styles.append(BoneStyle(p, j, 0.115 * s, _SHIRT))
            continue
        k = int(limb_of[j])
        frac = dist[p] / max(limb_len[k], 1e-9)
        side = 1.08 if limb_x[k] > 0 else 0.92
        is_leg = limb_low[k] < rest[0, 1] - 0.2 * height
        tiny = length < 0.05 * height
        if is_leg:
            radius = 0.074 * s * (1.0 - 0.45 * frac)
            colour = _SHOES if frac > 0.86 else _TROUSERS
        else:
            radius = 0.05 * s * (1.0 - 0.45 * frac)
            colour = _SKIN if frac > 0.45 else _SHIRT
        styles.append(BoneStyle(p, j, radius, _tint(colour, side), shadow=not tiny))
    return styles
