"""The motion data model: :class:`Skeleton` and :class:`Motion`.

Arrays at the centre, few classes. Conventions used everywhere in dancegraph:

* Y is up, metres are the unit (readers convert on the way in).
* Rotations are local (parent-relative) unit quaternions, float64, **w first**.
* Joints are in topological order: ``parents[j] < j`` and ``parents[0] == -1``.
* A joint with no channels and no children is an *end site* (BVH ``End Site``):
  it has an offset but its rotation is always identity.
* ``Motion.root_positions`` is the world position of joint 0 in metres; the
  root's own offset is folded into it on load.
* A non-root joint whose local translation varies over the clip (a BVH joint with
  varying position channels) carries it in the optional, sparse *translation track*
  ``Motion.translations[:, k]`` for joint ``Motion.translation_joints[k]``: that
  joint's local offset per frame (metres, replacing ``skeleton.offsets[j]``). Most
  motions have none (``translation_joints == ()``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["Skeleton", "Motion"]


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint hierarchy.

    Parameters
    ----------
    names : tuple of str
        Joint names, unique.
    parents : ndarray of int, shape (J,)
        Parent index of each joint, -1 for the root; ``parents[j] < j``.
    offsets : ndarray of float64, shape (J, 3)
        Rest offset of each joint from its parent, in metres (Y up).
    channels : tuple of tuple of str
        Per joint, the BVH channel names in file order (``"Xposition"``,
        ``"Zrotation"``, ...), kept so that a written BVH has the layout it was
        read with. End sites have ``()``.
    unit : float
        Metres per unit of the file this skeleton came from (1.0 for metres).
    up : str
        The up axis of the source file (``"y"`` or ``"z"``); the library itself is Y up.
    unit_rule, up_rule : str
        How a reader decided the unit and the up axis, and why (empty when the format
        states them, as an ASF does).

    Examples
    --------
    >>> from dancegraph.examples import example_skeleton
    >>> sk = example_skeleton()
    >>> sk.index("left_knee"), [sk.names[c] for c in sk.children(sk.index("chest"))]
    (13, ['neck', 'left_shoulder', 'right_shoulder'])
    >>> round(sk.chain_length("left_ankle"), 3)           # hips to ankle, metres
    0.943
    >>> [sk.names[j] for j in np.flatnonzero(sk.end_sites)]
    ['head_end']
    """

    names: tuple[str, ...]
    parents: np.ndarray
    offsets: np.ndarray
    channels: tuple[tuple[str, ...], ...]
    unit: float = 1.0
    up: str = "y"
    unit_rule: str = ""
    up_rule: str = ""

    def __post_init__(self) -> None:
        parents = np.asarray(self.parents, dtype=np.int64)
        offsets = np.asarray(self.offsets, dtype=np.float64)
        object.__setattr__(self, "parents", parents)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "names", tuple(self.names))
        object.__setattr__(self, "channels", tuple(tuple(c) for c in self.channels))
        j = len(self.names)
        if parents.shape != (j,) or offsets.shape != (j, 3) or len(self.channels) != j:
            raise ValueError("Skeleton: names, parents, offsets and channels differ in length")
        if j and (parents[0] != -1 or np.any(parents[1:] >= np.arange(1, j))
                  or np.any(parents[1:] < 0)):
            raise ValueError("Skeleton: joints must be in topological order with one root")

    @property
    def n_joints(self) -> int:
        """Number of joints, end sites included."""
        return len(self.names)

    def index(self, name: str) -> int:
        """Index of the joint called ``name`` (KeyError if absent)."""
        try:
            return self.names.index(name)
        except ValueError:
            raise KeyError(name) from None

    def children(self, j: int) -> list[int]:
        """Indices of the children of joint ``j``."""
        return [int(c) for c in np.flatnonzero(self.parents == j)]

    @property
    def end_sites(self) -> np.ndarray:
        """Boolean mask of end-site joints (no channels, no children)."""
        has_child = np.zeros(self.n_joints, dtype=bool)
        has_child[self.parents[self.parents >= 0]] = True
        no_channels = np.array([len(c) == 0 for c in self.channels], dtype=bool)
        return no_channels & ~has_child

    def rest_positions(self) -> np.ndarray:
        """Global joint positions ``[J, 3]`` in the rest pose, root at the origin."""
        pos = np.zeros((self.n_joints, 3))
        for j in range(1, self.n_joints):
            pos[j] = pos[self.parents[j]] + self.offsets[j]
        return pos

    def height(self) -> float:
        """Vertical extent of the rest pose in metres (the skeleton's size)."""
        p = self.rest_positions()
        return float(p[:, 1].max() - p[:, 1].min()) if len(p) else 0.0

    def chain_length(self, joint: str | int) -> float:
        """Sum of bone lengths from the root down to ``joint`` (metres)."""
        j = self.index(joint) if isinstance(joint, str) else int(joint)
        total = 0.0
        while j > 0:
            total += float(np.linalg.norm(self.offsets[j]))
            j = int(self.parents[j])
        return total


