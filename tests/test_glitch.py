"""Capture glitches: short ones repaired, NaN runs and long ones cut into NAME#k clips."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from conftest import CMU, require_path
from humanoid import known_motion, write_bvh

from dancegraph.motion import quat
from dancegraph.motion.bvh import parse_bvh
from dancegraph.motion.glitch import JUMP_FACTOR, clean, find_glitches
from dancegraph.motion.io import load_motion
from dancegraph.motion.kinematics import forward_kinematics
from dancegraph.motion.library import load_library


@pytest.fixture(scope="module")
def smooth():
    return parse_bvh(write_bvh(known_motion(n=240, seed=4, fps=60.0), style="mixamo"))


def _pop(m, frames, joint="mixamorig:LeftForeArm", angle=2.0):
    """A rotation pop of ``angle`` radians on ``joint`` at ``frames``."""
    rot = m.rotations.copy()
    j = m.skeleton.index(joint)
    kick = quat.from_axis_angle(np.array([0.0, 0.0, 1.0]), np.array(angle))
    rot[frames, j] = quat.qmul(np.broadcast_to(kick, (len(frames), 4)), rot[frames, j])
    return m.with_arrays(rotations=rot)


def test_smooth_motion_is_untouched(smooth):
    pieces, report = clean(smooth)
    assert not report.changed and report.jumps == []
    assert len(pieces) == 1 and pieces[0].motion is not smooth
    np.testing.assert_array_equal(pieces[0].motion.rotations, smooth.rotations)


@pytest.mark.parametrize("frames", [[100], [100, 101]])
def test_one_or_two_bad_frames_are_interpolated(smooth, frames):
    bad = _pop(smooth, frames)
    pieces, report = clean(bad)
    assert report.repaired == [(frames[0], frames[-1] + 1)] and report.cut == []
    (piece,) = pieces
    assert piece.motion.name == smooth.name and (piece.start, piece.stop) == (0, 240)
    fixed = forward_kinematics(piece.motion)
    truth = forward_kinematics(smooth)
    err = np.linalg.norm(fixed - truth, axis=2)
    assert err[frames].max() < 0.02          # the interpolation is near the true motion
    others = np.setdiff1d(np.arange(240), frames)
    assert err[others].max() == 0.0           # nothing else changes
    # the threshold is the stated multiple of the clip's own speed percentile
    step = np.linalg.norm(np.diff(truth[:, ~smooth.skeleton.end_sites], axis=0),
                          axis=2).max(axis=1)
    assert report.threshold == pytest.approx(
        JUMP_FACTOR * np.percentile(np.linalg.norm(np.diff(
            forward_kinematics(bad)[:, ~smooth.skeleton.end_sites], axis=0), axis=2)
            .max(axis=1), 99))
    assert report.threshold > 2 * np.percentile(step, 99)


def test_a_long_glitch_is_cut_with_file_frame_numbers(smooth):
    bad = _pop(smooth, list(range(120, 132)))
    pieces, report = clean(bad)
    assert report.cut == [(120, 132, "glitch")]
    assert [p.motion.name for p in pieces] == [f"{smooth.name}#1", f"{smooth.name}#2"]
    assert [(p.start, p.stop) for p in pieces] == [(0, 120), (132, 240)]
    np.testing.assert_array_equal(pieces[1].motion.rotations, smooth.rotations[132:])


def test_nan_runs_are_cut_not_dropping_the_clip(smooth):
    rot = smooth.rotations.copy()
    rot[50:60] = np.nan
    rot[200] = np.nan
    pieces, report = clean(smooth.with_arrays(rotations=rot), min_frames=10)
    assert [(a, b, why) for a, b, why in report.cut if why == "nan"] == [(50, 60, "nan"),
                                                                         (200, 201, "nan")]
    assert [(p.start, p.stop) for p in pieces] == [(0, 50), (60, 200), (201, 240)]
    assert all(np.isfinite(p.motion.rotations).all() for p in pieces)


def test_nan_frames_in_a_bvh_file_become_pieces_in_a_library(tmp_path):
    text = write_bvh(known_motion(n=300, seed=5), style="daz")
    head, _, rows = text.partition("Frame Time: ")
    ft, _, rows = rows.partition("\n")
    lines = rows.strip().split("\n")
    lines[140:145] = [" ".join(["nan"] * len(lines[0].split()))] * 5
    lines[280:282] = [" ".join(["nan"] * len(lines[0].split()))] * 2     # 18 frames left
    (tmp_path / "gap.bvh").write_text(f"{head}Frame Time: {ft}\n" + "\n".join(lines) + "\n")
    with pytest.raises(Exception, match="NaN"):
        load_motion(tmp_path / "gap.bvh")      # a single file: an error naming the line
    lib = load_library(tmp_path)
    assert lib.names == ["gap#1", "gap#2"] and lib.clip_frames == [(0, 140), (145, 280)]
    assert lib.sources[0].left_out == [("gap", 140, 145, "nan"), ("gap", 280, 282, "nan"),
                                       ("gap", 282, 300, "too short")]


def test_cmu_60_08_glitches(tmp_path):
    m = load_motion(require_path(CMU / "60_08.amc"), fps=60)
    thr, short, long, jumps = find_glitches(m)
    assert (430, 431) in short                 # one bad frame: repaired
    assert any(a <= 3073 < b for a, b in long)  # the left femur flips for 0.3 s: cut
    pieces, report = clean(m)
    assert [p.motion.name for p in pieces] == ["60_08#1", "60_08#2"]
    keep = ~m.skeleton.end_sites
    before = forward_kinematics(m[425:436])[:, keep]
    after = forward_kinematics(pieces[0].motion[425:436])[:, keep]

    def top_speed(p):
        return np.linalg.norm(np.diff(p, axis=0), axis=2).max() * 60   # m/s

    assert top_speed(before) > 13.0              # 22 cm in a frame at 60 fps
    assert top_speed(after) < 0.5 * top_speed(before)
    # the library does the same
    for f in ("60.asf", "60_08.amc"):
        shutil.copyfile(CMU / f, tmp_path / f)
    lib = load_library(tmp_path)
    assert lib.names == ["60_08#1", "60_08#2"]
    assert lib.sources[0].glitches.repaired == [(430, 431)]
