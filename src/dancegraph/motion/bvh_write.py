"""Writing BVH files: :func:`format_bvh` and :func:`save_bvh`.

The file uses the skeleton's unit, up axis and channel orders
(:func:`write_channels` completes a layout that cannot hold the motion), so
read (:func:`dancegraph.motion.bvh.read_bvh`) → write → read reproduces FK positions and
rotations to about 1e-9. Zero is written one way only (``0.000000``, never
``-0.000000``).
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from .._util import atomic_path
from . import quat
from .skeleton import Motion, Skeleton

__all__ = ["format_bvh", "save_bvh", "write_channels", "file_channels", "file_offsets",
           "hierarchy_order",
           "channel_values", "y_to_z"]


def y_to_z(v: np.ndarray) -> np.ndarray:
    """Y-up → Z-up, the inverse of the reader's Z-up → Y-up turn:
    ``(x, y, z) → (x, -z, y)`` (quaternions: ``(w, x, y, z) → (w, x, -z, y)``)."""
    out = v.copy()
    out[..., -2], out[..., -1] = -v[..., -1], v[..., -2]
    return out


def write_channels(sk: Skeleton, tracked: tuple[int, ...] = ()) -> list[tuple[str, ...]]:
    """The channel layout to write: the skeleton's, completed where it cannot hold
    the motion (root or a joint with a translation track without position channels,
    joints with < 3 rotation channels)."""
    out = []
    for j, ch in enumerate(sk.channels):
        if sk.end_sites[j]:
            out.append(())
            continue
        rot = [c for c in ch if c.endswith("rotation")]
        if len(rot) < 3:
            missing = [f"{a}rotation" for a in "ZXY" if f"{a}rotation" not in rot]
            ch = tuple(ch) + tuple(missing)
        if (j == 0 or j in tracked) and sum(c.endswith("position") for c in ch) < 3:
            ch = tuple(f"{a}position" for a in "XYZ"
                       if f"{a}position" not in ch) + tuple(ch)
        out.append(tuple(ch))
    return out


def file_channels(motion: Motion) -> list[tuple[str, ...]]:
    """Each joint's channels as ``dance.bvh`` writes them: :func:`write_channels`, and
    Z-X-Y rotations for a joint with children but no channels (end sites: none)."""
    sk = motion.skeleton
    chans = write_channels(sk, motion.translation_joints)
    has_kids = {int(p) for p in sk.parents[1:]}
    return [ch or (("Zrotation", "Xrotation", "Yrotation") if j in has_kids else ())
            for j, ch in enumerate(chans)]


def file_offsets(sk: Skeleton) -> np.ndarray:
    """Each joint's offset as ``dance.bvh`` writes it: in the file's unit
    (``skeleton.unit`` metres per unit) and with the file's up axis."""
    u = sk.unit if sk.unit > 0 else 1.0
    offsets = sk.offsets / u
    return y_to_z(offsets) if sk.up == "z" else offsets


def hierarchy_order(sk: Skeleton) -> list[int]:
    """The joints in the order the BVH hierarchy lists them (depth first, children in
    index order): the order of the data columns."""
    kids: list[list[int]] = [[] for _ in range(sk.n_joints)]
    for j in range(1, sk.n_joints):
        kids[sk.parents[j]].append(j)
    out: list[int] = []
    stack = [0]
    while stack:
        j = stack.pop()
        out.append(j)
        stack.extend(reversed(kids[j]))
    return out


