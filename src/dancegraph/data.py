"""The CMU motion library: checksum registry, fetching, and where to find it.

dancegraph dances with real motion capture: the dance clips of subjects 05
(modern dance and ballet, 20 trials, 120 fps) and 60 (salsa, 15 trials, 60 fps) of
the CMU Graphics Lab Motion Capture Database. This module knows those files (name,
size, sha256, frame count, frame rate and description, from the package's
``data_registry.csv``), downloads or imports them into the user cache with every
checksum verified, and tells the other commands where the library is.

Where a library is looked for (:func:`find_library`): an explicit ``--library``
folder, else the ``DANCEGRAPH_LIBRARY`` environment variable, else the copy fetched
by ``dancegraph fetch`` into the cache (when complete), else the embedded library
shipped in the package (eight of the clips at 30 fps, see
:mod:`dancegraph.motion.embedded`). The cache itself (``dancegraph cache``) is
:mod:`dancegraph.cache`.

The data used in this project was obtained from mocap.cs.cmu.edu. The database was
created with funding from NSF EIA-0196217.
"""

from __future__ import annotations

import contextlib
import csv
import functools
import hashlib
import http.client
import io
import os
import urllib.error
import urllib.request
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from ._util import atomic_path, cache_dir, progress
from .errors import InputError, LibraryError

__all__ = [
    "DEFAULT_BASE_URL",
    "RegistryEntry",
    "FetchResult",
    "registry",
    "registry_entry",
    "registry_by_sha256",
    "select_entries",
    "sha256_file",
    "fetch",
    "library_cache_path",
    "missing_files",
    "find_library",
    "find_or_fetch_library",
    "describe_library",
    "embedded_library_path",
    "EMBEDDED_FILE",
]

DEFAULT_BASE_URL = "http://mocap.cs.cmu.edu/subjects"
"""Where CMU serves its files: ``{base}/{SS}/{SS}_{TT}.amc`` and ``{base}/{SS}/{SS}.asf``."""

EMBEDDED_FILE = "cmu-dance-8.npz"
"""The embedded library's array file, in :func:`embedded_library_path`."""

_CHUNK = 1 << 16
_USER_AGENT = "dancegraph (https://mocap.cs.cmu.edu library fetch)"


@dataclass(frozen=True)
class RegistryEntry:
    """One file of the CMU library as the package knows it.

    Attributes
    ----------
    file : str
        File name, e.g. ``"05_02.amc"`` or ``"05.asf"``.
    subject : str
        Two-digit subject number, e.g. ``"05"``.
    trial : str
        Two-digit trial number (``""`` for a skeleton file).
    kind : str
        ``"amc"`` (a clip) or ``"asf"`` (a skeleton).
    frames : int or None
        Frame count of a clip.
    fps : float or None
        The capture's frame rate (AMC files do not store it).
    size : int
        File size in bytes.
    sha256 : str
        Hex digest of the file.
    description : str
        What the clip shows.
    """

    file: str
    subject: str
    trial: str
    kind: str
    frames: int | None
    fps: float | None
    size: int
    sha256: str
    description: str

    @property
    def url_path(self) -> str:
        """Path below the base URL, CMU's layout: ``"05/05_02.amc"``."""
        return f"{self.subject}/{self.file}"

    @property
    def skeleton(self) -> str:
        """The skeleton file this entry belongs to (``"05.asf"``)."""
        return f"{self.subject}.asf"


@functools.lru_cache(maxsize=1)
def registry() -> tuple[RegistryEntry, ...]:
    """All files of the CMU library known to the package, in file-name order.

    Examples
    --------
    >>> entries = registry()
    >>> len(entries), entries[0].file
    (37, '05.asf')
    >>> registry_entry("60_10.amc").fps
    60.0
    """
    text = resources.files("dancegraph").joinpath("data_registry.csv").read_text("utf-8")
    out = []
    for row in csv.DictReader(io.StringIO(text)):
        out.append(RegistryEntry(
            file=row["file"],
            subject=row["subject"],
            trial=row["trial"],
            kind=row["kind"],
            frames=int(row["frames"]) if row["frames"] else None,
            fps=float(row["fps"]) if row["fps"] else None,
            size=int(row["bytes"]),
            sha256=row["sha256"].lower(),
            description=row["description"],
        ))
    return tuple(sorted(out, key=lambda e: e.file))


