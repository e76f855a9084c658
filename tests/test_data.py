"""The CMU registry, fetch (from a loopback HTTP server and a local folder), find_library."""

from __future__ import annotations

import csv
import functools
import http.server
import os
import shutil
import threading
from pathlib import Path

import pytest
from conftest import CMU, MOCAP, require_path

from dancegraph import cache, data
from dancegraph._util import cache_dir, is_tagged_cache
from dancegraph.errors import InputError, LibraryError

SUBSET = ["05_03", "60_10"]
short: set[str] = set()  # two small clips of both subjects, plus their two ASFs


# ------------------------------------------------------------------------ registry


def test_registry_matches_manifest():
    manifest = require_path(MOCAP / "MANIFEST.csv")
    rows = {r["file"][4:]: r for r in csv.DictReader(manifest.open())
            if r["file"].startswith("cmu/")}
    reg = {e.file: e for e in data.registry()}
    assert set(reg) == set(rows)
    assert len(reg) == 37
    for name, row in rows.items():
        e = reg[name]
        assert e.sha256 == row["sha256"]
        assert e.size == int(row["bytes"])
        if e.kind == "amc":
            assert e.frames == int(row["frames"])
            assert e.fps == float(row["fps_nominal"])
            assert e.description == row["description"]
    amc = [e for e in reg.values() if e.kind == "amc"]
    assert sum(e.subject == "05" for e in amc) == 20
    assert sum(e.subject == "60" for e in amc) == 15
    assert {e.fps for e in amc if e.subject == "05"} == {120.0}
    assert {e.fps for e in amc if e.subject == "60"} == {60.0}


def test_registry_lookup():
    e = data.registry_entry("05_02.AMC")
    assert e is not None and e.url_path == "05/05_02.amc" and e.skeleton == "05.asf"
    assert data.registry_by_sha256(e.sha256) is e
    assert data.registry_entry("61_01.amc") is None
    assert [x.file for x in data.select_entries(["60_10.amc"])] == ["60.asf", "60_10.amc"]
    assert len(data.select_entries(["60"])) == 16
    for empty in ([], [""], [" ", ""]):      # was [] here and the whole library in the CLI
        with pytest.raises(InputError, match="no clip names given"):
            data.select_entries(empty)
    with pytest.raises(InputError, match="99_01"):
        data.select_entries(["99_01"])


def test_sha256_file(tmp_path):
    p = tmp_path / "x.bin"
    p.write_bytes(b"abc")
    assert data.sha256_file(p) == (
        "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad")
    asf = require_path(CMU / "05.asf")
    assert data.sha256_file(asf) == data.registry_entry("05.asf").sha256


# -------------------------------------------------------------------- HTTP server


class _Handler(http.server.SimpleHTTPRequestHandler):
    def log_message(self, *args):  # keep test output quiet
        pass


