"""``dancegraph fetch``, ``dancegraph cache info`` and ``dancegraph cache clear``."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest
from conftest import CMU, require_path

from dancegraph import data
from dancegraph.cli import main


def test_fetch_from_dir_cli(tmp_path, capsys):
    src = require_path(CMU)
    dest = tmp_path / "lib"
    assert main(["fetch", "--from-dir", str(src), "--dest", str(dest),
                 "--clips", "05_03,60_10"]) == 0
    out = capsys.readouterr().out
    assert "imported 4 file(s)" in out and "0 already verified" in out and str(dest) in out
    assert sorted(p.name for p in dest.iterdir()) == ["05.asf", "05_03.amc", "60.asf",
                                                      "60_10.amc"]
    assert main(["fetch", "--from-dir", str(src), "--dest", str(dest),
                 "--clips", "05_03,60_10"]) == 0
    assert "imported 0 file(s)" in capsys.readouterr().out


def test_fetch_errors_are_one_line(tmp_path, capsys):
    src = require_path(CMU)
    flat = tmp_path / "flat"
    flat.mkdir()
    shutil.copyfile(src / "05.asf", flat / "05.asf")
    (flat / "05_03.amc").write_bytes(b"not the real file")
    assert main(["fetch", "--from-dir", str(flat), "--dest", str(tmp_path / "lib"),
                 "--clips", "05_03"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("dancegraph: error: 05_03.amc:") and "\n" not in err
    assert main(["fetch", "--clips", "77_01", "--dest", str(tmp_path / "lib")]) == 2
    assert "unknown CMU clip '77_01'" in capsys.readouterr().err
    # --clips "" imported the whole library (37 files, 40 MB)
    assert main(["fetch", "--from-dir", str(src), "--clips", "", "--dest",
                 str(tmp_path / "all")]) == 2
    assert "no clip names given" in capsys.readouterr().err
    assert not (tmp_path / "all").exists()


def test_fetch_over_http_cli(tmp_path, capsys):
    # A tiny server of our own (the fixture in test_data is module-local).
    import functools
    import http.server
    import threading

    src = require_path(CMU)
    top = tmp_path / "www"
    (top / "05").mkdir(parents=True)
    for name in ("05.asf", "05_03.amc"):
        shutil.copyfile(src / name, top / "05" / name)

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *a):
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0),
                                            functools.partial(Quiet, directory=str(top)))
    t = threading.Thread(target=httpd.serve_forever, args=(0.05,), daemon=True)
    t.start()
    try:
        base = f"http://127.0.0.1:{httpd.server_address[1]}"
        assert main(["fetch", "--base-url", base, "--clips", "05_03"]) == 0
        out = capsys.readouterr().out
        assert "downloaded 2 file(s)" in out
        assert (data.library_cache_path() / "05_03.amc").exists()
    finally:
        httpd.shutdown()
        httpd.server_close()
        t.join(5)


def test_cache_info_and_clear_cli(capsys):
    root = Path(os.environ["DANCEGRAPH_CACHE"])
    (root / "graphs").mkdir()
    (root / "graphs" / "lib.graph").write_bytes(b"z" * 2_000_000)
    assert main(["cache", "info"]) == 0
    out = capsys.readouterr().out
    assert str(root) in out and "graphs/" in out and "2.0 MB" in out
    assert "run `dancegraph fetch`" in out
    assert main(["cache", "info", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["entries"]["graphs"]["bytes"] == 2_000_000
    assert info["library"]["complete"] is False
    assert main(["cache", "clear"]) == 0
    assert "removed graphs" in capsys.readouterr().out
    assert [p.name for p in root.iterdir()] == ["CACHEDIR.TAG"]
    assert main(["cache", "info"]) == 0
    assert "empty" in capsys.readouterr().out


def test_cache_without_action_prints_help(capsys):
    assert main(["cache"]) == 1
    assert "info" in capsys.readouterr().err


@pytest.mark.parametrize("cmd", [["fetch", "--help"], ["cache", "info", "--help"],
                                 ["cache", "clear", "--help"]])
def test_help(cmd, capsys):
    with pytest.raises(SystemExit) as e:
        main(cmd)
    assert e.value.code == 0
    assert "usage: dancegraph" in capsys.readouterr().out
