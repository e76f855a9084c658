"""The build's scratch folder: large arrays as memory-mapped ``.npy`` files.

A build of the default (sub-quadratic) path keeps its per-frame joint positions
(float32) and its node windows in ``cache_dir("scratch")/build-…/`` instead of the
heap: written once, then read through read-only memory maps, so the pages are the
operating system's to drop and a Dask worker on the same machine (or one that sees the
folder on a network file system) opens the same arrays by path instead of receiving
them. The folder is removed when the build ends, whether it succeeds or not.
"""

from __future__ import annotations

import os
import shutil
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from .._util import cache_dir
from . import distance as dist

__all__ = ["scratch_folder", "Appender", "save_windows", "open_windows", "open_array"]


@contextmanager
def scratch_folder() -> Iterator[Path]:
    """A fresh folder below ``cache_dir("scratch")``, removed on exit."""
    folder = cache_dir("scratch") / f"build-{os.getpid()}-{uuid.uuid4().hex[:12]}"
    folder.mkdir()
    try:
        yield folder
    finally:
        shutil.rmtree(folder, ignore_errors=True)


class Appender:
    """Rows of one dtype and row shape appended to a raw file, then memory-mapped."""

    def __init__(self, path: Path, dtype: np.dtype | type, row_shape: tuple[int, ...]) -> None:
        self.path, self.dtype, self.row_shape = Path(path), np.dtype(dtype), tuple(row_shape)
        self.rows = 0
        self._fh = open(self.path, "wb")

    def append(self, a: np.ndarray) -> None:
        a = np.ascontiguousarray(a, dtype=self.dtype)
        if a.shape[1:] != self.row_shape:
            raise ValueError(f"rows of shape {a.shape[1:]}, expected {self.row_shape}")
        self._fh.write(a.tobytes())
        self.rows += len(a)

    @property
    def spec(self) -> tuple[str, str, tuple[int, ...]]:
        """``(path, dtype, shape)``: what :func:`open_array` reopens the array from."""
        return str(self.path), self.dtype.str, (self.rows, *self.row_shape)

    def open(self) -> np.ndarray:
        """Close the file and return it as a read-only memory map."""
        self._fh.close()
        return open_array(self.spec)


def open_array(spec: tuple[str, str, tuple[int, ...]]) -> np.ndarray:
    """The array of an :attr:`Appender.spec`, read-only and memory-mapped."""
    path, dtype, shape = spec
    if not int(np.prod(shape)):
        return np.zeros(shape, dtype)
    return np.memmap(path, dtype=np.dtype(dtype), mode="r", shape=tuple(shape))


_FIELDS = ("x", "z", "y", "centroid", "norm2", "w")


def save_windows(w: dist.Windows, folder: Path, name: str) -> dist.Windows:
    """Write ``w``'s arrays as ``folder/NAME.FIELD.npy``; return them memory-mapped."""
    for f in _FIELDS:
        np.save(folder / f"{name}.{f}.npy", np.ascontiguousarray(getattr(w, f)))
    return open_windows(folder, name)


def open_windows(folder: str | Path, name: str) -> dist.Windows:
    """The windows ``save_windows`` wrote, as read-only memory maps."""
    folder = Path(folder)
    return dist.Windows(*(np.load(folder / f"{name}.{f}.npy", mmap_mode="r")
                          for f in _FIELDS))
