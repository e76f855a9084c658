"""A motion library: every clip of a folder on one skeleton.

:func:`load_library` reads all clips of a folder (AMC files with their ASF skeleton,
found by subject number — ``05_02.amc`` uses ``05.asf`` — and BVH files), gives each its
frame rate, and retargets them onto one reference skeleton with :func:`retarget`, so
later stages (the motion graph) see a single skeleton.

Frame rates, first match wins:

1. ``library.json`` in the folder, when present::

       {"clips": [{"file": "61_01.amc", "skeleton": "61.asf", "fps": 60}, ...],
        "fps": 120}

   (per-clip ``fps`` and ``skeleton``; the optional top-level ``fps`` applies to every
   clip not listed);
2. for AMC files, the package's registry of CMU clips (matched by sha256, then by file
   name): subject 05 is 120 fps, subject 60 is 60 fps;
3. for BVH files, the ``Frame Time`` of the header;
4. otherwise 120 fps (CMU's usual rate), with a :class:`LibraryWarning` naming the clip.

The folder is only read, never written.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .._util import progress as _progress
from ..errors import InputError, LibraryError
from . import quat
from .skeleton import Motion, Skeleton

__all__ = ["Library", "LibraryWarning", "load_library", "retarget", "leg_length",
           "DEFAULT_FPS"]

DEFAULT_FPS = 120.0
"""Frame rate assumed for an AMC clip nobody describes (CMU's usual capture rate)."""

_CLIP_EXTENSIONS = (".amc", ".bvh")


class LibraryWarning(UserWarning):
    """Something about a library clip was guessed (its frame rate, for instance)."""


@dataclass(frozen=True, eq=False)
class Library:
    """The clips of a library folder, retargeted onto one skeleton.

    Attributes
    ----------
    skeleton : Skeleton
        The reference skeleton every clip is on.
    clips : list of Motion
        One per clip file, at its native frame rate, named by the file stem.
    files : list of Path
        The clip files, in the order of ``clips`` (sorted by name).
    sha256 : list of str
        Hex sha256 of each clip file (for cache keys).
    skeleton_files : dict of str to str
        Each skeleton file used (ASF; a BVH carries its own) by name → its sha256.
    folder : Path
        The library folder.
    clip_skeletons : list of str
        Per clip, the skeleton's source: the ASF name, or the BVH file's own name.
    reference : str
        The source of the reference skeleton (``"60.asf"``, ``"x.bvh"``, or
        ``"<given>"`` for a Skeleton passed in).
    scales : list of float
        Per clip, the factor its root path was scaled by (1.0 on the reference).
    fps_sources : list of str
        Per clip, where its frame rate came from: ``"library.json"``, ``"registry"``,
        ``"header"`` (BVH) or ``"default"``.
    warnings : list of str
        Messages of the :class:`LibraryWarning` s issued while loading.
    """

    skeleton: Skeleton
    clips: list[Motion]
    files: list[Path]
    sha256: list[str]
    skeleton_files: dict[str, str]
    folder: Path
    clip_skeletons: list[str] = field(default_factory=list)
    reference: str = ""
    scales: list[float] = field(default_factory=list)
    fps_sources: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.clips)

    @property
    def names(self) -> list[str]:
        """Clip names (file stems), in order."""
        return [m.name for m in self.clips]

    @property
    def n_frames(self) -> int:
        """Total frames over all clips (each at its native rate)."""
        return sum(m.n_frames for m in self.clips)

    @property
    def seconds(self) -> float:
        """Total duration over all clips, seconds."""
        return float(sum(m.duration for m in self.clips))

    def clip(self, name: str) -> Motion:
        """The clip called ``name`` (file stem or file name)."""
        stem = Path(name).stem if name.lower().endswith(_CLIP_EXTENSIONS) else name
        for m in self.clips:
            if m.name == stem:
                return m
        raise KeyError(name)

    @property
    def fingerprint(self) -> str:
        """A sha256 over everything the clips depend on: each clip file's name, hash and
        frame rate, the skeleton files' hashes and the reference skeleton.

        Two loads of the same folder with the same ``library.json`` and reference give
        the same fingerprint; changing any file, rate or the reference changes it.
        """
        payload = {
            "clips": [[f.name, h, m.fps] for f, h, m in zip(self.files, self.sha256,
                                                          self.clips, strict=True)],
            "skeletons": sorted(self.skeleton_files.items()),
            "reference": self.reference,
            "skeleton": [list(self.skeleton.names), self.skeleton.parents.tolist(),
                         np.round(self.skeleton.offsets, 9).tolist()],
        }
        text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()


# ------------------------------------------------------------------------ retarget