@pytest.fixture
def server(tmp_path):
    """Serve a copy of the shared CMU folder in CMU's layout on 127.0.0.1 (port 0).

    Paths added to ``server.short`` (module global, reset per test) are cut mid-transfer.
    Yields ``(base_url, root, hits)``: ``root / "05" / "05_02.amc"`` (served as
    ``{base_url}/05/05_02.amc``) can be corrupted
    by the test; ``hits`` lists the requested paths.
    """
    src = require_path(CMU)
    short.clear()
    top = tmp_path / "served"
    root = top / "subjects"
    for e in data.registry():
        (root / e.subject).mkdir(parents=True, exist_ok=True)
        shutil.copyfile(src / e.file, root / e.url_path)
    hits: list[str] = []

    class Handler(_Handler):
        def do_GET(self):
            hits.append(self.path)
            if self.path in short:  # announce the full length, send half, hang up
                body = (top / self.path.lstrip("/")).read_bytes()
                self.send_response(200)
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                self.wfile.write(body[: len(body) // 2])
                self.wfile.flush()
                self.close_connection = True
                return
            super().do_GET()

    httpd = http.server.ThreadingHTTPServer(
        ("127.0.0.1", 0), functools.partial(Handler, directory=str(top)))
    thread = threading.Thread(target=httpd.serve_forever, args=(0.05,), daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{httpd.server_address[1]}/subjects", root, hits
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(5)


def test_fetch_subset_and_skip_verified(server, tmp_path):
    base, root, hits = server
    dest = tmp_path / "lib"
    seen = []
    res = data.fetch(dest, base_url=base, clips=SUBSET, on_file=lambda n, s: seen.append((n, s)))
    want = ["05.asf", "05_03.amc", "60.asf", "60_10.amc"]
    assert sorted(res.fetched) == want and res.skipped == []
    assert sorted(p.name for p in dest.iterdir()) == want  # no temp files left
    for name in want:
        assert data.sha256_file(dest / name) == data.registry_entry(name).sha256
    assert sorted(hits) == ["/subjects/05/05.asf", "/subjects/05/05_03.amc",
                            "/subjects/60/60.asf", "/subjects/60/60_10.amc"]
    assert res.bytes == sum(data.registry_entry(n).size for n in want)
    assert sorted(seen) == [(n, "fetched") for n in want]

    # Second run: everything verified, nothing requested, nothing rewritten.
    mtimes = {n: (dest / n).stat().st_mtime_ns for n in want}
    hits.clear()
    res2 = data.fetch(dest, base_url=base, clips=SUBSET)
    assert res2.fetched == [] and sorted(res2.skipped) == want
    assert hits == []
    assert {n: (dest / n).stat().st_mtime_ns for n in want} == mtimes

    # A file damaged on disk is fetched again; the others are still skipped.
    (dest / "05_03.amc").write_bytes(b"damaged")
    res3 = data.fetch(dest, base_url=base, clips=SUBSET)
    assert res3.fetched == ["05_03.amc"]
    assert hits == ["/subjects/05/05_03.amc"]
    # --force fetches everything again.
    res4 = data.fetch(dest, base_url=base, clips=SUBSET, force=True)
    assert sorted(res4.fetched) == want


def test_fetch_whole_library_then_find_it(server, monkeypatch):
    base, _root, _hits = server
    monkeypatch.delenv("DANCEGRAPH_LIBRARY", raising=False)
    with pytest.raises(LibraryError, match="dancegraph fetch"):
        data.find_library(embedded=False)
    assert data.find_library() == data.embedded_library_path()
    res = data.fetch(base_url=base)  # default destination: the (private) cache
    assert len(res.fetched) == 37
    dest = data.library_cache_path()
    assert res.dest == dest
    assert data.missing_files(dest) == []
    assert data.find_library() == dest
    for e in data.registry():
        assert data.sha256_file(dest / e.file) == e.sha256


@pytest.mark.parametrize("how", ["changed", "truncated", "extended"])
def test_corrupt_download_names_file_and_leaves_nothing(server, tmp_path, how):
    base, root, _hits = server
    bad = root / "60" / "60_10.amc"
    raw = bad.read_bytes()
    if how == "changed":
        bad.write_bytes(raw[:1000] + (b"9" if raw[1000:1001] != b"9" else b"8") + raw[1001:])
    elif how == "truncated":
        bad.write_bytes(raw[: len(raw) // 2])
    else:
        bad.write_bytes(raw + b"1 2 3\n")
    dest = tmp_path / "lib"
    with pytest.raises(LibraryError) as err:
        data.fetch(dest, base_url=base, clips=SUBSET)
    msg = str(err.value)
    assert "60_10.amc" in msg
    assert "\n" not in msg
    assert ("sha256" in msg) if how == "changed" else ("bytes" in msg)
    # Files before it in order were fetched and verified; the bad one left no trace.
    names = sorted(p.name for p in dest.iterdir())
    assert names == ["05.asf", "05_03.amc", "60.asf"]
    assert not any(p.name.startswith(".") for p in dest.iterdir())


def test_missing_file_on_server(server, tmp_path):
    base, root, _hits = server
    (root / "05" / "05_03.amc").unlink()
    dest = tmp_path / "lib"
    with pytest.raises(LibraryError, match=r"05/05_03\.amc: HTTP 404"):
        data.fetch(dest, base_url=base, clips=["05_03"])
    assert [p.name for p in dest.iterdir()] == ["05.asf"]


def test_connection_closed_mid_transfer(server, tmp_path):
    base, _root, _hits = server
    short.add("/subjects/60/60_10.amc")
    dest = tmp_path / "lib"
    with pytest.raises(LibraryError, match=r"60_10\.amc: (download from .* failed|corrupt)"):
        data.fetch(dest, base_url=base, clips=["60_10"])
    assert [p.name for p in dest.iterdir()] == ["60.asf"]


def test_silent_server_times_out(tmp_path):
    import socket

    with socket.socket() as s:  # listens, never answers
        s.bind(("127.0.0.1", 0))
        s.listen(4)
        port = s.getsockname()[1]
        with pytest.raises(LibraryError, match="timed out after 0.3 s"):
            data.fetch(tmp_path / "lib", base_url=f"http://127.0.0.1:{port}", clips=["05_03"],
                       timeout=0.3)
    assert list((tmp_path / "lib").iterdir()) == []


def test_unreachable_server(tmp_path):
    import socket

    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()  # nothing listens on this port now
    with pytest.raises(LibraryError, match="cannot download http://127.0.0.1") as err:
        data.fetch(tmp_path / "lib", base_url=f"http://127.0.0.1:{port}", clips=["05_03"],
                   timeout=5)
    assert "\n" not in str(err.value)
    assert list((tmp_path / "lib").iterdir()) == []


def test_fetch_from_dir(tmp_path):
    src = require_path(CMU)
    dest = tmp_path / "lib"
    res = data.fetch(dest, from_dir=src, clips=["05"])
    assert len(res.fetched) == 21
    assert data.missing_files(dest, data.select_entries(["05"])) == []
    res2 = data.fetch(dest, from_dir=src, clips=["05"])
    assert res2.fetched == [] and len(res2.skipped) == 21

    # A corrupt local copy is refused by name and not imported.
    flat = tmp_path / "flat"
    flat.mkdir()
    for name in ("60.asf", "60_10.amc"):
        shutil.copyfile(src / name, flat / name)
    with (flat / "60_10.amc").open("r+b") as f:
        f.seek(5000)
        f.write(b"#")
    with pytest.raises(LibraryError, match="60_10.amc: sha256 mismatch"):
        data.fetch(dest, from_dir=flat, clips=["60_10"])
    assert not (dest / "60_10.amc").exists()
    assert not any(p.name.startswith(".") for p in dest.iterdir())
    # A missing one too.
    with pytest.raises(LibraryError, match="60_11.amc: not found"):
        data.fetch(dest, from_dir=flat, clips=["60_11"])
    with pytest.raises(InputError, match="not a folder"):
        data.fetch(dest, from_dir=tmp_path / "nope")


def test_from_dir_cmu_layout(server, tmp_path):
    _base, root, _hits = server
    res = data.fetch(tmp_path / "lib", from_dir=root, clips=["60_10"])
    assert sorted(res.fetched) == ["60.asf", "60_10.amc"]


# ------------------------------------------------------------------- find_library


def test_find_library_order(tmp_path, monkeypatch):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    monkeypatch.setenv("DANCEGRAPH_LIBRARY", str(b))
    assert data.find_library(a) == a
    assert data.find_library() == b
    monkeypatch.setenv("DANCEGRAPH_LIBRARY", str(tmp_path / "missing"))
    with pytest.raises(LibraryError, match="DANCEGRAPH_LIBRARY"):
        data.find_library()
    with pytest.raises(LibraryError, match="not found"):
        data.find_library(tmp_path / "nope")
    monkeypatch.delenv("DANCEGRAPH_LIBRARY")
    # nothing configured or fetched: the embedded library (unless it is refused)
    assert data.find_library() == data.embedded_library_path()
    assert "embedded" in data.describe_library(data.find_library())
    with pytest.raises(LibraryError, match="dancegraph fetch") as err:
        data.find_library(embedded=False)
    assert "DANCEGRAPH_LIBRARY" in str(err.value)
    assert data.describe_library(a) == f"the library folder {a}"


def test_find_library_incomplete_cache(monkeypatch):
    src = require_path(CMU)
    monkeypatch.delenv("DANCEGRAPH_LIBRARY", raising=False)
    data.fetch(from_dir=src, clips=["60_10"])
    with pytest.raises(LibraryError, match="incomplete"):
        data.find_library(embedded=False)
    # the embedded library stands in, and the description says why
    folder = data.find_library()
    assert folder == data.embedded_library_path()
    assert "incomplete: rerun `dancegraph fetch`" in data.describe_library(folder)


# ------------------------------------------------------------------------- cache


def test_cache_info_and_clear(tmp_path):
    root = Path(os.environ["DANCEGRAPH_CACHE"])
    (root / "graphs").mkdir()
    (root / "graphs" / "g.npz").write_bytes(b"x" * 1000)
    (root / "audio").mkdir()
    (root / "audio" / "a.wav").write_bytes(b"y" * 500)
    data.fetch(from_dir=require_path(CMU), clips=["05_03"])
    info = cache.cache_info()
    assert info["path"] == str(root)
    assert info["entries"]["graphs"] == {"bytes": 1000, "files": 1}
    assert info["entries"]["audio"] == {"bytes": 500, "files": 1}
    lib_bytes = sum(data.registry_entry(n).size for n in ("05.asf", "05_03.amc"))
    assert info["entries"]["library"] == {"bytes": lib_bytes, "files": 2}
    assert info["bytes"] == 1500 + lib_bytes
    assert info["library"]["complete"] is False and info["library"]["present"] == 2

    out = cache.clear_cache(keep_library=True)
    assert sorted(out["removed"]) == ["audio", "graphs"] and out["bytes"] == 1500
    assert (root / "library" / "cmu" / "05_03.amc").exists()
    out = cache.clear_cache()
    assert out["removed"] == ["library"]
    assert [p.name for p in root.iterdir()] == ["CACHEDIR.TAG"]
    assert cache.cache_info()["bytes"] == 0


def test_clear_refuses_home(monkeypatch):
    monkeypatch.setenv("DANCEGRAPH_CACHE", str(Path.home()))
    with pytest.raises(LibraryError, match="refusing"):
        cache.clear_cache()


def test_stale_temp_files_are_removed(tmp_path):
    dest = tmp_path / "lib"
    dest.mkdir()
    stale = dest / ".05_03.amc.abc123.part.amc"  # what a killed fetch leaves behind
    stale.write_bytes(b"half")
    keep = dest / "notes.txt"
    keep.write_text("mine")
    data.fetch(dest, from_dir=require_path(CMU), clips=["05_03"])
    assert sorted(p.name for p in dest.iterdir()) == ["05.asf", "05_03.amc", "notes.txt"]


def test_demo_fetches_the_library_when_none_is_set_up(server, monkeypatch):
    base, _root, hits = server
    monkeypatch.delenv("DANCEGRAPH_LIBRARY", raising=False)
    said = []
    folder = data.find_or_fetch_library(base_url=base, show_progress=False, notify=said.append)
    assert folder == data.library_cache_path() and data.missing_files(folder) == []
    assert len(said) == 1 and "fetching" in said[0]
    hits.clear()
    assert data.find_or_fetch_library(base_url=base, notify=said.append) == folder
    assert hits == [] and len(said) == 1  # found, nothing downloaded again


def test_fetch_fallback_never_replaces_a_named_library(tmp_path, monkeypatch):
    monkeypatch.setenv("DANCEGRAPH_LIBRARY", str(tmp_path / "nowhere"))
    with pytest.raises(LibraryError, match="DANCEGRAPH_LIBRARY"):
        data.find_or_fetch_library(base_url="http://127.0.0.1:9")
    monkeypatch.delenv("DANCEGRAPH_LIBRARY")
    with pytest.raises(LibraryError, match="library folder not found"):
        data.find_or_fetch_library(tmp_path / "nope", base_url="http://127.0.0.1:9")
    # dance --library lib.graph (a typo, or not built yet) said 'library folder not found'
    with pytest.raises(LibraryError, match=r"lib\.graph: graph file not found$"):
        data.find_library(tmp_path / "lib.graph")


def test_failed_fetch_fallback_says_what_to_do(monkeypatch):
    import socket

    monkeypatch.delenv("DANCEGRAPH_LIBRARY", raising=False)
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    with pytest.raises(LibraryError, match="fetching it failed.*--from-dir") as err:
        data.find_or_fetch_library(base_url=f"http://127.0.0.1:{port}", show_progress=False)
    assert "\n" not in str(err.value)


def test_clear_refuses_a_folder_that_is_not_our_cache(tmp_path, monkeypatch):
    project = tmp_path / "project"
    project.mkdir()
    (project / "thesis.tex").write_text("precious")
    monkeypatch.setenv("DANCEGRAPH_CACHE", str(project))
    cache.cache_info()  # using it as a cache must not make it clearable
    with pytest.raises(LibraryError, match="did not create"):
        cache.clear_cache()
    assert (project / "thesis.tex").read_text() == "precious"


def test_clear_keeps_the_cache_tag(tmp_path, monkeypatch):
    monkeypatch.setenv("DANCEGRAPH_CACHE", str(tmp_path / "new-cache"))
    (cache_dir("graphs") / "x.graph").write_bytes(b"x")
    assert is_tagged_cache(tmp_path / "new-cache")
    assert cache.clear_cache()["removed"] == ["graphs"]
    assert is_tagged_cache(tmp_path / "new-cache")
