"""The dancegraph cache folder: what it holds (``dancegraph cache info``) and emptying it.

The cache (``DANCEGRAPH_CACHE``, else the platform's user cache folder, see
:func:`dancegraph._util.cache_dir`) holds the library fetched by ``dancegraph fetch``
(``library/``), built motion graphs (``graphs/``, ``dance-graphs/``) and decoded audio.
"""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path

from ._util import CACHEDIR_TAG, cache_dir, is_tagged_cache
from .data import missing_files, registry
from .errors import LibraryError

__all__ = ["cache_info", "clear_cache"]


def _tree_size(path: Path) -> tuple[int, int]:
    """(bytes, files) under ``path`` (not following symlinks)."""
    if path.is_symlink() or path.is_file():
        try:
            return path.lstat().st_size, 1
        except OSError:
            return 0, 0
    total = files = 0
    for root, _dirs, names in os.walk(path):
        for n in names:
            with contextlib.suppress(OSError):
                total += os.lstat(os.path.join(root, n)).st_size
                files += 1
    return total, files


def cache_info() -> dict:
    """What the cache holds.

    Returns
    -------
    dict
        ``path`` (the cache root), ``bytes`` and ``files`` in total, ``entries``: per
        top-level folder (``library``, ``graphs``, ``audio``, ...) its ``bytes`` and
        ``files``, and ``library``: the fetched CMU copy's ``path``, ``complete`` and
        ``missing`` files.

    Examples
    --------
    >>> cache_info()["path"]  # doctest: +SKIP
    '/home/me/.cache/dancegraph'
    """
    root = cache_dir()
    entries = {}
    total = files = 0
    for child in sorted(root.iterdir(), key=lambda p: p.name):
        if child.name == CACHEDIR_TAG:
            continue
        b, n = _tree_size(child)
        entries[child.name] = {"bytes": b, "files": n}
        total += b
        files += n
    lib = root / "library" / "cmu"
    present = lib.is_dir()
    missing = missing_files(lib) if present else [e.file for e in registry()]
    return {
        "path": str(root),
        "bytes": total,
        "files": files,
        "entries": entries,
        "library": {"path": str(lib), "complete": present and not missing,
                    "present": len(registry()) - len(missing), "missing": missing},
    }


def clear_cache(*, keep_library: bool = False) -> dict:
    """Empty the cache folder (built graphs, decoded audio and the fetched library).

    Parameters
    ----------
    keep_library : bool
        Keep the fetched CMU library (``library/``), delete only derived data.

    Returns
    -------
    dict
        ``path``, ``removed`` (top-level names deleted) and ``bytes`` freed.

    Raises
    ------
    LibraryError
        If the cache folder is the file-system root or the home folder (or above it),
        or lacks the ``CACHEDIR.TAG`` that dancegraph writes into a cache it creates:
        a mistaken ``DANCEGRAPH_CACHE`` could point at a folder of the user's.
    """
    root = cache_dir().resolve()
    home = Path.home().resolve()
    if root == Path(root.anchor) or root == home or root in home.parents:
        raise LibraryError(f"{root}: refusing to empty this folder (check DANCEGRAPH_CACHE)")
    if not is_tagged_cache(root):
        raise LibraryError(f"{root}: refusing to empty a folder that dancegraph did not create "
                           f"as its cache (no {CACHEDIR_TAG}; check DANCEGRAPH_CACHE)")
    removed, freed = [], 0
    for child in sorted(root.iterdir(), key=lambda p: p.name):
        if child.name == CACHEDIR_TAG or (keep_library and child.name == "library"):
            continue
        b, _ = _tree_size(child)
        try:
            if child.is_dir() and not child.is_symlink():
                shutil.rmtree(child)
            else:
                child.unlink()
        except OSError as exc:
            raise LibraryError(f"{child}: cannot remove: {exc.strerror or exc}") from None
        removed.append(child.name)
        freed += b
    return {"path": str(root), "removed": removed, "bytes": freed}
