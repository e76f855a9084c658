"""Beat metrics: one-to-one matching, the paper's rates, mir_eval scores with the 5 s trim,
and the dataset evaluation."""

from __future__ import annotations

import math

import mir_eval
import numpy as np
import pytest

from dancegraph.audio.beats import write_beats_file
from dancegraph.audio.demo import demo_song, demo_song_beats
from dancegraph.audio.io import save_audio
from dancegraph.errors import InputError
from dancegraph.metrics.beats import (
    TRIM_NOTE,
    annotated_files,
    beat_scores,
    downbeat_f_measure,
    evaluate_beats,
    match_beats,
    paper_rates,
)


def test_match_is_one_to_one_and_closest_first():
    # two estimates near one reference: only the closer one matches
    assert match_beats([1.0], [0.95, 1.01]) == [(0, 1)]
    # one estimate between two references: used once
    assert len(match_beats([1.0, 1.1], [1.05])) == 1
    # outside ±70 ms: no match; exactly 70 ms: a match
    assert match_beats([1.0], [1.071]) == []
    assert match_beats([1.0], [1.07]) == [(0, 0)]
    assert match_beats([], [1.0]) == [] and match_beats([1.0], []) == []


def test_paper_rates_counts():
    ref = np.arange(6.0, 16.0, 1.0)                 # 10 beats after the trim
    est = np.concatenate([ref[:8] + 0.02, [6.5, 7.5]])   # 8 caught, 2 redundant, 2 missed
    r = paper_rates(ref, est)
    assert r["n_reference"] == 10 and r["n_estimated"] == 10 and r["n_matched"] == 8
    assert r["redundant_rate"] == pytest.approx(0.2)
    assert r["missing_rate"] == pytest.approx(0.2)


def test_trim_applies_to_both_sides():
    ref = np.arange(0.5, 12.0, 0.5)
    est = np.concatenate([np.arange(0.7, 5.0, 0.3), ref[ref >= 5.0]])  # junk before 5 s
    s = beat_scores(ref, est)
    assert s["f_measure"] == pytest.approx(1.0)
    assert s["redundant_rate"] == 0.0 and s["missing_rate"] == 0.0
    assert s["n_reference"] == int(np.sum(ref >= 5.0))
    r = paper_rates(ref, est, trim=False)
    assert r["redundant_rate"] > 0
    assert "5 s" in TRIM_NOTE


def test_scores_agree_with_mir_eval():
    rng = np.random.default_rng(0)
    ref = np.arange(0.0, 30.0, 0.52)
    est = np.sort(np.concatenate([ref[::2] + rng.normal(0, 0.02, len(ref[::2])),
                                  rng.uniform(5, 30, 5)]))
    s = beat_scores(ref, est)
    r, e = mir_eval.beat.trim_beats(ref), mir_eval.beat.trim_beats(est)
    assert s["f_measure"] == pytest.approx(mir_eval.beat.f_measure(r, e))
    c = mir_eval.beat.continuity(r, e)
    assert s["cmlt"] == pytest.approx(c[1]) and s["amlt"] == pytest.approx(c[3])
    assert s["p_score"] == pytest.approx(mir_eval.beat.p_score(r, e))
    assert 0 < s["missing_rate"] < 1 and 0 < s["redundant_rate"] < 1


def test_double_tempo_and_offbeat_are_amlt_but_not_f():
    ref = np.arange(0.0, 30.0, 0.5)
    double = np.arange(0.0, 30.0, 0.25)
    offbeat = ref + 0.25
    for est in (double, offbeat):
        s = beat_scores(ref, est)
        assert s["amlt"] > 0.9 and s["cmlt"] < 0.1
        assert s["f_measure"] < 0.7


def test_empty_inputs():
    s = beat_scores(np.arange(0, 4, 0.5), np.arange(0, 10, 0.5))
    assert math.isnan(s["f_measure"]) and s["n_reference"] == 0
    s = beat_scores(np.arange(0, 20, 0.5), [])
    assert s["f_measure"] == 0.0 and s["missing_rate"] == 1.0 and s["redundant_rate"] == 0.0
    assert s["cmlt"] == 0.0 and s["amlt"] == 0.0
    assert math.isnan(downbeat_f_measure([1.0, 3.0], [1.0]))
    assert downbeat_f_measure(np.arange(0, 20, 2.0), np.arange(0, 20, 2.0)) == 1.0


def test_evaluate_beats_rows_mean_and_warnings(tmp_path):
    y, sr = demo_song()
    ref, down = demo_song_beats()
    save_audio(tmp_path / "demo.wav", y, sr)
    write_beats_file(tmp_path / "demo.beats", ref)
    write_beats_file(tmp_path / "demo.downbeats", down)
    save_audio(tmp_path / "quiet.flac", np.zeros(sr * 8, np.float32), sr)
    write_beats_file(tmp_path / "quiet.beats", ref[ref < 8])
    save_audio(tmp_path / "short.wav", y[: sr * 4], sr)     # no reference beat after 5 s
    write_beats_file(tmp_path / "short.beats", ref[ref < 4])
    save_audio(tmp_path / "alone.wav", y[: sr * 2], sr)     # no .beats: not listed
    files = annotated_files([tmp_path])
    assert [f.name for f in files] == ["demo.wav", "quiet.flac", "short.wav"]
    with pytest.warns(UserWarning, match=r"quiet\.flac: audio is silent"):
        rows, mean = evaluate_beats(files)
    demo, quiet, short = rows
    assert demo["f_measure"] > 0.9 and demo["downbeat_f_measure"] > 0.9
    assert demo["skipped"] is None and demo["n_reference"] == int(np.sum(ref >= 5))
    assert quiet["f_measure"] == 0.0 and quiet["n_estimated"] == 0
    assert short["skipped"] and math.isnan(short["f_measure"])
    assert mean["n_files"] == 2
    assert mean["f_measure"] == pytest.approx((demo["f_measure"] + 0.0) / 2)
    assert mean["downbeat_f_measure"] == demo["downbeat_f_measure"]
    with pytest.raises(InputError, match="not a folder"):
        annotated_files([tmp_path / "nowhere"])
    rows, mean = evaluate_beats([])
    assert rows == [] and mean["n_files"] == 0 and math.isnan(mean["f_measure"])
