"""The exception hierarchy of dancegraph.

Every error a user can cause derives from :class:`DanceGraphError`; the command
line catches it, prints its one-line message and exits with status 2. Anything
else escaping is a bug and keeps its traceback.
"""

from __future__ import annotations

import os

__all__ = [
    "DanceGraphError",
    "InputError",
    "OutputExistsError",
    "LibraryError",
    "SearchError",
    "ToolMissingError",
]


class DanceGraphError(Exception):
    """Base class of every error dancegraph raises on purpose."""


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

    Examples
    --------
    >>> str(InputError("expected 29 bone lines, found 12", path="05_02.amc", line=1187))
    '05_02.amc:1187: expected 29 bone lines, found 12'
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | os.PathLike[str] | None = None,
        line: int | None = None,
    ) -> None:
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


class OutputExistsError(DanceGraphError, FileExistsError):
    """An output file already exists and ``--force`` was not given."""


class LibraryError(DanceGraphError):
    """The motion library is missing, empty, corrupt or inconsistent."""


class SearchError(DanceGraphError):
    """Choreography search could not satisfy the beats with the library."""


class ToolMissingError(DanceGraphError):
    """An external program (ffmpeg, ...) needed for this job is not installed."""
