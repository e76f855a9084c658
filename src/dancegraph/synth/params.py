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

from dataclasses import dataclass, field
from typing import Any

from .._params import Params
from ..errors import InputError
from ..limits import SIGMA_WINDOW

__all__ = ["SearchParams", "Preset", "PRESETS", "PAPER_SEARCH", "DISTORTIONS", "BEAM_MAX",
           "preset"]

#: The widest beam accepted: the search's time and memory grow with it (1024 paths take
#: about twice the default's time on a 17 s song; 10**5 grew past 2 GB in a minute).
BEAM_MAX = 1024

#: The repeats modes of :attr:`SearchParams.repeats`.
REPEAT_MODES = ("same", "mirror", "vary", "off")

#: The distortion terms of :attr:`SearchParams.distortion`.
DISTORTIONS = ("log", "eq5")

#: The paper preset's search parameters that differ from :class:`SearchParams`' defaults.
PAPER_SEARCH: dict[str, Any] = {
    "sigma_min": 0.5, "sigma_max": 2.0,
    "set_sizes": (1,), "switch_penalty": 0.0,
    "distortion": "eq5", "tolerance": 0.02, "w_sigma": 1.0,
    "w_repeat": 0.0, "repeat_window": 0, "w_intensity": 0.0, "w_transition": 0.0,
    "w_beat": 0.0, "rerank": 1, "retry": False, "snap": False, "anchor_beats": False,
    "smooth_warp": False, "calm_ends": False, "structure": False,
}