def registry_entry(name: str) -> RegistryEntry | None:
    """The registry entry of file ``name`` (``"05_02.amc"``; case-insensitive), or None."""
    return _by_name().get(name.lower())


def registry_by_sha256(digest: str) -> RegistryEntry | None:
    """The registry entry whose content hash is ``digest``, or None."""
    return _by_sha().get(digest.lower())


@functools.lru_cache(maxsize=1)
def _by_name() -> dict[str, RegistryEntry]:
    return {e.file.lower(): e for e in registry()}


@functools.lru_cache(maxsize=1)
def _by_sha() -> dict[str, RegistryEntry]:
    return {e.sha256: e for e in registry()}


def select_entries(clips: Iterable[str] | None = None) -> list[RegistryEntry]:
    """Registry entries for ``clips`` plus the skeleton files they need.

    Parameters
    ----------
    clips : iterable of str, optional
        Clip names (``"05_02"`` or ``"05_02.amc"``) or whole subjects (``"60"``).
        ``None`` selects the whole library (37 files).

    Raises
    ------
    InputError
        For a name the registry does not know, or no names at all.

    Examples
    --------
    >>> [e.file for e in select_entries(["05_02"])]
    ['05.asf', '05_02.amc']
    """
    if clips is None:
        return list(registry())
    chosen: dict[str, RegistryEntry] = {}
    for raw in clips:
        name = raw.strip().lower()
        if not name:
            continue
        stem = name[:-4] if name.endswith((".amc", ".asf")) else name
        matches = [e for e in registry()
                   if e.file.lower() == f"{stem}.amc" or e.file.lower() == f"{stem}.asf"
                   or (e.subject == stem and e.kind == "amc")]
        if not matches:
            known = ", ".join(sorted({e.subject for e in registry()}))
            raise InputError(f"unknown CMU clip {raw!r} (known subjects: {known}; "
                             f"clips look like 05_02)")
        for e in matches:
            chosen[e.file] = e
            skel = registry_entry(e.skeleton)
            if skel is not None:
                chosen[skel.file] = skel
    if not chosen:       # an empty --clips "" is not "every clip"
        raise InputError("no clip names given (clips look like 05_02, or a subject like 60)")
    return sorted(chosen.values(), key=lambda e: e.file)


def sha256_file(path: str | os.PathLike[str]) -> str:
    """Hex sha256 digest of a file's bytes.

    Examples
    --------
    >>> sha256_file("05.asf")  # doctest: +SKIP
    '02a9a7b09f7a9ba026f35cb58afd9e73c08d3adaa35bf47e2479005fd98898f4'
    """
    h = hashlib.sha256()
    with open(path, "rb") as f:
        while chunk := f.read(1 << 20):
            h.update(chunk)
    return h.hexdigest()


# ---------------------------------------------------------------------------- fetch


@dataclass
class FetchResult:
    """What :func:`fetch` did.

    Attributes
    ----------
    dest : Path
        The library folder.
    fetched : list of str
        Files downloaded or imported (and verified) by this call.
    skipped : list of str
        Files that were already present and verified.
    bytes : int
        Bytes written by this call.
    """

    dest: Path
    fetched: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    bytes: int = 0


def library_cache_path() -> Path:
    """The folder ``dancegraph fetch`` fills by default (``<cache>/library/cmu``)."""
    return cache_dir("library", "cmu")


def _fetched_path() -> Path:
    """Where :func:`library_cache_path` is, without creating it."""
    return cache_dir() / "library" / "cmu"


def _verified(path: Path, entry: RegistryEntry) -> bool:
    try:
        if path.stat().st_size != entry.size:
            return False
    except OSError:
        return False
    return sha256_file(path) == entry.sha256


