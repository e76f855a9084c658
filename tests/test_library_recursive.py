"""Libraries in subfolders: ``library.json``'s ``"recursive": true``.

Real CMU files copied into tmp folders (``05/`` with 05.asf and two 05 clips, ``60/`` with
60.asf and 60_10), and constructed edge cases: same stems, entries by relative path, a
nested library.json, folder links, the graph cache seeing the change.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from conftest import CMU, require_path

from dancegraph._util import cache_dir
from dancegraph.cli import main
from dancegraph.errors import InputError, LibraryError
from dancegraph.graph import store
from dancegraph.graph.params import BuildParams
from dancegraph.graph.store import graph_key, library_inputs, load_graph
from dancegraph.motion.check import check_library
from dancegraph.motion.library import library_listing, load_library, with_mirrors
from dancegraph.motion.style import library_json_styles

RECURSIVE = {"recursive": True}


def _copy(names: list[str], dst: Path) -> None:
    dst.mkdir(parents=True, exist_ok=True)
    for n in names:
        shutil.copyfile(require_path(CMU / n), dst / n)


def _cut_amc(src: Path, dst: Path, n_frames: int) -> None:
    """The first ``n_frames`` frames of a CMU AMC file."""
    out = []
    for line in require_path(src).read_text().splitlines(keepends=True):
        if line.strip() == str(n_frames + 1):
            break
        out.append(line)
    dst.parent.mkdir(parents=True, exist_ok=True)
    dst.write_text("".join(out))


def _json(folder: Path, doc: dict) -> None:
    (folder / "library.json").write_text(json.dumps(doc))


@pytest.fixture
def tree(tmp_path: Path) -> Path:
    """``lib/05/{05.asf, 05_02.amc, 05_10.amc}`` and ``lib/60/{60.asf, 60_10.amc}``."""
    root = tmp_path / "lib"
    _copy(["05.asf", "05_02.amc", "05_10.amc"], root / "05")
    _copy(["60.asf", "60_10.amc"], root / "60")
    return root


@pytest.fixture
def flat(tmp_path: Path) -> Path:
    """The same five files directly in one folder."""
    root = tmp_path / "flat"
    _copy(["05.asf", "05_02.amc", "05_10.amc", "60.asf", "60_10.amc"], root)
    return root


def test_recursive_reads_every_subfolder_like_the_flat_folder(tree, flat):
    with pytest.raises(LibraryError) as info:            # not recursive: refused, and told
        load_library(tree)
    msg = str(info.value)
    assert "\n" not in msg and "3 are in its subfolders (05/, 60/)" in msg
    assert "a library is one folder, give one of them" in msg
    assert f'read them all with "recursive": true in {tree / "library.json"}' in msg

    _json(tree, RECURSIVE)
    lib = load_library(tree)
    ref = load_library(flat)
    assert lib.recursive and not ref.recursive
    assert lib.names == ref.names == ["05_02", "05_10", "60_10"]
    assert lib.files == [tree / "05" / "05_02.amc", tree / "05" / "05_10.amc",
                         tree / "60" / "60_10.amc"]
    assert lib.file_keys == ["05/05_02.amc", "05/05_10.amc", "60/60_10.amc"]
    # each AMC pairs with the ASF of its own folder, named by its relative path
    assert lib.clip_skeletons == ["05/05.asf", "05/05.asf", "60/60.asf"]
    assert sorted(lib.skeleton_files) == ["05/05.asf", "60/60.asf"]
    assert lib.skeleton_files["05/05.asf"] == ref.skeleton_files["05.asf"]
    assert lib.reference == "05/05.asf" and ref.reference == "05.asf"
    assert lib.reference_rule == ref.reference_rule
    assert [m.fps for m in lib.clips] == [120.0, 120.0, 60.0]
    assert lib.fps_sources == ["registry"] * 3 and lib.sha256 == ref.sha256
    assert lib.clip_frames == ref.clip_frames and lib.retargeting == ref.retargeting
    for a, b in zip(lib.clips, ref.clips, strict=True):     # the same clips, bit for bit
        np.testing.assert_array_equal(a.rotations, b.rotations)
        np.testing.assert_array_equal(a.root_positions, b.root_positions)
    assert lib.fingerprint != ref.fingerprint              # the paths are part of it
    assert lib.clip("60/60_10.amc") is lib.clip("60_10")
    mirrored = with_mirrors(lib)
    assert mirrored.file_keys[:2] == ["05/05_02.amc", "05/05_02.amc~m"]


def test_a_flat_library_is_unchanged(flat):
    """A folder without ``"recursive"`` loads exactly as before: the clips directly in it,
    by name, not those of its subfolders. The figures were taken from main (16bdfe8) on
    the same five files."""
    _copy(["60.asf", "60_11.amc"], flat / "sub")         # a subfolder is not read
    lib = load_library(flat)
    assert not lib.recursive and lib.not_read == []
    assert lib.names == ["05_02", "05_10", "60_10"]
    assert lib.files == [flat / "05_02.amc", flat / "05_10.amc", flat / "60_10.amc"]
    assert lib.clip_skeletons == ["05.asf", "05.asf", "60.asf"] and lib.reference == "05.asf"
    assert lib.fingerprint == "9fdc64de9f20e21b41a3fcbf4bbf005fb4f4ebceb93eb07b371c4c8751b660ca"
    assert library_inputs(lib)[2]["files"] == ["05_02.amc", "05_10.amc", "60_10.amc"]
    sums = {"05_02": (1123, 52106.087826125644, 1975.2760520042148),
            "05_10": (564, 26271.640792237755, 823.8477657293333),
            "60_10": (1197, 55705.87640949542, 1824.3329241093586)}
    for m in lib.clips:
        n, rot, root = sums[m.name]
        assert m.n_frames == n
        assert float(np.abs(m.rotations).sum()) == pytest.approx(rot, rel=1e-12)
        assert float(np.abs(m.root_positions).sum()) == pytest.approx(root, rel=1e-12)
    # "recursive": false is the default, spelled out
    _json(flat, {"recursive": False})
    assert load_library(flat).names == lib.names
    assert [r for r, _ in library_listing(flat)] == [
        "05.asf", "05_02.amc", "05_10.amc", "60.asf", "60_10.amc", "library.json"]
    _json(flat, {"recursive": "yes"})
    with pytest.raises(InputError, match=r'library\.json: "recursive" must be true or false, '
                       r"got 'yes'"):
        load_library(flat)


def test_order_hidden_files_and_deeper_folders(tree):
    _cut_amc(CMU / "60_11.amc", tree / "60" / "salsa" / "deep" / "60_11.amc", 400)
    shutil.copyfile(CMU / "60.asf", tree / "60" / "salsa" / "deep" / "60.asf")
    _copy(["60.asf", "60_12.amc"], tree / ".hidden")              # hidden: not read
    shutil.copyfile(CMU / "05_03.amc", tree / "05" / ".05_03.amc")
    shutil.copyfile(CMU / "05.asf", tree / "05.asf")
    _cut_amc(CMU / "05_04.amc", tree / "05_04.amc", 400)         # clips at the top too
    _json(tree, RECURSIVE)
    lib = load_library(tree)
    assert lib.file_keys == ["05/05_02.amc", "05/05_10.amc", "05_04.amc",
                             "60/60_10.amc", "60/salsa/deep/60_11.amc"]
    assert lib.clip_skeletons == ["05/05.asf", "05/05.asf", "05.asf", "60/60.asf",
                                  "60/salsa/deep/60.asf"]
    rep = check_library(tree)
    assert rep.subfolders_read == [("05", 2), ("60", 1), ("60/salsa/deep", 1)]
    assert rep.subfolders == [] and rep.to_json()["subfolders_not_read"] == []
    assert [c.file for c in rep.clips] == lib.file_keys


def test_folder_links_are_followed_once(tree, tmp_path):
    outside = tmp_path / "pack"
    _cut_amc(CMU / "60_11.amc", outside / "60_11.amc", 400)
    shutil.copyfile(CMU / "60.asf", outside / "60.asf")
    os.symlink(outside, tree / "pack")                  # a link out of the folder: read
    os.symlink("..", tree / "60" / "up")                # a loop
    os.symlink(tree / "60", tree / "00-salsa")          # a second way to a folder read
    _json(tree, RECURSIVE)
    lib = load_library(tree)
    assert lib.file_keys == ["05/05_02.amc", "05/05_10.amc", "60/60_10.amc",
                             "pack/60_11.amc"]
    assert lib.not_read == [("00-salsa", "a link to 60, read already"),
                            ("60/up", "a link to the library folder, read already")]
    got = check_library(tree).to_json()
    assert got["recursive"] is True
    assert got["subfolders_read"] == [{"folder": "05", "clip_files": 2},
                                      {"folder": "60", "clip_files": 1},
                                      {"folder": "pack", "clip_files": 1}]
    assert got["links_not_followed"][1] == {"folder": "60/up",
                                            "why": "a link to the library folder, read already"}


def test_two_clips_of_one_stem_are_an_error_naming_both(tree):
    _copy(["05.asf", "05_02.amc"], tree / "more")
    _json(tree, RECURSIVE)
    with pytest.raises(LibraryError) as info:
        load_library(tree)
    msg = str(info.value)
    assert msg == (f"{tree}: two clip files are named 05_02: 05/05_02.amc and "
                   "more/05_02.amc (a clip is named by its file stem; rename one)")
    # one stem in two formats is the same clash
    shutil.rmtree(tree / "more")
    (tree / "60" / "60_10.bvh").write_text("not read: refused before")
    with pytest.raises(LibraryError, match=r"named 60_10: 60/60_10\.amc and 60/60_10\.bvh"):
        load_library(tree)


def test_entries_by_relative_path_or_unique_name(tree):
    _json(tree, {"recursive": True, "reference": "60.asf",
                 "clips": [{"file": "60/60_10.amc", "fps": 30, "style": "salsa"},
                           {"file": "05_10.amc", "mirror": True, "style": ["modern"]},
                           {"file": "05\\05_02.amc", "skeleton": "60/60.asf"}]})
    lib = load_library(tree)
    assert lib.reference == "60/60.asf" and lib.reference_rule == "library.json's reference"
    assert [m.fps for m in lib.clips] == [120.0, 120.0, 30.0]
    assert lib.fps_sources == ["registry", "registry", "library.json"]
    assert lib.styles == [(), ("modern",), ("salsa",)] and lib.mirror == [False, True, False]
    # a skeleton given by its path from the library folder
    assert lib.clip_skeletons == ["60/60.asf", "05/05.asf", "60/60.asf"]
    # the graph's style tags (read from library.json by stem) see the keyed entries
    assert library_json_styles(tree) == {"60_10": ("salsa",), "05_10": ("modern",)}
    # a bare skeleton name is looked for in the clip's own folder
    _json(tree, {"recursive": True, "clips": [{"file": "60_10.amc", "skeleton": "05.asf"}]})
    with pytest.raises(LibraryError, match=r"60_10\.amc: skeleton file 05\.asf not found in "
                       + str(tree / "60").replace("\\", "\\\\")):
        load_library(tree, strict=True)
    # an entry that matches nothing, or one clip listed under two keys
    _json(tree, {"recursive": True, "clips": [{"file": "05/60_10.amc"}]})
    with pytest.raises(InputError, match=r"library\.json: lists clips that are not in the "
                       r"folder: 05/60_10\.amc$"):
        load_library(tree)
    _json(tree, {"recursive": True, "clips": [{"file": "60/60_10.amc"}, {"file": "60_10.amc"}]})
    with pytest.raises(InputError, match=r"clip 60_10\.amc: listed twice \(also as "
                       r"60/60_10\.amc\)"):
        load_library(tree)
    # a bare name two files share must be given by its path
    _copy(["05.asf", "05_03.amc"], tree / "60")
    _json(tree, {"recursive": True, "reference": "05.asf"})
    with pytest.raises(LibraryError, match=r"reference skeleton '05\.asf' is ambiguous: "
                       r"05/05\.asf, 60/05\.asf \(give its relative path\)"):
        load_library(tree)
    _json(tree, {"recursive": True, "clips": [{"file": "05.asf", "fps": 60}]})
    with pytest.raises(InputError, match=r"clip 05\.asf: 2 files have this name \(05/05\.asf, "
                       r"60/05\.asf\): key it by its relative path"):
        load_library(tree)
    # without "recursive", a path into a subfolder says how to read it
    _copy(["05.asf", "05_02.amc"], tree)
    _json(tree, {"clips": [{"file": "60/60_10.amc"}]})
    with pytest.raises(InputError, match=r'not in the folder: 60/60_10\.amc \(clips in '
                       r'subfolders are read with "recursive": true\)'):
        load_library(tree)


def test_a_library_json_in_a_subfolder_is_refused(tree):
    _json(tree / "60", {"fps": 30})
    _json(tree, RECURSIVE)
    with pytest.raises(InputError) as info:
        load_library(tree)
    msg = str(info.value)
    assert "\n" not in msg and msg.startswith(f"{tree / '60' / 'library.json'}: a recursive "
                                              f"library reads only {tree / 'library.json'}")
    assert 'keyed by relative path ("60/CLIP"), and remove it' in msg
    # not recursive: the subfolders are not read at all, their library.json neither
    _copy(["05.asf", "05_02.amc"], tree)
    _json(tree, {})
    assert load_library(tree).names == ["05_02"]


def test_nothing_to_read_in_a_recursive_folder(tmp_path):
    (tmp_path / "empty" / "sub").mkdir(parents=True)
    _json(tmp_path / "empty", RECURSIVE)
    with pytest.raises(LibraryError, match=r"no motion clips \(\.amc, \.bvh or \.fbx files\) "
                       r"in this folder or its subfolders$"):
        load_library(tmp_path / "empty")


def test_cli_library_check(tree, capsys):
    _copy(["05.asf", "05_03.amc"], tree)        # a top-level clip: the flat library loads
    assert main(["library", "check", str(tree)]) in (0, 1)
    out = capsys.readouterr().out
    assert "05/: NOT READ (2 clip file(s) in a subfolder" in out
    assert '"recursive": true to its library.json' in out
    _json(tree, RECURSIVE)
    assert main(["library", "check", str(tree)]) in (0, 1)
    out = capsys.readouterr().out
    assert "  05/: read (2 clip file(s); recursive library)" in out
    assert "  60/: read (1 clip file(s); recursive library)" in out and "NOT READ" not in out
    assert "4 clip file(s)" in out.splitlines()[0]
    _copy(["05.asf", "05_03.amc"], tree / "60")
    assert main(["library", "check", str(tree)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"dancegraph: error: {tree}: two clip files are named 05_03: 05_03.amc "
                   "and 60/05_03.amc (a clip is named by its file stem; rename one)"]


# -- the graph cache --------------------------------------------------------------------

def _ident(folder: Path) -> dict:
    return library_inputs(load_library(folder))[2]


def test_cache_key_sees_a_clip_move_between_subfolders(tmp_path):
    """Two subfolders with different 05.asf files: moving a clip from one to the other
    changes its skeleton (so its motion), while names, clip hashes and the set of
    skeleton files stay the same; the key is by relative path, so it changes too."""
    root = tmp_path / "lib"
    _copy(["05.asf", "05_02.amc", "05_10.amc"], root / "a")
    _copy(["05_13.amc"], root / "b")
    asf = (root / "a" / "05.asf").read_text()
    longer = asf.replace("length 6.57749", "length 7.5").replace("length 6.57875", "length 7.5")
    assert longer.count("length 7.5") == 2
    (root / "b" / "05.asf").write_text(longer)                 # longer thighs
    _json(root, {"recursive": True, "reference": "a/05.asf"})
    before = load_library(root)
    shutil.move(root / "a" / "05_10.amc", root / "b" / "05_10.amc")
    after = load_library(root)
    assert before.names == after.names and before.sha256 == after.sha256
    assert before.skeleton_files == after.skeleton_files
    assert before.clip_skeletons[1] == "a/05.asf" and after.clip_skeletons[1] == "b/05.asf"
    assert not np.allclose(before.clips[1].root_positions, after.clips[1].root_positions)
    p = BuildParams()
    key = [graph_key(library_inputs(lib)[2], p) for lib in (before, after)]
    assert key[0] != key[1]
    assert before.fingerprint != after.fingerprint


P = {"threshold_percentile": 20.0}    # small clips: a few more transitions


def test_load_graph_sees_recursive_and_a_new_clip_in_a_subfolder(tmp_path, monkeypatch):
    """``load_graph`` of a folder keeps a note of its files' hashes; a library made
    recursive, or a clip added in a subfolder, must not find the old graph."""
    root = tmp_path / "lib"
    _copy(["05.asf"], root)
    _cut_amc(CMU / "05_02.amc", root / "05_02.amc", 720)
    _cut_amc(CMU / "05_03.amc", root / "05_03.amc", 720)
    _copy(["60.asf"], root / "60")
    _cut_amc(CMU / "60_10.amc", root / "60" / "60_10.amc", 360)
    first = load_graph(root, params=P)
    assert first.clip_names == ["05_02", "05_03"]
    again = load_graph(root, params=P)                             # the note: no clip parsed
    assert again.clip_names == ["05_02", "05_03"]
    _json(root, RECURSIVE)
    made_recursive = load_graph(root, params=P)
    assert made_recursive.clip_names == ["05_02", "05_03", "60_10"]
    assert made_recursive.library["files"] == ["05_02.amc", "05_03.amc", "60/60_10.amc"]
    _cut_amc(CMU / "60_11.amc", root / "60" / "60_11.amc", 360)
    added = load_graph(root, params=P)
    assert added.clip_names == ["05_02", "05_03", "60_10", "60_11"]
    # unchanged now: read back from the cache without parsing a clip
    with monkeypatch.context() as m:
        m.setattr(store, "load_library", lambda *a, **k: pytest.fail("parsed"))
        assert load_graph(root, params=P).clip_names == added.clip_names
    # a clip changed deep in a subfolder is seen too: another note, another graph
    assert str(cache_dir("graphs")).startswith(str(root.parent.parent))  # the tmp cache
    note = store._folder_index(root)
    graphs = sorted(cache_dir("graphs").glob("*.graph"))
    _cut_amc(CMU / "60_11.amc", root / "60" / "60_11.amc", 300)
    assert store._folder_index(root) != note
    changed = load_graph(root, params=P)
    assert changed.clip_names == added.clip_names
    assert changed.library["sha256"][3] != added.library["sha256"][3]
    assert len(sorted(cache_dir("graphs").glob("*.graph"))) == len(graphs) + 1
