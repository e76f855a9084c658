"""A motion library: every clip of a folder on one skeleton.

:func:`load_library` reads all clips of a folder (AMC files with their ASF skeleton,
found by subject number — ``05_02.amc`` uses ``05.asf`` — and BVH or FBX files of any
skeleton; an FBX is converted by headless Blender into the cache, keyed by its sha256,
since the folder is only read), gives each its frame rate, repairs or cuts its capture glitches
(:mod:`dancegraph.motion.glitch`), and retargets every clip onto one reference skeleton,
so later stages (the motion graph) see a single skeleton: clips of the reference's own
joint names by :func:`retarget` (rotations mapped by name, corrected per joint for a
rest-pose difference, as between two CMU subjects), others by semantic joints
(:func:`dancegraph.motion.retarget.retarget_semantic`).

``library.json`` (optional) in the folder::

    {"reference": "60.asf",
     "fps": 120,
     "clips": [{"file": "61_01.amc", "skeleton": "61.asf", "fps": 60},
               {"file": "walk.bvh", "unit": "cm", "up": "y", "fps": 30,
                "style": ["walk", "normal"], "mirror": true}]}

* ``reference``: the reference skeleton (as the ``skeleton`` argument);
* ``fps``: the frame rate of every clip not given one;
* ``recursive``: true to read the clips of the subfolders too (default false: only the
  clips directly in the folder), see below;
* per clip: ``fps``, ``skeleton`` (AMC: its ASF file), ``unit`` (BVH: metres per file
  unit or a unit name: m, cm, mm, inch, cmu), ``up`` (BVH: ``"y"`` or ``"z"``),
  ``style`` (a tag or a list of tags) and ``mirror`` (true when the clip may also be used
  mirrored). Style and mirror are kept on the library (:attr:`Library.styles`,
  :attr:`Library.mirror`) for the stages that use them. An unknown key, a clip listed
  twice, or an option of the other format (``unit``/``up`` on an AMC clip, ``skeleton``
  on a BVH one) is an error.

Frame rates, first match wins:

1. ``library.json`` (the clip's ``fps``, else the top-level ``fps``);
2. for AMC files, the package's registry of CMU clips (matched by sha256, then by file
   name): subject 05 is 120 fps, subject 60 is 60 fps;
3. for BVH files, the ``Frame Time`` of the header;
4. otherwise 120 fps (CMU's usual rate), with a :class:`LibraryWarning` naming the clip.

A recursive library (``"recursive": true``) reads the clips of the folder and of all its
subfolders, at any depth, in the order of their relative paths (hidden files and folders
skipped; a link to a folder already read, as a symlink loop, is not followed again and is
listed in :attr:`Library.not_read`). An AMC clip pairs with the ASF skeleton of its own
folder (a ``skeleton`` entry names a file of the clip's folder, or a path relative to the
library folder). Clips are still named by their file stems, so two clip files of one stem
(``a/x.bvh`` and ``b/x.bvh``) are an error naming both. A ``clips`` entry is keyed by the
file's relative path (``"60/60_10.amc"``) or by its bare file name when no other file of
the library has that name. Only the library folder's own ``library.json`` is read: one in
a subfolder is an error (its frame rates or styles would otherwise be lost without a word;
move its entries into the top one, keyed by relative path). Without ``recursive`` a
subfolder's clips are not read (``dancegraph library check`` lists them).

A clip file that cannot be read (a truncated or garbled AMC, its skeleton file missing or
broken, an unreadable file) is left out with a :class:`LibraryWarning` naming the clip and
what is wrong (``file:line: what``), and listed in :attr:`Library.skipped` (``dancegraph
library check`` shows it as unusable). In strict mode (``strict=True``, or
``DANCEGRAPH_STRICT_LIBRARY=1``) such a clip refuses the whole library with its one-line
error instead.

The folder is only read, never written.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from .._util import progress as _progress
from ..errors import InputError, LibraryError
from .asfamc import load_amc, read_asf
from .glitch import GlitchReport, clean
from .io import load_motion
from .joints import HUMANOID_ROLES, map_roles
from .libfile import (
    clip_sha256,
    entry_key,
    json_says_recursive,
    read_library_json,
    reference_key,
    registry_fps,
)
from .libskip import (
    STRICT_ENV,
    LibraryWarning,
    clip_reason,
    report_skipped,
    skipped_message,
    strict_library,
)
from .mirror import mirror
from .retarget import retarget_semantic, twist_means
from .retarget_byname import leg_length, retarget, retarget_incompatibility, retarget_scale
from .skeleton import Motion, Skeleton
from .style import MIRROR_SUFFIX

__all__ = ["Library", "LibraryWarning", "ClipSource", "load_library", "retarget",
           "with_mirrors", "MIRROR_SUFFIX", "leg_length", "DEFAULT_FPS", "MIN_CLIP_SECONDS",
           "LOADER_VERSION", "STRICT_ENV", "strict_library", "skipped_message",
           "report_skipped", "clip_subfolders", "CLIP_EXTENSIONS", "library_listing"]

DEFAULT_FPS = 120.0
"""Frame rate assumed for an AMC clip nobody describes (CMU's usual capture rate)."""
MIN_CLIP_SECONDS = 2.5
"""Good parts of a cut clip shorter than this are left out (and listed): a little longer
than the motion graph's longest segment (2 s), so a part kept can hold a segment."""
LOADER_VERSION = 3
"""Changes when the same files load into different clips (2: glitch repair and cuts,
semantic retargeting; 3: retargeting by name corrects rest-pose differences); caches of
loaded libraries should include it."""

CLIP_EXTENSIONS = (".amc", ".bvh", ".fbx")
"""The file extensions of motion clips a library folder reads."""




@dataclass
class ClipSource:
    """How one clip file of a library was read (for ``dancegraph library check``).

    Attributes
    ----------
    file : Path
    format : str
        ``"amc"``, ``"bvh"`` or ``"fbx"``.
    skeleton : str
        The skeleton's source (ASF name or the BVH file).
    motion : Motion
        The clip as read (its own skeleton, glitches repaired, before any cut).
    fps_source : str
    glitches : GlitchReport
    left_out : list of (str, int, int, str)
        Parts not kept as clips: name, start, stop, reason.
    """

    file: Path
    format: str
    skeleton: str
    motion: Motion
    fps_source: str
    glitches: GlitchReport
    left_out: list[tuple[str, int, int, str]] = field(default_factory=list)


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
    reference_rule : str
        Why it is the reference: ``"the skeleton option"``, ``"library.json's
        reference"``, or the default rule with its figures (``"best mapped: 21 of 21
        roles; the most frames (30885) of 2 skeletons mapped as well"``).
    scales : list of float
        Per clip, the factor its root path was scaled by (1.0 on the reference).
    fps_sources : list of str
        Per clip, where its frame rate came from: ``"library.json"``, ``"registry"``,
        ``"header"`` (BVH) or ``"default"``.
    warnings : list of str
        Messages of the :class:`LibraryWarning` s issued while loading.
    clip_frames : list of (int, int)
        Per clip, its frames ``[start, stop)`` in the file (a clip cut around a glitch
        is ``NAME#1``, ``NAME#2``, ... and keeps the file's frame numbers).
    styles : list of tuple of str
        Per clip, the style tags of ``library.json`` (empty when none).
    mirror : list of bool
        Per clip, ``library.json``'s mirror flag (False when not given).
    sources : list of ClipSource
        Per clip *file* (in file order), how it was read: format, unit and up axis with
        their rules, fps source, glitch repairs and cuts, and the parts left out.
    retargeting : list of str
        Per clip, how it reached the reference: ``"reference"``, ``"by name"`` or
        ``"semantic"``.
    skipped : list of (Path, str)
        The clip files left out because they cannot be read, each with its one-line
        error naming the file (and line).
    recursive : bool
        The clips were read from the subfolders too (``library.json``'s ``recursive``).
    not_read : list of (str, str)
        Subfolders of a recursive library not read, by relative path, with why (a link to
        a folder already read, as a symlink loop).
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
    clip_frames: list[tuple[int, int]] = field(default_factory=list)
    styles: list[tuple[str, ...]] = field(default_factory=list)
    mirror: list[bool] = field(default_factory=list)
    sources: list[ClipSource] = field(default_factory=list)
    retargeting: list[str] = field(default_factory=list)
    skipped: list[tuple[Path, str]] = field(default_factory=list)
    reference_rule: str = ""
    recursive: bool = False
    not_read: list[tuple[str, str]] = field(default_factory=list)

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

    @property
    def file_keys(self) -> list[str]:
        """Per clip, its file as the library names it: the relative path from the folder
        (``"60/60_10.amc"``) in a recursive library, else the file name."""
        if not self.recursive:
            return [f.name for f in self.files]
        return [_relative(f, self.folder) for f in self.files]

    def clip(self, name: str) -> Motion:
        """The clip called ``name`` (file stem or file name)."""
        stem = Path(name).stem if name.lower().endswith(CLIP_EXTENSIONS) else name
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
            "clips": [[f, h, m.fps] for f, h, m in zip(self.file_keys, self.sha256,
                                                     self.clips, strict=True)],
            "loader": LOADER_VERSION,
            "pieces": [[m.name, a, b] for m, (a, b) in zip(self.clips, self.clip_frames,
                                                         strict=False)
                       if "#" in m.name],
            "repaired": [[_relative(c.file, self.folder) if self.recursive else c.file.name,
                          c.glitches.repaired] for c in self.sources if c.glitches.repaired],
            "skeletons": sorted(self.skeleton_files.items()),
            "reference": self.reference,
            "skeleton": [list(self.skeleton.names), self.skeleton.parents.tolist(),
                         np.round(self.skeleton.offsets, 9).tolist()],
        }
        text = json.dumps(payload, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode("utf-8")).hexdigest()


def with_mirrors(library: Library, *, flagged_only: bool = False) -> Library:
    """The library doubled: each clip followed by its left-right mirror ``NAME~m``.

    Parameters
    ----------
    library : Library
    flagged_only : bool
        Mirror only the clips whose ``library.json`` entry says ``"mirror": true``.

    Returns
    -------
    Library
        Every per-clip list extended alike (the mirrored clip keeps its original's
        file, hash, frames and style tags; its file name gains ``~m`` so that the graph's
        cache key differs from the plain library's). The mirror is
        :func:`dancegraph.motion.mirror.mirror` (left and right joints swapped, the
        lateral axis reflected).

    Examples
    --------
    >>> from dancegraph.motion.embedded import load_embedded
    >>> plain = load_embedded()
    >>> lib = with_mirrors(plain)
    >>> lib.names[:2] == [plain.names[0], plain.names[0] + "~m"], len(lib) == 2 * len(plain)
    (True, True)
    """
    n = len(library.clips)
    keep = [not flagged_only or (i < len(library.mirror) and library.mirror[i])
            for i in range(n)]
    per_clip = {}
    for name in ("files", "sha256", "clip_skeletons", "scales", "fps_sources",
                 "clip_frames", "styles", "mirror", "retargeting"):
        vals = list(getattr(library, name))
        if len(vals) != n:
            per_clip[name] = vals
            continue
        out = []
        for i, v in enumerate(vals):
            out.append(v)
            if keep[i]:
                out.append(Path(str(v) + MIRROR_SUFFIX) if name == "files" else v)
        per_clip[name] = out
    clips = []
    for i, m in enumerate(library.clips):
        clips.append(m)
        if keep[i]:
            clips.append(mirror(m).with_arrays(name=m.name + MIRROR_SUFFIX))
    return replace(library, clips=clips, **per_clip)



# ------------------------------------------------------------------- load_library


def load_library(folder: str | os.PathLike[str], *, skeleton: str | Skeleton | None = None,
                 progress: bool = False,
                 on_warning: Callable[[str], None] | None = None,
                 repair: bool = True, strict: bool | None = None) -> Library:
    """Load every clip of a folder onto one skeleton.

    Parameters
    ----------
    folder : path-like
        A folder of ``.amc`` clips (each with ``<subject>.asf`` beside it, or the
        skeleton named in ``library.json``) and/or ``.bvh`` clips of any skeleton. Its
        subfolders are read too when its ``library.json`` says ``"recursive": true``
        (see the module's notes); hidden files and folders (names starting with ``.``)
        are ignored.
    skeleton : str or Skeleton, optional
        The reference skeleton: a skeleton file of the folder (``"05.asf"``), a
        subject (``"05"``), a BVH clip (``"x.bvh"``), a path to an ASF or BVH file, or
        a :class:`Skeleton`. Default: ``library.json``'s ``"reference"``, else the
        best-mapped skeleton (most humanoid roles found), of equals the one with the most
        frames in the library.
    progress : bool
        Show a progress bar on a terminal.
    on_warning : callable, optional
        Called with each warning message instead of :func:`warnings.warn` (the command
        line passes its one-line ``warn``).
    repair : bool
        Repair short glitches and cut NaN runs and long glitches
        (:func:`dancegraph.motion.glitch.clean`); cut parts shorter than
        :data:`MIN_CLIP_SECONDS` are left out. Every change is listed in
        :attr:`Library.sources`. With False a clip with NaN frames is an InputError.
    strict : bool, optional
        Refuse the library when a clip file cannot be read (its one-line error), instead
        of leaving the clip out with a warning (listed in :attr:`Library.skipped`).
        Default: :data:`STRICT_ENV` (``DANCEGRAPH_STRICT_LIBRARY=1``).

    Returns
    -------
    Library
        Clips sorted by file name (recursive: by relative path; a cut clip's parts
        ``NAME#1``, ``NAME#2`` in order), all on the reference skeleton.

    Raises
    ------
    LibraryError
        If the folder is missing or holds no readable clips, or a clip's skeleton lacks
        the hips and legs needed to retarget it, or (recursive) two clip files have one
        stem; in strict mode, if an AMC clip's skeleton file is missing.
    InputError
        For a malformed ``library.json`` or an entry of it that matches no file (or,
        by bare name, several); (recursive) for a ``library.json`` in a subfolder; in
        strict mode, for a malformed clip or skeleton.

    Warns
    -----
    LibraryWarning
        For each clip whose frame rate is unknown (120 fps assumed), and each clip left
        out because it cannot be read, unless ``on_warning`` is given.

    Examples
    --------
    >>> lib = load_library("../shared/data/mocap/cmu")   # doctest: +SKIP
    >>> lib.reference, lib.clip("60_10").fps   # doctest: +SKIP
    ('60.asf', 60.0)
    """
    root = Path(folder).expanduser()
    if not root.is_dir():
        raise LibraryError(f"{root}: library folder not found")
    recursive = json_says_recursive(root)
    listing, not_read = _listing(root, recursive)
    files = [p for p in listing if p.suffix.lower() in CLIP_EXTENSIONS]
    if not files:
        below = [] if recursive else clip_subfolders(root)
        where = (f"; {sum(n for _, n in below)} are in its subfolders ("
                 + ", ".join(f"{d}/" for d, _ in below[:4]) + (", ..." if len(below) > 4
                                                               else "")
                 + "): a library is one folder, give one of them, or read them all with "
                 f'"recursive": true in {root / "library.json"}') if below else ""
        raise LibraryError(f"{root}: no motion clips (.amc, .bvh or .fbx files) in this "
                           f"folder{' or its subfolders' if recursive else ''}{where}")
    rel = {p: _relative(p, root) for p in listing}
    if recursive:
        _refuse_nested_json(root, listing, rel)
        _refuse_same_stems(root, files, rel)
    lj = read_library_json(root)
    meta, default_fps, json_reference = lj.clips, lj.fps, lj.reference
    entries = _match_entries(root, meta, listing, rel, recursive)
    by_rel = {rel[p].lower(): p for p in listing}
    in_folder: dict[Path, dict[str, Path]] = {}
    for p in listing:
        in_folder.setdefault(p.parent, {})[p.name.lower()] = p

    asfs: dict[str, object] = {}
    skeleton_files: dict[str, str] = {}
    clips: list[Motion] = []
    clip_files: list[Path] = []
    keys: list[str] = []
    fps_sources: list[str] = []
    digests: list[str] = []
    frames: list[tuple[int, int]] = []
    styles: list[tuple[str, ...]] = []
    mirror: list[bool] = []
    sources: list[ClipSource] = []
    messages: list[str] = []
    skipped: list[tuple[Path, str]] = []
    strict = strict_library(strict)

    def warn(msg: str) -> None:
        if on_warning is not None:
            on_warning(msg)
        else:
            warnings.warn(msg, LibraryWarning, stacklevel=3)
        messages.append(msg)

    for path in _progress(files, total=len(files), desc="loading library", unit="clip",
                          enable=None if progress else False):
        entry = entries.get(path, {})
        is_amc = path.suffix.lower() == ".amc"
        try:
            digest = clip_sha256(path)
            fps = entry.get("fps")
            src = "library.json" if fps is not None else ""
            if fps is None and default_fps is not None:
                fps, src = default_fps, "library.json"
            if fps is None and is_amc:
                fps = registry_fps(path.name, digest)
                src = "registry" if fps is not None else ""
            if is_amc:
                guessed = fps is None
                if guessed:
                    fps, src = DEFAULT_FPS, "default"
                asf_name = entry.get("skeleton") or f"{path.stem.split('_')[0]}.asf"
                asf_path = (by_rel.get(entry_key(asf_name)) if "/" in entry_key(asf_name)
                            else in_folder[path.parent].get(asf_name.lower()))
                if asf_path is None:
                    raise LibraryError(f"skeleton file {asf_name} not found in "
                                       f"{path.parent}", path=path)
                key = rel[asf_path]
                if key not in asfs:
                    try:
                        asfs[key] = read_asf(asf_path)
                        skeleton_files[key] = clip_sha256(asf_path)
                    except (InputError, LibraryError) as exc:
                        asfs[key] = exc            # every clip of this skeleton says so
                if isinstance(asfs[key], Exception):
                    raise asfs[key]                                   # type: ignore[misc]
                motion = load_amc(path, asfs[key], fps=fps,           # type: ignore[arg-type]
                                  allow_nan=repair)
                if guessed:
                    warn(f"{path.name}: frame rate unknown (not in library.json or the CMU "
                         f"registry); assuming {DEFAULT_FPS:g} fps")
            else:
                motion = load_motion(path, fps=fps, unit=entry.get("unit"), up=entry.get("up"),
                                     allow_nan=repair)
                if fps is None:
                    src = "header"
                key = rel[path]
            if motion.n_frames == 0:     # a skeleton without motion (BVH "Frames: 0")
                raise LibraryError("the clip has no frames", path=path)
        except (InputError, LibraryError) as exc:
            if strict:
                raise
            reason = clip_reason(path, exc)
            skipped.append((path, reason))
            warn(skipped_message(reason))
            continue
        motion = motion.with_arrays(name=path.stem)
        if repair:
            min_frames = max(2, int(math.ceil(MIN_CLIP_SECONDS * motion.fps)))
            pieces, report = clean(motion, min_frames=min_frames)
        else:
            pieces, report = None, GlitchReport(pieces=[(0, motion.n_frames)])
        info = ClipSource(file=path, format=path.suffix.lower().lstrip("."), skeleton=key,
                          motion=motion, fps_source=src, glitches=report)
        info.left_out = [(path.stem, a, b, why) for a, b, why in report.cut]
        sources.append(info)
        parts = [(motion, 0, motion.n_frames)] if pieces is None else \
            [(pc.motion, pc.start, pc.stop) for pc in pieces]
        for m, a, b in parts:
            clips.append(m)
            clip_files.append(path)
            keys.append(key)
            fps_sources.append(src)
            digests.append(digest)
            frames.append((a, b))
            styles.append(tuple(entry.get("style", ())))
            mirror.append(bool(entry.get("mirror", False)))
    if not clips and skipped:
        raise LibraryError(f"{root}: no usable clips: {len(skipped)} clip file(s) cannot be "
                           f"read ({skipped[0][1]}{', ...' if len(skipped) > 1 else ''})")
    if not clips:
        raise LibraryError(f"{root}: no usable clips (every clip was cut away; see "
                           "dancegraph library check)")

    ref_skel, ref_key, ref_rule = _choose_reference(
        clips, keys, skeleton if skeleton is not None else json_reference, root)
    if skeleton is not None:
        ref_rule = "the skeleton option"
    elif json_reference is not None:
        ref_rule = "library.json's reference"
    how: list[str] = []
    out: list[Motion] = []
    scales: list[float] = []
    bad: list[tuple[str, str]] = []
    ref_roles = map_roles(ref_skel).joints
    native = [c for c in clips if c.skeleton is ref_skel]
    twist = twist_means(native, ref_skel) if len(native) < len(clips) else None
    for c in clips:
        if c.skeleton is ref_skel:
            out.append(c)
            how.append("reference")
            scales.append(1.0)
        elif retarget_incompatibility(c.skeleton, ref_skel) is None:
            out.append(retarget(c, ref_skel))
            how.append("by name")
            scales.append(retarget_scale(c.skeleton, ref_skel))
        else:
            roles = map_roles(c.skeleton).joints
            need = [r for r in ("left_hip", "left_knee", "left_ankle", "right_hip",
                                "right_knee", "right_ankle") if r in ref_roles]
            missing = [r for r in need if r not in roles]
            if missing:
                bad.append((c.name, f"no {', '.join(missing[:3])} found in its skeleton"))
                continue
            m = retarget_semantic(c, ref_skel, twist=twist)
            out.append(m)
            how.append("semantic")
            scales.append(retarget_scale(c.skeleton, ref_skel))
    if bad:
        names = ", ".join(n for n, _ in bad[:8]) + (" ..." if len(bad) > 8 else "")
        raise LibraryError(f"{root}: {len(bad)} clip(s) cannot be retargeted onto the "
                           f"reference skeleton {ref_key}: {names} ({bad[0][1]})")
    return Library(skeleton=ref_skel, clips=out, files=clip_files, sha256=digests,
                   skeleton_files=skeleton_files, folder=root, clip_skeletons=keys,
                   reference=ref_key, scales=scales, fps_sources=fps_sources,
                   warnings=messages, clip_frames=frames, styles=styles, mirror=mirror,
                   sources=sources, retargeting=how, skipped=skipped,
                   reference_rule=ref_rule, recursive=recursive, not_read=not_read)


def _relative(path: Path, root: Path) -> str:
    """``path`` relative to ``root`` with ``/`` separators (its name when outside)."""
    try:
        return path.relative_to(root).as_posix()
    except ValueError:
        return path.name


def _listing(root: Path, recursive: bool) -> tuple[list[Path], list[tuple[str, str]]]:
    """The non-hidden files the loader looks at, and the subfolders it does not read.

    Flat: the files directly in ``root``, by name. Recursive: the files of ``root`` and of
    every non-hidden subfolder at any depth, by relative path; a folder reached a second
    time (a symlink loop, two links to one folder) is not read again but listed, with why.
    """
    if not recursive:
        # Hidden files are skipped: editors' backups and interrupted downloads
        # (``.05_02.amc.x1y2.part.amc``) must not become clips.
        return sorted((p for p in root.iterdir() if p.is_file()
                       and not p.name.startswith(".")), key=lambda p: p.name), []
    files: list[Path] = []
    not_read: list[tuple[str, str]] = []
    seen: dict[tuple[int, int], Path] = {}
    links: list[Path] = []

    def refuse(exc: OSError) -> None:
        raise LibraryError(f"{exc.filename}: cannot read the folder: "
                           f"{exc.strerror or exc}") from None

    def walk(top: Path) -> None:
        for dirpath, dirs, names in os.walk(top, onerror=refuse):
            d = Path(dirpath)
            st = d.stat()
            first = seen.setdefault((st.st_dev, st.st_ino), d)
            if first != d:                  # a bind mount or the like: read once
                not_read.append((_relative(d, root), f"the folder {_where(first)}, read "
                                 "already"))
                dirs[:] = []
                continue
            real = []
            for x in sorted(dirs):
                if x.startswith("."):
                    continue
                (links if (d / x).is_symlink() else real).append(d / x)
            dirs[:] = [x.name for x in real]
            files.extend(d / n for n in names if not n.startswith(".") and (d / n).is_file())

    def _where(first: Path) -> str:
        return "the library folder" if first == root else _relative(first, root)

    # The real folders first, then the links (in path order), so a folder reached both
    # ways is read under its own path and a link into it (or a loop) is not followed.
    walk(root)
    while links:
        links.sort(key=lambda p: p.relative_to(root).parts)
        link = links.pop(0)
        try:
            st = link.stat()
        except OSError:                   # a broken link: nothing to read
            continue
        first = seen.get((st.st_dev, st.st_ino))
        if first is not None:
            not_read.append((_relative(link, root), f"a link to {_where(first)}, read "
                             "already"))
            continue
        walk(link)
    files.sort(key=lambda p: p.relative_to(root).parts)
    not_read.sort(key=lambda x: x[0].split("/"))
    return files, not_read


def library_listing(folder: str | os.PathLike[str]) -> list[tuple[str, Path]]:
    """Every file a library folder's loading looks at: its relative path and its path.

    The files directly in the folder, and with ``"recursive": true`` in its
    ``library.json`` those of all its subfolders, as :func:`load_library` lists them
    (hidden ones skipped). A cache keyed by these files' contents sees every change
    the loaded library can depend on.

    Parameters
    ----------
    folder : path-like
        A library folder.

    Returns
    -------
    list of (str, Path)
        In :func:`load_library`'s order (by name, or by relative path when recursive).

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp()); (d / "sub").mkdir()
    >>> _ = (d / "sub" / "a.bvh").write_text(""); _ = (d / "b.bvh").write_text("")
    >>> [r for r, _ in library_listing(d)]
    ['b.bvh']
    >>> _ = (d / "library.json").write_text('{"recursive": true}')
    >>> [r for r, _ in library_listing(d)]
    ['b.bvh', 'library.json', 'sub/a.bvh']
    """
    root = Path(folder).expanduser()
    files, _ = _listing(root, json_says_recursive(root))
    return [(_relative(p, root), p) for p in files]


def _refuse_nested_json(root: Path, listing: list[Path], rel: dict[Path, str]) -> None:
    """A ``library.json`` in a subfolder of a recursive library is an error (not read,
    its frame rates and styles would be lost without a word)."""
    nested = [p for p in listing if p.name.lower() == "library.json" and p.parent != root]
    if nested:
        more = f" (and {len(nested) - 1} more)" if len(nested) > 1 else ""
        raise InputError(f"a recursive library reads only {root / 'library.json'}; this one "
                         f"in a subfolder is not read{more}: move its entries into the top "
                         f'one, keyed by relative path ("{rel[nested[0]].rsplit("/", 1)[0]}/'
                         f'CLIP"), and remove it', path=nested[0])


def _refuse_same_stems(root: Path, files: list[Path], rel: dict[Path, str]) -> None:
    """Two clip files of one stem are an error naming both (clips are named by stem)."""
    first: dict[str, Path] = {}
    for p in files:
        other = first.setdefault(p.stem, p)
        if other is not p:
            raise LibraryError(f"{root}: two clip files are named {p.stem}: {rel[other]} and "
                               f"{rel[p]} (a clip is named by its file stem; rename one)")


def _match_entries(root: Path, meta: dict[str, dict], listing: list[Path],
                   rel: dict[Path, str], recursive: bool) -> dict[Path, dict]:
    """``library.json``'s per-clip entries by the file each names: by relative path, or
    by a file name that only one file of the library has."""
    path = root / "library.json"
    by_rel = {rel[p].lower(): p for p in listing}
    by_name: dict[str, list[Path]] = {}
    for p in listing:
        by_name.setdefault(p.name.lower(), []).append(p)
    out: dict[Path, dict] = {}
    unknown = []
    for key, e in meta.items():
        hits = [by_rel[key]] if key in by_rel else ([] if "/" in key else by_name.get(key, []))
        if not hits:
            unknown.append(key)
            continue
        if len(hits) > 1:
            raise InputError(f"clip {e['file']}: {len(hits)} files have this name ("
                             f"{', '.join(rel[h] for h in hits[:3])}"
                             f"{', ...' if len(hits) > 3 else ''}): key it by its relative "
                             "path", path=path)
        if hits[0] in out:
            raise InputError(f"clip {e['file']}: listed twice (also as "
                             f"{out[hits[0]]['file']})", path=path)
        out[hits[0]] = e
    if unknown:
        hint = ("" if recursive or not any("/" in k for k in unknown) else
                ' (clips in subfolders are read with "recursive": true)')
        raise InputError(f"lists clips that are not in the folder: "
                         f"{', '.join(sorted(unknown))}{hint}", path=path)
    return out


def clip_subfolders(root: Path) -> list[tuple[str, int]]:
    """Each (non-hidden) subfolder of ``root`` with motion clip files below it (at any
    depth), and how many: the clips a library of ``root`` does not read unless it is
    recursive. The walk stops
    after 100 000 entries (the counts are then lower bounds).

    Examples
    --------
    >>> import tempfile
    >>> d = Path(tempfile.mkdtemp()); (d / "sub" / "deeper").mkdir(parents=True)
    >>> _ = (d / "sub" / "deeper" / "a.bvh").write_text(""); _ = (d / "b.bvh").write_text("")
    >>> clip_subfolders(d)
    [('sub', 1)]
    """
    out = []
    budget = 100_000          # entries looked at in all: a home folder given by mistake
    for d in sorted((p for p in root.iterdir() if p.is_dir() and not p.name.startswith(".")),
                    key=lambda p: p.name):
        n = 0
        for _dirpath, dirs, names in os.walk(d):
            dirs[:] = [x for x in dirs if not x.startswith(".")]
            budget -= len(names) + len(dirs)
            n += sum(1 for f in names if not f.startswith(".")
                     and os.path.splitext(f)[1].lower() in CLIP_EXTENSIONS)
            if budget <= 0:
                break
        if n:
            out.append((d.name, n))
        if budget <= 0:
            break
    return out


def _choose_reference(clips: list[Motion], sources: list[str],
                      skeleton: str | Skeleton | None, root: Path
                      ) -> tuple[Skeleton, str, str]:
    """The reference skeleton, its source name and the rule that chose it."""
    by_key: dict[str, Skeleton] = {}
    frames: dict[str, int] = {}
    for c, k in zip(clips, sources, strict=True):
        by_key.setdefault(k, c.skeleton)
        frames[k] = frames.get(k, 0) + c.n_frames
    if skeleton is None:
        mapped = {k: len(map_roles(sk).joints) for k, sk in by_key.items()}
        # best mapped, then most frames; first of equals, in file order
        key = max(frames, key=lambda k: (mapped[k], frames[k]))
        equals = sum(1 for k in by_key if mapped[k] == mapped[key])
        rule = (f"best mapped: {mapped[key]} of {len(HUMANOID_ROLES)} roles"
                + (f"; the most frames ({frames[key]}) of {equals} skeletons mapped as well"
                   if equals > 1 else "")
                + ("" if len(by_key) > 1 else "; the library's only skeleton"))
        return by_key[key], key, rule
    if isinstance(skeleton, Skeleton):
        return skeleton, "<given>", "given"
    key = reference_key(str(skeleton), list(by_key))
    if key is not None:
        return by_key[key], key, "given"
    p = Path(skeleton).expanduser()
    if not p.is_absolute() and not p.is_file() and (root / p).is_file():
        p = root / p
    if p.is_file() and p.suffix.lower() == ".asf":
        return read_asf(p).skeleton, p.name, "given"
    if p.is_file() and p.suffix.lower() == ".bvh":
        return load_motion(p).skeleton, p.name, "given"
    raise LibraryError(f"reference skeleton {skeleton!r} not found; the library's skeletons "
                       f"are: {', '.join(by_key)}")
