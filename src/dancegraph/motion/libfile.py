"""A library folder's files: ``library.json`` read and checked, clip hashes, the CMU
registry's frame rates, the reference skeleton's key.

The format of ``library.json`` is described in :mod:`dancegraph.motion.library`.
"""

from __future__ import annotations

import json
import math
import posixpath
from collections.abc import Sequence
from pathlib import Path
from typing import NamedTuple

from ..data import registry_by_sha256, registry_entry, sha256_file
from ..errors import InputError, LibraryError
from .io import MAX_FPS, MIN_FPS
from .units import UNIT_NAMES, UNITS

__all__ = ["read_library_json", "LibraryJson", "clip_sha256", "registry_fps", "reference_key",
           "entry_key", "json_says_recursive"]


_TOP_KEYS = frozenset({"reference", "fps", "clips", "recursive"})
_CLIP_KEYS = frozenset({"file", "fps", "skeleton", "unit", "up", "style", "mirror"})


class LibraryJson(NamedTuple):
    """What a folder's ``library.json`` says (all empty when there is none)."""

    clips: dict[str, dict]
    """Per-clip entries by :func:`entry_key` of their ``"file"`` (a lower-case file name or
    a relative path ``"60/60_10.amc"``); each keeps its ``"file"`` as written."""
    fps: float | None
    """The frame rate of every clip not given one."""
    reference: str | None
    """The reference skeleton."""
    recursive: bool
    """Clips are read from the subfolders too."""


def entry_key(name: str) -> str:
    """How a file named in ``library.json`` is matched: lower case, ``/`` separators, no
    ``./`` (``"Sub\\X.amc"`` → ``"sub/x.amc"``).

    Examples
    --------
    >>> entry_key("./60/60_10.AMC"), entry_key("05_01.amc")
    ('60/60_10.amc', '05_01.amc')
    """
    return posixpath.normpath(name.replace("\\", "/")).lower()


def json_says_recursive(folder: Path) -> bool:
    """Whether ``folder/library.json`` says ``"recursive": true``, without checking the
    rest of the file (False when it is missing or unreadable: the loader then reports
    what is wrong with it)."""
    try:
        doc = json.loads((folder / "library.json").read_text(encoding="utf-8-sig"))
    except (OSError, UnicodeDecodeError, ValueError):
        return False
    return isinstance(doc, dict) and doc.get("recursive") is True