def channel_values(motion: Motion, start: int = 0, stop: int | None = None) -> np.ndarray:
    """The BVH frame values of frames ``[start, stop)``, ``[frames, channels]`` float64:
    degrees, file units, the file's up axis, columns in :func:`hierarchy_order` (the very
    numbers :func:`format_bvh` prints)."""
    sk = motion.skeleton
    stop = motion.n_frames if stop is None else stop
    u = sk.unit if sk.unit > 0 else 1.0
    offsets = sk.offsets / u
    root = motion.root_positions[start:stop] / u
    rot = motion.rotations[start:stop]
    tr = motion.translations[start:stop] / u if motion.translations is not None else None
    if sk.up == "z":
        offsets, root, rot = y_to_z(offsets), y_to_z(root), y_to_z(rot)
        tr = y_to_z(tr) if tr is not None else None
    track = {j: k for k, j in enumerate(motion.translation_joints)}
    chans = file_channels(motion)
    n = len(root)
    cols = []
    for j in hierarchy_order(sk):
        ch = chans[j]
        if not ch:
            continue
        axes = "".join(c[0] for c in ch if c.endswith("rotation"))
        eul = np.rad2deg(quat.to_euler(rot[:, j], axes)) if n else np.zeros((0, 3))
        if j == 0:
            pos = root
        elif j in track:
            pos = tr[:, track[j]]  # type: ignore[index]
        else:
            pos = np.broadcast_to(offsets[j], (n, 3))
        k = 0
        for c in ch:
            if c.endswith("rotation"):
                cols.append(eul[:, k])
                k += 1
            else:
                cols.append(pos[:, "XYZ".index(c[0])])
    return np.stack(cols, axis=1) if cols else np.zeros((n, 0))


_NEG_ZERO = re.compile(r"(?<![0-9.])-0\.000000(?![0-9])")


def _fmt(v: float) -> str:
    s = f"{v:.9g}"
    return "0" if s == "-0" else s


def format_bvh(motion: Motion) -> str:
    """The BVH text of ``motion`` (see :func:`save_bvh`)."""
    sk = motion.skeleton
    offsets = file_offsets(sk)
    chans = file_channels(motion)
    kids: list[list[int]] = [[] for _ in range(sk.n_joints)]
    for j in range(1, sk.n_joints):
        kids[sk.parents[j]].append(j)
    out = ["HIERARCHY"]

    def emit(j: int, depth: int) -> None:
        ind = "\t" * depth
        if not chans[j] and not kids[j]:
            out.append(f"{ind}End Site")
        else:
            out.append(f"{ind}{'ROOT' if j == 0 else 'JOINT'} {sk.names[j]}")
        out.append(ind + "{")
        out.append(f"{ind}\tOFFSET {' '.join(_fmt(v) for v in offsets[j])}")
        if chans[j]:
            out.append(f"{ind}\tCHANNELS {len(chans[j])} {' '.join(chans[j])}")
        for c in kids[j]:
            emit(c, depth + 1)
        out.append(ind + "}")

    emit(0, 0)
    data = channel_values(motion)
    out.append("MOTION")
    out.append(f"Frames: {motion.n_frames}")
    out.append(f"Frame Time: {1.0 / motion.fps:.8f}")
    row = " ".join(["%.6f"] * data.shape[1])
    frames = "\n".join(row % tuple(r) for r in data.tolist())
    # "%.6f" prints tiny negative values as "-0.000000": write zero one way only
    out.append(_NEG_ZERO.sub("0.000000", frames) if frames else frames)
    return "\n".join(out).rstrip("\n") + "\n"


def save_bvh(motion: Motion, path: str | os.PathLike[str], *, force: bool = True) -> Path:
    """Write ``motion`` as a BVH file, atomically.

    The file uses the skeleton's unit (``skeleton.unit`` metres per file unit), its up
    axis and its channel orders; Euler angles in degrees with 6 decimals.

    Parameters
    ----------
    motion : Motion
    path : path-like
    force : bool
        Overwrite an existing file (default True for the library API; the CLI passes
        ``--force``).

    Returns
    -------
    Path
        ``path``.

    Examples
    --------
    >>> save_bvh(load_motion("05_02.amc"), "05_02.bvh")   # doctest: +SKIP
    """
    text = format_bvh(motion)
    with atomic_path(path, force=force) as tmp:
        tmp.write_text(text, encoding="ascii", newline="\n")
    return Path(path)
