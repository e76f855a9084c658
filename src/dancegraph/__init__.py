"""dancegraph: turn a song into a dance.

Music analysis (beat tracking, WSOLA tempo editing), motion analysis (CMU mocap,
key-pose segments, a Kovar motion graph) and beat-matched motion synthesis.

The public API is re-exported here and imported lazily, so ``import dancegraph``
stays fast::

    import dancegraph as dg
    y, sr = dg.load_audio("song.wav")
    beats = dg.detect_beats(y, sr)
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {
    "load_motion": "dancegraph.motion.io",
    "save_bvh": "dancegraph.motion.bvh",
    "forward_kinematics": "dancegraph.motion.kinematics",
    "resample": "dancegraph.motion.kinematics",
    "load_library": "dancegraph.motion.library",
    "Skeleton": "dancegraph.motion.skeleton",
    "Motion": "dancegraph.motion.skeleton",
    "load_audio": "dancegraph.audio.io",
    "save_audio": "dancegraph.audio.io",
    "detect_beats": "dancegraph.audio.beats",
    "Beats": "dancegraph.audio.beats",
    "stretch": "dancegraph.audio.tsm",
    "edit_tempo": "dancegraph.audio.tsm",
    "TimeMap": "dancegraph.audio.tsm",
    "build_graph": "dancegraph.graph.build",
    "MotionGraph": "dancegraph.graph.build",
    "choreograph": "dancegraph.synth.search",
    "Dance": "dancegraph.synth.search",
    "render": "dancegraph.render.video",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'dancegraph' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(__all__)
