"""The limits shared by the API, the command line and the web app.

One source for every bound a user can meet in more than one place, so the CLI's
``--help``, the web app's 400 messages and the API's :class:`~dancegraph.errors.InputError`
all say the same numbers.

* :data:`BPM_RANGE`: a steady beat grid (``--bpm``) and a tempo edit's target bpm.
* :data:`RATE_RANGE`: a tempo edit's rate (``START-END:RATE``, ``stretch --rate``).
* :data:`MIN_EDIT_SECONDS`: the shortest region a tempo edit may cover (web app).
* :data:`MOTION_FPS_RANGE`: the frame rate of a motion file (``--fps``, ``--motion-fps``).
* :data:`VIDEO_FPS_RANGE`, :data:`VIDEO_SIZE_RANGE`: the frame rate and size of a
  rendered video.
* :data:`SEED_RANGE`: a random seed (``--seed``, the web app's seed field): numpy's seeds
  are unsigned, and 32 bits is what the plan files and the page carry.
* :data:`SIGMA_WINDOW`: the default rescaling window of a beat set, σ = played / natural
  length (:class:`dancegraph.synth.params.SearchParams` ``sigma_min``/``sigma_max``).

This module imports nothing from dancegraph: it sits at the bottom of the layers,
beside :mod:`dancegraph.errors`.

Examples
--------
>>> in_range(120.0, BPM_RANGE)
True
>>> describe(RATE_RANGE)
'0.25-4'
"""

from __future__ import annotations

import math

__all__ = ["BPM_RANGE", "RATE_RANGE", "MIN_EDIT_SECONDS", "SEED_RANGE", "SIGMA_WINDOW",
           "MOTION_FPS_RANGE", "VIDEO_FPS_RANGE", "VIDEO_SIZE_RANGE",
           "in_range", "describe"]

#: Beats per minute of a beat grid or a tempo edit's target, inclusive.
BPM_RANGE: tuple[float, float] = (20.0, 400.0)

#: Tempo rate of a WSOLA edit (1 keeps the tempo, 2 plays twice as fast), inclusive.
RATE_RANGE: tuple[float, float] = (0.25, 4.0)

#: Seconds: the shortest region a tempo edit may cover.
MIN_EDIT_SECONDS: float = 0.25

#: Frames per second of a motion file, inclusive.
MOTION_FPS_RANGE: tuple[float, float] = (0.01, 10000.0)

#: Frames per second of a rendered video, inclusive.
VIDEO_FPS_RANGE: tuple[float, float] = (1.0, 240.0)

#: Pixels (width, height) of a rendered video: the smallest and the largest, inclusive;
#: both even (the H.264 encoder needs it).
VIDEO_SIZE_RANGE: tuple[tuple[int, int], tuple[int, int]] = ((64, 64), (7680, 4320))

#: A random seed, inclusive: 0 to 2**32 - 1.
SEED_RANGE: tuple[int, int] = (0, 2**32 - 1)

#: The default σ window (fastest, slowest playback of a beat set relative to the capture).
SIGMA_WINDOW: tuple[float, float] = (0.8, 1.25)


def in_range(value: float, bounds: tuple[float, float]) -> bool:
    """Whether ``value`` is a finite number within ``bounds`` (inclusive)."""
    v = float(value)
    return math.isfinite(v) and bounds[0] <= v <= bounds[1]


def describe(bounds: tuple[float, float]) -> str:
    """``bounds`` as text for messages and ``--help``: ``'20-400'``."""
    return f"{bounds[0]:g}-{bounds[1]:g}"