@dataclass(frozen=True, eq=False)
class Motion:
    """A clip of motion on a :class:`Skeleton`.

    Parameters
    ----------
    skeleton : Skeleton
    fps : float
        Frames per second.
    root_positions : ndarray of float64, shape (F, 3)
        World position of the root joint, metres, Y up.
    rotations : ndarray of float64, shape (F, J, 4)
        Local joint rotations, unit quaternions, w first.
    name : str
        A label (the clip's file stem, for instance).
    translation_joints : tuple of int
        Joints (> 0, increasing) with a per-frame local translation; usually empty.
    translations : ndarray of float64, shape (F, K, 3), optional
        Local offsets of ``translation_joints`` per frame, metres, Y up (they replace
        ``skeleton.offsets`` of those joints). None when ``translation_joints`` is empty.

    Examples
    --------
    >>> from dancegraph.examples import example_motion
    >>> m = example_motion()
    >>> m.n_frames, m.skeleton.n_joints, m.rotations.shape
    (241, 20, (241, 20, 4))
    >>> clip = m[10:20]         # frames 10..19, same skeleton and fps
    >>> clip.n_frames, clip.fps, clip.skeleton is m.skeleton
    (10, 30.0, True)
    """

    skeleton: Skeleton
    fps: float
    root_positions: np.ndarray
    rotations: np.ndarray
    name: str = field(default="")
    translation_joints: tuple[int, ...] = ()
    translations: np.ndarray | None = None

    def __post_init__(self) -> None:
        rp = np.asarray(self.root_positions, dtype=np.float64)
        rot = np.asarray(self.rotations, dtype=np.float64)
        object.__setattr__(self, "root_positions", rp)
        object.__setattr__(self, "rotations", rot)
        object.__setattr__(self, "fps", float(self.fps))
        f = rp.shape[0] if rp.ndim == 2 else -1
        if rp.shape != (f, 3) or rot.shape != (f, self.skeleton.n_joints, 4):
            raise ValueError(
                f"Motion: root_positions {rp.shape} and rotations {rot.shape} do not fit "
                f"{self.skeleton.n_joints} joints"
            )
        if not self.fps > 0:
            raise ValueError("Motion: fps must be positive")
        tj = tuple(int(j) for j in self.translation_joints)
        object.__setattr__(self, "translation_joints", tj)
        if not tj:
            if self.translations is not None and np.asarray(self.translations).size:
                raise ValueError("Motion: translations given without translation_joints")
            object.__setattr__(self, "translations", None)
            return
        tr = np.asarray(self.translations, dtype=np.float64)
        object.__setattr__(self, "translations", tr)
        if tr.shape != (f, len(tj), 3):
            raise ValueError(f"Motion: translations {tr.shape} do not fit {f} frames and "
                             f"{len(tj)} translation joints (the track must be resampled "
                             "with the rotations)")
        if any(b <= a for a, b in zip(tj, tj[1:], strict=False)) or tj[0] < 1 \
                or tj[-1] >= self.skeleton.n_joints:
            raise ValueError("Motion: translation_joints must be increasing non-root joints")

    def local_offsets(self) -> np.ndarray:
        """Every joint's local offset per frame, ``[F, J, 3]`` metres (the skeleton's
        offsets, with the translation track where there is one)."""
        off = np.broadcast_to(self.skeleton.offsets, (self.n_frames, self.skeleton.n_joints,
                                                      3)).copy()
        if self.translation_joints:
            off[:, list(self.translation_joints)] = self.translations
        return off

    @property
    def n_frames(self) -> int:
        """Number of frames."""
        return int(self.root_positions.shape[0])

    def __len__(self) -> int:
        return self.n_frames

    @property
    def duration(self) -> float:
        """Length in seconds, ``n_frames / fps``."""
        return self.n_frames / self.fps

    def __getitem__(self, index: slice | int | Sequence[int] | np.ndarray) -> Motion:
        """Frames selected by a slice, an index array, or one int (kept as 1 frame)."""
        if isinstance(index, (int, np.integer)):
            index = slice(int(index), int(index) + 1 if int(index) != -1 else None)
        tr = self.translations[index] if self.translations is not None else None
        return replace(self, root_positions=self.root_positions[index],
                       rotations=self.rotations[index], translations=tr)

    def with_arrays(self, root_positions: np.ndarray | None = None,
                    rotations: np.ndarray | None = None, **kw: object) -> Motion:
        """A copy with some arrays (or ``fps``, ``name``, ``skeleton``,
        ``translations``, ``translation_joints``) replaced.

        A translation track is kept as it is unless ``translations`` is given, so a copy
        with a different number of frames must pass it (or ``translation_joints=()``
        to drop it explicitly); otherwise ValueError.
        """
        if "translation_joints" in kw and not kw["translation_joints"]:
            kw.setdefault("translations", None)
        return replace(
            self,
            root_positions=self.root_positions if root_positions is None else root_positions,
            rotations=self.rotations if rotations is None else rotations,
            **kw,  # type: ignore[arg-type]
        )
