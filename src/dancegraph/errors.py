"""The exception hierarchy of dancegraph.

Every error a user can cause derives from :class:`DanceGraphError`; the command
line catches it, prints its one-line message and exits with status 2. Anything
else escaping is a bug and keeps its traceback.

Each error carries structured fields beside its message:

``path``
    The file concerned (a string), or None.
``line``
    The 1-based line in that file, or None.
``reason``
    What is wrong, without the ``path:line:`` prefix that ``str(error)`` has.
``remedy``
    A short key naming what the user can do about it (or None: the message says
    it). The command line and the web page each map a key to their own advice
    (a flag to pass, a field to fill in); the keys are listed in :data:`REMEDIES`:

    ============== ==============================================================
    key            what fixes it
    ============== ==============================================================
    bpm            give the tempo (``--bpm``, the tempo field) or one in range
    beats_file     fix or replace the beats file (``--beats``)
    audio_file     give an audio file that decodes (WAV, FLAC, OGG, MP3)
    motion_file    fix or replace the BVH/AMC/ASF motion file
    parameter      correct a parameter name or value (``--param``, a form field)
    force          allow overwriting (``--force``) or choose another output name
    output_path    choose an output place that can be written
    library        set up the motion library (``dancegraph fetch``, ``--library``)
    download       retry when online, or use a local copy of the data
    install_ffmpeg install ffmpeg or point ``DANCEGRAPH_FFMPEG`` at it
    search         relax the search: a wider σ window, a larger library, other beats
    ============== ==============================================================

A class may set a default key (``OutputExistsError``: ``force``, ``LibraryError``:
``library``, ``SearchError``: ``search``); ``remedy=`` at the raise site overrides it.
"""

from __future__ import annotations

import os

__all__ = [
    "REMEDIES",
    "DanceGraphError",
    "InputError",
    "OutputExistsError",
    "LibraryError",
    "SearchError",
    "ToolMissingError",
]

REMEDIES: frozenset[str] = frozenset({
    "bpm",
    "beats_file",
    "audio_file",
    "motion_file",
    "parameter",
    "force",
    "output_path",
    "library",
    "download",
    "install_ffmpeg",
    "search",
})
"""The remedy keys an error may carry (see the module docstring for their meaning)."""


def _rebuild(cls: type[DanceGraphError], reason: str, fields: dict[str, object]):
    """Unpickle an error through its constructor, so ``str`` and the fields survive."""
    return cls(reason, **fields)


class DanceGraphError(Exception):
    """Base class of every error dancegraph raises on purpose.

    Parameters
    ----------
    message : str
        What is wrong, readable on its own (becomes :attr:`reason`).
    path : str or os.PathLike, optional
        The file concerned; the message is prefixed with ``path:`` (and ``line:``).
    line : int, optional
        1-based line number in a text file.
    remedy : str, optional
        One of :data:`REMEDIES`; default the class's own (None for most classes).

    Raises
    ------
    ValueError
        If ``remedy`` is not a known key (a bug at the raise site).

    Examples
    --------
    >>> e = DanceGraphError("no clip is long enough", path="lib/", remedy="library")
    >>> str(e), e.path, e.reason, e.remedy
    ('lib/: no clip is long enough', 'lib/', 'no clip is long enough', 'library')
    """

    remedy: str | None = None

    def __init__(
        self,
        message: str = "",
        *,
        path: str | os.PathLike[str] | None = None,
        line: int | None = None,
        remedy: str | None = None,
    ) -> None:
        if remedy is not None:
            if remedy not in REMEDIES:
                raise ValueError(f"unknown remedy key {remedy!r}")
            self.remedy = remedy
        self.reason = message
        self.path = None if path is None else os.fspath(path)
        self.line = line
        prefix = ""
        if self.path is not None:
            prefix = f"{self.path}:"
            if line is not None:
                prefix += f"{line}:"
            prefix += " "
        super().__init__(prefix + message)

    def __reduce__(self):
        fields = {"path": self.path, "line": self.line}
        if "remedy" in self.__dict__:
            fields["remedy"] = self.remedy
        return _rebuild, (type(self), self.reason, fields)


class InputError(DanceGraphError, ValueError):
    """Bad input: a file that cannot be read, a malformed value, an impossible request.

    Parameters
    ----------
    message : str
        What is wrong, readable on its own.
    path : str or os.PathLike, optional
        The file concerned; the message is prefixed with ``path:`` (and ``line:``).
    line : int, optional
        1-based line number in a text file.
    remedy : str, optional
        One of :data:`REMEDIES` (e.g. ``"beats_file"``).

    Examples
    --------
    >>> str(InputError("expected 29 bone lines, found 12", path="05_02.amc", line=1187))
    '05_02.amc:1187: expected 29 bone lines, found 12'
    """


class OutputExistsError(DanceGraphError, FileExistsError):
    """An output file already exists and ``--force`` was not given (remedy ``force``)."""

    remedy = "force"


class LibraryError(DanceGraphError):
    """The motion library is missing, empty, corrupt or inconsistent (remedy ``library``)."""

    remedy = "library"


class SearchError(DanceGraphError):
    """Choreography search could not satisfy the beats with the library (remedy ``search``)."""

    remedy = "search"


class ToolMissingError(DanceGraphError):
    """An external program (ffmpeg, ...) needed for this job is not installed."""
