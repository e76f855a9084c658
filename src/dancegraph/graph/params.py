"""The motion graph's build parameters: :class:`BuildParams`, one validated object.

:func:`~dancegraph.graph.build.build_graph` takes them as keyword arguments or as
``params=BuildParams(...)``; the graph file and the cache key store
:meth:`BuildParams.as_dict`. :data:`MAX_FPS` bounds the graph frame rate for the API and
the command line alike.

Examples
--------
>>> p = BuildParams(max_out=6)
>>> p.max_out, p.k
(6, 10)
>>> BuildParams.from_kwargs(max_outs=6)
Traceback (most recent call last):
    ...
dancegraph.errors.InputError: unknown build parameter 'max_outs' (did you mean 'max_out'?)
>>> BuildParams(min_seconds=3.0)
Traceback (most recent call last):
    ...
dancegraph.errors.InputError: build parameter min_seconds=3.0: must be <= max_seconds (2.0)
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from .._params import Params

__all__ = ["BuildParams", "MAX_FPS"]

MAX_FPS = 480.0
"""Highest graph frame rate (memory and the distance stage grow with it)."""


@dataclass(frozen=True)
class BuildParams(Params):
    """Parameters of a motion graph build (frozen; every field checked on creation).

    Attributes
    ----------
    fps : float
        Graph frame rate, ``0 < fps <= MAX_FPS`` (30); every clip is resampled to it.
    min_seconds, max_seconds : float
        Segment length range, ``0 < min_seconds <= max_seconds`` (0.25, 2.0 s).
    smooth_seconds : float
        Standard deviation of the whole-body speed smoothing, ``>= 0`` (0.1 s).
    blend_seconds : float
        Transition window, ``> 0`` (1/3 s): ``k = max(2, round(blend_seconds · fps))``
        frames.
    weights : None or tuple
        Per-joint distance weights: None (1 for every joint except end sites), a tuple
        of one weight per joint, or ``(name, weight)`` pairs (joints not named weigh 0);
        finite, ``>= 0``, not all zero. An array or a ``{name: weight}`` dict given here
        is stored as such a tuple (pairs sorted by name), so equal weights compare equal.
    threshold : float or None
        Absolute transition threshold in m², ``>= 0``; None (the default) uses
        ``threshold_percentile``.
    threshold_percentile : float
        Percentile of the library's valid pair distances used as the threshold,
        in ``[0, 100]`` (5).
    max_out : int
        Best targets kept per end node, ``>= 1`` (4).
    big_percentile : float
        Percentile of the segment energies separating big from tiny actions, in
        ``[0, 100]`` (50: the median).
    block : int
        At most this many end nodes per distance block, ``>= 1`` (256).
    refine : int
        Frames a transition may move off its nodes (Kovar's refinement), ``>= 0`` (0).
    exact : bool
        True: compare every pair of nodes (the all-pairs float64 path, quadratic in the
        library; the oracle of the tests and the basis of the golden dances). False (the
        default): compare each end node with its ``neighbours`` nearest start nodes by
        pose-window descriptor (:mod:`dancegraph.graph.descriptor`), eq. 3 exactly on
        those (recall of the exact build's transitions >= 0.98, docs/SCALING.md).
    neighbours : int
        Start nodes compared per end node on the default path, ``>= 1`` (64).
    plant_feet : bool
        True: a foot planted through a transition (and down 0.5 s either side of it)
        stays put through the blend, the body carrying the difference and the target
        continuing from there (:func:`dancegraph.graph.blend.plant_shift`). False (the
        default): the plain best-fit alignment, whose linear root blend slides such a
        foot (foot locking then takes most of it out). Opt-in: it halves the skating
        left on blend frames but lowers the Beat Align Score of fast dances
        (BENCHMARKS.md, ``### Blends that keep planted feet still``).
    """

    kind = "build"

    fps: float = 30.0
    min_seconds: float = 0.25
    max_seconds: float = 2.0
    smooth_seconds: float = 0.1
    blend_seconds: float = 1.0 / 3.0
    weights: tuple[float, ...] | None = None
    threshold: float | None = None
    threshold_percentile: float = 5.0
    max_out: int = 4
    big_percentile: float = 50.0
    block: int = 256
    refine: int = 0
    exact: bool = False
    neighbours: int = 64
    plant_feet: bool = False

    def __post_init__(self) -> None:
        self.number("fps", 0, MAX_FPS, lo_open=True)
        self.number("min_seconds", 0, lo_open=True)
        self.number("max_seconds", 0, lo_open=True)
        self.check("min_seconds", self.min_seconds <= self.max_seconds,
                   f"<= max_seconds ({self.max_seconds})")
        self.number("smooth_seconds", 0)
        self.number("blend_seconds", 0, lo_open=True)
        self._check_weights()
        self.number("threshold", 0, optional=True)
        self.number("threshold_percentile", 0, 100)
        self.number("max_out", 1, integer=True)
        self.number("big_percentile", 0, 100)
        self.number("block", 1, integer=True)
        self.number("refine", 0, integer=True)
        self.flag("exact")
        self.number("neighbours", 1, integer=True)
        self.flag("plant_feet")

    @property
    def k(self) -> int:
        """Frames of a blended transition: ``max(2, round(blend_seconds · fps))``."""
        return max(2, int(round(self.blend_seconds * self.fps)))

    @property
    def min_gap(self) -> int:
        """Frames a same-clip transition must skip: ``max(k, round(min_seconds · fps))``."""
        return max(self.k, int(round(self.min_seconds * self.fps)))

    def _check_weights(self) -> None:
        w = self.weights
        if w is None:
            return
        pairs: list[tuple[str, Any]] | None = None
        if isinstance(w, Mapping):
            pairs = sorted((str(n), v) for n, v in w.items())
        elif isinstance(w, (list, tuple)) and w and all(
                isinstance(x, (list, tuple)) and len(x) == 2 and isinstance(x[0], str)
                for x in w):
            pairs = sorted((str(n), v) for n, v in w)
        try:
            values = [v for _, v in pairs] if pairs is not None else list(w)
            floats = [float(v) for v in values if not isinstance(v, (str, bool))]
            ok = len(floats) == len(values) > 0
        except (TypeError, ValueError):
            ok, floats = False, []
        self.check("weights", ok, "None, one number per joint, or a {joint name: weight} "
                   "mapping")
        self.check("weights", all(math.isfinite(v) and v >= 0 for v in floats)
                   and sum(floats) > 0, "finite, non-negative and not all zero")
        if pairs is not None:
            names = [n for n, _ in pairs]
            self.check("weights", len(set(names)) == len(names), "one weight per joint name")
            norm: tuple[Any, ...] = tuple(zip(names, floats, strict=True))
        else:
            norm = tuple(floats)
        object.__setattr__(self, "weights", norm)

    def as_dict(self) -> dict[str, Any]:
        """The fields as a JSON-ready dict (weights as lists), as stored in graph files."""
        d = super().as_dict()
        if self.weights is not None:
            d["weights"] = [list(x) if isinstance(x, tuple) else x for x in self.weights]
        return d

    @classmethod
    def from_graph(cls, stored: Mapping[str, Any]) -> BuildParams:
        """The parameters a graph file stored (its ``params``, extra keys such as ``k``
        ignored)."""
        return cls(**{n: stored[n] for n in cls.names() if n in stored})
