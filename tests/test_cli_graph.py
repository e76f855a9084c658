"""``dancegraph graph build|info|plot|walk`` end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import CMU, require_path
from test_graph import dance_clip, dancer

from dancegraph.cli import main


@pytest.fixture(scope="module")
def cmu_graph(tmp_path_factory) -> tuple[str, str]:
    cmu = require_path(CMU)
    out = tmp_path_factory.mktemp("g") / "lib.graph"
    mp = pytest.MonkeyPatch()
    mp.setenv("DANCEGRAPH_CACHE", str(tmp_path_factory.mktemp("cache")))
    mp.setenv("DANCEGRAPH_NO_PROGRESS", "1")
    try:
        assert main(["graph", "build", str(cmu), "-o", str(out)]) == 0
    finally:
        mp.undo()
    return str(cmu), str(out)


def test_build_info_json(cmu_graph, capsys):
    _, out = cmu_graph
    capsys.readouterr()
    assert main(["graph", "info", out, "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    for key in ("clips", "segments", "big", "tiny", "edges", "cross_clip_transitions",
                "scc_fraction", "build_seconds"):
        assert key in info
    # 35 files; 05_17, 60_08 and 60_15 are cut around capture glitches (more clips than files)
    assert info["clips"] >= 35 and info["big"] + info["tiny"] == info["segments"]
    assert info["edges"] > info["segments"] and 0 < info["scc_fraction"] <= 1
    assert main(["graph", "info", out]) == 0
    assert "cross_clip_transitions" in capsys.readouterr().out


def test_build_refuses_overwrite(cmu_graph, capsys):
    cmu, out = cmu_graph
    assert main(["graph", "build", cmu, "-o", out]) == 2
    assert "already exists" in capsys.readouterr().err


def test_plot(cmu_graph, tmp_path, capsys):
    _, out = cmu_graph
    png = tmp_path / "graph.png"
    assert main(["graph", "plot", out, "-o", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    size = png.stat().st_size
    assert main(["graph", "plot", out, "-o", str(png)]) == 2
    assert png.stat().st_size == size


def test_walk_writes_bvh_deterministically(cmu_graph, tmp_path):
    _, out = cmu_graph
    from dancegraph.motion.io import load_motion

    a, b = tmp_path / "a.bvh", tmp_path / "b.bvh"
    assert main(["graph", "walk", out, "--seconds", "5", "-o", str(a), "--seed", "4"]) == 0
    assert main(["graph", "walk", out, "--seconds", "5", "-o", str(b), "--seed", "4"]) == 0
    assert a.read_bytes() == b.read_bytes()
    m = load_motion(a)
    assert m.n_frames == 150 and m.fps == pytest.approx(30.0)
    assert np.linalg.norm(np.diff(m.root_positions, axis=0), axis=1).max() < 0.1
    assert main(["graph", "walk", out, "--seconds", "5", "-o", str(a)]) == 2


def test_constructed_bvh_library(tmp_path, capsys):
    from dancegraph.motion.bvh import save_bvh

    lib = tmp_path / "lib"
    lib.mkdir()
    sk = dancer()
    for s in range(3):
        save_bvh(dance_clip(sk, 10.0, s, f"c{s}", fps=30.0), lib / f"c{s}.bvh")
    out = tmp_path / "c.graph"
    assert main(["graph", "build", str(lib), "-o", str(out), "--fps", "24"]) == 0
    assert "wrote" in capsys.readouterr().out
    assert main(["graph", "info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["clips"] == 3 and info["fps"] == 24.0
    png = tmp_path / "c.png"
    png.write_bytes(b"old")
    assert main(["graph", "plot", str(out), "-o", str(png), "--force"]) == 0
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_bad_input_is_one_line(tmp_path, capsys):
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["graph", "build", str(empty), "-o", str(tmp_path / "x.graph")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dancegraph: error:") and err.count("\n") == 1
    junk = tmp_path / "junk.graph"
    junk.write_text("hello")
    assert main(["graph", "info", str(junk)]) == 2
    assert "junk.graph" in capsys.readouterr().err
    assert main(["graph", "walk", str(junk), "--seconds", "-1", "-o",
                 str(tmp_path / "w.bvh")]) == 2
    capsys.readouterr()
    # non-finite or runaway sizes are refused before any work, in one line
    for argv in (["walk", str(junk), "--seconds", "inf"], ["walk", str(junk), "--seconds", "nan"],
                 ["build", str(empty), "--fps", "inf"], ["build", str(empty), "--fps", "1e5"]):
        assert main(["graph", *argv, "-o", str(tmp_path / "out")]) == 2, argv
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and ("--seconds" in err or "--fps" in err), err
    assert not (tmp_path / "out").exists()


def test_outputs_of_another_format_are_refused(tmp_path, capsys):
    # graph build -o lib.bvh wrote an npz archive named .bvh (which a library folder then
    # reads as a broken clip); graph walk -o walk.txt wrote a BVH named .txt
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["graph", "build", str(empty), "-o", str(tmp_path / "lib.bvh")]) == 2
    assert capsys.readouterr().err == \
        f"dancegraph: error: {tmp_path / 'lib.bvh'}: output must be a .graph or .npz file\n"
    junk = tmp_path / "junk.graph"
    junk.write_text("hello")
    assert main(["graph", "walk", str(junk), "-o", str(tmp_path / "walk.txt")]) == 2
    assert capsys.readouterr().err == \
        f"dancegraph: error: {tmp_path / 'walk.txt'}: output must be a .bvh file\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["empty", "junk.graph"]


def test_build_with_reference_skeleton(tmp_path, capsys):
    from dancegraph.graph.build import MotionGraph
    from dancegraph.motion.io import load_motion

    src = require_path(CMU)
    lib = tmp_path / "lib"
    lib.mkdir()
    for name in ("05.asf", "05_02.amc", "60.asf", "60_10.amc"):
        (lib / name).symlink_to(src / name)
    sk05 = load_motion(src / "05_02.amc").skeleton
    sk60 = load_motion(src / "60_10.amc", fps=60).skeleton
    for choice, want in ((None, sk60), ("05.asf", sk05)):
        out = tmp_path / f"{choice}.graph"
        args = ["graph", "build", str(lib), "-o", str(out), "--no-cache"]
        assert main(args + (["--skeleton", choice] if choice else [])) == 0, capsys.readouterr()
        got = MotionGraph.load(out).skeleton
        np.testing.assert_allclose(got.offsets, want.offsets)


def test_warnings_are_printed_when_the_build_fails(tmp_path, capsys):
    src = require_path(CMU)
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "77.asf").write_bytes((src / "05.asf").read_bytes())
    lines = (src / "05_03.amc").read_text().splitlines(keepends=True)
    (lib / "77_01.amc").write_text("".join(lines[:lines.index("21\n")]))   # 20 frames
    assert main(["graph", "build", str(lib), "-o", str(tmp_path / "x.graph")]) == 2
    err = capsys.readouterr().err.splitlines()
    assert any("warning: 77_01.amc: frame rate unknown" in e for e in err)
    assert any("warning: clips too short" in e and "77_01" in e for e in err)
    assert err[-1].startswith("dancegraph: error:") and "long enough" in err[-1]
    assert not (tmp_path / "x.graph").exists()


def test_build_without_library_argument_uses_dancegraph_library(tmp_path, capsys,
                                                                 monkeypatch):
    from dancegraph.motion.bvh import save_bvh

    lib = tmp_path / "lib"
    lib.mkdir()
    for s in range(2):
        save_bvh(dance_clip(dancer(), 10.0, s, f"c{s}", fps=30.0), lib / f"c{s}.bvh")
    monkeypatch.delenv("DANCEGRAPH_LIBRARY", raising=False)
    out = tmp_path / "g.graph"
    assert main(["graph", "build", "-o", str(out)]) == 0     # nothing set up: embedded
    capsys.readouterr()
    assert main(["graph", "info", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["clips"] >= 8
    monkeypatch.setenv("DANCEGRAPH_LIBRARY", str(lib))
    assert main(["graph", "build", "-o", str(out), "--force"]) == 0
    assert capsys.readouterr().out.startswith(f"wrote {out}")
    assert main(["graph", "info", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["clips"] == 2


def test_build_params_on_the_command_line(tmp_path, capsys):
    from dancegraph.motion.bvh import save_bvh

    lib = tmp_path / "lib"
    lib.mkdir()
    for s in range(3):
        save_bvh(dance_clip(dancer(), 8.0, s, f"c{s}", fps=30.0), lib / f"c{s}.bvh")
    out = tmp_path / "c.graph"
    assert main(["graph", "build", str(lib), "-o", str(out), "--param", "max_out=2",
                 "--param", "threshold_percentile=12"]) == 0
    from dancegraph.graph.model import MotionGraph

    g = MotionGraph.load(out)
    assert g.params["max_out"] == 2 and g.params["threshold_percentile"] == 12.0
    capsys.readouterr()
    for bad, text in ((["--param", "max_outs=2"], "did you mean 'max_out'"),
                      (["--param", "max_out=0"], "build parameter max_out=0: must be >= 1"),
                      (["--param", "max_out"], "expected NAME=VALUE"),
                      (["--param", "max_out=two"], "max_out='two': expected int")):
        assert main(["graph", "build", str(lib), "-o", str(tmp_path / "x.graph"), *bad]) == 2
        err = capsys.readouterr().err
        assert text in err and err.count("\n") == 1, err


@pytest.fixture(scope="module")
def example_folder(tmp_path_factory):
    from dancegraph.examples import example_library
    from dancegraph.motion.bvh import save_bvh

    folder = tmp_path_factory.mktemp("examplelib")
    for m in example_library():
        save_bvh(m, folder / f"{m.name}.bvh")
    return folder


def test_build_exact_and_on_two_workers(example_folder, tmp_path, monkeypatch):
    from conftest import require_module

    from dancegraph.graph.model import MotionGraph

    monkeypatch.setenv("DANCEGRAPH_NO_PROGRESS", "1")
    monkeypatch.setenv("DANCEGRAPH_CACHE", str(tmp_path / "cache"))
    one, exact = tmp_path / "one.graph", tmp_path / "exact.graph"
    assert main(["graph", "build", str(example_folder), "-o", str(one), "--no-cache",
                 "--param", "block=8"]) == 0
    assert main(["graph", "build", str(example_folder), "-o", str(exact), "--exact",
                 "--no-cache"]) == 0
    assert MotionGraph.load(exact).params["exact"] is True
    assert MotionGraph.load(one).params["exact"] is False
    assert not any((tmp_path / "cache" / "scratch").iterdir())     # scratch cleaned
    require_module("distributed")
    two = tmp_path / "two.graph"
    assert main(["graph", "build", str(example_folder), "-o", str(two), "--no-cache",
                 "--param", "block=8", "--workers", "2"]) == 0
    with np.load(one) as a, np.load(two) as b:
        assert a.files == b.files
        for k in a.files:
            if k != "meta":
                np.testing.assert_array_equal(a[k], b[k], err_msg=k)
        ma, mb = json.loads(bytes(a["meta"])), json.loads(bytes(b["meta"]))
    timing = {k for k in ma["stats"] if k.endswith("_seconds")}
    for m in (ma, mb):
        m["stats"] = {k: v for k, v in m["stats"].items() if k not in timing}
    assert ma == mb


def test_build_bad_workers_is_a_one_line_error(example_folder, tmp_path, capsys):
    assert main(["graph", "build", str(example_folder), "-o", str(tmp_path / "x.graph"),
                 "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert "workers" in err and "Traceback" not in err