def _leg_joints(skeleton: Skeleton) -> list[tuple[int, int]]:
    """(hip, ankle) joint index pairs of the legs found in ``skeleton`` (by role)."""
    from .joints import find_joints

    roles = find_joints(skeleton)
    pairs = []
    for side in ("left", "right"):
        h, a = roles.get(f"{side}_hip"), roles.get(f"{side}_ankle")
        if h is not None and a is not None:
            pairs.append((int(h), int(a)))
    return pairs


def leg_length(skeleton: Skeleton) -> float | None:
    """Hip-to-ankle chain length in metres (mean of both legs), or None if no legs.

    The chain is the sum of the bone lengths from the hip joint down to the ankle joint
    in the rest pose (for CMU: femur + tibia).

    Examples
    --------
    >>> leg_length(read_asf("05.asf").skeleton)   # doctest: +SKIP
    0.8199...
    """
    lengths = []
    for hip, ankle in _leg_joints(skeleton):
        total, j = 0.0, ankle
        while j != hip and j > 0:
            total += float(np.linalg.norm(skeleton.offsets[j]))
            j = int(skeleton.parents[j])
        if j == hip and total > 0:
            lengths.append(total)
    return float(np.mean(lengths)) if lengths else None


def _moving(skeleton: Skeleton) -> dict[str, str | None]:
    """Non-end-site joints → their parent's name."""
    ends = skeleton.end_sites
    out: dict[str, str | None] = {}
    for j, n in enumerate(skeleton.names):
        if not ends[j]:
            p = int(skeleton.parents[j])
            out[n] = skeleton.names[p] if p >= 0 else None
    return out


def _incompatibility(source: Skeleton, target: Skeleton) -> str | None:
    """Why rotations of ``source`` cannot be copied onto ``target`` (None if they can)."""
    a, b = _moving(source), _moving(target)
    if a == b:
        return None
    only_src = sorted(set(a) - set(b))
    only_tgt = sorted(set(b) - set(a))
    parts = []
    if only_src:
        parts.append(f"joints missing from the reference: {', '.join(only_src[:6])}"
                     + (" ..." if len(only_src) > 6 else ""))
    if only_tgt:
        parts.append(f"reference joints it lacks: {', '.join(only_tgt[:6])}"
                     + (" ..." if len(only_tgt) > 6 else ""))
    if not parts:
        diff = [n for n in a if a[n] != b[n]]
        parts.append(f"different hierarchy at {', '.join(diff[:6])}")
    return "; ".join(parts)


def retarget(motion: Motion, skeleton: Skeleton) -> Motion:
    """Put ``motion`` on ``skeleton``, a skeleton with the same joint names.

    Local joint rotations are copied joint by joint (by name) and the root path is
    scaled by the ratio of leg lengths (hip-to-ankle chain, :func:`leg_length`) of the
    target to the source, so steps keep their size relative to the body. Without legs
    on either skeleton the ratio of rest-pose heights is used. Joints of the target
    missing from the source may only be end sites (they get identity rotations).

    Parameters
    ----------
    motion : Motion
    skeleton : Skeleton
        The target. Its moving (non-end-site) joints must have the same names and
        parents as the source's.

    Returns
    -------
    Motion
        On ``skeleton``, same fps, frames and name.

    Raises
    ------
    LibraryError
        If the skeletons do not share their joint names and hierarchy.

    Examples
    --------
    >>> m60 = retarget(load_motion("05_02.amc"), read_asf("60.asf").skeleton)  # doctest: +SKIP
    """
    src = motion.skeleton
    if src is skeleton:
        return motion
    why = _incompatibility(src, skeleton)
    if why is not None:
        raise LibraryError(f"{motion.name or 'motion'}: cannot retarget: {why}")
    ratio = retarget_scale(src, skeleton)
    index = {n: i for i, n in enumerate(src.names)}
    rot = quat.identity((motion.n_frames, skeleton.n_joints))
    ends = skeleton.end_sites
    tgt = [j for j, n in enumerate(skeleton.names) if not ends[j] and n in index]
    rot[:, tgt] = motion.rotations[:, [index[skeleton.names[j]] for j in tgt]]
    return Motion(skeleton=skeleton, fps=motion.fps, root_positions=motion.root_positions * ratio,
                  rotations=rot, name=motion.name)


def retarget_scale(source: Skeleton, target: Skeleton) -> float:
    """Root-path scale for :func:`retarget`: target leg length over source leg length
    (rest-pose heights if either skeleton has no recognisable legs)."""
    if source is target:
        return 1.0
    a, b = leg_length(source), leg_length(target)
    if a and b:
        return b / a
    ha, hb = source.height(), target.height()
    return hb / ha if ha > 0 and hb > 0 else 1.0