@dataclass(frozen=True)
class SearchParams(Params):
    """Parameters of the beat-matched search, the warp and the calm start.

    Attributes
    ----------
    sigma_min, sigma_max : float
        Fastest and slowest playback of a beat set, σ = played / natural length
        (``0 < sigma_min <= 1 <= sigma_max``).
    beam : int
        Partial paths kept after each set (1 to :data:`BEAM_MAX`).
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
        Move inner segment boundaries onto inner beats (within a third of a beat
        interval, σ kept in the window); a snapped boundary is pinned in the time map.
        Off by default: on the shared songs it puts more beats on boundaries but
        raises |σ − 1| and lowers BAS (BENCHMARKS.md, dance).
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
    distortion : {"log", "eq5"}
        The distortion term of a chain filling a set of length L with natural length
        Σs. ``"log"``: ``w_sigma · (log σ / 0.1)²`` with σ = L / Σs in the window, and
        chains may grow past the first that fits. ``"eq5"``: the paper's equation 5,
        ``w_sigma · (σ*·Σs − L)²`` in seconds², σ* the ratio in the window nearest
        L / Σs, with its loop: a chain grows while the distortion is over the threshold
        ``(tolerance · L)²`` and stops at the first chain under it; when no chain is
        under it within ``max_chain`` segments, the one of least distortion is kept.
    tolerance : float
        τ, the threshold of ``"eq5"`` as a relative tolerance, ``|σ*·Σs − L| <= τ·L``
        (``0 <= tolerance < 1``). A set is then played at σ = L / Σs in
        ``[sigma_min / (1 + τ), sigma_max / (1 − τ)]``.
    retry : bool
        When no beam path fills a set, retry exhaustively, then backtrack one set.
    structure : bool
        Follow the song's structure when the caller gives it (bars, phrases, sections,
        repeats, energy per bar, a style per section: :mod:`dancegraph.synth.structured`);
        off in the paper preset.
    repeats : {"same", "mirror", "vary", "off"}
        A repeated section plays its first occurrence's motif again, its mirror image
        (needs mirrored clips, ``graph build --mirror``; else ``same``), a variation that
        keeps its big actions and changes the tiny ones, or something new.
    style : tuple of str
        Styles the dance may use (``--style salsa,ballet``); empty: every style of the
        library, one per section.
    calm_ends : bool
        A calm start of tiny actions before the first beat and a settle after the
        last (each when at least ``lead_min`` s long); False holds the first pose
        until the first beat and the last pose after the last beat.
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
    set_sizes: tuple[int, ...] = (1, 2, 3, 4)
    switch_penalty: float = 0.5
    max_chain: int = 16
    lead_min: float = 0.2
    lead_sigma_max: float = 6.0
    snap: bool = False
    anchor_beats: bool = True
    anchor_sigma_min: float = 0.85
    anchor_sigma_max: float = 1.18
    anchor_tolerance: float = 0.35
    smooth_warp: bool = True
    rerank: int = 8
    rerank_max_seconds: float = 90.0
    distortion: str = "log"
    tolerance: float = 0.02
    retry: bool = True
    calm_ends: bool = True
    structure: bool = True
    repeats: str = "vary"
    style: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        for lo_name, hi_name in (("sigma_min", "sigma_max"),
                                 ("anchor_sigma_min", "anchor_sigma_max")):
            self.number(lo_name, 0, 1, lo_open=True)
            self.number(hi_name, 1)
        for name in ("beam", "branch", "frontier", "max_chain", "rerank"):
            self.number(name, 1, integer=True)
        self.number("beam", 1, BEAM_MAX, integer=True)
        self.number("repeat_window", 0, integer=True)
        self.number("rank_bias", 0, 1, lo_open=True)
        for name in ("w_sigma", "w_repeat", "w_intensity", "w_transition", "w_beat",
                     "switch_penalty", "lead_min", "anchor_tolerance", "rerank_max_seconds"):
            self.number(name, 0)
        self.number("beat_width", 0, lo_open=True)
        self.number("set_seconds", 0, lo_open=True, optional=True)
        self.integers("set_sizes", 1, distinct=True)
        self.number("lead_sigma_max", 1)
        for name in ("snap", "anchor_beats", "smooth_warp", "retry", "calm_ends"):
            self.flag(name)
        self.check("distortion", self.distortion in DISTORTIONS,
                   " or ".join(repr(d) for d in DISTORTIONS))
        self.number("tolerance", 0, 1, hi_open=True)
        self.flag("structure")
        self.check("repeats", self.repeats in REPEAT_MODES,
                   " or ".join(repr(r) for r in REPEAT_MODES))
        st = self.style
        if isinstance(st, str):
            st = tuple(x for x in st.split(",") if x.strip())
        self.check("style", isinstance(st, (tuple, list)) and all(isinstance(x, str) for x in st),
                   "a list of style names")
        object.__setattr__(self, "style", tuple(x.strip().lower() for x in st))

    @classmethod
    def paper(cls, **overrides: Any) -> SearchParams:
        """The paper's search (section 5.4 and equation 5), none of our additions.

        One beat interval per beat set (every beat a segment boundary); the distortion
        of equation 5 in seconds² with its loop (:attr:`distortion` ``"eq5"``, threshold
        τ = :attr:`tolerance`); σ over the paper's observed span 0.5-2.0; at most one big
        action per set; the ``beam`` best paths with rank-biased randomisation. No
        intensity matching, BAS reranking, repetition penalty, transition cost,
        kinematic-beat term or anchors, backtracking retry, snapping, smooth (PCHIP)
        warp (the warp is linear) or calm start and settle (the first pose holds until
        the first beat). The preset's tracker and foot locking are in :data:`PRESETS`.

        Parameters
        ----------
        **overrides
            Fields to change (an unknown name is an InputError).

        Returns
        -------
        SearchParams

        Examples
        --------
        >>> p = SearchParams.paper()
        >>> p.set_sizes, p.distortion, (p.sigma_min, p.sigma_max), p.rerank
        ((1,), 'eq5', (0.5, 2.0), 1)
        """
        return cls.from_kwargs(cls(**PAPER_SEARCH), **overrides)


@dataclass(frozen=True)
class Preset:
    """A whole configuration: the beat tracker, the search and foot locking.

    Attributes
    ----------
    name : str
        ``"default"`` or ``"paper"``.
    tracker : str
        :func:`dancegraph.audio.beats.detect_beats` ``method``.
    tracker_params : dict
        Its parameters (the paper preset: the causal filter, ``zero_phase=False``).
    search : SearchParams
    foot_lock : bool
    """

    name: str
    tracker: str
    tracker_params: dict = field(default_factory=dict)
    search: SearchParams = field(default_factory=SearchParams)
    foot_lock: bool = True


#: The presets by name.
PRESETS: dict[str, Preset] = {
    "default": Preset("default", "default", {}, SearchParams(), True),
    "paper": Preset("paper", "paper", {"zero_phase": False}, SearchParams.paper(), False),
}


def preset(name: str) -> Preset:
    """The :class:`Preset` called ``name`` (an InputError names the valid ones).

    Examples
    --------
    >>> preset("paper").tracker, preset("paper").foot_lock
    ('paper', False)
    """
    try:
        return PRESETS[name]
    except KeyError:
        raise InputError(f"unknown preset {name!r} (use {' or '.join(map(repr, PRESETS))})"
                         ) from None