def _open_url(url: str, timeout: float):
    req = urllib.request.Request(url, headers={"User-Agent": _USER_AGENT})
    try:
        return urllib.request.urlopen(req, timeout=timeout)  # noqa: S310 (http(s) only)
    except urllib.error.HTTPError as exc:
        raise LibraryError(f"cannot download {url}: HTTP {exc.code} {exc.reason}") from None
    except urllib.error.URLError as exc:
        raise LibraryError(f"cannot download {url}: {exc.reason} (offline? a local copy can "
                           f"be imported with `dancegraph fetch --from-dir DIR`)") from None
    except TimeoutError:
        raise LibraryError(f"cannot download {url}: timed out after {timeout:g} s") from None
    except (OSError, ValueError, http.client.HTTPException) as exc:
        raise LibraryError(f"cannot download {url}: {exc or type(exc).__name__}") from None


def _copy_verified(src_stream, tmp: Path, entry: RegistryEntry, source: str) -> int:
    """Copy ``src_stream`` into ``tmp`` while hashing; raise unless size and hash match."""
    h = hashlib.sha256()
    n = 0
    with open(tmp, "wb") as out:
        while chunk := src_stream.read(_CHUNK):
            h.update(chunk)
            out.write(chunk)
            n += len(chunk)
            if n > entry.size:
                break
    if n != entry.size:
        raise LibraryError(f"{entry.file}: corrupt or incomplete download from {source}: "
                           f"got {'more than ' if n > entry.size else ''}{n} bytes, "
                           f"expected {entry.size}")
    digest = h.hexdigest()
    if digest != entry.sha256:
        raise LibraryError(f"{entry.file}: sha256 mismatch for {source}: got {digest[:12]}..., "
                           f"expected {entry.sha256[:12]}... (file not saved)")
    return n


def _download(entry: RegistryEntry, dest: Path, base_url: str, timeout: float) -> int:
    url = f"{base_url.rstrip('/')}/{entry.url_path}"
    with atomic_path(dest / entry.file, force=True) as tmp:
        resp = _open_url(url, timeout)
        try:
            with resp:
                return _copy_verified(resp, tmp, entry, url)
        except TimeoutError:
            raise LibraryError(f"{entry.file}: download from {url} timed out after "
                               f"{timeout:g} s (file not saved)") from None
        except (OSError, http.client.HTTPException) as exc:
            if isinstance(exc, http.client.IncompleteRead):
                why = f"connection closed after {len(exc.partial)} more bytes"
            else:
                why = str(exc) or type(exc).__name__
            raise LibraryError(f"{entry.file}: download from {url} failed: {why} "
                               f"(file not saved)") from None


def _find_local(entry: RegistryEntry, from_dir: Path) -> Path:
    for cand in (from_dir / entry.file, from_dir / entry.url_path):
        if cand.is_file():
            return cand
    raise LibraryError(f"{entry.file}: not found in {from_dir} (expected {from_dir / entry.file})")


def _import(entry: RegistryEntry, dest: Path, from_dir: Path) -> int:
    src = _find_local(entry, from_dir)
    with atomic_path(dest / entry.file, force=True) as tmp:
        try:
            with open(src, "rb") as f:
                return _copy_verified(f, tmp, entry, str(src))
        except OSError as exc:
            raise LibraryError(f"{src}: cannot read: {exc.strerror or exc}") from None


def _remove_stale_parts(folder: Path, entries: Iterable[RegistryEntry]) -> None:
    """Delete temporary files an interrupted (killed) fetch may have left behind."""
    for e in entries:
        for stale in folder.glob(f".{e.file}.*.part{Path(e.file).suffix}"):
            with contextlib.suppress(OSError):
                stale.unlink()


