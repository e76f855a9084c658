"""A library with one broken clip loads without it, says which and why (issue 17).

The library is a folder of copies of real CMU clips plus a truncated and a garbled AMC;
without strict mode the good clips load as if the broken ones were not there, and a
warning names each broken clip with ``file:line: what``; strict mode (``strict=True``,
``DANCEGRAPH_STRICT_LIBRARY=1``, ``--strict``) refuses the library with that one line.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import warnings

import numpy as np
import pytest
from conftest import CMU, require_path

from dancegraph.errors import InputError, LibraryError
from dancegraph.graph.store import library_report, load_graph
from dancegraph.motion.bvh import save_bvh
from dancegraph.motion.check import check_library
from dancegraph.motion.io import load_motion
from dancegraph.motion.library import STRICT_ENV, LibraryWarning, load_library

GOOD = ("05_02.amc", "05_03.amc")
TRUNCATED_KEEP = 1000          # 05_04.amc cut after this line, inside frame 34 ...
TRUNCATED_LINE = 994           # ... whose frame number is on this line
GARBLED_LINE = 2001            # 05_05.amc: this line's first number replaced by "abc"


def _copy(folder, names=("05.asf", *GOOD)):
    for name in names:
        shutil.copyfile(require_path(CMU / name), folder / name)


@pytest.fixture
def broken(tmp_path):
    """05.asf, two good clips, 05_04.amc truncated mid-frame, 05_05.amc with a word where
    a number belongs."""
    folder = tmp_path / "lib"
    folder.mkdir()
    _copy(folder)
    lines = require_path(CMU / "05_04.amc").read_text().splitlines(keepends=True)
    (folder / "05_04.amc").write_text("".join(lines[:TRUNCATED_KEEP]))
    lines = (CMU / "05_05.amc").read_text().splitlines(keepends=True)
    bone, *values = lines[GARBLED_LINE - 1].split()
    lines[GARBLED_LINE - 1] = " ".join([bone, "abc", *values[1:]]) + "\n"
    (folder / "05_05.amc").write_text("".join(lines))
    return folder


def _clean(tmp_path):
    folder = tmp_path / "clean"
    folder.mkdir()
    _copy(folder)
    return folder


def test_broken_clips_are_left_out_with_a_warning_naming_them(broken, tmp_path):
    with pytest.warns(LibraryWarning) as caught:
        lib = load_library(broken)
    said = [str(w.message) for w in caught]
    assert any(m.startswith(f"05_04.amc:{TRUNCATED_LINE}: frame 34 lacks bone")
               and "left out of the library" in m for m in said), said
    assert any(m.startswith(f"05_05.amc:{GARBLED_LINE}: bone ") and "not a number: 'abc'" in m
               for m in said), said
    assert lib.names == ["05_02", "05_03"]
    assert [(f.name, why.split(":")[1]) for f, why in lib.skipped] == [
        ("05_04.amc", str(TRUNCATED_LINE)), ("05_05.amc", str(GARBLED_LINE))]
    assert all("\n" not in why for _, why in lib.skipped)
    # the clips kept are exactly what a folder without the broken ones gives
    with warnings.catch_warnings():
        warnings.simplefilter("error", LibraryWarning)
        clean = load_library(_clean(tmp_path))
    assert clean.skipped == [] and lib.names == clean.names
    for a, b in zip(lib.clips, clean.clips, strict=True):
        np.testing.assert_array_equal(a.rotations, b.rotations)
        np.testing.assert_array_equal(a.root_positions, b.root_positions)
    assert lib.fingerprint == clean.fingerprint


def test_strict_refuses_with_the_one_line_error(broken, monkeypatch):
    with pytest.raises(InputError) as info:
        load_library(broken, strict=True)
    text = str(info.value)
    assert text == (f"{broken / '05_04.amc'}:{TRUNCATED_LINE}: frame 34 lacks bone "
                    "'lfemur' (23 of 29 bones missing)")
    monkeypatch.setenv(STRICT_ENV, "1")
    with pytest.raises(InputError, match=f"05_04.amc:{TRUNCATED_LINE}: "):
        load_library(broken)
    with pytest.warns(LibraryWarning):            # strict=False wins over the variable
        assert len(load_library(broken, strict=False)) == 2


def test_a_missing_or_broken_skeleton_leaves_out_its_clips(tmp_path):
    folder = tmp_path / "lib"
    folder.mkdir()
    _copy(folder)
    shutil.copyfile(require_path(CMU / "60_10.amc"), folder / "60_10.amc")   # no 60.asf
    with pytest.warns(LibraryWarning, match=r"60_10\.amc: skeleton file 60\.asf not found"):
        lib = load_library(folder)
    assert lib.names == ["05_02", "05_03"]
    # a garbled ASF: every clip on it is unusable, and so the library
    asf = (folder / "05.asf").read_text().replace("dof rx ry rz", "dof rx ry qq", 1)
    (folder / "05.asf").write_text(asf)
    (folder / "60_10.amc").unlink()
    with pytest.raises(InputError, match=r"05\.asf:\d+: unsupported dof 'qq'$"):
        load_library(folder, strict=True)
    with pytest.warns(LibraryWarning, match=r"05_0[23]\.amc: skeleton 05\.asf:\d+: unsupported"), \
            pytest.raises(LibraryError, match=r"no usable clips: 2 clip file\(s\) cannot be "
                          r"read \(05_02\.amc: skeleton 05\.asf:\d+: unsupported dof"):
        load_library(folder)


def test_a_clip_without_frames_is_listed_as_unusable(tmp_path):
    # A BVH with "Frames: 0" (a skeleton without motion) vanished from the graph without a
    # word: no warning, not in Library.skipped; library check called it suspicious.
    folder = tmp_path / "lib"
    folder.mkdir()
    _copy(folder)
    save_bvh(load_motion(folder / "05_03.amc")[:0], folder / "still.bvh")
    with pytest.warns(LibraryWarning, match=r"still\.bvh: the clip has no frames; .*left out"):
        lib = load_library(folder)
    assert lib.names == ["05_02", "05_03"]
    assert [(f.name, why) for f, why in lib.skipped] == [
        ("still.bvh", "still.bvh: the clip has no frames")]
    with pytest.raises(LibraryError, match=r"still\.bvh: the clip has no frames$"):
        load_library(folder, strict=True)
    assert [f for f, _ in check_library(folder).unusable] == ["still.bvh"]


def test_library_check_lists_the_broken_clips_as_unusable(broken):
    report = check_library(broken)
    assert report.status == 1
    assert [f for f, _ in report.unusable] == ["05_04.amc", "05_05.amc"]
    assert [c.file for c in report.clips] == list(GOOD)
    data = report.to_json()
    assert [u["file"] for u in data["unusable"]] == ["05_04.amc", "05_05.amc"]
    assert data["unusable"][1]["error"].startswith(f"05_05.amc:{GARBLED_LINE}: ")


def _run(*argv, env=None):
    return subprocess.run([sys.executable, "-m", "dancegraph", *argv], capture_output=True,
                          text=True, timeout=600, env=env, stdin=subprocess.DEVNULL)


def test_cli_library_check_and_graph_build(broken, tmp_path):
    r = _run("library", "check", str(broken))
    assert r.returncode == 1, r.stderr
    assert f"05_04.amc: UNUSABLE (cannot be read; left out of the library): 05_04.amc:" \
           f"{TRUNCATED_LINE}: frame 34 lacks bone" in r.stdout
    assert "05_05.amc: UNUSABLE" in r.stdout and "05_02: ok" in r.stdout
    r = _run("library", "check", str(broken), "--json")
    assert [u["file"] for u in json.loads(r.stdout)["unusable"]] == ["05_04.amc", "05_05.amc"]
    for argv in (["library", "check", str(broken), "--strict"],
                 ["graph", "build", str(broken), "-o", str(tmp_path / "s.graph"), "--strict"]):
        r = _run(*argv)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
        assert lines[0] == (f"dancegraph: error: {broken / '05_04.amc'}:{TRUNCATED_LINE}: "
                            "frame 34 lacks bone 'lfemur' (23 of 29 bones missing)")
    assert not (tmp_path / "s.graph").exists()
    out = tmp_path / "lib.graph"
    r = _run("graph", "build", str(broken), "-o", str(out))
    assert r.returncode == 0 and out.is_file(), r.stderr
    warned = [ln for ln in r.stderr.splitlines() if ln.startswith("dancegraph: warning: 05_0")]
    assert [w.split(":")[2].strip() for w in warned] == ["05_04.amc", "05_05.amc"], r.stderr
    assert all("left out of the library" in w for w in warned)


def test_a_cached_graph_says_it_again_and_strict_still_refuses(broken, monkeypatch):
    with pytest.warns(LibraryWarning):
        first = load_graph(broken)
    assert first.library["skipped"][0].startswith("05_04.amc:")
    with pytest.warns(LibraryWarning) as caught:       # from the cache: no clip is parsed
        again = load_graph(broken)
    assert again.library == first.library
    rep = library_report(again)                      # report.json's "library" entry
    assert rep["skipped"] == first.library["skipped"] and len(rep["skipped"]) == 2
    assert rep["skipped"][1].startswith("05_05.amc:") and rep["clips"] == len(again.clip_names)
    assert [str(w.message).split(":")[0] for w in caught] == ["05_04.amc", "05_05.amc"]
    monkeypatch.setenv(STRICT_ENV, "1")
    with pytest.raises(LibraryError, match=f"05_04.amc:{TRUNCATED_LINE}: frame 34"):
        load_graph(broken)
