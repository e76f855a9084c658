"""The search's parameters: one frozen, validated :class:`SearchParams`.

:class:`SearchParams` holds every knob of :func:`dancegraph.synth.search.choreograph`
(the beat sets, the beam search, the warp and the calm start/settle) with its
default; its ``__post_init__`` refuses any invalid value with a one-line
:class:`~dancegraph.errors.InputError`. It is built from keyword arguments
(:meth:`~dancegraph._params.Params.from_kwargs`, unknown names refused with the
nearest valid one) or from the CLI's ``--param NAME=VALUE`` strings
(:meth:`~dancegraph._params.Params.from_strings`).

Examples
--------
>>> SearchParams().beam
16
>>> SearchParams.from_strings(["beam=4", "set_sizes=1,2"]).set_sizes
(1, 2)
>>> SearchParams.from_kwargs(w_beats=2)
Traceback (most recent call last):
    ...
dancegraph.errors.InputError: unknown search parameter 'w_beats' (did you mean 'w_beat'?)
"""

from __future__ import annotations

from dataclasses import dataclass

from .._params import Params
from ..limits import SIGMA_WINDOW

__all__ = ["SearchParams"]


@dataclass(frozen=True)
class SearchParams(Params):
    """Parameters of the beat-matched search, the warp and the calm start.

    Attributes
    ----------
    sigma_min, sigma_max : float
        Fastest and slowest playback of a beat set, σ = played / natural length
        (``0 < sigma_min <= 1 <= sigma_max``).
    beam : int
        Partial paths kept after each set (>= 1).
    branch : int
        Completions and continuations drawn per partial chain (>= 1).
    frontier : int
        Partial chains per beam path kept inside a set (>= 1).
    rank_bias : float
        Rank-biased draws: P(rank r) ∝ ``rank_bias ** r``; 1 is a uniform draw
        (``0 < rank_bias <= 1``).
    repeat_window : int
        Sets within which a repeated segment is penalised (>= 0).
    w_sigma, w_repeat, w_intensity, w_transition, w_beat : float
        Weights of the cost terms (>= 0): distortion, repetition, music-motion
        intensity, blended transitions, kinematic beats off the music beats.
    beat_width : float
        Seconds, the Gaussian width of the beat alignment term (> 0).
    set_seconds : float or None
        Target beat-set length (> 0); None: 1.5 x the median regular segment.
    set_sizes : tuple of int
        Beats per set allowed (positive, distinct).
    switch_penalty : float
        Cost of changing the set size between sets (>= 0).
    max_chain : int
        Segments per set at most (>= 1).
    lead_min : float
        Lead-ins and tails shorter than this (s) hold the pose (>= 0).
    lead_sigma_max : float
        How slow a calm start or settle may play (>= 1).
    snap : bool
        Move inner segment boundaries onto inner beats.
    anchor_beats : bool
        Pin the motion's kinematic beats inside sets onto the music beats.
    anchor_sigma_min, anchor_sigma_max : float
        Local playback rates allowed around a pinned beat
        (``0 < anchor_sigma_min <= 1 <= anchor_sigma_max``).
    anchor_tolerance : float
        Beat intervals a kinematic beat may move to meet a beat (>= 0).
    smooth_warp : bool
        A C1 (PCHIP) time map through the anchors instead of straight lines.
    rerank : int
        Warp the ``rerank`` cheapest paths and keep the best BAS (>= 1).
    rerank_max_seconds : float
        ... for songs up to this long (>= 0); longer songs keep the cheapest path.
    """

    kind = "search"

    sigma_min: float = SIGMA_WINDOW[0]
    sigma_max: float = SIGMA_WINDOW[1]
    beam: int = 16
    branch: int = 3
    frontier: int = 6
    rank_bias: float = 0.5
    repeat_window: int = 8
    w_sigma: float = 2.0
    w_repeat: float = 1.0
    w_intensity: float = 2.0
    w_transition: float = 0.4
    w_beat: float = 1.0
    beat_width: float = 0.08
    set_seconds: float | None = None
    set_sizes: tuple[int, ...] = (1, 2, 4)
    switch_penalty: float = 0.5
    max_chain: int = 16
    lead_min: float = 0.2
    lead_sigma_max: float = 6.0
    snap: bool = True
    anchor_beats: bool = True
    anchor_sigma_min: float = 0.85
    anchor_sigma_max: float = 1.18
    anchor_tolerance: float = 0.35
    smooth_warp: bool = True
    rerank: int = 8
    rerank_max_seconds: float = 90.0

    def __post_init__(self) -> None:
        for lo_name, hi_name in (("sigma_min", "sigma_max"),
                                 ("anchor_sigma_min", "anchor_sigma_max")):
            self.number(lo_name, 0, 1, lo_open=True)
            self.number(hi_name, 1)
        for name in ("beam", "branch", "frontier", "max_chain", "rerank"):
            self.number(name, 1, integer=True)
        self.number("repeat_window", 0, integer=True)
        self.number("rank_bias", 0, 1, lo_open=True)
        for name in ("w_sigma", "w_repeat", "w_intensity", "w_transition", "w_beat",
                     "switch_penalty", "lead_min", "anchor_tolerance", "rerank_max_seconds"):
            self.number(name, 0)
        self.number("beat_width", 0, lo_open=True)
        self.number("set_seconds", 0, lo_open=True, optional=True)
        self.integers("set_sizes", 1, distinct=True)
        self.number("lead_sigma_max", 1)
        for name in ("snap", "anchor_beats", "smooth_warp"):
            self.flag(name)
