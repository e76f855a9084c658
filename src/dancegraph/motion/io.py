"""One entry point for reading motion files: :func:`load_motion`."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import InputError
from ..limits import MOTION_FPS_RANGE
from .asfamc import load_amc
from .bvh import read_bvh
from .fbx import read_fbx
from .skeleton import Motion

__all__ = ["load_motion", "find_asf", "MOTION_EXTENSIONS"]

MOTION_EXTENSIONS = (".bvh", ".amc", ".fbx")
MIN_FPS, MAX_FPS = MOTION_FPS_RANGE
"""Frame rates :func:`load_motion` and ``library.json`` accept (frames per second)."""


def find_asf(amc: str | os.PathLike[str]) -> Path:
    """The ASF skeleton beside an AMC file: ``05_02.amc`` → ``05.asf``.

    The subject is the part of the stem before the first ``_``; if that file is
    missing, a lone ``.asf`` in the same folder is used.

    Raises
    ------
    InputError
        If no skeleton file can be found.
    """
    p = Path(amc)
    subject = p.stem.split("_", 1)[0]
    for cand in (p.with_name(subject + ".asf"), p.with_name(subject + ".ASF")):
        if cand.is_file():
            return cand
    others = sorted(p.parent.glob("*.asf")) + sorted(p.parent.glob("*.ASF"))
    if len(others) == 1:
        return others[0]
    raise InputError(f"no skeleton {subject}.asf beside the AMC file (give it: --asf FILE, "
                     'asf= or "skeleton" in library.json)', path=p)


def load_motion(path: str | os.PathLike[str], *, asf: str | os.PathLike[str] | None = None,
                fps: float | None = None, unit: float | str | None = None,
                up: str | None = None, allow_nan: bool = False) -> Motion:
    """Read a BVH, ASF/AMC or FBX motion file.

    Parameters
    ----------
    path : path-like
        A ``.bvh``, ``.amc`` or ``.fbx`` file (FBX is converted to BVH by headless
        Blender, once, into the cache: :mod:`dancegraph.motion.fbx`).
    asf : path-like, optional
        The skeleton of an AMC file; default ``<subject>.asf`` beside it
        (``05_02.amc`` → ``05.asf``).
    fps : float, optional
        Frame rate, frames per second in ``[0.01, 10000]``. Overrides a BVH's
        ``Frame Time`` (which can be wrong); an AMC file has none, so the default there
        is 120 (CMU's usual rate).
    unit : float or str, optional
        BVH only: metres per file unit, a unit name (``"cm"``, ``"inch"``, ``"cmu"``,
        ...) or ``"auto"`` (the default) to infer it from the motion (see
        :mod:`dancegraph.motion.units`).
    up : {"y", "z"}, optional
        BVH only: the file's up axis; default: from the motion.
    allow_nan : bool
        Accept ``nan`` frame values (missing frames; see
        :func:`dancegraph.motion.glitch.clean`) instead of raising.

    Returns
    -------
    Motion
        Y up, metres, local unit quaternions (w first).

    Raises
    ------
    InputError
        Unknown extension, missing file, or malformed content (``path:line: reason``).

    Examples
    --------
    >>> m = load_motion("cmu/60_10.amc", fps=60)     # doctest: +SKIP
    >>> m.n_frames, m.fps                             # doctest: +SKIP
    (1197, 60.0)
    """
    p = Path(path)
    if fps is not None and not (MIN_FPS <= float(fps) <= MAX_FPS):   # also NaN
        raise InputError(f"fps must be a frame rate in {MIN_FPS:g}-{MAX_FPS:g}, got {fps}",
                         path=p)
    if not p.is_file():
        raise InputError("no such file" if not p.exists() else "not a file", path=p)
    ext = p.suffix.lower()
    if ext == ".bvh":
        if asf is not None:
            raise InputError("asf= applies to AMC files (a BVH holds its own skeleton)",
                             path=p)
        return read_bvh(p, fps=fps, unit=unit, up=up, allow_nan=allow_nan)
    if ext == ".amc":
        if unit is not None and unit != "auto":
            raise InputError("unit= applies to BVH files; an ASF states its own unit", path=p)
        if up is not None:
            raise InputError("up= applies to BVH files; an ASF is Y up", path=p)
        return load_amc(p, asf if asf is not None else find_asf(p), fps=fps,
                        allow_nan=allow_nan)
    if ext == ".fbx":
        if asf is not None:
            raise InputError("asf= applies to AMC files", path=p)
        return read_fbx(p, fps=fps, unit=unit, up=up, allow_nan=allow_nan)
    if ext == ".asf":
        raise InputError("an ASF file is a skeleton; load its AMC motion with asf=", path=p)
    raise InputError(f"unknown motion format {ext or '(no extension)'!r}; "
                     "expected .bvh, .amc or .fbx", path=p)
