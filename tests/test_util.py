from __future__ import annotations

import pytest

from dancegraph._util import atomic_path, atomic_write_text, check_writable
from dancegraph.errors import InputError, OutputExistsError


def test_input_error_prefixes_path_and_line():
    e = InputError("bad token 'x'", path="a.bvh", line=12)
    assert str(e) == "a.bvh:12: bad token 'x'"
    assert e.reason == "bad token 'x'" and e.line == 12
    assert str(InputError("plain")) == "plain"


def test_errors_carry_path_reason_and_a_known_remedy_key():
    import pickle

    from dancegraph.errors import REMEDIES, DanceGraphError, LibraryError, ToolMissingError

    e = InputError("4 beats, need 2 per bar", path="song.beats", line=3, remedy="beats_file")
    assert (e.path, e.line, e.reason, e.remedy) == ("song.beats", 3, "4 beats, need 2 per bar",
                                                   "beats_file")
    assert isinstance(e, ValueError) and isinstance(e, DanceGraphError)
    # class defaults, overridable at the raise site
    assert OutputExistsError("exists", path="o.bvh").remedy == "force"
    assert LibraryError("empty").remedy == "library"
    assert LibraryError("offline", remedy="download").remedy == "download"
    assert ToolMissingError("no ffmpeg").remedy is None
    assert InputError("x").remedy is None and InputError("x").path is None
    assert {"bpm", "beats_file", "force", "install_ffmpeg", "library"} <= REMEDIES
    with pytest.raises(ValueError, match="unknown remedy key 'nope'"):
        InputError("x", remedy="nope")
    # the fields and the message survive pickling (worker processes, job queues)
    for err in (e, OutputExistsError("exists", path="o.bvh"), LibraryError("empty")):
        back = pickle.loads(pickle.dumps(err))
        assert type(back) is type(err) and str(back) == str(err)
        assert (back.path, back.line, back.reason, back.remedy) == (
            err.path, err.line, err.reason, err.remedy)


def test_output_exists_error_names_the_file_and_the_force_remedy(tmp_path):
    p = tmp_path / "out.txt"
    p.write_text("x")
    with pytest.raises(OutputExistsError) as info:
        check_writable(p)
    assert str(info.value) == f"{p}: already exists (use --force to overwrite)"
    assert info.value.path == str(p) and info.value.remedy == "force"
    assert isinstance(info.value, FileExistsError)


def test_refuses_overwrite_without_force(tmp_path):
    p = tmp_path / "out.txt"
    atomic_write_text(p, "one", force=False)
    with pytest.raises(OutputExistsError):
        atomic_write_text(p, "two", force=False)
    assert p.read_text() == "one"
    atomic_write_text(p, "three", force=True)
    assert p.read_text() == "three"
    assert check_writable(tmp_path / "new") == tmp_path / "new"


def test_failed_write_keeps_old_file_and_leaves_no_temp(tmp_path):
    p = tmp_path / "keep.txt"
    p.write_text("precious")
    with pytest.raises(RuntimeError), atomic_path(p, force=True) as tmp:
        tmp.write_text("half")
        raise RuntimeError("boom")
    assert p.read_text() == "precious"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["keep.txt"]


def test_atomic_output_has_ordinary_permissions(tmp_path):
    import os

    p = tmp_path / "perm.txt"
    atomic_write_text(p, "x")
    mask = os.umask(0)
    os.umask(mask)
    assert p.stat().st_mode & 0o777 == 0o666 & ~mask


def test_cache_dir_that_cannot_be_created_is_a_one_line_input_error(tmp_path, monkeypatch,
                                                                    capsys):
    from dancegraph._util import cache_dir
    from dancegraph.cli import main

    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv("DANCEGRAPH_CACHE", str(blocker))
    with pytest.raises(InputError, match="cannot create the cache folder.*DANCEGRAPH_CACHE"):
        cache_dir("graphs")
    assert main(["cache", "info"]) == 2
    err = capsys.readouterr().err
    assert str(blocker) in err and err.count("\n") == 1
    monkeypatch.setenv("DANCEGRAPH_CACHE", str(tmp_path / "fresh"))
    assert cache_dir("graphs") == tmp_path / "fresh" / "graphs"
    assert (tmp_path / "fresh" / "graphs").is_dir()


def test_unwritable_destinations_are_input_errors_and_leave_nothing(tmp_path):
    folder = tmp_path / "out.bvh"
    folder.mkdir()
    for force in (False, True):
        with pytest.raises(InputError, match="is a folder"):
            check_writable(folder, force=force)
        with pytest.raises(InputError, match="is a folder"):
            atomic_write_text(folder, "x", force=force)
    assert list(folder.iterdir()) == []
    blocker = tmp_path / "a-file"
    blocker.write_text("keep")
    with pytest.raises(InputError, match=r"a-file/x\.txt: cannot write here"):
        atomic_write_text(blocker / "x.txt", "x")
    assert blocker.read_text() == "keep"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a-file", "out.bvh"]
