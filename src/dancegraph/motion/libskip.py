"""Clips a library leaves out: strict mode, the one-line reasons and their warnings.

* :func:`strict_library` — whether an unreadable clip refuses its library
  (:data:`STRICT_ENV`).
* :func:`clip_reason` — an error reading a clip as one line naming it.
* :func:`skipped_message`, :func:`report_skipped` — the warning for a clip left out, and
  the same warnings again for a graph read from the cache.
* :class:`LibraryWarning`.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Sequence
from pathlib import Path

from ..errors import LibraryError

__all__ = ["STRICT_ENV", "strict_library", "skipped_message", "report_skipped",
           "clip_reason", "LibraryWarning"]

STRICT_ENV = "DANCEGRAPH_STRICT_LIBRARY"
"""Set to ``1``: a library with an unreadable clip is refused instead of loaded without it."""


def strict_library(strict: bool | None = None) -> bool:
    """Whether an unreadable clip refuses its library: ``strict`` if given, else whether
    :data:`STRICT_ENV` is ``1``."""
    return bool(strict) if strict is not None else os.environ.get(STRICT_ENV) == "1"


def skipped_message(reason: str) -> str:
    """The warning for a clip left out of its library; ``reason`` is its one-line error
    (``05_04.amc:11311: bone 'lti' is not in the skeleton 05.asf``).

    Examples
    --------
    >>> skipped_message("05_04.amc:11311: bone 'lti' is not in the skeleton").split("; ")
    ["05_04.amc:11311: bone 'lti' is not in the skeleton", 'this clip is left out of the \
library (DANCEGRAPH_STRICT_LIBRARY=1 refuses the library instead)']
    """
    return (f"{reason}; this clip is left out of the library ({STRICT_ENV}=1 refuses the "
            "library instead)")


def report_skipped(reasons: Sequence[str], folder: str | os.PathLike[str], *,
                   strict: bool | None = None) -> None:
    """Say again what :func:`load_library` said about the clips it left out, for a graph
    read from the cache instead of the folder (``graph.library["skipped"]``).

    Parameters
    ----------
    reasons : sequence of str
        The one-line errors of :attr:`Library.skipped`.
    folder : path-like
        The library folder.
    strict : bool, optional
        As :func:`load_library`'s ``strict``.

    Raises
    ------
    LibraryError
        In strict mode, when a clip was left out (the first one's error).

    Warns
    -----
    LibraryWarning
        Otherwise, one per clip left out.
    """
    if not reasons:
        return
    if strict_library(strict):
        raise LibraryError(f"{Path(folder)}{os.sep}{reasons[0]}")
    for reason in reasons:
        warnings.warn(skipped_message(str(reason)), LibraryWarning, stacklevel=3)


def clip_reason(path: Path, exc: Exception) -> str:
    """``exc`` as one line naming the clip: ``05_04.amc:11311: what`` (an error of its
    skeleton file keeps that file's name: ``05_02.amc: skeleton 05.asf:12: what``)."""
    where = getattr(exc, "path", None)
    line = getattr(exc, "line", None)
    reason = getattr(exc, "reason", None) or str(exc)
    if where is not None and Path(where).name == path.name:
        return f"{path.name}:{line}: {reason}" if line is not None else f"{path.name}: {reason}"
    if where is not None:
        tail = f"{Path(where).name}:{line}" if line is not None else Path(where).name
        return f"{path.name}: skeleton {tail}: {reason}"
    return f"{path.name}: {reason}"


class LibraryWarning(UserWarning):
    """Something about a library clip was guessed (its frame rate, for instance)."""
