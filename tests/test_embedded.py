"""The embedded default library: what it holds, how it is built, and the main job on it.

The library tests need nothing outside the package; the rebuild tests read the original
CMU files from the shared data.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import CMU, require_path

from dancegraph import data
from dancegraph._util import cache_dir
from dancegraph.errors import LibraryError
from dancegraph.graph.build import build_graph
from dancegraph.motion import embedded
from dancegraph.motion.bvh import save_bvh
from dancegraph.motion.kinematics import resample
from dancegraph.motion.library import load_library
from dancegraph.pipeline import library_report, load_graph, run_demo

NPZ = data.embedded_library_path() / data.EMBEDDED_FILE


def test_the_shipped_file_is_small_and_acknowledges_cmu():
    assert NPZ.is_file() and NPZ.stat().st_size <= 5_000_000
    ack = (data.embedded_library_path() / "ACKNOWLEDGEMENT.txt").read_text()
    assert "obtained from mocap.cs.cmu.edu" in ack and "NSF EIA-0196217" in ack
    for clip in embedded.CLIPS:
        assert clip in ack


def test_embedded_library_holds_the_eight_clips_on_one_skeleton():
    lib = embedded.load_embedded()
    assert lib.names == list(embedded.CLIPS)
    assert sum(n.startswith("05_") for n in lib.names) == 4
    assert sum(n.startswith("60_") for n in lib.names) == 4
    assert lib.reference == "60.asf" and lib.fps_sources == ["embedded"] * 8
    for m in lib.clips:
        assert m.skeleton is lib.skeleton and m.fps == 30.0
        assert np.allclose(np.linalg.norm(m.rotations, axis=-1), 1.0, atol=1e-9)
        assert np.isfinite(m.root_positions).all()
    # frame counts follow the registry's (native frames at 120 or 60 fps, now at 30)
    for m in lib.clips:
        e = data.registry_entry(f"{m.name}.amc")
        assert m.n_frames == round(e.frames * 30.0 / e.fps)
    assert 150 < lib.seconds < 220
    # a dancer stands about 1.7 m tall on the CMU skeleton (metres, Y up)
    assert 1.4 < lib.skeleton.height() < 2.0
    assert len(set(lib.sha256)) == 8 and lib.folder == data.embedded_library_path()


def test_load_dispatches_and_refuses_another_skeleton():
    assert embedded.is_embedded(data.embedded_library_path())
    assert embedded.load(data.embedded_library_path()).names == list(embedded.CLIPS)
    with pytest.raises(LibraryError, match="already on the 60.asf skeleton"):
        embedded.load(data.embedded_library_path(), skeleton="05")


def test_a_broken_file_is_a_one_line_error(tmp_path):
    bad = tmp_path / "x.npz"
    bad.write_bytes(b"not a zip")
    with pytest.raises(LibraryError, match="not a readable embedded library"):
        embedded.load_embedded(bad)
    np.savez(tmp_path / "y.npz", meta=np.array(json.dumps({"format": 99})))
    with pytest.raises(LibraryError, match="format 99"):
        embedded.load_embedded(tmp_path / "y.npz")
    with pytest.raises(LibraryError, match="missing"):
        embedded.load_embedded(tmp_path / "none.npz")


def test_the_graph_of_the_embedded_library_is_built_once_and_cached(monkeypatch):
    monkeypatch.delenv("DANCEGRAPH_LIBRARY", raising=False)
    assert not list(cache_dir("graphs").glob("*.graph"))
    g = load_graph()
    cached = sorted(cache_dir("graphs").glob("*.graph"))
    assert len(cached) == 1
    s = g.summary()
    assert g.clip_names == list(embedded.CLIPS) and s["segments"] > 100
    assert s["transitions"] > 50
    g2 = load_graph()                         # read back, not rebuilt
    assert sorted(cache_dir("graphs").glob("*.graph")) == cached
    assert g2.summary()["segments"] == s["segments"]
    rep = library_report(g2)
    assert rep["embedded"] is True and rep["clips"] >= 8 and "embedded" in rep["name"]


def test_demo_dances_from_the_embedded_library_without_configuration(tmp_path, monkeypatch):
    monkeypatch.delenv("DANCEGRAPH_LIBRARY", raising=False)
    import socket

    def no_network(*_args, **_kw):
        raise OSError("the network is not to be used")

    monkeypatch.setattr(socket.socket, "connect", no_network)
    out = run_demo(out_dir=tmp_path / "demo", video=False)
    report = json.loads((tmp_path / "demo" / "report.json").read_text())
    assert report["library"]["embedded"] is True and report["library"]["clips"] >= 8
    assert "dancegraph fetch" in report["library"]["name"]
    assert out["report"]["metrics"]["beat_sets_filled"] > 0.9
    played = {c for s in report["segments"] for c in s["clip"].split("->")}
    assert played and played <= set(embedded.CLIPS)


def test_the_report_names_a_folder_library(tmp_path, monkeypatch):
    lib = embedded.load_embedded()
    folder = tmp_path / "lib"
    folder.mkdir()
    for m in lib.clips[4:6]:
        save_bvh(resample(m, 30.0), folder / f"{m.name}.bvh")
    g = build_graph(load_library(folder), cache=False)
    rep = library_report(g)
    assert rep == {"name": f"the library folder {folder}", "folder": str(folder),
                   "embedded": False, "clips": 2, "skipped": []}


# ------------------------------------------------------------------- rebuilding


def test_rebuild_from_the_cmu_files_gives_the_shipped_arrays(tmp_path):
    src = require_path(CMU)
    out = embedded.build_embedded(src, tmp_path / "e.npz")
    with np.load(out) as a, np.load(NPZ) as b:
        assert sorted(a.files) == sorted(b.files)
        for k in a.files:
            assert np.array_equal(a[k], b[k]), k
    # the clips are the library loader's, resampled to 30 fps (float32 storage)
    sub = tmp_path / "sub"
    sub.mkdir()
    for name in ("05.asf", "60.asf", *(f"{c}.amc" for c in embedded.CLIPS)):
        (sub / name).symlink_to(src / name)
    ref = load_library(sub)
    got = embedded.load_embedded(out)
    assert got.reference == ref.reference
    for m, r in zip(got.clips, ref.clips, strict=True):
        r30 = resample(r, 30.0)
        assert m.n_frames == r30.n_frames
        assert np.abs(m.root_positions - r30.root_positions).max() < 1e-5
        assert np.abs(np.abs((m.rotations * r30.rotations).sum(-1)) - 1).max() < 1e-5


def test_rebuild_refuses_a_file_that_is_not_cmus(tmp_path):
    src = require_path(CMU)
    d = tmp_path / "cmu"
    d.mkdir()
    for name in ("05.asf", "60.asf", *(f"{c}.amc" for c in embedded.CLIPS)):
        (d / name).write_bytes((src / name).read_bytes())
    with open(d / "60_04.amc", "a") as f:
        f.write("\n")
    with pytest.raises(Exception, match="60_04.amc.*not CMU's original"):
        embedded.build_embedded(d, tmp_path / "e.npz")
    (d / "60_04.amc").unlink()
    with pytest.raises(Exception, match="60_04.amc.*not found"):
        embedded.build_embedded(d, tmp_path / "e.npz")
    assert not (tmp_path / "e.npz").exists()