# ------------------------------------------------------------------- load_library


def _read_library_json(folder: Path) -> tuple[dict[str, dict], float | None]:
    """Per-clip entries of ``library.json`` by lower-case file name, and a default fps."""
    path = folder / "library.json"
    if not path.is_file():
        return {}, None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc.msg}", path=path, line=exc.lineno) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", path=path) from None
    if not isinstance(doc, dict):
        raise InputError('expected an object {"clips": [...]}', path=path)

    from .io import MAX_FPS, MIN_FPS

    def _fps(value: object, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not MIN_FPS <= value <= MAX_FPS:
            raise InputError(f"{where}: fps must be a positive number (a frame rate in "
                             f"{MIN_FPS:g}-{MAX_FPS:g}), got {value!r}", path=path)
        return float(value)

    default = _fps(doc["fps"], "top level") if "fps" in doc else None
    clips = doc.get("clips", [])
    if not isinstance(clips, list):
        raise InputError('"clips" must be a list', path=path)
    out: dict[str, dict] = {}
    for k, entry in enumerate(clips):
        if not isinstance(entry, dict) or not isinstance(entry.get("file"), str):
            raise InputError(f'clips[{k}]: expected an object with a "file" name', path=path)
        e = {"file": entry["file"]}
        if "fps" in entry:
            e["fps"] = _fps(entry["fps"], f"clips[{k}] ({entry['file']})")
        if "skeleton" in entry:
            if not isinstance(entry["skeleton"], str):
                raise InputError(f"clips[{k}]: skeleton must be a file name", path=path)
            e["skeleton"] = entry["skeleton"]
        out[entry["file"].lower()] = e
    return out, default


def _hash(path: Path) -> str:
    from ..data import sha256_file

    try:
        return sha256_file(path)
    except OSError as exc:
        raise LibraryError(f"{path}: cannot read: {exc.strerror or exc}") from None


def _registry_fps(name: str, digest: str) -> float | None:
    from ..data import registry_by_sha256, registry_entry

    e = registry_by_sha256(digest)
    if e is None or e.kind != "amc":
        e = registry_entry(name)
    return e.fps if e is not None and e.fps else None


def _reference_key(skeleton: str, keys: Sequence[str]) -> str | None:
    low = {k.lower(): k for k in keys}
    s = skeleton.lower()
    for cand in (s, f"{s}.asf", f"{s}.bvh"):
        if cand in low:
            return low[cand]
    return None


def load_library(folder: str | os.PathLike[str], *, skeleton: str | Skeleton | None = None,
                 progress: bool = False,
                 on_warning: Callable[[str], None] | None = None) -> Library:
    """Load every clip of a folder onto one skeleton.

    Parameters
    ----------
    folder : path-like
        A folder of ``.amc`` clips (each with ``<subject>.asf`` beside it, or the
        skeleton named in ``library.json``) and/or ``.bvh`` clips. Not recursive;
        hidden files (names starting with ``.``) are ignored.
    skeleton : str or Skeleton, optional
        The reference skeleton: a skeleton file of the folder (``"05.asf"``), a
        subject (``"05"``), a BVH clip (``"x.bvh"``), a path to an ASF or BVH file, or
        a :class:`Skeleton`. Default: the skeleton with the most frames in the library.
    progress : bool
        Show a progress bar on a terminal.
    on_warning : callable, optional
        Called with each warning message instead of :func:`warnings.warn` (the command
        line passes its one-line ``warn``).

    Returns
    -------
    Library
        Clips sorted by file name, all on the reference skeleton (see :func:`retarget`).

    Raises
    ------
    LibraryError
        If the folder is missing or holds no clips, an AMC clip's skeleton file is
        missing, or a clip's skeleton does not share the reference's joint names (the
        message names the clips).
    InputError
        For a malformed clip, skeleton or ``library.json``.

    Warns
    -----
    LibraryWarning
        For each clip whose frame rate is unknown (120 fps assumed), unless
        ``on_warning`` is given.

    Examples
    --------
    >>> lib = load_library("../shared/data/mocap/cmu")   # doctest: +SKIP
    >>> len(lib.clips), lib.reference, lib.clip("60_10").fps   # doctest: +SKIP
    (35, '60.asf', 60.0)
    """
    from .asfamc import load_amc, read_asf

    root = Path(folder).expanduser()
    if not root.is_dir():
        raise LibraryError(f"{root}: library folder not found")
    # Hidden files are skipped: editors' backups and interrupted downloads
    # (``.05_02.amc.x1y2.part.amc``) must not become clips.
    listing = sorted((p for p in root.iterdir() if p.is_file() and not p.name.startswith(".")),
                     key=lambda p: p.name)
    files = [p for p in listing if p.suffix.lower() in _CLIP_EXTENSIONS]
    if not files:
        raise LibraryError(f"{root}: no motion clips (.amc or .bvh files) in this folder")
    by_lower = {p.name.lower(): p for p in listing}
    meta, default_fps = _read_library_json(root)
    unknown = sorted(set(meta) - set(by_lower))
    if unknown:
        raise InputError(f"lists clips that are not in the folder: {', '.join(unknown)}",
                         path=root / "library.json")

    asfs: dict[str, object] = {}
    skeleton_files: dict[str, str] = {}
    clips: list[Motion] = []
    sources: list[str] = []
    fps_sources: list[str] = []
    digests: list[str] = []
    messages: list[str] = []
    for path in _progress(files, total=len(files), desc="loading library", unit="clip",
                          enable=None if progress else False):
        entry = meta.get(path.name.lower(), {})
        digest = _hash(path)
        fps = entry.get("fps")
        src = "library.json" if fps is not None else ""
        is_amc = path.suffix.lower() == ".amc"
        if fps is None and default_fps is not None:
            fps, src = default_fps, "library.json"
        if fps is None and is_amc:
            fps = _registry_fps(path.name, digest)
            src = "registry" if fps is not None else ""
        if is_amc:
            if fps is None:
                fps, src = DEFAULT_FPS, "default"
                msg = (f"{path.name}: frame rate unknown (not in library.json or the CMU "
                       f"registry); assuming {DEFAULT_FPS:g} fps")
                if on_warning is not None:
                    on_warning(msg)
                else:
                    warnings.warn(msg, LibraryWarning, stacklevel=2)
                messages.append(msg)
            asf_name = entry.get("skeleton") or f"{path.stem.split('_')[0]}.asf"
            asf_path = by_lower.get(asf_name.lower())
            if asf_path is None:
                raise LibraryError(f"{path.name}: skeleton file {asf_name} not found in {root}")
            key = asf_path.name
            if key not in asfs:
                skeleton_files[key] = _hash(asf_path)
                asfs[key] = read_asf(asf_path)
            motion = load_amc(path, asfs[key], fps=fps)  # type: ignore[arg-type]
        else:
            from .io import load_motion

            motion = load_motion(path, fps=fps)
            if fps is None:
                src = "header"
            key = path.name
        clips.append(motion.with_arrays(name=path.stem))
        sources.append(key)
        fps_sources.append(src)
        digests.append(digest)

    ref_skel, ref_key = _choose_reference(clips, sources, skeleton, read_asf)
    bad = [(c.name, _incompatibility(c.skeleton, ref_skel)) for c in clips
           if c.skeleton is not ref_skel]
    bad = [(n, why) for n, why in bad if why is not None]
    if bad:
        names = ", ".join(n for n, _ in bad[:8]) + (" ..." if len(bad) > 8 else "")
        raise LibraryError(f"{root}: {len(bad)} clip(s) do not share the joint names of the "
                           f"reference skeleton {ref_key} and cannot be retargeted: {names} "
                           f"({bad[0][1]})")
    scales = [retarget_scale(c.skeleton, ref_skel) for c in clips]
    clips = [retarget(c, ref_skel) for c in clips]
    return Library(skeleton=ref_skel, clips=clips, files=files, sha256=digests,
                   skeleton_files=skeleton_files, folder=root, clip_skeletons=sources,
                   reference=ref_key, scales=scales, fps_sources=fps_sources,
                   warnings=messages)


def _choose_reference(clips: list[Motion], sources: list[str],
                      skeleton: str | Skeleton | None, read_asf) -> tuple[Skeleton, str]:
    """The reference skeleton and its source name."""
    by_key: dict[str, Skeleton] = {}
    frames: dict[str, int] = {}
    for c, k in zip(clips, sources, strict=True):
        by_key.setdefault(k, c.skeleton)
        frames[k] = frames.get(k, 0) + c.n_frames
    if skeleton is None:
        key = max(frames, key=lambda k: frames[k])  # first of equals, in file order
        return by_key[key], key
    if isinstance(skeleton, Skeleton):
        return skeleton, "<given>"
    key = _reference_key(str(skeleton), list(by_key))
    if key is not None:
        return by_key[key], key
    p = Path(skeleton).expanduser()
    if p.is_file() and p.suffix.lower() == ".asf":
        return read_asf(p).skeleton, p.name
    if p.is_file() and p.suffix.lower() == ".bvh":
        from .io import load_motion

        return load_motion(p).skeleton, p.name
    raise LibraryError(f"reference skeleton {skeleton!r} not found; the library's skeletons "
                       f"are: {', '.join(by_key)}")
