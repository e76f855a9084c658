"""The embedded default library: eight CMU dance clips shipped inside the package.

So that the main job (``dancegraph demo``, ``dance``, ``serve``) needs no network, the
package carries a compact subset of the CMU dance clips: four ballet / modern phrases
of subject 05 and four salsa takes of subject 60 (:data:`CLIPS`), already retargeted
onto the 60.asf skeleton (what :func:`~dancegraph.motion.library.load_library` does with
the full folder) and resampled to 30 fps, in one compressed array file
(``dancegraph/embedded/cmu-dance-8.npz``, about 2.5 MB) with CMU's acknowledgement
beside it. ``dancegraph fetch`` gets the full library (35 clips).

:func:`~dancegraph.data.find_library` falls back to this folder when no library is
given, configured or fetched; :func:`load` reads a library folder of either kind.
:func:`build_embedded` makes the file from the original AMC/ASF files
(``python -m dancegraph.motion.embedded CMU_DIR``).

The data used in this project was obtained from mocap.cs.cmu.edu. The database was
created with funding from NSF EIA-0196217.
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import json
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from .._util import atomic_path
from ..data import EMBEDDED_FILE, embedded_library_path, registry_entry, sha256_file
from ..errors import InputError, LibraryError
from .kinematics import resample
from .library import Library, load_library
from .skeleton import Motion, Skeleton

__all__ = ["CLIPS", "FPS", "is_embedded", "load_embedded", "load", "build_embedded"]

CLIPS: tuple[str, ...] = ("05_02", "05_05", "05_07", "05_12",
                          "60_01", "60_04", "60_09", "60_10")
"""The clips of the embedded library, chosen for variety: pirouettes and expressive arms
(05_02), a raised leg and jeté en tournant (05_05), small jetés and a shifted-axis
pirouette (05_07), upper-body rotation with arms held high (05_12), and four salsa takes
of different lengths (20 s to 57 s)."""

FPS = 30.0
"""Frame rate of the embedded clips (the graph's default rate)."""

_FORMAT = 1


def is_embedded(folder: str | os.PathLike[str]) -> bool:
    """Whether ``folder`` is the embedded library's folder."""
    try:
        return Path(folder).resolve() == embedded_library_path().resolve()
    except OSError:
        return False


def load(folder: str | os.PathLike[str], **kwargs) -> Library:
    """A library folder as a :class:`Library`: the embedded one, or any other folder.

    Parameters
    ----------
    folder : path-like
        What :func:`dancegraph.data.find_library` returned.
    **kwargs
        Passed to :func:`~dancegraph.motion.library.load_library` for other folders
        (``skeleton``, ``progress``, ``on_warning``); the embedded library is already on
        one skeleton, so a ``skeleton`` other than None is refused there.
    """
    if is_embedded(folder):
        if kwargs.get("skeleton") is not None:
            raise LibraryError("the embedded library is already on the 60.asf skeleton; "
                               "--skeleton needs a library folder (`dancegraph fetch`)")
        return load_embedded()
    return load_library(folder, **kwargs)


def load_embedded(path: str | os.PathLike[str] | None = None) -> Library:
    """Read the embedded library (or another file written by :func:`build_embedded`).

    Parameters
    ----------
    path : path-like, optional
        The ``.npz`` file; default the one shipped in the package.

    Returns
    -------
    Library
        Eight clips at 30 fps on one skeleton; ``files`` are ``<npz>/<clip>`` (members
        of the archive), ``sha256`` the hash of each clip's arrays, ``fps_sources``
        ``"embedded"``.

    Raises
    ------
    LibraryError
        If the file is missing or is not an embedded library.

    Examples
    --------
    >>> lib = load_embedded()
    >>> len(lib), lib.reference, lib.clips[0].fps
    (8, '60.asf', 30.0)
    """
    p = Path(path) if path is not None else embedded_library_path() / EMBEDDED_FILE
    return _load_cached(str(p.resolve()), p.stat().st_mtime_ns if p.is_file() else 0)


@functools.lru_cache(maxsize=2)
def _load_cached(path: str, _mtime: int) -> Library:
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as z:
            arrays = {k: z[k] for k in z.files}
    except FileNotFoundError:
        raise LibraryError(f"{p}: the embedded library is missing (reinstall dancegraph, "
                           f"or `dancegraph fetch` the full library)") from None
    except (OSError, ValueError) as exc:
        raise LibraryError(f"{p}: not a readable embedded library ({exc})") from None
    try:
        meta = json.loads(str(arrays["meta"]))
        if meta.get("format") != _FORMAT:
            raise LibraryError(f"{p}: embedded library format {meta.get('format')}, "
                               f"expected {_FORMAT}")
        skel = meta["skeleton"]
        skeleton = Skeleton(names=tuple(skel["names"]), parents=arrays["parents"],
                            offsets=arrays["offsets"].astype(np.float64),
                            channels=tuple(tuple(c) for c in skel["channels"]),
                            unit=float(skel["unit"]), up=str(skel["up"]))
        moving = arrays["moving"].astype(np.int64)
        starts = arrays["clip_offsets"].astype(np.int64)
        roots = arrays["root_positions"].astype(np.float64)
        rots_moving = arrays["rotations"].astype(np.float64)
    except (KeyError, ValueError, TypeError) as exc:
        raise LibraryError(f"{p}: not an embedded library ({exc})") from None
    rot_all = np.zeros((len(roots), skeleton.n_joints, 4))
    rot_all[..., 0] = 1.0                              # end sites: identity
    rot_all[:, moving] = rots_moving
    rot_all /= np.linalg.norm(rot_all, axis=-1, keepdims=True)   # float32 storage
    clips, digests = [], []
    for c, info in enumerate(meta["clips"]):
        a, b = int(starts[c]), int(starts[c + 1])
        m = Motion(skeleton=skeleton, fps=float(meta["fps"]), root_positions=roots[a:b],
                   rotations=rot_all[a:b], name=info["name"])
        clips.append(m)
        h = hashlib.sha256()
        h.update(arrays["root_positions"][a:b].tobytes())
        h.update(arrays["rotations"][a:b].tobytes())
        digests.append(h.hexdigest())
    n = len(clips)
    return Library(skeleton=skeleton, clips=clips,
                   files=[p / f"{info['name']}.amc" for info in meta["clips"]],
                   sha256=digests, skeleton_files={p.name: sha256_file(p)},
                   folder=p.parent, clip_skeletons=[i["skeleton"] for i in meta["clips"]],
                   reference=str(meta["reference"]),
                   scales=[float(i["scale"]) for i in meta["clips"]],
                   fps_sources=["embedded"] * n, warnings=[])


def build_embedded(cmu_dir: str | os.PathLike[str], out: str | os.PathLike[str], *,
                   clips: tuple[str, ...] = CLIPS, fps: float = FPS,
                   force: bool = False) -> Path:
    """Make the embedded library file from the original CMU files.

    The clips (and their ASF skeletons) are read with
    :func:`~dancegraph.motion.library.load_library` from ``cmu_dir`` (each file's
    sha256 checked against the registry), retargeted onto one skeleton, resampled to
    ``fps`` and stored as float32 in one compressed ``.npz`` (rotations of the moving
    joints only; end sites are identity).

    Parameters
    ----------
    cmu_dir : path-like
        A folder holding the CMU files (``05.asf``, ``05_02.amc``, ...).
    out : path-like
        The ``.npz`` to write.
    clips : tuple of str
        Clip names.
    fps : float
        Frame rate to resample to.
    force : bool
        Replace an existing file.

    Returns
    -------
    Path

    Raises
    ------
    InputError
        A clip or skeleton file is missing from ``cmu_dir`` or is not CMU's original.
    """
    src = Path(cmu_dir)
    names = sorted({f"{c[:2]}.asf" for c in clips}) + [f"{c}.amc" for c in clips]
    with tempfile.TemporaryDirectory(prefix="dancegraph-embed-") as tmp:
        for name in names:
            f = src / name
            entry = registry_entry(name)
            if not f.is_file():
                raise InputError("not found (needed for the embedded library)", path=f)
            if entry is None or sha256_file(f) != entry.sha256:
                raise InputError("not CMU's original file (sha256 differs from the registry)",
                                 path=f)
            os.symlink(f.resolve(), Path(tmp) / name)
        lib = load_library(tmp)
    skel = lib.skeleton
    moving = np.flatnonzero(~skel.end_sites)
    res = [resample(m, fps) for m in lib.clips]
    offsets = np.concatenate([[0], np.cumsum([m.n_frames for m in res])]).astype(np.int64)
    meta = {
        "format": _FORMAT,
        "fps": float(fps),
        "reference": lib.reference,
        "source": "CMU Graphics Lab Motion Capture Database, mocap.cs.cmu.edu",
        "acknowledgement": ("The data used in this project was obtained from "
                            "mocap.cs.cmu.edu. The database was created with funding from "
                            "NSF EIA-0196217."),
        "skeleton": {"names": list(skel.names), "channels": [list(c) for c in skel.channels],
                     "unit": skel.unit, "up": skel.up},
        "clips": [{"name": m.name, "file": f.name, "sha256": h, "skeleton": s,
                   "native_fps": m.fps, "native_frames": m.n_frames, "frames": r.n_frames,
                   "scale": sc, "description": registry_entry(f.name).description}
                  for m, r, f, h, s, sc in zip(lib.clips, res, lib.files, lib.sha256,
                                               lib.clip_skeletons, lib.scales, strict=True)],
    }
    target = Path(out)
    with atomic_path(target, force=force) as tmp_out:
        with open(tmp_out, "wb") as fh:
            np.savez_compressed(
                fh, meta=np.array(json.dumps(meta, sort_keys=True)),
                parents=skel.parents.astype(np.int16), offsets=skel.offsets.astype(np.float64),
                moving=moving.astype(np.int16), clip_offsets=offsets,
                root_positions=np.concatenate([m.root_positions for m in res]).astype(
                    np.float32),
                rotations=np.concatenate([m.rotations[:, moving] for m in res]).astype(
                    np.float32))
    _load_cached.cache_clear()
    return target


def main(argv: list[str] | None = None) -> int:
    """``python -m dancegraph.motion.embedded CMU_DIR [-o FILE]``: rebuild the file."""
    parser = argparse.ArgumentParser(prog="python -m dancegraph.motion.embedded",
                                     description="Build the embedded library file from the "
                                                 "original CMU AMC/ASF files.")
    parser.add_argument("cmu_dir", type=Path, help="folder of the CMU files (05.asf, ...)")
    parser.add_argument("-o", "--output", type=Path,
                        default=embedded_library_path() / EMBEDDED_FILE,
                        help="the .npz to write (default: the package's own)")
    args = parser.parse_args(argv)
    try:
        out = build_embedded(args.cmu_dir, args.output, force=True)
    except (InputError, LibraryError) as exc:
        print(f"dancegraph: error: {exc}", file=sys.stderr)
        return 2
    lib = load_embedded(out)
    print(f"wrote {out}: {out.stat().st_size / 1e6:.2f} MB, {len(lib)} clips, "
          f"{lib.n_frames} frames at {FPS:g} fps ({lib.seconds:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
