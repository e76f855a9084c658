"""Small shared helpers: atomic output files, the cache folder, progress bars."""

from __future__ import annotations

import contextlib
import math
import os
import re
import sys
import tempfile
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import TypeVar

from .errors import InputError, OutputExistsError

T = TypeVar("T")

__all__ = [
    "atomic_path",
    "atomic_write_bytes",
    "atomic_write_text",
    "cache_dir",
    "check_distinct",
    "check_output_dir",
    "check_writable",
    "progress",
    "to_jsonable",
    "StageProgress",
]


def check_writable(path: str | os.PathLike[str], force: bool = False) -> Path:
    """Refuse to overwrite an existing file unless ``force``.

    Parameters
    ----------
    path : path-like
        An output file about to be written.
    force : bool
        Allow replacing an existing file.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    OutputExistsError
        If ``path`` exists and ``force`` is false.
    InputError
        If ``path`` is an existing folder (never replaced, even with ``force``), or its
        folder cannot be made or written (a part of the path is a file, no permission).
    """
    p = Path(path)
    if p.is_dir():
        raise InputError("is a folder; the output must be a file name", path=p,
                         remedy="output_path")
    if p.exists() and not force:
        raise OutputExistsError("already exists (use --force to overwrite)", path=p)
    _check_creatable(p.parent, p)
    return p


def check_distinct(outputs: dict[str, str | os.PathLike[str] | None],
                   inputs: dict[str, str | os.PathLike[str] | None] | None = None) -> None:
    """Refuse one file given for two outputs, or an output that is an input.

    Parameters
    ----------
    outputs, inputs : dict
        Option name (``"-o"``, ``"--plot"``, ``"AUDIO"`` ...) to path; None is not given.

    Raises
    ------
    InputError
        Naming the file and the two options (``--force`` does not lift this: one output
        would overwrite the other, or the input it is made from).

    Examples
    --------
    >>> check_distinct({"-o": "b.txt", "--plot": "b.txt"})
    Traceback (most recent call last):
    dancegraph.errors.InputError: b.txt: given as both -o and --plot
    >>> check_distinct({"--click": "song.wav"}, {"AUDIO": "song.wav"})
    Traceback (most recent call last):
    dancegraph.errors.InputError: song.wav: --click would overwrite the input AUDIO
    """
    seen: dict[Path, str] = {}
    for name, path in (inputs or {}).items():
        if path is not None:
            seen.setdefault(Path(path).resolve(), f"in:{name}")
    for name, path in outputs.items():
        if path is None:
            continue
        key = Path(path).resolve()
        other = seen.get(key)
        if other is not None and other.startswith("in:"):
            raise InputError(f"{name} would overwrite the input {other[3:]}", path=path,
                             remedy="output_path")
        if other is not None:
            raise InputError(f"given as both {other} and {name}", path=path,
                             remedy="output_path")
        seen[key] = name


def check_output_dir(path: str | os.PathLike[str]) -> Path:
    """Refuse an output folder that cannot be made or written, before any work.

    The folder may exist (its files are checked one by one with :func:`check_writable`)
    or not (it is made when the first output is written): either way the nearest
    existing folder on its path must be a folder this process may write in.

    Parameters
    ----------
    path : path-like
        An output folder about to be written into.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    InputError
        If ``path`` is an existing file, or a part of it is a file, or the nearest
        existing folder is not writable.

    Examples
    --------
    >>> _ = Path("notes").write_text("x")
    >>> check_output_dir("notes/out")
    Traceback (most recent call last):
    dancegraph.errors.InputError: notes/out: cannot write here: notes is a file, not a folder
    """
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise InputError("is a file; the output must be a folder", path=p,
                         remedy="output_path")
    _check_creatable(p, p)
    return p


