"""The trackers' parameters at the boundary, onset features, and the facade's contract."""

from __future__ import annotations

import dataclasses
import inspect

import numpy as np
import pytest

from dancegraph.audio import beats as beats_mod
from dancegraph.audio.beats import PaperParams, detect_beats, make_beats
from dancegraph.audio.demo import demo_song
from dancegraph.audio.downbeats import estimate_downbeats
from dancegraph.audio.onset import onset_envelope, onset_features
from dancegraph.audio.paper import paper_beats
from dancegraph.audio.tracker import TrackerParams, track_beats
from dancegraph.errors import InputError

SR = 22050

#: One refused boundary value per field (every field must be listed).
TRACKER_BAD = {
    "min_bpm": 9.9, "max_bpm": 55.0, "prior_bpm": 0, "prior_octaves": 0.0,
    "tempo_band": 0.99, "transition_lambda": -1.0, "observation_lambda": 1,
    "activation_scale": 0.0, "low_weight": -0.1, "fps": 9.0, "tempo_harmonics": 0,
    "coarse_pass": 1, "level_contrast": -0.01, "tempo_spread": -1.0, "silence_db": 0.0,
    "coarse_lambda": -1.0, "swing_check": "yes", "swing_ratio": 0.0, "downbeats": None,
    "swing_local": 0, "swing_window": 3, "swing_local_ratio": 0.0, "swing_local_quiet": 0.0,
}
PAPER_BAD = {
    "cutoff_hz": 11025.0, "order": 0, "frame_size": 1, "overlap": 1024,
    "analysis_sr": 999, "volume_step_db": -0.5, "time_step": -0.01,
    "threshold_db": float("inf"), "shift_db": -1.0, "period_fraction": 0.0,
    "min_bpm": 0.0, "max_bpm": 60.0, "zero_phase": "no",
}


@pytest.fixture(scope="module")
def clicks():
    y = np.zeros(SR * 8, dtype=np.float32)
    y[(np.arange(16) * 0.5 * SR).astype(int)] = 1.0
    return y


@pytest.mark.parametrize(("cls", "bad"), [(TrackerParams, TRACKER_BAD),
                                          (PaperParams, PAPER_BAD)])
def test_every_field_refuses_a_boundary_value(cls, bad):
    assert set(bad) == set(cls.names())
    for name, value in bad.items():
        with pytest.raises(InputError, match=rf"^{cls.kind} parameter {name}=") as exc:
            cls(**{name: value})
        assert "\n" not in str(exc.value)
    cls()   # the defaults are valid


def test_boundary_values_inside_the_range_are_accepted():
    TrackerParams(tempo_band=1.0, transition_lambda=0.0, observation_lambda=2,
                  low_weight=0.0, level_contrast=0.0, fps=20.0, coarse_lambda=None)
    PaperParams(overlap=1023, volume_step_db=0.0, time_step=0.0, threshold_db=-3.0)


def test_paper_params_defaults_are_paper_beats_defaults():
    sig = inspect.signature(paper_beats).parameters
    kw = {k: v.default for k, v in sig.items() if v.kind is inspect.Parameter.KEYWORD_ONLY}
    assert PaperParams().as_dict() == kw


def test_unknown_keyword_names_the_nearest_valid_one(clicks):
    with pytest.raises(InputError, match=r"unknown beat tracker parameter 'min_bmp' "
                                         r"\(did you mean 'min_bpm'\?\)"):
        detect_beats(clicks, SR, min_bmp=60)
    with pytest.raises(InputError, match=r"unknown paper tracker parameter 'cutof_hz' "
                                         r"\(did you mean 'cutoff_hz'\?\)"):
        detect_beats(clicks, SR, method="paper", cutof_hz=100)
    # a default-tracker name is unknown to the paper tracker, and the other way round
    with pytest.raises(InputError, match="unknown paper tracker parameter 'swing_check'"):
        detect_beats(clicks, SR, method="paper", swing_check=False)
    with pytest.raises(InputError, match="unknown beat tracker parameter 'shift_db'"):
        detect_beats(clicks, SR, shift_db=1.0)
    # values are checked before the silence shortcut
    with pytest.raises(InputError, match="fps="):
        detect_beats(np.zeros(SR * 3, np.float32), SR, fps=0)


def test_params_object_and_keywords(clicks):
    b = detect_beats(clicks, SR, params=TrackerParams(downbeats=False))
    assert b.meter == 0 and len(b.downbeats) == 0 and round(b.bpm) == 120
    b2 = detect_beats(clicks, SR, params=TrackerParams(downbeats=False), downbeats=True)
    assert b2.meter in (2, 3, 4) and len(b2.downbeats) > 0
    np.testing.assert_array_equal(b.times, b2.times)
    with pytest.raises(InputError, match="TrackerParams or a mapping"):
        detect_beats(clicks, SR, params=PaperParams())


def test_a_bug_inside_a_tracker_is_not_reported_as_a_bad_parameter(clicks, monkeypatch):
    def broken(*args, **kwargs):
        raise ValueError("internal bug")

    monkeypatch.setattr(beats_mod, "track_beats", broken)
    with pytest.raises(ValueError, match="internal bug"):
        detect_beats(clicks, SR)


def test_features_are_shared_and_checked(clicks):
    f = onset_features(clicks, SR)
    env, fps = onset_envelope(clicks, SR)
    np.testing.assert_array_equal(f.envelope, env)
    assert f.onset[1] == fps and f.spec.shape == f.flux.shape
    a, b = detect_beats(clicks, SR), detect_beats(clicks, SR, features=f)
    np.testing.assert_array_equal(a.times, b.times)
    np.testing.assert_array_equal(a.strength, b.strength)
    with pytest.raises(InputError, match="n_samples"):
        detect_beats(clicks[:-100], SR, features=f)
    with pytest.raises(InputError, match="low_weight=1.5, the tracker needs low_weight=2"):
        detect_beats(clicks, SR, features=f, low_weight=2.0)
    with pytest.raises(InputError, match="fps"):
        detect_beats(clicks, SR, features=onset_features(clicks, SR, fps=100))
    with pytest.raises(InputError, match="OnsetFeatures"):
        detect_beats(clicks, SR, features=(env, fps))


def test_tracker_returns_arrays_and_the_facade_builds_beats():
    y, sr = demo_song()
    f = onset_features(y, sr)
    times, curve, strength = track_beats(y, sr, f, TrackerParams())
    assert times.shape == curve.shape == strength.shape and np.all(np.diff(times) > 0)
    b = detect_beats(y, sr, features=f)
    np.testing.assert_array_equal(b.times, times)
    np.testing.assert_array_equal(b.tempo_curve, curve)
    assert b.bpm == 60.0 / np.median(np.diff(times))
    meter, down = estimate_downbeats(f.spec, f.flux, f.centres, f.fps, times)
    assert meter == 4 and set(down) <= set(times)


def test_make_beats_bpm_rule():
    assert make_beats([], [], [], method="x").bpm == 0.0
    assert make_beats([1.0], [97.0], [1.0], method="x").bpm == 97.0
    b = make_beats([0, 1, 3], [60, 60, 30], [1, 1, 1], method="x", meter=3)
    assert b.bpm == 40.0 and b.meter == 3 and b.times.dtype == np.float64
    assert dataclasses.is_dataclass(b)