def fetch(dest: str | os.PathLike[str] | None = None, *, base_url: str = DEFAULT_BASE_URL,
          from_dir: str | os.PathLike[str] | None = None, force: bool = False,
          clips: Iterable[str] | None = None, timeout: float = 60.0,
          show_progress: bool = True,
          on_file: Callable[[str, str], None] | None = None) -> FetchResult:
    """Download (or import) the CMU library and verify every file's sha256.

    Each file is written to a temporary name beside its destination and renamed into
    place only after its size and sha256 match the registry, so a failed or corrupt
    transfer never leaves a partial file. Files already present and verified are
    skipped (unless ``force``). The first failure stops the fetch with a
    :class:`LibraryError` naming the file; files finished before it are kept, so a
    rerun resumes.

    Parameters
    ----------
    dest : path-like, optional
        Target folder; default :func:`library_cache_path` (``<cache>/library/cmu``).
    base_url : str
        Server root laid out like CMU's: ``{base_url}/{SS}/{SS}_{TT}.amc``, ``{SS}.asf``.
    from_dir : path-like, optional
        Import from a local copy instead of downloading (flat ``05_02.amc``, ``05.asf``,
        or CMU's ``05/05_02.amc`` layout).
    force : bool
        Re-fetch files that are already present and verified.
    clips : iterable of str, optional
        A subset (``["05_02", "60"]``); default the whole library (37 files, 40 MB).
    timeout : float
        Seconds to wait for the server on each connection or read.
    show_progress : bool
        Show a progress bar on a terminal.
    on_file : callable, optional
        Called as ``on_file(name, status)`` with status ``"skipped"`` or ``"fetched"``.

    Returns
    -------
    FetchResult

    Examples
    --------
    >>> fetch()                                  # doctest: +SKIP
    >>> fetch("lib", from_dir="~/Downloads/cmu") # doctest: +SKIP
    """
    entries = select_entries(clips)
    target = Path(dest).expanduser() if dest is not None else library_cache_path()
    src_dir = Path(from_dir).expanduser() if from_dir is not None else None
    if src_dir is not None and not src_dir.is_dir():
        raise InputError("not a folder", path=src_dir)
    try:
        target.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise LibraryError(f"{target}: cannot create folder: {exc.strerror or exc}") from None
    _remove_stale_parts(target, entries)
    result = FetchResult(dest=target)
    desc = "importing" if src_dir is not None else "downloading"
    for entry in progress(entries, total=len(entries), desc=desc, unit="file",
                          enable=None if show_progress else False):
        path = target / entry.file
        if not force and _verified(path, entry):
            result.skipped.append(entry.file)
            if on_file:
                on_file(entry.file, "skipped")
            continue
        try:
            if src_dir is not None:
                n = _import(entry, target, src_dir)
            else:
                n = _download(entry, target, base_url, timeout)
        except PermissionError as exc:
            raise LibraryError(f"{path}: cannot write: {exc.strerror or exc}") from None
        result.fetched.append(entry.file)
        result.bytes += n
        if on_file:
            on_file(entry.file, "fetched")
    return result


# ------------------------------------------------------------------- find the library


def missing_files(folder: str | os.PathLike[str],
                  entries: Iterable[RegistryEntry] | None = None) -> list[str]:
    """Registry files absent from ``folder`` or of the wrong size (a quick check, no hashing).

    Parameters
    ----------
    folder : path-like
        A library folder (flat: ``05.asf``, ``05_02.amc``, ...).
    entries : iterable of RegistryEntry, optional
        The files to look for; default the whole registry (37 files).

    Returns
    -------
    list of str
        File names, in registry order.

    Examples
    --------
    >>> missing_files("../shared/data/mocap/cmu")   # doctest: +SKIP
    []
    """
    folder = Path(folder)
    out = []
    for e in registry() if entries is None else entries:
        try:
            ok = (folder / e.file).stat().st_size == e.size
        except OSError:
            ok = False
        if not ok:
            out.append(e.file)
    return out


def embedded_library_path() -> Path:
    """The folder of the embedded library (``dancegraph/embedded``, shipped in the wheel)."""
    return Path(__file__).resolve().parent / "embedded"