def _check_creatable(folder: Path, target: Path) -> None:
    """The nearest existing ancestor of ``folder`` (itself included) is a writable folder,
    so ``target`` can be created below it (an InputError naming ``target`` otherwise)."""
    here = folder
    while not os.path.lexists(here) and here != here.parent:
        here = here.parent
    if not here.is_dir():
        what = "a file" if here.exists() else "a broken link"
        raise InputError(f"cannot write here: {here} is {what}, not a folder", path=target,
                         remedy="output_path")
    if not os.access(here, os.W_OK | os.X_OK):
        raise InputError(f"cannot write here: no permission to write in {here}",
                         path=target, remedy="output_path")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike[str], *, force: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it into place on success.

    On an exception the temporary file is removed and ``path`` is untouched, so a
    failed write never leaves a half-written output or loses the old file.

    Parameters
    ----------
    path : path-like
        Final destination. Its folder is created if missing.
    force : bool
        If false and ``path`` exists, raise :class:`OutputExistsError` first.
    """
    final = check_writable(path, force)
    try:
        final.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{final.name}.", suffix=".part" + final.suffix,
                                   dir=final.parent)
    except OSError as exc:
        raise InputError(f"cannot write here: {exc.strerror or exc}", path=final,
                         remedy="output_path") from None
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        # mkstemp makes the file private (0600); give it the usual mode (0666 & ~umask),
        # or keep the mode of the file it replaces.
        mode = final.stat().st_mode & 0o777 if final.exists() else 0o666 & ~_umask()
        with contextlib.suppress(FileNotFoundError):
            os.chmod(tmp_path, mode)
        try:
            os.replace(tmp_path, final)
        except OSError as exc:
            raise InputError(f"cannot write: {exc.strerror or exc}", path=final,
                             remedy="output_path") from None
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def atomic_write_bytes(path: str | os.PathLike[str], data: bytes, *, force: bool = True) -> Path:
    """Write ``data`` to ``path`` atomically (temporary name, then rename).

    Parameters
    ----------
    path : path-like
        Destination file; its folder is created if missing.
    data : bytes
        The whole content.
    force : bool
        Replace an existing file (else :class:`OutputExistsError`).

    Returns
    -------
    Path

    Examples
    --------
    >>> atomic_write_bytes("out.bin", b"\\x00\\x01", force=False)
    PosixPath('out.bin')
    >>> atomic_write_bytes("out.bin", b"\\x02", force=False)
    Traceback (most recent call last):
    dancegraph.errors.OutputExistsError: out.bin: already exists (use --force to overwrite)
    >>> Path("out.bin").read_bytes()
    b'\\x00\\x01'
    """
    with atomic_path(path, force=force) as tmp:
        tmp.write_bytes(data)
    return Path(path)


def atomic_write_text(path: str | os.PathLike[str], text: str, *, force: bool = True) -> Path:
    """Write ``text`` (UTF-8, ``\\n`` line ends) to ``path`` atomically.

    Parameters
    ----------
    path : path-like
    text : str
    force : bool
        As for :func:`atomic_write_bytes`.

    Examples
    --------
    >>> atomic_write_text("report.json", "{}\\n", force=True)
    PosixPath('report.json')
    >>> Path("report.json").read_text()
    '{}\\n'
    """
    return atomic_write_bytes(path, text.encode("utf-8"), force=force)


#: The cache-directory tag (https://bford.info/cachedir/) written into a new cache folder.
CACHEDIR_TAG = "CACHEDIR.TAG"
CACHEDIR_SIGNATURE = "Signature: 8a477f597d28d172789f06886806bc55"


def is_tagged_cache(folder: str | os.PathLike[str]) -> bool:
    """Whether ``folder`` carries the cache tag that :func:`cache_dir` writes."""
    try:
        head = (Path(folder) / CACHEDIR_TAG).read_text(errors="replace")[:43]
    except OSError:
        return False
    return head == CACHEDIR_SIGNATURE


def cache_dir(*parts: str) -> Path:
    """The dancegraph cache folder (``DANCEGRAPH_CACHE`` or platformdirs' user cache).

    Sub-folders named by ``parts`` are created on demand. A cache root that is new
    (or empty) gets a ``CACHEDIR.TAG``; ``dancegraph cache clear`` empties only a
    folder that has one, so a mistaken ``DANCEGRAPH_CACHE`` never costs the user files.

    Parameters
    ----------
    *parts : str
        Sub-folder names below the cache root, e.g. ``cache_dir("graphs")``.

    Returns
    -------
    Path
        The folder (created if missing).

    Raises
    ------
    InputError
        If the folder cannot be created (``DANCEGRAPH_CACHE`` names a file, or a
        place without write permission).

    Examples
    --------
    >>> folder = cache_dir("graphs")      # e.g. ~/.cache/dancegraph/graphs
    >>> folder.name, folder.is_dir(), is_tagged_cache(folder.parent)
    ('graphs', True, True)
    """
    root = os.environ.get("DANCEGRAPH_CACHE")
    if root:
        base = Path(root).expanduser()
    else:
        import platformdirs

        base = Path(platformdirs.user_cache_dir("dancegraph"))
    d = base.joinpath(*parts)
    try:
        fresh = not base.is_dir() or not any(base.iterdir())
        d.mkdir(parents=True, exist_ok=True)
        tag = base / CACHEDIR_TAG
        if fresh and not tag.exists():
            # Mark the folder as ours (and as a cache, for backup tools): only a folder so
            # marked is ever emptied by ``dancegraph cache clear``.
            tag.write_text(CACHEDIR_SIGNATURE + "\n# dancegraph cache (safe to delete)\n")
    except OSError as exc:
        hint = " (set by DANCEGRAPH_CACHE)" if root else ""
        raise InputError(f"cannot create the cache folder{hint}: {exc.strerror or exc}",
                         path=d, remedy="output_path") from None
    return d


def progress(iterable: Iterable[T], *, total: int | None = None, desc: str = "",
             unit: str = "it", enable: bool | None = None) -> Iterable[T]:
    """Wrap ``iterable`` in a tqdm progress bar on stderr.

    The bar is shown only when stderr is a terminal (or ``enable`` is true) and
    ``DANCEGRAPH_NO_PROGRESS`` is unset, so logs and tests stay clean.

    Parameters
    ----------
    iterable : iterable
    total : int, optional
        Number of items, for the bar's length.
    desc : str
        Label before the bar.
    unit : str
        Name of one item (``"clip"``, ``"file"``).
    enable : bool, optional
        Force the bar on (true) or off (false); default: on a terminal only.

    Returns
    -------
    iterable
        ``iterable`` itself, or a tqdm wrapper yielding the same items.

    Examples
    --------
    >>> [x for x in progress(range(3), total=3, desc="demo", enable=False)]
    [0, 1, 2]
    """
    if enable is None:
        enable = sys.stderr.isatty() and not os.environ.get("DANCEGRAPH_NO_PROGRESS")
    if not enable:
        return iterable
    from tqdm import tqdm

    return tqdm(iterable, total=total, desc=desc, unit=unit, file=sys.stderr, leave=False)


def to_jsonable(obj: object) -> object:
    """``obj`` with numpy values, tuples and paths turned into plain JSON types.

    numpy arrays become (nested) lists, numpy scalars Python numbers, tuples lists,
    dictionary keys strings, a :class:`~pathlib.Path` its file name only (a server never
    shows its own folders), and a non-finite float ``None`` (JSON has no NaN).

    Parameters
    ----------
    obj : object
        A dict / list / tuple / scalar tree, possibly holding numpy values.

    Returns
    -------
    object
        The same tree, ready for ``json.dumps(..., allow_nan=False)``.

    Examples
    --------
    >>> import numpy as np
    >>> to_jsonable({"beats": np.array([0.5, 1.0]), "bpm": np.float64(120), 3: float("nan")})
    {'beats': [0.5, 1.0], 'bpm': 120.0, '3': None}
    """
    if isinstance(obj, dict):
        return {str(k): to_jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [to_jsonable(v) for v in obj]
    tolist = getattr(obj, "tolist", None)
    if tolist is not None and type(obj).__module__ == "numpy":
        return to_jsonable(tolist())
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    if isinstance(obj, Path):
        return obj.name
    return obj


class StageProgress:
    """An ``on_progress(fraction, message)`` callback drawing one tqdm bar per stage.

    A message that is not a count (``"finding the beats"``) starts a new stage: the
    previous stage's bar is closed with its time left on screen. A count message
    (``"frame 120/5400"``) advances a bar of its own (``frames``), with the rate and the
    ETA. ``"done"`` closes the last bar. Nothing is drawn unless
    stderr is a terminal (or ``enable`` is true) and ``DANCEGRAPH_NO_PROGRESS`` is unset.

    Parameters
    ----------
    enable : bool, optional
        Force the bars on or off; default: on a terminal only.
    file : file-like, optional
        Where to draw (default stderr).

    Examples
    --------
    >>> bars = StageProgress(enable=False)
    >>> bars(0.1, "finding the beats"); bars(0.5, "frame 1/2"); bars(1.0, "done")
    >>> bars.stages
    ['finding the beats', 'frames']
    """

    _COUNT = re.compile(r"(\D+?) (\d+)/(\d+)")

    tick: float = 0.5
    """Seconds between redraws of a stage's clock (a stage reports nothing until it ends)."""

    def __init__(self, enable: bool | None = None, file=None) -> None:
        if enable is None:
            enable = sys.stderr.isatty() and not os.environ.get("DANCEGRAPH_NO_PROGRESS")
        self.enable = bool(enable)
        self.file = file if file is not None else sys.stderr
        self.stages: list[str] = []
        self._bar = None
        self._counting: int | None = None       # the total of the counted stage under way
        self._ticker: tuple[threading.Thread, threading.Event] | None = None

    def _tick(self, bar, stop: threading.Event) -> None:
        while not stop.wait(self.tick):
            if self._bar is bar:
                try:
                    bar.refresh()
                except (OSError, ValueError):      # the terminal went away: stop drawing
                    return

    def __call__(self, fraction: float, message: str) -> None:
        m = self._COUNT.fullmatch(message.strip())
        if m is not None:
            unit, done, total = m.group(1).strip(), int(m.group(2)), int(m.group(3))
            if self._counting != total:
                # the first count of a stage: a bar of its own, with rate and ETA
                self.close()
                self._counting = total
                self.stages.append(f"{unit}s")
                if self.enable:
                    from tqdm import tqdm

                    self._bar = tqdm(total=total, desc=f"{unit}s", unit=unit,
                                     file=self.file, leave=True, dynamic_ncols=True)
            if self._bar is not None:
                self._bar.n = min(done, total)
                self._bar.refresh()
            return
        self.close()
        if message == "done":
            return
        self.stages.append(message)
        if self.enable:
            from tqdm import tqdm

            self._bar = tqdm(total=None, desc=message, file=self.file, leave=True,
                             bar_format="{desc}: {elapsed_s:.1f} s", dynamic_ncols=True)
            # the stage's clock runs on while it works (else "choreographing: 0.0 s" for
            # the minute a long song takes)
            stop = threading.Event()
            ticker = threading.Thread(target=self._tick, args=(self._bar, stop), daemon=True)
            self._ticker = (ticker, stop)
            ticker.start()

    def __enter__(self) -> StageProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()        # also on an error: it starts a line of its own, not the bar's

    def close(self) -> None:
        """Close the current stage's bar (its line stays, with the time taken)."""
        self._counting = None
        if self._ticker is not None:             # stopped before the bar's last draw
            ticker, stop = self._ticker
            self._ticker = None
            stop.set()
            ticker.join()
        if self._bar is not None:
            if self._bar.total:
                self._bar.n = self._bar.total
            self._bar.close()
            self._bar = None