def read_library_json(folder: Path) -> LibraryJson:
    """What ``folder/library.json`` says, checked.

    Returns
    -------
    LibraryJson
        Per-clip entries by :func:`entry_key`, a default fps, the reference skeleton and
        the recursive flag.

    Raises
    ------
    InputError
        Malformed JSON, an unknown key, a clip listed twice, an option of the other
        format, a value of the wrong type; the message names the file.
    """
    path = folder / "library.json"
    if not path.is_file():
        return LibraryJson({}, None, None, False)
    try:
        doc = json.loads(path.read_text(encoding="utf-8-sig"))   # a BOM (Notepad) is fine
    except json.JSONDecodeError as exc:
        raise InputError(f"invalid JSON: {exc.msg}", path=path, line=exc.lineno) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read: {exc}", path=path) from None
    if not isinstance(doc, dict):
        raise InputError('expected an object {"clips": [...]}', path=path)

    def _fps(value: object, where: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not MIN_FPS <= value <= MAX_FPS:
            raise InputError(f"{where}: fps must be a positive number (a frame rate in "
                             f"{MIN_FPS:g}-{MAX_FPS:g}), got {value!r}", path=path)
        return float(value)

    extra = sorted(set(doc) - _TOP_KEYS)
    if extra:
        raise InputError(f"top level: unknown key {extra[0]!r} (known: "
                         f"{', '.join(sorted(_TOP_KEYS))})", path=path)
    default = _fps(doc["fps"], "top level") if "fps" in doc else None
    reference = doc.get("reference")
    if reference is not None and not isinstance(reference, str):
        raise InputError('"reference" must be a skeleton file name', path=path)
    recursive = doc.get("recursive", False)
    if not isinstance(recursive, bool):
        raise InputError(f'"recursive" must be true or false, got {recursive!r}', path=path)
    clips = doc.get("clips", [])
    if not isinstance(clips, list):
        raise InputError('"clips" must be a list', path=path)
    out: dict[str, dict] = {}
    for k, entry in enumerate(clips):
        if not isinstance(entry, dict) or not isinstance(entry.get("file"), str):
            raise InputError(f'clips[{k}]: expected an object with a "file" name', path=path)
        where = f"clips[{k}] ({entry['file']})"
        extra = sorted(set(entry) - _CLIP_KEYS)
        if extra:
            raise InputError(f"{where}: unknown key {extra[0]!r} (known: "
                             f"{', '.join(sorted(_CLIP_KEYS))})", path=path)
        if entry_key(entry["file"]) in out:
            raise InputError(f"{where}: the clip is listed twice", path=path)
        is_amc = entry["file"].lower().endswith(".amc")
        for key in ("unit", "up"):
            if key in entry and is_amc:
                raise InputError(f"{where}: {key} is for BVH and FBX clips (an AMC clip's "
                                 "unit and axes come from its ASF skeleton)", path=path)
        if "skeleton" in entry and not is_amc:
            raise InputError(f"{where}: skeleton (the ASF file) is for AMC clips only",
                             path=path)
        e: dict = {"file": entry["file"]}
        if "fps" in entry:
            e["fps"] = _fps(entry["fps"], where)
        if "skeleton" in entry:
            if not isinstance(entry["skeleton"], str):
                raise InputError(f"{where}: skeleton must be a file name", path=path)
            e["skeleton"] = entry["skeleton"]
        if "unit" in entry:
            u = entry["unit"]
            if isinstance(u, str) and u.lower() in UNIT_NAMES:
                e["unit"] = UNITS[UNIT_NAMES[u.lower()]]
            elif isinstance(u, (int, float)) and not isinstance(u, bool) and u > 0 \
                    and math.isfinite(u):
                e["unit"] = float(u)
            else:
                raise InputError(f"{where}: unit must be metres per file unit or one of "
                                 f"{', '.join(sorted(UNIT_NAMES))}, got {u!r}", path=path)
        if "up" in entry:
            if entry["up"] not in ("y", "z", "Y", "Z"):
                raise InputError(f"{where}: up must be \"y\" or \"z\", got {entry['up']!r}",
                                 path=path)
            e["up"] = entry["up"].lower()
        if "style" in entry:
            st = entry["style"]
            st = [st] if isinstance(st, str) else st
            if not isinstance(st, list) or not st or \
                    not all(isinstance(t, str) and t.strip() for t in st):
                raise InputError(f"{where}: style must be a tag or a list of tags (not empty)",
                                 path=path)
            e["style"] = tuple(st)
        if "mirror" in entry:
            if not isinstance(entry["mirror"], bool):
                raise InputError(f"{where}: mirror must be true or false", path=path)
            e["mirror"] = entry["mirror"]
        out[entry_key(entry["file"])] = e
    return LibraryJson(out, default, reference, recursive)


def clip_sha256(path: Path) -> str:
    """The sha256 of a library file (an unreadable one is a LibraryError naming it)."""
    try:
        return sha256_file(path)
    except OSError as exc:
        raise LibraryError(f"{path}: cannot read: {exc.strerror or exc}") from None


def registry_fps(name: str, digest: str) -> float | None:
    """The frame rate the package's CMU registry gives an AMC clip (by sha256, then by
    file name), or None."""
    e = registry_by_sha256(digest)
    if e is None or e.kind != "amc":
        e = registry_entry(name)
    return e.fps if e is not None and e.fps else None


def reference_key(skeleton: str, keys: Sequence[str]) -> str | None:
    """The key of ``keys`` naming skeleton file ``skeleton`` (case-insensitive, with or
    without its ``.asf``/``.bvh`` extension), or None.

    A key may be a relative path (``"60/60.asf"``, in a recursive library): it is named
    by that path or, when no other key has the same file name, by its file name alone.

    Raises
    ------
    LibraryError
        When ``skeleton`` is a file name that several keys in different subfolders have.

    Examples
    --------
    >>> reference_key("60", ["05/05.asf", "60/60.asf"]), reference_key("x", ["05.asf"])
    ('60/60.asf', None)
    """
    low = {k.lower(): k for k in keys}
    s = entry_key(skeleton)
    cands = (s, f"{s}.asf", f"{s}.bvh")
    for cand in cands:
        if cand in low:
            return low[cand]
    if "/" not in s:
        for cand in cands:
            hits = [k for k in keys if posixpath.basename(k.lower()) == cand]
            if len(hits) > 1:
                raise LibraryError(f"reference skeleton {skeleton!r} is ambiguous: "
                                   f"{', '.join(hits)} (give its relative path)")
            if hits:
                return hits[0]
    return None