def find_library(explicit: str | os.PathLike[str] | None = None, *,
                 embedded: bool = True) -> Path:
    """The motion library folder to use.

    Order: ``explicit`` (the ``--library`` option), else the environment variable
    ``DANCEGRAPH_LIBRARY``, else the copy fetched into the cache by ``dancegraph fetch``
    when it is complete, else (with ``embedded``) the embedded library shipped in the
    package (:func:`embedded_library_path`; read it with
    :func:`dancegraph.motion.embedded.load`). :func:`describe_library` says which one
    it is.

    Parameters
    ----------
    explicit : path-like, optional
        The ``--library`` option.
    embedded : bool
        Fall back to the embedded library (false: only a real library folder will do).

    Raises
    ------
    LibraryError
        If the chosen folder does not exist, or (without ``embedded``) no library is
        configured; the message says to run ``dancegraph fetch`` or set
        ``DANCEGRAPH_LIBRARY``.

    Examples
    --------
    >>> find_library("../shared/data/mocap/cmu")  # doctest: +SKIP
    PosixPath('../shared/data/mocap/cmu')
    """
    if explicit is not None and str(explicit) != "":
        p = Path(explicit).expanduser()
        if not p.is_dir():
            what = "graph file" if p.suffix.lower() in (".graph", ".npz") else "library folder"
            raise LibraryError(f"{p}: {what} not found")
        return p
    env = os.environ.get("DANCEGRAPH_LIBRARY")
    if env:
        p = Path(env).expanduser()
        if not p.is_dir():
            raise LibraryError(f"{p}: library folder not found (from DANCEGRAPH_LIBRARY)")
        return p
    cached = _fetched_path()
    if cached.is_dir() and not missing_files(cached):
        return cached
    if embedded and (embedded_library_path() / EMBEDDED_FILE).is_file():
        return embedded_library_path()
    hint = ""
    if cached.is_dir() and any(cached.iterdir()):
        hint = f" (the fetched copy in {cached} is incomplete)"
    raise LibraryError("no motion library found" + hint + ": run `dancegraph fetch` to "
                       "download the CMU dance clips, or set DANCEGRAPH_LIBRARY (or pass "
                       "--library) to a folder of AMC/ASF or BVH files")


def describe_library(folder: str | os.PathLike[str]) -> str:
    """One line naming the library ``folder`` is, for messages and reports.

    Examples
    --------
    >>> describe_library(embedded_library_path())[:38]
    'the embedded CMU subset (8 dance clips'
    """
    p = Path(folder)
    if p.resolve() == embedded_library_path().resolve():
        text = ("the embedded CMU subset (8 dance clips at 30 fps; `dancegraph fetch` "
                "gets the full library of 35)")
        cached = _fetched_path()
        if cached.is_dir() and any(cached.iterdir()):
            text += f"; the fetched copy in {cached} is incomplete: rerun `dancegraph fetch`"
        return text
    if p.resolve() == _fetched_path().resolve():
        return f"the fetched CMU library ({p})"
    return f"the library folder {p}"


def find_or_fetch_library(explicit: str | os.PathLike[str] | None = None, *,
                          base_url: str = DEFAULT_BASE_URL, show_progress: bool = True,
                          notify: Callable[[str], None] | None = None) -> Path:
    """:func:`find_library`, fetching the CMU library into the cache when none is set up.

    For a caller that wants the full library rather than the embedded subset (the
    main job uses :func:`find_library`, which falls back to the embedded library and
    needs no network). A library named by ``explicit`` or by ``DANCEGRAPH_LIBRARY`` is
    never replaced by a download: if it is missing, that is the error.

    Parameters
    ----------
    explicit : path-like, optional
        The ``--library`` option.
    base_url : str
        Where to download from (CMU's server by default).
    show_progress : bool
        Progress bar while downloading.
    notify : callable, optional
        Called with a one-line message before the download starts.

    Raises
    ------
    LibraryError
        No library configured and the download failed; the message gives the cause and
        the ways out (``DANCEGRAPH_LIBRARY``, ``dancegraph fetch --from-dir``).
    """
    try:
        return find_library(explicit, embedded=False)
    except LibraryError:
        if (explicit is not None and str(explicit) != "") or os.environ.get(
                "DANCEGRAPH_LIBRARY"):
            raise
    if notify is not None:
        notify(f"no motion library yet: fetching the CMU dance clips (37 files, 40 MB) into "
               f"{library_cache_path()}")
    try:
        fetch(base_url=base_url, show_progress=show_progress)
    except LibraryError as exc:
        raise LibraryError(f"no motion library found and fetching it failed ({exc}); set "
                           "DANCEGRAPH_LIBRARY to a folder of AMC/ASF or BVH files, or run "
                           "`dancegraph fetch --from-dir DIR`") from None
    return find_library(embedded=False)
